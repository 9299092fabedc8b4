//! The axlewatch daemon. Its pipeline (CAN → windows → WPS → model → alarms) is not built
//! yet; the binary says so instead of pretending.

use std::process::ExitCode;

fn main() -> ExitCode {
    eprintln!(
        "axlewatch {}: the detection daemon is not implemented yet; the simulator is `axlewatch-sim` (see README.md)",
        env!("CARGO_PKG_VERSION")
    );
    ExitCode::from(2)
}
