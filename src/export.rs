//! Alarms for the people and tools that act on them: CSV for a spreadsheet, GeoJSON for a GIS,
//! KML for Google Earth or a crew's phone, JSON for scripts. Each alarm at its latest revision
//! with the crew's latest verdict on it; the columns are documented in docs/interfaces.md.

use crate::alarm::Alarm;
use crate::journal::Ack;
use crate::wheel::VehicleAlarm;
use geojson::{feature, Feature, FeatureCollection, GeoJson, Geometry, GeometryValue};
use std::collections::HashMap;
use std::io::{self, Write};

/// An alarm with the crew's latest verdict on it, if any.
#[derive(Debug, Clone, Copy)]
pub struct Exported<'a, A> {
    /// The alarm.
    pub alarm: &'a A,
    /// What the crew found there.
    pub verdict: Option<&'a Ack>,
}

/// The alarms, each with its latest verdict in `verdicts` (by alarm id).
pub fn with_verdicts<'a, A: Identified>(
    alarms: &'a [A],
    verdicts: &'a HashMap<String, Ack>,
) -> Vec<Exported<'a, A>> {
    alarms
        .iter()
        .map(|alarm| Exported {
            alarm,
            verdict: verdicts.get(alarm.id()),
        })
        .collect()
}

/// An alarm of either kind, as its columns.
pub trait Identified {
    /// The `target` its line of the JSON-lines alarm log carries (`track`, `vehicle`,
    /// `coverage`): an exported record reads like a logged one.
    const TARGET: &'static str;
    /// Its id.
    fn id(&self) -> &str;
    /// The CSV columns, in order.
    fn columns() -> &'static [&'static str];
    /// Its values in [`Self::columns`]' order (empty where absent).
    fn values(&self) -> Vec<String>;
    /// Whether a crew gives verdicts on it (the CSV's verdict columns).
    fn has_verdicts() -> bool {
        true
    }
}

/// A number as written in the exports: Rust's shortest round-trip form, empty for a
/// missing or non-finite value.
fn num(v: Option<f64>) -> String {
    v.filter(|v| v.is_finite())
        .map(|v| v.to_string())
        .unwrap_or_default()
}

fn rail_name<T: serde::Serialize>(rail: &T) -> String {
    serde_json::to_value(rail)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

impl Identified for Alarm {
    const TARGET: &'static str = "track";

    fn id(&self) -> &str {
        &self.id
    }

    fn columns() -> &'static [&'static str] {
        &[
            "id",
            "revision",
            "time_utc",
            "line",
            "track",
            "km",
            "route_chainage_m",
            "route_rail",
            "rail",
            "chainage_m",
            "from_m",
            "to_m",
            "route_from_m",
            "route_to_m",
            "lat",
            "lon",
            "position_sigma_m",
            "tss",
            "class",
            "confidence",
            "severity_db",
            "axles",
            "speed_mps",
            "model",
        ]
    }

    fn values(&self) -> Vec<String> {
        vec![
            self.id.clone(),
            self.revision.to_string(),
            self.time_utc.clone(),
            self.line.clone().unwrap_or_default(),
            self.track.clone().unwrap_or_default(),
            num(self.km),
            num(self.route_chainage_m),
            self.route_rail.as_ref().map(rail_name).unwrap_or_default(),
            rail_name(&self.rail),
            num(Some(self.chainage_m)),
            num(self.from_m),
            num(self.to_m),
            num(self.route_from_m),
            num(self.route_to_m),
            num(Some(self.lat)),
            num(Some(self.lon)),
            num(Some(self.position_sigma_m)),
            self.tss.to_string(),
            self.class.clone(),
            num(Some(f64::from(self.confidence))),
            num(self.severity_db.map(f64::from)),
            self.axles
                .iter()
                .map(u8::to_string)
                .collect::<Vec<_>>()
                .join(" "),
            num(Some(self.speed_mps)),
            self.model.clone(),
        ]
    }
}

impl Identified for VehicleAlarm {
    const TARGET: &'static str = "vehicle";

    fn id(&self) -> &str {
        &self.id
    }

    fn columns() -> &'static [&'static str] {
        &[
            "id",
            "time_utc",
            "axle",
            "rail",
            "defect",
            "order",
            "amplitude_mm",
            "impact_mps2",
            "circumference_m",
            "chainage_m",
            "speed_mps",
            "confidence",
        ]
    }

    fn values(&self) -> Vec<String> {
        vec![
            self.id.clone(),
            self.time_utc.clone(),
            self.axle.to_string(),
            rail_name(&self.rail),
            self.defect.name().to_string(),
            self.order.map(|o| o.to_string()).unwrap_or_default(),
            num(self.amplitude_mm),
            num(self.impact_mps2),
            num(Some(self.circumference_m)),
            num(Some(self.chainage_m)),
            num(Some(self.speed_mps)),
            num(Some(f64::from(self.confidence))),
        ]
    }
}

impl Identified for crate::coverage::Stretch {
    const TARGET: &'static str = "coverage";

    fn id(&self) -> &str {
        &self.id
    }

    fn columns() -> &'static [&'static str] {
        &[
            "id",
            "rail",
            "from_m",
            "to_m",
            "state",
            "route_rail",
            "route_from_m",
            "route_to_m",
            "km_from",
            "km_to",
        ]
    }

    fn values(&self) -> Vec<String> {
        vec![
            self.id.clone(),
            rail_name(&self.rail),
            num(Some(self.from_m)),
            num(Some(self.to_m)),
            self.state.name().to_string(),
            self.route_rail.as_ref().map(rail_name).unwrap_or_default(),
            num(self.route_from_m),
            num(self.route_to_m),
            num(self.km_from),
            num(self.km_to),
        ]
    }

    fn has_verdicts() -> bool {
        false
    }
}

/// The columns that follow every alarm's own: the crew's latest verdict.
pub const VERDICT_COLUMNS: [&str; 3] = ["verdict", "verdict_note", "verdict_time_utc"];

fn verdict_values(v: Option<&Ack>) -> [String; 3] {
    match v {
        Some(a) => [
            a.verdict.name().to_string(),
            a.note.clone().unwrap_or_default(),
            a.time_utc.clone(),
        ],
        None => Default::default(),
    }
}

/// The alarms as CSV (RFC 4180, a header row, UTF-8).
pub fn write_csv<A: Identified, W: Write>(rows: &[Exported<A>], w: W) -> csv::Result<()> {
    let mut out = csv::Writer::from_writer(w);
    let verdicts: &[&str] = if A::has_verdicts() {
        &VERDICT_COLUMNS
    } else {
        &[]
    };
    out.write_record(A::columns().iter().chain(verdicts))?;
    for r in rows {
        let v = verdict_values(r.verdict);
        out.write_record(r.alarm.values().iter().chain(&v[..verdicts.len()]))?;
    }
    out.flush()?;
    Ok(())
}

/// The alarm's record as JSON, as the JSON-lines log has it (with its `target`), plus
/// `verdict`, `verdict_note` and `verdict_time_utc` where the crew gave one.
pub fn to_json<A: Identified + serde::Serialize>(
    r: &Exported<A>,
) -> serde_json::Map<String, serde_json::Value> {
    let mut o = match serde_json::to_value(r.alarm).expect("alarms serialise") {
        serde_json::Value::Object(o) => o,
        _ => unreachable!("an alarm serialises to an object"),
    };
    o.insert("target".into(), A::TARGET.into());
    if let Some(v) = r.verdict {
        o.insert("verdict".into(), v.verdict.name().into());
        if let Some(n) = &v.note {
            o.insert("verdict_note".into(), n.clone().into());
        }
        o.insert("verdict_time_utc".into(), v.time_utc.clone().into());
    }
    o
}

/// The track alarms as an RFC 7946 FeatureCollection of Points ([lon, lat]), each with the
/// alarm's id and its fields (and verdict) as properties; an alarm without a position (no
/// GNSS fix yet) is kept with a `null` geometry.
pub fn to_geojson(rows: &[Exported<Alarm>]) -> GeoJson {
    let features = rows
        .iter()
        .map(|r| {
            let a = r.alarm;
            let geometry = (a.lat.is_finite() && a.lon.is_finite())
                .then(|| Geometry::new(GeometryValue::new_point([a.lon, a.lat])));
            let mut properties = to_json(r);
            properties.remove("lat");
            properties.remove("lon");
            Feature {
                id: Some(feature::Id::String(a.id.clone())),
                geometry,
                properties: Some(properties),
                ..Feature::default()
            }
        })
        .collect::<Vec<_>>();
    GeoJson::from(FeatureCollection::new(features))
}

/// The track alarms as a KML 2.2 document: one Placemark per alarm with a position (named by
/// its class, km or route chainage and rail; every CSV column in its ExtendedData). Returns
/// how many had no position and were left out.
pub fn write_kml<W: Write>(rows: &[Exported<Alarm>], mut w: W) -> io::Result<usize> {
    use quick_xml::escape::escape;
    writeln!(w, r#"<?xml version="1.0" encoding="UTF-8"?>"#)?;
    writeln!(w, r#"<kml xmlns="http://www.opengis.net/kml/2.2">"#)?;
    writeln!(w, "<Document>\n<name>axlewatch alarms</name>")?;
    let mut left_out = 0;
    for r in rows {
        let a = r.alarm;
        if !(a.lat.is_finite() && a.lon.is_finite()) {
            left_out += 1;
            continue;
        }
        let place = match (a.km, a.route_chainage_m) {
            (Some(km), _) => format!("km {km:.4}"),
            (None, Some(m)) => format!("{m:.1} m along the map"),
            (None, None) => format!("{:.1} m into the run", a.chainage_m),
        };
        let rail = a.route_rail.as_ref().unwrap_or(&a.rail);
        let mut name = format!(
            "TSS{} {}, {place}, {} rail",
            a.tss,
            a.class,
            rail_name(rail)
        );
        if let Some(v) = r.verdict {
            name += &format!(" [{}]", v.verdict.name());
        }
        writeln!(w, "<Placemark>\n<name>{}</name>", escape(&name))?;
        writeln!(
            w,
            "<description>confidence {:.2}, seen by axles {:?}, ±{:.1} m (1σ along the track)</description>",
            a.confidence, a.axles, a.position_sigma_m
        )?;
        writeln!(w, "<ExtendedData>")?;
        let values = a.values();
        let verdict = verdict_values(r.verdict);
        for (k, v) in Alarm::columns()
            .iter()
            .chain(&VERDICT_COLUMNS)
            .zip(values.iter().chain(&verdict))
        {
            writeln!(w, r#"<Data name="{k}"><value>{}</value></Data>"#, escape(v))?;
        }
        writeln!(w, "</ExtendedData>")?;
        writeln!(
            w,
            "<Point><coordinates>{},{},0</coordinates></Point>\n</Placemark>",
            a.lon, a.lat
        )?;
    }
    writeln!(w, "</Document>\n</kml>")?;
    Ok(left_out)
}

#[cfg(test)]
mod tests;
