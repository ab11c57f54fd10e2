//! Closed-loop scenarios: each follower drives a kinematic unicycle, integrated at 50 Hz,
//! ideal or with a first-order lag on its speeds.

use super::{
    ApproachConfig, BodyCommand, ControllerKind, FollowStatus, MotionController,
    MotionControllerConfig, MotionLimits, PathError,
};
use crate::geometry::distance_to_segment;
use crate::geometry::{wrap_angle, Point2, Pose2};
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

/// The control period, seconds (50 Hz).
pub(super) const DT_S: f64 = 0.02;

const KINDS: [ControllerKind; 2] = [ControllerKind::PurePursuit, ControllerKind::Pid];

/// The simulated robot.
#[derive(Debug, Clone, Copy)]
pub(super) enum Plant {
    /// Speeds follow the command at once.
    Ideal,
    /// Speeds follow the command through a first-order lag.
    Lagging {
        /// Time constant of the lag, seconds.
        time_constant_s: f64,
    },
}

/// What a drive recorded, one entry per control step.
pub(super) struct Run {
    /// The pose each command was computed at, then the pose at the end.
    pub(super) poses: Vec<Pose2>,
    pub(super) commands: Vec<BodyCommand>,
    pub(super) statuses: Vec<FollowStatus>,
}

impl Run {
    pub(super) fn final_status(&self) -> FollowStatus {
        self.statuses.last().copied().unwrap_or(FollowStatus::Idle)
    }

    fn final_pose(&self) -> Pose2 {
        self.poses.last().copied().unwrap_or_default()
    }

    fn first_reached(&self) -> Option<usize> {
        self.statuses
            .iter()
            .position(|&s| s == FollowStatus::Reached)
    }

    /// Reached, and from then on: still reached, zero command.
    fn assert_latched(&self, label: &str) {
        let first = self
            .first_reached()
            .unwrap_or_else(|| panic!("{label}: never reached, ends at {:?}", self.final_pose()));
        for k in first..self.commands.len() {
            assert_eq!(self.statuses[k], FollowStatus::Reached, "{label}: step {k}");
            assert_eq!(self.commands[k], BodyCommand::ZERO, "{label}: step {k}");
        }
    }

    fn max_cross_track_m(&self, path: &[Pose2]) -> f64 {
        self.poses
            .iter()
            .map(|p| cross_track_m(path, p.position()))
            .fold(0.0, f64::max)
    }

    /// Times the turn-rate command changes sign (ignoring values below 1e-3 rad/s).
    fn turn_reversals(&self) -> usize {
        let signs: Vec<f64> = self
            .commands
            .iter()
            .map(|c| c.wz_radps)
            .filter(|w| w.abs() > 1e-3)
            .map(f64::signum)
            .collect();
        signs.windows(2).filter(|w| w[0] != w[1]).count()
    }
}

/// Runs `controller` on a unicycle from `start` for `seconds`.
pub(super) fn drive(
    mut controller: impl FnMut(Pose2, f64) -> (BodyCommand, FollowStatus),
    start: Pose2,
    plant: Plant,
    seconds: f64,
) -> Run {
    let steps = (seconds / DT_S).round() as usize;
    let mut run = Run {
        poses: Vec::with_capacity(steps + 1),
        commands: Vec::with_capacity(steps),
        statuses: Vec::with_capacity(steps),
    };
    let mut pose = start;
    let (mut v, mut w) = (0.0, 0.0);
    for _ in 0..steps {
        let (command, status) = controller(pose, DT_S);
        run.poses.push(pose);
        run.commands.push(command);
        run.statuses.push(status);
        match plant {
            Plant::Ideal => (v, w) = (command.vx_mps, command.wz_radps),
            Plant::Lagging { time_constant_s } => {
                let alpha = DT_S / time_constant_s;
                v += alpha * (command.vx_mps - v);
                w += alpha * (command.wz_radps - w);
            }
        }
        pose = Pose2::new(
            pose.x + v * pose.theta.cos() * DT_S,
            pose.y + v * pose.theta.sin() * DT_S,
            pose.theta + w * DT_S,
        );
    }
    run.poses.push(pose);
    run
}

/// A counter-clockwise square of side `side_m` from the origin, back to it facing +x.
pub(super) fn square(side_m: f64) -> Vec<Pose2> {
    vec![
        Pose2::new(0.0, 0.0, 0.0),
        Pose2::new(side_m, 0.0, FRAC_PI_2),
        Pose2::new(side_m, side_m, PI),
        Pose2::new(0.0, side_m, -FRAC_PI_2),
        Pose2::new(0.0, 0.0, 0.0),
    ]
}

/// The same path with a point every `step_m`, like a planner's.
fn densified(path: &[Pose2], step_m: f64) -> Vec<Pose2> {
    let mut dense = vec![path[0]];
    for pair in path.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let n = (a.position().distance_to(b.position()) / step_m)
            .ceil()
            .max(1.0) as usize;
        for i in 1..=n {
            let t = i as f64 / n as f64;
            dense.push(Pose2::new(
                a.x + t * (b.x - a.x),
                a.y + t * (b.y - a.y),
                b.theta,
            ));
        }
    }
    dense
}

/// Distance from `p` to the nearest segment of `path`, metres.
pub(super) fn cross_track_m(path: &[Pose2], p: Point2) -> f64 {
    path.windows(2)
        .map(|s| distance_to_segment(p, s[0].position(), s[1].position()))
        .fold(f64::INFINITY, f64::min)
}

fn config(kind: ControllerKind, approach: ApproachConfig) -> MotionControllerConfig {
    let mut config = MotionControllerConfig {
        kind,
        ..MotionControllerConfig::default()
    };
    config.pure_pursuit.approach = approach.clone();
    config.pid.approach = approach;
    config
}

fn follow(kind: ControllerKind, path: &[Pose2]) -> MotionController {
    let mut controller = MotionController::new(&config(kind, ApproachConfig::default()));
    assert_eq!(controller.set_path(path), Ok(()));
    controller
}

fn simulate(kind: ControllerKind, path: &[Pose2], start: Pose2, plant: Plant, seconds: f64) -> Run {
    let mut controller = follow(kind, path);
    drive(
        |pose, dt| controller.update(pose, dt),
        start,
        plant,
        seconds,
    )
}

fn assert_at_goal(run: &Run, goal: Pose2, label: &str) {
    let end = run.final_pose();
    let approach = ApproachConfig::default();
    let error_m = end.position().distance_to(goal.position());
    assert!(
        error_m <= approach.goal_tolerance_m,
        "{label}: ends {error_m} m away at {end:?}"
    );
    let heading_error = wrap_angle(end.theta - goal.theta).abs();
    assert!(
        heading_error <= approach.heading_tolerance_rad,
        "{label}: heading off by {heading_error} rad"
    );
}

#[test]
fn straight_line_is_reached_without_overshoot_or_oscillation() {
    let path = [Pose2::new(0.0, 0.0, 0.0), Pose2::new(1.0, 0.0, 0.0)];
    for kind in KINDS {
        let label = kind.name();
        let run = simulate(kind, &path, path[0], Plant::Ideal, 10.0);
        assert_at_goal(&run, path[1], label);
        run.assert_latched(label);
        let furthest = run.poses.iter().map(|p| p.x).fold(f64::MIN, f64::max);
        assert!(furthest <= 1.0, "{label}: overshot to x = {furthest}");
        assert!(run
            .commands
            .iter()
            .all(|c| c.vx_mps >= 0.0 && c.wz_radps == 0.0));
        // Speed rises, holds, then falls to the stop without rising again.
        let peak = run
            .commands
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.vx_mps.total_cmp(&b.1.vx_mps))
            .map_or(0, |(k, _)| k);
        assert!(run.commands[peak..]
            .windows(2)
            .all(|w| w[1].vx_mps <= w[0].vx_mps + 1e-12));
    }
}

#[test]
fn one_metre_square_is_driven_with_sharp_corners() {
    let path = square(1.0);
    for kind in KINDS {
        for (path, label) in [
            (path.clone(), format!("{} sparse", kind.name())),
            (densified(&path, 0.05), format!("{} dense", kind.name())),
        ] {
            let run = simulate(kind, &path, path[0], Plant::Ideal, 60.0);
            assert_at_goal(&run, square(1.0)[4], &label);
            run.assert_latched(&label);
            let worst = run.max_cross_track_m(&path);
            assert!(worst <= 0.05, "{label}: cross-track {worst} m");
            for corner in &square(1.0)[1..4] {
                let nearest = run
                    .poses
                    .iter()
                    .map(|p| p.position().distance_to(corner.position()))
                    .fold(f64::INFINITY, f64::min);
                assert!(nearest <= 0.05, "{label}: passed {corner:?} at {nearest} m");
            }
        }
    }
}

#[test]
fn square_given_in_reverse_order_is_driven_clockwise() {
    let mut path = square(1.0);
    path.reverse();
    let goal = Pose2::new(0.0, 0.0, FRAC_PI_2);
    if let Some(last) = path.last_mut() {
        *last = goal;
    }
    for kind in KINDS {
        let label = kind.name();
        let run = simulate(kind, &path, Pose2::new(0.0, 0.0, 0.0), Plant::Ideal, 60.0);
        assert_at_goal(&run, goal, label);
        run.assert_latched(label);
        let worst = run.max_cross_track_m(&path);
        assert!(worst <= 0.05, "{label}: cross-track {worst} m");
        // Clockwise: the robot first goes up the y axis, so it must have turned left first.
        let first_turn = run.commands.iter().find(|c| c.wz_radps != 0.0);
        assert!(first_turn.is_some_and(|c| c.wz_radps > 0.0), "{label}");
    }
}

#[test]
fn goal_behind_the_robot_is_turned_to_then_driven_forward() {
    let path = [Pose2::new(1.0, 0.0, PI), Pose2::new(0.0, 0.0, PI)];
    for kind in KINDS {
        let label = kind.name();
        let run = simulate(kind, &path, Pose2::new(1.0, 0.0, 0.0), Plant::Ideal, 15.0);
        assert_at_goal(&run, path[1], label);
        run.assert_latched(label);
        assert!(run.commands.iter().all(|c| c.vx_mps >= 0.0), "{label}");
        let nearest_x = run.poses.iter().map(|p| p.x).fold(f64::MAX, f64::min);
        assert!(nearest_x >= 0.0, "{label}: overshot to x = {nearest_x}");
    }
}

#[test]
fn large_heading_error_is_turned_in_place_before_driving() {
    let path = [
        Pose2::new(0.0, 0.0, FRAC_PI_2),
        Pose2::new(0.0, 1.0, FRAC_PI_2),
    ];
    for kind in KINDS {
        let label = kind.name();
        let run = simulate(kind, &path, Pose2::new(0.0, 0.0, 0.0), Plant::Ideal, 10.0);
        assert_at_goal(&run, path[1], label);
        for (pose, command) in run.poses.iter().zip(&run.commands) {
            let bearing = (1.0 - pose.y).atan2(-pose.x);
            if wrap_angle(bearing - pose.theta).abs() > FRAC_PI_4 {
                assert_eq!(command.vx_mps, 0.0, "{label}: drove at {pose:?}");
            }
        }
        let worst = run.max_cross_track_m(&path);
        assert!(worst <= 0.01, "{label}: cross-track {worst} m");
    }
}

#[test]
fn single_pose_path_turns_in_place_to_its_heading() {
    let path = [Pose2::new(0.0, 0.0, 2.0)];
    for kind in KINDS {
        let label = kind.name();
        let run = simulate(kind, &path, Pose2::new(0.0, 0.0, 0.0), Plant::Ideal, 5.0);
        assert_at_goal(&run, path[0], label);
        run.assert_latched(label);
        assert!(
            run.poses.iter().all(|p| p.x == 0.0 && p.y == 0.0),
            "{label}"
        );
    }
}

#[test]
fn empty_path_is_idle_with_zero_command() {
    for kind in KINDS {
        let mut controller = follow(kind, &[]);
        let (command, status) = controller.update(Pose2::new(0.0, 0.0, 0.0), DT_S);
        assert_eq!((command, status), (BodyCommand::ZERO, FollowStatus::Idle));
    }
}

#[test]
fn non_finite_pose_or_time_step_gives_zero_command() {
    let path = [Pose2::new(0.0, 0.0, 0.0), Pose2::new(1.0, 0.0, 0.0)];
    let good = Pose2::new(0.2, 0.0, 0.0);
    for kind in KINDS {
        let mut controller = follow(kind, &path);
        for _ in 0..10 {
            controller.update(good, DT_S);
        }
        let nan = f64::NAN;
        for (pose, dt) in [
            (Pose2 { x: nan, ..good }, DT_S),
            (
                Pose2 {
                    y: f64::INFINITY,
                    ..good
                },
                DT_S,
            ),
            (Pose2 { theta: nan, ..good }, DT_S),
            (good, nan),
            (good, 0.0),
            (good, -DT_S),
            (good, f64::INFINITY),
        ] {
            let (command, status) = controller.update(pose, dt);
            assert_eq!(command, BodyCommand::ZERO, "{} {pose:?} {dt}", kind.name());
            assert_eq!(status, FollowStatus::Following);
        }
        // Valid input resumes following, ramping up from the zero just sent.
        let (command, _) = controller.update(good, DT_S);
        assert!(command.vx_mps > 0.0);
        assert!(command.vx_mps <= MotionLimits::default().max_accel_mps2 * DT_S + 1e-12);
    }
}

#[test]
fn non_finite_path_is_refused_and_the_follower_idles() {
    let path = [Pose2::new(0.0, 0.0, 0.0), Pose2::new(f64::NAN, 1.0, 0.0)];
    for kind in KINDS {
        let mut controller = follow(kind, &square(1.0));
        let refused = controller.set_path(&path);
        assert_eq!(refused, Err(PathError::NonFinitePose { index: 1 }));
        assert_eq!(refused.map_err(|e| e.code()), Err("non_finite_pose"));
        let (command, status) = controller.update(Pose2::new(0.0, 0.0, 0.0), DT_S);
        assert_eq!((command, status), (BodyCommand::ZERO, FollowStatus::Idle));
    }
}

#[test]
fn speed_turn_rate_and_acceleration_limits_hold_at_every_step() {
    let limits = MotionLimits::default();
    let path = densified(&square(1.0), 0.05);
    for kind in KINDS {
        let label = kind.name();
        let run = simulate(kind, &path, Pose2::new(0.0, 0.0, 0.0), Plant::Ideal, 60.0);
        let mut last = BodyCommand::ZERO;
        for (k, c) in run.commands.iter().enumerate() {
            assert!(
                (0.0..=limits.max_speed_mps).contains(&c.vx_mps),
                "{label}: step {k} {c:?}"
            );
            assert!(
                c.wz_radps.abs() <= limits.max_turn_rate_radps,
                "{label}: step {k} {c:?}"
            );
            let rise_v = c.vx_mps.abs() - last.vx_mps.abs();
            let rise_w = c.wz_radps.abs() - last.wz_radps.abs();
            assert!(
                rise_v <= limits.max_accel_mps2 * DT_S + 1e-12,
                "{label}: step {k}"
            );
            assert!(
                rise_w <= limits.max_angular_accel_radps2 * DT_S + 1e-12,
                "{label}: step {k}"
            );
            last = *c;
        }
        // The limits bind somewhere: the test is not vacuous.
        let top = run.commands.iter().map(|c| c.vx_mps).fold(0.0, f64::max);
        assert!(
            (top - limits.max_speed_mps).abs() < 1e-12,
            "{label}: top speed {top}"
        );
    }
}

#[test]
fn lagging_unicycle_still_reaches_the_goal_without_oscillation() {
    let lag = Plant::Lagging {
        time_constant_s: 0.1,
    };
    let line = [Pose2::new(0.0, 0.0, 0.0), Pose2::new(1.0, 0.0, 0.0)];
    for kind in KINDS {
        let label = format!("{} line", kind.name());
        let run = simulate(kind, &line, line[0], lag, 10.0);
        assert_at_goal(&run, line[1], &label);
        run.assert_latched(&label);
        let furthest = run.poses.iter().map(|p| p.x).fold(f64::MIN, f64::max);
        assert!(furthest <= 1.0, "{label}: overshot to x = {furthest}");

        let path = square(1.0);
        let label = format!("{} square", kind.name());
        let run = simulate(kind, &path, path[0], lag, 60.0);
        assert_at_goal(&run, path[4], &label);
        run.assert_latched(&label);
        let worst = run.max_cross_track_m(&path);
        assert!(worst <= 0.05, "{label}: cross-track {worst} m");
        // Four corners and the final alignment: a handful of turn reversals, not a wobble.
        let reversals = run.turn_reversals();
        assert!(
            reversals <= 10,
            "{label}: turn rate reversed {reversals} times"
        );
    }
}

#[test]
fn reached_is_latched_until_a_new_path_is_set() {
    let path = [Pose2::new(0.0, 0.0, 0.0), Pose2::new(0.5, 0.0, 0.0)];
    for kind in KINDS {
        let mut controller = follow(kind, &path);
        let run = drive(
            |pose, dt| controller.update(pose, dt),
            path[0],
            Plant::Ideal,
            10.0,
        );
        run.assert_latched(kind.name());
        // Pushed away from the goal, it stays put.
        let pushed = Pose2::new(0.2, 0.3, 1.0);
        let (command, status) = controller.update(pushed, DT_S);
        assert_eq!(
            (command, status),
            (BodyCommand::ZERO, FollowStatus::Reached)
        );
        assert_eq!(controller.set_path(&path), Ok(()));
        let (_, status) = controller.update(pushed, DT_S);
        assert_eq!(status, FollowStatus::Following);
    }
}

#[test]
fn goal_heading_is_ignored_when_alignment_is_off() {
    let approach = ApproachConfig {
        align_final_heading: false,
        ..ApproachConfig::default()
    };
    let path = square(1.0);
    for kind in KINDS {
        let mut controller = MotionController::new(&config(kind, approach.clone()));
        assert_eq!(controller.set_path(&path), Ok(()));
        let run = drive(
            |pose, dt| controller.update(pose, dt),
            path[0],
            Plant::Ideal,
            60.0,
        );
        run.assert_latched(kind.name());
        let end = run.final_pose();
        // It arrives heading down the last edge and does not turn to the last pose's +x.
        assert!(wrap_angle(end.theta + FRAC_PI_2).abs() < 0.1, "{end:?}");
        assert!(end.position().distance_to(Point2::new(0.0, 0.0)) <= 0.02);
    }
}
