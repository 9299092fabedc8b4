use super::*;
use proptest::prelude::*;

fn accel_strategy() -> impl Strategy<Value = Frame> {
    (
        0u8..8,
        0u8..32,
        any::<u16>(),
        0u32..ACCEL_TIMESTAMP_MODULUS_US,
        proptest::array::uniform29(any::<i16>()),
    )
        .prop_map(|(channel, flags, sequence, timestamp_us, samples)| {
            Frame::Accel(AccelBlock {
                channel,
                flags,
                sequence,
                timestamp_us,
                samples,
            })
        })
}

fn other_strategy() -> impl Strategy<Value = Frame> {
    prop_oneof![
        (
            any::<u32>(),
            any::<u16>(),
            any::<u8>(),
            any::<u8>(),
            any::<u32>()
        )
            .prop_map(|(a, b, c, d, e)| {
                Frame::Odometry(Odometry {
                    distance_mm: a,
                    speed_mm_per_s: b,
                    flags: c,
                    sequence: d,
                    timestamp_us: e,
                })
            }),
        (
            -900_000_000i32..=900_000_000,
            -1_800_000_000i32..=1_800_000_000,
            any::<u64>(),
            any::<[u8; 4]>()
        )
            .prop_map(|(lat, lon, t, b)| Frame::Gnss(Gnss {
                lat_e7: lat,
                lon_e7: lon,
                utc_ms: t,
                fix: b[0],
                hdop_e1: b[1],
                satellites: b[2],
                sequence: b[3],
            })),
        (
            0u8..8,
            any::<[u8; 3]>(),
            1u16..,
            any::<u16>(),
            any::<u32>(),
            any::<u32>()
        )
            .prop_map(|(ch, b, rate, range, t, up)| Frame::Status(SensorStatus {
                channel: ch,
                health: b[0],
                samples_per_frame: b[1],
                sequence: b[2],
                sample_rate_hz: rate,
                range_mps2: range,
                timestamp_us: t,
                uptime_s: up,
            })),
    ]
}

proptest! {
    #[test]
    fn accel_round_trip(f in accel_strategy()) {
        let raw = encode(&f);
        prop_assert_eq!(raw.data.len(), ACCEL_LEN);
        prop_assert!(raw.fd && raw.brs);
        prop_assert_eq!(decode(&raw).unwrap(), f);
    }

    #[test]
    fn other_frames_round_trip(f in other_strategy()) {
        prop_assert_eq!(decode(&encode(&f)).unwrap(), f);
    }

    #[test]
    fn arbitrary_frames_never_panic(id in 0u32..0x800, fd: bool, ext: bool, data in proptest::collection::vec(any::<u8>(), 0..=64)) {
        let raw = RawFrame { id, extended: ext, fd, brs: fd, esi: false, rtr: false, data };
        let mut stats = DecodeStats::default();
        let _ = stats.decode(&raw);
        prop_assert_eq!(stats.ok + stats.errors(), 1);
    }
}

#[test]
fn malformed_frames_give_typed_errors_and_are_counted() {
    let good = encode(&Frame::Odometry(Odometry {
        distance_mm: 1,
        speed_mm_per_s: 2,
        flags: 0,
        sequence: 3,
        timestamp_us: 4,
    }));
    let mut stats = DecodeStats::default();
    let mut truncated = good.clone();
    truncated.data.truncate(7);
    assert_eq!(
        stats.decode(&truncated),
        Err(DecodeError::WrongLength {
            id: ODOMETRY_ID,
            expected: 12,
            got: 7
        })
    );
    let mut classic = good.clone();
    classic.fd = false;
    assert_eq!(
        stats.decode(&classic),
        Err(DecodeError::NotFd { id: ODOMETRY_ID })
    );
    assert_eq!(
        stats.decode(&RawFrame::fd(0x7FF, vec![])),
        Err(DecodeError::UnknownId { id: 0x7FF })
    );
    let mut accel = encode(&Frame::Accel(AccelBlock {
        channel: 3,
        flags: 0,
        sequence: 0,
        timestamp_us: 0,
        samples: [0; SAMPLES_PER_FRAME],
    }));
    accel.data[0] = 5;
    assert_eq!(
        stats.decode(&accel),
        Err(DecodeError::ChannelMismatch {
            id: 0x103,
            channel: 5
        })
    );
    let mut gnss = encode(&Frame::Gnss(Gnss {
        lat_e7: 0,
        lon_e7: 0,
        utc_ms: 0,
        fix: 1,
        hdop_e1: 10,
        satellites: 9,
        sequence: 0,
    }));
    gnss.data[0..4].copy_from_slice(&1_000_000_000i32.to_le_bytes());
    assert!(matches!(
        stats.decode(&gnss),
        Err(DecodeError::OutOfRange {
            field: "lat_e7",
            ..
        })
    ));
    assert_eq!(stats.decode(&good).map(|_| ()), Ok(()));
    assert_eq!(
        (
            stats.ok,
            stats.wrong_length,
            stats.not_fd,
            stats.unknown_id,
            stats.channel_mismatch,
            stats.out_of_range
        ),
        (1, 1, 1, 1, 1, 1)
    );
    assert!(stats.to_string().contains("1 wrong length"));
}

#[test]
fn default_set_fits_60_percent_of_a_500k_2m_bus_even_with_worst_case_stuffing() {
    let worst = bus_load(4, 10240.0, 500e3, 2e6, true);
    let best = bus_load(4, 10240.0, 500e3, 2e6, false);
    assert!(worst <= 0.60, "worst-case load {worst:.4}");
    assert!(best < worst && best > 0.4, "{best}");
    // 8 channels need the second interface.
    assert!(bus_load(8, 10240.0, 500e3, 2e6, false) > 0.8);
    // A 64-byte frame: 29 nominal bits (+4 stuff) and 550 data bits (+129 stuff).
    let t = fd_frame_time_s(64, 500e3, 2e6, true);
    assert!((t - (33.0 / 500e3 + 679.0 / 2e6)).abs() < 1e-12, "{t}");
}

#[test]
fn quantise_saturates_and_flags_clipping() {
    assert_eq!(AccelBlock::quantise(1.0), (50, false));
    assert_eq!(AccelBlock::quantise(-0.01), (-1, false));
    assert_eq!(AccelBlock::quantise(1e4), (i16::MAX, true));
    assert_eq!(AccelBlock::quantise(-1e4), (i16::MIN, true));
}
