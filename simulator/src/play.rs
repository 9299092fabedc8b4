//! Sending frames on SocketCAN interfaces: `play` (a recorded log, paced like canplayer)
//! and `live` (a simulation rendered and sent in real time).

use anyhow::{bail, Context, Result};
use axlewatch_sim::geo::route_of_track;
use axlewatch_sim::render::{Renderer, SensorErrors};
use axlewatch_sim::scenario::Scenario;
use axlewatch_wire::candump::{LogReader, LogRecord};
use axlewatch_wire::socketcan_frame::to_socketcan;
use socketcan::{CanFdSocket, Socket};
use std::collections::HashMap;
use std::io::BufReader;
use std::path::Path;
use std::time::{Duration, Instant};

/// Open sockets by interface name.
struct Sender {
    sockets: HashMap<String, CanFdSocket>,
    map: HashMap<String, String>,
    default: Option<String>,
    sent: u64,
    /// Frames not sent because the interface was down.
    lost_down: u64,
}

impl Sender {
    fn new(ifaces: &[String]) -> Result<Sender> {
        let mut map = HashMap::new();
        let mut default = None;
        for i in ifaces {
            match i.split_once('=') {
                Some((log, bus)) => {
                    map.insert(log.to_string(), bus.to_string());
                }
                None => default = Some(i.clone()),
            }
        }
        Ok(Sender {
            sockets: HashMap::new(),
            map,
            default,
            sent: 0,
            lost_down: 0,
        })
    }

    fn target(&self, log_iface: &str) -> Option<String> {
        self.map
            .get(log_iface)
            .cloned()
            .or_else(|| self.default.clone())
    }

    fn send(&mut self, rec: &LogRecord) -> Result<()> {
        let Some(bus) = self.target(&rec.iface) else {
            return Ok(()); // interface not mapped: skipped, as canplayer does
        };
        if !self.sockets.contains_key(&bus) {
            let s = CanFdSocket::open(&bus).with_context(|| {
                format!("cannot open CAN interface {bus:?} (does it exist and is it up? see deploy/vcan-setup.sh)")
            })?;
            self.sockets.insert(bus.clone(), s);
        }
        let sock = &self.sockets[&bus];
        let frame = to_socketcan(&rec.frame).with_context(|| {
            format!("frame with id 0x{:X} cannot be sent on a bus", rec.frame.id)
        })?;
        // The kernel's queue can be momentarily full: retry briefly rather than lose a frame.
        let mut tries = 0;
        loop {
            match sock.write_frame(&frame) {
                Ok(()) => break,
                Err(e) if e.raw_os_error() == Some(ENOBUFS) && tries < 1000 => {
                    tries += 1;
                    std::thread::sleep(Duration::from_micros(200));
                }
                // A bus that is down loses the frame, as a real one would; keep playing.
                Err(e) if e.raw_os_error() == Some(ENETDOWN) => {
                    if self.lost_down == 0 {
                        eprintln!(
                            "axlewatch-sim: {bus} is down; frames are lost until it is up again"
                        );
                    }
                    self.lost_down += 1;
                    return Ok(());
                }
                Err(e) => return Err(e).with_context(|| format!("cannot send on {bus}")),
            }
        }
        self.sent += 1;
        Ok(())
    }
}

/// Linux errno values (x86-64/aarch64 generic).
const ENOBUFS: i32 = 105;
const ENETDOWN: i32 = 100;

fn wait_until(start: Instant, offset_s: f64) {
    let target = start + Duration::from_secs_f64(offset_s.max(0.0));
    let now = Instant::now();
    if target > now {
        std::thread::sleep(target - now);
    }
}

/// Sends a log; `rate` 0 sends as fast as possible.
pub fn play(log: &Path, ifaces: &[String], rate: f64) -> Result<()> {
    if !(rate >= 0.0 && rate.is_finite()) {
        bail!("--rate {rate} must be a finite number >= 0");
    }
    // A bad log fails before anything reaches the bus.
    axlewatch_wire::candump::check_log(log)?;
    let file =
        std::fs::File::open(log).with_context(|| format!("cannot open {}", log.display()))?;
    let mut sender = Sender::new(ifaces)?;
    let start = Instant::now();
    let mut t0 = None;
    for rec in LogReader::new(BufReader::new(file), log.display().to_string()) {
        let rec = rec?;
        let t = rec.time_s();
        let first = *t0.get_or_insert(t);
        if rate > 0.0 {
            wait_until(start, (t - first) / rate);
        }
        sender.send(&rec)?;
    }
    eprintln!(
        "sent {} frames in {:.2} s ({} lost while the interface was down)",
        sender.sent,
        start.elapsed().as_secs_f64(),
        sender.lost_down
    );
    Ok(())
}

/// Simulates and sends in real time.
pub fn live(scenario: &Path, iface: &str) -> Result<()> {
    let sc = Scenario::from_file(scenario)?;
    let route = route_of_track(&sc.track)?;
    let mut r = Renderer::new(&sc, route, SensorErrors::default(), iface);
    let ifaces: Vec<String> = r.ifaces().to_vec();
    let mut sender = Sender::new(
        &ifaces
            .iter()
            .map(|i| format!("{i}={i}"))
            .collect::<Vec<_>>(),
    )?;
    let start = Instant::now();
    let mut t0 = None;
    let mut late_max = 0.0f64;
    while let Some(rec) = r.next_record() {
        let t = rec.time_s();
        let first = *t0.get_or_insert(t);
        let due = t - first;
        late_max = late_max.max(start.elapsed().as_secs_f64() - due);
        wait_until(start, due);
        sender.send(&rec)?;
    }
    eprintln!(
        "sent {} frames; largest lag behind real time {:.3} s",
        sender.sent,
        late_max.max(0.0)
    );
    Ok(())
}
