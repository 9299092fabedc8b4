//! `axlewatch score TRUTH ALARMS [TRUTH ALARMS ...]`: alarms of one or many runs against
//! the simulator's truth, pooled — per-class recall, right-class share, false alarms per km
//! with a 95% interval, chainage error p95, and vehicle alarms against the defective wheels.

use crate::daemon::{score, Truth};
use anyhow::{bail, Context, Result};
use axlewatch::alarm::{Alarm, Rail, Record};
use axlewatch::wheel::VehicleAlarm;
use serde::Serialize;
use std::path::{Path, PathBuf};

mod calibration;
mod curve;
mod position;
pub use calibration::{alarm_calibration, AlarmCalibration};
use curve::filtered;
pub use curve::{choose, curve};
pub use position::{position_score, PositionScore, POSITION_AFTER_M};

/// A vehicle alarm counts as early when it came within this distance of the run's start.
pub const WHEEL_ALARM_WITHIN_M: f64 = 200.0;

/// Options of `axlewatch score`.
#[derive(clap::Args)]
pub struct ScoreArgs {
    /// Pairs of files: a run's truth (`RUN.truth.json`) and its alarms (the JSON lines of
    /// `replay --alarms`), as many pairs as runs.
    #[arg(required = true, num_args = 2.., value_names = ["TRUTH", "ALARMS"])]
    files: Vec<PathBuf>,
    /// `json`: the score as JSON instead of a table.
    #[arg(long, value_enum, default_value_t = crate::FiguresFormat::Text)]
    format: crate::FiguresFormat,
    /// Also the operating curve: for each class, recall and false alarms per km as its
    /// alarm confidence threshold rises.
    #[arg(long)]
    curve: bool,
    /// Choose per-class alarm confidence thresholds (`[alarms] min_alarm_confidence`) on
    /// these runs: for each class the highest that loses no site found without it. Run it on
    /// development routes only.
    #[arg(long)]
    choose: bool,
    /// Score as if the alarms had been raised with these per-class alarm confidence
    /// thresholds (ten values, TSS1..TSS10, as `[alarms] min_alarm_confidence`): the
    /// threshold is the alarm logic's last check, so dropping the alarms below it here gives
    /// what a replay with it gives.
    #[arg(long, value_delimiter = ',')]
    min_alarm_confidence: Option<Vec<f64>>,
}

/// One run: its truth, its track alarms and its vehicle alarms.
type Run = (Truth, Vec<Alarm>, Vec<VehicleAlarm>);

/// The `q`-quantile of `v` (nearest rank); `None` when empty.
fn quantile(mut v: Vec<f64>, q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[((v.len() as f64 * q).ceil() as usize).clamp(1, v.len()) - 1])
}

/// One class's sites.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ClassScore {
    /// 1..=10.
    pub tss: u8,
    /// Defect sites (per rail).
    pub sites: u64,
    /// Of which found by an alarm.
    pub found: u64,
    /// Of the found, with the right class.
    pub right_class: u64,
    /// found / sites.
    pub recall: f64,
}

/// One defective wheel of one run.
#[derive(Debug, Clone, Serialize)]
pub struct WheelScore {
    /// Which run (0-based pair).
    pub run: usize,
    /// Axle 1..=4.
    pub axle: u8,
    /// Side.
    pub rail: Rail,
    /// `wheel_flat` or `out_of_round`.
    pub defect: String,
    /// Whether a vehicle alarm named this wheel and defect.
    pub found: bool,
    /// Where the car's first axle was when that alarm was raised, m from the run's start.
    pub first_seen_m: Option<f64>,
    /// Track false alarms raised by that axle on that side.
    pub track_false_alarms: u64,
    /// Out-of-round: the true order and the alarm's.
    pub order: Option<[Option<u32>; 2]>,
    /// Out-of-round: the true amplitude and the alarm's estimate, mm.
    pub amplitude_mm: Option<[Option<f64>; 2]>,
    /// Flat: the true length, mm, and the alarm's impact peak, m/s².
    pub flat: Option<(Option<f64>, Option<f64>)>,
}

/// The pooled score.
#[derive(Debug, Clone, Serialize)]
pub struct Pooled {
    /// Runs scored.
    pub runs: usize,
    /// Route kilometres.
    pub km: f64,
    /// Defect sites (per rail) over all runs.
    pub sites: u64,
    /// Of which found.
    pub found: u64,
    /// found / sites.
    pub recall: f64,
    /// Of the found, the share with the right class.
    pub right_class_share: f64,
    /// Track alarms matching no defect.
    pub false_alarms: u64,
    /// Track alarms at a defect that another alarm found already (a crew sent twice).
    pub repeat_alarms: u64,
    /// Km of defect-free track (both rails together).
    pub healthy_km: f64,
    /// false_alarms / healthy_km.
    pub false_alarms_per_km: f64,
    /// Exact (Garwood) 95% interval of the rate.
    pub false_alarms_per_km_95: [f64; 2],
    /// 95th percentile of the found defects' chainage error, m.
    pub chainage_error_p95_m: Option<f64>,
    /// Positions: point defects found after the first [`POSITION_AFTER_M`] of a run.
    pub position: PositionScore,
    /// Per class.
    pub classes: Vec<ClassScore>,
    /// Defective wheels.
    pub wheels: Vec<WheelScore>,
    /// Of which found by a vehicle alarm within [`WHEEL_ALARM_WITHIN_M`].
    pub wheels_found_early: u64,
    /// Vehicle alarms naming a wheel with no such defect.
    pub false_vehicle_alarms: u64,
    /// Track false alarms raised by a defective wheel's axle on its side.
    pub track_false_alarms_from_wheels: u64,
    /// The track alarms' confidence against how often they are right.
    pub calibration: AlarmCalibration,
    /// Where corrugation starts and ends, by its alarm.
    pub extent: ExtentScore,
}

/// How well alarms give where corrugation (TSS3, and TSS8 with a fastener defect under it)
/// starts and ends: the found sites at least [`EXTENT_MIN_M`] long whose alarm gives an
/// extent.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ExtentScore {
    /// Sites graded.
    pub sites: u64,
    /// Median and 95th percentile of |alarm's start − true start|, m.
    pub start_error_m: [Option<f64>; 2],
    /// The same for the end.
    pub end_error_m: [Option<f64>; 2],
    /// Share of the sites with both ends within 0.5 m.
    pub within_half_metre: Option<f64>,
}

/// Extended defects shorter than this are not graded for extent.
pub const EXTENT_MIN_M: f64 = 1.0;

fn extent_score<'a>(findings: impl Iterator<Item = &'a crate::daemon::Finding>) -> ExtentScore {
    let (mut starts, mut ends, mut within) = (Vec::new(), Vec::new(), 0u64);
    for f in findings {
        let Some((from, to)) = f.alarm_extent_m else {
            continue;
        };
        if !matches!(f.tss, 3 | 8) || f.end_m - f.start_m < EXTENT_MIN_M {
            continue;
        }
        let (s, e) = ((from - f.start_m).abs(), (to - f.end_m).abs());
        within += u64::from(s <= 0.5 && e <= 0.5);
        starts.push(s);
        ends.push(e);
    }
    let n = starts.len() as u64;
    ExtentScore {
        sites: n,
        start_error_m: [quantile(starts.clone(), 0.5), quantile(starts, 0.95)],
        end_error_m: [quantile(ends.clone(), 0.5), quantile(ends, 0.95)],
        within_half_metre: (n > 0).then(|| within as f64 / n as f64),
    }
}

/// Reads a JSON-lines alarm file: track alarms (with or without `"target"`) and vehicle
/// alarms. Every bad line is an error naming the file and line.
pub fn read_records(path: &Path) -> Result<(Vec<Alarm>, Vec<VehicleAlarm>)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let (mut track, mut vehicle) = (Vec::new(), Vec::new());
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let value: serde_json::Value = serde_json::from_str(line)
            .with_context(|| format!("{}:{}: not JSON", path.display(), i + 1))?;
        // Records written before the target field are track alarms.
        let record = if value.get("target").is_some() {
            serde_json::from_value::<Record>(value)
        } else {
            serde_json::from_value::<Alarm>(value).map(Record::Track)
        }
        .with_context(|| format!("{}:{}: not an alarm record", path.display(), i + 1))?;
        match record {
            Record::Track(a) => track.push(a),
            Record::Vehicle(v) => vehicle.push(v),
            Record::Coverage(_) => {}
        }
    }
    Ok((latest_revisions(track), vehicle))
}

/// One alarm per id, its highest revision, in the order the ids first appeared.
pub fn latest_revisions(alarms: Vec<Alarm>) -> Vec<Alarm> {
    let mut at = std::collections::HashMap::new();
    let mut out: Vec<Alarm> = Vec::new();
    for a in alarms {
        match at.get(&a.id) {
            Some(&i) => {
                let kept: &mut Alarm = &mut out[i];
                if a.revision >= kept.revision {
                    *kept = a;
                }
            }
            None => {
                at.insert(a.id.clone(), out.len());
                out.push(a);
            }
        }
    }
    out
}

/// The exact two-sided 95% interval of a Poisson mean from `k` events (Garwood).
pub fn poisson_interval_95(k: u64) -> [f64; 2] {
    // P(X <= k; lambda), summed in log space (k up to millions).
    let cdf = |k: u64, lambda: f64| -> f64 {
        if lambda <= 0.0 {
            return 1.0;
        }
        let (mut log_term, mut sum) = (-lambda, 0.0f64);
        for i in 0..=k {
            if i > 0 {
                log_term += lambda.ln() - (i as f64).ln();
            }
            sum += log_term.exp();
        }
        sum.min(1.0)
    };
    // cdf falls with lambda: find where it crosses `p`.
    let solve = |k: u64, p: f64| {
        let (mut lo, mut hi) = (0.0, 10.0 + 3.0 * k as f64);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if cdf(k, mid) > p {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    };
    let lower = if k == 0 { 0.0 } else { solve(k - 1, 0.975) };
    [lower, solve(k, 0.025)]
}

/// Scores runs, each a truth and its track and vehicle alarms.
pub fn pool(runs: &[Run]) -> Pooled {
    let mut classes: Vec<ClassScore> = (1..=10)
        .map(|tss| ClassScore {
            tss,
            ..Default::default()
        })
        .collect();
    let (mut false_alarms, mut repeat_alarms, mut healthy_km, mut km) = (0u64, 0u64, 0.0, 0.0);
    let mut errors = Vec::new();
    let mut wheels = Vec::new();
    let mut false_vehicle_alarms = 0u64;
    let (mut all_findings, mut all_alarms) = (Vec::new(), Vec::new());
    let mut confidences = Vec::new();
    for (run, (truth, track, vehicle)) in runs.iter().enumerate() {
        let s = score(track, truth);
        confidences.extend(
            track
                .iter()
                .map(|a| a.confidence)
                .zip(s.alarm_right.iter().copied()),
        );
        all_findings.extend(s.findings.iter().cloned());
        all_alarms.extend(track.iter().map(|a| (a, truth)));
        km += truth.length_m / 1000.0;
        healthy_km += s.healthy_km;
        false_alarms += s.false_alarms;
        repeat_alarms += s.repeat_alarms;
        for f in &s.findings {
            let c = &mut classes[(f.tss.clamp(1, 10) - 1) as usize];
            c.sites += 1;
            if let Some(e) = f.error_m {
                c.found += 1;
                errors.push(e);
                c.right_class += u64::from(f.alarm_tss == Some(f.tss));
            }
        }
        for w in &truth.wheels {
            let alarm = vehicle
                .iter()
                .find(|v| v.axle == w.axle && v.rail == w.rail && v.defect.name() == w.defect);
            let first_seen_m = alarm.and_then(|v| {
                // Where the leading axle was then, by the true trajectory.
                let t = truth.trajectory.as_ref()?;
                let i = t.partition_point(|p| p[0] < v.time_s);
                t.get(i.min(t.len().saturating_sub(1))).map(|p| p[1])
            });
            // Track alarms name the rail in the direction of travel, the wheel the car's side.
            let wheel_rail = if truth.leading_end.as_deref() == Some("b") {
                w.rail.other()
            } else {
                w.rail
            };
            let track_false_alarms = s
                .false_alarm_index
                .iter()
                .filter(|&&i| track[i].rail == wheel_rail && track[i].axles.contains(&w.axle))
                .count() as u64;
            wheels.push(WheelScore {
                run,
                axle: w.axle,
                rail: w.rail,
                defect: w.defect.clone(),
                found: alarm.is_some(),
                first_seen_m,
                track_false_alarms,
                order: w.order.map(|o| [Some(o), alarm.and_then(|v| v.order)]),
                amplitude_mm: w
                    .amplitude_mm
                    .map(|a| [Some(a), alarm.and_then(|v| v.amplitude_mm)]),
                flat: w
                    .flat_length_mm
                    .map(|l| (Some(l), alarm.and_then(|v| v.impact_mps2))),
            });
        }
        false_vehicle_alarms += vehicle
            .iter()
            .filter(|v| {
                !truth
                    .wheels
                    .iter()
                    .any(|w| v.axle == w.axle && v.rail == w.rail && v.defect.name() == w.defect)
            })
            .count() as u64;
    }
    for c in &mut classes {
        c.recall = c.found as f64 / c.sites.max(1) as f64;
    }
    let sites: u64 = classes.iter().map(|c| c.sites).sum();
    let found: u64 = classes.iter().map(|c| c.found).sum();
    let right: u64 = classes.iter().map(|c| c.right_class).sum();
    let ci = poisson_interval_95(false_alarms);
    let healthy = healthy_km.max(1e-3);
    Pooled {
        runs: runs.len(),
        km,
        sites,
        found,
        recall: found as f64 / sites.max(1) as f64,
        right_class_share: right as f64 / found.max(1) as f64,
        false_alarms,
        repeat_alarms,
        healthy_km,
        false_alarms_per_km: false_alarms as f64 / healthy,
        false_alarms_per_km_95: [ci[0] / healthy, ci[1] / healthy],
        chainage_error_p95_m: quantile(errors, 0.95),
        position: position_score(all_findings.iter(), all_alarms.into_iter()),
        wheels_found_early: wheels
            .iter()
            .filter(|w| w.first_seen_m.is_some_and(|m| m <= WHEEL_ALARM_WITHIN_M))
            .count() as u64,
        track_false_alarms_from_wheels: wheels.iter().map(|w| w.track_false_alarms).sum(),
        classes: classes.into_iter().filter(|c| c.sites > 0).collect(),
        wheels,
        false_vehicle_alarms,
        calibration: alarm_calibration(&confidences),
        extent: extent_score(all_findings.iter()),
    }
}

/// Prints the pooled score as tables.
pub fn print(p: &Pooled) {
    println!(
        "{} runs, {:.1} km ({:.1} km of defect-free track, both rails together)",
        p.runs, p.km, p.healthy_km
    );
    println!("class   sites  found  right class  recall");
    for c in &p.classes {
        println!(
            "TSS{:<3} {:>6} {:>6} {:>12} {:>7.1}%",
            c.tss,
            c.sites,
            c.found,
            c.right_class,
            100.0 * c.recall
        );
    }
    println!(
        "recall {:.1}% ({} of {})  right class {:.1}% of the found  false alarms {} = {:.3}/km (95%: {:.3}..{:.3})  chainage error p95 {}",
        100.0 * p.recall,
        p.found,
        p.sites,
        100.0 * p.right_class_share,
        p.false_alarms,
        p.false_alarms_per_km,
        p.false_alarms_per_km_95[0],
        p.false_alarms_per_km_95[1],
        p.chainage_error_p95_m
            .map_or("-".into(), |e| format!("{e:.2} m"))
    );
    println!(
        "second alarms at a defect already found: {} ({:.1}% of the found)",
        p.repeat_alarms,
        100.0 * p.repeat_alarms as f64 / p.found.max(1) as f64
    );
    if let Some(ece) = p.calibration.ece {
        let bins: Vec<String> = p
            .calibration
            .bins
            .iter()
            .map(|b| {
                format!(
                    "{:.1}–{:.1}: {} at {:.2}, {:.0}% right",
                    b.from,
                    b.to,
                    b.alarms,
                    b.confidence,
                    100.0 * b.right
                )
            })
            .collect();
        println!(
            "confidence of the {} track alarms against how often they are right: ECE {ece:.3} ({})",
            p.calibration.alarms,
            bins.join("; ")
        );
    }
    let q = &p.position;
    let m = |v: Option<f64>| v.map_or("-".into(), |x| format!("{x:.2} m"));
    let pct = |v: Option<f64>| v.map_or("-".into(), |x| format!("{:.1}%", 100.0 * x));
    let x = &p.extent;
    if x.sites > 0 {
        println!(
            "extent of {} corrugation sites found (≥ {EXTENT_MIN_M:.0} m long): start error p50 {}, p95 {}; end error p50 {}, p95 {}; {} with both ends within 0.5 m",
            x.sites,
            m(x.start_error_m[0]),
            m(x.start_error_m[1]),
            m(x.end_error_m[0]),
            m(x.end_error_m[1]),
            pct(x.within_half_metre)
        );
    }
    if q.placed_alarms > 0 {
        println!(
            "placement on the map of {} track alarms after the first {POSITION_AFTER_M:.0} m: error p95 {}, max {}; {} within 2σ of its part of σ (p50 {})",
            q.placed_alarms,
            m(q.placement_error_p95_m),
            m(q.placement_error_max_m),
            pct(q.placement_within_2_sigma),
            m(q.sigma_p50_m),
        );
    }
    if q.point_defects > 0 {
        println!(
            "lat/lon against the {} point defects found after the first {POSITION_AFTER_M:.0} m (localisation included): error p50 {}, p95 {}, max {}; {} within 2σ",
            q.point_defects,
            m(q.error_p50_m),
            m(q.error_p95_m),
            m(q.error_max_m),
            pct(q.within_2_sigma),
        );
    }
    if !q.location.is_empty() {
        let classes: Vec<String> = q
            .location
            .iter()
            .map(|c| {
                format!(
                    "TSS{} {} p50 {} p95 {} (σ {:.2} m)",
                    c.tss,
                    c.point_defects,
                    m(c.error_p50_m),
                    m(c.error_p95_m),
                    c.sigma_m
                )
            })
            .collect();
        println!(
            "location along the rail, alarm to the centre of the point defect it found, by the alarm's class: {}",
            classes.join("; ")
        );
    }
    if !p.wheels.is_empty() || p.false_vehicle_alarms > 0 {
        println!("run  axle  side   defect        vehicle alarm  first seen  track false alarms  true / estimated");
        let opt = |v: Option<f64>, unit: &str| v.map_or("-".into(), |x| format!("{x:.3}{unit}"));
        for w in &p.wheels {
            let sizes = match (w.order, w.amplitude_mm, w.flat) {
                (Some(o), Some(a), _) => format!(
                    "order {} / {}, {} / {}",
                    o[0].map_or("-".into(), |x| x.to_string()),
                    o[1].map_or("-".into(), |x| x.to_string()),
                    opt(a[0], " mm"),
                    opt(a[1], " mm")
                ),
                (_, _, Some((l, i))) => {
                    format!("{} long / impact {}", opt(l, " mm"), opt(i, " m/s²"))
                }
                _ => String::new(),
            };
            println!(
                "{:>3} {:>5}  {:<6} {:<13} {:>13} {:>11} {:>19}  {sizes}",
                w.run,
                w.axle,
                format!("{:?}", w.rail).to_lowercase(),
                w.defect,
                if w.found { "yes" } else { "missed" },
                w.first_seen_m.map_or("-".into(), |m| format!("{m:.0} m")),
                w.track_false_alarms
            );
        }
        println!(
            "defective wheels alarmed within {WHEEL_ALARM_WITHIN_M:.0} m: {} of {}; false vehicle alarms {}; track false alarms from defective wheels {}",
            p.wheels_found_early,
            p.wheels.len(),
            p.false_vehicle_alarms,
            p.track_false_alarms_from_wheels
        );
    }
}

pub fn run(a: &ScoreArgs) -> Result<()> {
    if !a.files.len().is_multiple_of(2) {
        bail!(
            "{} files given: score takes pairs of TRUTH ALARMS ({} has no alarm file)",
            a.files.len(),
            a.files[a.files.len() - 1].display()
        );
    }
    let mut runs = Vec::new();
    for pair in a.files.chunks_exact(2) {
        let text = std::fs::read_to_string(&pair[0])
            .with_context(|| format!("cannot read {}", pair[0].display()))?;
        let truth: Truth = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a truth file", pair[0].display()))?;
        let (track, vehicle) = read_records(&pair[1])?;
        runs.push((truth, track, vehicle));
    }
    if let Some(t) = &a.min_alarm_confidence {
        if let Some(bad) = t.iter().find(|v| !(0.0..=1.0).contains(*v)) {
            bail!("--min-alarm-confidence {bad}: every threshold is a probability in [0, 1]");
        }
        let t: [f64; 10] = t.as_slice().try_into().map_err(|_| {
            anyhow::anyhow!(
                "--min-alarm-confidence: {} values given, ten needed (TSS1..TSS10)",
                t.len()
            )
        })?;
        runs = filtered(&runs, &t);
    }
    let p = pool(&runs);
    let c = (a.curve || a.choose).then(|| curve(&runs));
    let chosen = a.choose.then(|| choose(&runs, c.as_deref().unwrap_or(&[])));
    if a.format == crate::FiguresFormat::Json {
        let mut doc = serde_json::to_value(&p)?;
        if let Some(c) = &c {
            doc["curve"] = serde_json::to_value(c)?;
        }
        if let Some(t) = chosen {
            doc["chosen_min_alarm_confidence"] = serde_json::to_value(t)?;
            doc["with_chosen"] = serde_json::to_value(pool(&filtered(&runs, &t)))?;
        }
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    print(&p);
    if let Some(c) = &c {
        println!("\noperating curve: one class's alarm confidence threshold, the others' at 0");
        println!("class  threshold  class found  recall  class false alarms  false alarms/km");
        for q in c {
            println!(
                "TSS{:<3} {:>9} {:>12} {:>6.1}% {:>19} {:>16.3}",
                q.tss,
                q.threshold,
                q.class_found,
                100.0 * q.recall,
                q.class_false_alarms,
                q.false_alarms_per_km
            );
        }
    }
    if let Some(t) = chosen {
        let with = pool(&filtered(&runs, &t));
        println!(
            "\nchosen: [alarms] min_alarm_confidence = {}",
            serde_json::to_string(&t)?.replace(',', ", ")
        );
        println!(
            "with them here: recall {:.1}%, right class {:.1}%, {:.3} false alarms/km (95%: {:.3}..{:.3})",
            100.0 * with.recall,
            100.0 * with.right_class_share,
            with.false_alarms_per_km,
            with.false_alarms_per_km_95[0],
            with.false_alarms_per_km_95[1]
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests;
