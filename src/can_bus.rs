//! SocketCAN: the daemon's CAN source — one tokio task per interface, kernel receive
//! timestamps, a bounded channel to the pipeline, error frames and drops counted, and
//! reopening with back-off when the interface goes away.

use crate::protocol::RawFrame;
use crate::shutdown::Shutdown;
pub use axlewatch_wire::socketcan_frame::{from_socketcan, to_socketcan};
use socketcan::SocketOptions;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime};
use tokio::sync::mpsc;

/// A frame as it arrived.
#[derive(Debug, Clone)]
pub struct Received {
    /// Index of the interface in the source list.
    pub iface: usize,
    /// Kernel receive time (socket-layer timestamp), or the read time where unavailable.
    pub rx_time: SystemTime,
    /// The frame.
    pub frame: RawFrame,
}

/// Counters of one CAN source, readable while it runs.
#[derive(Debug, Default)]
pub struct SourceStats {
    /// Data frames passed on.
    pub frames: AtomicU64,
    /// Error frames from the controller.
    pub error_frames: AtomicU64,
    /// Frames dropped because the pipeline channel was full.
    pub dropped: AtomicU64,
    /// Read errors (interface down, buffer overrun, ...).
    pub read_errors: AtomicU64,
    /// Successful (re)opens of the socket.
    pub opens: AtomicU64,
}

impl SourceStats {
    /// A snapshot `(frames, error_frames, dropped, read_errors, opens)`.
    pub fn snapshot(&self) -> (u64, u64, u64, u64, u64) {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        (
            g(&self.frames),
            g(&self.error_frames),
            g(&self.dropped),
            g(&self.read_errors),
            g(&self.opens),
        )
    }
}

/// First and largest wait between reopen attempts.
const BACKOFF: (Duration, Duration) = (Duration::from_millis(50), Duration::from_secs(2));
/// How often a streak of failed opens is warned of again.
const REPEAT_WARNING: Duration = Duration::from_secs(60);

/// Whether `iface` is up (`IFF_UP` in its sysfs flags); `None` where sysfs does not say.
fn is_up(iface: &str) -> Option<bool> {
    flags_up(&std::fs::read_to_string(format!("/sys/class/net/{iface}/flags")).ok()?)
}

/// `IFF_UP` of a sysfs `flags` file's text (`0x1003`, hexadecimal).
fn flags_up(text: &str) -> Option<bool> {
    let hex = text.trim().trim_start_matches("0x");
    Some(u32::from_str_radix(hex, 16).ok()? & 1 != 0)
}

/// Receives from `iface` until a shutdown is asked for, passing frames to `tx` (bounded; when
/// it is full the frame is dropped and counted rather than stalling the socket).
pub async fn run_source(
    iface: String,
    index: usize,
    tx: mpsc::Sender<Received>,
    stats: Arc<SourceStats>,
    shutdown: Shutdown,
) {
    use tracing::Instrument;
    // Instrumented, not entered: a span entered across an `.await` is lost after it.
    let span = tracing::info_span!("can_source", iface = %iface);
    receive(iface, index, tx, stats, shutdown)
        .instrument(span)
        .await
}

async fn receive(
    iface: String,
    index: usize,
    tx: mpsc::Sender<Received>,
    stats: Arc<SourceStats>,
    mut shutdown: Shutdown,
) {
    let mut backoff = BACKOFF.0;
    // A missing adapter is retried every 2 s for as long as it is missing: warn on the first
    // failure of a streak, then once a minute, not 30 times.
    let mut failing_since: Option<(std::time::Instant, u64)> = None;
    while !shutdown.is_requested() {
        // Not bound while it is down: an adapter being set up (added, its MTU set, brought
        // up) can bounce a socket bound too early.
        let opened = match is_up(&iface) {
            Some(false) => Err(std::io::Error::other("the interface is down")),
            _ => socketcan::tokio::CanFdSocket::open(&iface),
        };
        let sock = match opened {
            Ok(s) => s,
            Err(e) => {
                let now = std::time::Instant::now();
                let (since, tries) = failing_since.get_or_insert((now, 0));
                *tries += 1;
                if *tries == 1 || now.duration_since(*since) >= REPEAT_WARNING {
                    tracing::warn!(error = %e, tries = *tries, "cannot open CAN interface; retrying every {} s", BACKOFF.1.as_secs());
                    *since = now;
                } else {
                    tracing::debug!(error = %e, "cannot open CAN interface; retrying");
                }
                tokio::select! {
                    _ = tokio::time::sleep(backoff) => {}
                    _ = shutdown.requested() => {}
                }
                backoff = (backoff * 2).min(BACKOFF.1);
                continue;
            }
        };
        if let Err(e) = sock.set_recv_timestamp(true) {
            tracing::debug!(error = %e, "no kernel receive timestamps");
        }
        if let Err(e) = sock.set_error_filter_accept_all() {
            tracing::debug!(error = %e, "cannot subscribe to error frames");
        }
        stats.opens.fetch_add(1, Ordering::Relaxed);
        match failing_since.take() {
            Some((_, tries)) => {
                // The adapter came after a long wait: should it bounce while being set up, it
                // is reopened at once, not after the 2 s that wait had reached.
                backoff = BACKOFF.0;
                tracing::info!(tries, "CAN interface open")
            }
            None => tracing::info!("CAN interface open"),
        }
        loop {
            let r = tokio::select! {
                r = sock.read_frame_with_timestamp() => r,
                _ = shutdown.requested() => return,
            };
            match r {
                Ok((f, ts)) => {
                    backoff = BACKOFF.0;
                    match from_socketcan(&f) {
                        Ok(frame) => {
                            let msg = Received {
                                iface: index,
                                rx_time: ts,
                                frame,
                            };
                            match tx.try_send(msg) {
                                Ok(()) => {
                                    stats.frames.fetch_add(1, Ordering::Relaxed);
                                }
                                Err(mpsc::error::TrySendError::Full(_)) => {
                                    stats.dropped.fetch_add(1, Ordering::Relaxed);
                                }
                                Err(mpsc::error::TrySendError::Closed(_)) => return,
                            }
                        }
                        Err(word) => {
                            stats.error_frames.fetch_add(1, Ordering::Relaxed);
                            tracing::debug!(id_word = word, "CAN error frame");
                        }
                    }
                }
                Err(e) => {
                    stats.read_errors.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!(error = %e, "CAN read failed; reopening");
                    break;
                }
            }
        }
        tokio::select! {
            _ = tokio::time::sleep(backoff) => {}
            _ = shutdown.requested() => {}
        }
        backoff = (backoff * 2).min(BACKOFF.1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_interface_is_up_by_its_sysfs_flags() {
        assert_eq!(flags_up("0x1003\n"), Some(true));
        assert_eq!(flags_up("0x1002"), Some(false));
        assert_eq!(flags_up("up"), None);
        assert_eq!(is_up("no-such-interface-here"), None);
    }
}
