//! `axlewatch-sim faults`: a recorded run rewritten with faults.

use anyhow::{bail, Context, Result};
use axlewatch_sim::faults::{parse_numbers, FaultSpec, Injector, Span};
use axlewatch_wire::atomic_file::AtomicFile;
use axlewatch_wire::candump::{write_record, LogReader};
use std::path::{Path, PathBuf};

/// Options of `axlewatch-sim faults`.
#[derive(clap::Args)]
pub struct FaultArgs {
    /// The recorded run.
    pub log: PathBuf,
    /// Output log (RUN.truth.json is copied beside it).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Probability per frame of losing it.
    #[arg(long, default_value_t = 0.0)]
    pub loss: f64,
    /// ... of sending it twice.
    #[arg(long, default_value_t = 0.0)]
    pub duplicate: f64,
    /// ... of swapping it with the next frame.
    #[arg(long, default_value_t = 0.0)]
    pub reorder: f64,
    /// ... of changing one payload byte.
    #[arg(long, default_value_t = 0.0)]
    pub corrupt: f64,
    /// ... of cutting it to a shorter CAN FD length.
    #[arg(long, default_value_t = 0.0)]
    pub truncate: f64,
    /// ... of giving it an identifier the protocol does not use.
    #[arg(long, default_value_t = 0.0)]
    pub unknown_id: f64,
    /// A silent accelerometer, `CH:START_S:LEN_S` (seconds from the first frame; repeatable).
    #[arg(long)]
    pub silent: Vec<String>,
    /// Odometry missing, `START_S:LEN_S` (repeatable).
    #[arg(long)]
    pub odometry_dropout: Vec<String>,
    /// GNSS missing, `START_S:LEN_S` (repeatable).
    #[arg(long)]
    pub gnss_outage: Vec<String>,
    /// GNSS displaced north, `START_S:LEN_S:METRES` (repeatable).
    #[arg(long)]
    pub gnss_jump: Vec<String>,
    /// A sensor clock jump, `CH:AT_S:JUMP_S` (repeatable).
    #[arg(long)]
    pub clock_jump: Vec<String>,
}

fn nums(what: &str, s: &str, n: usize) -> Result<Vec<f64>> {
    parse_numbers(what, s, n).map_err(anyhow::Error::msg)
}

fn span(what: &str, s: &str) -> Result<Span> {
    let v = nums(what, s, 2)?;
    Ok(Span {
        start_s: v[0],
        len_s: v[1],
    })
}

impl FaultArgs {
    /// The fault specification, every value checked.
    pub fn spec(&self) -> Result<FaultSpec> {
        for (what, p) in [
            ("loss", self.loss),
            ("duplicate", self.duplicate),
            ("reorder", self.reorder),
            ("corrupt", self.corrupt),
            ("truncate", self.truncate),
            ("unknown-id", self.unknown_id),
        ] {
            if !(0.0..=1.0).contains(&p) {
                bail!("--{what} {p}: a probability in [0, 1]");
            }
        }
        let triples = |what: &str, v: &[String]| -> Result<Vec<Vec<f64>>> {
            v.iter().map(|s| nums(what, s, 3)).collect()
        };
        Ok(FaultSpec {
            seed: self.seed,
            loss: self.loss,
            duplicate: self.duplicate,
            reorder: self.reorder,
            corrupt: self.corrupt,
            truncate: self.truncate,
            unknown_id: self.unknown_id,
            silent: triples("silent", &self.silent)?
                .into_iter()
                .map(|v| {
                    (
                        v[0] as u8,
                        Span {
                            start_s: v[1],
                            len_s: v[2],
                        },
                    )
                })
                .collect(),
            odometry_dropout: self
                .odometry_dropout
                .iter()
                .map(|s| span("odometry-dropout", s))
                .collect::<Result<_>>()?,
            gnss_outage: self
                .gnss_outage
                .iter()
                .map(|s| span("gnss-outage", s))
                .collect::<Result<_>>()?,
            gnss_jump: triples("gnss-jump", &self.gnss_jump)?
                .into_iter()
                .map(|v| {
                    (
                        Span {
                            start_s: v[0],
                            len_s: v[1],
                        },
                        v[2],
                    )
                })
                .collect(),
            clock_jump: triples("clock-jump", &self.clock_jump)?
                .into_iter()
                .map(|v| (v[0] as u8, v[1], v[2]))
                .collect(),
        })
    }
}

pub fn run(a: &FaultArgs) -> Result<()> {
    inject_faults(&a.log, &a.out, a.spec()?)
}

/// Rewrites `log` into `out` with the faults of `spec` (atomically), copying its truth.
fn inject_faults(log: &Path, out: &Path, spec: FaultSpec) -> Result<()> {
    let input =
        std::fs::File::open(log).with_context(|| format!("cannot open {}", log.display()))?;
    let mut w =
        AtomicFile::create(out).with_context(|| format!("cannot write {}", out.display()))?;
    let mut inj = Injector::new(spec);
    let mut buf = Vec::new();
    let write_all = |buf: &mut Vec<_>, w: &mut AtomicFile| -> Result<()> {
        for r in buf.drain(..) {
            write_record(w, &r).with_context(|| format!("cannot write {}", out.display()))?;
        }
        Ok(())
    };
    for r in LogReader::new(std::io::BufReader::new(input), log.display().to_string()) {
        inj.push(r?, &mut buf);
        write_all(&mut buf, &mut w)?;
    }
    inj.finish(&mut buf);
    write_all(&mut buf, &mut w)?;
    w.commit()
        .with_context(|| format!("cannot write {}", out.display()))?;
    let stem = |p: &Path| {
        p.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let truth = log.with_file_name(format!("{}.truth.json", stem(log)));
    if truth.exists() {
        let dst = out.with_file_name(format!("{}.truth.json", stem(out)));
        std::fs::copy(&truth, &dst).with_context(|| format!("cannot write {}", dst.display()))?;
    }
    println!("{}", serde_json::to_string(&inj.counts)?);
    Ok(())
}
