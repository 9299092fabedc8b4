//! From many trains' sightings to the track's defects: sightings on one line, track and rail
//! that lie within their σ of each other are one defect; the coverage of each pass says
//! whether a pass that did not see it looked there at all.
//!
//! A *pass* over a place is one train going over it: one coverage stretch that contains it
//! (a run's stretches do not overlap, so a run that goes over a place twice — out and back —
//! is two passes there). A sighting belongs to the pass whose stretch holds it; one whose
//! coverage has not arrived (or never will: a link cut) is a pass of its own — seen, so
//! covered. Everything is recomputed from the stored records: the result does not depend on
//! the order they arrived in, and a record received twice changes nothing.

use crate::protocol::Rail;
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};

/// Seconds in a month (a year / 12) for growth rates.
pub const MONTH_S: f64 = 365.25 * 86_400.0 / 12.0;

/// How sightings merge into defects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MergeRules {
    /// Two sightings are one defect when they are at most this many combined σ apart.
    pub match_sigmas: f64,
    /// A defect not seen on this many covering passes in a row after it was last seen is
    /// cleared (a repair, or a single false alarm).
    pub clear_after_passes: u32,
}

impl Default for MergeRules {
    fn default() -> Self {
        MergeRules {
            match_sigmas: 3.0,
            clear_after_passes: 3,
        }
    }
}

/// Where on the network: a line, its track, a rail in the map's direction.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
pub struct Place {
    /// The railway line (empty where the map names none).
    pub line: String,
    /// Its track.
    pub track: String,
    /// The rail, in the map's direction.
    pub rail: Rail,
}

/// One train's track alarm, at its latest revision, placed on the map.
#[derive(Debug, Clone, PartialEq)]
pub struct Sighting {
    /// The train that raised it.
    pub train: String,
    /// Its alarm id (unique for the train).
    pub id: String,
    /// The run it came from (the alarm id's first field).
    pub source: String,
    /// When it was first seen, Unix s.
    pub time_s: f64,
    /// Where.
    pub place: Place,
    /// Along the map, m.
    pub route_m: f64,
    /// An extended defect's ends along the map, m (either order).
    pub route_extent_m: Option<(f64, f64)>,
    /// 1σ along the track, m.
    pub sigma_m: f64,
    /// Track service state 2..=10.
    pub tss: u8,
    /// Its confidence.
    pub confidence: f32,
    /// Its severity, dB.
    pub severity_db: Option<f32>,
    /// Latitude, degrees.
    pub lat: f64,
    /// Longitude, degrees.
    pub lon: f64,
}

impl Sighting {
    fn span_m(&self) -> (f64, f64) {
        match self.route_extent_m {
            Some((a, b)) => (a.min(b), a.max(b)),
            None => (self.route_m, self.route_m),
        }
    }
}

/// One train's coverage stretch, placed on the map.
#[derive(Debug, Clone, PartialEq)]
pub struct Covered {
    /// The train.
    pub train: String,
    /// Its stretch id.
    pub id: String,
    /// The run it came from.
    pub source: String,
    /// When it closed, Unix s.
    pub time_s: f64,
    /// Where.
    pub place: Place,
    /// Its ends along the map, m (low, high).
    pub route_m: (f64, f64),
    /// Whether it was inspected (else: too slow, degraded, no position, no data).
    pub inspected: bool,
}

impl Covered {
    fn holds(&self, m: f64) -> bool {
        self.route_m.0 <= m && m < self.route_m.1
    }
}

/// What the passes say of a defect.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DefectState {
    /// Seen on one pass.
    Suspected,
    /// Seen on two passes or more.
    Confirmed,
    /// Not seen on the last `clear_after_passes` passes that inspected it.
    Cleared,
}

/// One pass that saw a defect: its severity then.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PassSeen {
    /// The train.
    pub train: String,
    /// When, Unix s.
    pub time_s: f64,
    /// Its largest severity of the pass's sightings, dB (absent where none gave one).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub severity_db: Option<f32>,
    /// The class that pass gave.
    pub tss: u8,
    /// The alarm id.
    pub alarm: String,
}

/// A defect of the track, from every pass.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Defect {
    /// Stable while its first sighting stays in it: `D-` and a digest of that sighting.
    pub id: String,
    /// The railway line.
    pub line: String,
    /// Its track.
    pub track: String,
    /// The rail in the map's direction.
    pub rail: Rail,
    /// Where along the map, m: the sightings' mean weighted by 1/σ².
    pub route_chainage_m: f64,
    /// Its 1σ, m.
    pub sigma_m: f64,
    /// An extended defect: where it starts and ends along the map, m.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub route_from_m: Option<f64>,
    /// See `route_from_m`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub route_to_m: Option<f64>,
    /// Latitude, degrees (weighted as the chainage).
    pub lat: f64,
    /// Longitude, degrees.
    pub lon: f64,
    /// The track service state most passes gave (weighted by confidence).
    pub tss: u8,
    /// Its name.
    pub class: String,
    /// Suspected, confirmed or cleared.
    pub state: DefectState,
    /// Passes that saw it.
    pub passes_seen: u32,
    /// Passes that inspected its place (seen or not).
    pub passes_covered: u32,
    /// When it was first and last seen, Unix s.
    pub first_seen_s: f64,
    /// See `first_seen_s`.
    pub last_seen_s: f64,
    /// Each pass that saw it, oldest first.
    pub severity_by_pass: Vec<PassSeen>,
    /// Least-squares growth of the severity, dB per month (two passes or more, apart in time).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub growth_db_per_month: Option<f64>,
    /// Its standard error (three passes or more).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub growth_sigma_db_per_month: Option<f64>,
}

/// A pass over a place: (train, source, stretch id), or a sighting's own when its coverage
/// is missing.
type PassKey = (String, String, String);

/// The defects of every place, in order of place and chainage.
pub fn defects(sightings: &[Sighting], coverage: &[Covered], rules: &MergeRules) -> Vec<Defect> {
    let mut by_place: BTreeMap<&Place, Vec<&Sighting>> = BTreeMap::new();
    for s in sightings {
        by_place.entry(&s.place).or_default().push(s);
    }
    let mut cover_by_place: BTreeMap<&Place, Vec<&Covered>> = BTreeMap::new();
    for c in coverage {
        cover_by_place.entry(&c.place).or_default().push(c);
    }
    let mut out = Vec::new();
    for (place, mut here) in by_place {
        let cover = cover_by_place.remove(place).unwrap_or_default();
        here.sort_by(|a, b| a.span_m().0.total_cmp(&b.span_m().0));
        for cluster in clusters(&here, rules.match_sigmas) {
            out.push(defect(place, &cluster, &cover, rules));
        }
    }
    out
}

/// Sightings in order of their low end, grouped where each is within `k` combined σ of the
/// group so far.
fn clusters<'a>(sorted: &[&'a Sighting], k: f64) -> Vec<Vec<&'a Sighting>> {
    let mut out: Vec<Vec<&Sighting>> = Vec::new();
    // The open group's high end and its combined σ.
    let mut open: Option<(f64, f64)> = None;
    for &s in sorted {
        let (lo, hi) = s.span_m();
        match open {
            Some((g_hi, g_sigma)) if lo - g_hi <= k * g_sigma.hypot(s.sigma_m) => {
                let g = out.last_mut().expect("an open group");
                g.push(s);
                let w: f64 = g.iter().map(|x| x.sigma_m.powi(-2)).sum();
                open = Some((g_hi.max(hi), w.sqrt().recip()));
            }
            _ => {
                out.push(vec![s]);
                open = Some((hi, s.sigma_m));
            }
        }
    }
    out
}

fn defect(place: &Place, group: &[&Sighting], cover: &[&Covered], rules: &MergeRules) -> Defect {
    let w: Vec<f64> = group.iter().map(|s| s.sigma_m.max(1e-3).powi(-2)).collect();
    let wsum: f64 = w.iter().sum();
    let mean = |f: &dyn Fn(&Sighting) -> f64| -> f64 {
        group.iter().zip(&w).map(|(s, w)| w * f(s)).sum::<f64>() / wsum
    };
    let route_m = mean(&|s| s.route_m);
    let extent = group
        .iter()
        .filter_map(|s| s.route_extent_m.map(|_| s.span_m()))
        .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)));

    // Each sighting's pass: the stretch of its run that holds it and closed after it.
    let pass_of = |s: &Sighting| -> PassKey {
        cover
            .iter()
            .filter(|c| c.train == s.train && c.source == s.source && c.holds(s.route_m))
            .filter(|c| c.time_s >= s.time_s)
            .min_by(|a, b| a.time_s.total_cmp(&b.time_s))
            .map(|c| (c.train.clone(), c.source.clone(), c.id.clone()))
            .unwrap_or_else(|| (s.train.clone(), s.source.clone(), s.id.clone()))
    };
    let mut seen: BTreeMap<PassKey, Vec<&Sighting>> = BTreeMap::new();
    for s in group {
        seen.entry(pass_of(s)).or_default().push(s);
    }
    // Every pass over the place: (time, seen), the seen ones at their sighting's time when
    // their coverage is missing.
    let seen_stretches: Vec<&Covered> = cover
        .iter()
        .filter(|c| seen.contains_key(&(c.train.clone(), c.source.clone(), c.id.clone())))
        .copied()
        .collect();
    // A stretch of a run that saw it, next to the stretch that did: the same pass (the
    // defect's place is a mean, and may fall just over its stretch's end).
    let same_pass = |c: &Covered| {
        seen_stretches.iter().any(|s| {
            s.train == c.train
                && s.source == c.source
                && ((c.route_m.0 - s.route_m.1).abs() < 1.0
                    || (c.route_m.1 - s.route_m.0).abs() < 1.0)
        })
    };
    let mut passes: BTreeMap<PassKey, (f64, bool)> = BTreeMap::new();
    for c in cover
        .iter()
        .filter(|c| c.inspected && c.holds(route_m) && !same_pass(c))
    {
        passes.insert(
            (c.train.clone(), c.source.clone(), c.id.clone()),
            (c.time_s, false),
        );
    }
    for (k, ss) in &seen {
        let t = ss.iter().map(|s| s.time_s).fold(f64::INFINITY, f64::min);
        passes
            .entry(k.clone())
            .and_modify(|p| p.1 = true)
            .or_insert((t, true));
    }
    let mut timeline: Vec<(f64, bool)> = passes.values().copied().collect();
    timeline.sort_by(|a, b| a.0.total_cmp(&b.0));
    let clean_since_seen = timeline.iter().rev().take_while(|(_, seen)| !seen).count();
    let passes_seen = seen.len() as u32;
    let state = if clean_since_seen >= rules.clear_after_passes as usize {
        DefectState::Cleared
    } else if passes_seen >= 2 {
        DefectState::Confirmed
    } else {
        DefectState::Suspected
    };

    let mut votes = [0.0f64; 11];
    for s in group {
        votes[usize::from(s.tss).min(10)] += f64::from(s.confidence.max(1e-3));
    }
    let tss = (2..=10)
        .max_by(|&a, &b| votes[a].total_cmp(&votes[b]))
        .unwrap_or(2) as u8;

    let mut by_pass: Vec<PassSeen> = seen
        .values()
        .map(|ss| {
            let first = ss
                .iter()
                .min_by(|a, b| a.time_s.total_cmp(&b.time_s))
                .expect("a pass has a sighting");
            PassSeen {
                train: first.train.clone(),
                time_s: first.time_s,
                severity_db: ss.iter().filter_map(|s| s.severity_db).reduce(f32::max),
                tss: first.tss,
                alarm: first.id.clone(),
            }
        })
        .collect();
    by_pass.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    let (growth, growth_sigma) = growth_per_month(&by_pass);
    let first = group
        .iter()
        .min_by(|a, b| a.time_s.total_cmp(&b.time_s).then_with(|| a.id.cmp(&b.id)))
        .expect("a group has a sighting");
    Defect {
        id: defect_id(&first.train, &first.id),
        line: place.line.clone(),
        track: place.track.clone(),
        rail: place.rail,
        route_chainage_m: route_m,
        sigma_m: wsum.sqrt().recip(),
        route_from_m: extent.map(|e| e.0),
        route_to_m: extent.map(|e| e.1),
        lat: mean(&|s| s.lat),
        lon: mean(&|s| s.lon),
        tss,
        class: crate::TRACK_SERVICE_STATES[usize::from(tss) - 1].to_string(),
        state,
        passes_seen,
        passes_covered: passes.len() as u32,
        first_seen_s: first.time_s,
        last_seen_s: group.iter().map(|s| s.time_s).fold(f64::MIN, f64::max),
        severity_by_pass: by_pass,
        growth_db_per_month: growth,
        growth_sigma_db_per_month: growth_sigma,
    }
}

/// `D-` and twelve hex digits of the first sighting's train and id.
fn defect_id(train: &str, alarm: &str) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(train.as_bytes());
    h.update([0]);
    h.update(alarm.as_bytes());
    let d = h.finalize();
    let hex: String = d[..6].iter().map(|b| format!("{b:02x}")).collect();
    format!("D-{hex}")
}

/// The least-squares slope of severity over time, dB per month, and its standard error.
fn growth_per_month(passes: &[PassSeen]) -> (Option<f64>, Option<f64>) {
    let pts: Vec<(f64, f64)> = passes
        .iter()
        .filter_map(|p| p.severity_db.map(|s| (p.time_s / MONTH_S, f64::from(s))))
        .collect();
    let n = pts.len() as f64;
    if pts.len() < 2 {
        return (None, None);
    }
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    // Passes days apart say nothing of a rate per month.
    if sxx.sqrt() < 1.0 / 30.0 {
        return (None, None);
    }
    let slope = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / sxx;
    let sigma = (pts.len() > 2).then(|| {
        let rss: f64 = pts
            .iter()
            .map(|p| (p.1 - my - slope * (p.0 - mx)).powi(2))
            .sum();
        (rss / (n - 2.0) / sxx).sqrt()
    });
    (Some(slope), sigma)
}

/// The set of (train, source) runs that sent anything: what a summary counts.
pub fn runs(sightings: &[Sighting], coverage: &[Covered]) -> BTreeSet<(String, String)> {
    sightings
        .iter()
        .map(|s| (s.train.clone(), s.source.clone()))
        .chain(coverage.iter().map(|c| (c.train.clone(), c.source.clone())))
        .collect()
}

#[cfg(test)]
mod tests;
