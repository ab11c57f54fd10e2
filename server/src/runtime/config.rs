//! The runtime's configuration (`[runtime]` in robot.toml) and the gains the API can change,
//! each checked field by field against its documented range.

use mbot_firmware::bounds::{check, OutOfRange};
use mbot_firmware::control::{ControllerConfig, PidGains};
use mbot_firmware::protocol::{ControlMode, Gains};
use robot_core::control::MotionControllerConfig;
use robot_core::exploration::ExplorerConfig;
use robot_core::robot::RobotGeometry;
use robot_core::slam::{SlamConfig, SlamMode};
use serde::{Deserialize, Serialize};

use super::navigation::NavConfig;

/// How the runtime runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RuntimeConfig {
    /// SLAM's mode at start.
    pub slam_mode: SlamMode,
    /// SLAM's parameters.
    pub slam: SlamConfig,
    /// Side of the square map SLAM builds, centred on the start, m.
    pub map_size_m: f64,
    /// Cell size of that map, m.
    pub map_resolution_m: f64,
    /// Navigation.
    pub navigation: NavConfig,
    /// The control loop's period in robot time, s.
    pub control_period_s: f64,
    /// Teleop stops the robot when no command came for this long (wall time), s.
    pub teleop_timeout_s: f64,
    /// The fastest teleop may drive, m/s.
    pub teleop_max_speed_mps: f64,
    /// The fastest teleop may turn, rad/s.
    pub teleop_max_turn_radps: f64,
    /// Frontier exploration.
    pub exploration: ExplorerConfig,
    /// Frontiers are looked for at most this often while exploring (robot time), s.
    pub frontier_period_s: f64,
}

impl Default for RuntimeConfig {
    fn default() -> Self {
        let mut slam = SlamConfig::default();
        // Online on two cores: enough particles for the maze, few enough for 8 Hz at 10×.
        slam.filter.particles = 300;
        // An RPLidar's 0 is an invalid reading, not "nothing out to 12 m": clearing along it
        // would erase walls.
        slam.mapper.clear_no_return = false;
        slam.mapper.max_range_m = 12.0;
        let mut config = RuntimeConfig {
            slam_mode: SlamMode::Full,
            slam,
            map_size_m: 10.0,
            map_resolution_m: 0.05,
            control_period_s: 0.02,
            teleop_timeout_s: 0.5,
            teleop_max_speed_mps: 0.8,
            teleop_max_turn_radps: 4.0,
            exploration: ExplorerConfig::default(),
            frontier_period_s: 0.5,
            navigation: NavConfig::default(),
        };
        config.set_robot(&RobotGeometry::default());
        config
    }
}

/// The gains of the firmware's wheel speed loop and the path follower, as the API shows them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidSettings {
    /// The firmware's loop.
    pub firmware: FirmwareGains,
    /// The Pi-side path follower.
    pub motion: MotionControllerConfig,
}

/// The firmware loop's tunable part.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FirmwareGains {
    /// `feed-forward`, `pid` or `feed-forward-pid`.
    pub mode: ControlMode,
    /// Angular-velocity PID.
    pub angular: PidGains,
    /// Wheel speed PIDs.
    pub wheel: PidGains,
    /// Acceleration limit speeding up, m/s².
    pub accel_mps2: f32,
    /// Acceleration limit slowing down, m/s².
    pub decel_mps2: f32,
    /// Command watchdog, ms.
    pub cmd_timeout_ms: u32,
}

impl FirmwareGains {
    /// The gains of a firmware configuration.
    pub fn of(c: &ControllerConfig, cmd_timeout_ms: u32) -> Self {
        FirmwareGains {
            mode: c.mode,
            angular: c.angular,
            wheel: c.wheel,
            accel_mps2: c.accel_mps2,
            decel_mps2: c.decel_mps2,
            cmd_timeout_ms,
        }
    }

    /// These gains over the firmware's other defaults, as its loop checks them.
    fn controller(&self) -> ControllerConfig {
        ControllerConfig {
            mode: self.mode,
            angular: self.angular,
            wheel: self.wheel,
            accel_mps2: self.accel_mps2,
            decel_mps2: self.decel_mps2,
            ..ControllerConfig::default()
        }
    }

    pub(super) fn to_message(self) -> Gains {
        self.controller().to_gains(self.cmd_timeout_ms)
    }

    /// The bounds the firmware itself enforces, checked before sending: gains 0…10,
    /// acceleration limits 0.01…100 m/s², a command watchdog of 10…10000 ms.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        self.controller().validate()?;
        check(
            "cmd_timeout_ms",
            f64::from(self.cmd_timeout_ms),
            10.0,
            10_000.0,
        )
    }
}

impl PidSettings {
    /// Every field against its range, named by its path in the API's JSON.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        self.firmware.validate().map_err(|e| e.within("firmware"))?;
        self.motion.validate().map_err(|e| e.within("motion"))
    }
}

impl RuntimeConfig {
    /// Tells the runtime of the robot it drives: navigation plans for it, and exploration
    /// counts as reachable what navigation can reach (the robot's radius and the planner's
    /// margin). Called whenever the configuration is read, so the file's `[robot]` and
    /// `margin_m` reach both.
    pub fn set_robot(&mut self, robot: &RobotGeometry) {
        self.exploration.frontiers.clearance_m = self.navigation.planner.clearance_m(robot);
        self.navigation.robot = robot.clone();
    }

    /// Every field against its range (SLAM's by its own rules), named by its path in the
    /// configuration file's `[runtime]` section.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        check("map_size_m", self.map_size_m, 1.0, 200.0)?;
        check(
            "map_resolution_m",
            self.map_resolution_m,
            robot_core::grid::MIN_RESOLUTION_M,
            robot_core::grid::MAX_RESOLUTION_M,
        )?;
        check("control_period_s", self.control_period_s, 0.005, 0.2)?;
        check("teleop_timeout_s", self.teleop_timeout_s, 0.05, 5.0)?;
        check("teleop_max_speed_mps", self.teleop_max_speed_mps, 0.01, 1.5)?;
        check(
            "teleop_max_turn_radps",
            self.teleop_max_turn_radps,
            0.1,
            10.0,
        )?;
        check("frontier_period_s", self.frontier_period_s, 0.05, 60.0)?;
        self.navigation
            .validate()
            .map_err(|e| e.within("navigation"))?;
        self.exploration
            .validate()
            .map_err(|e| e.within("exploration"))?;
        self.slam.validate()?;
        Ok(())
    }
}

/// A configuration the runtime cannot run with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidSetting {
    /// A value outside its documented range.
    #[error("{0}")]
    OutOfRange(#[from] OutOfRange),
    /// SLAM's own checks, which name the field inside `slam`, itself inside `section` (the
    /// file's `runtime`).
    #[error("{}slam: {error}", .section.map_or(String::new(), |s| format!("{s}.")))]
    Slam {
        /// The section that holds SLAM's.
        section: Option<&'static str>,
        /// What SLAM said.
        error: robot_core::slam::SlamConfigError,
    },
}

impl From<robot_core::slam::SlamConfigError> for InvalidSetting {
    fn from(error: robot_core::slam::SlamConfigError) -> Self {
        InvalidSetting::Slam {
            section: None,
            error,
        }
    }
}

impl InvalidSetting {
    /// The same error for the field inside `section`.
    pub fn within(self, section: &'static str) -> Self {
        match self {
            InvalidSetting::OutOfRange(e) => InvalidSetting::OutOfRange(e.within(section)),
            InvalidSetting::Slam { error, .. } => InvalidSetting::Slam {
                section: Some(section),
                error,
            },
        }
    }
}
