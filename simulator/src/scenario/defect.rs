//! The track defects a scenario places: their kinds, their parameters with the dataset's
//! defaults, and the ranges a physically meaningful one stays within.

use super::{Bound, JointShape, RailSide};
use serde::Deserialize;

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

    /// The defect as a run the other way along the track sees it: at the mirrored chainage
    /// of a track `length_m` long, on the other rail (left and right swap), a joint's
    /// running-on end the running-off one (the step's sign flips). A corrugation's waves
    /// keep their phase about the centre, so their crests move by half a wavelength at most.
    pub fn mirrored(&self, length_m: f64) -> DefectSpec {
        let mut d = self.clone();
        let other = |r: RailSide| match r {
            RailSide::Left => RailSide::Right,
            RailSide::Right => RailSide::Left,
            RailSide::Both => RailSide::Both,
        };
        match &mut d {
            DefectSpec::Squat { at_m, rail, .. }
            | DefectSpec::Corrugation { at_m, rail, .. }
            | DefectSpec::Weld { at_m, rail, .. }
            | DefectSpec::Fastener { at_m, rail, .. } => {
                *at_m = length_m - *at_m;
                *rail = other(*rail);
            }
            DefectSpec::Joint {
                at_m,
                rail,
                step_mm,
                ..
            }
            | DefectSpec::JointSquat {
                at_m,
                rail,
                step_mm,
                ..
            } => {
                *at_m = length_m - *at_m;
                *rail = other(*rail);
                *step_mm = -*step_mm;
            }
        }
        d
    }

    /// The depth a `[[growth]]` changes: a squat's, corrugation's or joint dip's
    /// `depth_mm`, a joint squat's `squat_depth_mm`; none for welds and fasteners.
    pub fn growing_depth(&self) -> Option<f64> {
        self.clone().growing_depth_mut().copied()
    }

    /// The depth a `[[growth]]` changes, to change it.
    pub fn growing_depth_mut(&mut self) -> Option<&mut f64> {
        match self {
            DefectSpec::Squat { depth_mm, .. }
            | DefectSpec::Corrugation { depth_mm, .. }
            | DefectSpec::Joint { depth_mm, .. } => Some(depth_mm),
            DefectSpec::JointSquat { squat_depth_mm, .. } => Some(squat_depth_mm),
            DefectSpec::Weld { .. } | DefectSpec::Fastener { .. } => None,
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
    pub(super) fn sizes(&self) -> Vec<(&'static str, f64, Bound)> {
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
