//! Fault injection into recorded runs, deterministic by seed: what a train's CAN bus, its
//! sensors, odometer and GNSS do wrong. `axlewatch-sim faults IN.log --out OUT.log ...`
//! rewrites a log; `play` then sends it over vcan, `axlewatch replay` reads it.

use axlewatch_wire::candump::LogRecord;
use axlewatch_wire::protocol::{ACCEL_BASE_ID, GNSS_ID, MAX_CHANNELS, ODOMETRY_ID};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// A time interval relative to the run's first frame, seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span {
    /// Start.
    pub start_s: f64,
    /// Length.
    pub len_s: f64,
}

impl Span {
    fn holds(&self, t: f64) -> bool {
        t >= self.start_s && t < self.start_s + self.len_s
    }
}

/// Which faults, how often. Probabilities are per frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FaultSpec {
    /// Seed of every random choice.
    pub seed: u64,
    /// Frames lost.
    pub loss: f64,
    /// Frames sent twice.
    pub duplicate: f64,
    /// Frames swapped with the next one.
    pub reorder: f64,
    /// Frames with one payload byte changed (CRC-passing corruption).
    pub corrupt: f64,
    /// Frames cut to a shorter valid CAN FD length.
    pub truncate: f64,
    /// Frames whose identifier is changed to one the protocol does not use.
    pub unknown_id: f64,
    /// Accelerometer channels that go silent: (channel, when).
    pub silent: Vec<(u8, Span)>,
    /// Odometry frames missing.
    pub odometry_dropout: Vec<Span>,
    /// GNSS frames missing (a tunnel).
    pub gnss_outage: Vec<Span>,
    /// GNSS fixes displaced north by this many metres (multipath): (when, metres).
    pub gnss_jump: Vec<(Span, f64)>,
    /// A channel's sensor clock jumps forward by this many seconds at a time: (channel, at, jump).
    pub clock_jump: Vec<(u8, f64, f64)>,
}

/// What was done, counted.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct FaultCounts {
    /// Frames read.
    pub frames_in: u64,
    /// Frames written.
    pub frames_out: u64,
    /// Frames dropped at random.
    pub lost: u64,
    /// Frames duplicated.
    pub duplicated: u64,
    /// Frame pairs swapped.
    pub reordered: u64,
    /// Frames corrupted.
    pub corrupted: u64,
    /// Frames truncated.
    pub truncated: u64,
    /// Frames given an unknown identifier.
    pub unknown_id: u64,
    /// Accelerometer frames removed by silent channels.
    pub silenced: u64,
    /// Odometry frames removed.
    pub odometry_dropped: u64,
    /// GNSS frames removed.
    pub gnss_dropped: u64,
    /// GNSS frames displaced.
    pub gnss_displaced: u64,
    /// Accelerometer frames with a jumped clock.
    pub clock_jumped: u64,
}

/// Parses `CH:START_S:LEN_S`, `START_S:LEN_S`, `START_S:LEN_S:METRES` or `CH:AT_S:JUMP_S`.
pub fn parse_numbers(what: &str, s: &str, n: usize) -> Result<Vec<f64>, String> {
    let v: Result<Vec<f64>, _> = s.split(':').map(|x| x.trim().parse::<f64>()).collect();
    match v {
        Ok(v) if v.len() == n && v.iter().all(|x| x.is_finite()) => Ok(v),
        _ => Err(format!(
            "--{what} {s:?}: expected {n} numbers separated by ':'"
        )),
    }
}

/// A fault injector over one run.
pub struct Injector {
    spec: FaultSpec,
    rng: ChaCha8Rng,
    t0: Option<f64>,
    held: Option<LogRecord>,
    /// Counters.
    pub counts: FaultCounts,
}

impl Injector {
    /// An injector for `spec`.
    pub fn new(spec: FaultSpec) -> Injector {
        Injector {
            rng: ChaCha8Rng::seed_from_u64(spec.seed),
            spec,
            t0: None,
            held: None,
            counts: FaultCounts::default(),
        }
    }

    /// Feeds one record; what comes out is appended to `out`.
    pub fn push(&mut self, mut r: LogRecord, out: &mut Vec<LogRecord>) {
        self.counts.frames_in += 1;
        let t = r.time_s() - *self.t0.get_or_insert(r.time_s());
        let id = r.frame.id;
        let accel_ch = (ACCEL_BASE_ID..ACCEL_BASE_ID + MAX_CHANNELS as u32)
            .contains(&id)
            .then(|| (id - ACCEL_BASE_ID) as u8);
        if let Some(ch) = accel_ch {
            if self.spec.silent.iter().any(|(c, s)| *c == ch && s.holds(t)) {
                self.counts.silenced += 1;
                return;
            }
            let jump: f64 = self
                .spec
                .clock_jump
                .iter()
                .filter(|(c, at, _)| *c == ch && t >= *at)
                .map(|(_, _, j)| j)
                .sum();
            if jump != 0.0 && r.frame.data.len() >= 6 {
                let d = &mut r.frame.data;
                let ts = u32::from_le_bytes([d[3], d[4], d[5], 0]);
                let ts = (ts as i64 + (jump * 1e6) as i64).rem_euclid(1 << 24) as u32;
                d[3..6].copy_from_slice(&ts.to_le_bytes()[..3]);
                self.counts.clock_jumped += 1;
            }
        }
        if id == ODOMETRY_ID && self.spec.odometry_dropout.iter().any(|s| s.holds(t)) {
            self.counts.odometry_dropped += 1;
            return;
        }
        if id == GNSS_ID {
            if self.spec.gnss_outage.iter().any(|s| s.holds(t)) {
                self.counts.gnss_dropped += 1;
                return;
            }
            if let Some((_, m)) = self.spec.gnss_jump.iter().find(|(s, _)| s.holds(t)) {
                // lat_e7 is the first i32 of the GNSS payload.
                if r.frame.data.len() >= 4 {
                    let d = &mut r.frame.data;
                    let lat = i32::from_le_bytes([d[0], d[1], d[2], d[3]]);
                    let lat = lat.saturating_add((m / 111_320.0 * 1e7) as i32);
                    d[..4].copy_from_slice(&lat.to_le_bytes());
                    self.counts.gnss_displaced += 1;
                }
            }
        }
        let rng = &mut self.rng;
        if rng.random_bool(self.spec.loss.clamp(0.0, 1.0)) {
            self.counts.lost += 1;
            return;
        }
        if rng.random_bool(self.spec.corrupt.clamp(0.0, 1.0)) && !r.frame.data.is_empty() {
            let i = rng.random_range(0..r.frame.data.len());
            r.frame.data[i] ^= rng.random_range(1..=255u8);
            self.counts.corrupted += 1;
        }
        if rng.random_bool(self.spec.truncate.clamp(0.0, 1.0)) && r.frame.data.len() > 8 {
            let shorter = [8usize, 12, 16, 20, 24, 32, 48]
                .into_iter()
                .filter(|&l| l < r.frame.data.len())
                .collect::<Vec<_>>();
            let l = shorter[rng.random_range(0..shorter.len())];
            r.frame.data.truncate(l);
            self.counts.truncated += 1;
        }
        if rng.random_bool(self.spec.unknown_id.clamp(0.0, 1.0)) {
            r.frame.id = 0x7A0 + rng.random_range(0..0x10);
            self.counts.unknown_id += 1;
        }
        let dup = rng.random_bool(self.spec.duplicate.clamp(0.0, 1.0));
        let swap = rng.random_bool(self.spec.reorder.clamp(0.0, 1.0));
        let emit = |x: LogRecord, out: &mut Vec<LogRecord>, c: &mut FaultCounts| {
            c.frames_out += 1;
            out.push(x);
        };
        if dup {
            self.counts.duplicated += 1;
            emit(r.clone(), out, &mut self.counts);
        }
        match self.held.take() {
            // The held frame goes out after this one (timestamps stay as recorded: a
            // receiver sees a later frame first).
            Some(h) => {
                emit(r, out, &mut self.counts);
                emit(h, out, &mut self.counts);
            }
            None if swap => {
                self.counts.reordered += 1;
                self.held = Some(r);
            }
            None => emit(r, out, &mut self.counts),
        }
    }

    /// Ends the run.
    pub fn finish(&mut self, out: &mut Vec<LogRecord>) {
        if let Some(h) = self.held.take() {
            self.counts.frames_out += 1;
            out.push(h);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use axlewatch_wire::protocol::RawFrame;

    fn rec(i: u64, id: u32) -> LogRecord {
        LogRecord {
            sec: 1000 + i / 100,
            usec: (i % 100) as u32 * 10_000,
            iface: "can0".into(),
            frame: RawFrame::fd(id, vec![i as u8; 64]),
        }
    }

    fn run(spec: FaultSpec, n: u64) -> (Vec<LogRecord>, FaultCounts) {
        let mut inj = Injector::new(spec);
        let mut out = Vec::new();
        for i in 0..n {
            inj.push(rec(i, ACCEL_BASE_ID + (i % 4) as u32), &mut out);
        }
        inj.finish(&mut out);
        (out, inj.counts)
    }

    #[test]
    fn rates_are_as_asked_and_deterministic() {
        let spec = FaultSpec {
            seed: 3,
            loss: 0.02,
            duplicate: 0.01,
            corrupt: 0.01,
            reorder: 0.005,
            ..FaultSpec::default()
        };
        let (a, ca) = run(spec.clone(), 20_000);
        let (b, cb) = run(spec, 20_000);
        assert_eq!(a, b);
        assert_eq!(ca, cb);
        assert!((ca.lost as f64 / 20_000.0 - 0.02).abs() < 0.004, "{ca:?}");
        assert!(
            (ca.duplicated as f64 / 20_000.0 - 0.01).abs() < 0.003,
            "{ca:?}"
        );
        assert!(
            (ca.corrupted as f64 / 20_000.0 - 0.01).abs() < 0.003,
            "{ca:?}"
        );
        assert_eq!(ca.frames_out, ca.frames_in - ca.lost + ca.duplicated);
        assert_eq!(a.len() as u64, ca.frames_out);
    }

    #[test]
    fn silences_outages_and_jumps_hit_only_their_targets() {
        let spec = FaultSpec {
            silent: vec![(
                1,
                Span {
                    start_s: 1.0,
                    len_s: 2.0,
                },
            )],
            clock_jump: vec![(2, 5.0, 0.5)],
            ..FaultSpec::default()
        };
        let (out, c) = run(spec, 1000);
        // Channel 1 frames between 1 s and 3 s: 200 frames / 4 channels.
        assert_eq!(c.silenced, 50);
        assert_eq!(c.clock_jumped, 125);
        let jumped = out
            .iter()
            .find(|r| r.frame.id == ACCEL_BASE_ID + 2 && r.time_s() >= 1005.0)
            .unwrap();
        let ts = u32::from_le_bytes([
            jumped.frame.data[3],
            jumped.frame.data[4],
            jumped.frame.data[5],
            0,
        ]);
        let orig = u32::from_le_bytes([jumped.frame.data[0]; 4]) & 0xFF_FFFF;
        assert_eq!(ts, (orig + 500_000) % (1 << 24));
    }
}
