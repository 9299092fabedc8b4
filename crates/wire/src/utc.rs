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
}
