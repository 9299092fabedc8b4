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
