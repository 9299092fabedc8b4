use super::*;

#[test]
fn alarm_calibration_bins_confidence_against_being_right() {
    let scored: Vec<(f32, bool)> = [(0.95, true); 9]
        .into_iter()
        .chain([(0.95, false)])
        .chain([(0.55, true), (0.55, false), (0.55, false), (0.55, false)])
        .chain([(1.0, true)])
        .collect();
    let c = alarm_calibration(&scored);
    assert_eq!(c.alarms, 15);
    assert_eq!(c.bins.len(), 2);
    let (lo, hi) = (&c.bins[0], &c.bins[1]);
    assert_eq!(
        (lo.alarms, hi.alarms),
        (4, 11),
        "a confidence of 1.0 is in the top bin"
    );
    assert!((lo.right - 0.25).abs() < 1e-9 && (hi.right - 10.0 / 11.0).abs() < 1e-9);
    let want = (4.0 * (0.55f64 - 0.25).abs() + 11.0 * (hi.confidence - 10.0 / 11.0).abs()) / 15.0;
    assert!(
        (c.ece.unwrap() - want).abs() < 1e-6,
        "{:?} vs {want}",
        c.ece
    );
    assert_eq!(alarm_calibration(&[]).ece, None);
}

#[test]
fn the_poisson_interval_is_garwoods() {
    // Reference values: chi2.ppf(0.025, 2k)/2 and chi2.ppf(0.975, 2k+2)/2.
    let close = |a: f64, b: f64| (a - b).abs() < 1e-3 * b.max(1.0);
    let [lo, hi] = poisson_interval_95(0);
    assert!(lo == 0.0 && close(hi, 3.6889), "{hi}");
    let [lo, hi] = poisson_interval_95(1);
    assert!(close(lo, 0.025318) && close(hi, 5.5716), "{lo} {hi}");
    let [lo, hi] = poisson_interval_95(10);
    assert!(close(lo, 4.7954) && close(hi, 18.3904), "{lo} {hi}");
}

fn alarm_at(tss: u8, chainage_m: f64, route_chainage_m: f64, position_sigma_m: f64) -> Alarm {
    serde_json::from_value(serde_json::json!({
        "id": format!("t:L:{chainage_m}"), "time_utc": "2026-01-01T00:00:00.000Z",
        "time_s": 0.0, "chainage_m": chainage_m, "lat": 0.0, "lon": 0.0,
        "position_sigma_m": position_sigma_m, "route_chainage_m": route_chainage_m,
        "speed_mps": 10.0, "rail": "left", "axles": [1, 2], "tss": tss, "class": "x",
        "confidence": 0.9, "probabilities": vec![0.0; 10], "confirmations": 2, "model": "m"
    }))
    .unwrap()
}

#[test]
fn location_is_graded_per_alarm_class_and_placement_against_its_own_part_of_sigma() {
    let defect = |tss: u8, start_m: f64, end_m: f64| crate::daemon::TruthDefect {
        tss,
        rail: "left".into(),
        start_m,
        end_m,
        lat: None,
        lon: None,
    };
    let truth = Truth {
        length_m: 2000.0,
        // Two squats, a corrugation too long to be a point, and a squat nobody found.
        defects: vec![
            defect(2, 600.0, 600.04),
            defect(2, 900.0, 900.04),
            defect(3, 1200.0, 1203.0),
            defect(2, 1500.0, 1500.04),
        ],
        wheels: Vec::new(),
        leading_end: None,
        trajectory: None,
    };
    let loc = axlewatch::locate::LOCATION_SIGMA_M[1];
    let alarms = vec![
        // 0.5 m placed off (route − run chainage), within 2 × its placement σ of 0.3 m …
        alarm_at(2, 600.22, 600.72, 0.3f64.hypot(loc)),
        // … and 0.7 m, not: the location σ does not excuse the placement.
        alarm_at(2, 899.62, 900.32, 0.3f64.hypot(loc)),
        alarm_at(3, 1201.0, 1201.0, 1.0),
    ];
    let s = crate::daemon::score(&alarms, &truth);
    let q = position_score(s.findings.iter(), alarms.iter().map(|a| (a, &truth)));
    assert_eq!(q.location.len(), 1, "the corrugation is not a point: {q:?}");
    let c = &q.location[0];
    assert_eq!((c.tss, c.point_defects), (2, 2));
    assert!((c.error_p50_m.unwrap() - 0.2).abs() < 1e-9, "{c:?}");
    assert!((c.error_p95_m.unwrap() - 0.4).abs() < 1e-9, "{c:?}");
    assert_eq!(c.sigma_m, loc);
    assert_eq!(q.placed_alarms, 3);
    assert!(
        (q.placement_within_2_sigma.unwrap() - 2.0 / 3.0).abs() < 1e-9,
        "{q:?}"
    );
}
