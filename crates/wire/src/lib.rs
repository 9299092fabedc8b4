//! # axlewatch-wire
//!
//! What axlewatch reads and writes, shared by the daemon and the simulator without either's
//! machinery: [`protocol`] (the CAN FD frames), [`socketcan_frame`] (the same frames as the
//! kernel's types), [`candump`] (recorded runs), [`npy`] (NumPy arrays), [`utc`] (time
//! stamps), and the file discipline of every tool — [`input`] reads what users hand over with
//! a size limit, [`atomic_file`] makes each output appear whole or not at all.
#![deny(missing_docs)]

pub mod atomic_file;
pub mod candump;
pub mod input;
pub mod npy;
pub mod protocol;
pub mod socketcan_frame;
pub mod utc;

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
