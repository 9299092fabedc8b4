//! Time stamps as alarms carry them: RFC 3339 in UTC, to the millisecond.

/// RFC 3339 UTC of Unix seconds, to the millisecond (`2025-12-14T00:00:00.250Z`). Times
/// outside what `jiff` represents (years −9999..=9999, less a day) are clamped to it; NaN is
/// the epoch.
pub fn rfc3339(unix_s: f64) -> String {
    use jiff::Timestamp;
    let ms = (unix_s * 1000.0).round() as i64;
    let t = Timestamp::from_millisecond(ms).unwrap_or(if ms < 0 {
        Timestamp::MIN
    } else {
        Timestamp::MAX
    });
    format!("{t:.3}")
}

/// Unix seconds of an RFC 3339 time (`2025-12-14T00:00:00.25Z`, any offset), or of a UTC
/// date and time written without one (`2025-12-14T00:00:00`, `2025-12-14`); `None` for
/// anything else.
pub fn unix_s(text: &str) -> Option<f64> {
    use jiff::{civil, tz::Offset, Timestamp};
    let t = text.parse::<Timestamp>().ok().or_else(|| {
        let dt = text.parse::<civil::DateTime>().ok().or_else(|| {
            text.parse::<civil::Date>()
                .ok()
                .map(|d| d.to_datetime(civil::Time::midnight()))
        })?;
        Offset::UTC.to_timestamp(dt).ok()
    })?;
    Some(t.as_duration().as_secs_f64())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc3339_is_right() {
        assert_eq!(rfc3339(0.0), "1970-01-01T00:00:00.000Z");
        assert_eq!(rfc3339(1_765_670_400.25), "2025-12-14T00:00:00.250Z");
        assert_eq!(rfc3339(951_825_600.0), "2000-02-29T12:00:00.000Z");
        assert_eq!(rfc3339(-0.0004), "1970-01-01T00:00:00.000Z");
        // jiff's latest instant (it keeps room for any UTC offset).
        assert_eq!(rfc3339(1e300), "9999-12-30T22:00:00.999Z");
        assert_eq!(rfc3339(f64::NAN), "1970-01-01T00:00:00.000Z");
    }

    #[test]
    fn unix_seconds_of_rfc3339_and_of_utc_without_an_offset() {
        assert_eq!(unix_s("1970-01-01T00:00:00Z"), Some(0.0));
        assert_eq!(unix_s("2025-12-14T00:00:00.25Z"), Some(1_765_670_400.25));
        assert_eq!(unix_s("2025-12-14T01:00:00+01:00"), Some(1_765_670_400.0));
        assert_eq!(unix_s("2025-12-14T00:00:00"), Some(1_765_670_400.0));
        assert_eq!(unix_s("2000-02-29"), Some(951_782_400.0));
        assert_eq!(unix_s(&rfc3339(1_765_670_400.25)), Some(1_765_670_400.25));
        for bad in ["yesterday", "2025-02-30", "2025-13-01T00:00:00Z", ""] {
            assert_eq!(unix_s(bad), None, "{bad}");
        }
    }
}
