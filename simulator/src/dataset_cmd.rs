//! `axlewatch-sim dataset`: parallel, deterministic, balanced.

use anyhow::{bail, Context, Result};
use axlewatch_signal::wps::FeatureConfig;
use axlewatch_sim::dataset::{scenario_windows, DatasetSpec, WindowMeta, SITES_PER_RUN};
use axlewatch_sim::scenario::{IrregularityClass, Payload};
use axlewatch_wire::npy::{Dtype, Layout, NpyWriter};
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;

/// Windows per shard file.
const SHARD: usize = 1024;

pub fn parse_list<T: serde::de::DeserializeOwned>(what: &str, s: &str) -> Result<Vec<T>> {
    s.split(',')
        .map(|x| {
            serde_json::from_value(serde_json::Value::String(x.trim().to_string()))
                .with_context(|| format!("--{what}: unknown value {:?}", x.trim()))
        })
        .collect()
}

#[allow(clippy::too_many_arguments)]
pub fn run(
    out: &Path,
    n: usize,
    seed: u64,
    speed: &str,
    payload: &str,
    irr: &str,
    classes: &[u8],
    windows_per_site: usize,
    threads: Option<usize>,
    quiet: bool,
) -> Result<()> {
    let classes: Vec<u8> = if classes.is_empty() {
        (1..=10).collect()
    } else {
        classes.to_vec()
    };
    if let Some(c) = classes.iter().find(|c| !(1..=10).contains(*c)) {
        bail!("--classes: {c} is no track service state (1..10)");
    }
    if classes
        .iter()
        .collect::<std::collections::BTreeSet<_>>()
        .len()
        != classes.len()
    {
        bail!("--classes {classes:?}: a class named twice");
    }
    if n < classes.len() {
        bail!(
            "--n {n}: at least {} windows (one per class)",
            classes.len()
        );
    }
    if windows_per_site == 0 {
        bail!("--windows-per-site 0: at least 1");
    }
    let (lo, hi) = speed
        .split_once("..")
        .and_then(|(a, b)| Some((a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?)))
        .with_context(|| format!("--speed-mps {speed:?}: expected MIN..MAX, e.g. 8..25"))?;
    if !(lo > 0.0 && hi >= lo && hi <= 60.0) {
        bail!("--speed-mps {speed:?}: need 0 < MIN <= MAX <= 60");
    }
    let spec = DatasetSpec {
        n,
        classes: classes.clone(),
        seed,
        speed_mps: (lo, hi),
        payloads: parse_list::<Payload>("payload", payload)?,
        irregularity: parse_list::<IrregularityClass>("irregularity", irr)?,
        windows_per_site,
    };
    let cfg = FeatureConfig::default();
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let k = classes.len();
    let mut quota = [0usize; 10];
    for (j, c) in classes.iter().enumerate() {
        quota[*c as usize - 1] = n / k + usize::from(j < n % k);
    }
    let threads = threads
        .unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map(|p| p.get())
                .unwrap_or(1)
        })
        .max(1);
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(n as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("dataset [{bar:40}] {pos}/{len} windows ({eta} left)")
            .expect("static")
            .progress_chars("=> "),
    );

    let next = AtomicU64::new(0);
    let stop = AtomicBool::new(false);
    let (tx, rx) = mpsc::sync_channel::<(u64, Vec<(Vec<f32>, WindowMeta)>)>(4 * threads);
    let mut counts = [0usize; 10];
    let mut written = 0usize;
    std::thread::scope(|s| -> Result<()> {
        for _ in 0..threads {
            let (tx, next, stop, spec, cfg) = (tx.clone(), &next, &stop, &spec, &cfg);
            s.spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if tx.send((i, scenario_windows(spec, i, cfg))).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        // Consume in scenario order so the result does not depend on thread timing.
        let mut pending: BTreeMap<u64, Vec<(Vec<f32>, WindowMeta)>> = BTreeMap::new();
        let mut want = 0u64;
        let mut shard: Option<(NpyWriter, NpyWriter)> = None;
        let mut meta = std::io::BufWriter::new(
            std::fs::File::create(out.join("meta.jsonl")).context("cannot write meta.jsonl")?,
        );
        let mut shard_no = 0usize;
        'outer: for (i, w) in rx.iter() {
            pending.insert(i, w);
            while let Some(ws) = pending.remove(&want) {
                want += 1;
                for (features, m) in ws {
                    let c = m.tss as usize - 1;
                    if counts[c] >= quota[c] {
                        continue;
                    }
                    if shard.is_none() {
                        let f = NpyWriter::create(
                            &out.join(format!("features_{shard_no:03}.npy")),
                            Dtype::F32,
                            Layout::Records(vec![cfg.scales, cfg.columns]),
                        )?;
                        let l = NpyWriter::create(
                            &out.join(format!("labels_{shard_no:03}.npy")),
                            Dtype::U8,
                            Layout::Records(vec![]),
                        )?;
                        shard = Some((f, l));
                    }
                    let (f, l) = shard.as_mut().expect("just opened");
                    f.push_f32(&features)?;
                    l.push_u8(&[m.tss])?;
                    writeln!(
                        meta,
                        "{}",
                        serde_json::json!({"shard": shard_no, "tss": m.tss, "meta": m})
                    )?;
                    counts[c] += 1;
                    written += 1;
                    bar.set_position(written as u64);
                    if written.is_multiple_of(SHARD) {
                        let (f, l) = shard.take().expect("open");
                        f.finish()?;
                        l.finish()?;
                        shard_no += 1;
                    }
                    if written == n {
                        stop.store(true, Ordering::Relaxed);
                        break 'outer;
                    }
                }
            }
        }
        stop.store(true, Ordering::Relaxed);
        // Let the workers see the closed channel.
        drop(rx);
        if let Some((f, l)) = shard.take() {
            f.finish()?;
            l.finish()?;
        }
        meta.flush()?;
        Ok(())
    })?;
    bar.finish_and_clear();
    let doc = serde_json::json!({
        "format": "features_NNN.npy: float32 [window, scale, column] (axlewatch feature windows); labels_NNN.npy: uint8 TSS 1..10; meta.jsonl: one line per window in the same order",
        "feature_config": cfg, "feature_hash": cfg.hash(),
        "seed": seed, "n": written, "per_class": counts, "classes": classes,
        "speed_mps": [lo, hi], "payloads": spec.payloads, "irregularity": spec.irregularity,
        "shard_size": SHARD,
        "sites_per_run": SITES_PER_RUN, "windows_per_site": windows_per_site,
    });
    std::fs::write(
        out.join("dataset.json"),
        serde_json::to_string_pretty(&doc)? + "\n",
    )
    .context("cannot write dataset.json")?;
    eprintln!(
        "wrote {written} windows ({counts:?} per class) to {}",
        out.display()
    );
    Ok(())
}
