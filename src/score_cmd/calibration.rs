//! Whether a published alarm confidence means what it says: the reliability bins.

use serde::Serialize;

/// One bin of the alarms' reliability: alarms whose confidence fell in `[from, to)`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ReliabilityBin {
    pub from: f64,
    pub to: f64,
    pub alarms: u64,
    /// Mean published confidence.
    pub confidence: f64,
    /// Share at a defect of the class they name.
    pub right: f64,
}

/// Whether the published confidence means what it says: alarms binned by confidence, each
/// bin's share of right alarms against its mean confidence.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct AlarmCalibration {
    /// Track alarms scored.
    pub alarms: u64,
    /// Expected calibration error: the bins' |right − confidence|, weighted by their alarms.
    pub ece: Option<f64>,
    pub bins: Vec<ReliabilityBin>,
}

/// Reliability bins of width 0.1.
pub fn alarm_calibration(scored: &[(f32, bool)]) -> AlarmCalibration {
    let mut bins = Vec::new();
    let mut ece = 0.0;
    for k in 0..10 {
        let (from, to) = (k as f64 / 10.0, (k + 1) as f64 / 10.0);
        let inside: Vec<&(f32, bool)> = scored
            .iter()
            .filter(|(c, _)| {
                let c = *c as f64;
                c >= from && (c < to || (k == 9 && c <= 1.0))
            })
            .collect();
        if inside.is_empty() {
            continue;
        }
        let n = inside.len() as f64;
        let confidence = inside.iter().map(|(c, _)| *c as f64).sum::<f64>() / n;
        let right = inside.iter().filter(|(_, r)| *r).count() as f64 / n;
        ece += n * (right - confidence).abs();
        bins.push(ReliabilityBin {
            from,
            to,
            alarms: inside.len() as u64,
            confidence,
            right,
        });
    }
    AlarmCalibration {
        alarms: scored.len() as u64,
        ece: (!scored.is_empty()).then(|| ece / scored.len() as f64),
        bins,
    }
}
