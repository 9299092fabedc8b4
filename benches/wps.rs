//! WPS throughput of the streaming transform: input samples per second on one core, for the
//! default feature configuration (128 Morlet scales, 20–2000 Hz, 10240 Hz input).
//! Prints one figure; `benches/wps_compare.py` runs it next to fCWT and pycwt.
//!
//!     cargo bench --bench wps -- [seconds of signal, default 60]

use axlewatch::wps::{FeatureConfig, StreamingWps};
use std::time::Instant;

fn main() {
    let secs: f64 = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(60.0);
    let cfg = FeatureConfig::default();
    let fs = cfg.sample_rate_hz;
    let n = (secs * fs) as usize;
    // Deterministic broadband test signal (same formula as wps_compare.py).
    let x: Vec<f64> = (0..n)
        .map(|i| {
            let t = i as f64 / fs;
            (2.0 * std::f64::consts::PI * (40.0 * t + 20.0 * t * t)).sin()
                + 0.3 * (2.0 * std::f64::consts::PI * 900.0 * t).sin()
        })
        .collect();
    // This machine's timing varies run to run (shared cores): best and median of 5 passes.
    let mut rates = Vec::new();
    let mut acc = 0.0f64;
    for _ in 0..5 {
        let mut w = StreamingWps::new(&cfg);
        let mut outputs = 0u64;
        let t0 = Instant::now();
        let mut sink = |_: u64, p: &[f32]| {
            acc += p[0] as f64;
            outputs += 1;
        };
        w.push(&x, &mut sink);
        w.flush(&mut sink);
        let el = t0.elapsed().as_secs_f64();
        assert_eq!(outputs as usize, n);
        rates.push(n as f64 / el);
    }
    rates.sort_by(f64::total_cmp);
    println!(
        "axlewatch streaming WPS: {} scales, {n} samples, 5 passes: best {:.0}, median {:.0} samples/s (checksum {acc:.3e})",
        cfg.scales, rates[4], rates[2]
    );
    println!("samples_per_s {:.1}", rates[4]);
    println!("median_samples_per_s {:.1}", rates[2]);
}
