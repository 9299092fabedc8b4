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
