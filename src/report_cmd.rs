//! `axlewatch report`: a journal's alarms, coverage and verdicts as one self-contained HTML
//! file (`axlewatch::report`).

use crate::alarms_cmd::{parse_time, JournalArgs};
use anyhow::{bail, Context, Result};
use axlewatch::journal::Journal;
use axlewatch::report::{html, ReportInput};
use axlewatch::route::Route;
use axlewatch_wire::utc::rfc3339;
use std::path::PathBuf;

/// `axlewatch report`.
#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    #[command(flatten)]
    journal: JournalArgs,
    /// The track map to draw the route from (default: `route.geojson` of --config; without
    /// one, the alarms are drawn at their own positions).
    #[arg(long)]
    route: Option<PathBuf>,
    /// A replay's `--json` output: its counters go into the report.
    #[arg(long)]
    replay: Option<PathBuf>,
    /// Only what was journalled at or after this time (RFC 3339 UTC or Unix seconds).
    #[arg(long)]
    since: Option<String>,
    /// The HTML file to write.
    #[arg(long, default_value = "report.html")]
    out: PathBuf,
}

pub fn run(a: ReportArgs) -> Result<()> {
    let db = a.journal.existing()?;
    let since_s = a
        .since
        .as_deref()
        .map(parse_time)
        .transpose()?
        .unwrap_or(f64::MIN);
    let route_path = match (&a.route, &a.journal.config) {
        (Some(p), _) => Some(p.clone()),
        (None, Some(c)) => {
            let g = crate::daemon::settings(Some(c))?.route.geojson;
            (!g.as_os_str().is_empty()).then_some(g)
        }
        (None, None) => None,
    };
    let route = route_path.map(|p| Route::from_geojson(&p)).transpose()?;
    let health = a
        .replay
        .as_ref()
        .map(|p| -> Result<serde_json::Map<String, serde_json::Value>> {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read {}", p.display()))?;
            let v: serde_json::Value = serde_json::from_str(&text)
                .with_context(|| format!("{}: not JSON", p.display()))?;
            match v.get("summary") {
                Some(serde_json::Value::Object(o)) => Ok(o.clone()),
                _ => bail!(
                    "{}: no summary (expected `axlewatch replay --json` output)",
                    p.display()
                ),
            }
        })
        .transpose()?;
    let j = Journal::open_existing(&db)?;
    let read = |e| anyhow::Error::new(e).context(format!("cannot read {}", db.display()));
    let alarms = j.since(since_s).map_err(read)?;
    let vehicle = j.vehicle_since(since_s).map_err(read)?;
    let coverage = j.coverage_since(since_s).map_err(read)?;
    let verdicts = j.latest_verdicts().map_err(read)?;
    let evidence = j.evidence_since(since_s).map_err(read)?;
    // A replay's summary is its run's counters at their end; without one, the journal's.
    let health: Vec<(String, serde_json::Map<String, serde_json::Value>)> =
        match (health, &a.replay) {
            (Some(h), Some(p)) => vec![(format!("counters of the replay ({})", p.display()), h)],
            _ => j
                .health_since(since_s)
                .map_err(read)?
                .into_iter()
                .map(|r| {
                    let heading = format!(
                        "counters of run {} ({} to {})",
                        r.source,
                        rfc3339(r.started_s),
                        rfc3339(r.time_s)
                    );
                    (heading, r.counters)
                })
                .collect(),
        };
    let title = db.file_name().map_or_else(
        || db.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let page = html(&ReportInput {
        title: &title,
        alarms: &alarms,
        vehicle: &vehicle,
        coverage: &coverage,
        verdicts: &verdicts,
        route: route.as_ref(),
        health: &health,
        evidence: &evidence,
    });
    axlewatch::atomic_file::write(&a.out, page.as_bytes())
        .with_context(|| format!("cannot write {}", a.out.display()))?;
    println!(
        "{}: {} track alarms, {} vehicle alarms, {} stretches of coverage",
        a.out.display(),
        alarms.len(),
        vehicle.len(),
        coverage.len()
    );
    Ok(())
}
