//! Differential-drive kinematics and odometry: encoder ticks to wheel speeds, wheel speeds to
//! body velocity and back, and dead reckoning with three heading sources.

use crate::bounds::{check, OutOfRange};
use libm::{cosf, fabsf, sinf};

/// The robot's geometry. Defaults are the MBot Classic's.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct Kinematics {
    /// Motor revolutions per wheel revolution.
    pub gear_ratio: f32,
    /// Encoder counts per motor revolution.
    pub encoder_counts_per_rev: f32,
    /// Wheel radius, m.
    pub wheel_radius_m: f32,
    /// Distance from the robot's centre to each wheel, m.
    pub base_radius_m: f32,
    /// Sign that turns each wheel's own rotation into forward motion (left, right). The right
    /// wheel's axis points outward, so its sign is flipped.
    pub wheel_sign: [f32; 2],
}

impl Kinematics {
    /// Gear ratio 1…1000, 1…100000 counts per revolution, wheel radius 5 mm…0.5 m, base
    /// radius 1 cm…1 m, and each wheel sign ±1.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("gear_ratio", f64::from(self.gear_ratio), 1.0, 1000.0)?;
        check(
            "encoder_counts_per_rev",
            f64::from(self.encoder_counts_per_rev),
            1.0,
            100_000.0,
        )?;
        check("wheel_radius_m", f64::from(self.wheel_radius_m), 0.005, 0.5)?;
        check("base_radius_m", f64::from(self.base_radius_m), 0.01, 1.0)?;
        for sign in self.wheel_sign {
            check("wheel_sign", f64::from(fabsf(sign)), 1.0, 1.0)?;
        }
        Ok(())
    }
}

impl Default for Kinematics {
    fn default() -> Self {
        Kinematics {
            gear_ratio: 78.0,
            encoder_counts_per_rev: 48.0,
            wheel_radius_m: 0.04185,
            base_radius_m: 0.07786,
            wheel_sign: [1.0, -1.0],
        }
    }
}

impl Kinematics {
    /// Wheel angle per encoder count, rad.
    pub fn rad_per_tick(&self) -> f32 {
        2.0 * core::f32::consts::PI / (self.gear_ratio * self.encoder_counts_per_rev)
    }

    /// Wheel speeds (rad/s, each in the wheel's own sense) from counts over `dt_s`.
    pub fn wheel_speeds(&self, delta_ticks: [i32; 2], dt_s: f32) -> [f32; 2] {
        if dt_s <= 0.0 {
            return [0.0; 2];
        }
        let k = self.rad_per_tick() / dt_s;
        [delta_ticks[0] as f32 * k, delta_ticks[1] as f32 * k]
    }

    /// Body velocity (vx m/s, wz rad/s) from wheel speeds in the wheels' own senses.
    pub fn body_from_wheels(&self, wheel_radps: [f32; 2]) -> (f32, f32) {
        let left = wheel_radps[0] * self.wheel_sign[0] * self.wheel_radius_m;
        let right = wheel_radps[1] * self.wheel_sign[1] * self.wheel_radius_m;
        (
            (left + right) / 2.0,
            (right - left) / (2.0 * self.base_radius_m),
        )
    }

    /// Wheel speeds (rad/s, each in the wheel's own sense) that give body velocity (vx, wz).
    pub fn wheels_from_body(&self, vx_mps: f32, wz_radps: f32) -> [f32; 2] {
        let left = (vx_mps - wz_radps * self.base_radius_m) / self.wheel_radius_m;
        let right = (vx_mps + wz_radps * self.base_radius_m) / self.wheel_radius_m;
        [left * self.wheel_sign[0], right * self.wheel_sign[1]]
    }
}

/// Which heading the odometry integrates.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "kebab-case"))]
pub enum HeadingSource {
    /// The wheels' rotation difference only.
    Wheels,
    /// Gyrodometry: the gyro's rate when it disagrees with the wheels by at least the threshold
    /// (the wheels slipped), the wheels' otherwise.
    #[default]
    Gyrodometry,
    /// The IMU's own fused yaw.
    Imu,
}

/// Odometry settings.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct OdometryConfig {
    /// Heading source.
    pub heading: HeadingSource,
    /// Gyrodometry switches to the gyro when |ω_gyro − ω_wheels| reaches this, rad/s.
    pub gyro_threshold_radps: f32,
    /// Both rates are averaged over about this long before they are compared, s: one encoder
    /// count over one 220 Hz tick is already 0.1 rad/s of turn rate.
    pub compare_window_s: f32,
}

impl OdometryConfig {
    /// A gyro threshold of at most 10 rad/s and a comparison window of at most 1 s.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check(
            "gyro_threshold_radps",
            f64::from(self.gyro_threshold_radps),
            0.0,
            10.0,
        )?;
        check(
            "compare_window_s",
            f64::from(self.compare_window_s),
            0.0,
            1.0,
        )
    }
}

impl Default for OdometryConfig {
    fn default() -> Self {
        OdometryConfig {
            heading: HeadingSource::Gyrodometry,
            gyro_threshold_radps: 0.125,
            compare_window_s: 0.05,
        }
    }
}

/// One step of odometry input.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OdometryInput {
    /// Encoder counts since the last step (left, right).
    pub delta_ticks: [i32; 2],
    /// The measured time step, s.
    pub dt_s: f32,
    /// The gyro's yaw rate, rad/s, if there is one.
    pub gyro_z_radps: Option<f32>,
    /// The IMU's fused yaw, rad, if there is one.
    pub imu_yaw_rad: Option<f32>,
}

/// Dead-reckoned pose and body velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Odometry {
    config: OdometryConfig,
    /// x, m.
    pub x_m: f32,
    /// y, m.
    pub y_m: f32,
    /// Heading, rad, wrapped to (−π, π].
    pub theta_rad: f32,
    /// Last forward speed, m/s.
    pub vx_mps: f32,
    /// Last turn rate, rad/s (from the chosen heading source).
    pub wz_radps: f32,
    /// IMU yaw when the pose was last set, so the IMU heading is relative to it.
    imu_yaw_offset: Option<f32>,
    /// Low-passed turn rates of the wheels and the gyro, for gyrodometry's comparison.
    wz_wheels_avg: f32,
    wz_gyro_avg: f32,
}

impl Odometry {
    /// Odometry at the origin.
    pub fn new(config: OdometryConfig) -> Self {
        Odometry {
            config,
            x_m: 0.0,
            y_m: 0.0,
            theta_rad: 0.0,
            vx_mps: 0.0,
            wz_radps: 0.0,
            imu_yaw_offset: None,
            wz_wheels_avg: 0.0,
            wz_gyro_avg: 0.0,
        }
    }

    /// The settings in force.
    pub fn config(&self) -> OdometryConfig {
        self.config
    }

    /// Sets the pose (the odometry-reset topic).
    pub fn reset(&mut self, x_m: f32, y_m: f32, theta_rad: f32) {
        self.x_m = x_m;
        self.y_m = y_m;
        self.theta_rad = wrap(theta_rad);
        self.imu_yaw_offset = None;
    }

    /// Integrates one step; non-finite or non-positive time steps are ignored.
    pub fn update(&mut self, kin: &Kinematics, input: OdometryInput) {
        if !(input.dt_s > 0.0 && input.dt_s.is_finite()) {
            return;
        }
        let (vx, wz_wheels) = kin.body_from_wheels(kin.wheel_speeds(input.delta_ticks, input.dt_s));
        let dtheta = match (self.config.heading, input.gyro_z_radps, input.imu_yaw_rad) {
            (HeadingSource::Gyrodometry, Some(gyro), _) if gyro.is_finite() => {
                let tau = self.config.compare_window_s.max(0.0);
                let alpha = input.dt_s / (tau + input.dt_s);
                self.wz_wheels_avg += alpha * (wz_wheels - self.wz_wheels_avg);
                self.wz_gyro_avg += alpha * (gyro - self.wz_gyro_avg);
                if fabsf(self.wz_gyro_avg - self.wz_wheels_avg) >= self.config.gyro_threshold_radps
                {
                    gyro * input.dt_s
                } else {
                    wz_wheels * input.dt_s
                }
            }
            (HeadingSource::Imu, _, Some(yaw)) if yaw.is_finite() => {
                let offset = *self.imu_yaw_offset.get_or_insert(yaw - self.theta_rad);
                wrap(yaw - offset - self.theta_rad)
            }
            _ => wz_wheels * input.dt_s,
        };
        let ds = vx * input.dt_s;
        // Midpoint heading: exact for constant curvature to second order.
        let mid = self.theta_rad + dtheta / 2.0;
        self.x_m += ds * cosf(mid);
        self.y_m += ds * sinf(mid);
        self.theta_rad = wrap(self.theta_rad + dtheta);
        self.vx_mps = vx;
        self.wz_radps = dtheta / input.dt_s;
    }
}

/// Wraps an angle to (−π, π].
pub fn wrap(angle_rad: f32) -> f32 {
    use core::f32::consts::PI;
    if !angle_rad.is_finite() {
        return 0.0;
    }
    let mut a = libm::fmodf(angle_rad + PI, 2.0 * PI);
    if a <= 0.0 {
        a += 2.0 * PI;
    }
    a - PI
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f32::consts::PI;

    fn ticks_for(kin: &Kinematics, wheel_rad: f32) -> i32 {
        libm::roundf(wheel_rad / kin.rad_per_tick()) as i32
    }

    #[test]
    fn driving_one_metre_straight_integrates_to_one_metre() {
        let kin = Kinematics::default();
        let mut odo = Odometry::new(OdometryConfig {
            heading: HeadingSource::Wheels,
            ..Default::default()
        });
        let wheel_rad_per_step = 0.01 / kin.wheel_radius_m;
        let t = ticks_for(&kin, wheel_rad_per_step);
        for _ in 0..100 {
            odo.update(
                &kin,
                OdometryInput {
                    delta_ticks: [t, -t],
                    dt_s: 0.01,
                    ..Default::default()
                },
            );
        }
        assert!((odo.x_m - 1.0).abs() < 0.01, "{odo:?}");
        assert!(odo.y_m.abs() < 1e-4 && odo.theta_rad.abs() < 1e-5);
        assert!((odo.vx_mps - 1.0).abs() < 0.01);
    }

    #[test]
    fn turning_in_place_changes_heading_only() {
        let kin = Kinematics::default();
        let mut odo = Odometry::new(OdometryConfig {
            heading: HeadingSource::Wheels,
            ..Default::default()
        });
        // 180° in 100 steps: each wheel travels base_radius · π.
        let wheel_rad = kin.base_radius_m * PI / kin.wheel_radius_m / 100.0;
        let t = ticks_for(&kin, wheel_rad);
        for _ in 0..100 {
            odo.update(
                &kin,
                OdometryInput {
                    delta_ticks: [-t, -t],
                    dt_s: 0.01,
                    ..Default::default()
                },
            );
        }
        assert!(odo.x_m.abs() < 1e-4 && odo.y_m.abs() < 1e-4);
        assert!((odo.theta_rad.abs() - PI).abs() < 0.02, "{}", odo.theta_rad);
    }

    #[test]
    fn wheels_from_body_inverts_body_from_wheels() {
        let kin = Kinematics::default();
        let w = kin.wheels_from_body(0.3, -1.2);
        let (vx, wz) = kin.body_from_wheels(w);
        assert!((vx - 0.3).abs() < 1e-6 && (wz + 1.2).abs() < 1e-5);
        assert!(w[0] > 0.0 && w[1] < 0.0, "right wheel sign flipped: {w:?}");
    }

    #[test]
    fn gyrodometry_trusts_the_gyro_only_when_the_wheels_disagree() {
        let kin = Kinematics::default();
        let run = |gyro: f32| {
            let mut odo = Odometry::new(OdometryConfig::default());
            for _ in 0..220 {
                odo.update(
                    &kin,
                    OdometryInput {
                        delta_ticks: [10, -10],
                        dt_s: 1.0 / 220.0,
                        gyro_z_radps: Some(gyro),
                        imu_yaw_rad: None,
                    },
                );
            }
            odo.theta_rad
        };
        // Wheels say straight, the gyro 0.1 rad/s: below the threshold, the wheels win.
        assert_eq!(run(0.1), 0.0);
        // The gyro says 0.5 rad/s (a wheel slipped): once the averages part, the gyro wins.
        let theta = run(0.5);
        assert!((0.4..=0.5).contains(&theta), "{theta}");
    }

    #[test]
    fn encoder_quantisation_alone_does_not_switch_gyrodometry_to_the_gyro() {
        let kin = Kinematics::default();
        let mut odo = Odometry::new(OdometryConfig::default());
        // Driving straight: the wheels' counts differ by ±2 from tick to tick (0.2 rad/s of
        // apparent turn each tick, 0 on average); the gyro has a small bias.
        for k in 0..2200 {
            let jitter = if k % 2 == 0 { 1 } else { -1 };
            odo.update(
                &kin,
                OdometryInput {
                    delta_ticks: [12 + jitter, -(12 - jitter)],
                    dt_s: 1.0 / 220.0,
                    gyro_z_radps: Some(0.003),
                    imu_yaw_rad: None,
                },
            );
        }
        assert!(odo.theta_rad.abs() < 1e-3, "{}", odo.theta_rad);
    }

    #[test]
    fn imu_heading_is_relative_to_the_yaw_at_reset() {
        let kin = Kinematics::default();
        let mut odo = Odometry::new(OdometryConfig {
            heading: HeadingSource::Imu,
            ..Default::default()
        });
        let step = |odo: &mut Odometry, yaw| {
            odo.update(
                &kin,
                OdometryInput {
                    delta_ticks: [0, 0],
                    dt_s: 0.01,
                    gyro_z_radps: None,
                    imu_yaw_rad: Some(yaw),
                },
            )
        };
        step(&mut odo, 2.0);
        assert!(odo.theta_rad.abs() < 1e-6);
        step(&mut odo, 2.5);
        assert!((odo.theta_rad - 0.5).abs() < 1e-5);
        step(&mut odo, -3.0); // wrapped past π
        assert!(
            (odo.theta_rad - wrap(-5.0)).abs() < 1e-4,
            "{}",
            odo.theta_rad
        );
    }

    #[test]
    fn bad_time_steps_are_ignored() {
        let kin = Kinematics::default();
        let mut odo = Odometry::new(OdometryConfig::default());
        for dt in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            odo.update(
                &kin,
                OdometryInput {
                    delta_ticks: [100, -100],
                    dt_s: dt,
                    ..Default::default()
                },
            );
        }
        assert_eq!((odo.x_m, odo.y_m, odo.theta_rad), (0.0, 0.0, 0.0));
    }

    #[test]
    fn wrap_keeps_angles_in_the_half_open_interval() {
        assert!((wrap(3.0 * PI) - PI).abs() < 1e-5);
        assert!((wrap(-PI) - PI).abs() < 1e-5);
        assert!((wrap(0.5) - 0.5).abs() < 1e-7);
        assert_eq!(wrap(f32::NAN), 0.0);
    }
}
