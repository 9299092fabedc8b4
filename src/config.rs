//! The daemon's configuration: a TOML file (every key documented with its default in
//! `deploy/axlewatch.toml`) plus environment overrides `AXLEWATCH__SECTION__KEY`.
//!
//! Every section refuses unknown keys, and every value is checked after loading, so a typo
//! or a bad value stops the daemon at start-up with the key, the value and the file named.

use crate::features::VehicleGeometry;
use crate::model::CLASSES;
use crate::window::WindowRules;
use crate::wps::FeatureConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

mod positioning;
pub use positioning::{GnssSettings, RouteSettings};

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
    /// Where every received frame is recorded, candump logs named like the run's alarm ids
    /// (`run-<ms>.log`, then `run-<ms>.2.log`, …), for `axlewatch replay`; relative to the
    /// configuration file when relative; empty: no recording.
    pub record_dir: PathBuf,
    /// A recording goes on in a new file (`run-<ms>.2.log`, …) once its file holds this
    /// many megabytes (10^6 bytes; ~0.46 MB a second with 8 channels).
    pub record_file_mb: u64,
    /// The oldest recordings (`run-*.log`) in `record_dir` are deleted once they together
    /// hold more than this many gigabytes (10^9 bytes): the most recent hours are kept and
    /// the disk never fills.
    pub record_max_gb: f64,
}

impl Default for CanSettings {
    fn default() -> Self {
        CanSettings {
            interfaces: vec!["can0".into()],
            queue_frames: 8192,
            record_dir: PathBuf::new(),
            record_file_mb: 1000,
            record_max_gb: 20.0,
        }
    }
}

/// `[vehicle]`: where the axles are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleSettings {
    /// Offsets of axles 1..4 behind axle 1 with the car's A end (axle 1) leading, m. With
    /// the B end leading (the odometry's REVERSE flag) axle 4 leads and the order mirrors.
    pub axle_offsets_m: [f64; 4],
    /// Nominal diameter of new wheels, m: wheel defects are searched for at a circumference
    /// within 4% of it (worn and re-profiled wheels).
    pub wheel_diameter_m: f64,
    /// Where the GNSS antenna is along the car: this far behind axle 1 with the A end
    /// leading, m (negative: ahead of it).
    pub gnss_antenna_m: f64,
}

impl Default for VehicleSettings {
    fn default() -> Self {
        let g = VehicleGeometry::default();
        VehicleSettings {
            axle_offsets_m: g.axle_offsets_m,
            wheel_diameter_m: g.wheel_diameter_m,
            gnss_antenna_m: g.gnss_antenna_m,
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
    /// The ONNX model; a relative path is relative to the configuration file. The default,
    /// with no configuration file, is `models/axlewatch-compact.onnx` of the working
    /// directory, or where there is none the same model built into the binary.
    pub path: PathBuf,
    /// If set, the model file's SHA-256 (64 hex digits) must be this: a pin against a
    /// swapped or corrupted model.
    pub sha256: String,
}

impl Default for ModelSettings {
    fn default() -> Self {
        ModelSettings {
            path: PathBuf::from(crate::model::BUILT_IN_MODEL_PATH),
            sha256: String::new(),
        }
    }
}

/// `[alarms]`: from window classifications to alarms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AlarmSettings {
    /// A window is a sighting of its most probable class when that is TSS2..TSS10 with at
    /// least this probability — for the impact classes (TSS2, 4, 5, 9, 10), of its likeliest
    /// defect class when the defect classes together (1 − P(TSS1)) have at least that
    /// class's value; index 0 is TSS1 and unused.
    pub min_confidence: [f64; CLASSES],
    /// Axles that must see a candidate (same rail, within `merge_radius_m`) before it is an
    /// alarm...
    pub min_confirmations: u32,
    /// ...unless one window alone is at least this sure — and, when `min_confirmations` is
    /// above 1, no other axle over that rail passed the spot with a clean window.
    pub high_confidence: f64,
    /// A sighting this close to where a window put a defect on its rail is that defect, m
    /// (an extended defect also takes the next window of an axle that saw it, wherever that
    /// one puts it).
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
    [0.0, 0.0, 0.5, 0.0, 0.0, 0.6, 0.5, 0.0, 0.5, 0.0];

impl Default for AlarmSettings {
    fn default() -> Self {
        // One sighting threshold for every class, chosen on the development routes with
        // model v8 (docs/results.md).
        AlarmSettings {
            min_confidence: [0.4; CLASSES],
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
    /// Records to a back office over MQTT.
    pub uplink: UplinkSettings,
}

/// `[uplink]`: every journalled record to a back office's MQTT broker (`src/uplink.rs`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UplinkSettings {
    /// The broker, `mqtt://HOST[:PORT]` (port 1883 by default) or over TLS
    /// `mqtts://HOST[:PORT]` (8883); empty: no uplink.
    pub url: String,
    /// With `mqtts://`: the certificate authority (PEM) the broker's certificate must be
    /// signed by; relative to the configuration file when relative.
    pub ca_file: PathBuf,
    /// With `mqtts://`, optional: this train's client certificate (PEM), for a broker that
    /// asks for one; with `key_file`.
    pub cert_file: PathBuf,
    /// The client certificate's private key (PEM: PKCS#8, PKCS#1 or SEC1).
    pub key_file: PathBuf,
    /// This train's name: the second level of the topics (`axlewatch/v1/TRAIN/track`) and
    /// of the MQTT client id (`axlewatch-TRAIN`). Needed with `url`.
    pub train: String,
    /// The topics' first levels, with the version of their payloads.
    pub topic_prefix: String,
    /// Seconds between attempts to reach the broker while it cannot be reached.
    pub retry_s: f64,
}

impl UplinkSettings {
    /// The TLS files, with their settings' names.
    pub fn tls_files(&self) -> crate::uplink::TlsFiles<'_> {
        crate::uplink::TlsFiles {
            keys: ["uplink.ca_file", "uplink.cert_file", "uplink.key_file"],
            paths: [&self.ca_file, &self.cert_file, &self.key_file],
        }
    }

    /// These settings with a command line's `--url`/`--uplink` and `--train`, checked.
    pub fn overridden(
        mut self,
        url: Option<&str>,
        train: Option<&str>,
    ) -> Result<UplinkSettings, String> {
        if let Some(u) = url {
            self.url = u.to_string();
        }
        if let Some(t) = train {
            self.train = t.to_string();
        }
        self.check()
            .map_err(|(key, value, reason)| format!("{key} = {value}: {reason}"))?;
        Ok(self)
    }

    /// The first value that cannot be used, as (key, value, why).
    pub fn check(&self) -> Result<(), (&'static str, String, String)> {
        if !self.url.is_empty() {
            self.tls_files().check("uplink.url", &self.url)?;
            if self.train.is_empty() || self.train.contains(['/', '+', '#']) {
                return Err((
                    "uplink.train",
                    format!("{:?}", self.train),
                    "the train's name is needed with uplink.url, without '/', '+' or '#'".into(),
                ));
            }
        }
        if !(self.retry_s.is_finite() && (0.1..=3600.0).contains(&self.retry_s)) {
            return Err((
                "uplink.retry_s",
                self.retry_s.to_string(),
                "must be 0.1 to 3600 s".into(),
            ));
        }
        if self.topic_prefix.is_empty() || self.topic_prefix.contains(['+', '#']) {
            return Err((
                "uplink.topic_prefix",
                format!("{:?}", self.topic_prefix),
                "must be a topic without wildcards".into(),
            ));
        }
        Ok(())
    }
}

impl Default for UplinkSettings {
    fn default() -> Self {
        UplinkSettings {
            url: String::new(),
            ca_file: PathBuf::new(),
            cert_file: PathBuf::new(),
            key_file: PathBuf::new(),
            train: String::new(),
            topic_prefix: "axlewatch/v1".into(),
            retry_s: 5.0,
        }
    }
}

/// Largest configuration file read.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// Where the installed service's configuration lives (the Debian package's conffile): the
/// default of `run` and `check`, and the journal's reader commands' when it exists.
pub const SYSTEM_CONFIG_PATH: &str = "/etc/axlewatch/axlewatch.toml";

/// `text` (TOML, called `origin` in errors) with the overrides of `env`
/// (`AXLEWATCH__SECTION__KEY=value`; `lists` are the keys whose value is a comma-separated
/// list), as `T`.
pub fn layered<T: serde::de::DeserializeOwned>(
    text: &str,
    origin: &str,
    env: impl IntoIterator<Item = (String, String)>,
    lists: &[&str],
) -> Result<T, SettingsError> {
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
    let mut env_source = config::Environment::with_prefix("AXLEWATCH")
        .prefix_separator("__")
        .separator("__")
        .try_parsing(true);
    // Only the keys named are lists: with a separator and no key named, the config crate
    // would split every value into one (a string setting would then be refused).
    if !lists.is_empty() {
        env_source = env_source.list_separator(",");
    }
    for k in lists {
        env_source = env_source.with_list_parse_key(k);
    }
    let c = b
        .add_source(env_source.source(Some(overrides)))
        .build()
        .map_err(|e| load(e.to_string()))?;
    c.try_deserialize().map_err(|e| load(e.to_string()))
}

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
        // The back office's settings (`axlewatch office`) are not the train's.
        let env = env
            .into_iter()
            .filter(|(k, _)| !k.starts_with("AXLEWATCH__OFFICE__"));
        let mut s: Settings = layered(
            text,
            origin,
            env,
            &[
                "can.interfaces",
                "vehicle.axle_offsets_m",
                "alarms.min_confidence",
                "alarms.min_alarm_confidence",
            ],
        )?;
        for p in [
            &mut s.model.path,
            &mut s.journal.path,
            &mut s.output.alarms_jsonl,
            &mut s.route.geojson,
            &mut s.can.record_dir,
            &mut s.uplink.ca_file,
            &mut s.uplink.cert_file,
            &mut s.uplink.key_file,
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
        if self.can.record_file_mb == 0 {
            return bad("can.record_file_mb", "0".into(), "must be at least 1");
        }
        if !(self.can.record_max_gb.is_finite()
            && self.can.record_max_gb * 1000.0 >= self.can.record_file_mb as f64)
        {
            return bad(
                "can.record_max_gb",
                self.can.record_max_gb.to_string(),
                "must hold at least one file of can.record_file_mb",
            );
        }
        if let Err((key, value, reason)) = self.uplink.check() {
            return bad(key, value, &reason);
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
        let a = self.vehicle.gnss_antenna_m;
        if !(o[0] - 10.0..=o[3] + 10.0).contains(&a) {
            return bad(
                "vehicle.gnss_antenna_m",
                a.to_string(),
                "the antenna is on the car: within 10 m of its outer axles",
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
            gnss_antenna_m: self.vehicle.gnss_antenna_m,
        }
    }
}

#[cfg(test)]
mod tests;
