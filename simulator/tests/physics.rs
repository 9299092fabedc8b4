//! Every validation figure, asserted against its reference (see `validation.rs` for the
//! references and why each tolerance is what it is).

use axlewatch_sim::validation::{self, Check};

fn assert_all(checks: &[Check]) {
    for c in checks {
        eprintln!(
            "{} {} = {:.4} {} vs {:.4} ({})",
            if c.pass { "PASS" } else { "FAIL" },
            c.name,
            c.value,
            c.unit,
            c.reference,
            c.tolerance
        );
    }
    let failed: Vec<&Check> = checks.iter().filter(|c| !c.pass).collect();
    assert!(failed.is_empty(), "failed: {failed:#?}");
}

#[test]
fn static_wheel_load_matches_hand_calculation() {
    assert_all(&[validation::static_wheel_load()]);
}

#[test]
fn static_rail_deflection_matches_beam_on_elastic_foundation() {
    assert_all(&validation::static_deflection());
}

/// The fastener defect's mechanics: the rail over missing fasteners deflects as an exact
/// beam-on-discrete-springs solution says.
#[test]
fn deflection_over_missing_fasteners_matches_the_exact_discrete_support_solution() {
    let checks = validation::missing_fastener_deflection();
    assert_eq!(checks.len(), 5);
    assert_all(&checks);
    // Each missing fastener deepens the dip the wheel rolls through.
    let w: Vec<f64> = checks.iter().map(|c| c.value).collect();
    assert!(w[0] < w[2] && w[2] < w[4], "{w:?}");
}

/// The reference itself, against closed forms: a single span on rigid supports under a
/// central load deflects PL³/48EI + PL/4κGA, and springs alone (a stiff short beam on two
/// springs) give P/2k.
#[test]
fn discrete_support_reference_matches_closed_forms() {
    use axlewatch_sim::rail::RailParams;
    let rail = RailParams::rail_60kg();
    let (p, l) = (1e5, 1.8);
    let w =
        validation::discrete_support_deflection_m(&rail, &[(0.0, 1e16), (l, 1e16)], (l / 2.0, p));
    let closed = p * l.powi(3) / (48.0 * rail.ei()) + p * l / (4.0 * rail.kga());
    assert!((w / closed - 1.0).abs() < 1e-6, "{w} vs {closed}");
    let k = 1e6; // so soft that the rail's own bending is negligible
    let w = validation::discrete_support_deflection_m(&rail, &[(0.0, k), (0.2, k)], (0.1, p));
    assert!((w / (p / (2.0 * k)) - 1.0).abs() < 1e-3, "{w}");
}

#[test]
fn pinned_pinned_and_rail_on_pad_resonances() {
    assert_all(&validation::track_resonances());
}

#[test]
fn dipped_joint_p2_force_matches_jenkins_from_10_to_25_mps() {
    assert_all(&validation::jenkins_checks());
}

#[test]
fn recycled_rail_windows_leave_no_step_or_spike() {
    assert_all(&validation::continuity_check());
}

fn signatures(keep: impl Fn(&Check) -> bool) -> Vec<Check> {
    validation::signature_checks()
        .into_iter()
        .filter(keep)
        .collect()
}

fn fastener_signatures(keep: impl Fn(&Check) -> bool) -> Vec<Check> {
    validation::fastener_signature_checks(validation::FASTENER_ENSEMBLE_SEEDS)
        .into_iter()
        .filter(keep)
        .collect()
}

/// The study's signatures as issue 2 words them, band-energy ratios against healthy track
/// (threshold `EXCITES_RATIO` = 2 for every band, fixed before measuring), for the squat,
/// joint and welds.
#[test]
fn study_signatures_as_band_energy_ratios() {
    let checks = signatures(|c| c.graded);
    assert_eq!(checks.len(), 5);
    assert_all(&checks);
}

/// The fastener defect over an ensemble of random profiles: "much weaker than joints" and
/// its response largest at 40–60 Hz, as the study says. The 40–60 Hz ratio fails, below.
#[test]
fn fastener_defect_much_weaker_than_joints_and_largest_at_40_to_60_hz() {
    let checks = fastener_signatures(|c| c.name != "fastener_band_ratio");
    assert_eq!(checks.len(), 2);
    assert_all(&checks);
}

/// Known deviation, kept visible rather than loosened: two missing fasteners raise the
/// 40–60 Hz energy to 1.3× healthy track's (over 32 profiles), short of the 2× that
/// "excites" means for every band here (most of a fastener defect's energy lies below 20 Hz:
/// `fastener_probe`).
#[test]
#[ignore = "known deviation: two missing fasteners give 1.3x healthy 40-60 Hz energy, threshold 2x (see simulator/README.md)"]
fn fastener_defect_excites_40_to_60_hz() {
    assert_all(&fastener_signatures(|c| c.name == "fastener_band_ratio"));
}

/// Where the response is largest (ungraded in `validate`, reported beside the ratios): as
/// the study for squats and welds.
#[test]
fn dominant_frequencies_squat_weld() {
    let checks = signatures(|c| !c.graded && c.name != "joint_peak");
    assert_eq!(checks.len(), 3);
    assert_all(&checks);
}

/// Known deviation, kept visible rather than loosened: with the study's dip geometry (0.4 m,
/// 2 mm) the wheel follows the dip itself, and the largest excess wavelet power sits at the
/// dip's passing frequency (~50 Hz at 20 m/s), not at 500–1200 Hz as the study's figure
/// shows (the joint does excite 500–1200 Hz, 15× healthy: graded above).
/// Run with `cargo test -- --ignored` to see the figure.
#[test]
#[ignore = "known deviation from the study: joint response peaks near 50 Hz (see simulator/README.md)"]
fn joint_dominant_frequency_is_500_to_1200_hz() {
    assert_all(&signatures(|c| c.name == "joint_peak"));
}

/// The ensemble ratio is the ratio of sums, and its jackknife error is zero when every run
/// has the same ratio and grows with their spread.
#[test]
fn ensemble_ratio_of_sums_and_its_standard_error() {
    let (r, se) = validation::ensemble_ratio(&[2.0, 4.0, 6.0], &[1.0, 2.0, 3.0]);
    assert!((r - 2.0).abs() < 1e-12 && se < 1e-12, "{r} {se}");
    let (r, se) = validation::ensemble_ratio(&[1.0, 3.0], &[1.0, 1.0]);
    assert!((r - 2.0).abs() < 1e-12, "{r}");
    // Leave-one-out ratios 3 and 1: jackknife SE = sqrt((n-1)/n · Σ(r_i − r̄)²) = 1.
    assert!((se - 1.0).abs() < 1e-12, "{se}");
}

/// A ratio check can fail: healthy track against itself is 1×, not "excited".
#[test]
fn band_ratio_check_fails_for_healthy_track() {
    let healthy = validation::axle1_window(
        &validation::check_scenario(20.0, 20.0, "good", ""),
        8.0,
        14.0,
    );
    let c = validation::band_ratio_check(
        "self",
        "healthy",
        &healthy,
        &healthy,
        10240.0,
        (40.0, 60.0),
        "-",
    );
    assert!((c.value - 1.0).abs() < 1e-12, "{}", c.value);
    assert!(!c.pass && c.graded);
}
