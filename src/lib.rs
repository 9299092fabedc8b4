//! # axlewatch
//!
//! Onboard, real-time railway track-defect detection from axle-box vibration acceleration.
//!
//! The daemon's library, one module per concept: [`protocol`] (the CAN FD wire format),
//! [`candump`] (recorded runs), [`can_bus`] (SocketCAN source). Odometry, windowing, the streaming wavelet power spectrum, the
//! model, alarms, journal and configuration arrive with their issues.
#![deny(missing_docs)]

pub mod can_bus;
pub mod candump;
pub mod features;
pub mod image;
pub mod npy;
pub mod position;
pub mod protocol;
pub mod window;
pub mod wps;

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
