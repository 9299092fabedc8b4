//! How a rail-end step changes the dipped joint's signature (simulator/README.md, "Known
//! deviation — the joint"): the validation's joint (0.4 m, 2 mm cosine dip, 8 mm gap, axle 1
//! left, 20 m/s, good track) with steps of −0.5..+1 mm, against healthy track.
//!
//!     cargo run --release -p axlewatch-sim --example joint_probe

use axlewatch_sim::validation::{axle1_window, band_sum, check_scenario, wps_signature};

fn main() {
    let (speed, at, fs) = (20.0, 50.0, 10240.0);
    let window = |defect: &str| {
        axle1_window(
            &check_scenario(80.0, speed, "good", defect),
            at - 2.0,
            at + 4.0,
        )
    };
    let healthy = window("");
    println!("gap_mm step_mm  peak_Hz  max|a|_m/s2  excess(300-1500 Hz)/excess(20-100 Hz)");
    for (gap, step) in [
        (8.0, 0.0),
        (8.0, 0.2),
        (8.0, 0.5),
        (8.0, 1.0),
        (8.0, -0.5),
        (0.0, 0.5),
    ] {
        let j = window(&format!(
            "[[defect]]\nkind = \"joint\"\nat_m = {at}\nrail = \"left\"\nlength_mm = 400.0\n\
             depth_mm = 2.0\ngap_mm = {gap}\nstep_mm = {step}\n"
        ));
        let (peak_hz, _) = wps_signature(&j, &healthy, fs);
        let max_a = j.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        let excess = |lo, hi| band_sum(&j, fs, lo, hi) - band_sum(&healthy, fs, lo, hi);
        println!(
            "{gap:>6} {step:>7} {peak_hz:>8.0} {max_a:>12.0} {:>10.2}",
            excess(300.0, 1500.0) / excess(20.0, 100.0)
        );
    }
}
