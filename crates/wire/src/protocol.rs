//! The axlewatch CAN FD wire protocol: accelerometer blocks, odometry, GNSS and sensor status.
//!
//! All frames are CAN FD with 11-bit identifiers, little-endian fields, and the bit-rate
//! switch set. `deploy/axlewatch.dbc` states the same layout for other tools; `docs/protocol.md`
//! explains it and its bus load. Decoding never panics: every malformed frame is a typed
//! [`DecodeError`], and [`DecodeStats`] counts them.

use std::fmt;

/// Accelerometer block identifiers: `ACCEL_BASE_ID + channel`, channel 0..=7.
pub const ACCEL_BASE_ID: u32 = 0x100;
/// Sensor status identifiers: `STATUS_BASE_ID + channel`.
pub const STATUS_BASE_ID: u32 = 0x180;
/// Odometry identifier.
pub const ODOMETRY_ID: u32 = 0x200;
/// GNSS identifier.
pub const GNSS_ID: u32 = 0x300;
/// Number of accelerometer channels the protocol addresses.
pub const MAX_CHANNELS: u8 = 8;

/// The rail, seen in the direction of travel (increasing run chainage).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Hash,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Rail {
    /// Left rail.
    Left,
    /// Right rail.
    Right,
}

impl Rail {
    /// As written in records: `left`, `right`.
    pub fn name(self) -> &'static str {
        match self {
            Rail::Left => "left",
            Rail::Right => "right",
        }
    }

    /// The other rail.
    pub fn other(self) -> Rail {
        match self {
            Rail::Left => Rail::Right,
            Rail::Right => Rail::Left,
        }
    }

    /// The rail of an accelerometer channel.
    pub fn of_channel(channel: u8) -> Rail {
        if channel.is_multiple_of(2) {
            Rail::Left
        } else {
            Rail::Right
        }
    }
}

/// Samples in one accelerometer block (a 6-byte header leaves 58 of the 64 bytes).
pub const SAMPLES_PER_FRAME: usize = 29;
/// Accelerometer timestamps wrap at 2^24 µs (16.8 s); receivers unwrap them.
pub const ACCEL_TIMESTAMP_MODULUS_US: u32 = 1 << 24;
/// Acceleration per LSB of a sample.
pub const ACCEL_SCALE_MPS2: f64 = 0.02;
/// Payload lengths.
pub const ACCEL_LEN: usize = 64;
/// Odometry payload length.
pub const ODOMETRY_LEN: usize = 12;
/// GNSS payload length.
pub const GNSS_LEN: usize = 20;
/// Status payload length.
pub const STATUS_LEN: usize = 16;

/// Payload lengths a CAN FD frame can have (DLC 0..=15).
pub const FD_PAYLOAD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// A raw CAN (FD) frame as it travels on the bus or sits in a candump log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawFrame {
    /// Identifier (11 or 29 bit).
    pub id: u32,
    /// 29-bit identifier.
    pub extended: bool,
    /// CAN FD frame.
    pub fd: bool,
    /// Bit-rate switch (FD only).
    pub brs: bool,
    /// Error state indicator (FD only).
    pub esi: bool,
    /// Remote transmission request (classic only).
    pub rtr: bool,
    /// Payload (≤ 8 bytes classic, ≤ 64 FD).
    pub data: Vec<u8>,
}

impl RawFrame {
    /// An FD frame with BRS set, as axlewatch sensors send.
    pub fn fd(id: u32, data: Vec<u8>) -> RawFrame {
        RawFrame {
            id,
            extended: false,
            fd: true,
            brs: true,
            esi: false,
            rtr: false,
            data,
        }
    }
}

/// Sensor health flags (status frame and accelerometer block).
pub mod health {
    /// A sample of the block hit the range limit.
    pub const CLIPPED: u8 = 0x01;
    /// The sensor reports an internal fault.
    pub const FAULT: u8 = 0x02;
    /// The sensor clock is not disciplined (free-running).
    pub const CLOCK_FREE: u8 = 0x04;
}

/// Odometry flags.
pub mod odo_flags {
    /// Running in reverse (distance counts down).
    pub const REVERSE: u8 = 0x01;
    /// Wheel slip detected (tachometer runs fast).
    pub const SLIP: u8 = 0x02;
    /// Wheel slide detected (tachometer runs slow or locks).
    pub const SLIDE: u8 = 0x04;
}

/// A block of consecutive samples from one accelerometer channel.
#[derive(Debug, Clone, PartialEq)]
pub struct AccelBlock {
    /// Channel 0..=7: `2·(axle − 1) + side`, side 0 = left (3 bits on the wire).
    pub channel: u8,
    /// Health flags of this block ([`health`], 5 bits on the wire).
    pub flags: u8,
    /// Per-channel block counter (wraps at 2^16).
    pub sequence: u16,
    /// Sensor-clock time of the first sample, microseconds, modulo 2^24.
    pub timestamp_us: u32,
    /// Raw samples; physical value = raw × [`ACCEL_SCALE_MPS2`].
    pub samples: [i16; SAMPLES_PER_FRAME],
}

impl AccelBlock {
    /// A sample in m/s².
    pub fn sample_mps2(&self, i: usize) -> f64 {
        self.samples[i] as f64 * ACCEL_SCALE_MPS2
    }

    /// Quantises m/s² to a raw sample, saturating; returns (raw, clipped).
    pub fn quantise(v_mps2: f64) -> (i16, bool) {
        let r = (v_mps2 / ACCEL_SCALE_MPS2).round();
        if r >= i16::MAX as f64 {
            (i16::MAX, true)
        } else if r <= i16::MIN as f64 {
            (i16::MIN, true)
        } else {
            (r as i16, false)
        }
    }
}

/// Cumulative distance and speed from the wheel tachometer.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    /// Distance counted since power-up, millimetres (wraps at 2^32 mm ≈ 4295 km).
    pub distance_mm: u32,
    /// Speed, mm/s.
    pub speed_mm_per_s: u16,
    /// [`odo_flags`].
    pub flags: u8,
    /// Frame counter.
    pub sequence: u8,
    /// Sensor-clock time, microseconds.
    pub timestamp_us: u32,
}

/// A GNSS fix.
#[derive(Debug, Clone, PartialEq)]
pub struct Gnss {
    /// Latitude, 1e-7 degrees.
    pub lat_e7: i32,
    /// Longitude, 1e-7 degrees.
    pub lon_e7: i32,
    /// UTC time of the fix, milliseconds since 1970.
    pub utc_ms: u64,
    /// Fix quality: 0 none, 1 GNSS, 2 differential, 4 RTK fixed, 5 RTK float.
    pub fix: u8,
    /// Horizontal dilution of precision, 0.1 units.
    pub hdop_e1: u8,
    /// Satellites used.
    pub satellites: u8,
    /// Frame counter.
    pub sequence: u8,
}

/// Heartbeat of one accelerometer (1 Hz).
#[derive(Debug, Clone, PartialEq)]
pub struct SensorStatus {
    /// Channel 0..=7.
    pub channel: u8,
    /// [`health`] flags.
    pub health: u8,
    /// Samples per block.
    pub samples_per_frame: u8,
    /// Frame counter.
    pub sequence: u8,
    /// Output sample rate.
    pub sample_rate_hz: u16,
    /// Full-scale range, m/s².
    pub range_mps2: u16,
    /// Sensor-clock time, microseconds.
    pub timestamp_us: u32,
    /// Seconds since power-up.
    pub uptime_s: u32,
}

/// A decoded axlewatch frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Frame {
    /// Accelerometer block.
    Accel(AccelBlock),
    /// Odometry.
    Odometry(Odometry),
    /// GNSS fix.
    Gnss(Gnss),
    /// Sensor status.
    Status(SensorStatus),
}

/// Why a frame could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// Not an identifier of this protocol.
    #[error("unknown CAN id 0x{id:X}")]
    UnknownId {
        /// The identifier.
        id: u32,
    },
    /// A classic CAN, extended-id or remote frame where an FD frame was expected.
    #[error("CAN id 0x{id:X}: expected a CAN FD frame with an 11-bit id")]
    NotFd {
        /// The identifier.
        id: u32,
    },
    /// The payload has the wrong length.
    #[error("CAN id 0x{id:X}: payload of {got} bytes, expected {expected}")]
    WrongLength {
        /// The identifier.
        id: u32,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// The channel byte disagrees with the identifier, or is out of range.
    #[error("CAN id 0x{id:X}: channel byte {channel} does not match the id")]
    ChannelMismatch {
        /// The identifier.
        id: u32,
        /// The channel byte.
        channel: u8,
    },
    /// A field holds an impossible value.
    #[error("CAN id 0x{id:X}: {field} = {value} is out of range")]
    OutOfRange {
        /// The identifier.
        id: u32,
        /// Field name.
        field: &'static str,
        /// The value.
        value: i64,
    },
}

/// Counts of decoded frames and of each kind of decode error.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// Frames decoded.
    pub ok: u64,
    /// Unknown identifiers.
    pub unknown_id: u64,
    /// Non-FD frames.
    pub not_fd: u64,
    /// Wrong payload lengths (truncated frames among them).
    pub wrong_length: u64,
    /// Channel mismatches.
    pub channel_mismatch: u64,
    /// Out-of-range fields.
    pub out_of_range: u64,
}

impl DecodeStats {
    /// Decodes a frame and counts the outcome.
    pub fn decode(&mut self, raw: &RawFrame) -> Result<Frame, DecodeError> {
        let r = decode(raw);
        match &r {
            Ok(_) => self.ok += 1,
            Err(DecodeError::UnknownId { .. }) => self.unknown_id += 1,
            Err(DecodeError::NotFd { .. }) => self.not_fd += 1,
            Err(DecodeError::WrongLength { .. }) => self.wrong_length += 1,
            Err(DecodeError::ChannelMismatch { .. }) => self.channel_mismatch += 1,
            Err(DecodeError::OutOfRange { .. }) => self.out_of_range += 1,
        }
        r
    }

    /// All errors.
    pub fn errors(&self) -> u64 {
        self.unknown_id
            + self.not_fd
            + self.wrong_length
            + self.channel_mismatch
            + self.out_of_range
    }
}

impl fmt::Display for DecodeStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} ok, {} unknown id, {} not FD, {} wrong length, {} channel mismatch, {} out of range",
            self.ok, self.unknown_id, self.not_fd, self.wrong_length, self.channel_mismatch, self.out_of_range
        )
    }
}

fn u16_at(d: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([d[i], d[i + 1]])
}
fn u32_at(d: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([d[i], d[i + 1], d[i + 2], d[i + 3]])
}

/// Decodes one frame.
pub fn decode(raw: &RawFrame) -> Result<Frame, DecodeError> {
    let id = raw.id;
    let known = (ACCEL_BASE_ID..ACCEL_BASE_ID + MAX_CHANNELS as u32).contains(&id)
        || (STATUS_BASE_ID..STATUS_BASE_ID + MAX_CHANNELS as u32).contains(&id)
        || id == ODOMETRY_ID
        || id == GNSS_ID;
    if !known || raw.extended {
        return Err(if raw.extended && known {
            DecodeError::NotFd { id }
        } else {
            DecodeError::UnknownId { id }
        });
    }
    if !raw.fd || raw.rtr {
        return Err(DecodeError::NotFd { id });
    }
    let d = &raw.data;
    let need = |expected: usize| {
        if d.len() != expected {
            Err(DecodeError::WrongLength {
                id,
                expected,
                got: d.len(),
            })
        } else {
            Ok(())
        }
    };
    if id < STATUS_BASE_ID {
        need(ACCEL_LEN)?;
        let channel = d[0] & 0x07;
        if channel as u32 != id - ACCEL_BASE_ID {
            return Err(DecodeError::ChannelMismatch { id, channel });
        }
        let mut samples = [0i16; SAMPLES_PER_FRAME];
        for (i, s) in samples.iter_mut().enumerate() {
            *s = i16::from_le_bytes([d[6 + 2 * i], d[7 + 2 * i]]);
        }
        Ok(Frame::Accel(AccelBlock {
            channel,
            flags: d[0] >> 3,
            sequence: u16_at(d, 1),
            timestamp_us: u32::from_le_bytes([d[3], d[4], d[5], 0]),
            samples,
        }))
    } else if id < ODOMETRY_ID {
        need(STATUS_LEN)?;
        let channel = d[0];
        if channel as u32 != id - STATUS_BASE_ID {
            return Err(DecodeError::ChannelMismatch { id, channel });
        }
        let s = SensorStatus {
            channel,
            health: d[1],
            samples_per_frame: d[2],
            sequence: d[3],
            sample_rate_hz: u16_at(d, 4),
            range_mps2: u16_at(d, 6),
            timestamp_us: u32_at(d, 8),
            uptime_s: u32_at(d, 12),
        };
        if s.sample_rate_hz == 0 {
            return Err(DecodeError::OutOfRange {
                id,
                field: "sample_rate_hz",
                value: 0,
            });
        }
        Ok(Frame::Status(s))
    } else if id == ODOMETRY_ID {
        need(ODOMETRY_LEN)?;
        Ok(Frame::Odometry(Odometry {
            distance_mm: u32_at(d, 0),
            speed_mm_per_s: u16_at(d, 4),
            flags: d[6],
            sequence: d[7],
            timestamp_us: u32_at(d, 8),
        }))
    } else {
        need(GNSS_LEN)?;
        let g = Gnss {
            lat_e7: u32_at(d, 0) as i32,
            lon_e7: u32_at(d, 4) as i32,
            utc_ms: u64::from_le_bytes(d[8..16].try_into().expect("8 bytes")),
            fix: d[16],
            hdop_e1: d[17],
            satellites: d[18],
            sequence: d[19],
        };
        if g.lat_e7.unsigned_abs() > 900_000_000 {
            return Err(DecodeError::OutOfRange {
                id,
                field: "lat_e7",
                value: g.lat_e7 as i64,
            });
        }
        if g.lon_e7.unsigned_abs() > 1_800_000_000 {
            return Err(DecodeError::OutOfRange {
                id,
                field: "lon_e7",
                value: g.lon_e7 as i64,
            });
        }
        Ok(Frame::Gnss(g))
    }
}

/// Encodes a frame.
pub fn encode(frame: &Frame) -> RawFrame {
    match frame {
        Frame::Accel(a) => {
            let mut d = Vec::with_capacity(ACCEL_LEN);
            d.push((a.channel & 0x07) | (a.flags << 3));
            d.extend_from_slice(&a.sequence.to_le_bytes());
            d.extend_from_slice(&a.timestamp_us.to_le_bytes()[..3]);
            for s in a.samples {
                d.extend_from_slice(&s.to_le_bytes());
            }
            RawFrame::fd(ACCEL_BASE_ID + a.channel as u32, d)
        }
        Frame::Status(s) => {
            let mut d = Vec::with_capacity(STATUS_LEN);
            d.extend_from_slice(&[s.channel, s.health, s.samples_per_frame, s.sequence]);
            d.extend_from_slice(&s.sample_rate_hz.to_le_bytes());
            d.extend_from_slice(&s.range_mps2.to_le_bytes());
            d.extend_from_slice(&s.timestamp_us.to_le_bytes());
            d.extend_from_slice(&s.uptime_s.to_le_bytes());
            RawFrame::fd(STATUS_BASE_ID + s.channel as u32, d)
        }
        Frame::Odometry(o) => {
            let mut d = Vec::with_capacity(ODOMETRY_LEN);
            d.extend_from_slice(&o.distance_mm.to_le_bytes());
            d.extend_from_slice(&o.speed_mm_per_s.to_le_bytes());
            d.extend_from_slice(&[o.flags, o.sequence]);
            d.extend_from_slice(&o.timestamp_us.to_le_bytes());
            RawFrame::fd(ODOMETRY_ID, d)
        }
        Frame::Gnss(g) => {
            let mut d = Vec::with_capacity(GNSS_LEN);
            d.extend_from_slice(&g.lat_e7.to_le_bytes());
            d.extend_from_slice(&g.lon_e7.to_le_bytes());
            d.extend_from_slice(&g.utc_ms.to_le_bytes());
            d.extend_from_slice(&[g.fix, g.hdop_e1, g.satellites, g.sequence]);
            RawFrame::fd(GNSS_ID, d)
        }
    }
}

/// Time one CAN FD frame with an 11-bit id and bit-rate switch occupies the bus
/// (ISO 11898-1:2015 frame layout). `worst_case` counts a stuff bit after every 4 bits of the
/// dynamically stuffed fields; otherwise none (a lower bound).
pub fn fd_frame_time_s(payload: usize, nominal_bps: f64, data_bps: f64, worst_case: bool) -> f64 {
    // Nominal rate: SOF, 11-bit id, RRS, IDE, FDF, res, BRS = 17 bits; after the CRC delimiter:
    // ACK slot, ACK delimiter, 7 EOF, 3 intermission = 12 bits.
    let arb = 17.0;
    let tail = 12.0;
    // Data rate: ESI, 4 DLC, data; then stuff count (4), CRC (17 up to 16 bytes, 21 above)
    // with its fixed stuff bits (one per 4 bits), CRC delimiter.
    let dynamic = 1.0 + 4.0 + 8.0 * payload as f64;
    let crc = if payload <= 16 { 17.0 } else { 21.0 };
    let fixed = 4.0 + crc + ((4.0 + crc) / 4.0_f64).ceil() + 1.0;
    let (arb_stuff, data_stuff) = if worst_case {
        (
            ((arb - 1.0) / 4.0_f64).floor(),
            ((dynamic - 1.0) / 4.0_f64).floor(),
        )
    } else {
        (0.0, 0.0)
    };
    (arb + arb_stuff + tail) / nominal_bps + (dynamic + data_stuff + fixed) / data_bps
}

/// Fraction of a bus the protocol's frames take: `channels` accelerometers at
/// `sample_rate_hz`, 100 Hz odometry, 10 Hz GNSS and 1 Hz status per channel.
pub fn bus_load(
    channels: usize,
    sample_rate_hz: f64,
    nominal_bps: f64,
    data_bps: f64,
    worst_case: bool,
) -> f64 {
    let t = |n| fd_frame_time_s(n, nominal_bps, data_bps, worst_case);
    let blocks = channels as f64 * sample_rate_hz / SAMPLES_PER_FRAME as f64;
    blocks * t(ACCEL_LEN)
        + 100.0 * t(ODOMETRY_LEN)
        + 10.0 * t(GNSS_LEN)
        + channels as f64 * t(STATUS_LEN)
}

#[cfg(test)]
mod tests;
