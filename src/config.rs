//! The daemon's configuration: a TOML file (every key documented with its default in
//! `deploy/axlewatch.toml`) plus environment overrides `AXLEWATCH__SECTION__KEY`.
//!
//! Every section refuses unknown keys, and every value is checked after loading, so a typo
//! or a bad value stops the daemon at start-up with the key, the value and the file named.

use crate::features::VehicleGeometry;
use crate::model::CLASSES;
use crate::placement::GnssErrorModel;
use crate::route::{Route, RunOnRoute, RunStart};
use crate::window::WindowRules;
use crate::wps::FeatureConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Why the configuration cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SettingsError {
    /// The file or an override could not be read or parsed (unknown key, wrong type).
    #[error("configuration {origin}: {message}")]
    Load {
        /// The file, or "defaults" when none was given.
        origin: String,
        /// The parser's account, naming the key.
        message: String,
    },
    /// A value is out of range.
    #[error("configuration {origin}: {key} = {value}: {reason}")]
    Value {
        /// The file, or "defaults".
        origin: String,
        /// `section.key`.
        key: String,
        /// The offending value.
        value: String,
        /// What is allowed.
        reason: String,
    },
}

/// `[can]`: where the frames come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CanSettings {
    /// CAN FD interfaces read together (frames of one train on several buses).
    pub interfaces: Vec<String>,
    /// Frames buffered between the sockets and the decoder.
    pub queue_frames: usize,
    /// Where every received frame is recorded, one candump log per start named like the
    /// run's alarm ids (`run-<ms>.log`), for `axlewatch replay`; relative to the
    /// configuration file when relative; empty: no recording.
    pub record_dir: PathBuf,
}

impl Default for CanSettings {
    fn default() -> Self {
        CanSettings {
            interfaces: vec!["can0".into()],
            queue_frames: 8192,
            record_dir: PathBuf::new(),
        }
    }
}

/// `[vehicle]`: where the axles are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleSettings {
    /// Offsets of axles 1..4 behind the odometer's reference point (axle 1), m.
    pub axle_offsets_m: [f64; 4],
    /// Nominal diameter of new wheels, m: wheel defects are searched for at a circumference
    /// within 4% of it (worn and re-profiled wheels).
    pub wheel_diameter_m: f64,
}

impl Default for VehicleSettings {
    fn default() -> Self {
        let g = VehicleGeometry::default();
        VehicleSettings {
            axle_offsets_m: g.axle_offsets_m,
            wheel_diameter_m: g.wheel_diameter_m,
        }
    }
}

/// `[windows]`: which windows are classified.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindowSettings {
    /// Windows with a lower mean speed are flagged and not classified, m/s.
    pub min_speed_mps: f64,
    /// Windows with a larger share of lost samples are flagged and not classified.
    pub max_lost_fraction: f64,
}

impl Default for WindowSettings {
    fn default() -> Self {
        let r = WindowRules::default();
        WindowSettings {
            min_speed_mps: r.min_speed_mps,
            max_lost_fraction: r.max_lost_fraction,
        }
    }
}

/// `[model]`: the classifier.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelSettings {
    /// The ONNX model; a relative path is relative to the configuration file.
    pub path: PathBuf,
    /// If set, the model file's SHA-256 (64 hex digits) must be this: a pin against a
    /// swapped or corrupted model.
    pub sha256: String,
}

impl Default for ModelSettings {
    fn default() -> Self {
        ModelSettings {
            path: PathBuf::from("models/axlewatch-compact.onnx"),
            sha256: String::new(),
        }
    }
}

/// `[alarms]`: from window classifications to alarms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AlarmSettings {
    /// A window is a defect candidate when its most probable class is TSS2..TSS10 with at
    /// least this probability; index 0 is TSS1 and unused.
    pub min_confidence: [f64; CLASSES],
    /// Axles that must see a candidate (same rail, within `merge_radius_m`) before it is an
    /// alarm...
    pub min_confirmations: u32,
    /// ...unless one window alone is at least this sure — and, when `min_confirmations` is
    /// above 1, no other axle over that rail passed the spot with a clean window.
    pub high_confidence: f64,
    /// Candidates on one rail closer than this are one defect, m.
    pub merge_radius_m: f64,
    /// A defect becomes an alarm only when its confidence (the mean probability of its class
    /// over the axles that saw it) is at least this, per class TSS1..TSS10 (TSS1's unused):
    /// chosen on the development routes (`axlewatch score --choose`, docs/results.md).
    pub min_alarm_confidence: [f64; CLASSES],
}

/// [`AlarmSettings::min_alarm_confidence`]'s default: per class the highest threshold that
/// lost no defect site on the development routes (`scripts/route_bench.sh dev`, `axlewatch
/// score --choose`; docs/results.md).
pub const DEFAULT_MIN_ALARM_CONFIDENCE: [f64; CLASSES] =
    [0.0, 0.0, 0.5, 0.5, 0.0, 0.7, 0.6, 0.6, 0.5, 0.6];

impl Default for AlarmSettings {
    fn default() -> Self {
        // One sighting threshold for every class: with model v8, 0.9 for fastener defects
        // (v7's) found 4 fewer of the development routes' 325 sites (docs/results.md).
        AlarmSettings {
            min_confidence: [0.5; CLASSES],
            min_confirmations: 3,
            high_confidence: 0.95,
            merge_radius_m: 1.0,
            min_alarm_confidence: DEFAULT_MIN_ALARM_CONFIDENCE,
        }
    }
}

/// `[journal]`: the alarm journal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JournalSettings {
    /// SQLite database; relative to the configuration file when relative.
    pub path: PathBuf,
}

impl Default for JournalSettings {
    fn default() -> Self {
        JournalSettings {
            path: PathBuf::from("alarms.db"),
        }
    }
}

/// `[output]`: the JSON-lines alarm log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputSettings {
    /// One JSON alarm record per line, appended; empty: none.
    pub alarms_jsonl: PathBuf,
}

impl Default for OutputSettings {
    fn default() -> Self {
        OutputSettings {
            alarms_jsonl: PathBuf::new(),
        }
    }
}

/// `[iceoryx2]`: shared-memory publication.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BusSettings {
    /// Publish alarms and status over iceoryx2.
    pub enabled: bool,
    /// Publish-subscribe (and event) service of the alarms.
    pub alarm_service: String,
    /// Publish-subscribe service of the 1 Hz status.
    pub status_service: String,
    /// Publish-subscribe service of the vehicle alarms (defective wheels).
    pub vehicle_service: String,
    /// Samples each subscriber may hold unread; every subscriber must open the service with
    /// the same value (a smaller buffer silently drops the oldest samples).
    pub subscriber_buffer: usize,
    /// Seconds between status samples.
    pub status_period_s: f64,
    /// Directory of iceoryx2's node and service files, absolute and ending in `/`; empty:
    /// iceoryx2's own (its config file, else `/tmp/iceoryx2/`). Subscribers must use the same.
    /// Under systemd's `PrivateTmp=yes` it must lie outside `/tmp` (deploy/axlewatch.service).
    pub root_path: String,
}

impl Default for BusSettings {
    fn default() -> Self {
        BusSettings {
            enabled: true,
            alarm_service: "axlewatch/alarms".into(),
            status_service: "axlewatch/status".into(),
            vehicle_service: "axlewatch/vehicle".into(),
            subscriber_buffer: 1024,
            status_period_s: 1.0,
            root_path: String::new(),
        }
    }
}

/// `[route]`: the track map. With one, every position (window, alarm) is the map's point at
/// the fused chainage; without, the GNSS fixes interpolated by distance (metres off: the
/// receiver's own error).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RouteSettings {
    /// GeoJSON LineString of the track (WGS-84, `[lon, lat]`), its length along it the route
    /// chainage; a relative path is relative to the configuration file; empty: no map.
    pub geojson: PathBuf,
    /// Route chainage of the run's start (the run's chainage 0); absent: found from the
    /// GNSS fixes projected onto the route (with the direction).
    pub start_m: Option<f64>,
    /// With `start_m`: the train runs towards decreasing route chainage.
    pub reverse: bool,
}

impl RouteSettings {
    /// A map named on a command line: `start` is the route chainage of the run's start in
    /// metres (the run going towards increasing chainage), or `gnss` to find start and
    /// direction from the fixes.
    pub fn from_args(geojson: &Path, start: &str) -> Result<RouteSettings, SettingsError> {
        let start_m = match start {
            "gnss" => None,
            s => Some(s.parse::<f64>().map_err(|_| SettingsError::Value {
                origin: "the command line".into(),
                key: "--route-start".into(),
                value: format!("{s:?}"),
                reason: "metres along the route, or gnss".into(),
            })?),
        };
        Ok(RouteSettings {
            geojson: geojson.to_path_buf(),
            start_m,
            ..RouteSettings::default()
        })
    }

    /// Reads and checks the map `geojson` names (none when empty): the map with the run's
    /// place on it. `origin` names the settings in errors.
    pub fn build(&self, origin: &str) -> Result<Option<RunOnRoute>, SettingsError> {
        if self.geojson.as_os_str().is_empty() {
            return Ok(None);
        }
        let bad = |key: &str, value: String, reason: String| SettingsError::Value {
            origin: origin.to_string(),
            key: key.to_string(),
            value,
            reason,
        };
        let route = Route::from_geojson(&self.geojson).map_err(|e| {
            bad(
                "route.geojson",
                format!("{:?}", self.geojson.display().to_string()),
                e.to_string(),
            )
        })?;
        if let Some(start_m) = self.start_m {
            if !(0.0..=route.length_m()).contains(&start_m) {
                return Err(bad(
                    "route.start_m",
                    start_m.to_string(),
                    format!("must lie on the route, 0 to {:.1} m", route.length_m()),
                ));
            }
        }
        Ok(Some(RunOnRoute {
            route,
            start: self.start_m.map(|start_m| RunStart {
                start_m,
                reverse: self.reverse,
            }),
        }))
    }
}

/// `[gnss]`: the receiver's error as the placement on the track map assumes it
/// ([`crate::placement`]), and the σ of positions given without a map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GnssSettings {
    /// 1σ of the receiver's slowly wandering error, per axis, m.
    pub sigma_m: f64,
    /// Its correlation time, s.
    pub correlation_s: f64,
}

impl Default for GnssSettings {
    fn default() -> Self {
        let m = GnssErrorModel::default();
        GnssSettings {
            sigma_m: m.sigma_m,
            correlation_s: m.correlation_s,
        }
    }
}

impl GnssSettings {
    /// The error model.
    pub fn model(&self) -> GnssErrorModel {
        GnssErrorModel {
            sigma_m: self.sigma_m,
            correlation_s: self.correlation_s,
            ..GnssErrorModel::default()
        }
    }
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Settings {
    /// Frames in.
    pub can: CanSettings,
    /// Axle geometry.
    pub vehicle: VehicleSettings,
    /// The features. Absent (the usual): the model's own, from its metadata — the model is
    /// the contract. Given: they must be the model's (the hash is checked), for a check that
    /// a configuration was written for this model.
    pub features: Option<FeatureConfig>,
    /// Window flagging.
    pub windows: WindowSettings,
    /// The classifier.
    pub model: ModelSettings,
    /// Alarm logic.
    pub alarms: AlarmSettings,
    /// Alarm journal.
    pub journal: JournalSettings,
    /// JSON-lines log.
    pub output: OutputSettings,
    /// Shared-memory publication.
    pub iceoryx2: BusSettings,
    /// The track map.
    pub route: RouteSettings,
    /// The GNSS receiver's error.
    pub gnss: GnssSettings,
}

/// Largest configuration file read.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

impl Settings {
    /// Loads `file` (or the defaults when `None`) with the process environment's overrides.
    pub fn load(file: Option<&Path>) -> Result<Settings, SettingsError> {
        Settings::load_with_env(file, std::env::vars())
    }

    /// Loads `file` with overrides from `env` (`AXLEWATCH__SECTION__KEY=value`), relative
    /// paths resolved against the file's directory, and every value checked.
    pub fn load_with_env(
        file: Option<&Path>,
        env: impl IntoIterator<Item = (String, String)>,
    ) -> Result<Settings, SettingsError> {
        let Some(f) = file else {
            return Settings::from_toml_str("", "defaults", Path::new(""), env);
        };
        let origin = f.display().to_string();
        // Read here: the crate's "not found" does not say which file, and a mistaken path to
        // something huge is refused unread.
        let text =
            crate::input::read_text(f, MAX_CONFIG_BYTES).map_err(|e| SettingsError::Load {
                origin: origin.clone(),
                message: e.to_string(),
            })?;
        let base = f.parent().unwrap_or(Path::new(""));
        Settings::from_toml_str(&text, &origin, base, env)
    }

    /// Parses settings from TOML `text` (called `origin` in errors) with overrides from
    /// `env`; relative paths are resolved against `base`.
    pub fn from_toml_str(
        text: &str,
        origin: &str,
        base: &Path,
        env: impl IntoIterator<Item = (String, String)>,
    ) -> Result<Settings, SettingsError> {
        let load = |message: String| SettingsError::Load {
            origin: origin.to_string(),
            message,
        };
        let b = config::Config::builder()
            .add_source(config::File::from_str(text, config::FileFormat::Toml));
        let overrides: std::collections::HashMap<String, String> = env
            .into_iter()
            .filter(|(k, _)| k.starts_with("AXLEWATCH__"))
            .collect();
        // The config crate reads `.` and `[N]` in a key as a path: `AXLEWATCH__X[99999999999]`
        // would make it allocate an array of that length and abort (found by fuzzing).
        if let Some(k) = overrides
            .keys()
            .find(|k| !k.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_'))
        {
            return Err(load(format!(
                "environment variable {k:?} is not a setting (AXLEWATCH__SECTION__KEY: letters, digits and '_' only)"
            )));
        }
        let env_source = config::Environment::with_prefix("AXLEWATCH")
            .prefix_separator("__")
            .separator("__")
            .try_parsing(true)
            .list_separator(",")
            .with_list_parse_key("can.interfaces")
            .with_list_parse_key("vehicle.axle_offsets_m")
            .with_list_parse_key("alarms.min_confidence")
            .with_list_parse_key("alarms.min_alarm_confidence")
            .source(Some(overrides));
        let c = b
            .add_source(env_source)
            .build()
            .map_err(|e| load(e.to_string()))?;
        let mut s: Settings = c.try_deserialize().map_err(|e| load(e.to_string()))?;
        for p in [
            &mut s.model.path,
            &mut s.journal.path,
            &mut s.output.alarms_jsonl,
            &mut s.route.geojson,
            &mut s.can.record_dir,
        ] {
            if !p.as_os_str().is_empty() && p.is_relative() {
                *p = base.join(&*p);
            }
        }
        s.validate(origin)?;
        Ok(s)
    }

    fn validate(&self, origin: &str) -> Result<(), SettingsError> {
        let bad = |key: &str, value: String, reason: &str| {
            Err(SettingsError::Value {
                origin: origin.to_string(),
                key: key.to_string(),
                value,
                reason: reason.to_string(),
            })
        };
        if let Some(Err(e)) = self.features.as_ref().map(FeatureConfig::validate) {
            return bad(&format!("features.{}", e.field), e.value, e.reason);
        }
        if self.can.queue_frames == 0 {
            return bad("can.queue_frames", "0".into(), "must be at least 1");
        }
        if let Some(i) = self
            .can
            .interfaces
            .iter()
            .find(|i| i.is_empty() || i.len() > 15 || i.contains('/'))
        {
            return bad(
                "can.interfaces",
                format!("{i:?}"),
                "an interface name has 1 to 15 characters and no '/'",
            );
        }
        let o = &self.vehicle.axle_offsets_m;
        if o[0] != 0.0 || o.windows(2).any(|w| w[1] < w[0] || w[1].is_nan()) || o[3] > 100.0 {
            return bad(
                "vehicle.axle_offsets_m",
                format!("{o:?}"),
                "axle 1 is the reference (0.0), the others follow in order, within 100 m",
            );
        }
        let d = self.vehicle.wheel_diameter_m;
        if !(0.3..=1.5).contains(&d) {
            return bad(
                "vehicle.wheel_diameter_m",
                d.to_string(),
                "a rail wheel is 0.3 to 1.5 m across",
            );
        }
        let w = &self.windows;
        if !(w.min_speed_mps >= 0.0 && w.min_speed_mps < 100.0) {
            return bad(
                "windows.min_speed_mps",
                w.min_speed_mps.to_string(),
                "must be in [0, 100) m/s",
            );
        }
        if !(0.0..=1.0).contains(&w.max_lost_fraction) {
            return bad(
                "windows.max_lost_fraction",
                w.max_lost_fraction.to_string(),
                "must be in [0, 1]",
            );
        }
        let g = &self.gnss;
        if !(g.sigma_m > 0.0 && g.sigma_m <= 100.0) {
            return bad(
                "gnss.sigma_m",
                g.sigma_m.to_string(),
                "a receiver's error is more than 0 and at most 100 m",
            );
        }
        if !(g.correlation_s > 0.0 && g.correlation_s <= 3600.0) {
            return bad(
                "gnss.correlation_s",
                g.correlation_s.to_string(),
                "must be more than 0 and at most 3600 s",
            );
        }
        let a = &self.alarms;
        if let Some(c) = a.min_confidence.iter().find(|c| !(0.0..=1.0).contains(*c)) {
            return bad(
                "alarms.min_confidence",
                c.to_string(),
                "every threshold is a probability in [0, 1]",
            );
        }
        if let Some(c) = a
            .min_alarm_confidence
            .iter()
            .find(|c| !(0.0..=1.0).contains(*c))
        {
            return bad(
                "alarms.min_alarm_confidence",
                c.to_string(),
                "every threshold is a probability in [0, 1]",
            );
        }
        if !(0.0..=1.0).contains(&a.high_confidence) {
            return bad(
                "alarms.high_confidence",
                a.high_confidence.to_string(),
                "must be a probability in [0, 1]",
            );
        }
        if !(1..=4).contains(&a.min_confirmations) {
            return bad(
                "alarms.min_confirmations",
                a.min_confirmations.to_string(),
                "must be 1 to 4 (axles of the car)",
            );
        }
        if !(a.merge_radius_m > 0.0 && a.merge_radius_m <= 10.0) {
            return bad(
                "alarms.merge_radius_m",
                a.merge_radius_m.to_string(),
                "must be in (0, 10] m",
            );
        }
        let i = &self.iceoryx2;
        if i.enabled {
            for (key, name) in [
                ("iceoryx2.alarm_service", &i.alarm_service),
                ("iceoryx2.status_service", &i.status_service),
                ("iceoryx2.vehicle_service", &i.vehicle_service),
            ] {
                if name.is_empty() || name.len() > 200 {
                    return bad(key, format!("{name:?}"), "1 to 200 characters");
                }
            }
            if !(1..=1_000_000).contains(&i.subscriber_buffer) {
                return bad(
                    "iceoryx2.subscriber_buffer",
                    i.subscriber_buffer.to_string(),
                    "must be 1 to 1000000",
                );
            }
            if !(i.status_period_s >= 0.01 && i.status_period_s <= 3600.0) {
                return bad(
                    "iceoryx2.status_period_s",
                    i.status_period_s.to_string(),
                    "must be in [0.01, 3600] s",
                );
            }
            let root = &i.root_path;
            let plain = root
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b"/._-".contains(&b));
            let directory = root.starts_with('/') && root.ends_with('/') && root.len() <= 200;
            if !(root.is_empty() || directory && plain) {
                return bad(
                    "iceoryx2.root_path",
                    format!("{root:?}"),
                    "must be empty or an absolute directory ending in '/' (at most 200 of \
                     A-Z a-z 0-9 / . _ -)",
                );
            }
        }
        let pin = &self.model.sha256;
        let pin_ok = pin.len() == 64 && pin.chars().all(|c| c.is_ascii_hexdigit());
        if !pin.is_empty() && !pin_ok {
            return bad(
                "model.sha256",
                format!("{pin:?}"),
                "64 hex digits, or empty for no pin",
            );
        }
        if self.journal.path.as_os_str().is_empty() {
            return bad("journal.path", "\"\"".into(), "the journal is required");
        }
        Ok(())
    }

    /// The window rules of `[windows]`.
    pub fn window_rules(&self) -> WindowRules {
        WindowRules {
            min_speed_mps: self.windows.min_speed_mps,
            max_lost_fraction: self.windows.max_lost_fraction,
        }
    }

    /// The axle geometry of `[vehicle]`.
    pub fn geometry(&self) -> VehicleGeometry {
        VehicleGeometry {
            axle_offsets_m: self.vehicle.axle_offsets_m,
            wheel_diameter_m: self.vehicle.wheel_diameter_m,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with(text: &str, env: &[(&str, &str)]) -> Result<Settings, SettingsError> {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.toml");
        std::fs::write(&p, text).unwrap();
        Settings::load_with_env(
            Some(&p),
            env.iter().map(|(k, v)| (k.to_string(), v.to_string())),
        )
    }

    #[test]
    fn the_shipped_example_is_the_defaults() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/axlewatch.toml");
        let mut s = Settings::load_with_env(Some(&p), []).unwrap();
        let d = Settings::default();
        // Paths are resolved against the file; compare the rest.
        s.model.path = d.model.path.clone();
        s.journal.path = d.journal.path.clone();
        s.output.alarms_jsonl = d.output.alarms_jsonl.clone();
        s.route.geojson = d.route.geojson.clone();
        s.can.interfaces = d.can.interfaces.clone();
        d.validate("defaults").unwrap();
        assert_eq!(s, d);
    }

    #[test]
    fn environment_overrides_the_file() {
        let s = with(
            "[alarms]\nmin_confirmations = 3\n",
            &[
                ("AXLEWATCH__ALARMS__MIN_CONFIRMATIONS", "1"),
                ("AXLEWATCH__CAN__INTERFACES", "vcan0,vcan1"),
                ("OTHER__ALARMS__MIN_CONFIRMATIONS", "4"),
            ],
        )
        .unwrap();
        assert_eq!(s.alarms.min_confirmations, 1);
        assert_eq!(s.can.interfaces, vec!["vcan0", "vcan1"]);
    }

    #[test]
    fn an_override_key_with_a_path_syntax_is_refused_not_allocated() {
        // Found by fuzzing: the config crate would size an array by the index and abort.
        let e = with("", &[("AXLEWATCH__CAN__INTERFACES[88888888888]", "x")])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("INTERFACES[88888888888]") && e.contains("not a setting"),
            "{e}"
        );
        assert!(with("", &[("AXLEWATCH__ALARMS.MIN_CONFIRMATIONS", "2")]).is_err());
    }

    #[test]
    fn relative_paths_are_relative_to_the_file() {
        let s = with(
            "[journal]\npath = \"j/alarms.db\"\n[can]\nrecord_dir = \"rec\"\n",
            &[],
        )
        .unwrap();
        assert!(s.journal.path.ends_with("j/alarms.db") && s.journal.path.is_absolute());
        assert!(s.can.record_dir.ends_with("rec") && s.can.record_dir.is_absolute());
    }

    #[test]
    fn unknown_keys_and_bad_values_name_key_value_and_file() {
        let e = with("[alarms]\nmin_confirmation = 2\n", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("a.toml") && e.contains("min_confirmation"),
            "{e}"
        );
        let e = with("[alarm]\n", &[]).unwrap_err().to_string();
        assert!(e.contains("a.toml") && e.contains("alarm"), "{e}");
        let e = with("[alarms]\nmin_confirmations = 7\n", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("a.toml") && e.contains("alarms.min_confirmations = 7"),
            "{e}"
        );
        let e = with("[alarms]\nhigh_confidence = \"high\"\n", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("a.toml") && e.contains("high_confidence"), "{e}");
        let e = with("[model]\nsha256 = \"abc\"\n", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("model.sha256 = \"abc\""), "{e}");
        let e = with("[features]\nf_max_hz = 9000.0\n", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("features.f_max_hz = 9000"), "{e}");
        let e = with("", &[("AXLEWATCH__ALARMS__MERGE_RADIUS_M", "-1")])
            .unwrap_err()
            .to_string();
        assert!(e.contains("alarms.merge_radius_m = -1"), "{e}");
        for root in ["run/iox/", "/run/iox", "/run/i ox/", "/run/iøx/"] {
            let e = with("", &[("AXLEWATCH__ICEORYX2__ROOT_PATH", root)])
                .unwrap_err()
                .to_string();
            assert!(e.contains(&format!("iceoryx2.root_path = {root:?}")), "{e}");
        }
        let s = with(
            "[iceoryx2]\nroot_path = \"/run/axlewatch/iceoryx2/\"\n",
            &[],
        )
        .unwrap();
        assert_eq!(s.iceoryx2.root_path, "/run/axlewatch/iceoryx2/");
        let e = Settings::load_with_env(Some(Path::new("/nonexistent/x.toml")), [])
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/x.toml"), "{e}");
    }

    #[test]
    fn the_route_map_is_built_from_its_settings_and_its_faults_name_key_file_and_value() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("a.toml");
        // The settings are plain data; building them reads and checks the map.
        let load = |text: &str| {
            std::fs::write(&cfg, text).unwrap();
            let s = Settings::load_with_env(Some(&cfg), []).unwrap();
            s.route.build(&cfg.display().to_string())
        };
        std::fs::write(
            dir.path().join("line.geojson"),
            r#"{"type":"LineString","coordinates":[[121.4,31.2],[121.41,31.2]]}"#,
        )
        .unwrap();
        let map = load("[route]\ngeojson = \"line.geojson\"\nstart_m = 100.0\n")
            .unwrap()
            .expect("a map");
        assert_eq!(
            map.start,
            Some(RunStart {
                start_m: 100.0,
                reverse: false
            })
        );
        let from_fixes = load("[route]\ngeojson = \"line.geojson\"\n")
            .unwrap()
            .unwrap();
        assert_eq!(from_fixes.start, None, "absent: from the fixes");
        assert!((map.route.length_m() - 952.0).abs() < 2.0);
        assert!(Settings::default().route.build("").unwrap().is_none());
        let e = load("[route]\ngeojson = \"none.geojson\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("a.toml") && e.contains("route.geojson") && e.contains("none.geojson"),
            "{e}"
        );
        let e = load("[route]\ngeojson = \"line.geojson\"\nstart_m = 2000.0\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("route.start_m = 2000") && e.contains("0 to 95"),
            "{e}"
        );
    }
}
