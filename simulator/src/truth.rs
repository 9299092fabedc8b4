//! Ground truth of a run: every defect with its track service state and position.

use crate::geo::Route;
use crate::scenario::{DefectKind, DefectSpec, RailSide, Scenario};
use serde::Serialize;

/// One defect as written to `truth.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TruthDefect {
    /// Scenario kind.
    pub kind: DefectKind,
    /// Track service state of the location (1..=10), combinations included.
    pub tss: u8,
    /// Rail(s).
    pub rail: RailSide,
    /// Start chainage.
    pub start_m: f64,
    /// End chainage.
    pub end_m: f64,
    /// Latitude of the centre.
    pub lat: f64,
    /// Longitude of the centre.
    pub lon: f64,
    /// The depth that a `[[growth]]` changes, as simulated (squats, corrugation, joint dips,
    /// a joint squat's squat).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub depth_mm: Option<f64>,
}

/// A defective wheel as written to `truth.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TruthWheel {
    /// The car's axle 1..=4 (axle 1 at its A end).
    pub axle: u32,
    /// `left` or `right`: the car's side, facing its A end.
    pub rail: RailSide,
    /// `wheel_flat` or `out_of_round` (a wheel with both is listed twice).
    pub defect: &'static str,
    /// Flat length, for a flat.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub flat_length_mm: Option<f64>,
    /// Harmonic order, for an out-of-round wheel.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub order: Option<u32>,
    /// Radial amplitude, for an out-of-round wheel.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub amplitude_mm: Option<f64>,
}

/// The whole truth file.
#[derive(Debug, Clone, Serialize)]
pub struct Truth {
    /// Scenario seed.
    pub seed: u64,
    /// The track's seed (the scenario's unless `track.seed` is given).
    pub track_seed: u64,
    /// Unix seconds of the run's start (`date`).
    pub start_unix_s: u64,
    /// Track length.
    pub length_m: f64,
    /// Fastener spacing.
    pub fastener_spacing_m: f64,
    /// Defects in chainage order.
    pub defects: Vec<TruthDefect>,
    /// Defective wheels: they travel with the car, at every chainage.
    pub wheels: Vec<TruthWheel>,
    /// The end of the car that led (`b`: the car's left ran on the right rail).
    pub leading_end: crate::scenario::LeadingEnd,
    /// Which way the run went along its track (`decreasing`: the defects' chainages here are
    /// the run's, `track.length_m` minus the track's).
    pub direction: crate::scenario::Direction,
    /// Rendered runs only: the true motion of the leading axle every 0.1 s as
    /// `[unix time s, chainage m, lat, lon]`, in the log's clock.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trajectory: Option<Vec<[f64; 4]>>,
}

/// Track service state of a lone defect kind.
pub fn single_tss(kind: DefectKind) -> u8 {
    match kind {
        DefectKind::Squat => 2,
        DefectKind::Corrugation => 3,
        DefectKind::Joint => 4,
        DefectKind::JointSquat => 5,
        DefectKind::Weld => 6,
        DefectKind::Fastener => 7,
    }
}

/// Track service state of a defect that overlaps a fastener defect (TSS8..10). Combinations
/// the study does not name keep the rail defect's own state.
pub fn combined_tss(kind: DefectKind) -> u8 {
    match kind {
        DefectKind::Corrugation => 8,
        DefectKind::Squat => 9,
        DefectKind::JointSquat => 10,
        other => single_tss(other),
    }
}

fn rails_overlap(a: RailSide, b: RailSide) -> bool {
    (0..2).any(|r| a.covers(r) && b.covers(r))
}

impl Truth {
    /// Truth of a validated scenario.
    pub fn of(s: &Scenario, route: &Route) -> Truth {
        let sp = s.track.fastener_spacing_m;
        let extent = |d: &DefectSpec| {
            let h = d.half_extent_m(sp);
            (d.at_m() - h, d.at_m() + h)
        };
        let mut defects: Vec<TruthDefect> = s
            .defect
            .iter()
            .map(|d| {
                let (a, b) = extent(d);
                let overlaps = |kind_is_fastener: bool| {
                    s.defect.iter().any(|o| {
                        let (oa, ob) = extent(o);
                        !std::ptr::eq(o, d)
                            && (o.kind() == DefectKind::Fastener) == kind_is_fastener
                            && rails_overlap(o.rail(), d.rail())
                            && oa <= b
                            && a <= ob
                    })
                };
                let tss = match d.kind() {
                    DefectKind::Fastener => s
                        .defect
                        .iter()
                        .filter(|o| o.kind() != DefectKind::Fastener)
                        .filter(|o| {
                            let (oa, ob) = extent(o);
                            rails_overlap(o.rail(), d.rail()) && oa <= b && a <= ob
                        })
                        .map(|o| combined_tss(o.kind()))
                        .find(|&t| t >= 8)
                        .unwrap_or(7),
                    k if overlaps(true) => combined_tss(k),
                    k => single_tss(k),
                };
                let c = route.position(d.at_m());
                TruthDefect {
                    kind: d.kind(),
                    tss,
                    rail: d.rail(),
                    start_m: a,
                    end_m: b,
                    lat: c.lat,
                    lon: c.lon,
                    depth_mm: d.growing_depth(),
                }
            })
            .collect();
        defects.sort_by(|x, y| x.start_m.total_cmp(&y.start_m));
        let mut wheels = Vec::new();
        for w in &s.wheel {
            if w.flat_length_mm > 0.0 {
                wheels.push(TruthWheel {
                    axle: w.axle,
                    rail: w.rail,
                    defect: "wheel_flat",
                    flat_length_mm: Some(w.flat_length_mm),
                    order: None,
                    amplitude_mm: None,
                });
            }
            if w.oor_amplitude_mm > 0.0 {
                wheels.push(TruthWheel {
                    axle: w.axle,
                    rail: w.rail,
                    defect: "out_of_round",
                    flat_length_mm: None,
                    order: Some(w.oor_order),
                    amplitude_mm: Some(w.oor_amplitude_mm),
                });
            }
        }
        Truth {
            seed: s.seed,
            track_seed: s.track_seed(),
            start_unix_s: s.start_unix_s(),
            length_m: s.track.length_m,
            fastener_spacing_m: sp,
            defects,
            wheels,
            leading_end: s.vehicle.leading_end,
            direction: s.direction,
            trajectory: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = r#"
seed = 1
[vehicle]
preset = "metro-b"
[track]
length_m = 200.0
[[speed]]
at_m = 0.0
mps = 15.0
"#;

    #[test]
    fn lone_and_combined_states() {
        let text = format!(
            "{BASE}
[[defect]]
kind = \"squat\"
at_m = 50.0
rail = \"left\"
[[defect]]
kind = \"fastener\"
at_m = 50.0
rail = \"both\"
count = 1
stiffness_factor = 0.0
damping_factor = 0.0
[[defect]]
kind = \"corrugation\"
at_m = 100.0
rail = \"right\"
extent_m = 4.0
wavelength_mm = 30.0
depth_mm = 0.1
[[defect]]
kind = \"weld\"
at_m = 150.0
rail = \"left\"
height_mm = 1.0
"
        );
        let s = Scenario::from_toml_str(&text, "t").unwrap();
        let t = Truth::of(&s, &crate::geo::route_of_track(&s.track).unwrap());
        let tss: Vec<(DefectKind, u8)> = t.defects.iter().map(|d| (d.kind, d.tss)).collect();
        assert!(tss.contains(&(DefectKind::Squat, 9)), "{tss:?}");
        assert!(tss.contains(&(DefectKind::Fastener, 9)), "{tss:?}");
        assert!(tss.contains(&(DefectKind::Corrugation, 3)), "{tss:?}");
        assert!(tss.contains(&(DefectKind::Weld, 6)), "{tss:?}");
        let sq = t
            .defects
            .iter()
            .find(|d| d.kind == DefectKind::Squat)
            .unwrap();
        assert!((sq.start_m - 49.985).abs() < 1e-9 && (sq.end_m - 50.015).abs() < 1e-9);
    }
}
