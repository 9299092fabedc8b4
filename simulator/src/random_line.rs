//! Random line-like routes for the held-out benchmark (`axlewatch-sim route`).
//!
//! A model and its alarm settings are only as good as the track nobody tuned them on. One
//! seed gives one route: kilometres of track with sparse defect sites of every class (sizes
//! drawn from the training data's severity ranges, [`crate::dataset::defects_for`]), 100–500 m
//! apart, a random speed profile, payload and irregularity, and optionally a defective wheel.
//! The output is an ordinary scenario file, so every tool that takes one renders it.

use crate::dataset::defects_for;
use crate::scenario::{IrregularityClass, Payload};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt::Write;

/// First site after the start: the odometer scale and the windows settle first.
pub const RUN_IN_M: f64 = 100.0;
/// Sites are this far apart at least and at most.
pub const SITE_GAP_M: (f64, f64) = (100.0, 500.0);
/// No site within this of the end: the last axle's windows over it must complete.
pub const RUN_OUT_M: f64 = 60.0;
/// Speed range of the profile.
pub const SPEED_MPS: (f64, f64) = (8.0, 25.0);
/// Distance between speed-profile points.
pub const SPEED_STEP_M: (f64, f64) = (400.0, 1500.0);

/// A wheel defect to put on a random wheel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum WheelDefectKind {
    /// A wheel flat, 20–60 mm long.
    Flat,
    /// A harmonic out-of-roundness of order 5–20, 0.05–0.2 mm.
    OutOfRound,
}

/// What to generate.
#[derive(Debug, Clone)]
pub struct LineSpec {
    /// Seed of every choice.
    pub seed: u64,
    /// Route length.
    pub length_m: f64,
    /// Irregularity classes one is drawn from.
    pub irregularity: Vec<IrregularityClass>,
    /// Payloads one is drawn from.
    pub payloads: Vec<Payload>,
    /// Wheel defects, each on a different random wheel.
    pub wheels: Vec<WheelDefectKind>,
    /// The same track run the other way: from the far end back to the start, every site at
    /// the mirrored chainage on the mirrored rail (a joint's step faces the other way), with
    /// the forward route's map. The speed profile, payload and wheels stay the draws of the
    /// seed: it is another pass, not the same one reversed.
    pub back: bool,
    /// The end of the car that leads (a shuttle runs back with its other end first).
    pub leading_end: crate::scenario::LeadingEnd,
}

fn u(rng: &mut ChaCha8Rng, a: f64, b: f64) -> f64 {
    rng.random_range(a..=b)
}

fn name<T: serde::Serialize>(v: T) -> String {
    serde_json::to_value(v)
        .ok()
        .and_then(|v| v.as_str().map(String::from))
        .unwrap_or_default()
}

/// A joint's rail-end step seen from the other direction: the running-on end becomes the
/// running-off one.
fn mirror_steps(defects: &str) -> String {
    defects
        .lines()
        .map(|l| match l.strip_prefix("step_mm = ") {
            Some(v) => format!("step_mm = {:.2}", -v.parse::<f64>().unwrap_or(0.0)),
            None => l.to_string(),
        })
        .fold(String::new(), |acc, l| acc + &l + "\n")
}

/// The scenario TOML of a route; the same spec always gives the same text.
pub fn scenario_toml(spec: &LineSpec) -> String {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ 0x6c69_6e65_726f_7574);
    let irregularity = spec.irregularity[rng.random_range(0..spec.irregularity.len())];
    let payload = spec.payloads[rng.random_range(0..spec.payloads.len())];
    let heading = u(&mut rng, 0.0, 360.0);
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# Random line-like route: axlewatch-sim route --seed {} --km {}",
        spec.seed,
        spec.length_m / 1000.0
    );
    let _ = writeln!(t, "seed = {}", rng.random::<u32>());
    let _ = writeln!(
        t,
        "[vehicle]\npreset = \"metro-b\"\npayload = \"{}\"",
        name(payload)
    );
    if spec.leading_end != crate::scenario::LeadingEnd::A {
        let _ = writeln!(t, "leading_end = \"{}\"", name(spec.leading_end));
    }
    let _ = writeln!(
        t,
        "[track]\nlength_m = {:.1}\nirregularity = \"{}\"",
        spec.length_m,
        name(irregularity)
    );
    // As written: the forward route is the one the file describes.
    let heading: f64 = format!("{heading:.2}").parse().expect("a number");
    if spec.back {
        // Along the forward route from its far end, the bearing back to its origin as the
        // chord is measured (metres per degree at its mid-latitude): the same line, not one
        // beside it.
        let origin = crate::scenario::default_origin();
        let end =
            crate::geo::Route::straight(origin, heading, spec.length_m).position(spec.length_m);
        let (mlat, mlon) = crate::geo::metres_per_degree(0.5 * (origin.lat + end.lat));
        let back = ((origin.lon - end.lon) * mlon)
            .atan2((origin.lat - end.lat) * mlat)
            .to_degrees()
            .rem_euclid(360.0);
        let _ = writeln!(
            t,
            "heading_deg = {back:.9}\norigin = {{ lat = {:.10}, lon = {:.10} }}",
            end.lat, end.lon
        );
    } else {
        let _ = writeln!(t, "heading_deg = {heading:.2}");
    }
    let mut at = 0.0;
    while at < spec.length_m {
        let mps = u(&mut rng, SPEED_MPS.0, SPEED_MPS.1);
        let _ = writeln!(t, "[[speed]]\nat_m = {at:.1}\nmps = {mps:.2}");
        at += u(&mut rng, SPEED_STEP_M.0, SPEED_STEP_M.1);
    }
    // Classes in shuffled rounds of TSS2..TSS10, so every stretch of nine sites has them all.
    let mut round: Vec<u8> = Vec::new();
    let mut sites = Vec::new();
    let mut at = RUN_IN_M + u(&mut rng, 0.0, SITE_GAP_M.0);
    while at < spec.length_m - RUN_OUT_M {
        if round.is_empty() {
            round = (2..=10).collect();
        }
        let tss = round.swap_remove(rng.random_range(0..round.len()));
        let rail = if rng.random_bool(0.5) {
            "left"
        } else {
            "right"
        };
        sites.push(if spec.back {
            let other = if rail == "left" { "right" } else { "left" };
            mirror_steps(&defects_for(tss, spec.length_m - at, other, &mut rng))
        } else {
            defects_for(tss, at, rail, &mut rng)
        });
        at += u(&mut rng, SITE_GAP_M.0, SITE_GAP_M.1);
    }
    if spec.back {
        sites.reverse();
    }
    for site in sites {
        t.push_str(&site);
    }
    let mut wheels: Vec<(u32, &str)> = Vec::new();
    for kind in &spec.wheels {
        let (axle, side) = loop {
            let w = (
                rng.random_range(1..=4u32),
                if rng.random_bool(0.5) {
                    "left"
                } else {
                    "right"
                },
            );
            if !wheels.contains(&w) || wheels.len() >= 8 {
                break w;
            }
        };
        wheels.push((axle, side));
        let _ = writeln!(t, "[[wheel]]\naxle = {axle}\nrail = \"{side}\"");
        match kind {
            WheelDefectKind::Flat => {
                let _ = writeln!(t, "flat_length_mm = {:.1}", u(&mut rng, 20.0, 60.0));
            }
            WheelDefectKind::OutOfRound => {
                let _ = writeln!(
                    t,
                    "oor_order = {}\noor_amplitude_mm = {:.3}",
                    rng.random_range(5..=20u32),
                    u(&mut rng, 0.05, 0.2)
                );
            }
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    fn spec(seed: u64, wheels: Vec<WheelDefectKind>) -> LineSpec {
        LineSpec {
            seed,
            length_m: 10_000.0,
            irregularity: vec![IrregularityClass::Good, IrregularityClass::Fair],
            payloads: vec![Payload::Aw0, Payload::Aw1, Payload::Aw2, Payload::Aw3],
            wheels,
            back: false,
            leading_end: Default::default(),
        }
    }

    #[test]
    fn a_route_is_valid_deterministic_and_has_every_class_sparsely() {
        let text = scenario_toml(&spec(7, vec![]));
        assert_eq!(text, scenario_toml(&spec(7, vec![])));
        assert_ne!(text, scenario_toml(&spec(8, vec![])));
        let s = Scenario::from_toml_str(&text, "route").unwrap();
        assert_eq!(s.track.length_m, 10_000.0);
        let route = crate::geo::route_of_track(&s.track).unwrap();
        let truth = crate::truth::Truth::of(&s, &route);
        let mut classes: Vec<u8> = truth.defects.iter().map(|d| d.tss).collect();
        classes.sort();
        classes.dedup();
        assert_eq!(classes, (2..=10).collect::<Vec<u8>>());
        // Sites (a combination is two defects at one place) 100-500 m apart.
        let mut centres: Vec<f64> = s.defect.iter().map(|d| d.at_m()).collect();
        centres.dedup();
        assert!(centres.len() >= 10_000 / 500 - 1, "{} sites", centres.len());
        for w in centres.windows(2) {
            assert!((99.9..=500.1).contains(&(w[1] - w[0])), "{w:?}");
        }
        assert!(centres[0] >= RUN_IN_M);
        assert!(*centres.last().unwrap() <= 10_000.0 - RUN_OUT_M);
        for p in &s.speed {
            assert!((SPEED_MPS.0..=SPEED_MPS.1).contains(&p.mps));
        }
        assert!(s.speed.len() >= 6, "a varying profile");
        assert!(s.wheel.is_empty());
    }

    #[test]
    fn wheel_defects_go_on_distinct_wheels() {
        let text = scenario_toml(&spec(
            3,
            vec![WheelDefectKind::Flat, WheelDefectKind::OutOfRound],
        ));
        let s = Scenario::from_toml_str(&text, "route").unwrap();
        assert_eq!(s.wheel.len(), 2);
        assert!(s.wheel[0].flat_length_mm >= 20.0 && s.wheel[0].oor_amplitude_mm == 0.0);
        assert!(s.wheel[1].flat_length_mm == 0.0 && s.wheel[1].oor_amplitude_mm >= 0.05);
        assert!((s.wheel[0].axle, s.wheel[0].rail) != (s.wheel[1].axle, s.wheel[1].rail));
    }

    #[test]
    fn the_way_back_has_every_site_at_the_mirrored_place_and_rail() {
        let fwd = spec(11, vec![]);
        let back = LineSpec {
            back: true,
            ..fwd.clone()
        };
        let a = Scenario::from_toml_str(&scenario_toml(&fwd), "fwd").unwrap();
        let b = Scenario::from_toml_str(&scenario_toml(&back), "back").unwrap();
        let (ra, rb) = (
            crate::geo::route_of_track(&a.track).unwrap(),
            crate::geo::route_of_track(&b.track).unwrap(),
        );
        let (ta, tb) = (
            crate::truth::Truth::of(&a, &ra),
            crate::truth::Truth::of(&b, &rb),
        );
        assert_eq!(ta.defects.len(), tb.defects.len());
        let l = a.track.length_m;
        for d in &ta.defects {
            let mirrored = tb.defects.iter().find(|e| {
                e.kind == d.kind
                    && ((e.start_m + e.end_m) - (2.0 * l - d.start_m - d.end_m)).abs() < 1e-3
            });
            let e = mirrored.unwrap_or_else(|| panic!("no mirror of {d:?}"));
            let flipped = match d.rail {
                crate::scenario::RailSide::Left => crate::scenario::RailSide::Right,
                crate::scenario::RailSide::Right => crate::scenario::RailSide::Left,
                both => both,
            };
            assert_eq!(e.rail, flipped);
            // The same place on the earth, both ways.
            let (mlat, mlon) = crate::geo::metres_per_degree(d.lat);
            let off = ((e.lat - d.lat) * mlat).hypot((e.lon - d.lon) * mlon);
            assert!(off < 0.01, "{off} m apart: {d:?} {e:?}");
        }
    }
}
