//! Physics checks, each against a reference this code did not produce: hand calculations,
//! analytic solutions, a published empirical formula, and the study's reported signatures.
//!
//! Every check returns its figure, the reference and the tolerance; `axlewatch-sim validate`
//! prints them and the test suite asserts them.

use crate::rail::{Fastener, RailParams, RailSegment};
use crate::scenario::Scenario;
use crate::sensor::{filtfilt, Biquad};
use crate::sim::{SimOptions, Simulation};
use crate::spectral::dft_at;
use crate::vehicle::VehicleParams;
use serde::Serialize;
use std::f64::consts::PI;

mod track;
pub use track::*;
mod signature;
pub use signature::*;

/// The outcome of one check.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    /// Short identifier.
    pub name: String,
    /// What was measured, in words.
    pub what: String,
    /// The simulated figure.
    pub value: f64,
    /// The reference figure (or bound).
    pub reference: f64,
    /// Unit of both.
    pub unit: String,
    /// The tolerance, in words.
    pub tolerance: String,
    /// Where the reference comes from.
    pub source: String,
    /// Whether the figure is within tolerance.
    pub pass: bool,
    /// Whether `pass` counts for the verdict. Figures reported beside the graded checks for
    /// comparison with the study (the dominant frequencies) are not graded.
    pub graded: bool,
}

impl Check {
    /// The same figure, reported for comparison but not counted in the verdict.
    fn ungraded(self) -> Check {
        Check {
            graded: false,
            ..self
        }
    }
}

fn rel_check(
    name: &str,
    what: &str,
    value: f64,
    reference: f64,
    unit: &str,
    tol: f64,
    source: &str,
) -> Check {
    Check {
        name: name.into(),
        what: what.into(),
        value,
        reference,
        unit: unit.into(),
        tolerance: format!("±{:.0}%", tol * 100.0),
        source: source.into(),
        pass: ((value - reference) / reference).abs() <= tol,
        graded: true,
    }
}

fn range_check(
    name: &str,
    what: &str,
    value: f64,
    lo: f64,
    hi: f64,
    unit: &str,
    source: &str,
) -> Check {
    Check {
        name: name.into(),
        what: what.into(),
        value,
        reference: 0.5 * (lo + hi),
        unit: unit.into(),
        tolerance: format!("within [{lo}, {hi}]"),
        source: source.into(),
        pass: (lo..=hi).contains(&value),
        graded: true,
    }
}

/// A defect "excites" a band when it at least doubles the band's energy over healthy track,
/// i.e. adds at least as much as the healthy track's own: fixed for every band-ratio check
/// before any was measured, none tuned per defect.
pub const EXCITES_RATIO: f64 = 2.0;

/// Band-energy ratio check: energy of the defect run in [lo, hi] Hz over that of the healthy
/// run (same stretch, same random profile) must be at least [`EXCITES_RATIO`].
pub fn band_ratio_check(
    name: &str,
    what: &str,
    defect: &[f64],
    healthy: &[f64],
    fs_hz: f64,
    (lo_hz, hi_hz): (f64, f64),
    source: &str,
) -> Check {
    let n = defect.len().min(healthy.len());
    let value =
        band_sum(&defect[..n], fs_hz, lo_hz, hi_hz) / band_sum(&healthy[..n], fs_hz, lo_hz, hi_hz);
    excites_check(
        name,
        &format!("{what}: energy {lo_hz:.0}–{hi_hz:.0} Hz / healthy track's"),
        value,
        source,
    )
}

/// A band-energy ratio graded against [`EXCITES_RATIO`].
fn excites_check(name: &str, what: &str, ratio: f64, source: &str) -> Check {
    Check {
        name: name.into(),
        what: what.into(),
        value: ratio,
        reference: EXCITES_RATIO,
        unit: "×".into(),
        tolerance: format!("≥ {EXCITES_RATIO}"),
        source: source.into(),
        pass: ratio >= EXCITES_RATIO,
        graded: true,
    }
}

/// Internal step used by the stand-alone rail checks (the simulator's default rate).
const DT_S: f64 = 1.0 / 61_440.0;

/// The random profile's seed in [`check_scenario`].
pub const CHECK_SEED: u64 = 11;

/// A scenario for the checks: straight smooth track, constant speed, no noise.
pub fn check_scenario(
    length_m: f64,
    speed_mps: f64,
    irregularity: &str,
    defects: &str,
) -> Scenario {
    let text = format!(
        "seed = {CHECK_SEED}\nspeed_jitter = 0.0\n[vehicle]\npreset = \"metro-b\"\npayload = \"aw2\"\n\
         [track]\nlength_m = {length_m}\nirregularity = \"{irregularity}\"\n\
         [sensor]\nnoise_rms_mps2 = 0.0\n[[speed]]\nat_m = 0.0\nmps = {speed_mps}\n{defects}"
    );
    Scenario::from_toml_str(&text, "<validation>").expect("validation scenario is valid")
}

/// A group of checks run together.
pub type CheckGroup = fn() -> Vec<Check>;

/// The checks in groups, in the order `validate` prints them: a name for each group and
/// the function that runs it (the fastener ensemble takes most of the minute they need).
pub fn check_groups() -> Vec<(&'static str, CheckGroup)> {
    vec![
        ("static wheel load", || vec![static_wheel_load()]),
        ("static deflection", static_deflection),
        ("missing-fastener deflection", missing_fastener_deflection),
        ("track resonances", track_resonances),
        ("Jenkins P2 force", jenkins_checks),
        ("rail-profile defect signatures", signature_checks),
        ("fastener signatures over random profiles", || {
            fastener_signature_checks(FASTENER_ENSEMBLE_SEEDS)
        }),
        ("continuity", continuity_check),
    ]
}
