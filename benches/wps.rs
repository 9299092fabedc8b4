//! WPS throughput of the streaming transform: input samples per second on one core, for the
//! default feature configuration (128 Morlet scales, 20–2000 Hz, 10240 Hz input), at two
//! output resolutions: every sample's power (what fCWT and pycwt compute), and the power
//! summed per distance column (0.025 m), the resolution the windows need, at 33 m/s — the
//! fastest running the windows are made for, so the shortest columns (7.8 samples).
//! `benches/wps_compare.py` runs it next to fCWT and pycwt.
//!
//!     cargo bench --bench wps -- [seconds of signal, default 60] [columns: that figure only]

use axlewatch::wps::{FeatureConfig, PowerSink, StreamingWps};
use std::time::Instant;

/// Runs of the samples of each distance column at a constant speed.
struct Columns {
    samples_per_column: f64,
    acc: f64,
    runs: u64,
}

impl PowerSink for Columns {
    fn runs(&mut self, first: u64, count: usize, runs: &mut Vec<usize>) {
        // Column k holds samples ceil(k·spc)..ceil((k+1)·spc).
        let end = first + count as u64;
        let mut at = first;
        let mut k = (first as f64 / self.samples_per_column).floor() as u64;
        while at < end {
            k += 1;
            let next = ((k as f64 * self.samples_per_column).ceil() as u64).clamp(at + 1, end);
            runs.push((next - at) as usize);
            at = next;
        }
    }

    fn power(&mut self, sums: &[f32]) {
        self.acc += sums[0] as f64;
        self.runs += 1;
    }
}

/// Best and median rate of 5 passes (this machine's timing varies run to run).
fn rates(n: usize, mut pass: impl FnMut()) -> (f64, f64) {
    let mut r: Vec<f64> = (0..5)
        .map(|_| {
            let t0 = Instant::now();
            pass();
            n as f64 / t0.elapsed().as_secs_f64()
        })
        .collect();
    r.sort_by(f64::total_cmp);
    (r[4], r[2])
}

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
    let columns_only = std::env::args().any(|a| a == "columns");
    let mut acc = 0.0f64;
    let (best, median) = if columns_only {
        (f64::NAN, f64::NAN)
    } else {
        rates(n, || {
            let mut w = StreamingWps::new(&cfg);
            let mut outputs = 0u64;
            let mut sink = |_: u64, p: &[f32]| {
                acc += p[0] as f64;
                outputs += 1;
            };
            w.push(&x, &mut sink);
            w.flush(&mut sink);
            assert_eq!(outputs as usize, n);
        })
    };
    println!(
        "axlewatch streaming WPS, every sample's power: {} scales, {n} samples, 5 passes: best {best:.0}, median {median:.0} samples/s (checksum {acc:.3e})",
        cfg.scales
    );
    println!("samples_per_s {best:.1}");
    println!("median_samples_per_s {median:.1}");
    let speed_mps = 33.0;
    let samples_per_column = cfg.column_m() / speed_mps * fs;
    let mut sink = Columns {
        samples_per_column,
        acc: 0.0,
        runs: 0,
    };
    let (best, median) = rates(n, || {
        let mut w = StreamingWps::new(&cfg);
        w.push_runs(&x, &mut sink);
        w.flush_runs(&mut sink);
    });
    println!(
        "axlewatch streaming WPS, summed per column at {speed_mps} m/s ({samples_per_column:.2} samples per column, {} runs per pass): best {best:.0}, median {median:.0} samples/s (checksum {:.3e})",
        sink.runs / 5,
        sink.acc
    );
    println!("columns_samples_per_s {best:.1}");
    println!("columns_median_samples_per_s {median:.1}");
}
