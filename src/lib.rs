//! # axlewatch
//!
//! Onboard, real-time railway track-defect detection from axle-box vibration acceleration.
//!
//! The daemon's library, one module per concept: [`protocol`] (the CAN FD wire format),
//! [`candump`] (recorded runs), [`can_bus`] (SocketCAN source), [`position`] (odometry and
//! GNSS fusion), [`route`] (the track map), [`placement`] (the run on the map from every fix, alarms corrected as it improves), [`axle_lag`] (the odometer's scale from the axle spacing), [`wps`] (streaming wavelet power spectrum), [`window`] (distance windows),
//! [`features`] (frames to windows), [`model`] (the ONNX classifier), [`alarm`] (alarm
//! logic), [`wheel`] (wheel defects, which travel with the car), [`journal`] (SQLite alarm journal), [`bus`] (iceoryx2 publication), [`config`]
//! (the daemon's settings) and [`pipeline`] (all of them in a row); [`atomic_file`] makes
//! every output file appear whole or not at all, [`input`] reads the text files users hand
//! over with a size limit.
#![deny(missing_docs)]

pub mod alarm;
pub mod atomic_file;
pub mod axle_lag;
pub mod bus;
pub mod can_bus;
pub mod candump;
pub mod config;
pub mod features;
pub mod image;
pub mod input;
pub mod journal;
pub mod model;
pub mod npy;
pub mod pipeline;
pub mod placement;
pub mod position;
pub mod protocol;
pub mod route;
pub mod wheel;
pub mod window;
pub mod wps;

/// Lets a closed standard output (`axlewatch-sim validate | head`) end a command-line tool
/// quietly, as it ends other Unix tools, instead of a panic in `println!`. Rust starts
/// programs with SIGPIPE ignored; this restores the default. Not for the service (`run`),
/// which must see a write to a closed pipe as an error it can report, not die of it.
pub fn end_quietly_on_closed_stdout() {
    // SAFETY: setting a signal's disposition to its default installs no handler; called
    // before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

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
