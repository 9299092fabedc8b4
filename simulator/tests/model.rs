//! Behaviour of the coupled model that users rely on: which channel sees a defect, when the
//! trailing axles see it, determinism, and payload.

use axlewatch_sim::sim::{SimOptions, Simulation};
use axlewatch_sim::validation::check_scenario;

fn run(defects: &str, speed: f64, irregularity: &str) -> Vec<(f64, [f32; 8])> {
    let sc = check_scenario(70.0, speed, irregularity, defects);
    let mut sim = Simulation::new(&sc, &SimOptions::default());
    let mut out = Vec::new();
    while let Some(s) = sim.next_sample() {
        out.push((s.chainage_m, s.accel_mps2));
    }
    out
}

fn peak_chainage(rec: &[(f64, [f32; 8])], ch: usize) -> (f64, f32) {
    rec.iter().fold((0.0, 0.0), |b, (x, a)| {
        if a[ch].abs() > b.1 {
            (*x, a[ch].abs())
        } else {
            b
        }
    })
}

const SQUAT_LEFT: &str = "[[defect]]\nkind = \"squat\"\nat_m = 40.0\nrail = \"left\"\nlength_mm = 50.0\ndepth_mm = 0.3\n";

#[test]
fn a_left_rail_squat_shows_on_the_left_axle_box_first_and_strongest() {
    let rec = run(SQUAT_LEFT, 20.0, "none");
    let (x_left, a_left) = peak_chainage(&rec, 0);
    let (_, a_right) = peak_chainage(&rec, 1);
    assert!(
        (x_left - 40.0).abs() < 0.3,
        "axle 1 peaks at {x_left} m, squat at 40 m"
    );
    assert!(a_left > 3.0 * a_right, "left {a_left} vs right {a_right}");
    // Axle 2 meets the squat 2.2 m (one wheelbase) later in axle-1 chainage; axle 4 after 14.8 m.
    let (x2, _) = peak_chainage(&rec, 2);
    let (x4, _) = peak_chainage(&rec, 6);
    assert!((x2 - 42.2).abs() < 0.3, "axle 2 at {x2}");
    assert!((x4 - 54.8).abs() < 0.3, "axle 4 at {x4}");
}

#[test]
fn healthy_smooth_track_is_quiet_and_a_squat_is_not() {
    let quiet = run("", 20.0, "none");
    let hit = run(SQUAT_LEFT, 20.0, "none");
    let (_, q) = peak_chainage(&quiet, 0);
    let (_, h) = peak_chainage(&hit, 0);
    assert!(h > 20.0 * q, "squat {h} vs smooth {q}");
}

#[test]
fn same_seed_same_signal_other_seed_other_signal() {
    let a = run("", 15.0, "good");
    let b = run("", 15.0, "good");
    assert_eq!(a, b);
    let sc = check_scenario(70.0, 15.0, "good", "").clone();
    let mut other = sc.clone();
    other.seed += 1;
    let first = |s: &axlewatch_sim::scenario::Scenario| {
        let mut sim = Simulation::new(s, &SimOptions::default());
        (0..5000)
            .filter_map(|_| sim.next_sample())
            .map(|s| s.accel_mps2[0])
            .collect::<Vec<_>>()
    };
    assert_ne!(first(&sc), first(&other));
}

#[test]
fn rougher_track_and_higher_speed_shake_more() {
    let rms = |rec: &[(f64, [f32; 8])]| {
        (rec.iter().map(|(_, a)| (a[0] as f64).powi(2)).sum::<f64>() / rec.len() as f64).sqrt()
    };
    let good = rms(&run("", 15.0, "good"));
    let poor = rms(&run("", 15.0, "poor"));
    let fast = rms(&run("", 25.0, "good"));
    assert!(poor > 1.5 * good, "poor {poor} vs good {good}");
    assert!(fast > 1.2 * good, "25 m/s {fast} vs 15 m/s {good}");
}

#[test]
fn a_wheel_flat_hammers_once_per_revolution() {
    let sc = {
        let mut s = check_scenario(70.0, 15.0, "none", "");
        s.wheel.push(axlewatch_sim::scenario::WheelDefectSpec {
            axle: 1,
            rail: axlewatch_sim::scenario::RailSide::Left,
            flat_length_mm: 50.0,
            oor_amplitude_mm: 0.0,
            oor_order: 3,
        });
        s
    };
    let mut sim = Simulation::new(&sc, &SimOptions::default());
    let mut rec = Vec::new();
    while let Some(s) = sim.next_sample() {
        rec.push((s.chainage_m, s.accel_mps2[0].abs()));
    }
    // Impacts one wheel circumference (2π·0.42 m = 2.64 m) apart.
    let mut hits: Vec<f64> = Vec::new();
    for w in rec.windows(3) {
        if w[1].1 > 50.0
            && w[1].1 >= w[0].1
            && w[1].1 >= w[2].1
            && hits.last().is_none_or(|&h| w[1].0 - h > 1.0)
        {
            hits.push(w[1].0);
        }
    }
    assert!(hits.len() >= 20, "{hits:?}");
    for d in hits.windows(2).map(|h| h[1] - h[0]) {
        assert!((d - 2.639).abs() < 0.1, "spacing {d} in {hits:?}");
    }
}
