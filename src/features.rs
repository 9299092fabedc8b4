//! From CAN frames to classified-ready windows: the stage chain shared by `axlewatch features`
//! (training data, inspection) and the daemon. Frames → decode → sensor clocks → sequence
//! gaps filled and marked → streaming WPS per channel → position fusion → distance windows.

use crate::candump::LogRecord;
use crate::position::{ClockSync, Position, PositionFusion};
use crate::protocol::{
    odo_flags, DecodeStats, Frame, ACCEL_SCALE_MPS2, ACCEL_TIMESTAMP_MODULUS_US, MAX_CHANNELS,
    SAMPLES_PER_FRAME,
};
use crate::window::{PlacedSample, Window, WindowRules, Windower};
use crate::wps::{FeatureConfig, StreamingWps};
use std::collections::VecDeque;

/// Where each axle is, behind the odometer's reference point (axle 1), in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleGeometry {
    /// Offsets of axles 1..=4.
    pub axle_offsets_m: [f64; 4],
}

impl Default for VehicleGeometry {
    /// A metro B car: 2.2 m wheelbase, 12.6 m between bogie centres.
    fn default() -> Self {
        VehicleGeometry {
            axle_offsets_m: [0.0, 2.2, 12.6, 14.8],
        }
    }
}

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
    /// Frames that did not decode.
    pub decode_errors: u64,
    /// Windows emitted.
    pub windows: u64,
    /// Of which flagged (not to be classified).
    pub flagged_windows: u64,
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
}

struct Channel {
    clock: ClockSync,
    last_seq: Option<u16>,
    last_sensor_s: f64,
    wps: StreamingWps,
    /// Sensor time and lost flag of every sample pushed and not yet output.
    pending: VecDeque<(f64, bool)>,
    windower: Windower,
    buf: Vec<f64>,
}

impl Channel {
    /// The channel's transform and the sink that places each of its outputs on the track
    /// (host time from the sensor clock, chainage from the fusion) and windows it.
    fn placer<'a>(
        &'a mut self,
        fusion: &'a PositionFusion,
        axle_offset_m: f64,
        out: &'a mut Vec<Window>,
    ) -> (&'a mut StreamingWps, impl FnMut(u64, &[f32]) + 'a) {
        let (pending, clock, windower) = (&mut self.pending, &self.clock, &mut self.windower);
        let place = move |_: u64, power: &[f32]| {
            // Flush pads past the last sample: nothing is pending for the padding.
            let Some((t_sensor, lost)) = pending.pop_front() else {
                return;
            };
            let host = clock.host_s(t_sensor);
            let p = fusion.at(host);
            windower.push(
                PlacedSample {
                    chainage_m: p.chainage_m - axle_offset_m,
                    time_s: host,
                    speed_mps: p.speed_mps,
                    power,
                    lost,
                    no_position: false,
                },
                out,
            );
        };
        (&mut self.wps, place)
    }
}

/// The extraction state of one run.
pub struct FeatureExtractor {
    cfg: FeatureConfig,
    geometry: VehicleGeometry,
    fusion: PositionFusion,
    odo_clock: ClockSync,
    channels: Vec<Option<Channel>>,
    rules: WindowRules,
    decode: DecodeStats,
    stats: ExtractStats,
    out: Vec<Window>,
}

impl FeatureExtractor {
    /// An extractor for a validated configuration.
    pub fn new(
        cfg: &FeatureConfig,
        rules: WindowRules,
        geometry: VehicleGeometry,
    ) -> FeatureExtractor {
        FeatureExtractor {
            cfg: cfg.clone(),
            geometry,
            fusion: PositionFusion::default(),
            odo_clock: ClockSync::new(1 << 32),
            channels: (0..MAX_CHANNELS).map(|_| None).collect(),
            rules,
            decode: DecodeStats::default(),
            stats: ExtractStats::default(),
            out: Vec::new(),
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> &ExtractStats {
        &self.stats
    }

    /// Decode counters so far.
    pub fn decode_stats(&self) -> &DecodeStats {
        &self.decode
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
                let s = self.odo_clock.unwrap_s(o.timestamp_us);
                self.odo_clock.observe(s, host);
                let slipping = o.flags & (odo_flags::SLIP | odo_flags::SLIDE) != 0;
                self.fusion.odometry(
                    self.odo_clock.host_s(s),
                    o.distance_mm,
                    o.speed_mm_per_s as f64 * 1e-3,
                    slipping,
                );
            }
            Ok(Frame::Gnss(g)) => {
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

    fn accel(&mut self, host: f64, a: &crate::protocol::AccelBlock) {
        let fs = self.cfg.sample_rate_hz;
        let ch = a.channel as usize;
        let cfg = &self.cfg;
        let rules = self.rules.clone();
        let c = self.channels[ch].get_or_insert_with(|| Channel {
            clock: ClockSync::new(ACCEL_TIMESTAMP_MODULUS_US as u64),
            last_seq: None,
            last_sensor_s: 0.0,
            wps: StreamingWps::new(cfg),
            pending: VecDeque::new(),
            windower: Windower::new(a.channel, cfg, rules),
            buf: Vec::with_capacity(4 * SAMPLES_PER_FRAME),
        });
        let mut lost = 0u64;
        if let Some(prev) = c.last_seq {
            let step = a.sequence.wrapping_sub(prev);
            if step == 0 || step > 0x8000 {
                self.stats.dropped_blocks += 1;
                return;
            }
            lost = (step - 1) as u64;
        }
        c.last_seq = Some(a.sequence);
        let t_first = c.clock.unwrap_s(a.timestamp_us);
        let n = SAMPLES_PER_FRAME;
        c.clock.observe(t_first + (n - 1) as f64 / fs, host);
        self.stats.blocks += 1;
        self.stats.lost_blocks += lost;
        c.buf.clear();
        // Lost blocks: zeros in their place keep the transform's time axis; they are marked.
        let lost_samples = (lost as usize * n).min(fs as usize * 10);
        for i in 0..lost_samples {
            let t = t_first - (lost_samples - i) as f64 / fs;
            c.pending.push_back((t, true));
            c.buf.push(0.0);
        }
        for (i, s) in a.samples.iter().enumerate() {
            c.pending.push_back((t_first + i as f64 / fs, false));
            c.buf.push(*s as f64 * ACCEL_SCALE_MPS2);
        }
        c.last_sensor_s = t_first + n as f64 / fs;
        let buf = std::mem::take(&mut c.buf);
        let axle_offset = self.geometry.axle_offsets_m[ch / 2];
        {
            let (wps, mut place) = c.placer(&self.fusion, axle_offset, &mut self.out);
            wps.push(&buf, &mut place);
        }
        c.buf = buf;
    }

    fn locate(&mut self) -> Vec<LocatedWindow> {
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
                }
            })
            .collect()
    }

    /// Ends the run: the transform is flushed, and the windows it completes are returned.
    pub fn finish(&mut self) -> Vec<LocatedWindow> {
        for ch in 0..self.channels.len() {
            let axle_offset = self.geometry.axle_offsets_m[ch / 2];
            let Some(c) = self.channels[ch].as_mut() else {
                continue;
            };
            let (wps, mut place) = c.placer(&self.fusion, axle_offset, &mut self.out);
            wps.flush(&mut place);
        }
        self.locate()
    }
}
