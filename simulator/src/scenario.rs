//! Scenario files: the TOML description of one simulated run.
//!
//! Parsing ([`Scenario::from_toml_str`]) rejects unknown fields and kinds; validation
//! ([`Scenario::validate`]) rejects physically meaningless values. Every error names the field
//! (as a path such as `defect[2].depth_mm`) and the offending value.

use serde::Deserialize;
use std::path::Path;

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

/// A whole simulated run.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Seed of every random choice (irregularity, noise, speed jitter).
    pub seed: u64,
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

/// A track defect. `at_m` is always the chainage of the defect centre.
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DefectSpec {
    /// A local squat, S(x) = d/2·cos(2πx/L) − d/2 over its length.
    Squat {
        /// Centre chainage.
        at_m: f64,
        /// Rail(s).
        rail: RailSide,
        /// Length L.
        #[serde(default = "default_squat_length")]
        length_mm: f64,
        /// Depth d.
        #[serde(default = "default_squat_depth")]
        depth_mm: f64,
    },
    /// Corrugation, c(x) = d/2·sin(2πx/λ) over an extent, tapered over one wavelength at each end.
    Corrugation {
        /// Centre chainage.
        at_m: f64,
        /// Rail(s).
        rail: RailSide,
        /// Length of the corrugated stretch.
        extent_m: f64,
        /// Wavelength λ.
        wavelength_mm: f64,
        /// Peak-to-peak depth d.
        depth_mm: f64,
    },
    /// A dipped rail joint.
    Joint {
        /// Centre chainage (the joint gap).
        at_m: f64,
        /// Rail(s).
        rail: RailSide,
        /// Total length of the dip (2L).
        #[serde(default = "default_joint_length")]
        length_mm: f64,
        /// Depth d at the joint.
        #[serde(default = "default_joint_depth")]
        depth_mm: f64,
        /// Width of the open gap between the rail ends (0 = closed).
        #[serde(default)]
        gap_mm: f64,
        /// Height of the running-on rail end above the running-off one (> 0: the wheel meets
        /// a rising step, the impact case; < 0: it drops).
        #[serde(default)]
        step_mm: f64,
        /// Dip shape.
        #[serde(default)]
        shape: JointShape,
    },
    /// A dipped joint with a squat at the joint.
    JointSquat {
        /// Centre chainage.
        at_m: f64,
        /// Rail(s).
        rail: RailSide,
        /// Total length of the dip.
        #[serde(default = "default_joint_length")]
        length_mm: f64,
        /// Depth of the dip.
        #[serde(default = "default_joint_depth")]
        depth_mm: f64,
        /// Gap width.
        #[serde(default)]
        gap_mm: f64,
        /// Height of the running-on rail end above the running-off one.
        #[serde(default)]
        step_mm: f64,
        /// Length of the squat.
        #[serde(default = "default_squat_length")]
        squat_length_mm: f64,
        /// Depth of the squat.
        #[serde(default = "default_squat_depth")]
        squat_depth_mm: f64,
    },
    /// Thermite weld irregularity TW(x) = ±d/2·[1 − cos(πx/L)] over its length 2L.
    Weld {
        /// Centre chainage.
        at_m: f64,
        /// Rail(s).
        rail: RailSide,
        /// Total length (2L).
        #[serde(default = "default_weld_length")]
        length_mm: f64,
        /// Crest height; negative for a low weld.
        height_mm: f64,
    },
    /// Consecutive loosened or missing fasteners.
    Fastener {
        /// Centre chainage (the nearest fasteners are affected).
        at_m: f64,
        /// Rail(s).
        rail: RailSide,
        /// Number of consecutive fasteners (1..=3).
        #[serde(default = "default_fastener_count")]
        count: u32,
        /// Stiffness multiplier (0 = missing, 0.05–0.5 loosened).
        stiffness_factor: f64,
        /// Damping multiplier.
        damping_factor: f64,
    },
}

fn default_squat_length() -> f64 {
    30.0
}
fn default_squat_depth() -> f64 {
    0.3
}
fn default_joint_length() -> f64 {
    400.0
}
fn default_joint_depth() -> f64 {
    2.0
}
fn default_weld_length() -> f64 {
    500.0
}
fn default_fastener_count() -> u32 {
    2
}

/// Kinds of track defect, in the names the scenario uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DefectKind {
    /// Local squat.
    Squat,
    /// Corrugation.
    Corrugation,
    /// Dipped joint.
    Joint,
    /// Joint with squat.
    JointSquat,
    /// Weld irregularity.
    Weld,
    /// Fastener defect.
    Fastener,
}

impl DefectKind {
    /// The scenario name of the kind.
    pub fn name(self) -> &'static str {
        match self {
            DefectKind::Squat => "squat",
            DefectKind::Corrugation => "corrugation",
            DefectKind::Joint => "joint",
            DefectKind::JointSquat => "joint_squat",
            DefectKind::Weld => "weld",
            DefectKind::Fastener => "fastener",
        }
    }
}

impl DefectSpec {
    /// Kind of the defect.
    pub fn kind(&self) -> DefectKind {
        match self {
            DefectSpec::Squat { .. } => DefectKind::Squat,
            DefectSpec::Corrugation { .. } => DefectKind::Corrugation,
            DefectSpec::Joint { .. } => DefectKind::Joint,
            DefectSpec::JointSquat { .. } => DefectKind::JointSquat,
            DefectSpec::Weld { .. } => DefectKind::Weld,
            DefectSpec::Fastener { .. } => DefectKind::Fastener,
        }
    }

    /// Centre chainage.
    pub fn at_m(&self) -> f64 {
        match *self {
            DefectSpec::Squat { at_m, .. }
            | DefectSpec::Corrugation { at_m, .. }
            | DefectSpec::Joint { at_m, .. }
            | DefectSpec::JointSquat { at_m, .. }
            | DefectSpec::Weld { at_m, .. }
            | DefectSpec::Fastener { at_m, .. } => at_m,
        }
    }

    /// Rail side.
    pub fn rail(&self) -> RailSide {
        match *self {
            DefectSpec::Squat { rail, .. }
            | DefectSpec::Corrugation { rail, .. }
            | DefectSpec::Joint { rail, .. }
            | DefectSpec::JointSquat { rail, .. }
            | DefectSpec::Weld { rail, .. }
            | DefectSpec::Fastener { rail, .. } => rail,
        }
    }

    /// Half of the defect's extent along the track, metres.
    pub fn half_extent_m(&self, fastener_spacing_m: f64) -> f64 {
        match *self {
            DefectSpec::Squat { length_mm, .. } => length_mm / 2000.0,
            DefectSpec::Corrugation { extent_m, .. } => extent_m / 2.0,
            DefectSpec::Joint { length_mm, .. } => length_mm / 2000.0,
            DefectSpec::JointSquat {
                length_mm,
                squat_length_mm,
                ..
            } => length_mm.max(squat_length_mm) / 2000.0,
            DefectSpec::Weld { length_mm, .. } => length_mm / 2000.0,
            DefectSpec::Fastener { count, .. } => count as f64 * fastener_spacing_m / 2.0,
        }
    }

    /// The numeric fields with their names, for validation.
    fn sizes(&self) -> Vec<(&'static str, f64, Bound)> {
        use Bound::*;
        match *self {
            DefectSpec::Squat {
                length_mm,
                depth_mm,
                ..
            } => vec![
                ("length_mm", length_mm, Positive(500.0)),
                ("depth_mm", depth_mm, Positive(5.0)),
            ],
            DefectSpec::Corrugation {
                extent_m,
                wavelength_mm,
                depth_mm,
                ..
            } => vec![
                ("extent_m", extent_m, Positive(500.0)),
                ("wavelength_mm", wavelength_mm, Positive(2000.0)),
                ("depth_mm", depth_mm, Positive(5.0)),
            ],
            DefectSpec::Joint {
                length_mm,
                depth_mm,
                gap_mm,
                step_mm,
                ..
            } => vec![
                ("length_mm", length_mm, Positive(3000.0)),
                ("depth_mm", depth_mm, Positive(10.0)),
                ("gap_mm", gap_mm, NonNegative(30.0)),
                ("step_mm", step_mm, AtMost(3.0)),
            ],
            DefectSpec::JointSquat {
                length_mm,
                depth_mm,
                gap_mm,
                step_mm,
                squat_length_mm,
                squat_depth_mm,
                ..
            } => vec![
                ("length_mm", length_mm, Positive(3000.0)),
                ("depth_mm", depth_mm, Positive(10.0)),
                ("gap_mm", gap_mm, NonNegative(30.0)),
                ("step_mm", step_mm, AtMost(3.0)),
                ("squat_length_mm", squat_length_mm, Positive(500.0)),
                ("squat_depth_mm", squat_depth_mm, Positive(5.0)),
            ],
            DefectSpec::Weld {
                length_mm,
                height_mm,
                ..
            } => vec![
                ("length_mm", length_mm, Positive(3000.0)),
                ("height_mm", height_mm, NonZero(10.0)),
            ],
            DefectSpec::Fastener {
                count,
                stiffness_factor,
                damping_factor,
                ..
            } => vec![
                ("count", count as f64, Positive(3.0)),
                ("stiffness_factor", stiffness_factor, NonNegative(1.0)),
                ("damping_factor", damping_factor, NonNegative(1.0)),
            ],
        }
    }
}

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
    /// Parses and validates a scenario file.
    pub fn from_file(path: &Path) -> Result<Scenario, ScenarioError> {
        // Refused unread when huge: a scenario is a few kB, a mistaken path may name a disk image.
        let text = axlewatch_wire::input::read_text(path, MAX_SCENARIO_BYTES)?;
        let mut s = Self::from_toml_str(&text, &path.display().to_string())?;
        if let Some(p) = &s.track.path {
            let full = path.parent().unwrap_or(Path::new(".")).join(p);
            s.track.path = Some(full.display().to_string());
        }
        Ok(s)
    }

    /// Parses and validates scenario text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            origin: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        s.validate(origin)?;
        Ok(s)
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
mod tests {
    use super::*;

    pub(crate) const EXAMPLE: &str = r#"
seed = 7
sample_rate_hz = 10240
[vehicle]
preset = "metro-b"
payload = "aw2"
[track]
length_m = 2000.0
irregularity = "good"
fastener_spacing_m = 0.6
origin = { lat = 31.2000, lon = 121.4000 }
heading_deg = 90.0
[[speed]]
at_m = 0.0
mps = 15.0
[[speed]]
at_m = 2000.0
mps = 20.0
[[defect]]
kind = "squat"
at_m = 412.0
rail = "left"
length_mm = 30.0
depth_mm = 0.3
[[defect]]
kind = "corrugation"
at_m = 800.0
rail = "both"
extent_m = 6.0
wavelength_mm = 100.0
depth_mm = 0.2
[[defect]]
kind = "fastener"
at_m = 1200.0
rail = "both"
count = 2
stiffness_factor = 0.1
damping_factor = 0.1
[[defect]]
kind = "weld"
at_m = 1500.0
rail = "left"
length_mm = 500.0
height_mm = -1.2
[[defect]]
kind = "joint"
at_m = 1800.0
rail = "right"
length_mm = 400.0
depth_mm = 2.0
"#;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::from_toml_str(text, "test.toml")
    }

    fn err(text: &str) -> String {
        parse(text).unwrap_err().to_string()
    }

    #[test]
    fn issue_example_parses() {
        let s = parse(EXAMPLE).unwrap();
        assert_eq!(s.seed, 7);
        assert_eq!(s.vehicle.payload, Payload::Aw2);
        assert_eq!(s.defect.len(), 5);
        assert_eq!(s.defect[1].kind(), DefectKind::Corrugation);
        assert!((s.speed_at(1000.0) - 17.5).abs() < 1e-12);
        assert_eq!(s.speed_at(-5.0), 15.0);
        assert_eq!(s.speed_at(5000.0), 20.0);
    }

    #[test]
    fn unknown_kind_is_rejected_with_its_name() {
        let e = err(&EXAMPLE.replace("kind = \"squat\"", "kind = \"sqaut\""));
        assert!(e.contains("sqaut"), "{e}");
    }

    #[test]
    fn unknown_field_is_rejected_with_its_name() {
        let e = err(&EXAMPLE.replace("depth_mm = 0.3", "depht_mm = 0.3"));
        assert!(e.contains("depht_mm"), "{e}");
        let e = err(&EXAMPLE.replace("length_m = 2000.0", "length_m = 2000.0\nlenght = 3"));
        assert!(e.contains("lenght"), "{e}");
    }

    #[test]
    fn unknown_preset_is_rejected() {
        let e = err(&EXAMPLE.replace("metro-b", "metro-x"));
        assert!(e.contains("metro-x"), "{e}");
    }

    #[test]
    fn negative_or_zero_sizes_are_rejected_naming_field_and_value() {
        let e = err(&EXAMPLE.replace("depth_mm = 0.3", "depth_mm = -0.3"));
        assert!(
            e.contains("defect[0].depth_mm") && e.contains("-0.3"),
            "{e}"
        );
        let e = err(&EXAMPLE.replace("length_mm = 30.0", "length_mm = 0.0"));
        assert!(e.contains("defect[0].length_mm") && e.contains('0'), "{e}");
        let e = err(&EXAMPLE.replace("extent_m = 6.0", "extent_m = -1.0"));
        assert!(e.contains("defect[1].extent_m"), "{e}");
        let e = err(&EXAMPLE.replace("length_m = 2000.0", "length_m = 0.0"));
        assert!(e.contains("track.length_m"), "{e}");
        let e = err(&EXAMPLE.replace("height_mm = -1.2", "height_mm = 0.0"));
        assert!(e.contains("defect[3].height_mm"), "{e}");
        let e = err(&EXAMPLE.replace("stiffness_factor = 0.1", "stiffness_factor = -0.1"));
        assert!(e.contains("defect[2].stiffness_factor"), "{e}");
        let e = err(&EXAMPLE.replace("count = 2", "count = 0"));
        assert!(e.contains("defect[2].count"), "{e}");
    }

    #[test]
    fn non_positive_speed_is_rejected() {
        let e = err(&EXAMPLE.replace("mps = 15.0", "mps = 0.0"));
        assert!(e.contains("speed[0].mps") && e.contains("> 0"), "{e}");
        let e = err(&EXAMPLE.replace("mps = 20.0", "mps = -3.0"));
        assert!(e.contains("speed[1].mps") && e.contains("-3"), "{e}");
    }

    #[test]
    fn defect_outside_the_track_is_rejected() {
        let e = err(&EXAMPLE.replace("at_m = 412.0", "at_m = 2412.0"));
        assert!(e.contains("defect[0].at_m") && e.contains("2412"), "{e}");
        let e = err(&EXAMPLE.replace("at_m = 800.0", "at_m = 1.0"));
        assert!(e.contains("defect[1].at_m"), "{e}");
    }

    #[test]
    fn speed_points_must_increase() {
        let e = err(&EXAMPLE.replace("at_m = 2000.0\nmps = 20.0", "at_m = 0.0\nmps = 20.0"));
        assert!(e.contains("speed[1].at_m"), "{e}");
    }

    #[test]
    fn wheel_defects_are_checked() {
        let ok =
            format!("{EXAMPLE}\n[[wheel]]\naxle = 1\nrail = \"left\"\nflat_length_mm = 40.0\n");
        assert_eq!(parse(&ok).unwrap().wheel.len(), 1);
        let e = err(&ok.replace("axle = 1", "axle = 5"));
        assert!(e.contains("wheel[0].axle") && e.contains('5'), "{e}");
    }

    #[test]
    fn malformed_toml_reports_line() {
        let e = err("seed = \n");
        assert!(e.contains("test.toml") && e.contains("line 1"), "{e}");
    }
}
