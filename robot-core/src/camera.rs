//! The camera: OpenCV's pinhole model with plumb-bob distortion (k1, k2, p1, p2, k3), the
//! intrinsics a camera file holds, and the camera's mount on the robot. Frames follow OpenCV:
//! the camera's x right, y down, z forward; the robot's x forward, y left, z up.

use mbot_firmware::bounds::{check, OutOfRange};
use nalgebra::{
    Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, Unit, Vector2, Vector3,
};
use serde::{Deserialize, Serialize};

/// The largest image side accepted, pixels: what a Pi camera module delivers at most.
pub const MAX_SIDE_PX: u32 = 8192;

/// Undistortion iterations: OpenCV's `undistortPoints` does 5; 20 reach 1e-9 px for the
/// distortion a Pi camera has.
const UNDISTORT_ITERATIONS: usize = 20;

/// What a camera file says: the image size, the focal lengths and principal point (pixels),
/// and optionally the plumb-bob distortion `[k1, k2, p1, p2, k3]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraIntrinsics {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Focal length along x, px.
    pub fx: f64,
    /// Focal length along y, px.
    pub fy: f64,
    /// Principal point, px.
    pub cx: f64,
    /// Principal point, px.
    pub cy: f64,
    /// `[k1, k2, p1, p2, k3]`; none is a distortion-free lens.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<[f64; 5]>,
}

impl Default for CameraIntrinsics {
    /// The simulated camera: a Pi camera module v2 at 640 × 480 (62° across), with the lens
    /// distortion of a typical calibration of one.
    fn default() -> Self {
        CameraIntrinsics {
            width: 640,
            height: 480,
            fx: 505.0,
            fy: 503.0,
            cx: 318.0,
            cy: 242.0,
            distortion: Some([0.16, -0.42, 0.001, -0.002, 0.25]),
        }
    }
}

impl CameraIntrinsics {
    /// Sides 1…8192 px, focal lengths 1…100 000 px, the principal point inside the image and
    /// distortion coefficients within ±100: a file outside them is a typo, not a lens.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        let max_side = f64::from(MAX_SIDE_PX);
        check("width", f64::from(self.width), 1.0, max_side)?;
        check("height", f64::from(self.height), 1.0, max_side)?;
        check("fx", self.fx, 1.0, 1e5)?;
        check("fy", self.fy, 1.0, 1e5)?;
        check("cx", self.cx, 0.0, f64::from(self.width))?;
        check("cy", self.cy, 0.0, f64::from(self.height))?;
        for k in self.distortion.unwrap_or_default() {
            check("distortion", k, -100.0, 100.0)?;
        }
        Ok(())
    }

    /// The camera matrix K.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Plumb-bob distortion of a point on the normalised image plane (z = 1).
    pub fn distort(&self, p: Vector2<f64>) -> Vector2<f64> {
        let Some([k1, k2, p1, p2, k3]) = self.distortion else {
            return p;
        };
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        Vector2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// The inverse of [`distort`](Self::distort), by fixed-point iteration as OpenCV does it.
    pub fn undistort(&self, d: Vector2<f64>) -> Vector2<f64> {
        if self.distortion.is_none() {
            return d;
        }
        let mut p = d;
        for _ in 0..UNDISTORT_ITERATIONS {
            let error = self.distort(p) - d;
            p -= error;
        }
        p
    }

    /// The pixel a point in the camera frame images to; `None` behind the camera.
    pub fn project(&self, p: &Point3<f64>) -> Option<Point2<f64>> {
        // A NaN depth is not in front either.
        if p.z.is_nan() || p.z <= 0.0 {
            return None;
        }
        let d = self.distort(Vector2::new(p.x / p.z, p.y / p.z));
        Some(Point2::new(
            self.fx * d.x + self.cx,
            self.fy * d.y + self.cy,
        ))
    }

    /// The direction in the camera frame that images to `pixel`.
    pub fn ray(&self, pixel: &Point2<f64>) -> Unit<Vector3<f64>> {
        let d = Vector2::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy);
        let p = self.undistort(d);
        Unit::new_normalize(Vector3::new(p.x, p.y, 1.0))
    }

    /// Whether a pixel lies inside the image.
    pub fn contains(&self, pixel: &Point2<f64>) -> bool {
        (0.0..f64::from(self.width)).contains(&pixel.x)
            && (0.0..f64::from(self.height)).contains(&pixel.y)
    }
}

/// Where the camera sits on the robot: its optical centre in the robot frame, and how far it
/// looks down (positive) from the robot's forward direction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraMount {
    /// The optical centre, `[x forward, y left, z up]` from the robot's centre on the floor, m.
    pub position_m: [f64; 3],
    /// Downward tilt of the optical axis, rad.
    pub tilt_rad: f64,
}

impl Default for CameraMount {
    /// The MBot Classic's camera: on the front mast, 10 cm up, looking 20° down.
    fn default() -> Self {
        CameraMount {
            position_m: [0.08, 0.0, 0.10],
            tilt_rad: 20f64.to_radians(),
        }
    }
}

impl CameraMount {
    /// Within 1 m of the robot's centre, up to 1 m high, tilted −90°…90°.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        let [x, y, z] = self.position_m;
        check("position_m", x, -1.0, 1.0)?;
        check("position_m", y, -1.0, 1.0)?;
        check("position_m", z, 0.0, 1.0)?;
        let quarter = std::f64::consts::FRAC_PI_2;
        check("tilt_rad", self.tilt_rad, -quarter, quarter)
    }

    /// The camera frame in the robot frame: maps a point seen by the camera to the robot.
    pub fn camera_to_robot(&self) -> Isometry3<f64> {
        // Untilted, the optical axis (z) is the robot's x, the image's x its −y, and the
        // image's y its −z.
        let axes = Rotation3::from_matrix_unchecked(Matrix3::new(
            0.0, 0.0, 1.0, //
            -1.0, 0.0, 0.0, //
            0.0, -1.0, 0.0,
        ));
        // Looking down is a turn about the robot's y (left) axis.
        let tilt = Rotation3::from_axis_angle(&Vector3::y_axis(), self.tilt_rad);
        let [x, y, z] = self.position_m;
        Isometry3::from_parts(Translation3::new(x, y, z), (tilt * axes).into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A Pi camera module v2 at 640 × 480, with the distortion of a typical calibration: the
    /// simulated camera's.
    fn pi_camera() -> CameraIntrinsics {
        CameraIntrinsics::default()
    }

    #[test]
    fn without_distortion_a_point_projects_through_the_pinhole() {
        let camera = CameraIntrinsics {
            distortion: None,
            ..pi_camera()
        };
        let pixel = camera
            .project(&Point3::new(0.1, -0.05, 1.0))
            .expect("in front");
        assert!((pixel.x - (318.0 + 50.5)).abs() < 1e-12);
        assert!((pixel.y - (242.0 - 25.15)).abs() < 1e-12);
        assert_eq!(camera.project(&Point3::new(0.0, 0.0, -1.0)), None);
    }

    #[test]
    fn distortion_follows_the_plumb_bob_formula() {
        let camera = pi_camera();
        let [k1, k2, p1, p2, k3] = camera.distortion.expect("distorted");
        let (x, y) = (0.3, -0.2);
        let r2: f64 = x * x + y * y;
        let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
        let expected = Vector2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        );
        assert!((camera.distort(Vector2::new(x, y)) - expected).norm() < 1e-15);
    }

    #[test]
    fn a_pixels_ray_projects_back_to_the_pixel_across_the_image() {
        let camera = pi_camera();
        for (u, v) in [(0.5, 0.5), (320.0, 240.0), (639.0, 10.0), (20.0, 470.0)] {
            let pixel = Point2::new(u, v);
            let ray = camera.ray(&pixel);
            let back = camera
                .project(&Point3::from(ray.into_inner() * 2.0))
                .expect("in front");
            assert!((back - pixel).norm() < 1e-6, "{pixel} → {back}");
        }
    }

    #[test]
    fn a_camera_file_out_of_range_is_refused_naming_the_field() {
        let bad = CameraIntrinsics {
            fx: 0.0,
            ..pi_camera()
        };
        let e = bad.validate().expect_err("fx = 0");
        assert!(e.to_string().starts_with("fx = 0"), "{e}");
        let huge = CameraIntrinsics {
            width: 50_000,
            ..pi_camera()
        };
        assert!(huge.validate().is_err());
        assert_eq!(pi_camera().validate(), Ok(()));
    }

    #[test]
    fn the_mounts_optical_axis_looks_forward_and_down_by_the_tilt() {
        let mount = CameraMount::default();
        let to_robot = mount.camera_to_robot();
        let centre = to_robot * Point3::origin();
        assert!((centre.coords - Vector3::from(mount.position_m)).norm() < 1e-12);
        let axis = to_robot * Vector3::z();
        let down = (-axis.z).atan2(axis.x);
        assert!(axis.y.abs() < 1e-12 && (down - mount.tilt_rad).abs() < 1e-12);
        // The image's x points to the robot's right.
        assert!((to_robot * Vector3::x() - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn a_floor_point_steeper_than_the_tilt_images_below_the_principal_point() {
        // 0.3 m ahead, the floor is 24° below the camera, 4° more than its tilt.
        let (camera, mount) = (pi_camera(), CameraMount::default());
        let to_camera = mount.camera_to_robot().inverse();
        let pixel = camera
            .project(&(to_camera * Point3::new(0.3, 0.0, 0.0)))
            .expect("in front");
        assert!(camera.contains(&pixel));
        assert!((pixel.x - camera.cx).abs() < 1.0, "{pixel}");
        assert!(pixel.y > camera.cy, "{pixel}");
    }
}
