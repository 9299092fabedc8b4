//! Where a fastener defect's signature lies in frequency: the difference between a run with
//! missing fasteners and the same run without (same random profile), per band, against the
//! healthy run's own energy in that band. Axle 1 left, at−8..at+8 m.
//!
//!     cargo run --release -p axlewatch-sim --example fastener_probe

use axlewatch_sim::validation::{axle1_window, band_sum, check_scenario};

fn main() {
    let (at, fs) = (50.0, 10240.0);
    let bands = [
        (1.0, 5.0),
        (5.0, 20.0),
        (20.0, 60.0),
        (60.0, 200.0),
        (200.0, 2000.0),
    ];
    print!("irreg  v_mps count factor");
    for (lo, hi) in bands {
        print!("  {lo:>4}-{hi:<5}");
    }
    println!("   (energy of defect−healthy / healthy)");
    for irr in ["good", "fair"] {
        for speed in [10.0, 20.0] {
            let window = |defect: &str| {
                axle1_window(
                    &check_scenario(90.0, speed, irr, defect),
                    at - 8.0,
                    at + 8.0,
                )
            };
            let healthy = window("");
            for (count, factor) in [(1, 0.0), (1, 0.3), (1, 0.45), (2, 0.0), (2, 0.3), (3, 0.0)] {
                let d = window(&format!(
                    "[[defect]]\nkind = \"fastener\"\nat_m = {at}\nrail = \"left\"\ncount = {count}\n\
                     stiffness_factor = {factor}\ndamping_factor = {factor}\n"
                ));
                let n = d.len().min(healthy.len());
                let diff: Vec<f64> = (0..n).map(|i| d[i] - healthy[i]).collect();
                print!("{irr:>5} {speed:>6} {count:>5} {factor:>6}");
                for (lo, hi) in bands {
                    let r = band_sum(&diff, fs, lo, hi) / band_sum(&healthy[..n], fs, lo, hi);
                    print!("  {r:>10.4}");
                }
                println!();
            }
        }
    }
}
