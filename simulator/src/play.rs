//! Sending frames on SocketCAN interfaces: `play` (a recorded log, paced like canplayer)
//! and `live` (a simulation rendered and sent in real time).

use anyhow::{bail, Context, Result};
use axlewatch_sim::geo::route_of_run;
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
    /// Log interface → bus.
    map: HashMap<String, String>,
    sent: u64,
    /// Frames not sent because the interface was down.
    lost_down: u64,
}

/// Which bus each of the log's interfaces (`log_ifaces`, in the log's order of first
/// appearance) goes on: `--map BUS=LOG` pairs first, then with `--iface FIRST` the others in
/// natural order on FIRST and the interface after it, as `render` named them.
fn bus_map(
    first: Option<&str>,
    pairs: &[String],
    log_ifaces: &[String],
) -> Result<HashMap<String, String>> {
    let mut map = HashMap::new();
    for p in pairs {
        let Some((bus, log)) = p
            .split_once('=')
            .filter(|(b, l)| !b.is_empty() && !l.is_empty())
        else {
            bail!("--map {p:?}: expected BUS=LOG (as canplayer's vcan0=can0)");
        };
        map.insert(log.to_string(), bus.to_string());
    }
    let Some(first) = first else {
        return Ok(map);
    };
    if first.contains('=') {
        bail!("--iface {first:?} names the first bus; to send one log interface on a bus use --map BUS=LOG");
    }
    let mut rest: Vec<&String> = log_ifaces
        .iter()
        .filter(|i| !map.contains_key(*i))
        .collect();
    rest.sort_by_key(|i| natural_key(i));
    let buses = axlewatch_sim::render::interfaces(first);
    if rest.len() > buses.len() {
        bail!(
            "the log has {} interfaces without --map ({}): --iface {first} places two ({}); \
             name the others with --map BUS=LOG",
            rest.len(),
            rest.iter()
                .map(|s| s.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            buses.join(", ")
        );
    }
    for (log, bus) in rest.into_iter().zip(buses) {
        map.insert(log.clone(), bus);
    }
    Ok(map)
}

/// `can2` before `can10`.
fn natural_key(name: &str) -> (String, u64) {
    let split = name.trim_end_matches(|c: char| c.is_ascii_digit()).len();
    let (stem, num) = name.split_at(split);
    (stem.to_string(), num.parse().unwrap_or(0))
}

impl Sender {
    fn new(map: HashMap<String, String>) -> Sender {
        Sender {
            sockets: HashMap::new(),
            map,
            sent: 0,
            lost_down: 0,
        }
    }

    fn target(&self, log_iface: &str) -> Option<String> {
        self.map.get(log_iface).cloned()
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
pub fn play(log: &Path, first: Option<&str>, pairs: &[String], rate: f64) -> Result<()> {
    if !(rate >= 0.0 && rate.is_finite()) {
        bail!("--rate {rate} must be a finite number >= 0");
    }
    let open =
        || std::fs::File::open(log).with_context(|| format!("cannot open {}", log.display()));
    // A bad log fails before anything reaches the bus; this pass also finds its interfaces.
    let mut log_ifaces: Vec<String> = Vec::new();
    for rec in LogReader::new(BufReader::new(open()?), log.display().to_string()) {
        let rec = rec?;
        if !log_ifaces.contains(&rec.iface) {
            log_ifaces.push(rec.iface);
        }
    }
    let mut sender = Sender::new(bus_map(first, pairs, &log_ifaces)?);
    let file = open()?;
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
    let route = route_of_run(&sc)?;
    let mut r = Renderer::new(&sc, route, SensorErrors::default(), iface);
    let ifaces: Vec<String> = r.ifaces().to_vec();
    let mut sender = Sender::new(ifaces.iter().map(|i| (i.clone(), i.clone())).collect());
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

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn the_first_bus_places_the_logs_interfaces_as_render_named_them() {
        let m = bus_map(Some("vcan0"), &[], &names(&["can1", "can0"])).unwrap();
        assert_eq!(m["can0"], "vcan0");
        assert_eq!(m["can1"], "vcan1");
        // A one-bus log goes on the first bus.
        let m = bus_map(Some("vcan3"), &[], &names(&["can0"])).unwrap();
        assert_eq!(m["can0"], "vcan3");
        // Natural order: can2 is before can10.
        let m = bus_map(Some("x0"), &[], &names(&["can10", "can2"])).unwrap();
        assert_eq!((m["can2"].as_str(), m["can10"].as_str()), ("x0", "x1"));
    }

    #[test]
    fn map_pairs_read_as_canplayers_bus_equals_log() {
        let m = bus_map(None, &names(&["vcan0=can1"]), &names(&["can0", "can1"])).unwrap();
        assert_eq!(m.get("can1").map(String::as_str), Some("vcan0"));
        assert_eq!(
            m.get("can0"),
            None,
            "a log interface named by neither is skipped"
        );
        let m = bus_map(
            Some("vcan5"),
            &names(&["vcan0=can1"]),
            &names(&["can0", "can1"]),
        )
        .unwrap();
        assert_eq!((m["can0"].as_str(), m["can1"].as_str()), ("vcan5", "vcan0"));
    }

    #[test]
    fn a_bad_assignment_or_too_many_interfaces_is_refused_by_name() {
        let e = bus_map(None, &names(&["vcan0"]), &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"vcan0\"") && e.contains("BUS=LOG"), "{e}");
        let e = bus_map(Some("can0=vcan0"), &[], &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("--map"), "{e}");
        let e = bus_map(Some("vcan0"), &[], &names(&["a0", "b0", "c0"]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("a0, b0, c0"), "{e}");
    }
}
