//! The payloads on the bus: fixed-size `#[repr(C)]` records sent zero-copy, their layout the
//! contract that `examples/subscriber.py` mirrors byte for byte (a change here is a change of
//! the subscribers' protocol), and their conversion from the alarm records.

use crate::alarm::{Alarm, Rail};
use crate::model::CLASSES;
use crate::wheel::{VehicleAlarm, WheelDefect};
use iceoryx2::prelude::*;

/// Bytes of the alarm id in the payload (NUL-padded UTF-8).
pub const ID_BYTES: usize = 96;
/// Bytes of the model label in the payload (NUL-padded UTF-8).
pub const MODEL_BYTES: usize = 48;

/// An alarm as published. Strings are NUL-padded UTF-8, cut at the field's size.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("AxlewatchAlarm")]
pub struct AlarmPayload {
    /// Unix seconds when the first confirming window ended.
    pub time_s: f64,
    /// Located chainage, m.
    pub chainage_m: f64,
    /// Latitude, degrees.
    pub lat: f64,
    /// Longitude, degrees.
    pub lon: f64,
    /// 1σ along-track uncertainty of lat/lon, m.
    pub position_sigma_m: f64,
    /// Speed, m/s.
    pub speed_mps: f64,
    /// Route chainage on the track map, m; NaN without a map.
    pub route_chainage_m: f64,
    /// Mean class probabilities TSS1..TSS10.
    pub probabilities: [f32; CLASSES],
    /// Probability of `tss`.
    pub confidence: f32,
    /// Axles that saw it.
    pub confirmations: u32,
    /// 0 first; a higher one replaces the alarm of the same id (a better position).
    pub revision: u32,
    /// 1..=10.
    pub tss: u8,
    /// 0 left, 1 right.
    pub rail: u8,
    /// Bit `a − 1` set for every axle `a` that saw it.
    pub axles_mask: u8,
    /// The rail named in the map's direction: 0 left, 1 right, 255 without a map.
    pub route_rail: u8,
    /// The alarm's id (as in the journal).
    pub id: [u8; ID_BYTES],
    /// The model's label.
    pub model: [u8; MODEL_BYTES],
}

/// A vehicle alarm (a defective wheel) as published on the vehicle service.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("AxlewatchVehicleAlarm")]
pub struct VehiclePayload {
    /// Unix seconds when raised.
    pub time_s: f64,
    /// Unix seconds when the wheel first looked defective.
    pub first_seen_s: f64,
    /// The axle's chainage when raised, m.
    pub chainage_m: f64,
    /// Measured rolling circumference, m.
    pub circumference_m: f64,
    /// Out-of-round: acceleration amplitude at the order; flat: impact peak; m/s².
    pub strength_mps2: f64,
    /// Coherence of the wheel's channel.
    pub coherence: f64,
    /// Confidence (a strength, not a probability).
    pub confidence: f32,
    /// Out-of-round: harmonic order; flat: 0.
    pub order: u32,
    /// Axle 1..=4.
    pub axle: u8,
    /// 0 left, 1 right.
    pub rail: u8,
    /// 1 wheel flat, 2 out-of-round.
    pub defect: u8,
    /// Layout padding, zero.
    pub reserved: [u8; 5],
    /// The alarm's id (as in the journal).
    pub id: [u8; ID_BYTES],
}

impl From<&VehicleAlarm> for VehiclePayload {
    fn from(v: &VehicleAlarm) -> Self {
        let mut p = VehiclePayload {
            time_s: v.time_s,
            first_seen_s: v.first_seen_s,
            chainage_m: v.chainage_m,
            circumference_m: v.circumference_m,
            strength_mps2: v.amplitude_mps2.or(v.impact_mps2).unwrap_or(0.0),
            coherence: v.coherence,
            confidence: v.confidence,
            order: v.order.unwrap_or(0),
            axle: v.axle,
            rail: u8::from(v.rail == Rail::Right),
            defect: match v.defect {
                WheelDefect::WheelFlat => 1,
                WheelDefect::OutOfRound => 2,
            },
            reserved: [0; 5],
            id: [0; ID_BYTES],
        };
        fill(&mut p.id, &v.id);
        p
    }
}

/// The daemon's health, once per period.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("AxlewatchStatus")]
pub struct StatusPayload {
    /// Unix seconds of this sample.
    pub time_s: f64,
    /// Last fused chainage of axle 1, m.
    pub chainage_m: f64,
    /// Last position.
    pub lat: f64,
    /// Last position.
    pub lon: f64,
    /// Last speed.
    pub speed_mps: f64,
    /// Frames per second over the last period.
    pub frames_per_s: f64,
    /// Windows per second over the last period.
    pub windows_per_s: f64,
    /// Frames received.
    pub frames: u64,
    /// Windows made.
    pub windows: u64,
    /// Of which flagged and not classified (low speed, lost samples, no position).
    pub flagged_windows: u64,
    /// Accelerometer blocks lost (sequence gaps).
    pub lost_blocks: u64,
    /// Frames that did not decode.
    pub decode_errors: u64,
    /// Frames the sockets dropped (queue full, kernel overflow).
    pub dropped_frames: u64,
    /// Alarms published.
    pub alarms: u64,
    /// Deliveries of alarms that found a subscriber's buffer full (the journal has them).
    pub undelivered: u64,
    /// Frames with inconsistent headers (corrupted), dropped.
    pub corrupt_blocks: u64,
    /// Corrupted samples repaired.
    pub repaired_samples: u64,
    /// Odometry readings and GNSS fixes refused as implausible.
    pub rejected_position: u64,
    /// 1 when frames arrive, nothing was lost over the last period and no accelerometer
    /// channel is silent.
    pub healthy: u8,
    /// 1 when the position is GNSS-referenced.
    pub position_valid: u8,
    /// Accelerometer channels heard in this run: bit c for channel c (axle c / 2 + 1, side
    /// c % 2: 0 left, 1 right).
    pub channels_heard: u8,
    /// Of those, the ones silent now (unheard for 1 s): the sensor to look at.
    pub channels_silent: u8,
    /// Layout padding, zero.
    pub reserved: [u8; 4],
}

pub(super) fn fill(dst: &mut [u8], s: &str) {
    let b = s.as_bytes();
    let n = b.len().min(dst.len());
    dst[..n].copy_from_slice(&b[..n]);
}

/// The text of a NUL-padded field.
pub fn text(field: &[u8]) -> String {
    let end = field.iter().position(|&b| b == 0).unwrap_or(field.len());
    String::from_utf8_lossy(&field[..end]).into_owned()
}

impl From<&Alarm> for AlarmPayload {
    fn from(a: &Alarm) -> Self {
        let mut p = AlarmPayload {
            time_s: a.time_s,
            chainage_m: a.chainage_m,
            lat: a.lat,
            lon: a.lon,
            position_sigma_m: a.position_sigma_m,
            speed_mps: a.speed_mps,
            route_chainage_m: a.route_chainage_m.unwrap_or(f64::NAN),
            probabilities: a.probabilities,
            confidence: a.confidence,
            confirmations: a.confirmations,
            revision: a.revision,
            tss: a.tss,
            rail: match a.rail {
                Rail::Left => 0,
                Rail::Right => 1,
            },
            axles_mask: a
                .axles
                .iter()
                .filter(|&&x| (1..=8).contains(&x))
                .fold(0, |m, &x| m | 1 << (x - 1)),
            route_rail: match a.route_rail {
                Some(Rail::Left) => 0,
                Some(Rail::Right) => 1,
                None => 255,
            },
            id: [0; ID_BYTES],
            model: [0; MODEL_BYTES],
        };
        fill(&mut p.id, &a.id);
        fill(&mut p.model, &a.model);
        p
    }
}
