//! Pure pursuit: steer at a point a lookahead distance along the path ahead of the robot's
//! projection on it, with the course report's gains (Table IV: K_x = 2, L = 1 m, K_w = 4).
//!
//! Progress along the path only grows, and the projection is searched a lookahead ahead of it,
//! so a path that comes back near itself (a closed square) is followed in order. The lookahead
//! point may not pass a sharp corner until the robot is at it: with L = 1 m a 1 m square would
//! otherwise be driven as a circle, nor past the point where many small turns add up to a sharp
//! one (a path rounding a wall end).

use super::path::Track;
use super::{
    heading_scaled, stop_speed_cap_mps, turn_in_place, turn_rate_capped, ApproachConfig,
    BodyCommand, FollowStatus, Following, MotionLimits, PathError, Phase,
};
use crate::geometry::{wrap_angle, Pose2};
use mbot_firmware::bounds::{check, OutOfRange};
use serde::{Deserialize, Serialize};

/// Parameters of [`PurePursuit`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PurePursuitConfig {
    /// L: how far along the path, from the robot's projection, the steering point is. Metres.
    pub lookahead_m: f64,
    /// K_x: forward speed per metre of distance to the steering point, 1/s.
    pub forward_gain_per_s: f64,
    /// K_w: turn rate per radian of heading error to the steering point (and, at the goal, to
    /// the final heading), 1/s.
    pub turn_gain_per_s: f64,
    /// Bounds on the command.
    pub limits: MotionLimits,
    /// Stops, the goal and turning in place.
    pub approach: ApproachConfig,
}

impl Default for PurePursuitConfig {
    fn default() -> Self {
        Self {
            lookahead_m: 1.0,
            forward_gain_per_s: 2.0,
            turn_gain_per_s: 4.0,
            limits: MotionLimits::default(),
            approach: ApproachConfig::default(),
        }
    }
}

/// A pure pursuit follower. Built idle; [`PurePursuit::set_path`] starts it.
#[derive(Debug, Clone)]
pub struct PurePursuit {
    config: PurePursuitConfig,
    following: Following,
    /// Arc length of the robot's projection on the path, metres; never decreases.
    progress_m: f64,
}

impl PurePursuit {
    /// An idle follower.
    pub fn new(config: PurePursuitConfig) -> Self {
        Self {
            config,
            following: Following::idle(),
            progress_m: 0.0,
        }
    }

    /// Its parameters.
    pub fn config(&self) -> &PurePursuitConfig {
        &self.config
    }

    /// Follows `path` from its first pose; the last pose's heading is the goal's. An empty path
    /// idles. A path with a non-finite pose is refused and the follower idles. The command's
    /// acceleration limit carries over, so a new path mid-motion does not jerk the robot.
    pub fn set_path(&mut self, path: &[Pose2]) -> Result<(), PathError> {
        self.clear();
        let track = Track::new(path, self.config.approach.corner_angle_rad, 0.0)?;
        self.following.start(track);
        Ok(())
    }

    /// Drops the path: idle, zero command.
    pub fn clear(&mut self) {
        self.following.clear();
        self.progress_m = 0.0;
    }

    /// Where the follower is on its path.
    pub fn status(&self) -> FollowStatus {
        self.following.phase.status()
    }

    /// The command for the robot at `pose` (map frame), `dt_s` after the previous update.
    pub fn update(&mut self, pose: Pose2, dt_s: f64) -> (BodyCommand, FollowStatus) {
        let raw = match self.following.acting(pose, dt_s) {
            Some(Phase::Tracking) => self.track_path(pose),
            Some(_) => self.align(pose),
            None => None,
        };
        self.following.command(raw, dt_s, &self.config.limits)
    }

    /// Steers at the lookahead point; at the goal, hands over to [`Self::align`].
    fn track_path(&mut self, pose: Pose2) -> Option<BodyCommand> {
        let track = self.following.track.as_ref()?;
        let approach = &self.config.approach;
        let lookahead_m = self.config.lookahead_m.max(0.0);
        let position = pose.position();
        let stops = track.stops();
        // Corners the robot has arrived at are behind it; the next stop bounds the lookahead.
        while self.following.next_stop + 1 < stops.len() {
            let corner = stops[self.following.next_stop];
            if position.distance_to(track.point(corner)) > approach.corner_tolerance_m {
                break;
            }
            self.progress_m = self.progress_m.max(track.arc_m(corner));
            self.following.next_stop += 1;
        }
        let stop = stops[self.following.next_stop];
        let stop_m = track.arc_m(stop);
        // Round a curve of small turns point by point, not along the chord.
        let reach_m = |progress_m: f64| {
            (progress_m + lookahead_m)
                .min(stop_m)
                .min(track.turn_limit_m(progress_m, approach.corner_angle_rad))
        };
        let window_end_m = reach_m(self.progress_m);
        self.progress_m = track
            .project(position, self.progress_m, window_end_m)
            .max(self.progress_m);

        let goal = track.point(stop);
        let at_goal = stop == track.last_index()
            && stop_m - self.progress_m <= lookahead_m
            && position.distance_to(goal) <= approach.goal_tolerance_m;
        if at_goal {
            self.following.phase = Phase::at_goal(approach);
            return self.align(pose);
        }

        let lookahead_at_m = reach_m(self.progress_m);
        let target = track.point_at(lookahead_at_m);
        let distance_m = position.distance_to(target);
        let remaining_m = (stop_m - lookahead_at_m) + distance_m;
        let heading_error = if distance_m > 1e-9 {
            wrap_angle((target.y - position.y).atan2(target.x - position.x) - pose.theta)
        } else {
            0.0
        };
        self.following.turning_in_place =
            turn_in_place(self.following.turning_in_place, heading_error, approach);
        let limits = &self.config.limits;
        let vx_mps = if self.following.turning_in_place {
            0.0
        } else {
            let speed = (self.config.forward_gain_per_s * distance_m)
                .min(stop_speed_cap_mps(remaining_m, limits));
            heading_scaled(speed, heading_error)
        };
        let wz_radps = turn_rate_capped(
            self.config.turn_gain_per_s * heading_error,
            heading_error,
            limits,
        );
        Some(BodyCommand { vx_mps, wz_radps })
    }

    /// Turns in place to the goal's heading; `None` (and latched) once there.
    fn align(&mut self, pose: Pose2) -> Option<BodyCommand> {
        let error = self
            .following
            .align_error(pose, self.config.approach.heading_tolerance_rad)?;
        let limits = &self.config.limits;
        let wz_radps = turn_rate_capped(self.config.turn_gain_per_s * error, error, limits);
        Some(BodyCommand {
            vx_mps: 0.0,
            wz_radps,
        })
    }
}

impl PurePursuitConfig {
    /// Lookahead 0.01…5 m, forward gain 0.01…20 /s, turn gain 0.01…50 /s, and the limits and
    /// approach in their ranges.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("lookahead_m", self.lookahead_m, 0.01, 5.0)?;
        check("forward_gain_per_s", self.forward_gain_per_s, 0.01, 20.0)?;
        check("turn_gain_per_s", self.turn_gain_per_s, 0.01, 50.0)?;
        self.limits.validate().map_err(|e| e.within("limits"))?;
        self.approach.validate().map_err(|e| e.within("approach"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::scenarios::{cross_track_m, drive, square, Plant, Run};
    use crate::geometry::Point2;

    /// Follows `path` with this lookahead on the ideal plant, from the origin facing +x.
    fn follow_from_origin(path: &[Pose2], lookahead_m: f64, seconds: f64) -> Run {
        let mut pp = PurePursuit::new(PurePursuitConfig {
            lookahead_m,
            ..PurePursuitConfig::default()
        });
        assert_eq!(pp.set_path(path), Ok(()));
        drive(
            |pose, dt| pp.update(pose, dt),
            Pose2::new(0.0, 0.0, 0.0),
            Plant::Ideal,
            seconds,
        )
    }

    #[test]
    fn defaults_are_the_course_reports_gains() {
        let c = PurePursuitConfig::default();
        assert_eq!(
            (c.forward_gain_per_s, c.lookahead_m, c.turn_gain_per_s),
            (2.0, 1.0, 4.0)
        );
    }

    #[test]
    fn lookahead_does_not_cut_a_corner_it_has_not_reached() {
        let mut pp = PurePursuit::new(PurePursuitConfig::default());
        let path = square(1.0);
        assert_eq!(pp.set_path(&path), Ok(()));
        // Half way along the first edge the steering point is the corner, not the next edge.
        let (command, _) = pp.update(Pose2::new(0.5, 0.0, 0.0), 0.02);
        assert!(command.wz_radps.abs() < 1e-9, "{command:?}");
        assert_eq!(pp.following.next_stop, 0);
    }

    #[test]
    fn progress_never_goes_backwards_along_the_path() {
        let mut pp = PurePursuit::new(PurePursuitConfig::default());
        let path = [Pose2::new(0.0, 0.0, 0.0), Pose2::new(2.0, 0.0, 0.0)];
        assert_eq!(pp.set_path(&path), Ok(()));
        pp.update(Pose2::new(0.8, 0.0, 0.0), 0.02);
        let progress = pp.progress_m;
        pp.update(Pose2::new(0.2, 0.0, 0.0), 0.02);
        assert_eq!(pp.progress_m, progress);
    }

    #[test]
    fn a_curve_of_small_turns_is_rounded_not_cut() {
        // Round a wall end at (1, 0.25), 0.25 m from it, in 10° steps (none of them a stop):
        // with a 0.3 m lookahead the chord would pass within 0.1 m of the wall end.
        let wall_end = Point2::new(1.0, 0.25);
        let mut points = vec![Point2::new(0.0, 0.0)];
        for k in 0..=18 {
            let a = -std::f64::consts::FRAC_PI_2 + (k as f64) * 10f64.to_radians();
            points.push(Point2::new(
                wall_end.x + 0.25 * a.cos(),
                wall_end.y + 0.25 * a.sin(),
            ));
        }
        points.push(Point2::new(0.0, 0.5));
        let path: Vec<Pose2> = points
            .windows(2)
            .map(|w| Pose2::new(w[0].x, w[0].y, (w[1].y - w[0].y).atan2(w[1].x - w[0].x)))
            .chain(std::iter::once(Pose2::new(0.0, 0.5, std::f64::consts::PI)))
            .collect();
        let run = follow_from_origin(&path, 0.3, 30.0);
        let closest = run
            .poses
            .iter()
            .map(|p| p.position().distance_to(wall_end))
            .fold(f64::INFINITY, f64::min);
        assert!(closest > 0.23, "passed {closest:.3} m from the wall end");
        assert_eq!(run.final_status(), FollowStatus::Reached);
    }

    #[test]
    fn longer_lookahead_still_drives_the_square_corners() {
        let path = square(1.0);
        let run = follow_from_origin(&path, 3.0, 40.0);
        let worst = run
            .poses
            .iter()
            .map(|p| cross_track_m(&path, p.position()))
            .fold(0.0, f64::max);
        assert!(worst <= 0.05, "cross-track {worst}");
        assert_eq!(run.final_status(), FollowStatus::Reached);
    }
}
