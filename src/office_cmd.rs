//! `axlewatch office serve` (the back office: broker → database → defects over HTTP) and
//! `axlewatch office defects` (the defects a database's records make).

use crate::daemon::RunFailed;
use anyhow::{bail, Context, Result};
use axlewatch::office::ingest::{ingest, IngestReport};
use axlewatch::office::merge::{Defect, DefectState};
use axlewatch::office::store::{Database, Store};
use axlewatch::office::{
    defect_json, defects_geojson, defects_in, OfficeSettings, OFFICE_CONFIG_PATH,
};
use axlewatch::shutdown::Shutdown;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// `axlewatch office`.
#[derive(Debug, clap::Subcommand)]
pub enum OfficeCommand {
    /// Take every train's records from the MQTT broker (QoS 1, persistent session), keep them
    /// in the database and serve the defects over HTTP, until SIGTERM or Ctrl-C.
    Serve {
        /// The configuration (`[office]`: broker, database, http; deploy/office.toml).
        #[arg(long, default_value = OFFICE_CONFIG_PATH)]
        config: PathBuf,
    },
    /// The defects the database's records make: where, what, suspected / confirmed /
    /// cleared, passes, severity by pass and its growth.
    Defects(DefectsArgs),
}

/// `axlewatch office defects`.
#[derive(Debug, clap::Args)]
pub struct DefectsArgs {
    /// The database, `sqlite://PATH` (or a path) or `postgres://USER@HOST/DATABASE`; default:
    /// the configuration's.
    #[arg(long, value_name = "URL")]
    db: Option<String>,
    /// The configuration whose `[office]` names the database and the merge's settings.
    #[arg(long)]
    config: Option<PathBuf>,
    /// How to print them.
    #[arg(long, value_enum, default_value_t = Format::Table)]
    format: Format,
    /// Only defects in this state.
    #[arg(long, value_enum)]
    state: Option<StateArg>,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum Format {
    Table,
    Json,
    Geojson,
}

#[derive(Debug, Clone, Copy, PartialEq, clap::ValueEnum)]
enum StateArg {
    Suspected,
    Confirmed,
    Cleared,
}

fn settings(config: &Path) -> Result<OfficeSettings> {
    OfficeSettings::load(config, std::env::vars()).map_err(|e| anyhow::anyhow!(e))
}

pub fn run(c: OfficeCommand, shutdown: Shutdown) -> Result<()> {
    match c {
        OfficeCommand::Serve { config } => serve(&settings(&config)?, shutdown),
        OfficeCommand::Defects(a) => defects(a),
    }
}

fn serve(s: &OfficeSettings, shutdown: Shutdown) -> Result<()> {
    let db = Database::parse(&s.database, Path::new(""))?;
    // A TLS file that cannot be read is a refused configuration (exit 2); a database that
    // cannot be opened, or an ingest that fails, may mend (exit 3: the service is restarted).
    let tls = axlewatch::uplink::broker_of(&s.broker)?
        .tls
        .then(|| s.tls_files().read())
        .transpose()?;
    let mut store = Store::open(&db).map_err(|e| RunFailed(e.into()))?;
    let report = Arc::new(Mutex::new(IngestReport::default()));
    let http = (!s.http.is_empty())
        .then(|| {
            axlewatch::office::http::serve(
                &s.http,
                axlewatch::office::http::Served {
                    db: db.clone(),
                    rules: s.rules(),
                    ingest: report.clone(),
                },
                shutdown.clone(),
            )
        })
        .transpose()
        .map_err(|e| anyhow::anyhow!(e))?;
    eprintln!(
        "axlewatch office: records from {} into {}{}",
        s.broker,
        db.shown(),
        if s.http.is_empty() {
            String::new()
        } else {
            format!("; defects on http://{}/", s.http)
        }
    );
    // Multi-threaded for `block_in_place`: the database's calls block (the PostgreSQL client
    // runs a runtime of its own, which cannot start inside this one's thread otherwise).
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("cannot start the office's runtime")?;
    // A failed ingest (the database failing) ends the office with its error, the HTTP thread
    // with it: what was not acknowledged waits at the broker for the next start.
    rt.block_on(ingest(s, tls, &mut store, report.clone(), shutdown.clone()))
        .map_err(|e| RunFailed(e.into()))?;
    if let Some(h) = http {
        let _ = h.join();
    }
    let got = report.lock().expect("report lock").clone();
    eprintln!(
        "axlewatch office: stopped; {} messages received: {} new, {} revisions, {} already held, {} refused",
        got.received, got.new, got.revised, got.duplicates, got.rejected
    );
    Ok(())
}

fn defects(a: DefectsArgs) -> Result<()> {
    let (db, rules) = match (&a.db, &a.config) {
        (Some(url), c) => (
            Database::parse(url, Path::new(""))?,
            match c {
                Some(c) => settings(c)?.rules(),
                None => OfficeSettings::default().rules(),
            },
        ),
        (None, c) => {
            let c = c
                .clone()
                .unwrap_or_else(|| PathBuf::from(OFFICE_CONFIG_PATH));
            if a.config.is_none() && !c.exists() {
                bail!("no database: give --db sqlite://PATH (or postgres://USER@HOST/DATABASE), or --config FILE (else {OFFICE_CONFIG_PATH})");
            }
            let s = settings(&c)?;
            (Database::parse(&s.database, Path::new(""))?, s.rules())
        }
    };
    if let Database::Sqlite(path) = &db {
        if !path.exists() {
            bail!("no back-office database at {}", path.display());
        }
    }
    let mut got = defects_in(&mut Store::open(&db)?, &rules)?;
    if let Some(want) = a.state {
        let want = match want {
            StateArg::Suspected => DefectState::Suspected,
            StateArg::Confirmed => DefectState::Confirmed,
            StateArg::Cleared => DefectState::Cleared,
        };
        got.retain(|d| d.state == want);
    }
    let out = match a.format {
        Format::Table => table(&got),
        Format::Json => {
            serde_json::to_string_pretty(&got.iter().map(defect_json).collect::<Vec<_>>())? + "\n"
        }
        Format::Geojson => defects_geojson(&got).to_string() + "\n",
    };
    print!("{out}");
    Ok(())
}

fn table(defects: &[Defect]) -> String {
    let mut t = format!(
        "{:<16} {:<10} {:<8} {:<6} {:<6} {:>11} {:>6} {:<5} {:>6} {:>8} {:>10}\n",
        "id",
        "state",
        "line",
        "track",
        "rail",
        "route_m",
        "σ_m",
        "tss",
        "passes",
        "sev_dB",
        "dB/month"
    );
    for d in defects {
        t.push_str(&format!(
            "{:<16} {:<10} {:<8} {:<6} {:<6} {:>11.2} {:>6.2} {:<5} {:>6} {:>8} {:>10}\n",
            d.id,
            format!("{:?}", d.state).to_lowercase(),
            d.line,
            d.track,
            d.rail.name(),
            d.route_chainage_m,
            d.sigma_m,
            format!("TSS{}", d.tss),
            format!("{}/{}", d.passes_seen, d.passes_covered),
            d.severity_by_pass
                .last()
                .and_then(|p| p.severity_db)
                .map(|s| format!("{s:.1}"))
                .unwrap_or_default(),
            d.growth_db_per_month
                .map(|g| format!("{g:+.2}"))
                .unwrap_or_default(),
        ));
    }
    t.push_str(&format!("{} defects\n", defects.len()));
    t
}
