use super::*;

fn run(samples: &[(f64, f64, bool)], power_at: impl Fn(f64) -> f32) -> Vec<Window> {
    let cfg = FeatureConfig::default();
    let mut w = Windower::new(0, &cfg, WindowRules::default());
    let mut pool = FeaturePool::default();
    let mut out = Vec::new();
    let mut p = vec![0f32; cfg.scales];
    for (i, &(x, v, lost)) in samples.iter().enumerate() {
        p.iter_mut().for_each(|q| *q = power_at(x));
        w.push(
            PlacedRun {
                lost,
                ..PlacedRun::one(x, i as f64 / 10240.0, v, &p)
            },
            &mut pool,
            &mut out,
        );
    }
    out
}

fn constant_speed(from_m: f64, to_m: f64, v: f64) -> Vec<(f64, f64, bool)> {
    let dx = v / 10240.0;
    (0..((to_m - from_m) / dx) as usize)
        .map(|i| (from_m + i as f64 * dx, v, false))
        .collect()
}

#[test]
fn windows_are_fixed_in_distance_and_overlap_by_the_hop() {
    let out = run(&constant_speed(0.0, 30.0, 20.0), |_| 1.0);
    // Windows of 6.4 m every 3.2 m, complete before 30 m: starts 0, 3.2, ..., 22.4.
    assert_eq!(out.len(), 8);
    for (k, w) in out.iter().enumerate() {
        assert!(
            (w.start_m - 3.2 * k as f64).abs() < 1e-9 && (w.end_m - w.start_m - 6.4).abs() < 1e-9
        );
        assert!(
            w.flags.usable() && w.flags.empty_columns == 0,
            "{:?}",
            w.flags
        );
        // 6.4 m at 20 m/s = 0.32 s = 3277 samples.
        assert!((w.samples as i64 - 3277).abs() <= 2, "{}", w.samples);
    }
    // At half the speed a window spans twice the time.
    let slow = run(&constant_speed(0.0, 14.0, 10.0), |_| 1.0);
    assert!((slow[0].time_s.1 - slow[0].time_s.0 - 0.64).abs() < 0.01);
}

#[test]
fn power_lands_in_the_column_of_its_chainage() {
    // Power 100 only between 4.00 and 4.025 m: column 160 of window 0, 32 of window 1.
    let out = run(&constant_speed(0.0, 20.0, 15.0), |x| {
        if (4.0..4.025).contains(&x) {
            100.0
        } else {
            0.0
        }
    });
    let cfg = FeatureConfig::default();
    let hot = cfg.feature(100.0);
    let cold = cfg.feature(0.0);
    let n = cfg.columns;
    assert_eq!(out[0].features[160], hot);
    assert_eq!(out[0].features[159], cold);
    assert_eq!(out[0].features[5 * n + 160], hot, "every scale row");
    assert_eq!(out[1].features[32], hot);
    assert_eq!(out[2].features.iter().filter(|&&v| v == hot).count(), 0);
}

#[test]
fn a_chainage_jump_restarts_the_windows_instead_of_emitting_empty_ones() {
    let mut samples = constant_speed(0.0, 10.0, 20.0);
    // 2,000 km ahead: a corrupted odometer reading that got through.
    samples.extend(constant_speed(2_000_000.0, 2_000_010.0, 20.0));
    let out = run(&samples, |_| 1.0);
    assert!(out.len() <= 6, "{} windows", out.len());
    assert!(out.iter().any(|w| w.start_m >= 2_000_000.0));
}

#[test]
fn slow_windows_and_lost_samples_are_flagged() {
    let mut s = constant_speed(0.0, 7.0, 2.0);
    let out = run(&s, |_| 1.0);
    assert!(out[0].flags.low_speed && !out[0].flags.usable());
    s = constant_speed(0.0, 14.0, 20.0);
    // Lose 5% of the samples of the first window (a burst of lost frames).
    for v in s.iter_mut().skip(1000).take(170) {
        v.2 = true;
    }
    let out = run(&s, |_| 1.0);
    assert!(out[0].flags.degraded, "{:?}", out[0].flags);
    assert!(!out[2].flags.degraded);
}

fn sample(chainage_m: f64, power: &[f32]) -> PlacedRun<'_> {
    PlacedRun::one(chainage_m, 0.0, 20.0, power)
}

#[test]
fn a_run_counts_as_its_samples() {
    let cfg = FeatureConfig::default();
    let (mut pool, mut one_by_one, mut as_runs) = (FeaturePool::default(), Vec::new(), Vec::new());
    let mut a = Windower::new(0, &cfg, WindowRules::default());
    let mut b = Windower::new(0, &cfg, WindowRules::default());
    let dx = 20.0 / 10240.0;
    // Runs of up to 9 samples of one column, some lost, some without position.
    let mut i = 0u64;
    while as_runs.len() < 3 {
        let x0 = i as f64 * dx;
        let col = a.column_of(x0);
        let lost = i % 5000 < 300;
        let mut n = 0u32;
        let mut sum = vec![0f32; cfg.scales];
        let (mut speed_sum, t0) = (0.0, i as f64 / 10240.0);
        while n < 9 && a.column_of((i + n as u64) as f64 * dx) == col {
            let k = i + n as u64;
            let p: Vec<f32> = (0..cfg.scales)
                .map(|s| ((k + s as u64) % 17) as f32)
                .collect();
            let speed = 20.0 + (k % 3) as f64;
            let sample = PlacedRun {
                lost,
                no_position: u32::from(k.is_multiple_of(7000)),
                ..PlacedRun::one(k as f64 * dx, k as f64 / 10240.0, speed, &p)
            };
            a.push(sample, &mut pool, &mut one_by_one);
            sum.iter_mut().zip(&p).for_each(|(s, v)| *s += v);
            speed_sum += speed;
            n += 1;
        }
        let no_position = (i..i + n as u64).filter(|k| k.is_multiple_of(7000)).count() as u32;
        let run = PlacedRun {
            chainage_m: x0,
            samples: n,
            time_s: (t0, (i + n as u64 - 1) as f64 / 10240.0),
            speed_sum_mps: speed_sum,
            power: &sum,
            lost,
            no_position,
        };
        b.push(run, &mut pool, &mut as_runs);
        i += n as u64;
    }
    assert!(one_by_one.len() >= 3);
    for (x, y) in one_by_one.iter().zip(&as_runs) {
        assert_eq!(x.flags, y.flags);
        assert_eq!(
            (x.samples, x.time_s, x.index),
            (y.samples, y.time_s, y.index)
        );
        assert!((x.speed_mps - y.speed_mps).abs() < 1e-9);
        for (u, v) in x.features.iter().zip(&y.features) {
            assert!((u - v).abs() < 1e-5, "{u} vs {v}");
        }
    }
    assert!(as_runs
        .iter()
        .any(|w| w.flags.lost_samples > 0 && w.flags.no_position));
}

#[test]
fn a_reused_buffer_has_every_value_rewritten() {
    let cfg = FeatureConfig::default();
    let mut w = Windower::new(0, &cfg, WindowRules::default());
    let (mut pool, mut out) = (FeaturePool::default(), Vec::new());
    let stale = vec![f32::NAN; cfg.scales * cfg.columns];
    let stale_ptr = stale.as_ptr();
    pool.give(stale);
    let p = vec![1f32; cfg.scales];
    // Samples every 10 cm only: most columns are empty and copy a neighbour.
    for i in 0..100 {
        w.push(sample(i as f64 * 0.1, &p), &mut pool, &mut out);
    }
    assert_eq!(
        out[0].features.as_ptr(),
        stale_ptr,
        "the given buffer is reused"
    );
    assert!(out[0].flags.empty_columns > 0);
    assert!(out[0].features.iter().all(|v| *v == cfg.feature(1.0)));
}

#[test]
fn a_filled_pool_hands_out_its_buffers_and_keeps_no_more_than_it_had() {
    let mut pool = FeaturePool::filled(3, 10);
    let taken: Vec<Vec<f32>> = (0..4).map(|_| pool.take(10)).collect();
    assert!(pool.is_empty());
    assert!(taken.iter().all(|b| b.len() == 10));
    for b in taken {
        pool.give(b);
    }
    assert_eq!(pool.len(), 3, "the fourth buffer is freed, not kept");
}

#[test]
fn a_late_sample_reaches_the_next_window_sharing_its_column() {
    let cfg = FeatureConfig::default();
    let mut w = Windower::new(0, &cfg, WindowRules::default());
    let (mut pool, mut out) = (FeaturePool::default(), Vec::new());
    let (quiet, loud) = (vec![1f32; cfg.scales], vec![1e6f32; cfg.scales]);
    let dx = 20.0 / 10240.0;
    let mut x = 0.0;
    while out.is_empty() {
        w.push(sample(x, &quiet), &mut pool, &mut out);
        x += dx;
    }
    // Column 200 (5.0 m) is in windows 0 and 1; window 0 is out, a sample arrives late.
    w.push(sample(5.01, &loud), &mut pool, &mut out);
    while out.len() < 2 {
        w.push(sample(x, &quiet), &mut pool, &mut out);
        x += dx;
    }
    let n = cfg.columns;
    assert_eq!(out[0].features[200], cfg.feature(1.0));
    assert!(
        out[1].features[72] > cfg.feature(1.0),
        "{}",
        out[1].features[72]
    );
    assert_eq!(out[1].features[71], cfg.feature(1.0));
    assert_eq!(out[1].features[3 * n + 72], out[1].features[72]);
}

#[test]
fn memory_stays_bounded_over_a_long_run() {
    let cfg = FeatureConfig::default();
    let mut w = Windower::new(0, &cfg, WindowRules::default());
    let mut pool = FeaturePool::default();
    let mut out = Vec::new();
    let p = vec![1f32; cfg.scales];
    for i in 0..2_000_000u64 {
        let x = i as f64 * 20.0 / 10240.0;
        w.push(PlacedRun::one(x, 0.0, 20.0, &p), &mut pool, &mut out);
        assert!(w.columns.len() <= cfg.columns + 2);
        assert!(w.spare_columns.len() <= cfg.columns + 2);
        for win in out.drain(..) {
            pool.give(win.features);
        }
        assert!(pool.len() <= 1);
    }
}
