use super::*;

#[test]
fn isolated_spikes_are_repaired_and_real_signals_kept() {
    // A sine near the anti-alias cutoff (0.4 fs): fast, but no sample stands alone.
    let mut x: Vec<f64> = (0..29)
        .map(|i| 30.0 * (2.0 * std::f64::consts::PI * 0.4 * i as f64).sin())
        .collect();
    let clean = x.clone();
    assert_eq!(repair_spikes(&mut x, 0.0), 0);
    assert_eq!(x, clean);
    // A band-limited impulse (a real impact after the filter) is kept.
    let mut imp: Vec<f64> = (0..29)
        .map(|i| {
            let t = (i as f64 - 14.0) * 0.8 * std::f64::consts::PI;
            if t == 0.0 {
                200.0
            } else {
                200.0 * t.sin() / t
            }
        })
        .collect();
    let orig = imp.clone();
    assert_eq!(repair_spikes(&mut imp, 0.0), 0, "{imp:?}");
    assert_eq!(imp, orig);
    // A corrupted high byte: +256 LSB × 0.02 × 40 = 204.8 m/s² on one sample.
    let mut y = clean.clone();
    y[10] += 204.8;
    assert_eq!(repair_spikes(&mut y, 0.0), 1);
    assert!((y[10] - 0.5 * (clean[9] + clean[11])).abs() < 1e-9);
}

fn accel(seq: u16, ts_us: u32) -> LogRecord {
    let a = axlewatch_wire::protocol::AccelBlock {
        channel: 0,
        flags: 0,
        sequence: seq,
        timestamp_us: ts_us,
        samples: [10; SAMPLES_PER_FRAME],
    };
    let t = 1000.0 + ts_us as f64 * 1e-6;
    LogRecord {
        sec: t.floor() as u64,
        usec: ((t - t.floor()) * 1e6) as u32,
        iface: "can0".into(),
        frame: axlewatch_wire::protocol::encode(&Frame::Accel(a)),
    }
}

#[test]
fn a_corrupted_last_sample_of_a_block_is_repaired_once_the_next_block_arrives() {
    let step = SAMPLES_PER_FRAME as f64 / 10240.0 * 1e6;
    let run = |corrupt: Option<(u16, usize)>| {
        let mut ex = FeatureExtractor::new(
            &FeatureConfig::default(),
            WindowRules::default(),
            VehicleGeometry::default(),
        );
        for k in 0..20u16 {
            let mut r = accel(k, (k as f64 * step) as u32);
            if let Some((_, i)) = corrupt.filter(|&(at, _)| at == k) {
                // A corrupted high byte: 10 → −18934 LSB (−379 m/s²), like fault seed 8's.
                r.frame.data[7 + 2 * i] ^= 0xb6;
            }
            ex.push(&r);
        }
        ex.finish();
        ex.stats().repaired_samples
    };
    assert_eq!(run(None), 0);
    let last = SAMPLES_PER_FRAME - 1;
    assert_eq!(run(Some((5, last))), 1, "the last sample of a block");
    assert_eq!(run(Some((5, 0))), 1, "the first sample of a block");
    assert_eq!(run(Some((5, 13))), 1, "a sample inside a block");
}

#[test]
fn a_corrupted_sequence_number_is_dropped_not_taken_for_a_gap() {
    let mut ex = FeatureExtractor::new(
        &FeatureConfig::default(),
        WindowRules::default(),
        VehicleGeometry::default(),
    );
    let step = SAMPLES_PER_FRAME as f64 / 10240.0 * 1e6;
    for k in 0..20u16 {
        let seq = if k == 10 { 5000 } else { k };
        ex.push(&accel(seq, (k as f64 * step) as u32));
    }
    let s = ex.stats();
    assert_eq!(
        (s.corrupt_blocks, s.lost_blocks, s.blocks),
        (1, 1, 19),
        "{s:?}"
    );
    // A real clock jump: every later block agrees with the new timeline.
    for k in 20..30u16 {
        ex.push(&accel(k, (k as f64 * step) as u32 + 3_000_000));
    }
    let s = ex.stats();
    assert_eq!((s.resyncs, s.corrupt_blocks), (1, 1), "{s:?}");
    assert_eq!(s.blocks, 28);
}

fn odometry(k: u32, distance_mm: u32, flags: u8) -> LogRecord {
    let o = axlewatch_wire::protocol::Odometry {
        distance_mm,
        speed_mm_per_s: 20_000,
        flags,
        sequence: k as u8,
        timestamp_us: k * 10_000,
    };
    let t = 1000.0 + k as f64 * 0.01;
    LogRecord {
        sec: t.floor() as u64,
        usec: ((t - t.floor()) * 1e6).round() as u32,
        iface: "can0".into(),
        frame: axlewatch_wire::protocol::encode(&Frame::Odometry(o)),
    }
}

#[test]
fn with_the_b_end_leading_the_odometer_counting_down_is_distance_travelled() {
    use axlewatch_wire::protocol::odo_flags::REVERSE;
    let mut ex = FeatureExtractor::new(
        &FeatureConfig::default(),
        WindowRules::default(),
        VehicleGeometry::default(),
    );
    // 20 m/s from power-up, the counter running down through its wrap.
    for k in 0..100u32 {
        let mut flags = REVERSE;
        if k == 50 {
            flags = 0; // one corrupted flag byte
        }
        ex.push(&odometry(k, 0u32.wrapping_sub(k * 200), flags));
    }
    assert!(ex.b_end_leading());
    assert_eq!(ex.turns(), 0, "the run's first frame is no turn");
    let p = ex.position_at(1000.0 + 0.99);
    assert!((p.chainage_m - 19.8).abs() < 0.01, "{}", p.chainage_m);
    // Turned round at standstill: from here the counter counts up; travel carries on.
    for k in 100..200u32 {
        ex.push(&odometry(
            k,
            0u32.wrapping_sub(99 * 200) + (k - 99) * 200,
            0,
        ));
    }
    assert!(!ex.b_end_leading());
    assert_eq!(ex.turns(), 1);
    let p = ex.position_at(1000.0 + 1.99);
    assert!((p.chainage_m - 39.8).abs() < 0.02, "{}", p.chainage_m);
    assert_eq!(ex.stats().rejected_position, 0, "{:?}", ex.stats());
}

#[test]
fn axles_behind_the_leading_one_mirror_with_the_b_end_leading() {
    let g = VehicleGeometry {
        gnss_antenna_m: 3.0,
        ..VehicleGeometry::default()
    };
    let a: Vec<f64> = (0..4).map(|k| g.behind_leading_m(k, false)).collect();
    let b: Vec<f64> = (0..4).map(|k| g.behind_leading_m(k, true)).collect();
    assert_eq!(a, [0.0, 2.2, 12.6, 14.8]);
    assert!(b
        .iter()
        .zip([14.8, 12.6, 2.2, 0.0])
        .all(|(x, y)| (x - y).abs() < 1e-9));
    assert_eq!(g.antenna_behind_leading_m(false), 3.0);
    assert!((g.antenna_behind_leading_m(true) - 11.8).abs() < 1e-9);
}
