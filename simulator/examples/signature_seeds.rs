//! How much the signature figures of `validate` depend on the random profile: each defect's
//! band-energy ratio and dominant frequency over sixteen profiles (seeds 1..=16), smallest
//! and largest. `validate` grades the rail-profile defects on one profile and the fastener
//! defect on an ensemble; this shows why.
//!
//!     cargo run --release -p axlewatch-sim --example signature_seeds

use axlewatch_sim::validation::{band_sum, signature_run, wps_signature};

fn main() {
    let (at, fs) = (50.0, 10240.0);
    let cases = [
        (
            "70 mm squat",
            "kind = \"squat\"\nlength_mm = 70.0\ndepth_mm = 0.3",
            (300.0, 1200.0),
        ),
        (
            "dipped joint",
            "kind = \"joint\"\nlength_mm = 400.0\ndepth_mm = 2.0\ngap_mm = 8.0",
            (500.0, 1200.0),
        ),
        (
            "high weld",
            "kind = \"weld\"\nlength_mm = 500.0\nheight_mm = 1.5",
            (40.0, 60.0),
        ),
        (
            "low weld",
            "kind = \"weld\"\nlength_mm = 600.0\nheight_mm = -1.5",
            (30.0, 50.0),
        ),
        (
            "two missing fasteners",
            "kind = \"fastener\"\ncount = 2\nstiffness_factor = 0.0\ndamping_factor = 0.0",
            (40.0, 60.0),
        ),
    ];
    let healthy: Vec<Vec<f64>> = (1..=16).map(|s| signature_run(s, "")).collect();
    println!("defect                  band Hz      ratio min..max     dominant Hz min..max");
    for (name, fields, (lo, hi)) in cases {
        let (mut ratios, mut peaks) = (Vec::new(), Vec::new());
        for (i, h) in healthy.iter().enumerate() {
            let d = signature_run(
                i as u64 + 1,
                &format!("[[defect]]\n{fields}\nat_m = {at}\nrail = \"left\"\n"),
            );
            let n = d.len().min(h.len());
            ratios.push(band_sum(&d[..n], fs, lo, hi) / band_sum(&h[..n], fs, lo, hi));
            peaks.push(wps_signature(&d[..n], &h[..n], fs).0);
        }
        let span = |v: &[f64]| {
            v.iter()
                .fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(*x), b.max(*x)))
        };
        let ((r0, r1), (p0, p1)) = (span(&ratios), span(&peaks));
        println!("{name:<22} {lo:>5.0}-{hi:<5.0}  {r0:>8.2}..{r1:<8.2}  {p0:>8.0}..{p1:<8.0}");
    }
}
