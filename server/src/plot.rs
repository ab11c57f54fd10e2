//! Minimal line plots as PNG: a framed panel, grid lines at round values with numeric labels,
//! and coloured polylines. Enough for trajectories and velocity profiles without a plotting
//! dependency.

use anyhow::Result;

/// A polyline and its colour.
pub type Series = (Vec<(f64, f64)>, [u8; 3]);

/// One panel's data.
pub struct Panel {
    /// The lines drawn.
    pub series: Vec<Series>,
    /// Same scale on both axes (trajectories).
    pub equal_axes: bool,
}

const MARGIN: usize = 44;
const GRID: [u8; 3] = [225, 225, 225];
const FRAME: [u8; 3] = [90, 90, 90];

struct Canvas {
    w: usize,
    h: usize,
    rgb: Vec<u8>,
}

impl Canvas {
    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = 3 * (y as usize * self.w + x as usize);
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3]) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).clamp(1, 10_000);
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
            self.put(x.round() as i64, y.round() as i64, c);
            self.put(x.round() as i64 + 1, y.round() as i64, c);
        }
    }

    /// Draws `text` (digits, '.', '-') with a 3×5 font scaled ×2, top-left at (x, y).
    fn text(&mut self, x: i64, y: i64, text: &str) {
        for (i, ch) in text.chars().enumerate() {
            let glyph = glyph(ch);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                            self.put(
                                x + i as i64 * 8 + col * 2 + dx,
                                y + row as i64 * 2 + dy,
                                FRAME,
                            );
                        }
                    }
                }
            }
        }
    }
}

fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        _ => [0; 5],
    }
}

/// A round step giving about five grid lines over `span`.
fn nice_step(span: f64) -> f64 {
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag)
}

fn label(v: f64, step: f64) -> String {
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    // Grid values computed as k·step land a hair off zero; never print "-0.0".
    let v = if v.abs() < step * 1e-6 { 0.0 } else { v };
    format!("{v:.decimals$}")
}

/// Renders panels stacked vertically, each `w`×`h` pixels, as a PNG.
pub fn render(panels: &[Panel], w: usize, h: usize) -> Result<Vec<u8>> {
    let mut canvas = Canvas {
        w,
        h: h * panels.len(),
        rgb: vec![255; 3 * w * h * panels.len()],
    };
    for (p, panel) in panels.iter().enumerate() {
        let points = panel
            .series
            .iter()
            .flat_map(|(s, _)| s.iter())
            .filter(|(x, y)| x.is_finite() && y.is_finite());
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for &(x, y) in points {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        let pad = |a: f64, b: f64| ((b - a) * 0.05).max(1e-3);
        let (px, py) = (pad(x0, x1), pad(y0, y1));
        (x0, x1, y0, y1) = (x0 - px, x1 + px, y0 - py, y1 + py);
        let (pw, ph) = ((w - 2 * MARGIN) as f64, (h - 2 * MARGIN) as f64);
        let (mut sx, mut sy) = (pw / (x1 - x0), ph / (y1 - y0));
        if panel.equal_axes {
            let s = sx.min(sy);
            (sx, sy) = (s, s);
        }
        let top = (p * h) as f64;
        let to_px = |x: f64, y: f64| {
            (
                MARGIN as f64 + (x - x0) * sx,
                top + h as f64 - MARGIN as f64 - (y - y0) * sy,
            )
        };
        let (xe, ye) = (x0 + pw / sx, y0 + ph / sy);
        for (lo, hi, vertical) in [(x0, xe, true), (y0, ye, false)] {
            let step = nice_step(hi - lo);
            let mut v = (lo / step).ceil() * step;
            while v <= hi {
                let (a, b) = if vertical {
                    (to_px(v, y0), to_px(v, ye))
                } else {
                    (to_px(x0, v), to_px(xe, v))
                };
                canvas.line(a, b, GRID);
                let text = label(v, step);
                if vertical {
                    canvas.text(a.0 as i64 - 8, a.1 as i64 + 6, &text);
                } else {
                    canvas.text(4, a.1 as i64 - 5, &text);
                }
                v += step;
            }
        }
        let corners = [to_px(x0, y0), to_px(xe, y0), to_px(xe, ye), to_px(x0, ye)];
        for i in 0..4 {
            canvas.line(corners[i], corners[(i + 1) % 4], FRAME);
        }
        for (series, colour) in &panel.series {
            for pair in series.windows(2) {
                let (a, b) = (pair[0], pair[1]);
                if a.0.is_finite() && a.1.is_finite() && b.0.is_finite() && b.1.is_finite() {
                    canvas.line(to_px(a.0, a.1), to_px(b.0, b.1), *colour);
                }
            }
        }
    }
    let mut out = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut out, w as u32, canvas.h as u32);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(&canvas.rgb)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plot_renders_to_a_png_of_the_asked_size() {
        let panel = Panel {
            series: vec![(vec![(0.0, 0.0), (1.0, 1.0), (2.0, 0.5)], [200, 30, 30])],
            equal_axes: false,
        };
        let png = render(&[panel], 320, 200).expect("renders");
        assert_eq!(&png[1..4], b"PNG");
        // IHDR width and height, big-endian, at bytes 16..24.
        assert_eq!(
            u32::from_be_bytes([png[16], png[17], png[18], png[19]]),
            320
        );
        assert_eq!(
            u32::from_be_bytes([png[20], png[21], png[22], png[23]]),
            200
        );
    }

    #[test]
    fn nice_steps_are_round() {
        assert_eq!(nice_step(1.0), 0.2);
        assert_eq!(nice_step(23.0), 5.0);
        assert_eq!(label(0.4, 0.2), "0.4");
    }
}
