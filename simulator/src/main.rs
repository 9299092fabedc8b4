//! `axlewatch-sim`: simulate runs, validate the physics, measure speed.

use anyhow::{bail, Context, Result};
use axlewatch_sim::geo::{route_of_run, route_of_track};
use axlewatch_sim::scenario::Scenario;
use axlewatch_sim::sim::{SimOptions, Simulation, CHANNELS, CHANNEL_NAMES};
use axlewatch_sim::truth::Truth;
use axlewatch_sim::validation;
use axlewatch_wire::atomic_file::AtomicFile;
use axlewatch_wire::npy::{Dtype, Layout, NpyWriter};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

mod dataset_cmd;
mod faults_cmd;
mod play;

#[derive(Parser)]
#[command(
    name = "axlewatch-sim",
    version,
    about = "Vehicle–track dynamics simulator for axlewatch"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// `validate --format`: lines for a terminal or one JSON document (as `axlewatch score`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Figures {
    Text,
    Json,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate a scenario and write the axle-box signals as .npy files plus truth.json.
    Signals {
        /// Scenario TOML file.
        scenario: PathBuf,
        /// Output directory (created; files are replaced atomically).
        #[arg(long)]
        out: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Simulate a scenario and write the whole run as a candump log (plus RUN.truth.json).
    Render {
        /// Scenario TOML file.
        scenario: PathBuf,
        /// Output log file.
        #[arg(long)]
        out: PathBuf,
        /// Interface name for channels 0..=3 and all other frames; 4..=7 go on the next one.
        #[arg(long, default_value = "can0")]
        iface: String,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Also write RUN.assets.geojson: the track map with the scenario's welds and joints
        /// listed as landmarks (Point features with `kind` and `route_chainage_m`), as an
        /// infrastructure register lists them.
        #[arg(long)]
        assets: bool,
        /// With --assets: the share of welds and joints the register leaves out.
        #[arg(long, default_value_t = 0.0, value_parser = share)]
        assets_missing: f64,
        /// With --assets: the share it lists 2–10 m from where they are.
        #[arg(long, default_value_t = 0.0, value_parser = share)]
        assets_misplaced: f64,
    },
    /// Send a candump log on a CAN interface, paced like canplayer.
    Play {
        /// The log.
        log: PathBuf,
        /// The first bus, as for `render` and `live`: the log's interfaces in order go on
        /// IFACE and the next one (`can0` → `can0`, `can1`; `vcan0` → `vcan0`, `vcan1`).
        #[arg(long, required_unless_present = "map")]
        iface: Option<String>,
        /// `BUS=LOG`, as canplayer's assignment: the log's interface LOG goes on BUS
        /// (repeatable; with --iface, for the interfaces it names; a log interface named by
        /// neither is skipped).
        #[arg(long, value_name = "BUS=LOG")]
        map: Vec<String>,
        /// Speed-up (2.0 = twice as fast; 0 = as fast as possible).
        #[arg(long, default_value_t = 1.0)]
        rate: f64,
    },
    /// Rewrite a recorded run with faults: loss, duplicates, reordering, corruption,
    /// truncation, unknown ids, silent sensors, odometry dropout, GNSS outage and jumps,
    /// sensor clock jumps. Deterministic for a seed; prints what it did as JSON.
    Faults(faults_cmd::FaultArgs),
    /// Simulate a scenario and send its frames in real time.
    Live {
        /// Scenario TOML file.
        scenario: PathBuf,
        /// Interface for channels 0..=3 (4..=7 on the next).
        #[arg(long)]
        iface: String,
    },
    /// Generate labelled training windows, balanced over TSS1..TSS10, with the daemon's features.
    Dataset {
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Number of windows.
        #[arg(long)]
        n: usize,
        /// Seed.
        #[arg(long)]
        seed: u64,
        /// Speed range, `MIN..MAX` m/s.
        #[arg(long, default_value = "8..25")]
        speed_mps: String,
        /// Payloads, comma-separated (aw0..aw3).
        #[arg(long, default_value = "aw0,aw1,aw2,aw3")]
        payload: String,
        /// Irregularity classes, comma-separated.
        #[arg(long, default_value = "good,fair")]
        irregularity: String,
        /// Track service states the sites cycle through, comma-separated numbers 1..10
        /// (default: all ten, a balanced set); e.g. `2,7,9` adds examples of those classes.
        #[arg(long, value_delimiter = ',', num_args = 1..)]
        classes: Vec<u8>,
        /// Windows kept per defect site (of the four axles' one or two each): the windows of
        /// one site are near copies, so more sites with fewer windows each teach more.
        #[arg(long, default_value_t = 2)]
        windows_per_site: usize,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Write a random line-like route as a scenario file: sparse defect sites of every class
    /// 100–500 m apart, a random speed profile (8–25 m/s), payload and irregularity, and the
    /// wheel defects asked for on random wheels. Deterministic for a seed.
    Route {
        /// Seed of every choice.
        #[arg(long)]
        seed: u64,
        /// Route length, km.
        #[arg(long, default_value_t = 10.0)]
        km: f64,
        /// Irregularity classes one is drawn from, comma-separated (good, fair, poor).
        #[arg(long, default_value = "good,fair")]
        irregularity: String,
        /// Payloads one is drawn from, comma-separated (aw0..aw3).
        #[arg(long, default_value = "aw0,aw1,aw2,aw3")]
        payload: String,
        /// A wheel defect on a random wheel (repeatable).
        #[arg(long, value_enum)]
        wheel: Vec<axlewatch_sim::random_line::WheelDefectKind>,
        /// The way back: the seed's track run from its far end, every site mirrored (replay
        /// it with the forward run's map: it runs towards decreasing route chainage).
        #[arg(long)]
        back: bool,
        /// Which end of the car leads: b runs axle 4 first, with the odometry's REVERSE
        /// flag (as a shuttle runs back without turning).
        #[arg(long, value_enum, default_value = "a")]
        leading_end: axlewatch_sim::scenario::LeadingEnd,
        /// The scenario file to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Run the physics checks; exit 1 when a graded one fails.
    Validate {
        /// `json`: the checks as JSON.
        #[arg(long, value_enum, default_value_t = Figures::Text)]
        format: Figures,
    },
    /// Real-time factor and peak memory (metro-b, 8 channels, 20 m/s, one thread).
    Bench {
        /// Simulated track length of the speed run.
        #[arg(long, default_value_t = 400.0)]
        length_m: f64,
        /// Also compare peak memory of a 2 km and a 20 km run (each in a child process).
        #[arg(long)]
        memory: bool,
    },
    /// (internal) run a scenario of the given length and print the peak RSS.
    #[command(hide = true)]
    MemoryProbe { length_m: f64 },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    axlewatch_wire::end_quietly_on_closed_stdout();
    let result = match cli.command {
        Command::Signals {
            scenario,
            out,
            quiet,
        } => signals(&scenario, &out, quiet).map(|_| true),
        Command::Render {
            scenario,
            out,
            iface,
            quiet,
            assets,
            assets_missing,
            assets_misplaced,
        } => {
            let register = assets.then_some(axlewatch_sim::register::RegisterFaults {
                missing: assets_missing,
                misplaced: assets_misplaced,
            });
            render(&scenario, &out, &iface, quiet, register).map(|_| true)
        }
        Command::Play {
            log,
            iface,
            map,
            rate,
        } => play::play(&log, iface.as_deref(), &map, rate).map(|_| true),
        Command::Faults(a) => faults_cmd::run(&a).map(|_| true),
        Command::Live { scenario, iface } => play::live(&scenario, &iface).map(|_| true),
        Command::Dataset {
            out,
            n,
            seed,
            speed_mps,
            payload,
            irregularity,
            classes,
            windows_per_site,
            threads,
            quiet,
        } => dataset_cmd::run(
            &out,
            n,
            seed,
            &speed_mps,
            &payload,
            &irregularity,
            &classes,
            windows_per_site,
            threads,
            quiet,
        )
        .map(|_| true),
        Command::Route {
            seed,
            km,
            irregularity,
            payload,
            wheel,
            back,
            leading_end,
            out,
        } => route(
            seed,
            km,
            &irregularity,
            &payload,
            wheel,
            (back, leading_end),
            &out,
        )
        .map(|_| true),
        Command::Validate { format } => validate(format == Figures::Json),
        Command::Bench { length_m, memory } => bench(length_m, memory).map(|_| true),
        Command::MemoryProbe { length_m } => memory_probe(length_m).map(|_| true),
    };
    match result {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("axlewatch-sim: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn signals(path: &Path, out: &Path, quiet: bool) -> Result<()> {
    let scenario = Scenario::from_file(path)?;
    let route = route_of_run(&scenario)?;
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create output directory {}", out.display()))?;
    let mut sim = Simulation::new(&scenario, &SimOptions::default());
    let bar = track_progress(quiet, scenario.track.length_m, "simulating");
    let create = |name: &str, dtype, layout| {
        let p = out.join(name);
        NpyWriter::create(&p, dtype, layout)
            .with_context(|| format!("cannot write {}", p.display()))
    };
    let scalar = || Layout::Records(vec![]);
    let mut accel = create("accel.npy", Dtype::F32, Layout::Columns(CHANNELS))?;
    let mut time = create("time_s.npy", Dtype::F64, scalar())?;
    let mut chain = create("chainage_m.npy", Dtype::F64, scalar())?;
    let mut speed = create("speed_mps.npy", Dtype::F32, scalar())?;
    let truth = Truth::of(&scenario, &route);
    // Per defect: the largest |acceleration| of axle 1 on its rail within ±1 m of it.
    let mut peaks = vec![0f32; truth.defects.len()];
    let mut healthy = (0.0f64, 0u64);
    let mut n = 0u64;
    while let Some(s) = sim.next_sample() {
        let mut near = false;
        for (d, p) in truth.defects.iter().zip(peaks.iter_mut()) {
            if s.chainage_m > d.start_m - 1.0 && s.chainage_m < d.end_m + 1.0 {
                near = true;
                let ch = if d.rail == axlewatch_sim::scenario::RailSide::Right {
                    1
                } else {
                    0
                };
                *p = p.max(s.accel_mps2[ch].abs());
            }
        }
        if !near {
            healthy.0 += (s.accel_mps2[0] as f64).powi(2);
            healthy.1 += 1;
        }
        accel.push_f32(&s.accel_mps2)?;
        time.push_f64(&[s.time_s])?;
        chain.push_f64(&[s.chainage_m])?;
        speed.push_f32(&[s.speed_mps])?;
        n += 1;
        if n.is_multiple_of(4096) {
            bar.set_position(s.chainage_m as u64);
        }
    }
    bar.finish_and_clear();
    for w in [accel, time, chain, speed] {
        w.finish().context("cannot finish an output file")?;
    }
    write_json_atomic(
        &out.join("channels.json"),
        &serde_json::json!({
            "channels": CHANNEL_NAMES,
            "sample_rate_hz": scenario.sample_rate_hz,
            "unit": "m/s^2",
            "sign": "vertical, positive up",
        }),
    )?;
    write_json_atomic(&out.join("truth.json"), &truth)?;
    eprintln!(
        "wrote {n} samples × {CHANNELS} channels to {}",
        out.display()
    );
    if !quiet {
        let rms = (healthy.0 / healthy.1.max(1) as f64).sqrt();
        println!("healthy track: axle-1 RMS {rms:.2} m/s²");
        println!(
            "{:<12} {:>5} {:>6} {:>10} {:>10} {:>16}",
            "defect", "TSS", "rail", "start_m", "end_m", "axle-1 peak m/s²"
        );
        for (d, p) in truth.defects.iter().zip(&peaks) {
            println!(
                "{:<12} {:>5} {:>6} {:>10.2} {:>10.2} {:>16.1}",
                d.kind.name(),
                d.tss,
                format!("{:?}", d.rail).to_lowercase(),
                d.start_m,
                d.end_m,
                p
            );
        }
    }
    Ok(())
}

/// A share: a number in [0, 1].
fn share(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not a share in [0, 1]")),
    }
}

fn render(
    path: &Path,
    out: &Path,
    iface: &str,
    quiet: bool,
    register: Option<axlewatch_sim::register::RegisterFaults>,
) -> Result<()> {
    use axlewatch_sim::render::{Renderer, SensorErrors};
    let scenario = Scenario::from_file(path)?;
    let route = route_of_run(&scenario)?;
    let mut truth = Truth::of(&scenario, &route);
    // The track map a train would carry (its infrastructure register's geometry): the
    // track's route, chainage 0 at its start — where a run in the increasing direction
    // starts, and a run in the decreasing one ends.
    let track_route = route_of_track(&scenario.track)?;
    let length_m = scenario.track.length_m;
    let map = track_route.to_geojson(0.0, length_m);
    let assets_map = register.map(|faults| {
        let mut listed =
            axlewatch_sim::register::register(&truth.defects, faults, scenario.track_seed());
        if scenario.direction == axlewatch_sim::scenario::Direction::Decreasing {
            for l in &mut listed {
                l.route_chainage_m = (length_m - l.route_chainage_m).max(0.0);
            }
        }
        track_route.to_geojson_map(0.0, length_m, &listed)
    });
    let mut r = Renderer::new(&scenario, route, SensorErrors::default(), iface);
    let mut w =
        AtomicFile::create(out).with_context(|| format!("cannot write {}", out.display()))?;
    let bar = track_progress(quiet, scenario.track.length_m, "rendering");
    let mut n = 0u64;
    let t0 = scenario.start_unix_s() as f64;
    let speed0 = scenario.speed_at(0.0);
    while let Some(rec) = r.next_record() {
        axlewatch_wire::candump::write_record(&mut w, &rec)
            .with_context(|| format!("cannot write {}", out.display()))?;
        n += 1;
        if n.is_multiple_of(8192) {
            bar.set_position(((rec.time_s() - t0) * speed0).min(scenario.track.length_m) as u64);
        }
    }
    bar.finish_and_clear();
    w.commit()
        .with_context(|| format!("cannot write {}", out.display()))?;
    truth.trajectory = Some(r.trajectory().to_vec());
    let truth_path = truth_path_of(out);
    write_json_atomic(&truth_path, &truth)?;
    let map_path = sibling(out, "route.geojson");
    axlewatch_wire::atomic_file::write(&map_path, (map + "\n").as_bytes())
        .with_context(|| format!("cannot write {}", map_path.display()))?;
    if let Some(m) = assets_map {
        let p = sibling(out, "assets.geojson");
        axlewatch_wire::atomic_file::write(&p, (m + "\n").as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?;
        eprintln!("wrote the map with its welds and joints to {}", p.display());
    }
    eprintln!(
        "wrote {n} frames to {}, truth to {} and the route to {}",
        out.display(),
        truth_path.display(),
        map_path.display()
    );
    Ok(())
}

/// `RUN.log` → `RUN.truth.json`.
fn truth_path_of(log: &Path) -> PathBuf {
    sibling(log, "truth.json")
}

/// `RUN.log` → `RUN.{suffix}`.
fn sibling(log: &Path, suffix: &str) -> PathBuf {
    let stem = log
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    log.with_file_name(format!("{stem}.{suffix}"))
}

/// A progress bar over metres of track (hidden when `quiet` or not on a terminal).
fn track_progress(quiet: bool, length_m: f64, what: &'static str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(length_m.ceil() as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} m ({eta} left)")
            .expect("static template")
            .progress_chars("=> "),
    );
    bar.set_message(what);
    bar
}

fn write_json_atomic(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    let text = serde_json::to_string_pretty(value)? + "\n";
    axlewatch_wire::atomic_file::write(path, text.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))
}

fn route(
    seed: u64,
    km: f64,
    irregularity: &str,
    payload: &str,
    wheels: Vec<axlewatch_sim::random_line::WheelDefectKind>,
    (back, leading_end): (bool, axlewatch_sim::scenario::LeadingEnd),
    out: &Path,
) -> Result<()> {
    use axlewatch_sim::random_line::{scenario_toml, LineSpec, RUN_IN_M, RUN_OUT_M, SITE_GAP_M};
    let min_km = (RUN_IN_M + SITE_GAP_M.0 + RUN_OUT_M) / 1000.0;
    if !km.is_finite() || !(min_km..=1000.0).contains(&km) {
        bail!(
            "--km {km}: a route is {min_km}..=1000 km (room for a run-in, one site and a run-out)"
        );
    }
    let spec = LineSpec {
        seed,
        length_m: km * 1000.0,
        irregularity: dataset_cmd::parse_list("irregularity", irregularity)?,
        payloads: dataset_cmd::parse_list("payload", payload)?,
        wheels,
        back,
        leading_end,
    };
    let text = scenario_toml(&spec);
    // Checked as every scenario is: a generator bug must not write a file render refuses.
    Scenario::from_toml_str(&text, &out.display().to_string())?;
    axlewatch_wire::atomic_file::write(out, text.as_bytes())
        .with_context(|| format!("cannot write {}", out.display()))?;
    Ok(())
}

fn validate(json: bool) -> Result<bool> {
    let groups = validation::check_groups();
    // Hidden off a terminal, so piped or JSON output stays clean.
    let bar = ProgressBar::new(groups.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:20}] {pos}/{len} groups ({elapsed})")
            .expect("static template")
            .progress_chars("=> "),
    );
    let mut checks = Vec::new();
    for (name, run) in groups {
        bar.set_message(name);
        let group = run();
        if !json {
            bar.suspend(|| group.iter().for_each(print_check));
        }
        checks.extend(group);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let ok = checks.iter().all(|c| c.pass || !c.graded);
    if json {
        println!("{}", serde_json::to_string_pretty(&checks)?);
    } else {
        let graded = checks.iter().filter(|c| c.graded).count();
        let failed = checks.iter().filter(|c| c.graded && !c.pass).count();
        let deviations = checks.iter().filter(|c| !c.graded && !c.pass).count();
        println!(
            "{} passed, {} failed; {} figures reported ungraded (info: as the study, DEV: deviates from it), {} deviating",
            graded - failed,
            failed,
            checks.len() - graded,
            deviations
        );
    }
    Ok(ok)
}

fn print_check(c: &validation::Check) {
    println!(
        "{} {:<34} {:>11.4} {:<4} vs {:>11.4} {:<4} ({}) — {}; ref: {}",
        match (c.graded, c.pass) {
            (true, true) => "PASS",
            (true, false) => "FAIL",
            (false, true) => "info",
            (false, false) => "DEV ",
        },
        c.name,
        c.value,
        c.unit,
        c.reference,
        c.unit,
        c.tolerance,
        c.what,
        c.source
    );
}

fn bench_scenario(length_m: f64) -> Scenario {
    let text = format!(
        "seed = 5\n[vehicle]\npreset = \"metro-b\"\n[track]\nlength_m = {length_m}\nirregularity = \"good\"\n\
         [[speed]]\nat_m = 0.0\nmps = 20.0\n\
         [[defect]]\nkind = \"squat\"\nat_m = {}\nrail = \"left\"\n",
        length_m / 2.0
    );
    Scenario::from_toml_str(&text, "<bench>").expect("bench scenario is valid")
}

fn bench(length_m: f64, memory: bool) -> Result<()> {
    if length_m < 50.0 {
        bail!("--length-m {length_m} is too short for a meaningful figure (>= 50)");
    }
    let sc = bench_scenario(length_m);
    let start = Instant::now();
    let mut sim = Simulation::new(&sc, &SimOptions::default());
    let setup_s = start.elapsed().as_secs_f64();
    let t = Instant::now();
    let mut last = 0.0;
    let mut n = 0u64;
    while let Some(s) = sim.next_sample() {
        last = s.time_s;
        n += 1;
        std::hint::black_box(s);
    }
    let wall = t.elapsed().as_secs_f64();
    println!("metro-b, {CHANNELS} channels, 20 m/s, {length_m} m, one thread");
    println!("  simulated   {last:.2} s ({n} samples per channel)");
    println!("  wall        {wall:.2} s (+ {setup_s:.3} s set-up)");
    println!("  real-time factor {:.2} (target >= 5)", last / wall);
    println!("  peak RSS    {:.1} MiB", peak_rss_kib()? as f64 / 1024.0);
    if memory {
        let exe = std::env::current_exe()?;
        let mut rss = Vec::new();
        for len in [2000.0, 20000.0] {
            let outp = std::process::Command::new(&exe)
                .args(["memory-probe", &len.to_string()])
                .output()
                .context("cannot run the memory probe")?;
            let text = String::from_utf8_lossy(&outp.stdout);
            let kib: f64 = text
                .trim()
                .parse()
                .with_context(|| format!("memory probe said {text:?}"))?;
            println!(
                "  peak RSS of a {:>6.0} m run: {:.1} MiB",
                len,
                kib / 1024.0
            );
            rss.push(kib);
        }
        println!(
            "  20 km / 2 km peak RSS: {:.3} (target within 0.90..1.10)",
            rss[1] / rss[0]
        );
    }
    Ok(())
}

fn memory_probe(length_m: f64) -> Result<()> {
    let mut sim = Simulation::new(&bench_scenario(length_m), &SimOptions::default());
    while let Some(s) = sim.next_sample() {
        std::hint::black_box(s);
    }
    println!("{}", peak_rss_kib()?);
    Ok(())
}

fn peak_rss_kib() -> Result<u64> {
    let status =
        std::fs::read_to_string("/proc/self/status").context("cannot read /proc/self/status")?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .context("no VmHWM in /proc/self/status")
}
