//! Labelled training windows: random short runs, one or two defects each, rendered to CAN
//! frames and turned into windows by the daemon's own feature chain
//! ([`axlewatch::features`]), so training data and live data are computed identically.

use crate::geo::route_of_track;
use crate::render::{Renderer, SensorErrors};
use crate::scenario::{IrregularityClass, Payload, Scenario};
use axlewatch::features::{FeatureExtractor, VehicleGeometry};
use axlewatch::window::WindowRules;
use axlewatch::wps::FeatureConfig;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// What to generate.
#[derive(Debug, Clone)]
pub struct DatasetSpec {
    /// Windows wanted (balanced over the ten classes).
    pub n: usize,
    /// Seed of everything.
    pub seed: u64,
    /// Speed range.
    pub speed_mps: (f64, f64),
    /// Payloads drawn from.
    pub payloads: Vec<Payload>,
    /// Irregularity classes drawn from.
    pub irregularity: Vec<IrregularityClass>,
}

/// One generated window's description (a line of `meta.jsonl`).
#[derive(Debug, Clone, Serialize)]
pub struct WindowMeta {
    /// Track service state 1..=10.
    pub tss: u8,
    /// Scenario number within the dataset.
    pub scenario: u64,
    /// Axle 1..=4 whose accelerometer it is.
    pub axle: u8,
    /// `left` or `right`.
    pub rail: &'static str,
    /// Window start chainage.
    pub start_m: f64,
    /// Defect centre relative to the window start (None for healthy windows).
    pub defect_offset_m: Option<f64>,
    /// Speed of the run.
    pub speed_mps: f64,
    /// Payload.
    pub payload: Payload,
    /// Irregularity class.
    pub irregularity: IrregularityClass,
    /// The `[[defect]]` tables of the run, as TOML.
    pub defects: String,
}

/// Where the defects of a run lie: the middle of an 80 m run, after 20 m of run-in.
const DEFECT_ZONE_M: (f64, f64) = (30.0, 50.0);
const RUN_M: f64 = 70.0;

fn u(rng: &mut ChaCha8Rng, a: f64, b: f64) -> f64 {
    rng.random_range(a..=b)
}

/// The `[[defect]]` TOML of a run of class `tss` on `rail` at `at` m.
fn defects_for(tss: u8, at: f64, rail: &str, rng: &mut ChaCha8Rng) -> String {
    let squat = |rng: &mut ChaCha8Rng| {
        format!(
            "[[defect]]\nkind = \"squat\"\nat_m = {at:.4}\nrail = \"{rail}\"\nlength_mm = {:.1}\ndepth_mm = {:.3}\n",
            u(rng, 15.0, 70.0),
            u(rng, 0.1, 0.5)
        )
    };
    let corrugation = |rng: &mut ChaCha8Rng| {
        let (lam, d) = [(30.0, 0.1), (100.0, 0.2), (200.0, 0.3)][rng.random_range(0..3)];
        format!(
            "[[defect]]\nkind = \"corrugation\"\nat_m = {at:.4}\nrail = \"{rail}\"\nextent_m = {:.2}\nwavelength_mm = {:.1}\ndepth_mm = {:.3}\n",
            u(rng, 0.8, 3.0),
            lam * u(rng, 0.8, 1.2),
            d * u(rng, 0.5, 1.5)
        )
    };
    let joint = |rng: &mut ChaCha8Rng, kind: &str| {
        let extra = if kind == "joint_squat" {
            format!(
                "squat_length_mm = {:.1}\nsquat_depth_mm = {:.3}\n",
                u(rng, 15.0, 70.0),
                u(rng, 0.1, 0.5)
            )
        } else {
            String::new()
        };
        // A fishplated joint always has a gap and, worn, a height mismatch of the rail ends
        // (Wen, Jin & Zhang 2005) and often a battered V-shaped dip: without them a dipped
        // joint is the same profile as a low weld and no classifier can tell them apart.
        let shape = if kind == "joint" && rng.random_bool(0.5) {
            "shape = \"vee\"\n"
        } else {
            ""
        };
        format!(
            "[[defect]]\nkind = \"{kind}\"\nat_m = {at:.4}\nrail = \"{rail}\"\nlength_mm = {:.0}\ndepth_mm = {:.2}\ngap_mm = {:.1}\nstep_mm = {:.2}\n{shape}{extra}",
            u(rng, 300.0, 800.0),
            u(rng, 0.5, 3.0),
            u(rng, 3.0, 12.0),
            u(rng, -0.5, 1.0)
        )
    };
    let weld = |rng: &mut ChaCha8Rng| {
        let h = if rng.random_bool(0.5) {
            u(rng, 0.3, 1.5)
        } else {
            -u(rng, 0.3, 1.85)
        };
        format!(
            "[[defect]]\nkind = \"weld\"\nat_m = {at:.4}\nrail = \"{rail}\"\nlength_mm = {:.0}\nheight_mm = {h:.3}\n",
            u(rng, 400.0, 700.0)
        )
    };
    let fastener = |rng: &mut ChaCha8Rng| {
        let f = if rng.random_bool(0.3) {
            0.0
        } else {
            u(rng, 0.05, 0.5)
        };
        format!(
            "[[defect]]\nkind = \"fastener\"\nat_m = {at:.4}\nrail = \"{rail}\"\ncount = {}\nstiffness_factor = {f:.3}\ndamping_factor = {f:.3}\n",
            rng.random_range(1..=3)
        )
    };
    match tss {
        1 => String::new(),
        2 => squat(rng),
        3 => corrugation(rng),
        4 => joint(rng, "joint"),
        5 => joint(rng, "joint_squat"),
        6 => weld(rng),
        7 => fastener(rng),
        8 => corrugation(rng) + &fastener(rng),
        9 => squat(rng) + &fastener(rng),
        _ => joint(rng, "joint_squat") + &fastener(rng),
    }
}

/// Generates the windows of scenario number `i`: returns (features, meta) of the windows of
/// the defect's rail whose window holds the defect centre (for healthy runs: windows of the
/// defect zone), for every axle.
pub fn scenario_windows(
    spec: &DatasetSpec,
    i: u64,
    cfg: &FeatureConfig,
) -> Vec<(Vec<f32>, WindowMeta)> {
    let mut rng = ChaCha8Rng::seed_from_u64(
        spec.seed
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(i),
    );
    let tss = (i % 10) as u8 + 1;
    let rail = if rng.random_bool(0.5) {
        "left"
    } else {
        "right"
    };
    let at = u(&mut rng, DEFECT_ZONE_M.0, DEFECT_ZONE_M.1);
    let speed = u(&mut rng, spec.speed_mps.0, spec.speed_mps.1);
    let payload = spec.payloads[rng.random_range(0..spec.payloads.len())];
    let irregularity = spec.irregularity[rng.random_range(0..spec.irregularity.len())];
    let defects = defects_for(tss, at, rail, &mut rng);
    let text = format!(
        "seed = {}\n[vehicle]\npreset = \"metro-b\"\npayload = \"{}\"\n[track]\nlength_m = {RUN_M}\nirregularity = \"{}\"\n\
         [[speed]]\nat_m = 0.0\nmps = {speed:.3}\n{defects}",
        rng.random::<u32>(),
        serde_json::to_value(payload).expect("enum").as_str().expect("string"),
        serde_json::to_value(irregularity).expect("enum").as_str().expect("string"),
    );
    let sc = Scenario::from_toml_str(&text, "<dataset>").expect("generated scenarios are valid");
    let route = route_of_track(&sc.track).expect("straight route");
    let mut r = Renderer::new(&sc, route, SensorErrors::default(), "can0");
    let mut ex = FeatureExtractor::new(cfg, WindowRules::default(), VehicleGeometry::default());
    let side = if rail == "left" { 0 } else { 1 };
    let mut out = Vec::new();
    let take = |w: axlewatch::features::LocatedWindow, out: &mut Vec<(Vec<f32>, WindowMeta)>| {
        let win = &w.window;
        if win.channel as usize % 2 != side || !win.flags.usable() {
            return;
        }
        // Healthy runs: the windows over a random point of the zone, as many as a defect gets.
        if win.start_m <= at && at < win.end_m {
            out.push((
                win.features.clone(),
                WindowMeta {
                    tss,
                    scenario: i,
                    axle: win.channel / 2 + 1,
                    rail,
                    start_m: win.start_m,
                    defect_offset_m: (tss != 1).then_some(at - win.start_m),
                    speed_mps: speed,
                    payload,
                    irregularity,
                    defects: defects.clone(),
                },
            ));
        }
    };
    while let Some(rec) = r.next_record() {
        for w in ex.push(&rec) {
            take(w, &mut out);
        }
    }
    for w in ex.finish() {
        take(w, &mut out);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_class_yields_windows_holding_its_defect_deterministically() {
        let spec = DatasetSpec {
            n: 10,
            seed: 5,
            speed_mps: (15.0, 20.0),
            payloads: vec![Payload::Aw2],
            irregularity: vec![IrregularityClass::Good],
        };
        let cfg = FeatureConfig::default();
        for i in [0u64, 1, 6, 9] {
            let w = scenario_windows(&spec, i, &cfg);
            // Two overlapping windows per axle hold the defect (one when it is near a window edge).
            assert!(
                (4..=8).contains(&w.len()),
                "scenario {i}: {} windows",
                w.len()
            );
            let tss = (i % 10) as u8 + 1;
            assert!(w.iter().all(|(f, m)| m.tss == tss && f.len() == 128 * 256));
            if tss != 1 {
                assert!(w
                    .iter()
                    .all(|(_, m)| (0.0..6.4).contains(&m.defect_offset_m.unwrap())));
            }
        }
        let a = scenario_windows(&spec, 3, &cfg);
        let b = scenario_windows(&spec, 3, &cfg);
        assert_eq!(a.len(), b.len());
        assert!(a.iter().zip(&b).all(|(x, y)| x.0 == y.0));
    }
}
