//! The asset register a track map carries: the scenario's welds and joints as landmarks
//! (`axlewatch-sim render --assets`), with entries missing or misplaced as real registers
//! have them.

use crate::scenario::DefectKind;
use crate::truth::TruthDefect;
use axlewatch_position::route::{Landmark, LandmarkKind};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How a register departs from the track.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegisterFaults {
    /// Share of assets not listed.
    pub missing: f64,
    /// Share listed 2–10 m (either way) from where they are.
    pub misplaced: f64,
}

/// The welds and joints among `defects` (a joint squat sits on a joint), one entry per
/// asset, with `faults` drawn from `seed`.
pub fn register(defects: &[TruthDefect], faults: RegisterFaults, seed: u64) -> Vec<Landmark> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7265_6769_7374_6572);
    let mut out: Vec<Landmark> = Vec::new();
    for d in defects {
        let kind = match d.kind {
            DefectKind::Weld => LandmarkKind::Weld,
            DefectKind::Joint | DefectKind::JointSquat => LandmarkKind::Joint,
            _ => continue,
        };
        let at_m = 0.5 * (d.start_m + d.end_m);
        // One asset under both rails: a joint listed for each rail's defect is one joint.
        if out
            .iter()
            .any(|l| l.kind == kind && (l.route_chainage_m - at_m).abs() < 1.0)
        {
            continue;
        }
        // Both draws for every asset, so one share does not change the other's picks.
        let (drop, shift, off_m, sign) = (
            rng.random::<f64>(),
            rng.random::<f64>(),
            rng.random_range(2.0..10.0),
            rng.random::<bool>(),
        );
        if drop < faults.missing {
            continue;
        }
        let off_m = if shift < faults.misplaced {
            if sign {
                off_m
            } else {
                -off_m
            }
        } else {
            0.0
        };
        out.push(Landmark {
            kind,
            route_chainage_m: (at_m + off_m).max(0.0),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::RailSide;

    fn defect(kind: DefectKind, at_m: f64, rail: RailSide) -> TruthDefect {
        TruthDefect {
            kind,
            tss: 1,
            rail,
            start_m: at_m - 0.2,
            end_m: at_m + 0.2,
            lat: 0.0,
            lon: 0.0,
            depth_mm: None,
        }
    }

    #[test]
    fn welds_and_joints_are_listed_once_and_faults_are_as_asked() {
        let mut defects = vec![
            defect(DefectKind::Squat, 50.0, RailSide::Left),
            defect(DefectKind::Joint, 100.0, RailSide::Left),
            defect(DefectKind::JointSquat, 100.0, RailSide::Right),
            defect(DefectKind::Weld, 300.0, RailSide::Both),
        ];
        let exact = register(
            &defects,
            RegisterFaults {
                missing: 0.0,
                misplaced: 0.0,
            },
            1,
        );
        assert_eq!(
            exact,
            [
                Landmark {
                    kind: LandmarkKind::Joint,
                    route_chainage_m: 100.0
                },
                Landmark {
                    kind: LandmarkKind::Weld,
                    route_chainage_m: 300.0
                }
            ]
        );
        defects = (0..1000)
            .map(|i| defect(DefectKind::Weld, 10.0 + 50.0 * i as f64, RailSide::Left))
            .collect();
        let faulty = register(
            &defects,
            RegisterFaults {
                missing: 0.1,
                misplaced: 0.2,
            },
            7,
        );
        let listed = faulty.len() as f64 / 1000.0;
        let off: Vec<f64> = faulty
            .iter()
            .map(|l| (l.route_chainage_m - 10.0).rem_euclid(50.0))
            .map(|r| r.min(50.0 - r))
            .collect();
        let moved = off.iter().filter(|&&o| o > 1e-9).count() as f64 / faulty.len() as f64;
        assert!((0.87..0.93).contains(&listed), "{listed}");
        assert!((0.16..0.24).contains(&moved), "{moved}");
        assert!(off.iter().all(|&o| o < 1e-9 || (2.0..10.0).contains(&o)));
    }
}
