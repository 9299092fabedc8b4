//! `axlewatch features RUN.log --out DIR`.

use crate::daemon::{Truth, TruthDefect};
use anyhow::{Context, Result};
use axlewatch::candump::LogReader;
use axlewatch::config::RouteSettings;
use axlewatch::features::{FeatureExtractor, LocatedWindow, VehicleGeometry};
use axlewatch::npy::{Dtype, Layout, NpyWriter};
use axlewatch::window::WindowRules;
use axlewatch::wps::FeatureConfig;
use serde_json::json;
use std::io::BufReader;
use std::path::Path;

/// Label of a window on `rail` (0 left, 1 right) over [a, b): the TSS of the defect whose
/// centre lies inside, 1 where no defect touches it, `None` where one only overlaps its edge.
fn label(truth: &Truth, rail: usize, a: f64, b: f64) -> Option<u8> {
    let on_rail = |d: &&TruthDefect| d.rail == "both" || (d.rail == "left") == (rail == 0);
    let touching: Vec<&TruthDefect> = truth
        .defects
        .iter()
        .filter(on_rail)
        .filter(|d| d.end_m > a && d.start_m < b)
        .collect();
    if touching.is_empty() {
        return Some(1);
    }
    let inside: Vec<&&TruthDefect> = touching
        .iter()
        .filter(|d| {
            let c = 0.5 * (d.start_m + d.end_m);
            c >= a && c < b
        })
        .collect();
    match inside.as_slice() {
        [] => None,
        [one] => Some(one.tss),
        many => many.iter().map(|d| d.tss).max(),
    }
}

fn p95(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[((v.len() as f64 * 0.95) as usize).min(v.len() - 1)])
}

pub fn run(
    log: &Path,
    out: &Path,
    route: Option<(&Path, &str)>,
    png: bool,
    quiet: bool,
    strict: bool,
) -> Result<()> {
    let cfg = FeatureConfig::default();
    cfg.validate()?;
    let map = match route {
        Some((p, start)) => RouteSettings::from_args(p, start)?.build("the command line")?,
        None => None,
    };
    let file =
        std::fs::File::open(log).with_context(|| format!("cannot open {}", log.display()))?;
    let size = file.metadata().map(|m| m.len()).unwrap_or(0);
    let truth = crate::daemon::truth_beside(log)?;
    // Checked whole first: a bad log leaves no output directory behind.
    let damage = crate::replay_cmd::checked_log(log, strict)?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let png_dir = out.join("png");
    if png {
        std::fs::create_dir_all(&png_dir)
            .with_context(|| format!("cannot create {}", png_dir.display()))?;
    }
    let npy_path = out.join("windows.npy");
    let mut npy = NpyWriter::create(
        &npy_path,
        Dtype::F32,
        Layout::Records(vec![cfg.scales, cfg.columns]),
    )
    .with_context(|| format!("cannot write {}", npy_path.display()))?;
    let mut ex = FeatureExtractor::new(&cfg, WindowRules::default(), VehicleGeometry::default());
    if let Some(m) = &map {
        ex.set_route(m.clone());
    }
    let bar = crate::progress_bar(
        quiet,
        size,
        "features [{bar:40}] {bytes}/{total_bytes} ({eta} left)",
    );
    let mut index = Vec::new();
    let (mut err_chain, mut err_pos) = (Vec::new(), Vec::new());
    let mut traj = truth
        .as_ref()
        .and_then(|t| t.trajectory.clone())
        .unwrap_or_default()
        .into_iter()
        .peekable();
    let mut bytes = 0u64;
    let write = |w: LocatedWindow,
                 npy: &mut NpyWriter,
                 index: &mut Vec<serde_json::Value>|
     -> Result<()> {
        npy.push_f32(&w.window.features)
            .context("cannot write windows.npy")?;
        let ch = w.window.channel as usize;
        let tss = truth
            .as_ref()
            .map(|t| label(t, w.travel_side(), w.window.start_m, w.window.end_m));
        // The rail in the direction of travel, as the truth names it.
        let rail = if w.travel_side() == 0 {
            "left"
        } else {
            "right"
        };
        if png {
            let title = format!(
                "axle{} {rail} {:.1}-{:.1} m {:.1} m/s{}",
                ch / 2 + 1,
                w.window.start_m,
                w.window.end_m,
                w.window.speed_mps,
                match tss {
                    Some(Some(t)) => format!(" TSS{t}"),
                    _ => String::new(),
                }
            );
            let p = png_dir.join(format!("{:05}_axle{}{}.png", index.len(), ch / 2 + 1, rail));
            axlewatch::image::write_window_png(&p, &w.window, &cfg, &title)
                .with_context(|| format!("cannot write {}", p.display()))?;
        }
        index.push(json!({
            "i": index.len(), "channel": ch, "axle": ch / 2 + 1, "rail": rail,
            "window": w.window.index, "start_m": w.window.start_m, "end_m": w.window.end_m,
            "lat": w.lat, "lon": w.lon, "position_sigma_m": w.sigma_m, "speed_mps": w.window.speed_mps,
            "time_s": [w.window.time_s.0, w.window.time_s.1], "samples": w.window.samples,
            "flags": w.window.flags, "usable": w.window.flags.usable(), "tss": tss,
        }));
        Ok(())
    };
    let mut reader = LogReader::new(BufReader::new(file), log.display().to_string());
    if !strict {
        reader = reader.skip_damaged();
    }
    for rec in reader {
        let rec = rec?;
        bytes += 40 + 2 * rec.frame.data.len() as u64;
        if bytes % 65536 < 200 {
            bar.set_position(bytes.min(size));
        }
        let now = rec.time_s();
        for w in ex.push(&rec) {
            write(w, &mut npy, &mut index)?;
        }
        // Causal accuracy: where the fusion put axle 1 at each truth instant, 0.5 s later.
        while let Some(&[t, x, lat, lon]) = traj.peek() {
            if t + 0.5 > now {
                break;
            }
            traj.next();
            let p = ex.position_at(t);
            err_chain.push((p.chainage_m - x).abs());
            if p.valid {
                let (mlat, mlon) = axlewatch::route::metres_per_degree(lat);
                err_pos.push(((p.lat - lat) * mlat).hypot((p.lon - lon) * mlon));
            }
        }
    }
    for w in ex.finish() {
        write(w, &mut npy, &mut index)?;
    }
    bar.finish_and_clear();
    npy.finish().context("cannot finish windows.npy")?;
    let stats = ex.stats().clone();
    let accuracy = json!({
        "chainage_error_p95_m": p95(err_chain.clone()),
        "latlon_error_p95_m": p95(err_pos.clone()),
        "points": err_chain.len(),
    });
    let doc = json!({
        "log": log.display().to_string(),
        "feature_config": cfg, "feature_hash": cfg.hash(),
        "layout": "windows.npy float32 [window, scale, column]; scale rows from f_min_hz to f_max_hz (log-spaced), columns along increasing chainage",
        "stats": stats, "decode": ex.decode_stats().to_string(), "recording": damage,
        "position_accuracy": if truth.is_some() { accuracy.clone() } else { serde_json::Value::Null },
        "windows": index,
    });
    let idx = out.join("index.json");
    axlewatch::atomic_file::write(
        &idx,
        (serde_json::to_string_pretty(&doc)? + "\n").as_bytes(),
    )
    .with_context(|| format!("cannot write {}", idx.display()))?;
    eprintln!(
        "{} windows ({} flagged) from {} blocks ({} lost, {} dropped, {} undecodable frames) → {}",
        stats.windows,
        stats.flagged_windows,
        stats.blocks,
        stats.lost_blocks,
        stats.dropped_blocks,
        stats.decode_errors,
        out.display()
    );
    if truth.is_some() {
        eprintln!(
            "position vs truth: chainage error p95 {:.2} m, lat/lon error p95 {:.2} m over {} points",
            p95(err_chain).unwrap_or(f64::NAN),
            p95(err_pos).unwrap_or(f64::NAN),
            accuracy["points"]
        );
    }
    Ok(())
}
