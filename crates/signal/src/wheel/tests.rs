use super::*;

/// `revolutions` of a signal on the grid: white-ish noise plus `wheel(phase)`.
fn block(seed: u64, wheel: impl Fn(f64) -> f64, circumference_m: f64) -> Vec<f32> {
    let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
    let n = (BLOCK_M / GRID_M) as usize;
    (0..n)
        .map(|i| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let noise = ((state >> 33) as f64 / (1u64 << 31) as f64) - 0.5;
            let phase = (i as f64 * GRID_M / circumference_m).fract();
            (noise + wheel(phase)) as f32
        })
        .collect()
}

/// Runs `length_m` at 20 m/s past a monitor of 8 channels, noise plus `wheel(channel,
/// chainage)` in each, sampled every 2 mm; the vehicle alarms raised.
fn drive(length_m: f64, wheel: impl Fn(usize, f64) -> f64) -> Vec<VehicleAlarm> {
    let mut m = WheelMonitor::new(0.84, 8, "t");
    let mut state = 7u64;
    let mut noise = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 33) as f64 / (1u64 << 31) as f64) - 0.5
    };
    let mut alarms = Vec::new();
    let step_m = 0.002; // 10240 Hz at ~20 m/s
    for i in 0..(length_m / step_m) as usize {
        let at = i as f64 * step_m;
        for ch in 0..8 {
            m.push(ch, at, at / 20.0, noise() + wheel(ch, at));
        }
        alarms.extend(m.take());
    }
    alarms
}

#[test]
fn one_flat_wheel_makes_one_vehicle_alarm_not_its_echoes() {
    let c = 2.61;
    let alarms = drive(300.0, |ch, at| {
        let impact = if (at / c).fract() < 0.004 { 8.0 } else { 0.0 };
        // Axle 3 left is flat; its axle's right box and its bogie's other axle feel it
        // five times weaker.
        match ch {
            4 => impact,
            5 | 6 => 0.2 * impact,
            _ => 0.0,
        }
    });
    assert_eq!(alarms.len(), 1, "{alarms:#?}");
    let a = &alarms[0];
    assert_eq!(
        (a.axle, a.rail, a.defect),
        (3, Rail::Left, WheelDefect::WheelFlat)
    );
    assert!((a.circumference_m - c).abs() < 0.005, "{a:?}");
    assert!(a.first_seen_s < a.time_s && a.chainage_m < 200.0, "{a:?}");
    assert!((a.speed_mps - 20.0).abs() < 0.5, "{a:?}");
}

#[test]
fn a_wheel_that_reads_another_kind_later_keeps_its_one_alarm() {
    let c = 2.64;
    // Axle 2 right: an order-12 tread for 400 m, then what folds like a flat's impacts.
    let alarms = drive(800.0, |ch, at| {
        let phase = (at / c).fract();
        match (ch, at < 400.0) {
            (3, true) => 0.6 * (2.0 * std::f64::consts::PI * 12.0 * phase).cos(),
            (3, false) if phase < 0.004 => 8.0,
            _ => 0.0,
        }
    });
    assert_eq!(alarms.len(), 1, "{alarms:#?}");
    assert_eq!(
        (alarms[0].axle, alarms[0].rail, alarms[0].defect),
        (2, Rail::Right, WheelDefect::OutOfRound)
    );
}

#[test]
fn random_track_has_low_coherence() {
    let s = analyse(&block(1, |_| 0.0, 2.6), 2.64);
    assert!(s.strength() < 0.1, "{s:?}");
}

#[test]
fn an_impact_per_revolution_is_a_flat_at_its_circumference() {
    let c = 2.61;
    let flat = |p: f64| if (p - 0.3).abs() < 0.004 { 8.0 } else { 0.0 };
    let s = analyse(&block(2, flat, c), 2.64);
    assert!(s.strength() > 0.5, "{s:?}");
    assert!((s.circumference_m - c).abs() < 0.004, "{s:?}");
    assert_eq!(s.defect(), WheelDefect::WheelFlat, "{s:?}");
}

#[test]
fn a_tone_per_revolution_is_out_of_round_of_its_order() {
    let c = 2.64;
    let tone = |p: f64| 0.6 * (2.0 * std::f64::consts::PI * 12.0 * p).cos();
    let s = analyse(&block(3, tone, c), 2.64);
    assert!(s.coherence > 0.3, "{s:?}");
    assert_eq!(
        (s.defect(), s.order),
        (WheelDefect::OutOfRound, 12),
        "{s:?}"
    );
    assert!((s.order_amplitude_mps2 - 0.6).abs() < 0.1, "{s:?}");
}
