//! The back office: takes every train's records from the MQTT broker the trains' uplinks
//! publish to ([`ingest`]), keeps them in a database by train and id ([`store`]), merges the
//! sightings of many passes into the track's defects ([`merge`]) and serves them over HTTP
//! ([`http`]). Settings: an `[office]` table of their own (`deploy/office.toml`).

pub mod http;
pub mod ingest;
pub mod merge;
pub mod store;

use crate::config::SettingsError;
use merge::{Defect, MergeRules};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `[office]`: where the records come from, where they are kept, how they merge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OfficeSettings {
    /// The broker the trains publish to, `mqtt://HOST[:PORT]` (1883 by default) or over TLS
    /// `mqtts://HOST[:PORT]` (8883).
    pub broker: String,
    /// With `mqtts://`: the certificate authority (PEM) the broker's certificate must be
    /// signed by; relative to the configuration file when relative.
    pub ca_file: PathBuf,
    /// With `mqtts://`, optional: the office's client certificate (PEM), for a broker that
    /// asks for one; with `key_file`.
    pub cert_file: PathBuf,
    /// The client certificate's private key (PEM).
    pub key_file: PathBuf,
    /// The database: `sqlite://PATH` (relative to the configuration file;
    /// `sqlite:///ABSOLUTE/PATH`) or `postgres://USER[:PASSWORD]@HOST[:PORT]/DATABASE`.
    pub database: String,
    /// Where to serve the defects over HTTP, `ADDR:PORT`; empty: not served.
    pub http: String,
    /// The MQTT client id: its session (and what the broker keeps for it while the office is
    /// down) is the office's.
    pub client_id: String,
    /// The trains' `[uplink] topic_prefix`.
    pub topic_prefix: String,
    /// Two sightings within this many combined σ are one defect.
    pub match_sigmas: f64,
    /// A defect not seen on this many passes in a row that inspected its place is cleared.
    pub clear_after_passes: u32,
    /// Seconds between attempts to reach the broker.
    pub retry_s: f64,
}

impl Default for OfficeSettings {
    fn default() -> Self {
        let rules = MergeRules::default();
        OfficeSettings {
            broker: "mqtt://localhost:1883".into(),
            ca_file: PathBuf::new(),
            cert_file: PathBuf::new(),
            key_file: PathBuf::new(),
            database: "sqlite:///var/lib/axlewatch/office.db".into(),
            http: "127.0.0.1:8470".into(),
            client_id: "axlewatch-office".into(),
            topic_prefix: "axlewatch/v1".into(),
            match_sigmas: rules.match_sigmas,
            clear_after_passes: rules.clear_after_passes,
            retry_s: 5.0,
        }
    }
}

/// Where the back office's configuration lives when installed.
pub const OFFICE_CONFIG_PATH: &str = "/etc/axlewatch/office.toml";

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct OfficeFile {
    #[serde(default)]
    office: OfficeSettings,
}

impl OfficeSettings {
    /// Loads `file` with the environment's `AXLEWATCH__OFFICE__KEY` overrides; a relative
    /// SQLite path is made absolute against the file's directory; every value checked (a
    /// PostgreSQL password is never shown in a refusal).
    pub fn load(
        file: &Path,
        env: impl IntoIterator<Item = (String, String)>,
    ) -> Result<OfficeSettings, SettingsError> {
        let origin = file.display().to_string();
        let text = crate::input::read_text(file, crate::config::MAX_CONFIG_BYTES).map_err(|e| {
            SettingsError::Load {
                origin: origin.clone(),
                message: e.to_string(),
            }
        })?;
        let env = env
            .into_iter()
            .filter(|(k, _)| k.starts_with("AXLEWATCH__OFFICE__"));
        let f: OfficeFile = crate::config::layered(&text, &origin, env, &[])?;
        let mut s = f.office;
        let bad = |key: &str, value: String, reason: String| SettingsError::Value {
            origin: origin.clone(),
            key: key.to_string(),
            value,
            reason,
        };
        let base = file.parent().unwrap_or(Path::new(""));
        s.database = store::Database::parse(&s.database, base)
            .map_err(|e| match e {
                store::StoreError::Url { url, reason } => bad("office.database", url, reason),
                e => bad("office.database", s.database.clone(), e.to_string()),
            })?
            .url();
        for p in [&mut s.ca_file, &mut s.cert_file, &mut s.key_file] {
            if !p.as_os_str().is_empty() && p.is_relative() {
                *p = base.join(&*p);
            }
        }
        s.tls_files()
            .check("office.broker", &s.broker)
            .map_err(|(key, value, reason)| bad(key, value, reason))?;
        if !s.http.is_empty() && s.http.parse::<std::net::SocketAddr>().is_err() {
            return Err(bad(
                "office.http",
                s.http.clone(),
                "expected ADDR:PORT (e.g. 127.0.0.1:8470), or empty for none".into(),
            ));
        }
        if s.client_id.is_empty() {
            return Err(bad(
                "office.client_id",
                "\"\"".into(),
                "must not be empty".into(),
            ));
        }
        if s.topic_prefix.is_empty() || s.topic_prefix.contains(['+', '#']) {
            return Err(bad(
                "office.topic_prefix",
                s.topic_prefix.clone(),
                "must be a topic without wildcards".into(),
            ));
        }
        if !(s.match_sigmas.is_finite() && s.match_sigmas > 0.0) {
            return Err(bad(
                "office.match_sigmas",
                s.match_sigmas.to_string(),
                "must be above 0".into(),
            ));
        }
        if s.clear_after_passes == 0 {
            return Err(bad(
                "office.clear_after_passes",
                "0".into(),
                "must be at least 1".into(),
            ));
        }
        if !(s.retry_s.is_finite() && s.retry_s > 0.0) {
            return Err(bad(
                "office.retry_s",
                s.retry_s.to_string(),
                "must be above 0".into(),
            ));
        }
        Ok(s)
    }

    /// The TLS files, with their settings' names.
    pub fn tls_files(&self) -> crate::uplink::TlsFiles<'_> {
        crate::uplink::TlsFiles {
            keys: ["office.ca_file", "office.cert_file", "office.key_file"],
            paths: [&self.ca_file, &self.cert_file, &self.key_file],
        }
    }

    /// How sightings merge.
    pub fn rules(&self) -> MergeRules {
        MergeRules {
            match_sigmas: self.match_sigmas,
            clear_after_passes: self.clear_after_passes,
        }
    }
}

/// The defects the database's records make, in order of place and chainage.
pub fn defects_in(
    db: &mut store::Store,
    rules: &MergeRules,
) -> Result<Vec<Defect>, store::StoreError> {
    let p = db.placed()?;
    Ok(merge::defects(&p.sightings, &p.coverage, rules))
}

/// A defect as JSON, with its times also in RFC 3339.
pub fn defect_json(d: &Defect) -> serde_json::Map<String, serde_json::Value> {
    let utc = axlewatch_wire::utc::rfc3339;
    let mut o = match serde_json::to_value(d).expect("defects serialise") {
        serde_json::Value::Object(o) => o,
        _ => unreachable!("a defect is an object"),
    };
    o.insert("first_seen_utc".into(), utc(d.first_seen_s).into());
    o.insert("last_seen_utc".into(), utc(d.last_seen_s).into());
    if let Some(serde_json::Value::Array(passes)) = o.get_mut("severity_by_pass") {
        for (p, d) in passes.iter_mut().zip(&d.severity_by_pass) {
            if let Some(p) = p.as_object_mut() {
                p.insert("time_utc".into(), utc(d.time_s).into());
            }
        }
    }
    o
}

/// The defects as an RFC 7946 FeatureCollection of Points ([lon, lat]), each with its fields
/// as properties.
pub fn defects_geojson(defects: &[Defect]) -> geojson::GeoJson {
    use geojson::{feature, Feature, FeatureCollection, Geometry, GeometryValue};
    let features = defects
        .iter()
        .map(|d| {
            let mut properties = defect_json(d);
            properties.remove("lat");
            properties.remove("lon");
            Feature {
                id: Some(feature::Id::String(d.id.clone())),
                geometry: Some(Geometry::new(GeometryValue::new_point([d.lon, d.lat]))),
                properties: Some(properties),
                ..Feature::default()
            }
        })
        .collect::<Vec<_>>();
    geojson::GeoJson::from(FeatureCollection::new(features))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(text: &str, env: &[(&str, &str)]) -> Result<OfficeSettings, String> {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("office.toml");
        std::fs::write(&f, text).unwrap();
        OfficeSettings::load(&f, env.iter().map(|(k, v)| (k.to_string(), v.to_string())))
            .map(|mut s| {
                // The temporary directory's name varies.
                s.database = s.database.replace(&dir.path().display().to_string(), "DIR");
                s
            })
            .map_err(|e| {
                e.to_string()
                    .replace(&dir.path().display().to_string(), "DIR")
            })
    }

    #[test]
    fn an_office_configuration_is_read_with_its_overrides_and_its_database_beside_it() {
        let s = load(
            "[office]\nbroker = \"mqtt://broker.example:1884\"\ndatabase = \"sqlite://office.db\"\n",
            &[
                ("AXLEWATCH__OFFICE__CLEAR_AFTER_PASSES", "5"),
                // A string (as a systemd drop-in gives a database with its password).
                ("AXLEWATCH__OFFICE__HTTP", "0.0.0.0:8471"),
                // The train's settings are not the office's.
                ("AXLEWATCH__UPLINK__URL", "mqtt://elsewhere"),
            ],
        )
        .unwrap();
        assert_eq!(s.broker, "mqtt://broker.example:1884");
        assert_eq!(s.database, "sqlite://DIR/office.db");
        assert_eq!(s.clear_after_passes, 5);
        assert_eq!(s.http, "0.0.0.0:8471");
    }

    /// deploy/office.toml documents every key with its default: the two must not drift.
    #[test]
    fn the_shipped_office_example_is_the_defaults() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/deploy/office.toml");
        let s = OfficeSettings::load(Path::new(path), std::iter::empty()).unwrap();
        assert_eq!(s, OfficeSettings::default());
    }

    #[test]
    fn bad_office_settings_are_refused_naming_key_and_value() {
        for (text, want) in [
            (
                "[office]\nbroker = \"http://x\"\n",
                "office.broker = \"http://x\"",
            ),
            (
                "[office]\nbroker = \"mqtts://x\"\n",
                "office.ca_file = \"\": mqtts://x is TLS",
            ),
            (
                "[office]\nca_file = \"ca.pem\"\n",
                "office.ca_file = \"DIR/ca.pem\": a TLS file for mqtt://localhost:1883",
            ),
            (
                "[office]\nbroker = \"mqtts://x\"\nca_file = \"ca.pem\"\nkey_file = \"k.pem\"\n",
                "office.cert_file",
            ),
            (
                "[office]\ndatabase = \"postgres://u:pw@h:port/d\"\n",
                "office.database = postgres://u:***@h:port/d",
            ),
            (
                "[office]\nhttp = \"localhost\"\n",
                "office.http = localhost",
            ),
            ("[office]\nmatch_sigmas = 0.0\n", "office.match_sigmas = 0"),
            (
                "[office]\nclear_after_passes = 0\n",
                "office.clear_after_passes = 0",
            ),
            (
                "[office]\ntopic_prefix = \"a/#\"\n",
                "office.topic_prefix = a/#",
            ),
            ("[office]\nbrokr = \"mqtt://x\"\n", "brokr"),
            ("[uplink]\nurl = \"mqtt://x\"\n", "uplink"),
        ] {
            let e = load(text, &[]).unwrap_err();
            assert!(e.contains(want) && e.contains("office.toml"), "{text}: {e}");
        }
    }
}
