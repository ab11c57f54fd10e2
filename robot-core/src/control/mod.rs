//! Motion control on the Pi: turns a path (poses in the map frame) and the robot's current pose
//! into body velocity commands (robot frame: `vx` forward, `wz` counter-clockwise) for the
//! MBot's firmware, which closes the wheel-speed loops.
//!
//! Two followers, chosen by [`ControllerKind`] and wrapped by [`MotionController`] so a
//! runtime can switch between them:
//!
//! - [`PurePursuit`] steers at a lookahead point on the path ahead of the robot's projection
//!   (the course report's controller, Table IV gains).
//! - [`PidFollower`] drives waypoint to waypoint with a PID on distance and one on heading.
//!
//! Both share the rules of [`ApproachConfig`] and [`MotionLimits`]: a vertex where the path
//! turns sharply is a stop (the lookahead may not cut it), a large heading error is turned in
//! place first, speed is capped by √(2·a·d) before a stop so the robot does not overshoot, and
//! at the goal the robot aligns to the last pose's heading and then latches
//! [`FollowStatus::Reached`] with a zero command until a new path is set. The robot never drives
//! backwards, and a non-finite pose or time step gives a zero command, never a panic.

pub mod pid_follower;
pub mod pure_pursuit;
pub mod step_response;

mod path;
#[cfg(test)]
mod scenarios;

pub use pid_follower::{PidFollower, PidFollowerConfig, PidGains};
pub use pure_pursuit::{PurePursuit, PurePursuitConfig};
pub use step_response::{analyze_step, StepAnalysisConfig, StepError, StepMetrics};

use crate::geometry::{wrap_angle, Pose2};
use mbot_firmware::bounds::{check, OutOfRange};
use path::Track;
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_4, FRAC_PI_6};
use thiserror::Error;

/// A longer time step is taken as this one by the acceleration limit and the PIDs: after a
/// stall the command ramps up again instead of jumping. Seconds.
const MAX_STEP_S: f64 = 0.1;

/// A body velocity command in the robot frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BodyCommand {
    /// Forward speed, m/s; never negative (the followers do not drive backwards).
    pub vx_mps: f64,
    /// Turn rate, rad/s, counter-clockwise positive.
    pub wz_radps: f64,
}

impl BodyCommand {
    /// Standing still.
    pub const ZERO: BodyCommand = BodyCommand {
        vx_mps: 0.0,
        wz_radps: 0.0,
    };
}

/// Where a follower is on its path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FollowStatus {
    /// No path: never set, cleared, or empty.
    Idle,
    /// Driving the path or aligning at its goal.
    Following,
    /// At the goal (and its heading, when asked); latched until a new path is set.
    Reached,
}

/// The closed set of followers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// [`PurePursuit`].
    #[default]
    PurePursuit,
    /// [`PidFollower`].
    Pid,
}

impl ControllerKind {
    /// The kind's name in config files and the API.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::PurePursuit => "pure-pursuit",
            ControllerKind::Pid => "pid",
        }
    }
}

/// Why a path was refused. Stable codes for the API: [`PathError::code`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum PathError {
    /// A pose of the path has a non-finite coordinate or heading.
    #[error("path pose {index} is not finite")]
    NonFinitePose {
        /// Index of the first such pose.
        index: usize,
    },
}

impl PathError {
    /// A stable machine-readable code.
    pub fn code(&self) -> &'static str {
        match self {
            PathError::NonFinitePose { .. } => "non_finite_pose",
        }
    }
}

/// Bounds on the command, shared by both followers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotionLimits {
    /// Highest forward speed, m/s.
    pub max_speed_mps: f64,
    /// Highest turn rate, rad/s.
    pub max_turn_rate_radps: f64,
    /// Highest rise of the forward speed, m/s². Braking is not limited: a stop or a turn in
    /// place takes effect at once (the firmware's wheel loops bound the real deceleration).
    pub max_accel_mps2: f64,
    /// Highest rise of the turn rate, rad/s²; braking is not limited.
    pub max_angular_accel_radps2: f64,
    /// Deceleration planned before a stop: speed ≤ √(2·a·d) at distance d. Keep it at or
    /// below `max_accel_mps2`. m/s².
    pub stop_decel_mps2: f64,
    /// Angular deceleration planned before a heading is reached: turn rate ≤ √(2·α·|error|).
    /// rad/s².
    pub turn_decel_radps2: f64,
}

impl Default for MotionLimits {
    fn default() -> Self {
        Self {
            max_speed_mps: 0.5,
            max_turn_rate_radps: 2.5,
            max_accel_mps2: 1.0,
            max_angular_accel_radps2: 8.0,
            stop_decel_mps2: 0.5,
            turn_decel_radps2: 4.0,
        }
    }
}

/// How stops — sharp corners and the goal — are approached and accepted, and when the robot
/// turns in place rather than drives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ApproachConfig {
    /// The goal's position is reached within this distance, metres.
    pub goal_tolerance_m: f64,
    /// Turn in place at the goal to the last pose's heading before reporting it reached.
    pub align_final_heading: bool,
    /// The goal's heading is reached within this angle, radians.
    pub heading_tolerance_rad: f64,
    /// A vertex where the path's heading changes by more than this is a stop: the robot drives
    /// into it rather than cutting it. Radians.
    pub corner_angle_rad: f64,
    /// A corner stop is reached within this distance, metres.
    pub corner_tolerance_m: f64,
    /// Turn in place (no forward speed) when the heading error exceeds this, radians.
    pub turn_in_place_enter_rad: f64,
    /// …and keep turning until it is below this (hysteresis, so the robot does not stutter
    /// between driving and turning). Radians.
    pub turn_in_place_exit_rad: f64,
}

impl Default for ApproachConfig {
    fn default() -> Self {
        Self {
            goal_tolerance_m: 0.02,
            align_final_heading: true,
            heading_tolerance_rad: 0.05,
            corner_angle_rad: FRAC_PI_6,
            corner_tolerance_m: 0.03,
            turn_in_place_enter_rad: FRAC_PI_4,
            turn_in_place_exit_rad: 0.1,
        }
    }
}

/// Parameters of [`MotionController`]: the kind to run and the config of each.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotionControllerConfig {
    /// Which follower runs.
    pub kind: ControllerKind,
    /// Parameters of [`PurePursuit`].
    pub pure_pursuit: PurePursuitConfig,
    /// Parameters of [`PidFollower`].
    pub pid: PidFollowerConfig,
}

/// One of the followers, chosen at run time. To switch, build a new one and give it the
/// remaining path: progress along a path is not carried from one follower to the other.
/// Boxed, so the enum is a pointer whatever the followers' sizes.
#[derive(Debug, Clone)]
pub enum MotionController {
    /// A [`PurePursuit`] follower.
    PurePursuit(Box<PurePursuit>),
    /// A [`PidFollower`].
    Pid(Box<PidFollower>),
}

impl MotionController {
    /// The follower `config.kind`, idle.
    pub fn new(config: &MotionControllerConfig) -> Self {
        match config.kind {
            ControllerKind::PurePursuit => MotionController::PurePursuit(Box::new(
                PurePursuit::new(config.pure_pursuit.clone()),
            )),
            ControllerKind::Pid => {
                MotionController::Pid(Box::new(PidFollower::new(config.pid.clone())))
            }
        }
    }

    /// Which follower this is.
    pub fn kind(&self) -> ControllerKind {
        match self {
            MotionController::PurePursuit(_) => ControllerKind::PurePursuit,
            MotionController::Pid(_) => ControllerKind::Pid,
        }
    }

    /// Follows `path` from its start (see [`PurePursuit::set_path`]).
    pub fn set_path(&mut self, path: &[Pose2]) -> Result<(), PathError> {
        match self {
            MotionController::PurePursuit(c) => c.set_path(path),
            MotionController::Pid(c) => c.set_path(path),
        }
    }

    /// Drops the path: idle, zero command.
    pub fn clear(&mut self) {
        match self {
            MotionController::PurePursuit(c) => c.clear(),
            MotionController::Pid(c) => c.clear(),
        }
    }

    /// Where the follower is on its path.
    pub fn status(&self) -> FollowStatus {
        match self {
            MotionController::PurePursuit(c) => c.status(),
            MotionController::Pid(c) => c.status(),
        }
    }

    /// The command for the robot at `pose` (map frame), `dt_s` after the previous update.
    pub fn update(&mut self, pose: Pose2, dt_s: f64) -> (BodyCommand, FollowStatus) {
        match self {
            MotionController::PurePursuit(c) => c.update(pose, dt_s),
            MotionController::Pid(c) => c.update(pose, dt_s),
        }
    }
}

/// The phases both followers go through.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Idle,
    Tracking,
    /// At the goal's position, turning to its heading; position is no longer chased, so a
    /// small drift while turning cannot restart the approach.
    Aligning,
    Reached,
}

impl Phase {
    fn status(self) -> FollowStatus {
        match self {
            Phase::Idle => FollowStatus::Idle,
            Phase::Tracking | Phase::Aligning => FollowStatus::Following,
            Phase::Reached => FollowStatus::Reached,
        }
    }

    /// The phase once the goal's position is reached.
    fn at_goal(approach: &ApproachConfig) -> Phase {
        if approach.align_final_heading {
            Phase::Aligning
        } else {
            Phase::Reached
        }
    }
}

/// What both followers keep of the path they follow.
#[derive(Debug, Clone)]
struct Following {
    track: Option<Track>,
    phase: Phase,
    /// Index into the track's stops of the next one to reach.
    next_stop: usize,
    turning_in_place: bool,
    /// The last command; it outlives paths, so a new path mid-motion does not jerk the robot.
    smoother: Smoother,
}

impl Following {
    fn idle() -> Self {
        Self {
            track: None,
            phase: Phase::Idle,
            next_stop: 0,
            turning_in_place: false,
            smoother: Smoother::default(),
        }
    }

    /// Drops the path: idle, zero command.
    fn clear(&mut self) {
        self.track = None;
        self.phase = Phase::Idle;
        self.next_stop = 0;
        self.turning_in_place = false;
    }

    /// Follows `track` from its start (idle without one).
    fn start(&mut self, track: Option<Track>) {
        self.clear();
        self.track = track;
        if self.track.is_some() {
            self.phase = Phase::Tracking;
        }
    }

    /// The phase to act in for this input: `None` for a pose or time step the followers cannot
    /// act on, as for no path.
    fn acting(&self, pose: Pose2, dt_s: f64) -> Option<Phase> {
        (valid_input(pose, dt_s) && matches!(self.phase, Phase::Tracking | Phase::Aligning))
            .then_some(self.phase)
    }

    /// The command out of the follower's `raw` one, and where it is on its path.
    fn command(
        &mut self,
        raw: Option<BodyCommand>,
        dt_s: f64,
        limits: &MotionLimits,
    ) -> (BodyCommand, FollowStatus) {
        let command = match raw {
            Some(raw) => self.smoother.apply(raw, control_step_s(dt_s), limits),
            None => self.smoother.stop(),
        };
        (command, self.phase.status())
    }

    /// While aligning at the goal, the heading error left to its heading; `None` once within
    /// `tolerance_rad`, and the goal latched reached.
    fn align_error(&mut self, pose: Pose2, tolerance_rad: f64) -> Option<f64> {
        if self.phase != Phase::Aligning {
            return None;
        }
        let error = wrap_angle(self.track.as_ref()?.final_heading_rad() - pose.theta);
        if error.abs() <= tolerance_rad {
            self.phase = Phase::Reached;
            return None;
        }
        Some(error)
    }
}

/// A pose and a time step the followers can act on.
fn valid_input(pose: Pose2, dt_s: f64) -> bool {
    pose.x.is_finite()
        && pose.y.is_finite()
        && pose.theta.is_finite()
        && dt_s.is_finite()
        && dt_s > 0.0
}

/// The time step the PIDs and the acceleration limit use.
fn control_step_s(dt_s: f64) -> f64 {
    dt_s.min(MAX_STEP_S)
}

/// Whether to turn in place, with hysteresis on the heading error.
fn turn_in_place(turning: bool, heading_error_rad: f64, approach: &ApproachConfig) -> bool {
    let threshold = if turning {
        approach.turn_in_place_exit_rad
    } else {
        approach.turn_in_place_enter_rad
    };
    heading_error_rad.abs() > threshold
}

/// The forward speed a stop `remaining_m` ahead allows: √(2·a·d).
fn stop_speed_cap_mps(remaining_m: f64, limits: &MotionLimits) -> f64 {
    (2.0 * limits.stop_decel_mps2 * remaining_m.max(0.0)).sqrt()
}

/// Scales a forward speed by how well the robot faces its target: full ahead, none sideways.
fn heading_scaled(speed_mps: f64, heading_error_rad: f64) -> f64 {
    speed_mps * heading_error_rad.cos().max(0.0)
}

/// Caps a turn rate by √(2·α·|error|) so the heading is reached without overshoot.
fn turn_rate_capped(wz_radps: f64, heading_error_rad: f64, limits: &MotionLimits) -> f64 {
    clamp_abs(
        wz_radps,
        (2.0 * limits.turn_decel_radps2 * heading_error_rad.abs()).sqrt(),
    )
}

/// `x` limited to [−limit, limit]; a limit that is not a finite non-negative number is 0, so
/// a broken config stops the robot instead of lifting the bound (and never panics like
/// `f64::clamp`).
fn clamp_abs(x: f64, limit: f64) -> f64 {
    let limit = if limit.is_finite() && limit > 0.0 {
        limit
    } else {
        0.0
    };
    x.max(-limit).min(limit)
}

/// The last command sent, for the acceleration limit.
#[derive(Debug, Clone, Default)]
struct Smoother {
    last: BodyCommand,
}

impl Smoother {
    /// Stands still and remembers it.
    fn stop(&mut self) -> BodyCommand {
        self.last = BodyCommand::ZERO;
        BodyCommand::ZERO
    }

    /// `raw` bounded by `limits`: no backwards, speed and turn rate capped, rises limited.
    fn apply(&mut self, raw: BodyCommand, dt_s: f64, limits: &MotionLimits) -> BodyCommand {
        if !(raw.vx_mps.is_finite() && raw.wz_radps.is_finite()) {
            return self.stop();
        }
        let vx = clamp_abs(raw.vx_mps.max(0.0), limits.max_speed_mps);
        let wz = clamp_abs(raw.wz_radps, limits.max_turn_rate_radps);
        let command = BodyCommand {
            vx_mps: ramp(self.last.vx_mps, vx, limits.max_accel_mps2 * dt_s),
            wz_radps: ramp(
                self.last.wz_radps,
                wz,
                limits.max_angular_accel_radps2 * dt_s,
            ),
        };
        self.last = command;
        command
    }
}

/// Moves from `last` toward `target`, rising by at most `max_step`; falling (toward zero) at
/// once. A reversal brakes to zero, then rises.
fn ramp(last: f64, target: f64, max_step: f64) -> f64 {
    if target * last < 0.0 {
        return clamp_abs(target, max_step);
    }
    if target.abs() <= last.abs() {
        return target;
    }
    last + clamp_abs(target - last, max_step)
}

impl MotionLimits {
    /// Speed 0.01…1.5 m/s, turn rate 0.01…10 rad/s, accelerations 0.01…20 m/s² and
    /// 0.01…100 rad/s²: what an MBot can do.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("max_speed_mps", self.max_speed_mps, 0.01, 1.5)?;
        check("max_turn_rate_radps", self.max_turn_rate_radps, 0.01, 10.0)?;
        check("max_accel_mps2", self.max_accel_mps2, 0.01, 20.0)?;
        check(
            "max_angular_accel_radps2",
            self.max_angular_accel_radps2,
            0.01,
            100.0,
        )?;
        check("stop_decel_mps2", self.stop_decel_mps2, 0.01, 20.0)?;
        check("turn_decel_radps2", self.turn_decel_radps2, 0.01, 100.0)
    }
}

impl ApproachConfig {
    /// Tolerances 1 mm…1 m and 0.001…π rad, corner settings 0…π rad and 0…1 m, and a turn in
    /// place that ends (`exit`) at or below where it starts (`enter`), both 0…π.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        use std::f64::consts::PI;
        check("goal_tolerance_m", self.goal_tolerance_m, 0.001, 1.0)?;
        check(
            "heading_tolerance_rad",
            self.heading_tolerance_rad,
            0.001,
            PI,
        )?;
        check("corner_angle_rad", self.corner_angle_rad, 0.0, PI)?;
        check("corner_tolerance_m", self.corner_tolerance_m, 0.0, 1.0)?;
        check(
            "turn_in_place_enter_rad",
            self.turn_in_place_enter_rad,
            0.0,
            PI,
        )?;
        check(
            "turn_in_place_exit_rad",
            self.turn_in_place_exit_rad,
            0.0,
            self.turn_in_place_enter_rad,
        )
    }
}

impl MotionControllerConfig {
    /// Both followers' settings, each field against its range.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        self.pure_pursuit
            .validate()
            .map_err(|e| e.within("pure_pursuit"))?;
        self.pid.validate().map_err(|e| e.within("pid"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_limits_rises_but_not_braking() {
        assert_eq!(ramp(0.0, 1.0, 0.1), 0.1);
        assert_eq!(ramp(0.5, 0.0, 0.1), 0.0);
        assert_eq!(ramp(0.5, 0.2, 0.1), 0.2);
        assert_eq!(ramp(-0.5, 1.0, 0.1), 0.1);
        assert_eq!(ramp(-0.5, -0.7, 0.1), -0.6);
    }

    #[test]
    fn smoother_never_reverses_and_caps_speed() {
        let limits = MotionLimits::default();
        let mut s = Smoother::default();
        let raw = BodyCommand {
            vx_mps: -1.0,
            wz_radps: 100.0,
        };
        let c = s.apply(raw, 10.0, &limits);
        assert_eq!(c.vx_mps, 0.0);
        assert_eq!(c.wz_radps, limits.max_turn_rate_radps);
        let nan = BodyCommand {
            vx_mps: f64::NAN,
            wz_radps: 0.0,
        };
        assert_eq!(s.apply(nan, 0.02, &limits), BodyCommand::ZERO);
    }

    #[test]
    fn broken_limits_stop_the_robot() {
        let limits = MotionLimits {
            max_speed_mps: f64::NAN,
            ..MotionLimits::default()
        };
        let raw = BodyCommand {
            vx_mps: 0.3,
            wz_radps: 0.0,
        };
        assert_eq!(Smoother::default().apply(raw, 0.02, &limits).vx_mps, 0.0);
    }

    #[test]
    fn controller_kind_names_are_kebab_case() {
        use serde::de::value::Error;
        use serde::de::IntoDeserializer;
        for kind in [ControllerKind::PurePursuit, ControllerKind::Pid] {
            let parsed = ControllerKind::deserialize(IntoDeserializer::<Error>::into_deserializer(
                kind.name(),
            ));
            assert_eq!(parsed, Ok(kind));
        }
    }

    #[test]
    fn motion_controller_runs_the_configured_kind() {
        for kind in [ControllerKind::PurePursuit, ControllerKind::Pid] {
            let config = MotionControllerConfig {
                kind,
                ..MotionControllerConfig::default()
            };
            let mut c = MotionController::new(&config);
            assert_eq!(c.kind(), kind);
            assert_eq!(c.status(), FollowStatus::Idle);
            let path = [Pose2::new(0.0, 0.0, 0.0), Pose2::new(1.0, 0.0, 0.0)];
            assert_eq!(c.set_path(&path), Ok(()));
            let (command, status) = c.update(Pose2::new(0.0, 0.0, 0.0), 0.02);
            assert_eq!(status, FollowStatus::Following);
            assert!(command.vx_mps > 0.0);
            c.clear();
            assert_eq!(c.status(), FollowStatus::Idle);
        }
    }
}
