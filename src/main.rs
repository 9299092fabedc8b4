//! `axlewatch`: the track-defect detection service's command line: `run` (the service),
//! `replay` (a recorded run through the same pipeline), `demo`, `alarms` (the journal, the
//! crew's verdicts), `eval-field` (precision from the verdicts), `report` (HTML),
//! `eval` (the model on a labelled set), `features` and `listen` (inspection).

use anyhow::{bail, Context, Result};
use axlewatch::can_bus::{run_source, Received, SourceStats};
use axlewatch::candump::{write_record, LogRecord};
use axlewatch::protocol::{DecodeStats, Frame, MAX_CHANNELS};
use axlewatch::shutdown::Shutdown;
use clap::{Parser, Subcommand};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant, UNIX_EPOCH};
use tokio::sync::mpsc;

/// Exit statuses (docs/reference.md, "Exit status"): a check the command ran failed (`eval`
/// below its gate) …
const EXIT_CHECK_FAILED: u8 = 1;
/// … what was handed over was refused before anything ran: usage, configuration, input …
const EXIT_REFUSED: u8 = 2;
/// … the work started and failed part way (the pipeline stopped, an output of the run could
/// not be written whole).
const EXIT_RUN_FAILED: u8 = 3;

mod alarms_cmd;
mod daemon;
mod demo_cmd;
mod eval_cmd;
mod features_cmd;
mod office_cmd;
mod replay_cmd;
mod report_cmd;
mod run_cmd;
mod score_cmd;
mod uplink_cmd;

/// A progress bar for a long command (`{bar}`-style `template`), hidden with `--quiet`.
fn progress_bar(quiet: bool, len: u64, template: &str) -> indicatif::ProgressBar {
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(len)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(template)
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar
}

#[derive(Parser)]
#[command(
    name = "axlewatch",
    version,
    about = "Onboard track-defect detection from axle-box vibration",
    after_help = "Exit status: 0 done; 1 a check failed (eval below its gate); 2 refused before \
                  anything ran (usage, configuration, input); 3 started and failed part way."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Log lines on stderr as text, or as one JSON object per line (for a log collector).
    #[arg(long, global = true, value_enum, default_value = "text")]
    log_format: LogFormat,
}

/// `--format` of the commands that print figures: a table for a terminal, or JSON (`--json`
/// elsewhere names a file the JSON is written to, as `replay --json FILE`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FiguresFormat {
    /// Lines and tables for a terminal.
    Text,
    /// One JSON document.
    Json,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum LogFormat {
    Text,
    Json,
}

#[derive(Subcommand)]
enum Command {
    /// The service: CAN interfaces → windows → DCNN → alarms (journal, iceoryx2, JSON lines).
    Run {
        /// The configuration (deploy/axlewatch.toml documents every key).
        #[arg(long, default_value = axlewatch::config::SYSTEM_CONFIG_PATH)]
        config: PathBuf,
        /// Stop after this many seconds (tests); default: until SIGTERM or SIGINT.
        #[arg(long, hide = true)]
        max_s: Option<f64>,
    },
    /// Check a configuration without starting: every key, the model it names (its pin and
    /// its features) and the track map; exit 0 when `run` would start with it, 2 if not.
    Check {
        /// The configuration.
        #[arg(long, default_value = axlewatch::config::SYSTEM_CONFIG_PATH)]
        config: PathBuf,
    },
    /// A recorded run (candump log) through the same pipeline; with RUN.truth.json beside it,
    /// recall, precision and localisation error against truth.
    Replay(replay_cmd::ReplayArgs),
    /// The whole chain on the bundled simulator: render, pipeline, iceoryx2, table vs truth,
    /// alarms.geojson and strip.png.
    Demo {
        /// Output directory.
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
        /// The scenario to render (default: the repository's demo scenario, or where it is
        /// not found the copy built into this binary).
        #[arg(long, default_value = demo_cmd::DEMO_SCENARIO_PATH)]
        scenario: PathBuf,
    },
    /// The journal's alarms (table, JSON, JSON lines, CSV, GeoJSON, KML) with the crew's
    /// verdicts; `alarms ack ID --as confirmed|false|repaired` records one.
    Alarms(alarms_cmd::AlarmsArgs),
    /// Precision by class of the alarms the crew acknowledged (`axlewatch alarms ack`).
    EvalField(alarms_cmd::EvalFieldArgs),
    /// A journal's alarms, coverage and verdicts as one HTML file that opens offline: the
    /// route, a strip chart per rail, the alarms' table, the vehicle alarms.
    Report(report_cmd::ReportArgs),
    /// Send the journal's records that the back office's MQTT broker has not acknowledged
    /// yet (track alarms, vehicle alarms, coverage), oldest first; exit 3 when some are left.
    Uplink(uplink_cmd::UplinkArgs),
    /// The back office: every train's records from the MQTT broker into a database, merged
    /// into the track's defects over many passes (`office serve`, `office defects`).
    #[command(subcommand)]
    Office(office_cmd::OfficeCommand),
    /// Receive axlewatch frames on CAN interfaces and account for every one of them.
    Listen {
        /// Interfaces (e.g. can0 can1).
        #[arg(required = true)]
        ifaces: Vec<String>,
        /// Stop after this many accelerometer blocks.
        #[arg(long)]
        blocks: Option<u64>,
        /// Stop after this long without any frame once frames have arrived.
        #[arg(long, default_value_t = 2.0)]
        idle_s: f64,
        /// Stop after this long in any case.
        #[arg(long, default_value_t = 3600.0)]
        max_s: f64,
        /// Write the received frames as a candump log.
        #[arg(long)]
        log: Option<PathBuf>,
    },
    /// Compute the windows of a recorded run: `windows.npy` [n, scales, columns] and `index.json`.
    Features {
        /// The recorded run (candump log); `RUN.truth.json` beside it adds labels and accuracy.
        log: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Track map (GeoJSON LineString): positions on the map instead of on the GNSS fixes
        /// (`axlewatch-sim render` writes RUN.route.geojson).
        #[arg(long)]
        route: Option<PathBuf>,
        /// With --route: route chainage of the run's start in metres, or `gnss` to find it
        /// from the fixes (as the daemon does when `[route] start_m` is not set).
        #[arg(long, default_value = "gnss", requires = "route")]
        route_start: String,
        /// Also draw every window as a PNG in DIR/png (frequency in Hz against chainage in m).
        #[arg(long)]
        png: bool,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Refuse a recording with a damaged line instead of skipping it.
        #[arg(long)]
        strict: bool,
    },
    /// Classify a labelled dataset (`axlewatch-sim dataset`): accuracy, per-class precision,
    /// recall and F1, confusion matrix.
    Eval(eval_cmd::EvalArgs),
    /// Score the alarms of simulated runs against their truth, pooled over the runs:
    /// per-class recall, right class, false alarms per km (95% interval), chainage error,
    /// vehicle alarms against the defective wheels.
    Score(score_cmd::ScoreArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if !matches!(cli.command, Command::Run { .. }) {
        axlewatch::end_quietly_on_closed_stdout();
    }
    let default_level = if matches!(cli.command, Command::Run { .. }) {
        "info"
    } else {
        "warn"
    };
    // Colour only on a terminal: under systemd stderr goes to the journal, where escape codes
    // are noise.
    let colour = std::io::IsTerminal::is_terminal(&std::io::stderr())
        && std::env::var_os("NO_COLOR").is_none();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_level));
    let logs = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(filter);
    match cli.log_format {
        LogFormat::Text => logs.with_ansi(colour).init(),
        LogFormat::Json => logs.json().with_current_span(true).init(),
    }
    // The one runtime of the process: the CAN sources, the signals, `listen`.
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("axlewatch: error: cannot start the runtime: {e}");
            return ExitCode::from(EXIT_RUN_FAILED);
        }
    };
    // Commands that drain what is in flight on SIGINT/SIGTERM; the others die of them.
    let shutdown = |deadline: Option<f64>| {
        Shutdown::on_signals(rt.handle(), deadline.map(Duration::from_secs_f64))
            .context("cannot install the signal handlers")
    };
    let r = match cli.command {
        Command::Run { config, max_s } => {
            shutdown(max_s).and_then(|s| run_cmd::run(&config, rt.handle(), s))
        }
        Command::Check { config } => run_cmd::check(&config),
        Command::Replay(a) => shutdown(None).and_then(|s| replay_cmd::run(a, s)),
        Command::Score(a) => score_cmd::run(&a),
        Command::Demo { out, scenario } => {
            shutdown(None).and_then(|s| demo_cmd::run(&out, &scenario, s))
        }
        Command::Alarms(a) => alarms_cmd::run(a),
        Command::EvalField(a) => alarms_cmd::eval_field(a),
        Command::Report(a) => report_cmd::run(a),
        Command::Uplink(a) => shutdown(None).and_then(|s| uplink_cmd::run(a, s)),
        Command::Office(c) => shutdown(None).and_then(|s| office_cmd::run(c, s)),
        Command::Listen {
            ifaces,
            blocks,
            idle_s,
            max_s,
            log,
        } => {
            shutdown(None).and_then(|s| rt.block_on(listen(ifaces, blocks, idle_s, max_s, log, s)))
        }
        Command::Features {
            log,
            out,
            route,
            route_start,
            png,
            quiet,
            strict,
        } => features_cmd::run(
            &log,
            &out,
            route.as_deref().map(|r| (r, route_start.as_str())),
            png,
            quiet,
            strict,
        ),
        Command::Eval(a) => match eval_cmd::run(a) {
            Ok(true) => Ok(()),
            Ok(false) => return ExitCode::from(EXIT_CHECK_FAILED),
            Err(e) => Err(e),
        },
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("axlewatch: error: {e:#}");
            if e.downcast_ref::<daemon::RunFailed>().is_some() {
                ExitCode::from(EXIT_RUN_FAILED)
            } else {
                ExitCode::from(EXIT_REFUSED)
            }
        }
    }
}

/// Per-channel accounting of accelerometer sequence counters.
#[derive(Default, Clone, serde::Serialize)]
struct ChannelCount {
    blocks: u64,
    gaps: u64,
    lost_blocks: u64,
    duplicates: u64,
    #[serde(skip)]
    last: Option<u16>,
}

async fn listen(
    ifaces: Vec<String>,
    blocks: Option<u64>,
    idle_s: f64,
    max_s: f64,
    log: Option<PathBuf>,
    mut shutdown: Shutdown,
) -> Result<()> {
    if !(idle_s > 0.0 && max_s > 0.0) {
        bail!("--idle-s and --max-s must be > 0");
    }
    run_cmd::check_interfaces(&ifaces, "the command line")?;
    let (tx, mut rx) = mpsc::channel::<Received>(8192);
    let stats: Vec<Arc<SourceStats>> = ifaces
        .iter()
        .map(|_| Arc::new(SourceStats::default()))
        .collect();
    let mut tasks = Vec::new();
    for (i, name) in ifaces.iter().enumerate() {
        tasks.push(tokio::spawn(run_source(
            name.clone(),
            i,
            tx.clone(),
            stats[i].clone(),
            shutdown.clone(),
        )));
    }
    drop(tx);
    let mut out = match &log {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("cannot write {}", p.display()))?,
        )),
        None => None,
    };
    let mut decode = DecodeStats::default();
    let mut chans = vec![ChannelCount::default(); MAX_CHANNELS as usize];
    let (mut odometry, mut gnss, mut status) = (0u64, 0u64, 0u64);
    let start = Instant::now();
    let mut last_frame: Option<Instant> = None;
    let mut total_blocks = 0u64;
    loop {
        let wait = match last_frame {
            Some(t) => Duration::from_secs_f64(idle_s).saturating_sub(t.elapsed()),
            None => Duration::from_secs_f64(max_s).saturating_sub(start.elapsed()),
        };
        // Biased: a frame already queued is counted before the idle time is judged over (after
        // a stall of this process the timer and the queue are ready at once).
        let msg = tokio::select! {
            biased;
            _ = shutdown.requested() => None,
            m = rx.recv() => m,
            _ = tokio::time::sleep(wait) => None,
        };
        let Some(m) = msg else { break };
        last_frame = Some(Instant::now());
        if let Some(w) = out.as_mut() {
            let d = m.rx_time.duration_since(UNIX_EPOCH).unwrap_or_default();
            let rec = LogRecord {
                sec: d.as_secs(),
                usec: d.subsec_micros(),
                iface: ifaces[m.iface].clone(),
                frame: m.frame.clone(),
            };
            write_record(w, &rec).context("cannot write the log")?;
        }
        match decode.decode(&m.frame) {
            Ok(Frame::Accel(a)) => {
                let c = &mut chans[a.channel as usize];
                c.blocks += 1;
                total_blocks += 1;
                if let Some(prev) = c.last {
                    let step = a.sequence.wrapping_sub(prev);
                    if step == 0 {
                        c.duplicates += 1;
                    } else if step != 1 {
                        c.gaps += 1;
                        c.lost_blocks += (step - 1) as u64;
                    }
                }
                c.last = Some(a.sequence);
            }
            Ok(Frame::Odometry(_)) => odometry += 1,
            Ok(Frame::Gnss(_)) => gnss += 1,
            Ok(Frame::Status(_)) => status += 1,
            Err(_) => {}
        }
        if blocks.is_some_and(|b| total_blocks >= b) || start.elapsed().as_secs_f64() > max_s {
            break;
        }
    }
    // Done listening (enough blocks, time, or a shutdown): the sources go with their sockets.
    for t in tasks {
        t.abort();
        let _ = t.await;
    }
    if let Some(mut w) = out {
        w.flush().context("cannot write the log")?;
    }
    let sources: Vec<serde_json::Value> = ifaces
        .iter()
        .zip(&stats)
        .map(|(n, s)| {
            let (frames, error_frames, dropped, read_errors, opens) = s.snapshot();
            serde_json::json!({"iface": n, "frames": frames, "error_frames": error_frames, "dropped": dropped,
                               "read_errors": read_errors, "opens": opens})
        })
        .collect();
    let report = serde_json::json!({
        "sources": sources,
        "decoded": decode.ok,
        "decode_errors": {"unknown_id": decode.unknown_id, "not_fd": decode.not_fd, "wrong_length": decode.wrong_length,
                          "channel_mismatch": decode.channel_mismatch, "out_of_range": decode.out_of_range},
        "accel": chans.iter().enumerate().filter(|(_, c)| c.blocks > 0)
            .map(|(i, c)| serde_json::json!({"channel": i, "blocks": c.blocks, "gaps": c.gaps, "lost_blocks": c.lost_blocks, "duplicates": c.duplicates}))
            .collect::<Vec<_>>(),
        "odometry": odometry, "gnss": gnss, "status": status,
        "elapsed_s": start.elapsed().as_secs_f64(),
    });
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}
