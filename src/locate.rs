//! Where in its window a defect lies: at the column of peak power in the band where its
//! class's signature lies (the study's section 5) — impacts (squats, joints, corrugation and
//! their combinations with a fastener defect) at or above [`LOCATE_IMPACT_MIN_HZ`], welds and
//! fastener defects alone in [`LOCATE_LOW_HZ`]. The feature stage locates each window by both
//! bands ([`locate`]), before its class is known; the alarm logic takes the spot of the
//! class the model gives it ([`crate::alarm::Verdict::spot`]).

use crate::features::{FeatureExtractor, LocatedWindow};
use crate::wps::FeatureConfig;
use std::time::Instant;

/// Lowest Fourier frequency of the rows used to locate an impact in its window: impacts are
/// broadband, and the high rows have the shortest wavelets along the track.
pub const LOCATE_IMPACT_MIN_HZ: f64 = 200.0;

/// The band that locates welds (30–60 Hz) and fastener defects (40–60 Hz): they barely
/// show above 200 Hz, where a stray impact elsewhere in the window would win.
pub const LOCATE_LOW_HZ: (f64, f64) = (30.0, 60.0);

/// Whether class `k` (0-based) is located in [`LOCATE_LOW_HZ`]: TSS6 welds, TSS7 fasteners.
pub fn located_low(k: usize) -> bool {
    matches!(k, 5 | 6)
}

/// A place on the track: a chainage and its latitude/longitude.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spot {
    /// Chainage, m.
    pub chainage_m: f64,
    /// Latitude, degrees.
    pub lat: f64,
    /// Longitude, degrees.
    pub lon: f64,
}

/// The column (0-based) of a window `[scales × columns]` with the most power in the rows
/// whose frequency lies in `band_hz` (inclusive), and that power (sum over those rows).
pub fn peak_column(features: &[f32], cfg: &FeatureConfig, band_hz: (f64, f64)) -> (usize, f64) {
    let ratio = (cfg.f_max_hz / cfg.f_min_hz).ln();
    let row = |hz: f64| (hz / cfg.f_min_hz).ln() / ratio * (cfg.scales - 1) as f64;
    let last = (cfg.scales - 1) as f64;
    let first_row = row(band_hz.0).ceil().clamp(0.0, last) as usize;
    let last_row = row(band_hz.1).floor().clamp(first_row as f64, last) as usize;
    // Back from the feature to power, 10^(f·scale + offset) = e^(f·a + b): the log would let
    // quiet rows dominate. (f32 exp: several times cheaper than f64 powf, ample for an argmax.)
    let a = (cfg.log_scale * std::f64::consts::LN_10) as f32;
    let b = (cfg.log_offset * std::f64::consts::LN_10) as f32;
    let mut energy = vec![0f64; cfg.columns];
    for row in features
        .chunks_exact(cfg.columns)
        .skip(first_row)
        .take(last_row + 1 - first_row)
    {
        for (e, &f) in energy.iter_mut().zip(row) {
            *e += (f * a + b).exp() as f64;
        }
    }
    energy
        .iter()
        .enumerate()
        .fold((0, f64::MIN), |b, (i, &e)| if e > b.1 { (i, e) } else { b })
}

/// A window with where a defect in it most likely is: by the impact band and by the low band.
pub struct Located {
    /// The window.
    pub window: LocatedWindow,
    /// Where the most power at or above [`LOCATE_IMPACT_MIN_HZ`] is.
    pub impact: Spot,
    /// That power.
    pub impact_power: f64,
    /// Where the most power in [`LOCATE_LOW_HZ`] is.
    pub low: Spot,
    /// When the feature stage closed the window; None when the end of the stream closed it.
    pub closed_at: Option<Instant>,
}

/// Locates the defect a window may hold, by either band.
pub fn locate(
    ex: &FeatureExtractor,
    w: LocatedWindow,
    cfg: &FeatureConfig,
    closed_at: Option<Instant>,
) -> Located {
    let spot = |band_hz: (f64, f64)| {
        if !w.window.flags.usable() {
            let at = Spot {
                chainage_m: 0.5 * (w.window.start_m + w.window.end_m),
                lat: w.lat,
                lon: w.lon,
            };
            return (at, 0.0);
        }
        let (col, power) = peak_column(&w.window.features, cfg, band_hz);
        let span = w.window.end_m - w.window.start_m;
        let chainage_m = w.window.start_m + (col as f64 + 0.5) * span / cfg.columns as f64;
        let (lat, lon) = ex.latlon_of(chainage_m);
        let at = Spot {
            chainage_m,
            lat,
            lon,
        };
        (at, power)
    };
    let (impact, impact_power) = spot((LOCATE_IMPACT_MIN_HZ, f64::INFINITY));
    Located {
        impact,
        impact_power,
        low: spot(LOCATE_LOW_HZ).0,
        window: w,
        closed_at,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_column_finds_the_loud_column() {
        let cfg = FeatureConfig::default();
        let mut f = vec![-1.0f32; cfg.scales * cfg.columns];
        for row in 100..cfg.scales {
            f[row * cfg.columns + 77] = 1.5;
        }
        // Loud low rows elsewhere do not move it.
        for row in 0..20 {
            f[row * cfg.columns + 10] = 3.0;
        }
        assert_eq!(
            peak_column(&f, &cfg, (LOCATE_IMPACT_MIN_HZ, f64::INFINITY)).0,
            77
        );
        // A weld or fastener defect is where its band is loudest, whatever the high rows say.
        let row_hz = |r: usize| {
            cfg.f_min_hz * (cfg.f_max_hz / cfg.f_min_hz).powf(r as f64 / (cfg.scales - 1) as f64)
        };
        for row in (0..cfg.scales).filter(|&r| (35.0..55.0).contains(&row_hz(r))) {
            f[row * cfg.columns + 200] = 4.0;
        }
        assert_eq!(peak_column(&f, &cfg, LOCATE_LOW_HZ).0, 200);
        assert_eq!(
            peak_column(&f, &cfg, (LOCATE_IMPACT_MIN_HZ, f64::INFINITY)).0,
            77
        );
    }
}
