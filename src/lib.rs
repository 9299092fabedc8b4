//! # axlewatch
//!
//! Onboard, real-time railway track-defect detection from axle-box vibration acceleration.
//!
//! The detector, one module per concept: [`can_bus`] (the SocketCAN source), [`locate`]
//! (where in its window a defect lies), [`model`] (the ONNX classifier), [`alarm`] (from
//! classified windows to alarms), [`geotag`] (alarms on the map, corrected as the run's
//! placement improves), [`sink`] (journal, publication, log, status), [`counters`] (what a
//! run counts), [`coverage`] (what it inspected), [`export`] (alarms as CSV, GeoJSON, KML), [`image`] (a window as a picture), [`journal`] (the SQLite alarm journal),
//! [`bus`] (iceoryx2 publication), [`config`] (the daemon's settings), [`shutdown`] (one for
//! the process, seen by every loop) and [`pipeline`] (the stages wired in a row) and [`report`] (a run's HTML report); [`office`] is the back office (many trains' records merged into the track's defects).
//!
//! Below it, in crates of their own: `axlewatch-wire` ([`protocol`], [`candump`], [`npy`],
//! [`atomic_file`], [`input`]), `axlewatch-position` ([`position`], [`axle_lag`], [`route`],
//! [`placement`]) and `axlewatch-signal` ([`wps`], [`window`], [`features`], [`wheel`]).
#![deny(missing_docs)]

pub mod alarm;
pub mod bus;
pub mod can_bus;
pub mod config;
pub mod counters;
pub mod coverage;
pub mod evidence;
pub mod export;
pub mod geotag;
pub mod image;
pub mod input_watch;
pub mod journal;
pub mod locate;
pub mod model;
pub mod office;
pub mod pipeline;
pub mod recording;
pub mod report;
pub mod shutdown;
pub mod sink;
pub mod uplink;

// The stages below the detector live in their own crates (the simulator builds on them
// without the detector's machinery); they are re-exported so that `axlewatch::wps` and the
// others stay where users of this library find them.
pub use axlewatch_position::{axle_lag, placement, position, route};
pub use axlewatch_signal::{features, wheel, window, wps};
pub use axlewatch_wire::{
    atomic_file, candump, end_quietly_on_closed_stdout, input, npy, protocol,
};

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
