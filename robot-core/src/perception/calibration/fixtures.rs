//! The board, the camera and the board's poses that the calibration's tests share.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::AprilGrid;
use crate::camera::CameraIntrinsics;

/// A 6 × 6 board of 4 cm tags, 12 mm apart.
pub(super) fn board() -> AprilGrid {
    "aprilgrid:6x6:0.04:0.012".parse().expect("valid board")
}

/// A Pi camera module v1 at 640 × 480 with a typical calibration's distortion.
pub(super) fn pi_camera() -> CameraIntrinsics {
    CameraIntrinsics {
        width: 640,
        height: 480,
        fx: 612.0,
        fy: 609.5,
        cx: 322.4,
        cy: 237.1,
        distortion: Some([0.18, -0.4, 0.001, 0.0012, 0.0]),
    }
}

/// The board turned by `tilt_deg` about the camera's x and y axes and `roll_deg` about its
/// axis, its centre `distance_m` ahead and `offset_m` off the axis.
pub(super) fn pose(
    tilt_deg: [f64; 2],
    roll_deg: f64,
    distance_m: f64,
    offset_m: [f64; 2],
) -> Isometry3<f64> {
    let (min, max) = board().extent_m();
    let centre = Vector3::new((min.x + max.x) / 2.0, (min.y + max.y) / 2.0, 0.0);
    let rotation = UnitQuaternion::from_euler_angles(
        tilt_deg[0].to_radians(),
        tilt_deg[1].to_radians(),
        roll_deg.to_radians(),
    );
    let at = Vector3::new(offset_m[0], offset_m[1], distance_m);
    Isometry3::from_parts(Translation3::from(at - rotation * centre), rotation)
}
