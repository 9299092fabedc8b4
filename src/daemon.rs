//! What `run`, `replay` and `demo` share: settings, model, sinks, shutdown, truth scoring.

use anyhow::{Context, Result};
use axlewatch::alarm::{Alarm, Rail, Record};
use axlewatch::bus::ServiceSettings;
use axlewatch::config::Settings;
use axlewatch::journal::Journal;
use axlewatch::model::Classifier;
use axlewatch::pipeline::Sinks;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Loads the configuration, naming the file in every error.
pub fn settings(config: Option<&Path>) -> Result<Settings> {
    Ok(Settings::load(config)?)
}

/// Loads and checks the model the settings name.
pub fn classifier(s: &Settings, config: Option<&Path>) -> Result<Classifier> {
    let from = config.map_or("the defaults".to_string(), |c| c.display().to_string());
    Classifier::load_pinned(&s.model.path, s.features.as_ref(), &s.model.sha256)
        .with_context(|| format!("model.path from {from}"))
}

/// Opens the sinks: the journal (its directory is created), the JSON-lines log, iceoryx2.
pub fn sinks(s: &Settings, on_alarm: Box<dyn FnMut(&Record) + Send>) -> Result<Sinks> {
    if let Some(dir) = s
        .journal
        .path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
    {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the journal's directory {}", dir.display()))?;
    }
    let journal = Journal::open(&s.journal.path)?;
    let jsonl = if s.output.alarms_jsonl.as_os_str().is_empty() {
        None
    } else {
        let p = &s.output.alarms_jsonl;
        Some(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)
                .with_context(|| format!("cannot open the alarm log {}", p.display()))?,
        )
    };
    Ok(Sinks {
        journal,
        bus: s.iceoryx2.enabled.then(|| bus_settings(s)),
        jsonl,
        on_alarm,
        status_period_s: s.iceoryx2.status_period_s,
    })
}

/// The iceoryx2 service settings of the configuration.
pub fn bus_settings(s: &Settings) -> ServiceSettings {
    ServiceSettings {
        alarm_service: s.iceoryx2.alarm_service.clone(),
        status_service: s.iceoryx2.status_service.clone(),
        vehicle_service: s.iceoryx2.vehicle_service.clone(),
        subscriber_buffer: s.iceoryx2.subscriber_buffer,
        root_path: s.iceoryx2.root_path.clone(),
    }
}

/// A failure after the work started (the pipeline stopped part way, or an output of the
/// run could not be written whole): exit status 3, where what the user handed over being
/// wrong is 2. Its message is the error's.
#[derive(Debug)]
pub struct RunFailed(pub anyhow::Error);

impl std::fmt::Display for RunFailed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:#}", self.0)
    }
}

impl std::error::Error for RunFailed {}

/// A defect of `RUN.truth.json`.
#[derive(Debug, Clone, Deserialize)]
pub struct TruthDefect {
    /// 1..=10.
    pub tss: u8,
    /// left, right or both.
    pub rail: String,
    /// Extent.
    pub start_m: f64,
    /// Extent.
    pub end_m: f64,
    /// Latitude of the centre, WGS-84 (truth files written before it have none).
    #[serde(default)]
    pub lat: Option<f64>,
    /// Longitude of the centre.
    #[serde(default)]
    pub lon: Option<f64>,
}

/// Defects at most this long are points: an alarm's latitude/longitude error is measured
/// against their centre (an extended defect's alarm may lie anywhere along it).
const POINT_DEFECT_M: f64 = 2.0;

/// Whether a defect from `start_m` to `end_m` is a point ([`POINT_DEFECT_M`]).
pub fn is_point_defect(start_m: f64, end_m: f64) -> bool {
    end_m - start_m <= POINT_DEFECT_M
}

/// A defective wheel of `RUN.truth.json`.
#[derive(Debug, Clone, Deserialize)]
pub struct TruthWheel {
    /// The car's axle 1..=4.
    pub axle: u8,
    /// The car's side (facing its A end).
    pub rail: Rail,
    /// `wheel_flat` or `out_of_round`.
    pub defect: String,
    /// Out-of-round: harmonic order.
    #[serde(default)]
    pub order: Option<u32>,
    /// Out-of-round: radial amplitude, mm.
    #[serde(default)]
    pub amplitude_mm: Option<f64>,
    /// Flat: length, mm.
    #[serde(default)]
    pub flat_length_mm: Option<f64>,
}

/// What the simulator knows about a run (`RUN.truth.json`).
#[derive(Debug, Clone, Deserialize)]
pub struct Truth {
    /// Track length.
    pub length_m: f64,
    /// Defects.
    pub defects: Vec<TruthDefect>,
    /// Defective wheels.
    #[serde(default)]
    pub wheels: Vec<TruthWheel>,
    /// `b` when the car ran with its B end (axle 4) leading.
    #[serde(default)]
    pub leading_end: Option<String>,
    /// (time, chainage, lat, lon) of the leading axle, when the scenario recorded it.
    #[serde(default)]
    pub trajectory: Option<Vec<[f64; 4]>>,
}

/// `RUN.truth.json` beside `RUN.log`, when there is one.
pub fn truth_beside(log: &Path) -> Result<Option<Truth>> {
    let stem = log
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let path = log.with_file_name(format!("{stem}.truth.json"));
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    Ok(Some(serde_json::from_str(&text).with_context(|| {
        format!("{} is not a truth file", path.display())
    })?))
}

/// Alarms further than this from every defect on their rail are false alarms.
pub const MATCH_TOLERANCE_M: f64 = 5.0;

/// One defect on one rail, and the alarm that found it.
#[derive(Debug, Clone, Serialize)]
pub struct Finding {
    /// The defect's class.
    pub tss: u8,
    /// Its rail.
    pub rail: Rail,
    /// Its extent.
    pub start_m: f64,
    /// Its extent.
    pub end_m: f64,
    /// The nearest alarm's class, when one matched.
    pub alarm_tss: Option<u8>,
    /// Distance from the alarm's chainage to the defect's extent (0 inside), m.
    pub error_m: Option<f64>,
    /// The alarm's confidence.
    pub confidence: Option<f32>,
    /// Point defects (≤ [`POINT_DEFECT_M`]): the distance from the alarm's latitude/longitude
    /// to the defect's true centre, m.
    pub position_error_m: Option<f64>,
    /// The alarm's own 1σ for it (`position_sigma_m`).
    pub position_sigma_m: Option<f64>,
    /// The alarm's run chainage (how far into the run it was raised), m.
    pub alarm_chainage_m: Option<f64>,
    /// An extended defect's alarm: where it says the defect starts and ends, m.
    pub alarm_extent_m: Option<(f64, f64)>,
}

/// Alarms against truth.
#[derive(Debug, Clone, Serialize)]
pub struct Score {
    /// Defects (per rail) found by an alarm within the tolerance.
    pub recall: f64,
    /// Alarms that match a defect.
    pub precision: f64,
    /// Found defects whose alarm has the right class.
    pub class_accuracy: f64,
    /// Alarms matching no defect.
    pub false_alarms: u64,
    /// Alarms at a defect another alarm found already: a second alarm for one defect (the
    /// other half of a long corrugation, the other end of a fastener run).
    pub repeat_alarms: u64,
    /// Per km of defect-free track (both rails together).
    pub false_alarms_per_km: f64,
    /// 95th percentile of the localisation error of found defects, m.
    pub localisation_p95_m: Option<f64>,
    /// Every defect, rail by rail.
    pub findings: Vec<Finding>,
    /// Km of defect-free track (both rails together) the false alarms are counted over.
    pub healthy_km: f64,
    /// Indices (into the alarms scored) of the false alarms.
    #[serde(skip)]
    pub false_alarm_index: Vec<usize>,
    /// Per alarm scored: whether it lies at a defect of its class (on its rail, within
    /// the tolerance) — what its confidence claims.
    #[serde(skip)]
    pub alarm_right: Vec<bool>,
}

/// Scores alarms against truth: each defect (a `both` defect is one per rail) is found when an
/// alarm on its rail lies within [`MATCH_TOLERANCE_M`] of its extent; each alarm serves one
/// defect at most.
pub fn score(alarms: &[Alarm], truth: &Truth) -> Score {
    // One item per defect and rail; overlapping defects on a rail (a combination such as
    // a fastener defect under a squat) are one item of the combined state.
    let mut items: Vec<(TruthDefect, Rail)> = Vec::new();
    for d in &truth.defects {
        for rail in [Rail::Left, Rail::Right] {
            let on = match d.rail.as_str() {
                "both" => true,
                "left" => rail == Rail::Left,
                _ => rail == Rail::Right,
            };
            if !on {
                continue;
            }
            match items
                .iter_mut()
                .find(|(e, r)| *r == rail && e.start_m <= d.end_m && d.start_m <= e.end_m)
            {
                Some((e, _)) => {
                    e.start_m = e.start_m.min(d.start_m);
                    e.end_m = e.end_m.max(d.end_m);
                    e.tss = e.tss.max(d.tss);
                    // A combination has no single centre.
                    (e.lat, e.lon) = (None, None);
                }
                None => items.push((d.clone(), rail)),
            }
        }
    }
    let dist = |a: &Alarm, d: &TruthDefect| {
        if a.chainage_m < d.start_m {
            d.start_m - a.chainage_m
        } else if a.chainage_m > d.end_m {
            a.chainage_m - d.end_m
        } else {
            0.0
        }
    };
    let mut used = vec![false; alarms.len()];
    let mut findings = Vec::new();
    for (d, rail) in &items {
        let best = alarms
            .iter()
            .enumerate()
            .filter(|(i, a)| !used[*i] && a.rail == *rail && dist(a, d) <= MATCH_TOLERANCE_M)
            .min_by(|x, y| dist(x.1, d).total_cmp(&dist(y.1, d)));
        if let Some((i, _)) = best {
            used[i] = true;
        }
        let point = is_point_defect(d.start_m, d.end_m);
        let position_error_m = match (best, d.lat, d.lon) {
            (Some((_, a)), Some(lat), Some(lon)) if point => {
                let (mlat, mlon) = axlewatch::route::metres_per_degree(lat);
                Some(((a.lat - lat) * mlat).hypot((a.lon - lon) * mlon))
            }
            _ => None,
        };
        findings.push(Finding {
            position_error_m,
            position_sigma_m: position_error_m.and(best.map(|(_, a)| a.position_sigma_m)),
            alarm_chainage_m: best.map(|(_, a)| a.chainage_m),
            alarm_extent_m: best.and_then(|(_, a)| a.from_m.zip(a.to_m)),
            tss: d.tss,
            rail: *rail,
            start_m: d.start_m,
            end_m: d.end_m,
            alarm_tss: best.map(|(_, a)| a.tss),
            error_m: best.map(|(_, a)| dist(a, d)),
            confidence: best.map(|(_, a)| a.confidence),
        });
    }
    // Alarms near a defect already served (the other half of a long corrugation) are not
    // false: they point at a real defect.
    let false_alarm_index: Vec<usize> = alarms
        .iter()
        .enumerate()
        .filter(|(i, a)| {
            !used[*i]
                && !items
                    .iter()
                    .any(|(d, r)| *r == a.rail && dist(a, d) <= MATCH_TOLERANCE_M)
        })
        .map(|(i, _)| i)
        .collect();
    let false_alarms = false_alarm_index.len() as u64;
    let repeat_alarms = used.iter().filter(|u| !**u).count() as u64 - false_alarms;
    let alarm_right = alarms
        .iter()
        .map(|a| {
            items
                .iter()
                .any(|(d, r)| *r == a.rail && d.tss == a.tss && dist(a, d) <= MATCH_TOLERANCE_M)
        })
        .collect();
    let found: Vec<&Finding> = findings.iter().filter(|f| f.error_m.is_some()).collect();
    let mut errors: Vec<f64> = found.iter().filter_map(|f| f.error_m).collect();
    errors.sort_by(f64::total_cmp);
    let defect_km: f64 = truth
        .defects
        .iter()
        .map(|d| (d.end_m - d.start_m + 2.0 * MATCH_TOLERANCE_M) / 1000.0)
        .sum();
    let healthy_km = (truth.length_m / 1000.0 - defect_km).max(1e-3);
    Score {
        recall: found.len() as f64 / items.len().max(1) as f64,
        precision: (alarms.len() as u64 - false_alarms) as f64 / alarms.len().max(1) as f64,
        class_accuracy: found.iter().filter(|f| f.alarm_tss == Some(f.tss)).count() as f64
            / found.len().max(1) as f64,
        false_alarms,
        repeat_alarms,
        false_alarms_per_km: false_alarms as f64 / healthy_km,
        localisation_p95_m: (!errors.is_empty()).then(|| {
            errors[((errors.len() as f64 * 0.95).ceil() as usize).clamp(1, errors.len()) - 1]
        }),
        findings,
        healthy_km,
        false_alarm_index,
        alarm_right,
    }
}

/// Prints the score as a table.
pub fn print_score(s: &Score) {
    println!("defect        rail    start_m    end_m   found as   error_m  confidence");
    for f in &s.findings {
        println!(
            "TSS{:<3} {:>13} {:>10.2} {:>8.2}   {:>8} {:>9} {:>11}",
            f.tss,
            format!("{:?}", f.rail).to_lowercase(),
            f.start_m,
            f.end_m,
            f.alarm_tss.map_or("missed".into(), |t| format!("TSS{t}")),
            f.error_m.map_or("-".into(), |e| format!("{e:.2}")),
            f.confidence.map_or("-".into(), |c| format!("{c:.2}")),
        );
    }
    println!(
        "recall {:.1}%  precision {:.1}%  class accuracy {:.1}%  false alarms {} ({:.2}/km)  localisation p95 {}",
        100.0 * s.recall,
        100.0 * s.precision,
        100.0 * s.class_accuracy,
        s.false_alarms,
        s.false_alarms_per_km,
        s.localisation_p95_m
            .map_or("-".into(), |e| format!("{e:.2} m"))
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn alarm(rail: Rail, at: f64, tss: u8) -> Alarm {
        Alarm {
            id: format!("{at}"),
            time_utc: String::new(),
            time_s: 0.0,
            chainage_m: at,
            lat: 0.0,
            lon: 0.0,
            position_sigma_m: 0.0,
            route_chainage_m: None,
            route_rail: None,
            from_m: None,
            to_m: None,
            route_from_m: None,
            route_to_m: None,
            severity_db: Some(12.0),
            line: None,
            track: None,
            km: None,
            revision: 0,
            speed_mps: 0.0,
            rail,
            axles: vec![1],
            tss,
            class: String::new(),
            confidence: 0.9,
            probabilities: [0.0; 10],
            confirmations: 1,
            model: String::new(),
            evidence: Vec::new(),
        }
    }

    #[test]
    fn scoring_counts_found_missed_and_false() {
        let truth = Truth {
            length_m: 2000.0,
            leading_end: None,
            trajectory: None,
            wheels: Vec::new(),
            defects: vec![
                TruthDefect {
                    tss: 2,
                    rail: "left".into(),
                    start_m: 100.0,
                    end_m: 100.03,
                    lat: None,
                    lon: None,
                },
                TruthDefect {
                    tss: 3,
                    rail: "both".into(),
                    start_m: 500.0,
                    end_m: 506.0,
                    lat: None,
                    lon: None,
                },
            ],
        };
        let alarms = vec![
            alarm(Rail::Left, 100.5, 2),
            alarm(Rail::Right, 503.0, 8),
            alarm(Rail::Right, 505.0, 3),
            alarm(Rail::Left, 1500.0, 6),
            alarm(Rail::Right, 100.0, 2),
        ];
        let s = score(&alarms, &truth);
        // Found: left squat, right corrugation; missed: left corrugation.
        assert!((s.recall - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(s.false_alarms, 2);
        assert_eq!(s.false_alarm_index, vec![3, 4]);
        // The corrugation's second alarm on the right rail is neither a find nor false.
        assert_eq!(s.repeat_alarms, 1);
        assert!((s.precision - 3.0 / 5.0).abs() < 1e-12);
        assert!((s.class_accuracy - 0.5).abs() < 1e-12);
        let e: Vec<Option<f64>> = s.findings.iter().map(|f| f.error_m).collect();
        assert!((e[0].unwrap() - 0.47).abs() < 1e-9);
        assert_eq!(e[1], None);
        assert_eq!(e[2], Some(0.0));
        assert!((s.localisation_p95_m.unwrap() - 0.47).abs() < 1e-9);
    }
}
