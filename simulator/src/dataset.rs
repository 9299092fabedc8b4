//! Labelled training windows: random short runs of several defect sites each (every site
//! its own class, rail and defect sizes), rendered to CAN frames and turned into windows by
//! the daemon's own feature chain ([`axlewatch_signal::features`]), so training data and live data
//! are computed identically.
//!
//! Why several sites per run and few windows per site: the windows of one site (four axles,
//! two overlapping hops) are near copies of each other, so a dataset of one site per run
//! held ~8 times fewer independent examples than windows; the model trained on 18 000 such
//! windows scored 99% on them and 87% on other runs' windows. Sites share a run's run-in,
//! speed, payload and irregularity, which makes each independent example ~3 times cheaper.

use crate::geo::route_of_track;
use crate::render::{Renderer, SensorErrors};
use crate::scenario::{IrregularityClass, Payload, Scenario};
use axlewatch_signal::features::{FeatureExtractor, VehicleGeometry};
use axlewatch_signal::window::WindowRules;
use axlewatch_signal::wps::FeatureConfig;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// What to generate.
#[derive(Debug, Clone)]
pub struct DatasetSpec {
    /// Windows wanted (balanced over `classes`).
    pub n: usize,
    /// The track service states (1..=10) the sites cycle through: all ten for a balanced
    /// set, a few to add examples of the classes a model misses.
    pub classes: Vec<u8>,
    /// Seed of everything.
    pub seed: u64,
    /// Speed range.
    pub speed_mps: (f64, f64),
    /// Payloads drawn from.
    pub payloads: Vec<Payload>,
    /// Irregularity classes drawn from.
    pub irregularity: Vec<IrregularityClass>,
    /// At most this many windows kept per defect site (drawn at random among the site's
    /// windows, which are the four axles' one or two windows holding the defect centre).
    pub windows_per_site: usize,
}

/// One generated window's description (a line of `meta.jsonl`).
#[derive(Debug, Clone, Serialize)]
pub struct WindowMeta {
    /// Track service state 1..=10.
    pub tss: u8,
    /// Scenario (run) number within the dataset.
    pub scenario: u64,
    /// Defect site number within the run (0..SITES_PER_RUN).
    pub site: u8,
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

/// Defect sites per run.
pub const SITES_PER_RUN: u64 = 5;
/// Nominal centre of the first site (after the run-in), the spacing of the sites and how far
/// a centre is drawn from its nominal place. With a 6.4 m window, centres at least 9 m apart
/// and defects at most 3 m long, no window holding one site's centre reaches another's defect.
const FIRST_SITE_M: f64 = 30.0;
const SITE_SPACING_M: f64 = 13.0;
const SITE_JITTER_M: f64 = 2.0;
/// Run length: the last site's furthest centre plus 20 m, so the last axle's windows over it
/// are complete.
const RUN_M: f64 =
    FIRST_SITE_M + (SITES_PER_RUN - 1) as f64 * SITE_SPACING_M + SITE_JITTER_M + 20.0;

fn u(rng: &mut ChaCha8Rng, a: f64, b: f64) -> f64 {
    rng.random_range(a..=b)
}

/// The `[[defect]]` TOML of a site of class `tss` on `rail` at `at` m, its sizes drawn from
/// the dataset's severity ranges (TSS1: nothing).
pub fn defects_for(tss: u8, at: f64, rail: &str, rng: &mut ChaCha8Rng) -> String {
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

/// The class of site `k` of run `i`: consecutive sites cycle through `classes`, so any
/// whole number of rounds is balanced.
pub fn site_tss(classes: &[u8], i: u64, k: u64) -> u8 {
    classes[((i * SITES_PER_RUN + k) % classes.len() as u64) as usize]
}

/// One defect site of a run.
struct Site {
    tss: u8,
    rail: &'static str,
    at_m: f64,
    defects: String,
}

/// Generates the windows of run number `i`: for each of its [`SITES_PER_RUN`] sites, up to
/// `windows_per_site` of the windows of the site's rail that hold the site's centre (for
/// healthy sites: the windows over a random point), taken over every axle.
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
    let speed = u(&mut rng, spec.speed_mps.0, spec.speed_mps.1);
    let payload = spec.payloads[rng.random_range(0..spec.payloads.len())];
    let irregularity = spec.irregularity[rng.random_range(0..spec.irregularity.len())];
    let sites: Vec<Site> = (0..SITES_PER_RUN)
        .map(|k| {
            let tss = site_tss(&spec.classes, i, k);
            let rail = if rng.random_bool(0.5) {
                "left"
            } else {
                "right"
            };
            let nominal = FIRST_SITE_M + k as f64 * SITE_SPACING_M;
            let at_m = u(&mut rng, nominal - SITE_JITTER_M, nominal + SITE_JITTER_M);
            let defects = defects_for(tss, at_m, rail, &mut rng);
            Site {
                tss,
                rail,
                at_m,
                defects,
            }
        })
        .collect();
    let all_defects: String = sites.iter().map(|s| s.defects.as_str()).collect();
    let text = format!(
        "seed = {}\n[vehicle]\npreset = \"metro-b\"\npayload = \"{}\"\n[track]\nlength_m = {RUN_M}\nirregularity = \"{}\"\n\
         [[speed]]\nat_m = 0.0\nmps = {speed:.3}\n{all_defects}",
        rng.random::<u32>(),
        serde_json::to_value(payload).expect("enum").as_str().expect("string"),
        serde_json::to_value(irregularity).expect("enum").as_str().expect("string"),
    );
    let sc = Scenario::from_toml_str(&text, "<dataset>").expect("generated scenarios are valid");
    let route = route_of_track(&sc.track).expect("straight route");
    let mut r = Renderer::new(&sc, route, SensorErrors::default(), "can0");
    let mut ex = FeatureExtractor::new(cfg, WindowRules::default(), VehicleGeometry::default());
    let mut per_site: Vec<Vec<(Vec<f32>, WindowMeta)>> = sites.iter().map(|_| Vec::new()).collect();
    let mut take = |w: axlewatch_signal::features::LocatedWindow| {
        let win = &w.window;
        if !win.flags.usable() {
            return;
        }
        let side = if win.channel.is_multiple_of(2) {
            "left"
        } else {
            "right"
        };
        for (k, s) in sites.iter().enumerate() {
            if s.rail == side && win.start_m <= s.at_m && s.at_m < win.end_m {
                per_site[k].push((
                    win.features.clone(),
                    WindowMeta {
                        tss: s.tss,
                        scenario: i,
                        site: k as u8,
                        axle: win.channel / 2 + 1,
                        rail: s.rail,
                        start_m: win.start_m,
                        defect_offset_m: (s.tss != 1).then_some(s.at_m - win.start_m),
                        speed_mps: speed,
                        payload,
                        irregularity,
                        defects: s.defects.clone(),
                    },
                ));
            }
        }
    };
    while let Some(rec) = r.next_record() {
        for w in ex.push(&rec) {
            take(w);
        }
    }
    for w in ex.finish() {
        take(w);
    }
    let mut out = Vec::new();
    for mut ws in per_site {
        // A random subset, kept in the order the windows came.
        while ws.len() > spec.windows_per_site {
            let gone = rng.random_range(0..ws.len());
            ws.remove(gone);
        }
        out.extend(ws);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(windows_per_site: usize) -> DatasetSpec {
        DatasetSpec {
            n: 10,
            classes: (1..=10).collect(),
            seed: 5,
            speed_mps: (15.0, 20.0),
            payloads: vec![Payload::Aw2],
            irregularity: vec![IrregularityClass::Good],
            windows_per_site,
        }
    }

    #[test]
    fn each_site_yields_windows_holding_its_defect_deterministically() {
        let cfg = FeatureConfig::default();
        let spec = spec(usize::MAX);
        for i in [0u64, 1] {
            let w = scenario_windows(&spec, i, &cfg);
            for k in 0..SITES_PER_RUN {
                let site: Vec<_> = w.iter().filter(|(_, m)| m.site as u64 == k).collect();
                // Every axle has one or two windows holding the site's centre.
                assert!(
                    (4..=8).contains(&site.len()),
                    "run {i} site {k}: {} windows",
                    site.len()
                );
                let tss = site_tss(&spec.classes, i, k);
                let axles: std::collections::BTreeSet<u8> =
                    site.iter().map(|(_, m)| m.axle).collect();
                assert_eq!(axles.len(), 4, "run {i} site {k}: axles {axles:?}");
                for (f, m) in &site {
                    assert_eq!((m.tss, m.rail), (tss, site[0].1.rail));
                    assert_eq!(f.len(), 128 * 256);
                    if tss != 1 {
                        let off = m.defect_offset_m.unwrap();
                        assert!((0.0..6.4).contains(&off), "offset {off}");
                        // The site's own defect only: its tables name its centre.
                        assert!(m
                            .defects
                            .contains(&format!("at_m = {:.4}", m.start_m + off)));
                    } else {
                        assert!(m.defect_offset_m.is_none() && m.defects.is_empty());
                    }
                }
            }
        }
        let a = scenario_windows(&spec, 3, &cfg);
        let b = scenario_windows(&spec, 3, &cfg);
        assert_eq!(a.len(), b.len());
        assert!(a.iter().zip(&b).all(|(x, y)| x.0 == y.0));
    }

    #[test]
    fn sites_cycle_through_the_classes_and_windows_per_site_is_a_cap() {
        let mut counts = [0; 10];
        for i in 0..2 {
            for k in 0..SITES_PER_RUN {
                counts[site_tss(&spec(1).classes, i, k) as usize - 1] += 1;
            }
        }
        assert_eq!(counts, [1; 10]);
        // A subset cycles through its own classes only.
        let mut some = [0; 10];
        for i in 0..3 {
            for k in 0..SITES_PER_RUN {
                some[site_tss(&[2, 7, 9], i, k) as usize - 1] += 1;
            }
        }
        assert_eq!(some, [0, 5, 0, 0, 0, 0, 5, 0, 5, 0]);
        let w = scenario_windows(&spec(2), 4, &FeatureConfig::default());
        for k in 0..SITES_PER_RUN as u8 {
            assert_eq!(w.iter().filter(|(_, m)| m.site == k).count(), 2, "site {k}");
        }
    }
}
