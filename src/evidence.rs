//! What raised an alarm, for a person to look at: the window of each axle that saw the
//! defect, as the model saw it (its wavelet power spectrum), reduced to [`ROWS`] × [`COLUMNS`]
//! cells and kept with the alarm in the journal as a small PNG (the report shows them).

use crate::wps::FeatureConfig;

/// Frequency rows of an evidence image (the window's scales, averaged in blocks).
pub const ROWS: usize = 64;
/// Distance columns of an evidence image.
pub const COLUMNS: usize = 128;

/// Palette entries of the spectrum's colour scale; the entries after it are for marks.
const LEVELS: usize = 254;

/// One window that saw a defect, reduced for people.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowEvidence {
    /// Accelerometer channel (axle = channel / 2 + 1).
    pub channel: u8,
    /// The window's chainage, from and to, m.
    pub start_m: f64,
    /// See `start_m`.
    pub end_m: f64,
    /// What the model called it: TSS 1..=10 and its probability.
    pub tss: u8,
    /// See `tss`.
    pub confidence: f32,
    /// Where in the window the defect was located, m.
    pub at_m: f64,
    /// [`ROWS`] × [`COLUMNS`] levels (0..[`LEVELS`]), lowest frequency first.
    levels: Vec<u8>,
}

impl WindowEvidence {
    /// Reduces a window's features (`cfg.scales` × `cfg.columns`, the model's input) by
    /// block means.
    pub fn of(
        features: &[f32],
        cfg: &FeatureConfig,
        channel: u8,
        (start_m, end_m): (f64, f64),
        (tss, confidence): (u8, f32),
        at_m: f64,
    ) -> WindowEvidence {
        let (rs, cs) = ((cfg.scales / ROWS).max(1), (cfg.columns / COLUMNS).max(1));
        let mut levels = Vec::with_capacity(ROWS * COLUMNS);
        for r in 0..ROWS {
            for c in 0..COLUMNS {
                let (mut sum, mut n) = (0f32, 0f32);
                for rr in r * rs..((r + 1) * rs).min(cfg.scales) {
                    let row = &features[rr * cfg.columns..(rr + 1) * cfg.columns];
                    for v in &row[c * cs..((c + 1) * cs).min(cfg.columns)] {
                        sum += v;
                        n += 1.0;
                    }
                }
                levels.push(level(if n > 0.0 { sum / n } else { f32::NAN }));
            }
        }
        WindowEvidence {
            channel,
            start_m,
            end_m,
            tss,
            confidence,
            at_m,
            levels,
        }
    }

    /// The axle, 1..=4.
    pub fn axle(&self) -> u8 {
        self.channel / 2 + 1
    }

    /// The image as PNG: viridis, lowest frequency at the bottom, the located defect
    /// marked by a tick above and below.
    pub fn png(&self) -> Vec<u8> {
        let mut palette = Vec::with_capacity(3 * 256);
        for i in 0..LEVELS {
            palette.extend(crate::image::viridis(i as f32 / (LEVELS - 1) as f32));
        }
        palette.extend([255, 255, 255, 0, 0, 0]);
        let (mark, h) = (LEVELS as u8 + 1, ROWS + 4);
        let mut px = vec![LEVELS as u8; COLUMNS * h];
        for r in 0..ROWS {
            let y = 2 + ROWS - 1 - r;
            px[y * COLUMNS..(y + 1) * COLUMNS]
                .copy_from_slice(&self.levels[r * COLUMNS..(r + 1) * COLUMNS]);
        }
        let span = (self.end_m - self.start_m).max(f64::MIN_POSITIVE);
        let x = ((self.at_m - self.start_m) / span * COLUMNS as f64).floor();
        if (0.0..COLUMNS as f64).contains(&x) {
            for y in [0, 1, h - 2, h - 1] {
                px[y * COLUMNS + x as usize] = mark;
            }
        }
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, COLUMNS as u32, h as u32);
        enc.set_color(png::ColorType::Indexed);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_palette(palette);
        let mut w = enc.write_header().expect("PNG into memory");
        w.write_image_data(&px).expect("PNG into memory");
        w.finish().expect("PNG into memory");
        out
    }
}

/// A feature value onto the colour scale: −1.5 .. +2.5 (≈ 0.03 .. 3e5 m²/s⁴), as
/// [`crate::image::write_window_png`] draws it.
fn level(v: f32) -> u8 {
    if v.is_nan() {
        return 0;
    }
    (((v + 1.5) / 4.0).clamp(0.0, 1.0) * (LEVELS - 1) as f32).round() as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_window_is_reduced_by_block_means_and_drawn_with_its_defect_marked() {
        let cfg = FeatureConfig::default();
        // A loud stripe over the rows of the top eighth of the window's scales, 1 m in.
        let mut f = vec![-1.5f32; cfg.scales * cfg.columns];
        let col = cfg.columns / 2;
        for r in cfg.scales - cfg.scales / 8..cfg.scales {
            f[r * cfg.columns + col] = 2.5;
            f[r * cfg.columns + col + 1] = 2.5;
        }
        let e = WindowEvidence::of(&f, &cfg, 3, (100.0, 106.4), (7, 0.9), 103.2);
        assert_eq!(e.axle(), 2);
        assert_eq!(e.levels.len(), ROWS * COLUMNS);
        // The stripe's two columns are one cell; the top rows' cells are full scale.
        let c = col / (cfg.columns / COLUMNS);
        assert_eq!(e.levels[(ROWS - 1) * COLUMNS + c], (LEVELS - 1) as u8);
        assert_eq!(e.levels[(ROWS - 1) * COLUMNS + c + 1], 0);
        assert_eq!(e.levels[c], 0);
        let png = e.png();
        let dec = png::Decoder::new(std::io::Cursor::new(&png));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (COLUMNS as u32, ROWS as u32 + 4));
        assert!(png.len() < 8192, "{} bytes", png.len());
    }
}
