//! `axlewatch eval DIR`: the shipped model's figures on a labelled `axlewatch-sim dataset`.

use anyhow::{bail, Context, Result};
use axlewatch::model::{argmax, Classifier, Evaluation, CLASSES};
use axlewatch::npy::{Dtype, Layout, NpyWriter};
use axlewatch::wps::FeatureConfig;
use ndarray::{Array1, Array3, ArrayView3, Axis};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Options of `axlewatch eval`.
#[derive(clap::Args)]
pub struct EvalArgs {
    /// The dataset directory.
    pub dir: PathBuf,
    /// The ONNX model.
    #[arg(long, default_value = "models/axlewatch-compact.onnx")]
    pub model: PathBuf,
    /// `json`: the figures as JSON (`accuracy`, `per_class`, `confusion`, `model`).
    #[arg(long, value_enum, default_value_t = crate::FiguresFormat::Text)]
    pub format: crate::FiguresFormat,
    /// Also write every window's probabilities as float32 [n, 10] `.npy`.
    #[arg(long)]
    pub probabilities: Option<PathBuf>,
    /// Exit with status 1 when the accuracy is below this share (0..1).
    #[arg(long)]
    pub min_accuracy: Option<f64>,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The windows (`[n, scales, columns]`) and labels of a dataset directory, its shards in
/// order.
fn load(dir: &Path, cfg: &FeatureConfig) -> Result<(Array3<f32>, Array1<u8>)> {
    let meta_path = dir.join("dataset.json");
    let meta: serde_json::Value = serde_json::from_str(
        &axlewatch::input::read_text(&meta_path, 16 << 20).context("not a dataset directory")?,
    )
    .with_context(|| format!("{} is not JSON", meta_path.display()))?;
    let hash = meta["feature_hash"].as_str().unwrap_or("");
    if hash != cfg.hash() {
        bail!(
            "{} was computed with feature hash {hash:?}, the model takes {}",
            meta_path.display(),
            cfg.hash()
        );
    }
    let mut shards: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot list {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("features_") && n.ends_with(".npy"))
        })
        .collect();
    shards.sort();
    if shards.is_empty() {
        bail!("{}: no features_NNN.npy shards", dir.display());
    }
    let mut x = Array3::<f32>::zeros((0, cfg.scales, cfg.columns));
    let mut y = Array1::<u8>::zeros(0);
    for s in shards {
        let name = s.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        let l = s.with_file_name(name.replace("features_", "labels_"));
        let windows: Array3<f32> = ndarray_npy::read_npy(&s).with_context(|| {
            format!(
                "{}: not float32 windows [n, {}, {}]",
                s.display(),
                cfg.scales,
                cfg.columns
            )
        })?;
        if windows.shape()[1..] != [cfg.scales, cfg.columns] {
            bail!(
                "{}: shape {:?}, the model's windows are [n, {}, {}]",
                s.display(),
                windows.shape(),
                cfg.scales,
                cfg.columns
            );
        }
        let labels: Array1<u8> = ndarray_npy::read_npy(&l)
            .with_context(|| format!("{}: not uint8 labels [n]", l.display()))?;
        if labels.len() != windows.len_of(Axis(0)) {
            bail!(
                "{} has {} labels for {} windows in {}",
                l.display(),
                labels.len(),
                windows.len_of(Axis(0)),
                s.display()
            );
        }
        if let Some(bad) = labels.iter().find(|&&t| !(1..=CLASSES as u8).contains(&t)) {
            bail!("{}: label {bad} is not a TSS (1..=10)", l.display());
        }
        x.append(Axis(0), windows.view())?;
        y.append(Axis(0), labels.view())?;
    }
    Ok((x, y))
}

pub fn run(a: EvalArgs) -> Result<bool> {
    let model = Classifier::open(&a.model)?;
    let (x, y) = load(&a.dir, model.features())?;
    let n = y.len();
    let bar = crate::progress_bar(
        a.quiet,
        n as u64,
        "eval [{bar:40}] {pos}/{len} windows ({eta} left)",
    );
    let done = AtomicU64::new(0);
    let t0 = std::time::Instant::now();
    let threads = a.threads.clamp(1, 64);
    let chunk = n.div_ceil(threads).max(1);
    let probs: Vec<[f32; CLASSES]> = std::thread::scope(|s| {
        let workers: Vec<_> = x
            .axis_chunks_iter(Axis(0), chunk)
            .map(|part: ArrayView3<f32>| {
                let (model, done, bar) = (&model, &done, &bar);
                s.spawn(move || {
                    part.outer_iter()
                        .map(|w| {
                            let w = w.as_slice().expect("a window of a C-order array");
                            let p = model.classify(w);
                            bar.set_position(done.fetch_add(1, Ordering::Relaxed) + 1);
                            p
                        })
                        .collect::<Result<Vec<_>, _>>()
                })
            })
            .collect();
        workers
            .into_iter()
            .map(|w| w.join().expect("eval worker panicked"))
            .collect::<Result<Vec<Vec<_>>, _>>()
            .map(|v| v.into_iter().flatten().collect())
    })?;
    bar.finish_and_clear();
    let secs = t0.elapsed().as_secs_f64();
    let eval = Evaluation::from_pairs(
        y.iter()
            .zip(&probs)
            .map(|(&t, p)| (t as usize - 1, argmax(p).0)),
    );
    if let Some(path) = &a.probabilities {
        let mut w = NpyWriter::create(path, Dtype::F32, Layout::Records(vec![CLASSES]))
            .with_context(|| format!("cannot write {}", path.display()))?;
        for p in &probs {
            w.push_f32(p)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        w.finish()
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    let pass = a.min_accuracy.is_none_or(|m| eval.accuracy >= m);
    if a.format == crate::FiguresFormat::Json {
        let mut doc = serde_json::to_value(&eval)?;
        doc["model"] = serde_json::to_value(model.info())?;
        doc["dataset"] = a.dir.display().to_string().into();
        doc["seconds"] = secs.into();
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!(
            "{} on {} windows of {}: accuracy {:.2}% ({:.1} windows/s on {threads} threads)",
            model.info().label(),
            eval.windows,
            a.dir.display(),
            100.0 * eval.accuracy,
            n as f64 / secs.max(1e-9)
        );
        println!("class  precision  recall     f1  windows");
        for c in &eval.per_class {
            println!(
                "TSS{:<3} {:>9.3} {:>7.3} {:>6.3} {:>8}",
                c.tss, c.precision, c.recall, c.f1, c.support
            );
        }
        println!("confusion (rows truth TSS1..10, columns predicted):");
        for row in &eval.confusion {
            println!(
                "  {}",
                row.iter()
                    .map(|v| format!("{v:>5}"))
                    .collect::<Vec<_>>()
                    .join("")
            );
        }
    }
    if !pass {
        eprintln!(
            "axlewatch eval: accuracy {:.4} is below --min-accuracy {}",
            eval.accuracy,
            a.min_accuracy.unwrap_or_default()
        );
    }
    Ok(pass)
}
