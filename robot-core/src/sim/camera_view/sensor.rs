//! What the lens and the sensor do to the light: the lens's blur and a turn's smear, as kernels
//! run along the image's rows and columns, and the sensor's noise.

use super::CameraView;

impl CameraView {
    /// `image` (RGB interleaved) blurred along rows by `kernel` into `out`; the image's edge
    /// pixels extend beyond it.
    pub(super) fn blur_rows(&self, image: &[f32], kernel: &[f32], out: &mut [f32]) {
        let line_len = 3 * self.width;
        let r = kernel.len() / 2;
        self.rows(out, 3, |v, row| {
            let line = &image[v * line_len..(v + 1) * line_len];
            let mut padded = Vec::with_capacity(line_len + 6 * r);
            for _ in 0..r {
                padded.extend_from_slice(&line[..3]);
            }
            padded.extend_from_slice(line);
            for _ in 0..r {
                padded.extend_from_slice(&line[line_len - 3..]);
            }
            row.fill(0.0);
            for (k, weight) in kernel.iter().enumerate() {
                for (o, p) in row.iter_mut().zip(&padded[3 * k..]) {
                    *o += weight * p;
                }
            }
        });
    }

    /// `image` (RGB interleaved) blurred along columns by `kernel` into `out`; the image's
    /// edge pixels extend beyond it.
    pub(super) fn blur_columns(&self, image: &[f32], kernel: &[f32], out: &mut [f32]) {
        let line_len = 3 * self.width;
        let r = kernel.len() / 2;
        let last = self.height - 1;
        self.rows(out, 3, |v, row| {
            row.fill(0.0);
            for (k, weight) in kernel.iter().enumerate() {
                let y = (v + k).saturating_sub(r).min(last);
                let line = &image[y * line_len..(y + 1) * line_len];
                for (o, p) in row.iter_mut().zip(line) {
                    *o += weight * p;
                }
            }
        });
    }
}

/// Zero-mean, unit-variance noise from 32 random bits: the sum of four uniform bytes. A
/// sensor's noise needs no tails beyond 3.5 σ, and this costs a fraction of a Gaussian draw.
pub(super) fn unit_noise(bits: u64) -> f32 {
    let sum: u64 = (0..4).map(|k| (bits >> (8 * k)) & 0xff).sum();
    // Each byte has mean 127.5 and variance (256² − 1) / 12.
    (sum as f32 - 510.0) / (4.0 * (65535.0f32 / 12.0)).sqrt()
}

/// A normalised Gaussian kernel out to 3 σ; `[1]` for no blur.
pub(super) fn gaussian_kernel(sigma_px: f64) -> Vec<f32> {
    if sigma_px < 1e-3 {
        return vec![1.0];
    }
    let r = (3.0 * sigma_px).ceil() as i64;
    let weights: Vec<f64> = (-r..=r)
        .map(|k| (-(k * k) as f64 / (2.0 * sigma_px * sigma_px)).exp())
        .collect();
    let total: f64 = weights.iter().sum();
    weights.iter().map(|w| (w / total) as f32).collect()
}

/// A normalised box `length_px` wide, its ends partial pixels; `[1]` for no length.
pub(super) fn box_kernel(length_px: f64) -> Vec<f32> {
    if length_px < 1e-3 {
        return vec![1.0];
    }
    let half = length_px / 2.0;
    let r = (half + 0.5).ceil() as i64;
    (-r..=r)
        .map(|k| {
            let (lo, hi) = (k as f64 - 0.5, k as f64 + 0.5);
            ((hi.min(half) - lo.max(-half)).max(0.0) / length_px) as f32
        })
        .collect()
}

/// The full convolution of two kernels.
pub(super) fn convolve(a: &[f32], b: &[f32]) -> Vec<f32> {
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}
