//! Turning a simulated run into the CAN traffic a train would carry: accelerometer blocks
//! with drifting, jittery sensor clocks, a tachometer with scale error and slip/slide, a
//! noisy GNSS receiver with outages, and 1 Hz heartbeats — in candump log order.

use crate::geo::Route;
use crate::scenario::{LeadingEnd, Scenario};
use crate::sim::{SimOptions, Simulation, CHANNELS};
use axlewatch_wire::candump::LogRecord;
use axlewatch_wire::protocol::{
    encode, health, odo_flags, AccelBlock, Frame, Gnss, Odometry, SensorStatus, ACCEL_SCALE_MPS2,
    ACCEL_TIMESTAMP_MODULUS_US, SAMPLES_PER_FRAME,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, StandardNormal};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// Wall-clock (UTC) time of the start of a rendered run without a `date`: 2026-01-01T00:00:00Z.
pub const RUN_EPOCH_S: u64 = 1_767_225_600;

/// Error models of the non-accelerometer sensors. Defaults are realistic; tests may zero them.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorErrors {
    /// Largest tachometer scale error (uniform in ±this), relative.
    pub odo_scale_max: f64,
    /// Mean distance between wheel slip/slide events.
    pub slip_every_m: f64,
    /// Horizontal GNSS noise, 1σ per axis (Gauss–Markov, 20 s correlation).
    pub gnss_sigma_m: f64,
    /// Mean distance between GNSS outages.
    pub gnss_outage_every_m: f64,
    /// Largest sensor-clock drift, ppm.
    pub clock_drift_ppm: f64,
    /// Timestamp jitter of sensor clocks, 1σ, µs.
    pub clock_jitter_us: f64,
}

impl Default for SensorErrors {
    fn default() -> Self {
        SensorErrors {
            odo_scale_max: 0.01,
            slip_every_m: 800.0,
            gnss_sigma_m: 2.5,
            gnss_outage_every_m: 1500.0,
            clock_drift_ppm: 50.0,
            clock_jitter_us: 5.0,
        }
    }
}

/// Interface names of a run: channels 0..=3 and all other frames on the first, channels
/// 4..=7 on the second.
pub fn interfaces(first: &str) -> [String; 2] {
    let split = first.trim_end_matches(|c: char| c.is_ascii_digit()).len();
    let (stem, num) = first.split_at(split);
    let second = match num.parse::<u32>() {
        Ok(n) => format!("{stem}{}", n + 1),
        Err(_) => format!("{first}b"),
    };
    [first.to_string(), second]
}

struct Clock {
    drift: f64,
    offset_s: f64,
}

impl Clock {
    fn micros(&self, t_s: f64, jitter_us: f64) -> u32 {
        let us = ((t_s * (1.0 + self.drift) + self.offset_s) * 1e6 + jitter_us).round();
        (us.rem_euclid(4_294_967_296.0)) as u32
    }
}

/// Renders a scenario into candump records, in time order.
pub struct Renderer {
    /// Unix seconds of the run's start.
    epoch_s: u64,
    sim: Simulation,
    route: Route,
    errs: SensorErrors,
    ifaces: [String; 2],
    rng: ChaCha8Rng,
    clocks: Vec<Clock>,
    odo_clock: Clock,
    blocks: Vec<(AccelBlock, usize, f64)>,
    acc_seq: [u16; CHANNELS],
    heap: BinaryHeap<Reverse<(u64, u64, usize)>>,
    /// Records waiting in `heap`, by slot; slots are reused (`free`), so this stays as large
    /// as the records in flight (~0.1 s), not the run.
    pending: Vec<Option<LogRecord>>,
    free: Vec<usize>,
    order: u64,
    sample_dt: f64,
    t_s: f64,
    next_odo_s: f64,
    next_gnss_s: f64,
    next_status_s: f64,
    odo_scale: f64,
    odo_distance_m: f64,
    last_chainage: f64,
    slip: Option<(f64, f64)>,
    odo_seq: u8,
    gnss_seq: u8,
    status_seq: u8,
    gnss_err: (f64, f64),
    outage_until_m: f64,
    next_outage_m: f64,
    next_slip_m: f64,
    done: bool,
    trajectory: Vec<[f64; 4]>,
    next_traj_s: f64,
    /// Which end of the car leads.
    lead: LeadingEnd,
    /// How far the GNSS antenna (above the car's axle 1) is behind the leading axle, m.
    antenna_behind_m: f64,
}

/// Transmission latency after the last sample of a block.
const LATENCY_S: (f64, f64) = (0.0002, 0.0012);

impl Renderer {
    /// A renderer of `scenario` with frames on `iface` (and the next interface for channels 4..=7).
    pub fn new(scenario: &Scenario, route: Route, errs: SensorErrors, iface: &str) -> Renderer {
        let mut rng = ChaCha8Rng::seed_from_u64(scenario.seed ^ 0xCA11_D0C5);
        let drift = errs.clock_drift_ppm * 1e-6;
        let clocks = (0..CHANNELS)
            .map(|_| Clock {
                drift: rng.random_range(-1.0..=1.0) * drift,
                offset_s: rng.random_range(0.0..3600.0),
            })
            .collect();
        let odo_clock = Clock {
            drift: rng.random_range(-1.0..=1.0) * drift,
            offset_s: rng.random_range(0.0..3600.0),
        };
        let odo_scale = 1.0 + rng.random_range(-1.0..=1.0) * errs.odo_scale_max;
        let next_outage_m = exp_sample(&mut rng, errs.gnss_outage_every_m);
        let next_slip_m = exp_sample(&mut rng, errs.slip_every_m);
        let blank = AccelBlock {
            channel: 0,
            flags: 0,
            sequence: 0,
            timestamp_us: 0,
            samples: [0; SAMPLES_PER_FRAME],
        };
        let sample_dt = 1.0 / scenario.sample_rate_hz;
        let sim = Simulation::new(scenario, &SimOptions::default());
        let lead = scenario.vehicle.leading_end;
        let antenna_behind_m = match lead {
            LeadingEnd::A => 0.0,
            LeadingEnd::B => {
                let o = sim.vehicle().axle_offsets_m(); // from the car centre, leading first
                o[0] - o[3]
            }
        };
        Renderer {
            sim,
            lead,
            antenna_behind_m,
            route,
            errs,
            ifaces: interfaces(iface),
            rng,
            clocks,
            odo_clock,
            blocks: (0..CHANNELS)
                .map(|c| {
                    (
                        AccelBlock {
                            channel: c as u8,
                            ..blank.clone()
                        },
                        0,
                        0.0,
                    )
                })
                .collect(),
            acc_seq: [0; CHANNELS],
            heap: BinaryHeap::new(),
            free: Vec::new(),
            pending: Vec::new(),
            order: 0,
            sample_dt,
            t_s: 0.0,
            next_odo_s: 0.0,
            next_gnss_s: 0.0,
            next_status_s: 0.0,
            epoch_s: scenario.start_unix_s(),
            odo_scale,
            odo_distance_m: 0.0,
            last_chainage: 0.0,
            slip: None,
            odo_seq: 0,
            gnss_seq: 0,
            status_seq: 0,
            gnss_err: (0.0, 0.0),
            outage_until_m: -1.0,
            next_outage_m,
            next_slip_m,
            done: false,
            trajectory: Vec::new(),
            next_traj_s: 0.0,
        }
    }

    /// Interfaces used.
    pub fn ifaces(&self) -> &[String; 2] {
        &self.ifaces
    }

    fn emit(&mut self, t_s: f64, iface: usize, frame: &Frame) {
        let t_us = (t_s * 1e6).round().max(0.0) as u64;
        let rec = LogRecord {
            sec: self.epoch_s + t_us / 1_000_000,
            usec: (t_us % 1_000_000) as u32,
            iface: self.ifaces[iface].clone(),
            frame: encode(frame),
        };
        let slot = match self.free.pop() {
            Some(i) => {
                self.pending[i] = Some(rec);
                i
            }
            None => {
                self.pending.push(Some(rec));
                self.pending.len() - 1
            }
        };
        self.heap.push(Reverse((t_us, self.order, slot)));
        self.order += 1;
    }

    fn on_sample(&mut self, time_s: f64, chainage_m: f64, speed_mps: f64, accel: &[f32; CHANNELS]) {
        // The sensors are the car's: its channel of each axle from the front.
        let mut car = [0f32; CHANNELS];
        for (c, &a) in accel.iter().enumerate() {
            car[self.lead.car_channel(c)] = a;
        }
        for c in 0..CHANNELS {
            let (raw, clipped) = AccelBlock::quantise(car[c] as f64);
            let (block, n, t_first) = &mut self.blocks[c];
            if *n == 0 {
                *t_first = time_s;
            }
            block.samples[*n] = raw;
            if clipped {
                block.flags |= health::CLIPPED;
            }
            *n += 1;
            if *n == SAMPLES_PER_FRAME {
                let z: f64 = StandardNormal.sample(&mut self.rng);
                let jitter = self.errs.clock_jitter_us * z.clamp(-4.0, 4.0);
                let mut b = block.clone();
                b.sequence = self.acc_seq[c];
                b.timestamp_us =
                    self.clocks[c].micros(*t_first, jitter) % ACCEL_TIMESTAMP_MODULUS_US;
                let t_send = time_s + self.rng.random_range(LATENCY_S.0..LATENCY_S.1);
                self.acc_seq[c] = self.acc_seq[c].wrapping_add(1);
                block.flags = 0;
                *n = 0;
                self.emit(t_send, c / 4, &Frame::Accel(b));
            }
        }
        // Tachometer: distance integrates speed × scale, plus slip (runs fast) or slide (slow).
        let ds = (chainage_m - self.last_chainage).max(0.0);
        self.last_chainage = chainage_m;
        let mut flags = 0;
        let mut factor = self.odo_scale;
        if chainage_m >= self.next_slip_m && self.slip.is_none() {
            let excess = if self.rng.random_bool(0.5) {
                0.08
            } else {
                -0.08
            };
            self.slip = Some((chainage_m + self.rng.random_range(2.0..10.0), excess));
        }
        if let Some((until, excess)) = self.slip {
            factor *= 1.0 + excess;
            flags |= if excess > 0.0 {
                odo_flags::SLIP
            } else {
                odo_flags::SLIDE
            };
            if chainage_m > until {
                self.slip = None;
                self.next_slip_m = chainage_m + exp_sample(&mut self.rng, self.errs.slip_every_m);
            }
        }
        self.odo_distance_m += ds * factor;
        if time_s >= self.next_odo_s {
            self.next_odo_s += 0.01;
            let travelled_mm = (self.odo_distance_m * 1000.0).round() as u32;
            let (distance_mm, flags) = match self.lead {
                LeadingEnd::A => (travelled_mm, flags),
                // The counter runs down from power-up, through its wrap.
                LeadingEnd::B => (0u32.wrapping_sub(travelled_mm), flags | odo_flags::REVERSE),
            };
            let o = Odometry {
                distance_mm,
                speed_mm_per_s: (speed_mps * factor * 1000.0).round().clamp(0.0, 65535.0) as u16,
                flags,
                sequence: self.odo_seq,
                timestamp_us: self.odo_clock.micros(time_s, 0.0),
            };
            self.odo_seq = self.odo_seq.wrapping_add(1);
            self.emit(time_s + 0.0003, 0, &Frame::Odometry(o));
        }
        if time_s >= self.next_gnss_s {
            self.next_gnss_s += 0.1;
            // First-order Gauss–Markov error, 20 s correlation time.
            let a = (-0.1f64 / 20.0).exp();
            let q = self.errs.gnss_sigma_m * (1.0 - a * a).sqrt();
            let n = Normal::new(0.0, q.max(1e-12)).expect("finite sigma");
            self.gnss_err = (
                a * self.gnss_err.0 + n.sample(&mut self.rng),
                a * self.gnss_err.1 + n.sample(&mut self.rng),
            );
            if chainage_m >= self.next_outage_m {
                self.outage_until_m = chainage_m + self.rng.random_range(50.0..400.0);
                self.next_outage_m =
                    self.outage_until_m + exp_sample(&mut self.rng, self.errs.gnss_outage_every_m);
            }
            let outage = chainage_m < self.outage_until_m;
            let p = self.route.position(chainage_m - self.antenna_behind_m);
            let (mlat, mlon) = crate::geo::metres_per_degree(p.lat);
            let g = Gnss {
                lat_e7: if outage {
                    0
                } else {
                    ((p.lat + self.gnss_err.0 / mlat) * 1e7).round() as i32
                },
                lon_e7: if outage {
                    0
                } else {
                    ((p.lon + self.gnss_err.1 / mlon) * 1e7).round() as i32
                },
                utc_ms: self.epoch_s * 1000 + (time_s * 1000.0).round() as u64,
                fix: if outage { 0 } else { 1 },
                hdop_e1: if outage {
                    255
                } else {
                    (10.0 + 4.0 * self.errs.gnss_sigma_m).min(250.0) as u8
                },
                satellites: if outage { 0 } else { 9 },
                sequence: self.gnss_seq,
            };
            self.gnss_seq = self.gnss_seq.wrapping_add(1);
            // Receivers report a fix ~50 ms after its epoch.
            self.emit(time_s + 0.05, 0, &Frame::Gnss(g));
        }
        if time_s >= self.next_status_s {
            self.next_status_s += 1.0;
            for c in 0..CHANNELS {
                let s = SensorStatus {
                    channel: c as u8,
                    health: 0,
                    samples_per_frame: SAMPLES_PER_FRAME as u8,
                    sequence: self.status_seq,
                    sample_rate_hz: (1.0 / self.sample_dt).round() as u16,
                    range_mps2: (i16::MAX as f64 * ACCEL_SCALE_MPS2) as u16,
                    timestamp_us: self.clocks[c].micros(time_s, 0.0),
                    uptime_s: (time_s + self.clocks[c].offset_s) as u32,
                };
                self.emit(
                    time_s + 0.0005 + 0.0001 * c as f64,
                    c / 4,
                    &Frame::Status(s),
                );
            }
            self.status_seq = self.status_seq.wrapping_add(1);
        }
        if time_s >= self.next_traj_s {
            self.next_traj_s += 0.1;
            let p = self.route.position(chainage_m);
            self.trajectory
                .push([self.epoch_s as f64 + time_s, chainage_m, p.lat, p.lon]);
        }
        self.t_s = time_s;
    }

    /// True motion of axle 1 so far, every 0.1 s: `[unix time s, chainage m, lat, lon]`.
    pub fn trajectory(&self) -> &[[f64; 4]] {
        &self.trajectory
    }

    fn pop_ready(&mut self, horizon_us: u64) -> Option<LogRecord> {
        let &Reverse((t, _, _)) = self.heap.peek()?;
        if t > horizon_us {
            return None;
        }
        let Reverse((_, _, slot)) = self.heap.pop().expect("peeked");
        self.free.push(slot);
        self.pending[slot].take()
    }

    /// The next record in time order, `None` at the end of the run.
    pub fn next_record(&mut self) -> Option<LogRecord> {
        loop {
            // Anything sent before now − 0.1 s cannot be overtaken by frames still to come.
            let horizon = if self.done {
                u64::MAX
            } else {
                ((self.t_s - 0.1).max(0.0) * 1e6) as u64
            };
            if let Some(r) = self.pop_ready(horizon) {
                return Some(r);
            }
            if self.done {
                return None;
            }
            match self.sim.next_sample() {
                Some(s) => {
                    self.on_sample(s.time_s, s.chainage_m, s.speed_mps as f64, &s.accel_mps2)
                }
                None => self.done = true,
            }
        }
    }
}

fn exp_sample(rng: &mut ChaCha8Rng, mean: f64) -> f64 {
    if !mean.is_finite() || mean <= 0.0 {
        return f64::INFINITY;
    }
    let u: f64 = rng.random_range(1e-12..1.0);
    -mean * u.ln()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::validation::check_scenario;
    use axlewatch_wire::protocol::{decode, Frame};

    /// Every frame of a run, decoded, in order.
    fn frames(sc: &crate::scenario::Scenario) -> Vec<Frame> {
        let route = crate::geo::route_of_track(&sc.track).unwrap();
        let mut r = Renderer::new(sc, route, SensorErrors::default(), "can0");
        std::iter::from_fn(|| r.next_record())
            .map(|rec| decode(&rec.frame).unwrap())
            .collect()
    }

    #[test]
    fn with_the_b_end_leading_channels_mirror_the_odometer_counts_down_and_the_antenna_trails() {
        let a = check_scenario(40.0, 20.0, "good", "");
        let mut b = a.clone();
        b.vehicle.leading_end = LeadingEnd::B;
        let (fa, fb) = (frames(&a), frames(&b));
        let accel = |f: &[Frame], ch: u8| -> Vec<i16> {
            f.iter()
                .filter_map(|f| match f {
                    Frame::Accel(x) if x.channel == ch => Some(x.samples.to_vec()),
                    _ => None,
                })
                .flatten()
                .collect()
        };
        for c in 0..8u8 {
            let (x, y) = (accel(&fa, c), accel(&fb, 7 - c));
            assert!(!x.is_empty() && x == y, "channel {c}");
        }
        let odo = |f: &[Frame]| -> Vec<(u32, u8)> {
            f.iter()
                .filter_map(|f| match f {
                    Frame::Odometry(o) => Some((o.distance_mm, o.flags)),
                    _ => None,
                })
                .collect()
        };
        let (oa, ob) = (odo(&fa), odo(&fb));
        assert_eq!(oa.len(), ob.len());
        assert!(oa.last().unwrap().0 > 39_000, "{:?}", oa.last());
        for (x, y) in oa.iter().zip(&ob) {
            assert_eq!(y.0, 0u32.wrapping_sub(x.0));
            assert_eq!(y.1, x.1 | odo_flags::REVERSE);
        }
        // The antenna above axle 1 is 14.8 m behind the leading axle 4: every fix that far
        // behind the A-end run's (the same receiver error).
        let fixes = |f: &[Frame]| -> Vec<(f64, f64)> {
            f.iter()
                .filter_map(|f| match f {
                    Frame::Gnss(g) if g.fix > 0 => {
                        Some((g.lat_e7 as f64 * 1e-7, g.lon_e7 as f64 * 1e-7))
                    }
                    _ => None,
                })
                .collect()
        };
        let (ga, gb) = (fixes(&fa), fixes(&fb));
        assert!(ga.len() >= 19 && ga.len() == gb.len());
        for (x, y) in ga.iter().zip(&gb) {
            let (mlat, mlon) = crate::geo::metres_per_degree(x.0);
            let d = ((x.0 - y.0) * mlat).hypot((x.1 - y.1) * mlon);
            assert!((d - 14.8).abs() < 0.05, "{d} m");
        }
    }

    #[test]
    fn interfaces_pair_up() {
        assert_eq!(interfaces("can0"), ["can0".to_string(), "can1".to_string()]);
        assert_eq!(
            interfaces("vcan7"),
            ["vcan7".to_string(), "vcan8".to_string()]
        );
        assert_eq!(interfaces("bus"), ["bus".to_string(), "busb".to_string()]);
    }

    #[test]
    fn rendered_run_is_time_ordered_and_complete() {
        let sc = check_scenario(40.0, 20.0, "good", "");
        let route = crate::geo::route_of_track(&sc.track).unwrap();
        let mut r = Renderer::new(&sc, route, SensorErrors::default(), "can0");
        let mut last = 0.0;
        let mut per_channel = [0u64; 8];
        let mut seqs: Vec<Vec<u16>> = vec![Vec::new(); 8];
        let (mut odo, mut gnss, mut status) = (0, 0, 0);
        let mut most_slots = 0;
        while let Some(rec) = r.next_record() {
            // The reorder buffer holds ~0.1 s of frames (~300), however long the run: it
            // once kept a slot per frame ever sent (230 kB per simulated second).
            most_slots = most_slots.max(r.pending.len());
            assert!(rec.time_s() >= last, "out of order at {}", rec.time_s());
            last = rec.time_s();
            match decode(&rec.frame).unwrap() {
                Frame::Accel(a) => {
                    assert_eq!(rec.iface, if a.channel < 4 { "can0" } else { "can1" });
                    per_channel[a.channel as usize] += 1;
                    seqs[a.channel as usize].push(a.sequence);
                }
                Frame::Odometry(_) => odo += 1,
                Frame::Gnss(_) => gnss += 1,
                Frame::Status(_) => status += 1,
            }
        }
        assert!(
            most_slots < 600,
            "reorder buffer grew to {most_slots} slots"
        );
        // 40 m at 20 m/s = 2 s: 2·10240/29 ≈ 706 blocks per channel, 200 odometry, 20 GNSS.
        for c in per_channel {
            assert!((700..=712).contains(&c), "{per_channel:?}");
        }
        for s in &seqs {
            assert!(s.windows(2).all(|w| w[1] == w[0].wrapping_add(1)));
        }
        assert!(
            (195..=205).contains(&odo) && (19..=21).contains(&gnss) && status >= 16,
            "{odo} {gnss} {status}"
        );
    }
}
