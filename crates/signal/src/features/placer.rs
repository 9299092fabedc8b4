//! Placing a channel's transform output on the track: each sample's chainage from the
//! position fusion, runs of samples sharing a window column summed once, and the samples fed
//! to the axle-lag estimate and the wheel monitor on the way.

use super::MAX_ODOMETRY_GAP_S;
use crate::wheel::WheelMonitor;
use crate::window::{FeaturePool, PlacedRun, Window, Windower};
use crate::wps::PowerSink;
use axlewatch_position::axle_lag::AxleLagScale;
use axlewatch_position::position::PositionFusion;
use std::collections::VecDeque;

/// Where the samples of one run of a channel's transform output lie: one column, lost or not.
#[derive(Debug, Clone, Copy)]
pub(super) struct RunPlace {
    /// None: the transform's padding past the last sample (nothing pending for it).
    column: Option<i64>,
    chainage_m: f64,
    samples: u32,
    time_s: (f64, f64),
    speed_sum_mps: f64,
    lost: bool,
    no_position: u32,
}

/// Cuts a channel's transform output into runs of samples sharing a column and a lost flag,
/// and windows each run's summed power. Each placed sample also goes, with its odometer
/// distance, to the axle-lag scale estimate (as channel `ch`).
pub(super) struct Placer<'a> {
    pub(super) ch: usize,
    pub(super) pending: &'a mut VecDeque<(f64, bool, f32)>,
    pub(super) fusion: &'a PositionFusion,
    pub(super) axle_lag: &'a mut AxleLagScale,
    pub(super) wheels: Option<&'a mut WheelMonitor>,
    pub(super) axle_offset_m: f64,
    pub(super) windower: &'a mut Windower,
    pub(super) pool: &'a mut FeaturePool,
    pub(super) out: &'a mut Vec<Window>,
    pub(super) runs: &'a mut Vec<RunPlace>,
    pub(super) next_run: usize,
}

impl PowerSink for Placer<'_> {
    fn runs(&mut self, _first: u64, count: usize, lengths: &mut Vec<usize>) {
        self.runs.clear();
        self.next_run = 0;
        for _ in 0..count {
            let place = match self.pending.pop_front() {
                None => RunPlace {
                    column: None,
                    chainage_m: 0.0,
                    samples: 1,
                    time_s: (0.0, 0.0),
                    speed_sum_mps: 0.0,
                    lost: true,
                    no_position: 0,
                },
                Some((host, lost, value)) => {
                    let p = self.fusion.along(host);
                    let no_position = p.odometry_gap_s > MAX_ODOMETRY_GAP_S;
                    if !lost && !no_position {
                        self.axle_lag.push(self.ch, p.odometer_m, value as f64);
                    }
                    let chainage_m = p.chainage_m - self.axle_offset_m;
                    if let (false, false, Some(w)) = (lost, no_position, self.wheels.as_mut()) {
                        w.push(self.ch, chainage_m, host, value as f64);
                    }
                    RunPlace {
                        column: Some(self.windower.column_of(chainage_m)),
                        chainage_m,
                        samples: 1,
                        time_s: (host, host),
                        speed_sum_mps: p.speed_mps,
                        lost,
                        no_position: no_position as u32,
                    }
                }
            };
            match self.runs.last_mut() {
                Some(r) if r.column == place.column && r.lost == place.lost => {
                    r.samples += 1;
                    r.time_s = (
                        r.time_s.0.min(place.time_s.0),
                        r.time_s.1.max(place.time_s.1),
                    );
                    r.speed_sum_mps += place.speed_sum_mps;
                    r.no_position += place.no_position;
                    *lengths.last_mut().expect("one per run") += 1;
                }
                _ => {
                    self.runs.push(place);
                    lengths.push(1);
                }
            }
        }
    }

    fn power(&mut self, sums: &[f32]) {
        let r = self.runs[self.next_run];
        self.next_run += 1;
        if r.column.is_none() {
            return;
        }
        self.windower.push(
            PlacedRun {
                chainage_m: r.chainage_m,
                samples: r.samples,
                time_s: r.time_s,
                speed_sum_mps: r.speed_sum_mps,
                power: sums,
                lost: r.lost,
                no_position: r.no_position,
            },
            self.pool,
            self.out,
        );
    }
}
