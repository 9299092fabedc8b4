//! `axlewatch uplink`: sends the journal's records not yet acknowledged by the back office's
//! MQTT broker (after a replay with `--uplink`, or a run whose link was down), and the
//! replay's own `--uplink`.

use crate::alarms_cmd::JournalArgs;
use anyhow::{bail, Context, Result};
use axlewatch::config::UplinkSettings;
use axlewatch::shutdown::Shutdown;
use axlewatch::uplink::{client_id, forward, Until, UplinkReport};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// `axlewatch uplink`.
#[derive(Debug, clap::Args)]
pub struct UplinkArgs {
    #[command(flatten)]
    journal: JournalArgs,
    /// The broker, `mqtt://HOST[:PORT]` or `mqtts://HOST[:PORT]` (TLS: `[uplink] ca_file`); default: `[uplink] url` of the configuration.
    #[arg(long, value_name = "URL")]
    url: Option<String>,
    /// The train's name in the topics; default: `[uplink] train`.
    #[arg(long, value_name = "ID")]
    train: Option<String>,
    /// Stop trying after this many seconds; what is not acknowledged by then keeps waiting.
    #[arg(long, default_value_t = 30.0, value_name = "S")]
    wait_s: f64,
}

/// What an uplink did, for the terminal.
pub struct Sent {
    url: String,
    journal: PathBuf,
    report: UplinkReport,
}

impl std::fmt::Display for Sent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let r = &self.report;
        write!(
            f,
            "uplink to {}: {} records acknowledged, {} waiting in {}",
            self.url,
            r.acknowledged,
            r.waiting,
            self.journal.display()
        )?;
        if r.connection_failures > 0 {
            write!(f, " ({} failed connections)", r.connection_failures)?;
        }
        if r.waiting > 0 {
            write!(
                f,
                "; `axlewatch uplink --db {}` sends them later",
                self.journal.display()
            )?;
        }
        Ok(())
    }
}

/// A `--wait-s`-like value (`flag` names it), as a duration.
pub fn wait_of(wait_s: f64, flag: &str) -> Result<Duration> {
    if !(wait_s.is_finite() && wait_s >= 0.0) {
        bail!("{flag} {wait_s}: must be 0 or more seconds");
    }
    Ok(Duration::from_secs_f64(wait_s))
}

/// Sends what waits in `journal` until it is all acknowledged, `wait` has passed or the
/// shutdown is asked for (Ctrl-C).
pub fn send_waiting(
    s: &UplinkSettings,
    journal: &Path,
    wait: Duration,
    shutdown: &Shutdown,
) -> Result<Sent> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the uplink's runtime")?;
    let until = Until::Drained(Instant::now() + wait, Some(shutdown.clone()));
    let report = rt
        .block_on(forward(s, journal, &client_id(s, false), until))
        .with_context(|| format!("uplink of {}", journal.display()))?;
    Ok(Sent {
        url: s.url.clone(),
        journal: journal.to_path_buf(),
        report,
    })
}

pub fn run(a: UplinkArgs, shutdown: Shutdown) -> Result<()> {
    let db = a.journal.existing()?;
    let s = crate::daemon::settings(a.journal.config_path().as_deref())?
        .uplink
        .overridden(a.url.as_deref(), a.train.as_deref())
        .map_err(|e| anyhow::anyhow!(e))?;
    if s.url.is_empty() {
        bail!(
            "no broker: give --url mqtt://HOST[:PORT], or a configuration with [uplink] url (--config, else {})",
            axlewatch::config::SYSTEM_CONFIG_PATH
        );
    }
    let sent = send_waiting(&s, &db, wait_of(a.wait_s, "--wait-s")?, &shutdown)?;
    println!("{sent}");
    if sent.report.waiting > 0 {
        return Err(crate::daemon::RunFailed(anyhow::anyhow!(
            "{} records could not be sent",
            sent.report.waiting
        ))
        .into());
    }
    Ok(())
}
