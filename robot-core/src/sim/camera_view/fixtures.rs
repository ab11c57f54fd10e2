//! The camera, the view and the measurement that the camera view's tests share.

use image::RgbImage;

use super::{CameraView, CameraViewConfig};
use crate::camera::{CameraIntrinsics, CameraMount};
use crate::sim::world::WorldFile;

/// A Pi camera module v2 at 640 × 480, with the distortion of a typical calibration: the
/// simulated camera's.
pub(super) fn pi_camera() -> CameraIntrinsics {
    CameraIntrinsics::default()
}

/// The camera with `intrinsics` in `world`, on the default mount with the default settings.
pub(super) fn view(world: &WorldFile, intrinsics: CameraIntrinsics) -> CameraView {
    CameraView::new(
        world,
        intrinsics,
        CameraMount::default(),
        CameraViewConfig::default(),
    )
    .expect("a valid camera")
}

/// Where, from `rows`, the grey level at column `u` first crosses halfway from its value at
/// the first row to its value at the last (sub-pixel, interpolated).
pub(super) fn crossing(image: &RgbImage, u: u32, rows: std::ops::Range<u32>) -> f64 {
    let grey = |v: u32| {
        let p = image.get_pixel(u, v).0;
        (f64::from(p[0]) + f64::from(p[1]) + f64::from(p[2])) / 3.0
    };
    let mean = |vs: std::ops::Range<u32>| vs.clone().map(grey).sum::<f64>() / vs.len() as f64;
    let (above, below) = (
        mean(rows.start..rows.start + 5),
        mean(rows.end - 5..rows.end),
    );
    let half = (above + below) / 2.0;
    let v = (rows.start..rows.end - 1)
        .find(|&v| (grey(v) - half) * (grey(v + 1) - half) <= 0.0)
        .expect("a crossing");
    f64::from(v) + (half - grey(v)) / (grey(v + 1) - grey(v))
}
