//! What the alarm logic reads and what it writes: a classified window ([`Verdict`]), a track
//! alarm ([`Alarm`]) and a line of the JSON-lines log ([`Record`]). The record is the
//! contract with the journal, the log's readers and the iceoryx2 payload, so it lives apart
//! from the logic that decides when one is raised.

use crate::locate::{corrugated, located_low, Spot};
use crate::model::CLASSES;
use crate::protocol::Rail;
use serde::{Deserialize, Serialize};

/// One classified window.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// Accelerometer channel (axle = channel / 2 + 1, rail = channel % 2: 0 left, 1 right).
    pub channel: u8,
    /// Window start chainage (of this axle), m.
    pub start_m: f64,
    /// Window end chainage, m.
    pub end_m: f64,
    /// Host time at the window's end, Unix seconds.
    pub time_s: f64,
    /// Mean speed over the window.
    pub speed_mps: f64,
    /// Chainage uncertainty.
    pub sigma_m: f64,
    /// Whether some of its samples were lost and bridged.
    pub bridged: bool,
    /// Power in the impact band (≥ [`crate::locate::LOCATE_IMPACT_MIN_HZ`]) at the impact
    /// spot's column.
    pub impact_power: f64,
    /// Class probabilities TSS1..TSS10.
    pub probabilities: [f32; CLASSES],
    /// Where in the window the most power at or above
    /// [`crate::locate::LOCATE_IMPACT_MIN_HZ`] is.
    pub impact: Spot,
    /// Where in the window the most power in [`crate::locate::LOCATE_LOW_HZ`] is.
    pub low: Spot,
    /// Where the impact band's power stands out around `impact`: chainage from, to.
    pub impact_extent_m: (f64, f64),
    /// Where the low band's power stands out around `low`.
    pub low_extent_m: (f64, f64),
    /// Where a corrugation's passing frequency stands out
    /// ([`crate::locate::corrugation_extent_columns`]), for a window the model called a defect.
    pub corrugation_extent_m: Option<(f64, f64)>,
    /// The severity of what stands out at `impact`, dB ([`crate::locate::severity_db`]).
    pub impact_contrast_db: f64,
    /// The same in the low band at `low`.
    pub low_contrast_db: f64,
    /// The window reduced for people, for a window the model called a defect.
    pub evidence: Option<std::sync::Arc<crate::evidence::WindowEvidence>>,
}

impl Verdict {
    /// Where a defect of class `k` (0-based) lies in this window.
    pub fn spot(&self, k: usize) -> Spot {
        crate::locate::class_spot(k, self.impact, self.low)
    }

    /// How far a defect of class `k` (0-based) stands above the track around it, dB.
    pub fn contrast_db(&self, k: usize) -> f64 {
        if located_low(k) {
            self.low_contrast_db
        } else {
            self.impact_contrast_db
        }
    }

    /// Where a defect of class `k` (0-based) extends within this window.
    pub fn extent_m(&self, k: usize) -> (f64, f64) {
        if let Some(e) = self.corrugation_extent_m.filter(|_| corrugated(k)) {
            e
        } else if located_low(k) {
            self.low_extent_m
        } else {
            self.impact_extent_m
        }
    }
}

/// An alarm: the JSON-lines record, the journal's row and the iceoryx2 payload's content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Alarm {
    /// Unique and deterministic for a source: replaying a run gives the same ids.
    pub id: String,
    /// When the first confirming window ended, RFC 3339 UTC.
    pub time_utc: String,
    /// The same, Unix seconds.
    pub time_s: f64,
    /// Where along the run the defect was located, m: the median over the axles that saw it
    /// of where each axle's windows put it; of an extended defect, the middle of
    /// `from_m`..`to_m`.
    pub chainage_m: f64,
    /// Latitude, degrees (WGS 84).
    pub lat: f64,
    /// Longitude, degrees (WGS 84).
    pub lon: f64,
    /// 1σ along-track uncertainty of where the defect lies from `lat`/`lon` (and
    /// `route_chainage_m`), m: the placement's — with a track map the placement filter's
    /// ([`crate::placement`]), without one the GNSS receiver's — with the odometry's and the
    /// detector's location of the alarm's class in its window
    /// ([`crate::locate::LOCATION_SIGMA_M`]).
    pub position_sigma_m: f64,
    /// With a track map: where `lat`/`lon` lie along the map's line from its first vertex, m
    /// (the key passes are merged on); absent without a map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub route_chainage_m: Option<f64>,
    /// With a track map: the rail named in the map's direction (left of a traveller going
    /// towards increasing route chainage): `rail` on a run along the map, the other one on a
    /// run against it. Absent without a map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub route_rail: Option<Rail>,
    /// An extended defect (corrugation, a run of fastener defects: TSS3, TSS7, TSS8): where
    /// it starts and ends along the run, m (where the axles that saw it agree). Absent for
    /// point defects, whose place is `chainage_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from_m: Option<f64>,
    /// See `from_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to_m: Option<f64>,
    /// With a track map: `from_m` along the map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub route_from_m: Option<f64>,
    /// With a track map: `to_m` along the map (below `route_from_m` on a run against it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub route_to_m: Option<f64>,
    /// How far the defect stands above the track around it, dB: at the defect's place, the
    /// largest ratio over the frequency rows of its class's band (impacts from 100 Hz up;
    /// welds and fastener defects 30–60 Hz) of a row's power to that row's own floor in the
    /// window (its quietest fifth); the median over the axles that saw it. How it grows with
    /// the defect and holds over speed and load: docs/results.md. Absent in logs written
    /// before it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub severity_db: Option<f32>,
    /// With a track map that names it (its `line` property): the railway line.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub line: Option<String>,
    /// With a track map that names it (its `track` property): the track of that line.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track: Option<String>,
    /// With a track map that gives its `km_at_start`: the line's kilometre here,
    /// `km_at_start + route_chainage_m / 1000`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub km: Option<f64>,
    /// 0 when first published; a later, better position publishes the alarm again with the
    /// same id and a higher revision (the latest revision replaces the earlier ones).
    #[serde(default)]
    pub revision: u32,
    /// Speed when seen.
    pub speed_mps: f64,
    /// Which rail.
    pub rail: Rail,
    /// The axles (1..4) that saw it.
    pub axles: Vec<u8>,
    /// 1..=10.
    pub tss: u8,
    /// The class's name.
    pub class: String,
    /// Mean probability of `tss` over the confirming windows.
    pub confidence: f32,
    /// Mean class probabilities over the confirming windows.
    pub probabilities: [f32; CLASSES],
    /// Axles that saw it.
    pub confirmations: u32,
    /// The model that classified it.
    pub model: String,
    /// The window of each axle that saw it (the surest), reduced for people: kept in the
    /// journal (its `evidence` table) and shown by the report, not in the record itself.
    #[serde(skip)]
    pub evidence: Vec<std::sync::Arc<crate::evidence::WindowEvidence>>,
}

impl Alarm {
    /// The placement's part of `position_sigma_m` (with the odometry's): its class's location
    /// σ taken out — what a better placement can improve.
    pub fn placement_sigma_m(&self) -> f64 {
        (self.position_sigma_m.powi(2) - crate::locate::location_sigma_m(self.tss).powi(2))
            .max(0.0)
            .sqrt()
    }
}

#[cfg(test)]
impl Alarm {
    /// A plain alarm for tests: a TSS2 squat on the left rail at `chainage_m`, seen by axles 1
    /// and 2, not placed on a map; a test sets what it looks at.
    pub(crate) fn for_test(id: &str, chainage_m: f64) -> Alarm {
        Alarm {
            id: id.into(),
            time_utc: String::new(),
            time_s: 0.0,
            chainage_m,
            lat: 31.2,
            lon: 121.4,
            position_sigma_m: 0.1,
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
            speed_mps: 10.0,
            rail: Rail::Left,
            axles: vec![1, 2],
            tss: 2,
            class: "local squats".into(),
            confidence: 0.9,
            probabilities: [0.0; CLASSES],
            confirmations: 2,
            model: "m".into(),
            evidence: Vec::new(),
        }
    }
}

/// A line of the JSON-lines alarm log: `"target": "track"` for a track defect, `"vehicle"`
/// for a defective wheel, `"coverage"` for a stretch of rail and how it was inspected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "target", rename_all = "lowercase")]
// A record passes a channel a few times a kilometre: its size does not matter, boxing would
// only cost every reader a dereference.
#[allow(clippy::large_enum_variant)]
pub enum Record {
    /// A defect on the track.
    Track(Alarm),
    /// A defect of the car's own wheels.
    Vehicle(crate::wheel::VehicleAlarm),
    /// What the run inspected of a stretch of rail (journalled and logged, not published
    /// on iceoryx2).
    Coverage(crate::coverage::Stretch),
}

/// The JSON Schema (draft 2020-12) of a line of the JSON-lines alarm log, a journal row's
/// `record` and a `replay --json` alarm: generated from the types that write them, and
/// published as `docs/alarm-record.schema.json`.
pub fn record_schema() -> serde_json::Value {
    let mut schema =
        serde_json::to_value(schemars::schema_for!(Record)).expect("schemas serialise");
    if let Some(o) = schema.as_object_mut() {
        o.insert("title".into(), "axlewatch record".into());
    }
    schema
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The published schema is the records' own: regenerate it after changing them with
    /// `AXLEWATCH_WRITE_SCHEMA=1 cargo test --lib published_schema`.
    #[test]
    fn the_published_schema_is_the_records_own() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/alarm-record.schema.json");
        let now = serde_json::to_string_pretty(&record_schema()).unwrap() + "\n";
        if std::env::var_os("AXLEWATCH_WRITE_SCHEMA").is_some() {
            std::fs::write(path, &now).unwrap();
        }
        let published = std::fs::read_to_string(path).unwrap_or_default();
        assert!(
            published == now,
            "{path} is not the schema of the records: regenerate it (AXLEWATCH_WRITE_SCHEMA=1)"
        );
    }
}
