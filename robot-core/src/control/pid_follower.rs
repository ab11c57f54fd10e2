//! A waypoint follower: drive straight at the next waypoint with a PID on the distance left to
//! the next stop (forward speed) and a PID on the heading error to the waypoint (turn rate).
//!
//! The path is first reduced to its vertices (Ramer–Douglas–Peucker), so a dense planner path
//! is not chased 5 cm at a time. Waypoints where the path turns gently are passed at speed
//! (within `waypoint_tolerance_m`, or once the robot has crossed the line square to the path
//! there); sharp corners and the goal are stops, approached like the goal.

use super::path::Track;
use super::{
    clamp_abs, control_step_s, heading_scaled, stop_speed_cap_mps, turn_in_place, turn_rate_capped,
    ApproachConfig, BodyCommand, FollowStatus, Following, MotionLimits, PathError, Phase,
};
use crate::geometry::{wrap_angle, Pose2};
use mbot_firmware::bounds::{check, OutOfRange};
use serde::{Deserialize, Serialize};

/// Gains of one PID loop; units follow the loop's error and output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PidGains {
    /// Output per unit of error.
    pub kp: f64,
    /// Output per unit of error·second.
    pub ki: f64,
    /// Output per unit of error per second.
    pub kd: f64,
    /// The integral (error·seconds) is held within ± this: anti-windup.
    pub integral_limit: f64,
    /// Time constant of the low-pass filter on the derivative, seconds; 0 for none.
    pub derivative_filter_s: f64,
}

impl Default for PidGains {
    fn default() -> Self {
        Self {
            kp: 1.0,
            ki: 0.0,
            kd: 0.0,
            integral_limit: 0.0,
            derivative_filter_s: 0.0,
        }
    }
}

/// Parameters of [`PidFollower`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PidFollowerConfig {
    /// Distance left to the next stop (metres) → forward speed (m/s). No integral by default:
    /// the distance is never negative, so its integral only winds up and overshoots; give it a
    /// small one, with a tight limit, for a robot that stalls short of the goal.
    pub distance_pid: PidGains,
    /// Heading error to the waypoint (radians) → turn rate (rad/s).
    pub heading_pid: PidGains,
    /// A waypoint that is not a stop is passed within this distance, metres.
    pub waypoint_tolerance_m: f64,
    /// Points closer than this to the chord between their neighbours are dropped, metres;
    /// 0 keeps every point.
    pub simplify_tolerance_m: f64,
    /// Bounds on the command.
    pub limits: MotionLimits,
    /// Stops, the goal and turning in place.
    pub approach: ApproachConfig,
}

impl Default for PidFollowerConfig {
    fn default() -> Self {
        Self {
            distance_pid: PidGains {
                kp: 2.0,
                ..PidGains::default()
            },
            heading_pid: PidGains {
                kp: 4.0,
                ki: 0.0,
                kd: 0.1,
                integral_limit: 0.2,
                derivative_filter_s: 0.05,
            },
            waypoint_tolerance_m: 0.05,
            simplify_tolerance_m: 0.01,
            limits: MotionLimits::default(),
            approach: ApproachConfig::default(),
        }
    }
}

/// A waypoint follower. Built idle; [`PidFollower::set_path`] starts it.
#[derive(Debug, Clone)]
pub struct PidFollower {
    config: PidFollowerConfig,
    following: Following,
    /// Index of the waypoint driven at.
    target: usize,
    distance_pid: Pid,
    heading_pid: Pid,
}

impl PidFollower {
    /// An idle follower.
    pub fn new(config: PidFollowerConfig) -> Self {
        Self {
            distance_pid: Pid::new(config.distance_pid.clone(), false),
            heading_pid: Pid::new(config.heading_pid.clone(), true),
            config,
            following: Following::idle(),
            target: 0,
        }
    }

    /// Its parameters.
    pub fn config(&self) -> &PidFollowerConfig {
        &self.config
    }

    /// Follows `path` from its first pose; the last pose's heading is the goal's. An empty path
    /// idles. A path with a non-finite pose is refused and the follower idles.
    pub fn set_path(&mut self, path: &[Pose2]) -> Result<(), PathError> {
        self.clear();
        let track = Track::new(
            path,
            self.config.approach.corner_angle_rad,
            self.config.simplify_tolerance_m,
        )?;
        self.following.start(track);
        Ok(())
    }

    /// Drops the path: idle, zero command.
    pub fn clear(&mut self) {
        self.following.clear();
        self.target = 0;
        self.distance_pid.reset();
        self.heading_pid.reset();
    }

    /// Where the follower is on its path.
    pub fn status(&self) -> FollowStatus {
        self.following.phase.status()
    }

    /// The command for the robot at `pose` (map frame), `dt_s` after the previous update.
    pub fn update(&mut self, pose: Pose2, dt_s: f64) -> (BodyCommand, FollowStatus) {
        let phase = self.following.acting(pose, dt_s);
        let dt_s = control_step_s(dt_s);
        let raw = match phase {
            Some(Phase::Tracking) => self.track_path(pose, dt_s),
            Some(_) => self.align(pose, dt_s),
            None => None,
        };
        self.following.command(raw, dt_s, &self.config.limits)
    }

    /// Drives at the current waypoint; at the goal, hands over to [`Self::align`].
    fn track_path(&mut self, pose: Pose2, dt_s: f64) -> Option<BodyCommand> {
        let track = self.following.track.as_ref()?;
        let approach = &self.config.approach;
        let position = pose.position();
        let stops = track.stops();
        let last = track.last_index();
        while self.target < last {
            let waypoint = track.point(self.target);
            let distance_m = position.distance_to(waypoint);
            let is_stop = self.target == stops[self.following.next_stop];
            let arrived = if is_stop {
                distance_m <= approach.corner_tolerance_m
            } else {
                distance_m <= self.config.waypoint_tolerance_m
                    || track.passed(self.target, position)
            };
            if !arrived {
                break;
            }
            if is_stop {
                self.following.next_stop += 1;
                self.distance_pid.reset();
            }
            // The heading error jumps to the next waypoint's bearing.
            self.heading_pid.reset();
            self.target += 1;
        }

        let waypoint = track.point(self.target);
        let distance_m = position.distance_to(waypoint);
        if self.target == last && distance_m <= approach.goal_tolerance_m {
            self.following.phase = Phase::at_goal(approach);
            self.heading_pid.reset();
            return self.align(pose, dt_s);
        }
        let stop = stops[self.following.next_stop];
        let remaining_m = distance_m + (track.arc_m(stop) - track.arc_m(self.target));
        let heading_error =
            wrap_angle((waypoint.y - position.y).atan2(waypoint.x - position.x) - pose.theta);
        self.following.turning_in_place =
            turn_in_place(self.following.turning_in_place, heading_error, approach);
        let limits = &self.config.limits;
        let vx_mps = if self.following.turning_in_place {
            // Restart the loop cleanly when driving resumes.
            self.distance_pid.reset();
            0.0
        } else {
            let speed = self
                .distance_pid
                .update(remaining_m, dt_s)
                .min(stop_speed_cap_mps(remaining_m, limits));
            heading_scaled(speed, heading_error)
        };
        let wz_radps = turn_rate_capped(
            self.heading_pid.update(heading_error, dt_s),
            heading_error,
            limits,
        );
        Some(BodyCommand { vx_mps, wz_radps })
    }

    /// Turns in place to the goal's heading; `None` (and latched) once there.
    fn align(&mut self, pose: Pose2, dt_s: f64) -> Option<BodyCommand> {
        let error = self
            .following
            .align_error(pose, self.config.approach.heading_tolerance_rad)?;
        let wz_radps = turn_rate_capped(
            self.heading_pid.update(error, dt_s),
            error,
            &self.config.limits,
        );
        Some(BodyCommand {
            vx_mps: 0.0,
            wz_radps,
        })
    }
}

/// A PID loop on an error whose set point is zero. The derivative is of the error, low-pass
/// filtered; with a fixed set point that is the derivative on measurement, and the followers
/// reset the loop whenever they switch target, so a jump of the set point never kicks it.
#[derive(Debug, Clone)]
struct Pid {
    gains: PidGains,
    /// Errors are angles: differences are wrapped, so crossing ±π is no jump.
    angular: bool,
    integral: f64,
    previous_error: Option<f64>,
    derivative: f64,
}

impl Pid {
    fn new(gains: PidGains, angular: bool) -> Self {
        Self {
            gains,
            angular,
            integral: 0.0,
            previous_error: None,
            derivative: 0.0,
        }
    }

    fn reset(&mut self) {
        self.integral = 0.0;
        self.previous_error = None;
        self.derivative = 0.0;
    }

    /// The output for `error`, `dt_s` (> 0) after the previous one.
    fn update(&mut self, error: f64, dt_s: f64) -> f64 {
        self.integral = clamp_abs(self.integral + error * dt_s, self.gains.integral_limit);
        if let Some(previous) = self.previous_error {
            let change = if self.angular {
                wrap_angle(error - previous)
            } else {
                error - previous
            };
            let raw = change / dt_s;
            let alpha = dt_s / (self.gains.derivative_filter_s.max(0.0) + dt_s);
            self.derivative += alpha * (raw - self.derivative);
        }
        self.previous_error = Some(error);
        self.gains.kp * error + self.gains.ki * self.integral + self.gains.kd * self.derivative
    }
}

impl PidGains {
    /// Gains 0…100, an integral limit 0…100 and a derivative filter 0…10 s: beyond them the
    /// output only saturates or oscillates.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("kp", self.kp, 0.0, 100.0)?;
        check("ki", self.ki, 0.0, 100.0)?;
        check("kd", self.kd, 0.0, 100.0)?;
        check("integral_limit", self.integral_limit, 0.0, 100.0)?;
        check("derivative_filter_s", self.derivative_filter_s, 0.0, 10.0)
    }
}

impl PidFollowerConfig {
    /// Both PIDs, a waypoint tolerance 1 mm…1 m, a simplification tolerance 0…1 m, and the
    /// limits and approach in their ranges.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        self.distance_pid
            .validate()
            .map_err(|e| e.within("distance_pid"))?;
        self.heading_pid
            .validate()
            .map_err(|e| e.within("heading_pid"))?;
        check(
            "waypoint_tolerance_m",
            self.waypoint_tolerance_m,
            0.001,
            1.0,
        )?;
        check("simplify_tolerance_m", self.simplify_tolerance_m, 0.0, 1.0)?;
        self.limits.validate().map_err(|e| e.within("limits"))?;
        self.approach.validate().map_err(|e| e.within("approach"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gains(kp: f64, ki: f64, kd: f64) -> PidGains {
        PidGains {
            kp,
            ki,
            kd,
            integral_limit: 1.0,
            derivative_filter_s: 0.0,
        }
    }

    #[test]
    fn pid_integral_is_clamped_against_windup() {
        let mut pid = Pid::new(gains(0.0, 1.0, 0.0), false);
        for _ in 0..1000 {
            pid.update(1.0, 0.1);
        }
        assert_eq!(pid.update(1.0, 0.1), 1.0);
    }

    #[test]
    fn pid_derivative_starts_at_zero_after_reset() {
        let mut pid = Pid::new(gains(0.0, 0.0, 1.0), false);
        assert_eq!(pid.update(5.0, 0.1), 0.0);
        assert!((pid.update(4.0, 0.1) + 10.0).abs() < 1e-9);
        pid.reset();
        assert_eq!(pid.update(-3.0, 0.1), 0.0);
    }

    #[test]
    fn angular_pid_derivative_does_not_jump_across_pi() {
        let mut pid = Pid::new(gains(0.0, 0.0, 1.0), true);
        pid.update(3.1, 0.1);
        let d = pid.update(-3.1, 0.1);
        assert!(
            (d - (2.0 * std::f64::consts::PI - 6.2) / 0.1).abs() < 1e-9,
            "{d}"
        );
    }

    #[test]
    fn dense_path_is_reduced_to_its_corners() {
        let mut xy: Vec<Pose2> = (0..=20)
            .map(|i| Pose2::new(f64::from(i) * 0.05, 0.0, 0.0))
            .collect();
        xy.extend((1..=20).map(|i| Pose2::new(1.0, f64::from(i) * 0.05, 0.0)));
        let mut follower = PidFollower::new(PidFollowerConfig::default());
        assert_eq!(follower.set_path(&xy), Ok(()));
        follower.update(Pose2::new(0.0, 0.0, 0.0), 0.02);
        // The start is passed at once; the next target is the corner itself.
        assert_eq!(follower.target, 1);
        assert_eq!(
            follower.following.track.as_ref().map(|t| t.last_index()),
            Some(2)
        );
    }
}
