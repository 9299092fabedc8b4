//! From CAN frames to classified-ready windows: the stage chain shared by `axlewatch features`
//! (training data, inspection) and the daemon. Frames → decode → sensor clocks → sequence
//! gaps filled and marked → streaming WPS per channel → position fusion → distance windows.

use crate::wheel::{VehicleAlarm, WheelMonitor};
use crate::window::{FeaturePool, Window, WindowRules, Windower};
use crate::wps::{FeatureConfig, StreamingWps};
use axlewatch_position::axle_lag::AxleLagScale;
use axlewatch_position::position::{ClockSync, Position, PositionFusion};
use axlewatch_wire::candump::LogRecord;
use axlewatch_wire::protocol::{
    odo_flags, DecodeStats, Frame, ACCEL_SCALE_MPS2, ACCEL_TIMESTAMP_MODULUS_US, MAX_CHANNELS,
    SAMPLES_PER_FRAME,
};
use std::collections::VecDeque;

mod placer;
use placer::{Placer, RunPlace};

/// Where each axle is, behind axle 1 (the car's A end leading), in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleGeometry {
    /// Offsets of axles 1..=4.
    pub axle_offsets_m: [f64; 4],
    /// Nominal wheel diameter (new wheels), m.
    pub wheel_diameter_m: f64,
    /// Where the GNSS antenna is along the car: this far behind axle 1 when the A end leads, m.
    pub gnss_antenna_m: f64,
}

impl Default for VehicleGeometry {
    /// A metro B car: 2.2 m wheelbase, 12.6 m between bogie centres; antenna above axle 1.
    fn default() -> Self {
        VehicleGeometry {
            axle_offsets_m: [0.0, 2.2, 12.6, 14.8],
            wheel_diameter_m: 0.84,
            gnss_antenna_m: 0.0,
        }
    }
}

impl VehicleGeometry {
    /// How far axle `axle` (0-based, the car's numbering) is behind the leading axle: with
    /// the B end leading axle 4 leads and the order is mirrored.
    pub fn behind_leading_m(&self, axle: usize, b_end_leading: bool) -> f64 {
        let o = &self.axle_offsets_m;
        if b_end_leading {
            o[3] - o[axle]
        } else {
            o[axle] - o[0]
        }
    }

    /// How far the GNSS antenna is behind the leading axle.
    pub fn antenna_behind_leading_m(&self, b_end_leading: bool) -> f64 {
        let o = &self.axle_offsets_m;
        if b_end_leading {
            o[3] - self.gnss_antenna_m
        } else {
            self.gnss_antenna_m - o[0]
        }
    }
}

/// Samples further than this from any odometry reading have no trustworthy chainage: their
/// windows are flagged `no_position` and not classified (odometry comes at 100 Hz).
pub const MAX_ODOMETRY_GAP_S: f64 = 0.25;

/// GNSS fixes reach the host this long after their epoch (receiver latency).
pub const GNSS_LATENCY_S: f64 = 0.05;

/// Counters of the extraction.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct ExtractStats {
    /// Accelerometer blocks used.
    pub blocks: u64,
    /// Blocks missing (sequence gaps), filled with zeros and marked lost.
    pub lost_blocks: u64,
    /// Duplicate or out-of-order blocks dropped.
    pub dropped_blocks: u64,
    /// Accelerometer blocks whose sequence number and timestamp disagree, and odometry
    /// frames whose timestamp disagrees with their arrival (corrupted headers), dropped.
    pub corrupt_blocks: u64,
    /// Odometry readings and GNSS fixes refused as implausible (corrupted values).
    pub rejected_position: u64,
    /// Chainage jumps the windows restarted at.
    pub position_jumps: u64,
    /// Sensor timelines re-established (a clock jump or sequence restart confirmed by the
    /// next block).
    pub resyncs: u64,
    /// Isolated single-sample spikes (corrupted samples) replaced by their neighbours' mean.
    pub repaired_samples: u64,
    /// Frames that did not decode.
    pub decode_errors: u64,
    /// Windows emitted.
    pub windows: u64,
    /// Of which flagged (not to be classified).
    pub flagged_windows: u64,
}

/// When each input was last heard, host s (None: not yet): what a watch on sensors that fall
/// silent needs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LastHeard {
    /// Each accelerometer channel's last block used.
    pub channels: [Option<f64>; MAX_CHANNELS as usize],
    /// The last odometry frame accepted.
    pub odometry: Option<f64>,
    /// The last GNSS frame with a fix.
    pub gnss_fix: Option<f64>,
}

/// A window with where it is.
#[derive(Debug, Clone)]
pub struct LocatedWindow {
    /// The window.
    pub window: Window,
    /// Position of its centre.
    pub lat: f64,
    /// Position of its centre.
    pub lon: f64,
    /// Chainage uncertainty at its centre.
    pub sigma_m: f64,
    /// The car ran with its B end leading: the window's channel side (the car's) is the
    /// other rail of the direction of travel.
    pub b_end_leading: bool,
}

impl LocatedWindow {
    /// The rail under the window's wheel in the direction of travel: 0 left, 1 right.
    pub fn travel_side(&self) -> usize {
        (self.window.channel as usize % 2) ^ usize::from(self.b_end_leading)
    }
}

struct Channel {
    clock: ClockSync,
    last_seq: Option<u16>,
    /// Raw header timestamp of the last accepted block.
    last_ts_us: u32,
    /// A block that disagreed with the timeline: (sequence, timestamp); the next block
    /// decides whether it was corrupt or the start of a new timeline.
    suspect: Option<(u16, u32)>,
    /// The last sample of the last accepted block, (host time, value), held back from the
    /// transform until the next block: whether it is a corrupted spike takes its next
    /// neighbour to tell.
    held: Option<(f64, f64)>,
    /// The last sample handed to the transform (gaps are bridged from it).
    last_pushed: f64,
    last_sensor_s: f64,
    wps: StreamingWps,
    /// Host time (mapped at intake, so a sensor clock jump cannot misplace samples already
    /// in the transform), lost flag and value of every sample pushed and not yet output.
    pending: VecDeque<(f64, bool, f32)>,
    windower: Windower,
    /// Where the runs of the transform's current output lie.
    runs: Vec<RunPlace>,
    buf: Vec<f64>,
}

impl Channel {
    /// The channel's transform and the sink that places its outputs on the track (host time
    /// from the sensor clock, chainage from the fusion) and windows them.
    #[allow(clippy::too_many_arguments)]
    fn placer<'a>(
        &'a mut self,
        ch: usize,
        fusion: &'a PositionFusion,
        axle_lag: &'a mut AxleLagScale,
        wheels: Option<&'a mut WheelMonitor>,
        axle_offset_m: f64,
        pool: &'a mut FeaturePool,
        out: &'a mut Vec<Window>,
    ) -> (&'a mut StreamingWps, Placer<'a>) {
        let placer = Placer {
            ch,
            pending: &mut self.pending,
            fusion,
            axle_lag,
            wheels,
            axle_offset_m,
            windower: &mut self.windower,
            pool,
            out,
            runs: &mut self.runs,
            next_run: 0,
        };
        (&mut self.wps, placer)
    }
}

/// Replaces isolated single-sample spikes — a corrupted sample: the sensor's anti-alias
/// filter makes a real signal change over several samples — by the mean of their
/// neighbours; returns how many. A sample is a spike when it departs from both neighbours'
/// mean by more than four times the block's largest excursion elsewhere (a band-limited
/// impulse reaches ~3.3) and by at least 2 m/s².
fn repair_spikes(x: &mut [f64], before: f64) -> u64 {
    let n = x.len();
    let mut repaired = 0;
    for i in 0..n {
        let prev = if i == 0 { before } else { x[i - 1] };
        let Some(&next) = x.get(i + 1) else { break };
        let mid = 0.5 * (prev + next);
        let dev = (x[i] - mid).abs();
        let elsewhere = x
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != i)
            .map(|(_, v)| (v - mid).abs())
            .fold(0.0, f64::max);
        if dev > 4.0 * elsewhere && dev > 2.0 {
            x[i] = mid;
            repaired += 1;
        }
    }
    repaired
}

/// The extraction state of one run.
pub struct FeatureExtractor {
    cfg: FeatureConfig,
    geometry: VehicleGeometry,
    fusion: PositionFusion,
    odo_clock: ClockSync,
    /// Raw timestamp and host time of the last accepted odometry frame.
    last_odo: Option<(u32, f64)>,
    odo_rejects: u32,
    channels: Vec<Option<Channel>>,
    rules: WindowRules,
    decode: DecodeStats,
    stats: ExtractStats,
    pool: FeaturePool,
    out: Vec<Window>,
    axle_lag: AxleLagScale,
    wheels: Option<WheelMonitor>,
    /// The car runs with its B end (axle 4) leading: the odometry's REVERSE flag.
    b_end_leading: bool,
    /// The odometer as travelled distance: the counter counts down with the B end leading,
    /// so it is mirrored then (`base − raw`), continuous where the flag changes.
    travelled_base_mm: u32,
    /// Odometry frames in a row whose REVERSE flag disagrees with `b_end_leading`.
    leading_end_votes: u32,
    /// The counter of the last odometry frame whose distance was used.
    last_fed_raw_mm: Option<u32>,
    heard: LastHeard,
}

impl FeatureExtractor {
    /// An extractor for a validated configuration.
    pub fn new(
        cfg: &FeatureConfig,
        rules: WindowRules,
        geometry: VehicleGeometry,
    ) -> FeatureExtractor {
        let mut fusion = PositionFusion::default();
        fusion.set_antenna_behind_m(geometry.antenna_behind_leading_m(false));
        FeatureExtractor {
            cfg: cfg.clone(),
            axle_lag: AxleLagScale::new(geometry.axle_offsets_m),
            geometry,
            fusion,
            odo_clock: ClockSync::new(1 << 32),
            last_odo: None,
            odo_rejects: 0,
            channels: (0..MAX_CHANNELS).map(|_| None).collect(),
            rules,
            decode: DecodeStats::default(),
            stats: ExtractStats::default(),
            pool: FeaturePool::default(),
            out: Vec::new(),
            wheels: None,
            b_end_leading: false,
            travelled_base_mm: 0,
            leading_end_votes: 0,
            last_fed_raw_mm: None,
            heard: LastHeard::default(),
        }
    }

    /// Whether the car runs with its B end (axle 4) leading, as the odometry last said:
    /// its left side is then on the right rail of the direction of travel.
    pub fn b_end_leading(&self) -> bool {
        self.b_end_leading
    }

    /// The odometer counter as distance travelled, whichever end leads.
    fn travelled_mm(&self, raw_mm: u32) -> u32 {
        if self.b_end_leading {
            self.travelled_base_mm.wrapping_sub(raw_mm)
        } else {
            self.travelled_base_mm.wrapping_add(raw_mm)
        }
    }

    /// The car's leading end as an odometry frame says: when it changed, the axles' order
    /// behind the leading one, the axle-lag pairs and the antenna's place change with it.
    /// Returns whether the frame's distance is to be used: not while a change is unconfirmed.
    fn set_leading_end(&mut self, b_end_leading: bool, raw_mm: u32, t_s: f64) -> bool {
        if b_end_leading == self.b_end_leading {
            self.leading_end_votes = 0;
            self.last_fed_raw_mm = Some(raw_mm);
            return true;
        }
        // Three frames in a row, but for the run's first: one corrupted flag byte does not
        // turn the car round (the frames before the third are not used).
        self.leading_end_votes += 1;
        let (last, turned) = match self.last_fed_raw_mm {
            Some(_) if self.leading_end_votes < 3 => return false,
            Some(last) => (last, true),
            None => (raw_mm, false),
        };
        self.leading_end_votes = 0;
        // The travelled distance carries on from the last frame used.
        let now = self.travelled_mm(last);
        self.b_end_leading = b_end_leading;
        self.travelled_base_mm = if b_end_leading {
            now.wrapping_add(last)
        } else {
            now.wrapping_sub(last)
        };
        self.last_fed_raw_mm = Some(raw_mm);
        self.axle_lag = if b_end_leading {
            AxleLagScale::b_end_leading(self.geometry.axle_offsets_m)
        } else {
            AxleLagScale::new(self.geometry.axle_offsets_m)
        };
        self.fusion
            .set_antenna_behind_m(self.geometry.antenna_behind_leading_m(b_end_leading));
        if turned {
            // Mid-run: the train turned round, and runs back along the map.
            let o = &self.geometry.axle_offsets_m;
            self.fusion.turn_round(t_s, o[3] - o[0]);
            tracing::info!(
                b_end_leading,
                "the train turned round: its other end leads now, a new pass along the map"
            );
        }
        true
    }

    /// When each input was last heard.
    pub fn last_heard(&self) -> &LastHeard {
        &self.heard
    }

    /// Times the train turned round during the run (the leading end changed after the
    /// first odometry frame): each starts a new pass along the map.
    pub fn turns(&self) -> u32 {
        self.fusion.turns()
    }

    /// Watches every channel for wheel defects from now on; `source` makes the vehicle
    /// alarms' ids unique per run.
    pub fn watch_wheels(&mut self, source: &str) {
        self.wheels = Some(WheelMonitor::new(
            self.geometry.wheel_diameter_m,
            MAX_CHANNELS as usize,
            source,
        ));
    }

    /// Vehicle alarms raised since the last call (none unless [`Self::watch_wheels`]).
    pub fn take_vehicle_alarms(&mut self) -> Vec<VehicleAlarm> {
        self.wheels
            .as_mut()
            .map(WheelMonitor::take)
            .unwrap_or_default()
    }

    /// The wheel monitor, when watching.
    pub fn wheel_monitor(&self) -> Option<&WheelMonitor> {
        self.wheels.as_ref()
    }

    /// Counters so far.
    pub fn stats(&self) -> &ExtractStats {
        &self.stats
    }

    /// Decode counters so far.
    pub fn decode_stats(&self) -> &DecodeStats {
        &self.decode
    }

    /// Takes back the features of a window that has been used, for a later window.
    pub fn recycle(&mut self, features: Vec<f32>) {
        self.pool.give(features);
    }

    /// Replaces the pool the windows' feature buffers come from (e.g. a filled one, for
    /// memory that stays flat).
    pub fn set_feature_pool(&mut self, pool: FeaturePool) {
        self.pool = pool;
    }

    /// Places every position on this track map (see [`axlewatch_position::route`]).
    pub fn set_route(&mut self, route: axlewatch_position::route::RunOnRoute) {
        self.fusion.set_route(route);
    }

    /// The GNSS receiver's error model the placement on the map assumes.
    pub fn set_gnss_model(&mut self, model: axlewatch_position::placement::GnssErrorModel) {
        self.fusion.set_gnss_model(model);
    }

    /// Where the run lies on the map so far (see [`axlewatch_position::placement`]).
    pub fn placement(&self) -> Option<axlewatch_position::placement::Placement> {
        self.fusion.placement()
    }

    /// Latitude and longitude of a chainage.
    pub fn latlon_of(&self, chainage_m: f64) -> (f64, f64) {
        self.fusion.latlon_of(chainage_m)
    }

    /// The fused position at a host time.
    pub fn position_at(&self, host_s: f64) -> Position {
        self.fusion.at(host_s)
    }

    /// Feeds one received frame; returns the windows it completed.
    pub fn push(&mut self, rec: &LogRecord) -> Vec<LocatedWindow> {
        let host = rec.time_s();
        match self.decode.decode(&rec.frame) {
            Err(_) => self.stats.decode_errors += 1,
            Ok(Frame::Odometry(o)) => {
                // Its sensor-clock step must match the receive-time step (±50 ms): a corrupted
                // timestamp would otherwise move the odometer's time base.
                if let Some((ts, h)) = self.last_odo {
                    let dts = o.timestamp_us.wrapping_sub(ts) as f64 * 1e-6;
                    if (dts - (host - h)).abs() > 0.05 {
                        self.stats.corrupt_blocks += 1;
                        self.odo_rejects += 1;
                        // Three in a row: the anchor itself was bad, or the clock jumped.
                        if self.odo_rejects >= 3 {
                            self.last_odo = Some((o.timestamp_us, host));
                            self.odo_rejects = 0;
                        }
                        return self.locate();
                    }
                }
                self.odo_rejects = 0;
                self.last_odo = Some((o.timestamp_us, host));
                let s = self.odo_clock.unwrap_s(o.timestamp_us);
                self.odo_clock.observe(s, host);
                let t_s = self.odo_clock.host_s(s);
                if !self.set_leading_end(o.flags & odo_flags::REVERSE != 0, o.distance_mm, t_s) {
                    return self.locate();
                }
                self.heard.odometry = Some(host);
                let slipping = o.flags & (odo_flags::SLIP | odo_flags::SLIDE) != 0;
                self.fusion.odometry(
                    t_s,
                    self.travelled_mm(o.distance_mm),
                    o.speed_mm_per_s as f64 * 1e-3,
                    slipping,
                );
            }
            Ok(Frame::Gnss(g)) => {
                if g.fix > 0 {
                    self.heard.gnss_fix = Some(host);
                }
                self.fusion.gnss(
                    host - GNSS_LATENCY_S,
                    g.lat_e7 as f64 * 1e-7,
                    g.lon_e7 as f64 * 1e-7,
                    g.fix > 0,
                );
            }
            Ok(Frame::Status(_)) => {}
            Ok(Frame::Accel(a)) => self.accel(host, &a),
        }
        self.locate()
    }

    fn accel(&mut self, host: f64, a: &axlewatch_wire::protocol::AccelBlock) {
        let fs = self.cfg.sample_rate_hz;
        let ch = a.channel as usize;
        let cfg = &self.cfg;
        let rules = self.rules.clone();
        let count = self.channels.len();
        let c = self.channels[ch].get_or_insert_with(|| Channel {
            clock: ClockSync::new(ACCEL_TIMESTAMP_MODULUS_US as u64),
            last_seq: None,
            last_ts_us: 0,
            suspect: None,
            held: None,
            last_pushed: 0.0,
            last_sensor_s: 0.0,
            wps: StreamingWps::staggered(cfg, ch, count),
            pending: VecDeque::new(),
            windower: Windower::new(a.channel, cfg, rules),
            runs: Vec::new(),
            buf: Vec::with_capacity(4 * SAMPLES_PER_FRAME),
        });
        let n = SAMPLES_PER_FRAME;
        let block_us = n as f64 / fs * 1e6;
        let mut lost = 0u64;
        if let Some(prev) = c.last_seq {
            let step = a.sequence.wrapping_sub(prev);
            if step == 0 || step > 0x8000 {
                self.stats.dropped_blocks += 1;
                return;
            }
            // A block's sequence step and timestamp step must agree: one corrupted header
            // byte must not open a phantom gap (or stall the channel behind it).
            let dts = (a.timestamp_us.wrapping_sub(c.last_ts_us)) % ACCEL_TIMESTAMP_MODULUS_US;
            let expected = step as f64 * block_us;
            let consistent = (dts as f64 - expected).abs() < 0.25 * block_us + 200.0;
            if !consistent {
                let follows = c.suspect.is_some_and(|(sq, ts)| {
                    a.sequence.wrapping_sub(sq) == 1
                        && ((a.timestamp_us.wrapping_sub(ts) % ACCEL_TIMESTAMP_MODULUS_US) as f64
                            - block_us)
                            .abs()
                            < 0.25 * block_us + 200.0
                });
                if !follows {
                    c.suspect = Some((a.sequence, a.timestamp_us));
                    self.stats.corrupt_blocks += 1;
                    return;
                }
                // Two blocks agree on a new timeline: a clock jump or a sequence restart.
                // The first of them was counted corrupt and is lost.
                self.stats.corrupt_blocks -= 1;
                self.stats.resyncs += 1;
                lost = 1;
                c.clock = ClockSync::new(ACCEL_TIMESTAMP_MODULUS_US as u64);
            } else {
                lost = (step - 1) as u64;
            }
        }
        c.suspect = None;
        c.last_seq = Some(a.sequence);
        c.last_ts_us = a.timestamp_us;
        let t_first = c.clock.unwrap_s(a.timestamp_us);
        c.clock.observe(t_first + (n - 1) as f64 / fs, host);
        self.stats.blocks += 1;
        self.stats.lost_blocks += lost;
        if let Some(t) = self.heard.channels.get_mut(ch) {
            *t = Some(host);
        }
        c.buf.clear();
        let mut block: Vec<f64> = a
            .samples
            .iter()
            .map(|&s| s as f64 * ACCEL_SCALE_MPS2)
            .collect();
        let mut times: Vec<f64> = (0..n)
            .map(|i| c.clock.host_s(t_first + i as f64 / fs))
            .collect();
        // The previous block's last sample goes first, repaired now that its next neighbour
        // is known — unless a gap lies between them (then it is taken as it is).
        if let Some((t, v)) = c.held.take() {
            if lost == 0 {
                block.insert(0, v);
                times.insert(0, t);
            } else {
                c.pending.push_back((t, false, v as f32));
                c.buf.push(v);
                c.last_pushed = v;
            }
        }
        self.stats.repaired_samples += repair_spikes(&mut block, c.last_pushed);
        let (t_last, v_last) = (times.pop().expect("a block"), block.pop().expect("a block"));
        // Lost blocks: a straight line from the last sample to the next keeps the transform's
        // time axis without the click a zero fill would put into it; the samples are marked.
        let lost_samples = (lost as usize * n).min(fs as usize * 10);
        let next = block.first().copied().unwrap_or(v_last);
        for i in 0..lost_samples {
            let t = t_first - (lost_samples - i) as f64 / fs;
            c.pending.push_back((c.clock.host_s(t), true, 0.0));
            let w = (i + 1) as f64 / (lost_samples + 1) as f64;
            c.buf.push(c.last_pushed + w * (next - c.last_pushed));
        }
        for (&t, &v) in times.iter().zip(&block) {
            c.pending.push_back((t, false, v as f32));
            c.buf.push(v);
        }
        c.last_pushed = c.buf.last().copied().unwrap_or(c.last_pushed);
        c.held = Some((t_last, v_last));
        c.last_sensor_s = t_first + n as f64 / fs;
        self.transform(ch, false);
        if let Some((scale, sigma)) = self.axle_lag.estimate() {
            if scale != self.fusion.scale() {
                self.fusion.set_axle_scale(scale, sigma);
            }
        }
    }

    fn locate(&mut self) -> Vec<LocatedWindow> {
        self.stats.rejected_position = self.fusion.rejected_odometry + self.fusion.rejected_gnss;
        self.stats.position_jumps = self
            .channels
            .iter()
            .flatten()
            .map(|c| c.windower.jumps)
            .sum();
        let windows = std::mem::take(&mut self.out);
        windows
            .into_iter()
            .map(|w| {
                self.stats.windows += 1;
                if !w.flags.usable() {
                    self.stats.flagged_windows += 1;
                }
                let p = self.fusion.at(0.5 * (w.time_s.0 + w.time_s.1));
                let (lat, lon) = self.fusion.latlon_of(0.5 * (w.start_m + w.end_m));
                LocatedWindow {
                    lat,
                    lon,
                    sigma_m: p.sigma_m,
                    window: w,
                    b_end_leading: self.b_end_leading,
                }
            })
            .collect()
    }

    /// Ends the run: the transform is flushed, and the windows it completes are returned.
    pub fn finish(&mut self) -> Vec<LocatedWindow> {
        for ch in 0..self.channels.len() {
            if let Some(c) = self.channels[ch].as_mut() {
                if let Some((t, v)) = c.held.take() {
                    c.pending.push_back((t, false, v as f32));
                    c.buf.clear();
                    c.buf.push(v);
                    self.transform(ch, false);
                }
            }
            self.transform(ch, true);
        }
        self.locate()
    }

    /// Runs channel `ch`'s transform over its buffered block (or, with `flush`, to its end),
    /// placing each output on the track.
    fn transform(&mut self, ch: usize, flush: bool) {
        let FeatureExtractor {
            channels,
            fusion,
            axle_lag,
            wheels,
            pool,
            out,
            geometry,
            b_end_leading,
            ..
        } = self;
        let Some(c) = channels[ch].as_mut() else {
            return;
        };
        let buf = std::mem::take(&mut c.buf);
        {
            let offset_m = geometry.behind_leading_m(ch / 2, *b_end_leading);
            let (wps, mut place) =
                c.placer(ch, fusion, axle_lag, wheels.as_mut(), offset_m, pool, out);
            if flush {
                wps.flush_runs(&mut place);
            } else {
                wps.push_runs(&buf, &mut place);
            }
        }
        c.buf = buf;
    }
}

#[cfg(test)]
mod tests;
