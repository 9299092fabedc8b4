//! PNG pictures of feature windows for people: perceptual colour map (viridis), frequency axis
//! in Hz (log), chainage axis in metres, a title line. Text is drawn with the public-domain
//! 8×8 bitmap font of the `font8x8` crate, compiled in: no font files to install.

use crate::window::Window;
use crate::wps::FeatureConfig;
use font8x8::{UnicodeFonts, BASIC_FONTS, GREEK_FONTS, LATIN_FONTS};
use std::path::Path;

/// Viridis, as a degree-6 polynomial fit (within ~5/255 of the published map per channel).
pub(crate) fn viridis(t: f32) -> [u8; 3] {
    const C: [[f32; 3]; 7] = [
        [0.277_727_33, 0.005_407_344_5, 0.334_099_8],
        [0.105_093_04, 1.404_613_5, 1.384_590_2],
        [-0.330_861_83, 0.214_847_56, 0.095_095_16],
        [-4.634_230_5, -5.799_101, -19.332_441],
        [6.228_27, 14.179_933, 56.690_55],
        [4.776_385, -13.745_145, -65.353_03],
        [-5.435_456, 4.645_852_6, 26.312_435],
    ];
    let t = t.clamp(0.0, 1.0);
    let mut out = [0u8; 3];
    for (ch, o) in out.iter_mut().enumerate() {
        let mut v = C[6][ch];
        for k in (0..6).rev() {
            v = C[k][ch] + t * v;
        }
        *o = (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    }
    out
}

/// Pixels a character advances; the font's glyphs are 8×8.
const ADVANCE: usize = 8;
/// Rows of a glyph.
const GLYPH_H: usize = 8;

/// A character's 8×8 glyph, one row per byte (bit 0 = leftmost pixel); blank for one the
/// font lacks.
fn glyph(c: char) -> [u8; 8] {
    BASIC_FONTS
        .get(c)
        .or_else(|| LATIN_FONTS.get(c))
        .or_else(|| GREEK_FONTS.get(c))
        .unwrap_or([0; 8])
}

struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    fn set(&mut self, x: usize, y: usize, c: [u8; 3]) {
        if x < self.w && y < self.h {
            let i = 3 * (y * self.w + x);
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }

    fn text(&mut self, x: usize, y: usize, s: &str) {
        self.text_rgb(x, y, s, [0, 0, 0]);
    }

    fn text_rgb(&mut self, x: usize, y: usize, s: &str, rgb: [u8; 3]) {
        for (i, ch) in s.chars().enumerate() {
            for (r, bits) in glyph(ch).iter().enumerate() {
                for b in 0..8 {
                    if bits & (1 << b) != 0 {
                        self.set(x + ADVANCE * i + b, y + r, rgb);
                    }
                }
            }
        }
    }

    fn write(&self, path: &Path) -> std::io::Result<()> {
        let file = std::fs::File::create(path)?;
        let mut enc =
            png::Encoder::new(std::io::BufWriter::new(file), self.w as u32, self.h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(std::io::Error::other)?;
        wr.write_image_data(&self.px)
            .map_err(std::io::Error::other)?;
        wr.finish().map_err(std::io::Error::other)
    }
}

/// One colour per track service state (Tableau 10), TSS1..TSS10.
const CLASS_RGB: [[u8; 3]; 10] = [
    [0x7f, 0x7f, 0x7f],
    [0xd6, 0x27, 0x28],
    [0x1f, 0x77, 0xb4],
    [0xff, 0x7f, 0x0e],
    [0x8c, 0x56, 0x4b],
    [0x2c, 0xa0, 0x2c],
    [0x94, 0x67, 0xbd],
    [0x17, 0xbe, 0xcf],
    [0xe3, 0x77, 0xc2],
    [0xbc, 0xbd, 0x22],
];

/// A defect on the strip: rail (0 left, 1 right), extent, class 1..=10.
#[derive(Debug, Clone, Copy)]
pub struct StripDefect {
    /// 0 left, 1 right.
    pub rail: usize,
    /// Extent start, m.
    pub start_m: f64,
    /// Extent end, m.
    pub end_m: f64,
    /// 1..=10.
    pub tss: u8,
}

/// An alarm on the strip.
#[derive(Debug, Clone, Copy)]
pub struct StripAlarm {
    /// 0 left, 1 right.
    pub rail: usize,
    /// Located chainage, m.
    pub chainage_m: f64,
    /// 1..=10.
    pub tss: u8,
    /// 0..1.
    pub confidence: f32,
}

/// Draws a run as two strips (left rail above, right rail below): chainage along x, truth
/// defects as grey bands labelled with their class, alarms as bars as tall as their confidence
/// in their class's colour, labelled with the class found.
pub fn write_strip_png(
    path: &Path,
    length_m: f64,
    truth: &[StripDefect],
    alarms: &[StripAlarm],
) -> std::io::Result<()> {
    let (left, right, top, lane_h, gap) = (60usize, 20usize, 20usize, 160usize, 40usize);
    let plot_w = 1600usize;
    let w = left + plot_w + right;
    let h = top + 2 * lane_h + gap + 30;
    let mut c = Canvas {
        w,
        h,
        px: vec![255; 3 * w * h],
    };
    let x_of = |m: f64| left + ((m / length_m).clamp(0.0, 1.0) * (plot_w - 1) as f64) as usize;
    for lane in 0..2 {
        let y0 = top + lane * (lane_h + gap);
        let base = y0 + lane_h - 1;
        for d in truth.iter().filter(|d| d.rail == lane) {
            let (a, b) = (x_of(d.start_m - 2.0), x_of(d.end_m + 2.0));
            for x in a..=b {
                for y in y0 + 12..=base {
                    c.set(x, y, [0xdd, 0xdd, 0xdd]);
                }
            }
            c.text(a.saturating_sub(ADVANCE / 2), y0 + 2, &format!("{}", d.tss));
        }
        for a in alarms.iter().filter(|a| a.rail == lane) {
            let x = x_of(a.chainage_m);
            let top_y = base - ((lane_h - 30) as f32 * a.confidence.clamp(0.0, 1.0)) as usize;
            let rgb = CLASS_RGB[(a.tss.clamp(1, 10) - 1) as usize];
            for y in top_y..=base {
                for dx in 0..3 {
                    c.set(x + dx, y, rgb);
                }
            }
            c.text_rgb(
                x.saturating_sub(ADVANCE / 2 - 1),
                top_y.saturating_sub(GLYPH_H + 2),
                &format!("{}", a.tss),
                rgb,
            );
        }
        for x in left..left + plot_w {
            c.set(x, base, [0, 0, 0]);
        }
        for y in y0 + 12..=base {
            c.set(left - 1, y, [0, 0, 0]);
        }
        // Confidence ticks 0, 0.5, 1.
        for (v, label) in [(0.0, "0"), (0.5, "0.5"), (1.0, "1")] {
            let y = base - ((lane_h - 30) as f64 * v) as usize;
            for dx in 0..4 {
                c.set(left - 1 - dx, y, [0, 0, 0]);
            }
            c.text(
                left - 6 - ADVANCE * label.len(),
                y.saturating_sub(GLYPH_H / 2),
                label,
            );
        }
        c.text(2, y0 + 2, if lane == 0 { "left" } else { "right" });
        let step = if length_m > 2000.0 { 500.0 } else { 100.0 };
        let mut m = 0.0;
        while m <= length_m + 1e-9 {
            let x = x_of(m);
            for dy in 0..4 {
                c.set(x, base + dy, [0, 0, 0]);
            }
            let label = format!("{m:.0}");
            c.text(
                x.saturating_sub(ADVANCE / 2 * label.len()),
                base + 6,
                &label,
            );
            m += step;
        }
    }
    c.text(
        left + plot_w / 2 - 5 * ADVANCE,
        h - GLYPH_H - 3,
        "chainage m",
    );
    c.text(
        left,
        4,
        "truth: grey bands with TSS; alarms: bars of confidence coloured by TSS found",
    );
    c.write(path)
}

/// Draws one window as a PNG file.
pub fn write_window_png(
    path: &Path,
    w: &Window,
    cfg: &FeatureConfig,
    title: &str,
) -> std::io::Result<()> {
    let (cols, rows) = (cfg.columns, cfg.scales);
    let (sx, sy) = (2usize, 2usize);
    let (left, top, bottom) = (44usize, 14usize, 28usize);
    let (iw, ih) = (cols * sx, rows * sy);
    let mut c = Canvas {
        w: left + iw + 8,
        h: top + ih + bottom,
        px: vec![255; 3 * (left + iw + 8) * (top + ih + bottom)],
    };
    // Colour scale: feature −1.5 .. +2.5 (≈ 0.03 .. 3e5 m²/s⁴) onto viridis.
    for r in 0..rows {
        for col in 0..cols {
            let v = w.features[r * cols + col];
            let rgb = viridis((v + 1.5) / 4.0);
            for dy in 0..sy {
                for dx in 0..sx {
                    // Row 0 (lowest frequency) at the bottom.
                    c.set(left + col * sx + dx, top + (rows - 1 - r) * sy + dy, rgb);
                }
            }
        }
    }
    let freqs = cfg.frequencies_hz();
    for f in [20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0] {
        if f < freqs[0] || f > freqs[rows - 1] {
            continue;
        }
        let r = (f / freqs[0]).ln() / (freqs[rows - 1] / freqs[0]).ln() * (rows - 1) as f64;
        let y = top + ((rows - 1) as f64 - r) as usize * sy;
        for dx in 0..4 {
            c.set(left - 1 - dx, y, [0, 0, 0]);
        }
        c.text(2, y.saturating_sub(GLYPH_H / 2), &format!("{f:>4.0}"));
    }
    c.text(2, top + ih + 2, "Hz");
    for k in 0..=4 {
        let x = left + k * (iw - 1) / 4;
        for dy in 0..4 {
            c.set(x, top + ih + dy, [0, 0, 0]);
        }
        let m = w.start_m + k as f64 * (w.end_m - w.start_m) / 4.0;
        let label = format!("{m:.1}");
        c.text(
            x.saturating_sub(ADVANCE / 2 * label.len()),
            top + ih + 6,
            &label,
        );
    }
    c.text(left + iw / 2 - ADVANCE / 2, top + ih + 17, "m");
    c.text(left, 3, title);
    c.write(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn viridis_ends_match_the_published_map() {
        // viridis(0) = #440154, viridis(1) = #fde725.
        let a = viridis(0.0);
        let b = viridis(1.0);
        for (x, y) in a
            .iter()
            .zip([0x44u8, 0x01, 0x54])
            .chain(b.iter().zip([0xfdu8, 0xe7, 0x25]))
        {
            assert!((*x as i32 - y as i32).abs() <= 5, "{a:?} {b:?}");
        }
    }

    #[test]
    fn every_printable_ascii_character_has_a_glyph_of_its_own() {
        // The hand-drawn font this replaced drew "g" as "9" and left most capitals blank.
        assert_ne!(glyph('g'), glyph('9'));
        for c in '!'..='~' {
            assert_ne!(glyph(c), [0; 8], "{c:?} is blank");
        }
        assert_ne!(glyph('σ'), [0; 8]);
    }
}
