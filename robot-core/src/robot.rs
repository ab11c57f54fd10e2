//! The robot's geometry: its size, its wheels and where its sensors sit, said once and handed
//! to everything that needs it — the planner, the explorer, the simulator and the tools — so
//! that another robot (or the forks to come) is a change in one place.

use crate::camera::CameraMount;
use mbot_firmware::bounds::{check, OutOfRange};
use mbot_firmware::odometry::Kinematics;
use serde::{Deserialize, Serialize};

/// The most corners a footprint may have.
pub const MAX_FOOTPRINT_CORNERS: usize = 64;

/// The robot's body, wheels and sensor mounts, in the robot frame (x forward, y left, from the
/// centre of rotation on the floor).
#[derive(Debug, Clone, PartialEq)]
pub struct RobotGeometry {
    /// The disc about the centre of rotation that holds the whole robot, m: what the planner
    /// keeps from obstacles, exploration reaches with and the simulator collides with.
    pub radius_m: f64,
    /// The outline, `[x, y]` corners in order, m; empty when the robot is the disc itself.
    /// Every corner lies within `radius_m`, so whatever plans with the disc stays safe.
    pub footprint_m: Vec<[f64; 2]>,
    /// Distance between the wheels' contact points, m.
    pub wheel_base_m: f64,
    /// Radius of the wheels, m.
    pub wheel_radius_m: f64,
    /// Where the lidar sits.
    pub lidar: LidarMount,
    /// Where the camera sits.
    pub camera: CameraMount,
}

impl Default for RobotGeometry {
    /// The MBot Classic: a 0.1 m disc on the firmware's nominal wheels, the lidar on top at the
    /// centre, the camera on the front mast.
    fn default() -> Self {
        let wheels = Kinematics::default();
        RobotGeometry {
            radius_m: 0.1,
            footprint_m: Vec::new(),
            wheel_base_m: 2.0 * f64::from(wheels.base_radius_m),
            wheel_radius_m: f64::from(wheels.wheel_radius_m),
            lidar: LidarMount::default(),
            camera: CameraMount::default(),
        }
    }
}

impl RobotGeometry {
    /// A radius of 0.01…1 m holding every corner of a footprint of 3…64 corners (or none), a
    /// wheel base of 0.02…2 m on wheels of 5 mm…0.5 m (the firmware's own ranges), and both
    /// mounts in theirs.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("radius_m", self.radius_m, 0.01, 1.0)?;
        if !self.footprint_m.is_empty() {
            check(
                "footprint_m",
                self.footprint_m.len() as f64,
                3.0,
                MAX_FOOTPRINT_CORNERS as f64,
            )?;
        }
        for &[x, y] in &self.footprint_m {
            check("footprint_m", x.hypot(y), 0.0, self.radius_m)?;
        }
        check("wheel_base_m", self.wheel_base_m, 0.02, 2.0)?;
        check("wheel_radius_m", self.wheel_radius_m, 0.005, 0.5)?;
        self.lidar.validate().map_err(|e| e.within("lidar"))?;
        self.camera.validate().map_err(|e| e.within("camera"))
    }
}

/// Where the lidar sits on the robot: its centre of rotation and the direction of its zero
/// angle. By default at the centre, facing forward: the MBot Classic's lidar, where SLAM takes
/// scans to be measured from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LidarMount {
    /// `[x forward, y left]` from the robot's centre of rotation, m.
    pub position_m: [f64; 2],
    /// Its zero angle, counter-clockwise from the robot's forward direction, rad.
    pub yaw_rad: f64,
}

impl LidarMount {
    /// Within 1 m of the robot's centre, turned −π…π.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        let [x, y] = self.position_m;
        check("position_m", x, -1.0, 1.0)?;
        check("position_m", y, -1.0, 1.0)?;
        let pi = std::f64::consts::PI;
        check("yaw_rad", self.yaw_rad, -pi, pi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mbot_classic_is_valid_and_its_wheels_are_the_firmwares() {
        let mbot = RobotGeometry::default();
        assert_eq!(mbot.validate(), Ok(()));
        let wheels = Kinematics::default();
        assert_eq!(mbot.wheel_base_m, 2.0 * f64::from(wheels.base_radius_m));
        assert_eq!(mbot.wheel_radius_m, f64::from(wheels.wheel_radius_m));
        assert_eq!(mbot.camera, CameraMount::default());
    }

    #[test]
    fn a_footprint_corner_outside_the_radius_is_refused_naming_the_field() {
        let square = RobotGeometry {
            footprint_m: vec![[0.07, 0.07], [-0.07, 0.07], [-0.07, -0.07], [0.07, -0.07]],
            ..RobotGeometry::default()
        };
        assert_eq!(square.validate(), Ok(()));
        let forks = RobotGeometry {
            footprint_m: vec![[0.15, 0.05], [-0.07, 0.07], [-0.07, -0.07]],
            ..RobotGeometry::default()
        };
        let err = forks
            .validate()
            .expect_err("a corner 0.158 m out")
            .to_string();
        assert!(err.starts_with("footprint_m = 0.158"), "{err}");
        let line = RobotGeometry {
            footprint_m: vec![[0.05, 0.0], [-0.05, 0.0]],
            ..RobotGeometry::default()
        };
        let err = line.validate().expect_err("two corners").to_string();
        assert!(err.starts_with("footprint_m = 2 "), "{err}");
    }

    #[test]
    fn each_part_out_of_range_is_named_by_its_path() {
        type Spoil = fn(&mut RobotGeometry);
        let cases: [(Spoil, &str); 5] = [
            (|g| g.radius_m = 0.0, "radius_m"),
            (|g| g.wheel_base_m = f64::NAN, "wheel_base_m"),
            (|g| g.wheel_radius_m = 2.0, "wheel_radius_m"),
            (|g| g.lidar.yaw_rad = 4.0, "lidar.yaw_rad"),
            (|g| g.camera.tilt_rad = 2.0, "camera.tilt_rad"),
        ];
        for (spoil, field) in cases {
            let mut geometry = RobotGeometry::default();
            spoil(&mut geometry);
            let err = geometry.validate().expect_err(field).to_string();
            assert!(err.starts_with(&format!("{field} = ")), "{field}: {err}");
        }
    }
}
