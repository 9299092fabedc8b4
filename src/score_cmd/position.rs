//! How far alarms' positions lie from the truth, and whether their own σ says so.

use super::quantile;
use crate::daemon::{is_point_defect, Truth};
use axlewatch::alarm::Alarm;
use axlewatch::locate::location_sigma_m;
use serde::Serialize;

/// Positions are graded on alarms raised after this much of a run: before it the placement
/// on the map rests on a few fixes.
pub const POSITION_AFTER_M: f64 = 500.0;

/// How far alarms' positions lie from the truth, and whether their own `position_sigma_m`
/// says so. Two errors: the **placement** error — the alarm's latitude/longitude against the
/// true position of its own chainage (the run's trajectory there), over every track alarm
/// placed on a map, the positioning alone; and the error **against the defect** — its latitude/longitude against the true
/// centre of the point defect it found, the detector's own localisation included.
#[derive(Debug, Clone, Default, Serialize)]
pub struct PositionScore {
    /// Track alarms on a map after [`POSITION_AFTER_M`].
    pub placed_alarms: u64,
    /// Placement error, 95th percentile, m.
    pub placement_error_p95_m: Option<f64>,
    /// Largest placement error, m.
    pub placement_error_max_m: Option<f64>,
    /// Share of those alarms whose placement error is within 2 × the placement's part of
    /// their `position_sigma_m` (its class's location σ taken out; a true Gaussian σ: 95.4%).
    pub placement_within_2_sigma: Option<f64>,
    /// Median of those alarms' placement part of σ ([`Alarm::placement_sigma_m`]), m.
    pub sigma_p50_m: Option<f64>,
    /// Point defects found after [`POSITION_AFTER_M`] whose truth has a position.
    pub point_defects: u64,
    /// Their latitude/longitude error against the defect, median, m.
    pub error_p50_m: Option<f64>,
    /// 95th percentile, m.
    pub error_p95_m: Option<f64>,
    /// Largest, m.
    pub error_max_m: Option<f64>,
    /// Share within 2 × `position_sigma_m`.
    pub within_2_sigma: Option<f64>,
    /// Per alarm class: how far along the rail its alarms lie from the centre of the point
    /// defect they found — the detector's location alone, without the placement.
    pub location: Vec<ClassLocation>,
}

/// How far the alarms of one class lie from the centre of the point defects they found,
/// along the rail (run chainage against the truth's), pooled over the runs scored.
#[derive(Debug, Clone, Serialize)]
pub struct ClassLocation {
    /// The alarms' class.
    pub tss: u8,
    /// Point defects found by an alarm of this class.
    pub point_defects: u64,
    /// Distance from the alarm's chainage to the defect's centre, median, m.
    pub error_p50_m: Option<f64>,
    /// 95th percentile, m.
    pub error_p95_m: Option<f64>,
    /// The 1σ of the class's location the alarms carry in `position_sigma_m`
    /// ([`axlewatch::locate::LOCATION_SIGMA_M`]), m.
    pub sigma_m: f64,
}

/// How far an alarm's latitude/longitude lie from the true position of its own chainage:
/// the run's true trajectory at that chainage (so for a run either way along any map), or for
/// a truth without one, `route_chainage_m − chainage_m` (a run from the map's chainage 0).
fn placement_error_m(a: &Alarm, truth: &Truth) -> Option<f64> {
    let Some(t) = truth.trajectory.as_ref().filter(|t| t.len() >= 2) else {
        return Some((a.route_chainage_m? - a.chainage_m).abs());
    };
    let k = t
        .partition_point(|p| p[1] <= a.chainage_m)
        .clamp(1, t.len() - 1);
    let (p, q) = (t[k - 1], t[k]);
    let w = (a.chainage_m - p[1]) / (q[1] - p[1]).max(1e-9);
    let (lat, lon) = (p[2] + w * (q[2] - p[2]), p[3] + w * (q[3] - p[3]));
    let (mlat, mlon) = axlewatch::route::metres_per_degree(lat);
    Some(((a.lat - lat) * mlat).hypot((a.lon - lon) * mlon))
}

/// The position figures: `findings` of every run, and every run's track alarms.
pub fn position_score<'a>(
    findings: impl Iterator<Item = &'a crate::daemon::Finding>,
    alarms: impl Iterator<Item = (&'a Alarm, &'a Truth)>,
) -> PositionScore {
    let share = |v: &[(f64, f64)]| {
        (!v.is_empty())
            .then(|| v.iter().filter(|(e, s)| *e <= 2.0 * s).count() as f64 / v.len() as f64)
    };
    let placed: Vec<(f64, f64)> = alarms
        .filter(|(a, _)| a.chainage_m >= POSITION_AFTER_M && a.route_chainage_m.is_some())
        // The placement alone, against the placement's part of σ.
        .filter_map(|(a, t)| Some((placement_error_m(a, t)?, a.placement_sigma_m())))
        .collect();
    let findings: Vec<_> = findings.collect();
    let location = (1..=10u8)
        .filter_map(|tss| {
            let e: Vec<f64> = findings
                .iter()
                .filter(|f| f.alarm_tss == Some(tss) && is_point_defect(f.start_m, f.end_m))
                .filter_map(|f| Some((f.alarm_chainage_m? - 0.5 * (f.start_m + f.end_m)).abs()))
                .collect();
            (!e.is_empty()).then(|| ClassLocation {
                tss,
                point_defects: e.len() as u64,
                error_p50_m: quantile(e.clone(), 0.5),
                error_p95_m: quantile(e, 0.95),
                sigma_m: location_sigma_m(tss),
            })
        })
        .collect();
    let found: Vec<(f64, f64)> = findings
        .iter()
        .filter(|f| f.alarm_chainage_m.is_some_and(|c| c >= POSITION_AFTER_M))
        .filter_map(|f| Some((f.position_error_m?, f.position_sigma_m?)))
        .collect();
    let errors = |v: &[(f64, f64)]| v.iter().map(|p| p.0).collect::<Vec<_>>();
    PositionScore {
        placed_alarms: placed.len() as u64,
        placement_error_p95_m: quantile(errors(&placed), 0.95),
        placement_error_max_m: quantile(errors(&placed), 1.0),
        placement_within_2_sigma: share(&placed),
        sigma_p50_m: quantile(placed.iter().map(|p| p.1).collect(), 0.5),
        point_defects: found.len() as u64,
        error_p50_m: quantile(errors(&found), 0.5),
        error_p95_m: quantile(errors(&found), 0.95),
        error_max_m: quantile(errors(&found), 1.0),
        within_2_sigma: share(&found),
        location,
    }
}
