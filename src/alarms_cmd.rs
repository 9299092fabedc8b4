//! `axlewatch alarms`: the journal's alarms as a table, JSON, JSON lines, CSV, GeoJSON or KML,
//! with the crew's verdicts; `axlewatch alarms ack` records a verdict; `axlewatch eval-field`
//! grades the alarms by the verdicts.

use anyhow::{bail, Result};
use axlewatch::export::{self, Exported, Identified};
use axlewatch::journal::{Ack, FieldVerdict, Journal};
use std::path::{Path, PathBuf};

/// `axlewatch alarms`.
#[derive(Debug, clap::Args)]
pub struct AlarmsArgs {
    #[command(flatten)]
    journal: JournalArgs,
    /// Only alarms at or after this time (RFC 3339 UTC or Unix seconds).
    #[arg(long)]
    since: Option<String>,
    /// Output format (docs/interfaces.md: the CSV columns, the KML placemarks).
    #[arg(long, value_enum, default_value = "table")]
    format: Format,
    /// Track alarms, vehicle alarms (defective wheels), or the coverage (what was inspected).
    #[arg(long, value_enum, default_value = "track")]
    target: Target,
    #[command(subcommand)]
    action: Option<Action>,
}

/// Which journal.
#[derive(Debug, Clone, clap::Args)]
pub struct JournalArgs {
    /// The journal; default: journal.path of --config, else of the installed service's
    /// /etc/axlewatch/axlewatch.toml where there is one, else ./alarms.db.
    #[arg(long, global = true)]
    db: Option<PathBuf>,
    /// The configuration naming the journal.
    #[arg(long, global = true)]
    pub config: Option<PathBuf>,
}

impl JournalArgs {
    /// The journal's path: `--db`, or the configuration's `journal.path`.
    pub fn path(&self) -> Result<PathBuf> {
        self.path_beside(Path::new(axlewatch::config::SYSTEM_CONFIG_PATH))
    }

    /// [`Self::path`], refused unless a journal is there.
    pub fn existing(&self) -> Result<PathBuf> {
        let db = self.path()?;
        if !db.exists() {
            bail!(
                "no journal at {} (name one with --db, or a configuration whose journal.path is it with --config)",
                db.display()
            );
        }
        Ok(db)
    }

    /// The configuration these commands read: `--config`, else the installed service's
    /// where there is one.
    pub fn config_path(&self) -> Option<PathBuf> {
        self.config_beside(Path::new(axlewatch::config::SYSTEM_CONFIG_PATH))
    }

    fn config_beside(&self, system_config: &Path) -> Option<PathBuf> {
        self.config
            .clone()
            .or_else(|| system_config.exists().then(|| system_config.to_path_buf()))
    }

    /// [`Self::path`] with the installed configuration at `system_config`.
    fn path_beside(&self, system_config: &Path) -> Result<PathBuf> {
        if let Some(d) = &self.db {
            return Ok(d.clone());
        }
        let config = self.config_beside(system_config);
        Ok(crate::daemon::settings(config.as_deref())?.journal.path)
    }
}

#[derive(Debug, clap::Subcommand)]
enum Action {
    /// Record what the crew found at an alarm's site (a new row of the journal: the alarm
    /// itself is never changed).
    Ack {
        /// The alarm's id (`axlewatch alarms` lists them; track or vehicle).
        alarm_id: String,
        /// What was found.
        #[arg(long = "as", value_enum)]
        verdict: FieldVerdict,
        /// Free text: what was seen, the work order, a photo's name.
        #[arg(long)]
        note: Option<String>,
    },
}

/// `axlewatch eval-field`.
#[derive(Debug, clap::Args)]
pub struct EvalFieldArgs {
    #[command(flatten)]
    journal: JournalArgs,
    /// `json`: as JSON.
    #[arg(long, value_enum, default_value_t = crate::FiguresFormat::Text)]
    format: crate::FiguresFormat,
}

/// Which alarms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Target {
    /// Track defects.
    Track,
    /// Defective wheels of the car.
    Vehicle,
    /// Not alarms: the stretches of each rail the runs inspected, and why the others were
    /// not (too slow, degraded, no position, no data).
    Coverage,
}

/// Output formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Aligned columns, for a terminal.
    Table,
    /// One JSON array.
    Json,
    /// One JSON object per line.
    Jsonl,
    /// RFC 4180 with a header row.
    Csv,
    /// An RFC 7946 FeatureCollection of Points (track alarms).
    Geojson,
    /// A KML 2.2 document of Placemarks (track alarms).
    Kml,
}

/// Unix seconds of `2026-12-14T10:00:00Z` (RFC 3339; without an offset, UTC) or of a number.
pub fn parse_time(s: &str) -> Result<f64> {
    s.parse::<f64>()
        .ok()
        .or_else(|| axlewatch_wire::utc::unix_s(s))
        .ok_or_else(|| {
            anyhow::anyhow!(
                "--since {s:?}: expected RFC 3339 (2026-12-14T10:00:00Z) or Unix seconds"
            )
        })
}

pub fn run(args: AlarmsArgs) -> Result<()> {
    let db = args.journal.existing()?;
    if let Some(Action::Ack {
        alarm_id,
        verdict,
        note,
    }) = args.action
    {
        let time_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64());
        let ack = Ack {
            alarm_id,
            verdict,
            note,
            time_utc: axlewatch_wire::utc::rfc3339(time_s),
            time_s,
        };
        Journal::open(&db)?.acknowledge(&ack)?;
        println!(
            "{}: {} (journal {})",
            ack.alarm_id,
            ack.verdict.name(),
            db.display()
        );
        return Ok(());
    }
    let since_s = args
        .since
        .as_deref()
        .map(parse_time)
        .transpose()?
        .unwrap_or(f64::MIN);
    let j = Journal::open_existing(&db)?;
    let read = |e| anyhow::Error::new(e).context(format!("cannot read {}", db.display()));
    let verdicts = j.latest_verdicts().map_err(read)?;
    match args.target {
        Target::Track => {
            let alarms = j.since(since_s).map_err(read)?;
            let rows = export::with_verdicts(&alarms, &verdicts);
            match args.format {
                Format::Table => track_table(&rows, &db),
                Format::Geojson => print_json(&export::to_geojson(&rows), true),
                Format::Kml => {
                    let left_out = export::write_kml(&rows, std::io::stdout().lock())?;
                    if left_out > 0 {
                        eprintln!("{left_out} alarms without a position are not in the KML (no GNSS fix yet)");
                    }
                    Ok(())
                }
                f => write_rows(&rows, f),
            }
        }
        Target::Vehicle => {
            let alarms = j.vehicle_since(since_s).map_err(read)?;
            let rows = export::with_verdicts(&alarms, &verdicts);
            match args.format {
                Format::Table => vehicle_table(&rows, &db),
                Format::Geojson | Format::Kml => bail!(
                    "--target vehicle --format {}: a wheel defect has no place on the track (table, json, jsonl or csv)",
                    if args.format == Format::Kml { "kml" } else { "geojson" }
                ),
                f => write_rows(&rows, f),
            }
        }
        Target::Coverage => {
            let stretches = j.coverage_since(since_s).map_err(read)?;
            let rows = export::with_verdicts(&stretches, &verdicts);
            match args.format {
                Format::Table => coverage_table(&stretches, &db),
                Format::Geojson | Format::Kml => bail!(
                    "--target coverage --format {}: not yet (table, json, jsonl or csv)",
                    if args.format == Format::Kml {
                        "kml"
                    } else {
                        "geojson"
                    }
                ),
                f => write_rows(&rows, f),
            }
        }
    }
}

/// The coverage, one stretch a line, with the run's totals per rail.
fn coverage_table(stretches: &[axlewatch::coverage::Stretch], db: &Path) -> Result<()> {
    println!(
        "{:<6} {:>10} {:>10} {:<12} {:>12} {:>12} {:>10} {:>10}",
        "rail", "from_m", "to_m", "state", "route_from_m", "route_to_m", "km_from", "km_to"
    );
    let opt = |v: Option<f64>, digits: usize| v.map_or("-".into(), |v| format!("{v:.digits$}"));
    for s in stretches {
        println!(
            "{:<6} {:>10.1} {:>10.1} {:<12} {:>12} {:>12} {:>10} {:>10}",
            serde_json::to_value(s.rail)?.as_str().unwrap_or(""),
            s.from_m,
            s.to_m,
            s.state.name(),
            opt(s.route_from_m, 1),
            opt(s.route_to_m, 1),
            opt(s.km_from, 4),
            opt(s.km_to, 4),
        );
    }
    println!("{}", axlewatch::coverage::Summary::of(stretches));
    println!("{} stretches in {}", stretches.len(), db.display());
    Ok(())
}

fn print_json<T: serde::Serialize>(v: &T, pretty: bool) -> Result<()> {
    let text = if pretty {
        serde_json::to_string_pretty(v)?
    } else {
        serde_json::to_string(v)?
    };
    println!("{text}");
    Ok(())
}

/// JSON, JSON lines or CSV of either kind of alarm.
fn write_rows<A: Identified + serde::Serialize>(
    rows: &[Exported<A>],
    format: Format,
) -> Result<()> {
    match format {
        Format::Json => print_json(&rows.iter().map(export::to_json).collect::<Vec<_>>(), true),
        Format::Jsonl => rows
            .iter()
            .try_for_each(|r| print_json(&export::to_json(r), false)),
        Format::Csv => Ok(export::write_csv(rows, std::io::stdout().lock())?),
        _ => unreachable!("tables, GeoJSON and KML are written by the callers"),
    }
}

fn verdict_cell(v: Option<&Ack>) -> &'static str {
    v.map_or("-", |a| a.verdict.name())
}

fn track_table(rows: &[Exported<axlewatch::alarm::Alarm>], db: &Path) -> Result<()> {
    println!(
        "{:<24} {:>10} {:<5} {:<5} {:<36} {:>5} {:>5} {:>10} {:>11} {:>10} {:>9} {:>7} {:>3} {:<9}",
        "time_utc",
        "chainage_m",
        "rail",
        "tss",
        "class",
        "conf",
        "axles",
        "lat",
        "lon",
        "route_m",
        "km",
        "sigma_m",
        "rev",
        "verdict"
    );
    for r in rows {
        let a = r.alarm;
        println!(
            "{:<24} {:>10.2} {:<5} {:<5} {:<36} {:>5.2} {:>5} {:>10.6} {:>11.6} {:>10} {:>9} {:>7.2} {:>3} {:<9}",
            a.time_utc,
            a.chainage_m,
            serde_json::to_value(a.rail)?.as_str().unwrap_or(""),
            format!("TSS{}", a.tss),
            a.class,
            a.confidence,
            a.confirmations,
            a.lat,
            a.lon,
            a.route_chainage_m.map_or("-".into(), |m| format!("{m:.2}")),
            a.km.map_or("-".into(), |k| format!("{k:.4}")),
            a.position_sigma_m,
            a.revision,
            verdict_cell(r.verdict),
        );
    }
    println!("{} alarms in {}", rows.len(), db.display());
    Ok(())
}

/// The journal's vehicle alarms (defective wheels); they have no position of their own (a
/// wheel is everywhere the car is).
fn vehicle_table(rows: &[Exported<axlewatch::wheel::VehicleAlarm>], db: &Path) -> Result<()> {
    println!(
        "{:<24} {:>4} {:<5} {:<12} {:>10} {:>15} {:>9} {:<9}",
        "time_utc",
        "axle",
        "side",
        "defect",
        "chainage_m",
        "circumference_m",
        "coherence",
        "verdict"
    );
    for r in rows {
        let v = r.alarm;
        println!(
            "{:<24} {:>4} {:<5} {:<12} {:>10.1} {:>15.4} {:>9.2} {:<9}",
            v.time_utc,
            v.axle,
            serde_json::to_value(v.rail)?.as_str().unwrap_or(""),
            v.defect.name(),
            v.chainage_m,
            v.circumference_m,
            v.coherence,
            verdict_cell(r.verdict),
        );
    }
    println!("{} vehicle alarms in {}", rows.len(), db.display());
    Ok(())
}

/// Precision of one class from the crew's verdicts.
#[derive(Debug, Default, Clone, serde::Serialize)]
struct FieldPrecision {
    /// `TSS2`..`TSS10`, `wheel_flat` or `out_of_round`.
    class: String,
    alarms: usize,
    acknowledged: usize,
    confirmed: usize,
    repaired: usize,
    false_alarms: usize,
    /// (confirmed + repaired) / acknowledged; absent with none acknowledged.
    precision: Option<f64>,
    /// Wilson 95% interval of the precision.
    precision_95: Option<[f64; 2]>,
}

/// The Wilson score interval (95%) of a share `k` of `n`.
fn wilson_95(k: usize, n: usize) -> Option<[f64; 2]> {
    if n == 0 {
        return None;
    }
    let (z, n, p) = (1.959_964, n as f64, k as f64 / n as f64);
    let centre = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
    let half = z / (1.0 + z * z / n) * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    Some([(centre - half).max(0.0), (centre + half).min(1.0)])
}

/// `axlewatch eval-field`: precision by class of the alarms the crew acknowledged (the
/// latest verdict on each), with the alarms not yet acknowledged counted apart.
pub fn eval_field(args: EvalFieldArgs) -> Result<()> {
    let db = args.journal.existing()?;
    let j = Journal::open_existing(&db)?;
    let read = |e| anyhow::Error::new(e).context(format!("cannot read {}", db.display()));
    let verdicts = j.latest_verdicts().map_err(read)?;
    let mut by_class: std::collections::BTreeMap<(u8, String), FieldPrecision> = Default::default();
    let mut count = |order: u8, class: String, id: &str| {
        let c = by_class
            .entry((order, class.clone()))
            .or_insert_with(|| FieldPrecision {
                class,
                ..FieldPrecision::default()
            });
        c.alarms += 1;
        if let Some(v) = verdicts.get(id) {
            c.acknowledged += 1;
            match v.verdict {
                FieldVerdict::Confirmed => c.confirmed += 1,
                FieldVerdict::Repaired => c.repaired += 1,
                FieldVerdict::False => c.false_alarms += 1,
            }
        }
    };
    for a in j.since(f64::MIN).map_err(read)? {
        count(a.tss, format!("TSS{}", a.tss), &a.id);
    }
    for v in j.vehicle_since(f64::MIN).map_err(read)? {
        count(100, v.defect.name().to_string(), &v.id);
    }
    let rows: Vec<FieldPrecision> = by_class
        .into_values()
        .map(|mut c| {
            let right = c.confirmed + c.repaired;
            c.precision = (c.acknowledged > 0).then(|| right as f64 / c.acknowledged as f64);
            c.precision_95 = wilson_95(right, c.acknowledged);
            c
        })
        .collect();
    if args.format == crate::FiguresFormat::Json {
        return print_json(&rows, true);
    }
    println!(
        "{:<13} {:>6} {:>12} {:>9} {:>8} {:>6} {:>9}  95% interval",
        "class", "alarms", "acknowledged", "confirmed", "repaired", "false", "precision"
    );
    for c in &rows {
        println!(
            "{:<13} {:>6} {:>12} {:>9} {:>8} {:>6} {:>9}  {}",
            c.class,
            c.alarms,
            c.acknowledged,
            c.confirmed,
            c.repaired,
            c.false_alarms,
            c.precision
                .map_or("-".into(), |p| format!("{:.1}%", 100.0 * p)),
            c.precision_95.map_or("-".into(), |[lo, hi]| format!(
                "{:.1}..{:.1}%",
                100.0 * lo,
                100.0 * hi
            )),
        );
    }
    let (n, acked) = rows
        .iter()
        .fold((0, 0), |(n, k), c| (n + c.alarms, k + c.acknowledged));
    println!(
        "{acked} of {n} alarms acknowledged in {}; precision is over the acknowledged ones",
        db.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_journal_is_the_one_named_else_the_installed_services_else_here() {
        let dir = tempfile::tempdir().unwrap();
        let system = dir.path().join("axlewatch.toml");
        let args = |db: Option<&str>, config: Option<&Path>| JournalArgs {
            db: db.map(PathBuf::from),
            config: config.map(Path::to_path_buf),
        };
        let path = |a: JournalArgs| a.path_beside(&system).unwrap();
        assert_eq!(path(args(None, None)), PathBuf::from("alarms.db"));
        std::fs::write(
            &system,
            "[journal]\npath = \"/var/lib/axlewatch/alarms.db\"\n",
        )
        .unwrap();
        assert_eq!(
            path(args(None, None)),
            PathBuf::from("/var/lib/axlewatch/alarms.db")
        );
        let other = dir.path().join("other.toml");
        std::fs::write(&other, "[journal]\npath = \"j.db\"\n").unwrap();
        assert_eq!(path(args(None, Some(&other))), dir.path().join("j.db"));
        assert_eq!(
            path(args(Some("x.db"), Some(&other))),
            PathBuf::from("x.db")
        );
    }

    #[test]
    fn wilson_interval_brackets_the_share() {
        assert_eq!(wilson_95(0, 0), None);
        let [lo, hi] = wilson_95(9, 10).unwrap();
        assert!(lo < 0.9 && hi > 0.9 && lo > 0.55 && hi < 1.0, "{lo} {hi}");
        let [lo, hi] = wilson_95(0, 5).unwrap();
        assert!(lo.abs() < 1e-12 && (0.4..0.5).contains(&hi), "{lo} {hi}");
    }

    #[test]
    fn times_parse_both_ways() {
        assert_eq!(parse_time("0").unwrap(), 0.0);
        assert_eq!(parse_time("1970-01-01T00:00:00Z").unwrap(), 0.0);
        assert_eq!(
            parse_time("2025-12-14T00:00:00.25Z").unwrap(),
            1_765_670_400.25
        );
        assert_eq!(parse_time("2000-02-29").unwrap(), 951_782_400.0);
        assert!(parse_time("yesterday")
            .unwrap_err()
            .to_string()
            .contains("yesterday"));
    }
}
