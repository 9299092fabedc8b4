//! Per-window classification latency, batch 1, one core: tract (the daemon's engine) and
//! onnxruntime (PyPI, through `benches/model_ort.py`) on the same machine in one run, for
//! every model in `models/`. Targets: shipped model p99 ≤ 10 ms with tract; tract ≤ 2×
//! onnxruntime.
//!
//!     cargo bench --bench model [-- N]       (AXLEWATCH_PYTHON: a python with onnxruntime)

use axlewatch::model::Classifier;
use axlewatch::wps::FeatureConfig;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

fn main() {
    let n: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(300);
    let cfg = FeatureConfig::default();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let python = std::env::var("AXLEWATCH_PYTHON").unwrap_or_else(|_| "python3".into());
    println!(
        "model                         tract p50   p99    onnxruntime p50   p99    tract/ort (p50)"
    );
    for arch in ["compact", "paper"] {
        let path = root.join(format!("models/axlewatch-{arch}.onnx"));
        if !path.exists() {
            println!(
                "{arch:<29} (no {} — train it, models/README.md)",
                path.display()
            );
            continue;
        }
        let m = Classifier::load(&path, &cfg).expect("model loads");
        // Deterministic pseudo-random window: timing does not depend on the values.
        let mut s = 1u64;
        let w: Vec<f32> = (0..cfg.scales * cfg.columns)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 40) as f32 / (1u64 << 24) as f32) - 0.5
            })
            .collect();
        for _ in 0..20 {
            m.classify(&w).unwrap();
        }
        let mut t: Vec<f64> = (0..n)
            .map(|_| {
                let t0 = Instant::now();
                std::hint::black_box(m.classify(&w).unwrap());
                t0.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        t.sort_by(f64::total_cmp);
        let (p50, p99) = (percentile(&t, 0.5), percentile(&t, 0.99));
        let ort = Command::new(&python)
            .arg(root.join("benches/model_ort.py"))
            .arg(&path)
            .arg(n.to_string())
            .output()
            .ok()
            .filter(|o| o.status.success())
            .and_then(|o| serde_json::from_slice::<serde_json::Value>(&o.stdout).ok());
        match ort {
            Some(o) => {
                let (o50, o99) = (o["p50_ms"].as_f64().unwrap(), o["p99_ms"].as_f64().unwrap());
                println!(
                    "{:<29} {p50:>8.2} ms {p99:>5.2} ms {o50:>12.2} ms {o99:>5.2} ms {:>10.2}x",
                    m.info().label(),
                    p50 / o50
                );
            }
            None => println!(
                "{:<29} {p50:>8.2} ms {p99:>5.2} ms   (onnxruntime not available for {python})",
                m.info().label()
            ),
        }
    }
}
