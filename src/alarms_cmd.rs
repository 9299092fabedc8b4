//! `axlewatch alarms`: the journal's alarms as a table, JSON or GeoJSON.

use anyhow::{bail, Context, Result};
use axlewatch::alarm::Alarm;
use axlewatch::journal::Journal;
use geojson::{feature, Feature, FeatureCollection, GeoJson, Geometry, GeometryValue};
use std::path::Path;

/// Which alarms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Target {
    /// Track defects.
    Track,
    /// Defective wheels of the car.
    Vehicle,
}

/// Output formats.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Format {
    Table,
    Json,
    Geojson,
}

/// Unix seconds of `2026-12-14T10:00:00Z` (RFC 3339; without an offset, UTC) or of a number.
pub fn parse_time(s: &str) -> Result<f64> {
    s.parse::<f64>()
        .ok()
        .or_else(|| axlewatch_wire::utc::unix_s(s))
        .ok_or_else(|| {
            anyhow::anyhow!(
                "--since {s:?}: expected RFC 3339 (2026-12-14T10:00:00Z) or Unix seconds"
            )
        })
}

/// The alarms as an RFC 7946 FeatureCollection of Points ([lon, lat]), each with the alarm's
/// id and its fields as properties; an alarm without a position (no GNSS fix yet) is kept
/// with a `null` geometry.
pub fn geojson(alarms: &[Alarm]) -> GeoJson {
    let features = alarms
        .iter()
        .map(|a| {
            let geometry = (a.lat.is_finite() && a.lon.is_finite())
                .then(|| Geometry::new(GeometryValue::new_point([a.lon, a.lat])));
            let mut properties = match serde_json::to_value(a).expect("alarms serialise") {
                serde_json::Value::Object(o) => o,
                _ => unreachable!("an alarm serialises to an object"),
            };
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

pub fn run(db: &Path, since: Option<&str>, format: Format, target: Target) -> Result<()> {
    if !db.exists() {
        bail!("no journal at {} (set --db or journal.path)", db.display());
    }
    let since_s = since.map(parse_time).transpose()?.unwrap_or(f64::MIN);
    let j = Journal::open_existing(db)?;
    if target == Target::Vehicle {
        return vehicle(&j, db, since_s, format);
    }
    let alarms = j
        .since(since_s)
        .with_context(|| format!("cannot read {}", db.display()))?;
    match format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&alarms)?),
        Format::Geojson => println!("{}", serde_json::to_string_pretty(&geojson(&alarms))?),
        Format::Table => {
            println!(
                "{:<24} {:>10} {:<5} {:<5} {:<36} {:>5} {:>5} {:>10} {:>11} {:>10} {:>7} {:>3}",
                "time_utc",
                "chainage_m",
                "rail",
                "tss",
                "class",
                "conf",
                "axles",
                "lat",
                "lon",
                "route_m",
                "sigma_m",
                "rev"
            );
            for a in &alarms {
                println!(
                    "{:<24} {:>10.2} {:<5} {:<5} {:<36} {:>5.2} {:>5} {:>10.6} {:>11.6} {:>10} {:>7.2} {:>3}",
                    a.time_utc,
                    a.chainage_m,
                    serde_json::to_value(a.rail)?.as_str().unwrap_or(""),
                    format!("TSS{}", a.tss),
                    a.class,
                    a.confidence,
                    a.confirmations,
                    a.lat,
                    a.lon,
                    a.route_chainage_m
                        .map_or("-".into(), |m| format!("{m:.2}")),
                    a.position_sigma_m,
                    a.revision
                );
            }
            println!("{} alarms in {}", alarms.len(), db.display());
        }
    }
    Ok(())
}

/// The journal's vehicle alarms (defective wheels): a table or JSON; they have no position of
/// their own (a wheel is everywhere the car is), so no GeoJSON.
fn vehicle(j: &Journal, db: &Path, since_s: f64, format: Format) -> Result<()> {
    let alarms = j
        .vehicle_since(since_s)
        .with_context(|| format!("cannot read {}", db.display()))?;
    match format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&alarms)?),
        Format::Geojson => {
            bail!("--target vehicle --format geojson: a wheel defect has no place on the track")
        }
        Format::Table => {
            println!(
                "{:<24} {:>4} {:<5} {:<12} {:>10} {:>15} {:>9}",
                "time_utc", "axle", "side", "defect", "chainage_m", "circumference_m", "coherence"
            );
            for v in &alarms {
                println!(
                    "{:<24} {:>4} {:<5} {:<12} {:>10.1} {:>15.4} {:>9.2}",
                    v.time_utc,
                    v.axle,
                    serde_json::to_value(v.rail)?.as_str().unwrap_or(""),
                    v.defect.name(),
                    v.chainage_m,
                    v.circumference_m,
                    v.coherence
                );
            }
            println!("{} vehicle alarms in {}", alarms.len(), db.display());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_parse_both_ways() {
        assert_eq!(parse_time("0").unwrap(), 0.0);
        assert_eq!(parse_time("1970-01-01T00:00:00Z").unwrap(), 0.0);
        assert_eq!(
            parse_time("2025-12-14T00:00:00.25Z").unwrap(),
            1_765_670_400.25
        );
        assert_eq!(parse_time("2000-02-29").unwrap(), 951_782_400.0);
        assert!(parse_time("yesterday")
            .unwrap_err()
            .to_string()
            .contains("yesterday"));
    }
}
