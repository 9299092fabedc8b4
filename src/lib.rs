//! # axlewatch
//!
//! Onboard, real-time railway track-defect detection from axle-box vibration acceleration.
//!
//! This crate will hold the daemon's library: CAN protocol, odometry, windowing, the
//! streaming wavelet power spectrum, the model, alarms, journal and configuration. So far the
//! workspace contains the signal simulator (`axlewatch-sim`); the modules arrive with their
//! issues.
#![deny(missing_docs)]

/// The ten track service states (TSS1..TSS10) the classifier distinguishes.
pub const TRACK_SERVICE_STATES: [&str; 10] = [
    "none",
    "local squats",
    "rail corrugation",
    "rail joints",
    "joint squats",
    "welding irregularity",
    "fastener defects",
    "rail corrugation & fastener defects",
    "local squats & fastener defects",
    "joint squats & fastener defects",
];
