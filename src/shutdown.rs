//! One shutdown for the whole process: SIGINT, SIGTERM (systemd's stop) or a deadline asks
//! for it once, and every loop sees it — async loops `select!` on [`Shutdown::requested`],
//! the blocking stages ask [`Shutdown::is_requested`] between frames. The source then ends,
//! and the pipeline drains the windows in flight before it returns.

use std::time::Duration;
use tokio::runtime::Handle;
use tokio::signal::unix::{signal, SignalKind};
use tokio::sync::watch;

/// A handle on the process's shutdown; clones see the same one.
#[derive(Debug, Clone)]
pub struct Shutdown {
    rx: watch::Receiver<bool>,
}

impl Shutdown {
    /// Asked for by SIGINT or SIGTERM, or once `deadline` has passed. The signal handlers
    /// are installed before this returns, so a signal from then on is never the default
    /// (immediate) death.
    pub fn on_signals(rt: &Handle, deadline: Option<Duration>) -> std::io::Result<Shutdown> {
        let _in_runtime = rt.enter();
        let mut interrupt = signal(SignalKind::interrupt())?;
        let mut terminate = signal(SignalKind::terminate())?;
        let (tx, rx) = watch::channel(false);
        rt.spawn(async move {
            let deadline = async {
                match deadline {
                    Some(d) => tokio::time::sleep(d).await,
                    None => std::future::pending().await,
                }
            };
            let why = tokio::select! {
                _ = interrupt.recv() => "SIGINT",
                _ = terminate.recv() => "SIGTERM",
                _ = deadline => "the time limit",
                _ = tx.closed() => return,
            };
            tracing::info!(
                by = why,
                "shutdown requested: draining the windows in flight"
            );
            let _ = tx.send(true);
        });
        Ok(Shutdown { rx })
    }

    /// A shutdown asked for by calling the returned function (tests, embedding); dropping
    /// the function asks for it too.
    pub fn manual() -> (Shutdown, impl Fn() + Send + Sync) {
        let (tx, rx) = watch::channel(false);
        (Shutdown { rx }, move || {
            let _ = tx.send(true);
        })
    }

    /// Whether it has been asked for (or whatever would ask is gone: the runtime ended).
    pub fn is_requested(&self) -> bool {
        *self.rx.borrow() || self.rx.has_changed().is_err()
    }

    /// Completes once it has been asked for (at once if it already has).
    pub async fn requested(&mut self) {
        // A dropped sender (its task ended with the runtime) is a shutdown too.
        let _ = self.rx.wait_for(|&asked| asked).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_clone_sees_it_and_waiters_wake() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let (shutdown, ask) = Shutdown::manual();
        let mut waiter = shutdown.clone();
        assert!(!shutdown.is_requested());
        let woke = rt.spawn(async move { waiter.requested().await });
        ask();
        rt.block_on(woke).unwrap();
        assert!(shutdown.is_requested());
        // Asked for before anyone waits: the wait ends at once.
        let mut late = shutdown.clone();
        rt.block_on(late.requested());
    }

    #[test]
    fn the_deadline_asks_for_it() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let mut s = Shutdown::on_signals(rt.handle(), Some(Duration::from_millis(20))).unwrap();
        assert!(!s.is_requested());
        rt.block_on(async {
            tokio::time::timeout(Duration::from_secs(5), s.requested())
                .await
                .expect("asked for by the deadline")
        });
        assert!(s.is_requested());
    }
}
