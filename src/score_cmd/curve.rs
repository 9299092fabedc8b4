//! The operating curve: each class's recall and false alarms per km as its alarm confidence
//! threshold rises, and the thresholds `--choose` picks from it on development routes.

use super::{pool, Run};
use crate::daemon::score;
use serde::Serialize;

/// Thresholds the operating curve and `--choose` try.
pub const THRESHOLDS: [f64; 15] = [
    0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.92, 0.94, 0.95, 0.96, 0.97, 0.98, 0.99, 0.995, 0.999,
];

/// One point of a class's operating curve.
#[derive(Debug, Clone, Serialize)]
pub struct CurvePoint {
    /// 1..=10: the class whose alarms the threshold applies to.
    pub tss: u8,
    /// Its alarm confidence threshold (the other classes' at 0).
    pub threshold: f64,
    /// Sites of that class found.
    pub class_found: u64,
    /// Sites found, all classes.
    pub found: u64,
    /// Recall, all classes.
    pub recall: f64,
    /// False alarms of that class.
    pub class_false_alarms: u64,
    /// False alarms per km, all classes.
    pub false_alarms_per_km: f64,
}

/// `runs` with the track alarms below their class's threshold dropped.
pub(super) fn filtered(runs: &[Run], thresholds: &[f64; 10]) -> Vec<Run> {
    runs.iter()
        .map(|(t, track, v)| {
            let kept = track
                .iter()
                .filter(|a| a.confidence as f64 >= thresholds[(a.tss.clamp(1, 10) - 1) as usize])
                .cloned()
                .collect();
            (t.clone(), kept, v.clone())
        })
        .collect()
}

fn class_false_alarms(runs: &[Run], tss: u8) -> u64 {
    runs.iter()
        .map(|(t, track, _)| {
            let s = score(track, t);
            s.false_alarm_index
                .iter()
                .filter(|&&i| track[i].tss == tss)
                .count() as u64
        })
        .sum()
}

/// Every class's operating curve over [`THRESHOLDS`].
pub fn curve(runs: &[Run]) -> Vec<CurvePoint> {
    let mut out = Vec::new();
    for tss in 2..=10u8 {
        for &t in &THRESHOLDS {
            let mut th = [0.0; 10];
            th[(tss - 1) as usize] = t;
            let f = filtered(runs, &th);
            let p = pool(&f);
            out.push(CurvePoint {
                tss,
                threshold: t,
                class_found: p
                    .classes
                    .iter()
                    .find(|c| c.tss == tss)
                    .map_or(0, |c| c.found),
                found: p.found,
                recall: p.recall,
                class_false_alarms: class_false_alarms(&f, tss),
                false_alarms_per_km: p.false_alarms_per_km,
            });
        }
    }
    out
}

/// Per class, the highest threshold of the curve that finds as many sites as no threshold.
pub fn choose(runs: &[Run], curve: &[CurvePoint]) -> [f64; 10] {
    let base = pool(runs).found;
    let mut th = [0.0; 10];
    for tss in 2..=10u8 {
        th[(tss - 1) as usize] = curve
            .iter()
            .filter(|c| c.tss == tss && c.found >= base)
            .map(|c| c.threshold)
            .fold(0.0, f64::max);
    }
    th
}
