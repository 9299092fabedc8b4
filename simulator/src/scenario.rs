//! Scenario files: the TOML description of one simulated run.
//!
//! Parsing ([`Scenario::from_toml_str`]) rejects unknown fields and kinds; validation
//! ([`Scenario::validate`]) rejects physically meaningless values. Every error names the field
//! (as a path such as `defect[2].depth_mm`) and the offending value.

use serde::Deserialize;
use std::path::Path;

mod defect;
mod history;
pub use defect::{DefectKind, DefectSpec};
pub use history::{GrowthSpec, RepairSpec};

/// Why a scenario could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScenarioError {
    /// The file could not be read (missing, too large, not text).
    #[error("cannot read scenario {0}")]
    Io(#[from] axlewatch_wire::input::InputError),
    /// The TOML is malformed, or has an unknown field, kind or preset.
    #[error("scenario {origin}: {message}")]
    Parse {
        /// Where the text came from (file path or `<string>`).
        origin: String,
        /// The parser's message, with line and column.
        message: String,
    },
    /// A field has a value the simulator cannot use.
    #[error("scenario {origin}: invalid {field} = {value}: {reason}")]
    Invalid {
        /// Where the text came from.
        origin: String,
        /// Path of the field, e.g. `defect[1].depth_mm`.
        field: String,
        /// The value as written.
        value: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// A whole simulated run: a pass of a vehicle over a track. The track (`[track]`,
/// `[[defect]]`, `[[growth]]`, `[[repair]]`) may live in a file of its own, named by
/// `track_file`, so that many passes run over one track.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Seed of the run's random choices (sensor noise, speed jitter, GNSS errors), and of the
    /// track's irregularity unless `track.seed` is given.
    pub seed: u64,
    /// When the run starts: RFC 3339 (`2027-03-01T08:30:00Z`) or a day (`2027-03-01`, its
    /// midnight UTC); the defects' growth and repairs are taken at this date. Default:
    /// 2026-01-01T00:00:00Z, with the sizes as written.
    #[serde(default)]
    pub date: Option<String>,
    /// The track file (`[track]`, `[[defect]]`, `[[growth]]`, `[[repair]]`), relative to
    /// this file; only [`Scenario::from_file`] reads it.
    #[serde(default)]
    pub track_file: Option<String>,
    /// Which way the run goes along the track: `increasing` chainage (the default) or
    /// `decreasing`, from the track's far end back to its start over the same rails. The
    /// run's own chainage (`[[speed]]`, the truth, the odometer) always counts from where it
    /// starts; the track map written is the track's, so the run goes against its direction.
    #[serde(default)]
    pub direction: Direction,
    /// Output sample rate of the accelerometers.
    #[serde(default = "default_sample_rate_hz")]
    pub sample_rate_hz: f64,
    /// The vehicle.
    pub vehicle: VehicleSpec,
    /// The track.
    pub track: TrackSpec,
    /// Accelerometer model.
    #[serde(default)]
    pub sensor: SensorSpec,
    /// Piecewise-linear speed over chainage (at least one point).
    pub speed: Vec<SpeedPoint>,
    /// Relative amplitude of a slow random speed variation around the profile (0 = none).
    #[serde(default = "default_speed_jitter")]
    pub speed_jitter: f64,
    /// Track defects.
    #[serde(default)]
    pub defect: Vec<DefectSpec>,
    /// Wheel defects (flats, out-of-roundness).
    #[serde(default)]
    pub wheel: Vec<WheelDefectSpec>,
    /// How defects grow from `track.surveyed` on (applied to `defect` when the scenario is
    /// read: what is simulated and written to the truth is the defect at `date`).
    #[serde(default)]
    pub growth: Vec<GrowthSpec>,
    /// Defects removed from a date on (applied likewise).
    #[serde(default)]
    pub repair: Vec<RepairSpec>,
}

fn default_sample_rate_hz() -> f64 {
    10240.0
}
fn default_speed_jitter() -> f64 {
    0.01
}

/// Vehicle selection.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleSpec {
    /// Parameter preset.
    pub preset: Preset,
    /// Passenger load case.
    #[serde(default)]
    pub payload: Payload,
    /// Which end of the car leads: `a` (axle 1 first, the default) or `b` (axle 4 first,
    /// the odometry's REVERSE flag set and its counter counting down). Channels and
    /// `[[wheel]]` entries name the car's own axles and sides (left facing the A end).
    #[serde(default)]
    pub leading_end: LeadingEnd,
}

/// Which way a run goes along its track.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, serde::Serialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// From chainage 0 on.
    #[default]
    Increasing,
    /// From the far end back to chainage 0.
    Decreasing,
}

/// The end of the car that runs first.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, serde::Serialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum LeadingEnd {
    /// Axle 1 leads; the car's left is the left rail.
    #[default]
    A,
    /// Axle 4 leads; the car's left is the right rail.
    B,
}

impl LeadingEnd {
    /// The car's channel (`2 × (axle − 1) + side`, side 0 = the car's left) that the
    /// simulation's channel (axles from the front, sides in the direction of travel) is.
    pub fn car_channel(self, sim_channel: usize) -> usize {
        match self {
            LeadingEnd::A => sim_channel,
            LeadingEnd::B => 7 - sim_channel,
        }
    }
}

/// Vehicle parameter presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum Preset {
    /// A 19 m metro B car on two bogies, see `simulator/README.md`.
    #[serde(rename = "metro-b")]
    MetroB,
}

/// Passenger load cases (Chinese metro convention).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Payload {
    /// Empty car.
    Aw0,
    /// All seats taken.
    Aw1,
    /// Seated plus 6 standing passengers per m².
    #[default]
    Aw2,
    /// Seated plus 9 standing passengers per m² (crush load).
    Aw3,
}

/// Random vertical irregularity class.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum IrregularityClass {
    /// Perfectly smooth rails (for analytic checks).
    None,
    /// German low-interference spectrum and light roughness.
    #[default]
    Good,
    /// German high-interference spectrum and medium roughness.
    Fair,
    /// Twice the high-interference spectrum and heavy roughness.
    Poor,
}

/// The track.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackSpec {
    /// Length of the route; chainage runs from 0 to this.
    pub length_m: f64,
    /// Random irregularity class.
    #[serde(default)]
    pub irregularity: IrregularityClass,
    /// Distance between fasteners.
    #[serde(default = "default_fastener_spacing_m")]
    pub fastener_spacing_m: f64,
    /// Geographic position of chainage 0.
    #[serde(default = "default_origin")]
    pub origin: GeoPoint,
    /// Heading of the straight route, degrees clockwise from north.
    #[serde(default = "default_heading_deg")]
    pub heading_deg: f64,
    /// Alternatively, a GeoJSON file holding a LineString (relative to the scenario file).
    #[serde(default)]
    pub path: Option<String>,
    /// Where the track lies on the railway (`line`, `track`, `km_at_start`), written into
    /// the rendered track map; replaces what a `path` map says.
    #[serde(default)]
    pub location: Option<axlewatch_position::route::LineLocation>,
    /// The track's own seed (its random irregularity and asset register), so that passes
    /// with different run seeds run over the same rails. Default: the scenario's `seed`.
    #[serde(default)]
    pub seed: Option<u64>,
    /// The day the defects have the sizes written (RFC 3339 or `YYYY-MM-DD`): where a
    /// `[[growth]]` is given, a later pass sees them grown by then.
    #[serde(default)]
    pub surveyed: Option<String>,
}

fn default_fastener_spacing_m() -> f64 {
    0.6
}
pub(crate) fn default_origin() -> GeoPoint {
    GeoPoint {
        lat: 31.2,
        lon: 121.4,
    }
}
fn default_heading_deg() -> f64 {
    90.0
}

pub use axlewatch_position::route::GeoPoint;

/// Accelerometer model.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// White noise at the sensor output, RMS over the output band.
    #[serde(default = "default_noise_rms")]
    pub noise_rms_mps2: f64,
    /// Upper −3 dB frequency of the sensor (2nd-order Butterworth).
    #[serde(default = "default_bandwidth_hz")]
    pub bandwidth_hz: f64,
    /// Lower −3 dB frequency (AC coupling, 1st order).
    #[serde(default = "default_highpass_hz")]
    pub highpass_hz: f64,
}

fn default_noise_rms() -> f64 {
    0.05
}
fn default_bandwidth_hz() -> f64 {
    4500.0
}
fn default_highpass_hz() -> f64 {
    0.5
}

impl Default for SensorSpec {
    fn default() -> Self {
        Self {
            noise_rms_mps2: default_noise_rms(),
            bandwidth_hz: default_bandwidth_hz(),
            highpass_hz: default_highpass_hz(),
        }
    }
}

/// One point of the speed profile.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedPoint {
    /// Chainage of the point.
    pub at_m: f64,
    /// Speed there.
    pub mps: f64,
}

/// Which rail a defect lies on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum RailSide {
    /// Left rail in the direction of travel.
    Left,
    /// Right rail.
    Right,
    /// Both rails.
    Both,
}

impl RailSide {
    /// Whether the defect touches rail `index` (0 = left, 1 = right).
    pub fn covers(self, index: usize) -> bool {
        matches!(
            (self, index),
            (RailSide::Both, _) | (RailSide::Left, 0) | (RailSide::Right, 1)
        )
    }
}

/// Dip shape of a rail joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum JointShape {
    /// The study's cosine dip, J(x) = d/2·[1 + cos(πx/L)].
    #[default]
    Cosine,
    /// A V-shaped dip with straight flanks (total angle 2d/L), the shape Jenkins' formula assumes.
    Vee,
}

/// Largest scenario file read (thousands of defects fit in far less).
pub const MAX_SCENARIO_BYTES: u64 = 16 << 20;

#[derive(Clone, Copy)]
enum Bound {
    /// 0 < v <= max
    Positive(f64),
    /// 0 <= v <= max
    NonNegative(f64),
    /// v != 0, |v| <= max
    NonZero(f64),
    /// |v| <= max
    AtMost(f64),
}

impl Bound {
    fn check(self, v: f64) -> Result<(), String> {
        if !v.is_finite() {
            return Err("must be a finite number".into());
        }
        match self {
            Bound::Positive(max) if v <= 0.0 => Err(format!("must be > 0 (and <= {max})")),
            Bound::Positive(max) | Bound::NonNegative(max) if v > max => {
                Err(format!("must be <= {max}"))
            }
            Bound::NonNegative(_) if v < 0.0 => Err("must not be negative".into()),
            Bound::NonZero(_) if v == 0.0 => Err("must not be zero".into()),
            Bound::NonZero(max) | Bound::AtMost(max) if v.abs() > max => {
                Err(format!("magnitude must be <= {max}"))
            }
            _ => Ok(()),
        }
    }
}

/// A wheel defect on one wheel of the car.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WheelDefectSpec {
    /// Axle 1..=4, counted from the leading end.
    pub axle: u32,
    /// Side of the wheel (`left` or `right`).
    pub rail: RailSide,
    /// Length of a wheel flat (0 = none).
    #[serde(default)]
    pub flat_length_mm: f64,
    /// Radial amplitude of a harmonic out-of-roundness (0 = none).
    #[serde(default)]
    pub oor_amplitude_mm: f64,
    /// Harmonic order of the out-of-roundness (waves per revolution).
    #[serde(default = "default_oor_order")]
    pub oor_order: u32,
}

fn default_oor_order() -> u32 {
    3
}

impl Scenario {
    /// Parses and validates a scenario file (with the track file it names, relative to it).
    pub fn from_file(path: &Path) -> Result<Scenario, ScenarioError> {
        // Refused unread when huge: a scenario is a few kB, a mistaken path may name a disk image.
        let text = axlewatch_wire::input::read_text(path, MAX_SCENARIO_BYTES)?;
        let origin = path.display().to_string();
        let dir = path.parent().unwrap_or(Path::new("."));
        let (mut s, track_dir) = match history::track_file_of(&text, &origin)? {
            None => (Self::from_toml_str(&text, &origin)?, dir.to_path_buf()),
            Some(track) => {
                let track_path = dir.join(track);
                let track_text = axlewatch_wire::input::read_text(&track_path, MAX_SCENARIO_BYTES)?;
                let track_origin = track_path.display().to_string();
                let table = history::with_track(&text, &origin, &track_text, &track_origin)?;
                let origin = format!("{origin} (track {track_origin})");
                let s: Scenario =
                    table
                        .try_into()
                        .map_err(|e: toml::de::Error| ScenarioError::Parse {
                            origin: origin.clone(),
                            message: e.to_string().trim_end().to_string(),
                        })?;
                let track_dir = track_path.parent().unwrap_or(Path::new(".")).to_path_buf();
                (s.checked(&origin)?, track_dir)
            }
        };
        if let Some(p) = &s.track.path {
            let full = track_dir.join(p);
            s.track.path = Some(full.display().to_string());
        }
        Ok(s)
    }

    /// Parses and validates scenario text; `origin` names it in errors. A `track_file` needs
    /// [`Scenario::from_file`], which knows where to look for it.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            origin: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        s.checked(origin)
    }

    /// The defects' growth and repairs applied at the run's date, then every value checked.
    fn checked(mut self, origin: &str) -> Result<Scenario, ScenarioError> {
        if let Some(t) = &self.track_file {
            return Err(ScenarioError::Invalid {
                origin: origin.to_string(),
                field: "track_file".into(),
                value: format!("{t:?}"),
                reason: "a track file is read only with a scenario read from its file".into(),
            });
        }
        history::apply(&mut self, origin)?;
        if self.direction == Direction::Decreasing {
            // Defects where the run meets them; the geometry turns in `geo::route_of_run`,
            // the irregularity in the simulation.
            let l = self.track.length_m;
            self.defect = self.defect.iter().rev().map(|d| d.mirrored(l)).collect();
        }
        self.validate(origin)?;
        Ok(self)
    }

    /// The seed of the track's irregularity and register.
    pub fn track_seed(&self) -> u64 {
        self.track.seed.unwrap_or(self.seed)
    }

    /// Unix seconds of the run's start (`date`, default 2026-01-01T00:00:00Z).
    pub fn start_unix_s(&self) -> u64 {
        self.date
            .as_deref()
            .and_then(axlewatch_wire::utc::unix_s)
            .map_or(crate::render::RUN_EPOCH_S, |s| s.max(0.0) as u64)
    }

    /// Checks every value; the first problem is returned.
    pub fn validate(&self, origin: &str) -> Result<(), ScenarioError> {
        let bad = |field: String, value: String, reason: &str| ScenarioError::Invalid {
            origin: origin.to_string(),
            field,
            value,
            reason: reason.to_string(),
        };
        let pos = |field: &str, v: f64, lo: f64, hi: f64| {
            if !v.is_finite() || v < lo || v > hi {
                Err(bad(
                    field.to_string(),
                    v.to_string(),
                    &format!("must be between {lo} and {hi}"),
                ))
            } else {
                Ok(())
            }
        };
        pos("sample_rate_hz", self.sample_rate_hz, 2000.0, 100_000.0)?;
        pos("track.length_m", self.track.length_m, 1.0, 1.0e6)?;
        if self.track.length_m <= 0.0 {
            return Err(bad(
                "track.length_m".into(),
                self.track.length_m.to_string(),
                "must be > 0",
            ));
        }
        pos(
            "track.fastener_spacing_m",
            self.track.fastener_spacing_m,
            0.3,
            1.0,
        )?;
        pos("track.origin.lat", self.track.origin.lat, -89.0, 89.0)?;
        pos("track.origin.lon", self.track.origin.lon, -180.0, 180.0)?;
        pos("track.heading_deg", self.track.heading_deg, -360.0, 360.0)?;
        pos("speed_jitter", self.speed_jitter, 0.0, 0.2)?;
        pos(
            "sensor.noise_rms_mps2",
            self.sensor.noise_rms_mps2,
            0.0,
            100.0,
        )?;
        pos(
            "sensor.bandwidth_hz",
            self.sensor.bandwidth_hz,
            100.0,
            50_000.0,
        )?;
        pos("sensor.highpass_hz", self.sensor.highpass_hz, 0.0, 50.0)?;
        if self.sensor.bandwidth_hz >= 0.5 * self.sample_rate_hz * 0.999 {
            // The anti-alias filter caps the band anyway; a wider sensor is allowed.
        }
        if self.speed.is_empty() {
            return Err(bad(
                "speed".into(),
                "[]".into(),
                "at least one [[speed]] point is needed",
            ));
        }
        let mut last = f64::NEG_INFINITY;
        for (i, p) in self.speed.iter().enumerate() {
            if !p.mps.is_finite() || p.mps <= 0.0 {
                return Err(bad(
                    format!("speed[{i}].mps"),
                    p.mps.to_string(),
                    "speed must be > 0",
                ));
            }
            if p.mps > 60.0 {
                return Err(bad(
                    format!("speed[{i}].mps"),
                    p.mps.to_string(),
                    "above the 60 m/s this metro model is valid for",
                ));
            }
            if !p.at_m.is_finite() || p.at_m < 0.0 || p.at_m > self.track.length_m {
                return Err(bad(
                    format!("speed[{i}].at_m"),
                    p.at_m.to_string(),
                    &format!("must lie on the track, 0..={}", self.track.length_m),
                ));
            }
            if p.at_m <= last {
                return Err(bad(
                    format!("speed[{i}].at_m"),
                    p.at_m.to_string(),
                    "speed points must be in increasing chainage",
                ));
            }
            last = p.at_m;
        }
        for (i, d) in self.defect.iter().enumerate() {
            for (name, v, b) in d.sizes() {
                b.check(v)
                    .map_err(|reason| bad(format!("defect[{i}].{name}"), v.to_string(), &reason))?;
            }
            let half = d.half_extent_m(self.track.fastener_spacing_m);
            let at = d.at_m();
            if !at.is_finite() || at - half < 0.0 || at + half > self.track.length_m {
                return Err(bad(
                    format!("defect[{i}].at_m"),
                    at.to_string(),
                    &format!(
                        "the {} ({:.3} m long) must lie within the track 0..={} m",
                        d.kind().name(),
                        2.0 * half,
                        self.track.length_m
                    ),
                ));
            }
            if let DefectSpec::Weld { height_mm, .. } = *d {
                if !(-1.85..=1.5).contains(&height_mm) {
                    // The study's range; larger welds would be a rail break, not a weld.
                    return Err(bad(
                        format!("defect[{i}].height_mm"),
                        height_mm.to_string(),
                        "a weld is between -1.85 mm (low) and +1.5 mm (high)",
                    ));
                }
            }
        }
        for (i, w) in self.wheel.iter().enumerate() {
            if !(1..=4).contains(&w.axle) {
                return Err(bad(
                    format!("wheel[{i}].axle"),
                    w.axle.to_string(),
                    "axles are 1..=4",
                ));
            }
            if w.rail == RailSide::Both {
                return Err(bad(
                    format!("wheel[{i}].rail"),
                    "both".into(),
                    "a wheel is on the left or the right",
                ));
            }
            Bound::NonNegative(150.0)
                .check(w.flat_length_mm)
                .map_err(|r| {
                    bad(
                        format!("wheel[{i}].flat_length_mm"),
                        w.flat_length_mm.to_string(),
                        &r,
                    )
                })?;
            Bound::NonNegative(2.0)
                .check(w.oor_amplitude_mm)
                .map_err(|r| {
                    bad(
                        format!("wheel[{i}].oor_amplitude_mm"),
                        w.oor_amplitude_mm.to_string(),
                        &r,
                    )
                })?;
            if w.oor_order == 0 || w.oor_order > 40 {
                return Err(bad(
                    format!("wheel[{i}].oor_order"),
                    w.oor_order.to_string(),
                    "must be 1..=40",
                ));
            }
        }
        Ok(())
    }

    /// Speed profile at chainage `x_m` (held constant beyond the end points).
    pub fn speed_at(&self, x_m: f64) -> f64 {
        let pts = &self.speed;
        if x_m <= pts[0].at_m {
            return pts[0].mps;
        }
        for w in pts.windows(2) {
            if x_m <= w[1].at_m {
                let t = (x_m - w[0].at_m) / (w[1].at_m - w[0].at_m);
                return w[0].mps + t * (w[1].mps - w[0].mps);
            }
        }
        pts[pts.len() - 1].mps
    }
}

#[cfg(test)]
mod tests;
