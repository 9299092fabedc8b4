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

/// Whether class `k` (0-based) holds corrugation, whose extent is where its passing
/// frequency stands out ([`corrugation_extent_columns`]): TSS3, and TSS8 with a fastener
/// defect under it.
pub fn corrugated(k: usize) -> bool {
    matches!(k, 2 | 7)
}

/// Where a defect of class `k` (0-based) lies, of a window's two spots: by the low band for
/// the classes [`located_low`] names, else by the impact band.
pub fn class_spot(k: usize, impact: Spot, low: Spot) -> Spot {
    if located_low(k) {
        low
    } else {
        impact
    }
}

/// 1σ of where a defect of class TSS1..TSS10 lies along the rail from its alarm's chainage:
/// the detector's location of it in its windows, which every alarm's `position_sigma_m`
/// includes. Chosen on the development routes (1000–1019) by a rule fixed before they were
/// scored: half the 95th percentile of the distance from the class's alarms to the centres
/// of the point defects they found (`axlewatch score`, its `location` line), to the
/// centimetre. TSS1 raises no alarm; its entry is the largest.
pub const LOCATION_SIGMA_M: [f64; 10] =
    [1.36, 0.06, 0.10, 0.07, 0.08, 0.29, 1.36, 0.09, 0.11, 0.06];

/// [`LOCATION_SIGMA_M`] of class `tss` (1..=10; others get the largest).
pub fn location_sigma_m(tss: u8) -> f64 {
    match tss {
        1..=10 => LOCATION_SIGMA_M[tss as usize - 1],
        _ => LOCATION_SIGMA_M.iter().copied().fold(0.0, f64::max),
    }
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
    peak_of(&band_profile(features, cfg, band_hz))
}

fn peak_of(energy: &[f64]) -> (usize, f64) {
    energy
        .iter()
        .enumerate()
        .fold((0, f64::MIN), |b, (i, &e)| if e > b.1 { (i, e) } else { b })
}

/// Columns each side of a column whose power is averaged for the extent: an eighth of a
/// metre, over the dips between a corrugation's waves.
const EXTENT_SMOOTH_COLUMNS: usize = 2;

/// The columns `[first, last]` around `peak` where a defect's power stands out: the run of
/// columns whose (smoothed) power is above the geometric mean of the peak's and the window's
/// floor (its 20th percentile) — half way between the two in decibels. Not tuned: the
/// half-way point of a level is where an edge is.
pub fn extent_columns(energy: &[f64], peak: usize) -> (usize, usize) {
    let smooth = smoothed(energy);
    let floor = floor_of(&smooth);
    run_above(&smooth, peak, (floor * smooth[peak].max(floor)).sqrt())
}

/// The columns `[first, last]` where a stretch of power such as a corrugation's begins and
/// ends: where the power, coming in from the outer ends of [`extent_columns`]' run around
/// `peak`, first reaches half way between the window's floor and the run's median
/// level. A wavelet smears a step in power symmetrically, so it crosses half its height where
/// the step is whatever the wavelet's length; the half-way point in decibels lies further out
/// the longer the wavelet (by a metre at 30 Hz), and the median level holds over a part of the
/// stretch that is louder than the rest.
pub fn edges_at_half_power(energy: &[f64], peak: usize) -> (usize, usize) {
    let smooth = smoothed(energy);
    let floor = floor_of(&smooth);
    let (a, b) = run_above(&smooth, peak, (floor * smooth[peak].max(floor)).sqrt());
    let mut run = smooth[a..=b].to_vec();
    let mid = run.len() / 2;
    let level = *run.select_nth_unstable_by(mid, f64::total_cmp).1;
    let half = 0.5 * (floor + level);
    let first = (a..=b).find(|&c| smooth[c] >= half).unwrap_or(peak);
    let last = (a..=b).rev().find(|&c| smooth[c] >= half).unwrap_or(peak);
    (first, last)
}

/// The power averaged over ± [`EXTENT_SMOOTH_COLUMNS`].
fn smoothed(energy: &[f64]) -> Vec<f64> {
    let n = energy.len();
    (0..n)
        .map(|i| {
            let (a, b) = (
                i.saturating_sub(EXTENT_SMOOTH_COLUMNS),
                (i + EXTENT_SMOOTH_COLUMNS).min(n - 1),
            );
            energy[a..=b].iter().sum::<f64>() / (b + 1 - a) as f64
        })
        .collect()
}

/// The floor of a row or a window's profile: its quietest fifth, above zero.
fn floor_of(power: &[f64]) -> f64 {
    let mut order = power.to_vec();
    let n = order.len();
    order
        .select_nth_unstable_by(n / 5, f64::total_cmp)
        .1
        .max(f64::MIN_POSITIVE)
}

/// The run of columns around `peak` at or above `threshold`.
fn run_above(smooth: &[f64], peak: usize, threshold: f64) -> (usize, usize) {
    let (mut first, mut last) = (peak, peak);
    while first > 0 && smooth[first - 1] >= threshold {
        first -= 1;
    }
    while last + 1 < smooth.len() && smooth[last + 1] >= threshold {
        last += 1;
    }
    (first, last)
}

/// Lowest frequency searched for a corrugation's passing frequency v / λ: long waves
/// (160–240 mm) at 8 m/s pass at 33–50 Hz, short ones (24–36 mm) at 25 m/s near 1 kHz.
pub const CORRUGATION_MIN_HZ: f64 = 30.0;

/// Rows each side of a corrugation's row that are summed for its extent: a sixth of an
/// octave, the spread of the passing frequency over a window's speed change.
const CORRUGATION_HALF_ROWS: usize = 3;

/// Length over which a corrugation's row must stand out, m: shorter than any graded
/// corrugation (1 m), longer than an impact's ring in any row.
const CORRUGATION_MIN_RUN_M: f64 = 0.5;

/// The columns `[first, last]` where a corrugation lies in a window. Corrugation excites one
/// frequency, its passing frequency, for as long as it lasts — below the impact band at low
/// speed or long waves, where the impact band sees only its harmonics. So each row is taken
/// against its own floor (the car's response and the track's roughness cancel), the row that
/// stands out the longest ([`CORRUGATION_MIN_RUN_M`]) is the passing frequency, and the
/// extent is where that row and its neighbours begin and end ([`edges_at_half_power`]).
pub fn corrugation_extent_columns(features: &[f32], cfg: &FeatureConfig) -> (usize, usize) {
    let n = cfg.columns;
    let run = ((CORRUGATION_MIN_RUN_M / cfg.window_m * n as f64).round() as usize).clamp(1, n);
    let mut contrast: Vec<Vec<f64>> = Vec::new();
    for_band_rows(features, cfg, (CORRUGATION_MIN_HZ, f64::INFINITY), |row| {
        let floor = floor_of(row);
        contrast.push(row.iter().map(|p| p / floor).collect());
    });
    // How long a row stands out: its `run`-th largest contrast.
    let standing = |row: &[f64]| {
        let mut v = row.to_vec();
        *v.select_nth_unstable_by(n - run, f64::total_cmp).1
    };
    let best = (0..contrast.len())
        .map(|r| (r, standing(&contrast[r])))
        .fold((0, f64::MIN), |b, x| if x.1 > b.1 { x } else { b })
        .0;
    let (a, b) = (
        best.saturating_sub(CORRUGATION_HALF_ROWS),
        (best + CORRUGATION_HALF_ROWS).min(contrast.len().saturating_sub(1)),
    );
    let mut profile = vec![0f64; n];
    for row in &contrast[a..=b] {
        for (e, c) in profile.iter_mut().zip(row) {
            *e += c;
        }
    }
    edges_at_half_power(&profile, peak_of(&profile).0)
}

/// Power per column in the rows of `band_hz`.
fn band_profile(features: &[f32], cfg: &FeatureConfig, band_hz: (f64, f64)) -> Vec<f64> {
    let mut energy = vec![0f64; cfg.columns];
    for_band_rows(features, cfg, band_hz, |row| {
        for (e, p) in energy.iter_mut().zip(row) {
            *e += *p;
        }
    });
    energy
}

/// Calls `f` with the power (not the log feature) of every row whose frequency lies in
/// `band_hz`, lowest first.
fn for_band_rows(
    features: &[f32],
    cfg: &FeatureConfig,
    band_hz: (f64, f64),
    mut f: impl FnMut(&mut [f64]),
) {
    let ratio = (cfg.f_max_hz / cfg.f_min_hz).ln();
    let row = |hz: f64| (hz / cfg.f_min_hz).ln() / ratio * (cfg.scales - 1) as f64;
    let last = (cfg.scales - 1) as f64;
    let first_row = row(band_hz.0).ceil().clamp(0.0, last) as usize;
    let last_row = row(band_hz.1).floor().clamp(first_row as f64, last) as usize;
    // Back from the feature to power, 10^(f·scale + offset) = e^(f·a + b): the log would let
    // quiet rows dominate. (f32 exp: several times cheaper than f64 powf, ample here.)
    let a = (cfg.log_scale * std::f64::consts::LN_10) as f32;
    let b = (cfg.log_offset * std::f64::consts::LN_10) as f32;
    let mut power = vec![0f64; cfg.columns];
    for row in features
        .chunks_exact(cfg.columns)
        .skip(first_row)
        .take(last_row + 1 - first_row)
    {
        for (p, &x) in power.iter_mut().zip(row) {
            *p = (x * a + b).exp() as f64;
        }
        f(&mut power);
    }
}

/// Lowest frequency of the rows an impact-located defect's severity is read in: below the
/// 200 Hz that locates impacts, so that corrugation (v / λ: 30–80 mm at 8 m/s is 100–270 Hz)
/// is in its band at any speed.
pub const SEVERITY_IMPACT_MIN_HZ: f64 = 100.0;

/// How far a defect stands above the track around it, dB: over the rows of `band_hz`, the
/// largest ratio of a row's power at `col` (± [`EXTENT_SMOOTH_COLUMNS`]) to that row's own
/// floor in the window (its quietest fifth). Each frequency against its own background: the
/// track's roughness and the car's response, which grow with speed and load, cancel.
pub fn severity_db(features: &[f32], cfg: &FeatureConfig, band_hz: (f64, f64), col: usize) -> f64 {
    let n = cfg.columns;
    let (lo, hi) = (
        col.saturating_sub(EXTENT_SMOOTH_COLUMNS),
        (col + EXTENT_SMOOTH_COLUMNS).min(n - 1),
    );
    let mut best = 1.0f64;
    for_band_rows(features, cfg, band_hz, |row| {
        let at = row[lo..=hi].iter().sum::<f64>() / (hi + 1 - lo) as f64;
        best = best.max(at / floor_of(row));
    });
    10.0 * best.log10()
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
    /// That power.
    pub low_power: f64,
    /// Where the impact band's power stands out around `impact` ([`extent_columns`]),
    /// chainage from and to, m.
    pub impact_extent_m: (f64, f64),
    /// The same in the low band, around `low`.
    pub low_extent_m: (f64, f64),
    /// The column of `impact` in the window (for [`Located::severities_db`]).
    pub impact_col: usize,
    /// The column of `low`.
    pub low_col: usize,
    /// When the feature stage closed the window; None when the end of the stream closed it.
    pub closed_at: Option<Instant>,
}

impl Located {
    /// Where a defect of class `k` (0-based) lies in this window ([`class_spot`]).
    pub fn spot(&self, k: usize) -> Spot {
        class_spot(k, self.impact, self.low)
    }

    /// Where a corrugation lies in this window, chainage from and to, m
    /// ([`corrugation_extent_columns`]). Asked only of the windows the model calls a defect.
    pub fn corrugation_extent_m(&self, cfg: &FeatureConfig) -> (f64, f64) {
        let w = &self.window.window;
        let column_m = |c: usize| w.start_m + c as f64 * (w.end_m - w.start_m) / cfg.columns as f64;
        let (first, last) = corrugation_extent_columns(&w.features, cfg);
        (column_m(first), column_m(last + 1))
    }

    /// The severity at the impact spot (rows from [`SEVERITY_IMPACT_MIN_HZ`] up) and at the
    /// low spot ([`LOCATE_LOW_HZ`]), dB ([`severity_db`]). Asked only of the windows the model
    /// calls a defect: it reads most of the window again.
    pub fn severities_db(&self, cfg: &FeatureConfig) -> (f64, f64) {
        let f = &self.window.window.features;
        (
            severity_db(
                f,
                cfg,
                (SEVERITY_IMPACT_MIN_HZ, f64::INFINITY),
                self.impact_col,
            ),
            severity_db(f, cfg, LOCATE_LOW_HZ, self.low_col),
        )
    }
}

/// Locates the defect a window may hold, by either band.
pub fn locate(
    ex: &FeatureExtractor,
    w: LocatedWindow,
    cfg: &FeatureConfig,
    closed_at: Option<Instant>,
) -> Located {
    let (start_m, span) = (w.window.start_m, w.window.end_m - w.window.start_m);
    let column_m = |c: f64| start_m + c * span / cfg.columns as f64;
    let spot = |band_hz: (f64, f64), edges: fn(&[f64], usize) -> (usize, usize)| {
        if !w.window.flags.usable() {
            let at = Spot {
                chainage_m: 0.5 * (w.window.start_m + w.window.end_m),
                lat: w.lat,
                lon: w.lon,
            };
            return (at, 0.0, (w.window.start_m, w.window.end_m), 0);
        }
        let energy = band_profile(&w.window.features, cfg, band_hz);
        let (col, power) = peak_of(&energy);
        let (first, last) = edges(&energy, col);
        let chainage_m = column_m(col as f64 + 0.5);
        let (lat, lon) = ex.latlon_of(chainage_m);
        let at = Spot {
            chainage_m,
            lat,
            lon,
        };
        let extent = (column_m(first as f64), column_m(last as f64 + 1.0));
        (at, power, extent, col)
    };
    let (impact, impact_power, impact_extent_m, impact_col) =
        spot((LOCATE_IMPACT_MIN_HZ, f64::INFINITY), extent_columns);
    // The low band's wavelets are a metre long at low speed: its stretches end where their
    // power is half way up (fastener runs), not half way in decibels.
    let (low, low_power, low_extent_m, low_col) = spot(LOCATE_LOW_HZ, edges_at_half_power);

    Located {
        impact,
        impact_power,
        low,
        low_power,
        impact_extent_m,
        low_extent_m,
        impact_col,
        low_col,
        window: w,
        closed_at,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn severity_is_a_rows_power_at_the_defect_over_that_rows_own_floor() {
        let cfg = FeatureConfig::default();
        // Features are log10 power scaled: power = 10^(f·log_scale + log_offset).
        let feature = |power: f64| ((power.log10() - cfg.log_offset) / cfg.log_scale) as f32;
        let mut f = vec![feature(1.0); cfg.scales * cfg.columns];
        // A loud row everywhere (the car's response) stands out nowhere; one high row is
        // 1000× its own floor over five columns at 120.
        for c in 0..cfg.columns {
            f[60 * cfg.columns + c] = feature(1e6);
        }
        for c in 118..=122 {
            f[110 * cfg.columns + c] = feature(1000.0);
        }
        let db = severity_db(&f, &cfg, (SEVERITY_IMPACT_MIN_HZ, f64::INFINITY), 120);
        assert!((db - 30.0).abs() < 0.1, "{db}");
        // Elsewhere in the window nothing stands out.
        let db = severity_db(&f, &cfg, (SEVERITY_IMPACT_MIN_HZ, f64::INFINITY), 20);
        assert!(db.abs() < 0.1, "{db}");
    }

    #[test]
    fn the_extent_is_where_the_power_stands_half_way_above_the_floor_in_decibels() {
        // A floor of 1, a 40-column stretch at 100 with dips to 30 (a corrugation's waves),
        // a lone spike at 1000 elsewhere.
        let mut e = vec![1.0; 256];
        for (i, v) in e.iter_mut().enumerate().skip(100).take(40) {
            *v = if i % 3 == 0 { 30.0 } else { 100.0 };
        }
        e[20] = 1000.0;
        assert_eq!(extent_columns(&e, 120), (98, 141));
        // A spike alone is its few smoothed columns.
        let (a, b) = extent_columns(&e, 20);
        assert!(a >= 18 && b <= 22, "{a} {b}");
    }

    #[test]
    fn a_stretch_smeared_by_a_long_wavelet_ends_where_its_power_is_half_way() {
        // Power 1000 over columns 100–159 on a floor of 1, smeared by a Gaussian of 12
        // columns (a 30 Hz row at 15 m/s), with a louder part at 125–134.
        let step: Vec<f64> = (0..256)
            .map(|c| match c {
                125..=134 => 4000.0,
                100..=159 => 1000.0,
                _ => 0.0,
            })
            .collect();
        let e: Vec<f64> = (0..256)
            .map(|c| {
                let (mut sum, mut weight) = (0.0, 0.0);
                for (k, v) in step.iter().enumerate() {
                    let g = (-((c as f64 - k as f64) / 12.0).powi(2) / 2.0).exp();
                    sum += g * v;
                    weight += g;
                }
                1.0 + sum / weight
            })
            .collect();
        let (a, b) = edges_at_half_power(&e, peak_of(&e).0);
        assert!(
            (95..=105).contains(&a) && (154..=164).contains(&b),
            "{a} {b}"
        );
        // Half way in decibels lies far outside.
        let (a, b) = extent_columns(&e, peak_of(&e).0);
        assert!(a < 85 && b > 175, "{a} {b}");
    }

    #[test]
    fn a_corrugation_is_where_its_passing_frequency_stands_out_whatever_the_impact_band_says() {
        let cfg = FeatureConfig::default();
        let feature = |power: f64| ((power.log10() - cfg.log_offset) / cfg.log_scale) as f32;
        let row_of = |hz: f64| {
            ((hz / cfg.f_min_hz).ln() / (cfg.f_max_hz / cfg.f_min_hz).ln()
                * (cfg.scales - 1) as f64)
                .round() as usize
        };
        // A rough floor; the car's response loud everywhere at 60 Hz; long-wave corrugation
        // passing at 40 Hz over columns 100–159 (1.5 m); a squat's impact at column 30 in
        // every row above 200 Hz, far louder than the corrugation.
        let mut f: Vec<f32> = (0..cfg.scales * cfg.columns)
            .map(|i| feature(1.0 + 0.5 * ((i * 7919) % 13) as f64 / 13.0))
            .collect();
        let mut set = |row: usize, cols: std::ops::RangeInclusive<usize>, power: f64| {
            for c in cols {
                f[row * cfg.columns + c] = feature(power);
            }
        };
        set(row_of(60.0), 0..=cfg.columns - 1, 1e6);
        for row in row_of(40.0) - 1..=row_of(40.0) + 1 {
            set(row, 100..=159, 100.0);
        }
        for row in row_of(200.0)..cfg.scales {
            set(row, 29..=31, 1e4);
        }
        let (a, b) = corrugation_extent_columns(&f, &cfg);
        assert!(
            (97..=100).contains(&a) && (159..=162).contains(&b),
            "{a} {b}"
        );
        // The impact band alone would have put it at the squat.
        let energy = band_profile(&f, &cfg, (LOCATE_IMPACT_MIN_HZ, f64::INFINITY));
        let (a, b) = extent_columns(&energy, peak_of(&energy).0);
        assert!(b < 40, "{a} {b}");
    }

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
