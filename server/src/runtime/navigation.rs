//! Goal navigation: A* on the SLAM map, followed by the motion controller; re-planned when
//! the map changes under the path; ends reached, failed, blocked or cancelled.

use super::error::ErrorKind;
use super::state::{MapSnapshot, NavStatus, PoseDto};
use mbot_firmware::bounds::{check, OutOfRange};
use robot_core::control::{
    BodyCommand, FollowStatus, MotionController, MotionControllerConfig, PathError,
};
use robot_core::geometry::{distance_to_segment, Point2, Pose2};
use robot_core::planning::{PlanError, Planner, PlannerConfig, PlannerConfigError};
use robot_core::robot::RobotGeometry;
use serde::{Deserialize, Serialize};

/// Navigation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NavConfig {
    /// The robot navigated, planned for with the planner's margin beyond its radius. Not a
    /// field of this section: the file says the robot once, in `[robot]`, and the runtime is
    /// told of it ([`super::RuntimeConfig::set_robot`]).
    #[serde(skip)]
    pub robot: RobotGeometry,
    /// The planner.
    pub planner: PlannerConfig,
    /// The path follower.
    pub motion: MotionControllerConfig,
    /// The distance grid is rebuilt from the SLAM map at most this often, s.
    pub planner_refresh_s: f64,
    /// A goal fails when the path left has not shrunk by `progress_min_m` for this long
    /// (robot time), s: a follower that oscillates or spins must not drive for ever.
    pub progress_timeout_s: f64,
    /// The progress that counts, m.
    pub progress_min_m: f64,
}

impl NavConfig {
    /// The planner (for the robot) and follower in their ranges, a refresh period 0.05…60 s,
    /// a progress timeout 1…600 s and a progress step 0.01…1 m.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        self.planner
            .validate(&self.robot)
            .map_err(|e| e.within("planner"))?;
        self.motion.validate().map_err(|e| e.within("motion"))?;
        check("planner_refresh_s", self.planner_refresh_s, 0.05, 60.0)?;
        check("progress_timeout_s", self.progress_timeout_s, 1.0, 600.0)?;
        check("progress_min_m", self.progress_min_m, 0.01, 1.0)
    }
}

/// How far a robot inside the margin looks for the way out to full clearance, m.
const EXIT_REACH_M: f64 = 0.15;

impl Default for NavConfig {
    fn default() -> Self {
        let mut motion = MotionControllerConfig::default();
        // In a maze the path turns at every wall: a short lookahead and a stop at any real turn
        // keep the robot on the planned corridor (Table IV's 1 m is for the open square).
        motion.pure_pursuit.lookahead_m = 0.3;
        motion.pure_pursuit.approach.corner_angle_rad = 0.26;
        motion.pid.approach.corner_angle_rad = 0.26;
        // Exploration must come home within 5 cm, and SLAM's own error takes 2–3 of them.
        motion.pure_pursuit.approach.goal_tolerance_m = 0.01;
        motion.pid.approach.goal_tolerance_m = 0.01;
        NavConfig {
            robot: RobotGeometry::default(),
            planner: PlannerConfig {
                // Beyond the MBot's 0.1 m radius, room for SLAM's error (2–3 cm), the map's
                // (obstacle cells are judged by their centres, up to half a cell diagonal from
                // the wall: 3.5 cm) and the follower's: with less, exploring the maze touched
                // wall ends.
                margin_m: 0.08,
                min_clearance_m: 0.19,
                // Straight runs between turns: the follower stops at every sharp vertex.
                simplify_path: true,
                ..PlannerConfig::default()
            },
            motion,
            planner_refresh_s: 0.5,
            // Corners and the final turn take seconds; 20 s without 5 cm is stuck.
            progress_timeout_s: 20.0,
            progress_min_m: 0.05,
        }
    }
}

/// Why a goal was refused, or ended short of it. Compared as itself; its [`code`](Self::code)
/// is what the API and the status say.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NavError {
    /// No map to plan on yet.
    #[error("there is no map to plan on yet")]
    NoMap,
    /// No planner can be built with the navigation's configuration.
    #[error("navigation cannot plan: {0}")]
    InvalidPlanner(PlannerConfigError),
    /// The planner found no path.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The follower refused the path.
    #[error(transparent)]
    Path(#[from] PathError),
    /// The path left did not shrink for too long.
    #[error(
        "no progress toward the goal for {timeout_s:.0} s ({remaining_m:.2} m of the path left): check the follower's gains"
    )]
    NoProgress {
        /// How long, s.
        timeout_s: f64,
        /// The path left then, m.
        remaining_m: f64,
    },
}

impl NavError {
    /// A stable machine-readable code: the planner's and the follower's own, `no_map`,
    /// `invalid_planner_config` or `no_progress`.
    pub fn code(&self) -> &'static str {
        match self {
            NavError::NoMap => "no_map",
            NavError::InvalidPlanner(_) => "invalid_planner_config",
            NavError::Plan(e) => e.code(),
            NavError::Path(e) => e.code(),
            NavError::NoProgress { .. } => "no_progress",
        }
    }

    /// What kind of refusal it is for a goal: a robot without a map yet is in the wrong state,
    /// one that cannot plan at all is out of service, the rest are goals it cannot reach.
    pub fn kind(&self) -> ErrorKind {
        match self {
            NavError::NoMap => ErrorKind::Conflict,
            NavError::InvalidPlanner(_) => ErrorKind::Unavailable,
            NavError::Plan(_) | NavError::Path(_) | NavError::NoProgress { .. } => {
                ErrorKind::Unprocessable
            }
        }
    }
}

/// A goal: a position, and a heading if one was asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Goal {
    /// Where to go.
    pub position: Point2,
    /// Which way to face there.
    pub theta: Option<f64>,
}

impl Goal {
    fn dto(&self) -> PoseDto {
        PoseDto {
            x: self.position.x,
            y: self.position.y,
            theta: self.theta.unwrap_or(0.0),
        }
    }
}

/// The navigator.
pub struct Navigator {
    config: NavConfig,
    planner: Option<Planner>,
    /// Why no planner can be built with this configuration: every goal is refused with it.
    /// robot.toml is checked whole at start, so only a configuration made in code gets here.
    refusal: Option<PlannerConfigError>,
    /// Why the last goal failed or was blocked.
    ended_by: Option<NavError>,
    /// The map the planner was built on, for the body-radius fallback.
    planned_map: Option<std::sync::Arc<MapSnapshot>>,
    planned_version: Option<(u64, u64)>,
    planner_built_us: Option<i64>,
    controller: MotionController,
    goal: Option<Goal>,
    path: Vec<Pose2>,
    status: NavStatus,
    path_changed: bool,
    /// The least path left so far, m, and the robot time since it last shrank, s.
    progress: (f64, f64),
}

impl Navigator {
    /// A navigator with no map and no goal.
    pub fn new(config: NavConfig) -> Self {
        Navigator {
            refusal: config
                .planner
                .validate(&config.robot)
                .err()
                .map(PlannerConfigError::from),
            controller: MotionController::new(&config.motion),
            config,
            planner: None,
            planned_map: None,
            planned_version: None,
            planner_built_us: None,
            goal: None,
            path: Vec::new(),
            status: NavStatus::Idle,
            ended_by: None,
            path_changed: false,
            progress: (f64::INFINITY, 0.0),
        }
    }

    /// The state, for the status.
    pub fn status(&self) -> &NavStatus {
        &self.status
    }

    /// Whether the goal itself was lost: a new map put it too close to a wall for any path to
    /// end there, and the goal was blocked.
    pub fn goal_lost(&self) -> bool {
        matches!(self.status, NavStatus::Blocked { .. })
            && self.ended_by == Some(NavError::Plan(PlanError::GoalInCollision))
    }

    /// Whether a goal is being followed.
    pub fn active(&self) -> bool {
        matches!(self.status, NavStatus::Following { .. })
    }

    /// The path being followed.
    pub fn path(&self) -> &[Pose2] {
        &self.path
    }

    /// Whether the path changed since the last call.
    pub fn take_path_changed(&mut self) -> bool {
        std::mem::take(&mut self.path_changed)
    }

    /// New follower settings; a goal in progress continues on the new follower.
    pub fn set_motion(&mut self, motion: MotionControllerConfig, pose: Pose2) {
        self.config.motion = motion;
        self.controller = MotionController::new(&self.config.motion);
        if self.active() {
            if let Some(goal) = self.goal {
                if let Err(e) = self.plan(goal, pose) {
                    self.fail(goal, e);
                }
            }
        }
    }

    /// Rebuilds the planner from `map` when it changed and the refresh period has passed;
    /// while following, re-plans if the new map blocks the rest of the path.
    pub fn refresh_map(&mut self, map: &std::sync::Arc<MapSnapshot>, now_us: i64, pose: Pose2) {
        let due = self.planner_built_us.is_none_or(|t| {
            (now_us - t) as f64 * 1e-6 >= self.config.planner_refresh_s
                || self.planned_version.map(|v| v.0) != Some(map.epoch)
        });
        if due {
            self.use_map(map, now_us, pose);
        }
    }

    /// Rebuilds the planner from `map` now if it changed, as for a goal chosen on that very map
    /// (exploration's), which a planner up to a refresh period older could refuse.
    pub fn use_map(&mut self, map: &std::sync::Arc<MapSnapshot>, now_us: i64, pose: Pose2) {
        if self.planned_version == Some((map.epoch, map.version)) {
            return;
        }
        if self.refusal.is_some() {
            return;
        }
        match Planner::new(&map.grid, &self.config.robot, self.config.planner.clone()) {
            Ok(p) => self.planner = Some(p),
            Err(e) => {
                self.refusal = Some(e);
                return;
            }
        }
        self.planned_map = Some(std::sync::Arc::clone(map));
        self.planned_version = Some((map.epoch, map.version));
        self.planner_built_us = Some(now_us);
        if let (true, Some(goal)) = (self.active(), self.goal) {
            if !self.rest_is_clear(pose) {
                if let Err(e) = self.plan(goal, pose) {
                    self.end(goal, e, Ending::Blocked);
                }
            }
        }
    }

    fn rest_is_clear(&self, pose: Pose2) -> bool {
        let Some(planner) = &self.planner else {
            return true;
        };
        // From the path segment nearest the robot onwards.
        let nearest = nearest_segment(&self.path, pose.position()).unwrap_or(0);
        self.path[nearest..]
            .windows(2)
            .skip(1)
            .all(|w| planner.segment_is_clear(w[0].position(), w[1].position()))
    }

    /// Plans to `goal` from `pose` and starts following. A goal that is valid but has no path
    /// replaces the current one and ends failed; an invalid one (outside the map, in an
    /// obstacle) changes nothing.
    pub fn set_goal(&mut self, goal: Goal, pose: Pose2) -> Result<(), NavError> {
        if let Err(e) = self.plan(goal, pose) {
            if matches!(
                e,
                NavError::Plan(PlanError::Unreachable | PlanError::BudgetExhausted { .. })
            ) {
                self.goal = Some(goal);
                self.fail(goal, e.clone());
            }
            return Err(e);
        }
        self.goal = Some(goal);
        self.progress = (path_length(&self.path), 0.0);
        self.status = NavStatus::Following {
            goal: goal.dto(),
            remaining_m: path_length(&self.path),
        };
        Ok(())
    }

    fn plan(&mut self, goal: Goal, pose: Pose2) -> Result<(), NavError> {
        let planner = match (self.planner.as_mut(), &self.refusal) {
            (Some(planner), _) => planner,
            (None, Some(refusal)) => return Err(NavError::InvalidPlanner(refusal.clone())),
            (None, None) => return Err(NavError::NoMap),
        };
        let path = match planner.plan(pose.position(), goal.position) {
            Err(PlanError::StartInCollision) => {
                self.plan_from_inside_margin(pose.position(), goal.position)?
            }
            other => other?,
        };
        let mut poses: Vec<Pose2> = Vec::with_capacity(path.waypoints.len());
        for (i, p) in path.waypoints.iter().enumerate() {
            let heading = match (
                path.waypoints.get(i + 1),
                i.checked_sub(1).map(|j| path.waypoints[j]),
            ) {
                (Some(next), _) => (next.y - p.y).atan2(next.x - p.x),
                (None, Some(prev)) => (p.y - prev.y).atan2(p.x - prev.x),
                (None, None) => pose.theta,
            };
            poses.push(Pose2::new(p.x, p.y, heading));
        }
        if let (Some(last), Some(theta)) = (poses.last_mut(), goal.theta) {
            last.theta = theta;
        }
        // The follower aligns to the last pose's heading; without an asked-for heading, that is
        // the direction of arrival, so it does not turn at the goal.
        self.controller = MotionController::new(&self.config.motion);
        self.controller.set_path(&poses)?;
        // A new path is measured afresh, but the time without progress goes on: a map that
        // keeps changing must not keep a stuck robot going.
        self.progress.0 = path_length(&poses);
        self.path = poses;
        self.path_changed = true;
        Ok(())
    }

    /// Inside the margin (SLAM put the robot a little close to a wall): straight out to the
    /// nearest cell with the full margin, if the body fits along the way, and on from there
    /// with it; else with the body's own radius (no margin) all the way. A whole path at the
    /// body's radius grazes every wall end it passes.
    fn plan_from_inside_margin(
        &mut self,
        start: Point2,
        goal: Point2,
    ) -> Result<robot_core::planning::Path, NavError> {
        let map = self
            .planned_map
            .as_ref()
            .ok_or(PlanError::StartInCollision)?;
        let robot = &self.config.robot;
        let config = PlannerConfig {
            margin_m: 0.0,
            min_clearance_m: robot.radius_m * 1.05,
            ..self.config.planner.clone()
        };
        let mut body = Planner::new(&map.grid, robot, config).map_err(NavError::InvalidPlanner)?;
        let planner = self.planner.as_mut().ok_or(PlanError::StartInCollision)?;
        let exit = planner
            .nearest_exit(start, goal, EXIT_REACH_M)
            .filter(|&exit| body.segment_is_clear(start, exit));
        match exit {
            Some(exit) => planner.plan(exit, goal).map(|mut path| {
                path.waypoints.insert(0, start);
                path
            }),
            None => body.plan(start, goal),
        }
        .map_err(NavError::Plan)
    }

    fn fail(&mut self, goal: Goal, e: NavError) {
        self.end(goal, e, Ending::Failed);
    }

    /// Ends the goal short of it, for `why`.
    fn end(&mut self, goal: Goal, why: NavError, ending: Ending) {
        let (goal, code, reason) = (goal.dto(), why.code().into(), why.to_string());
        self.status = match ending {
            Ending::Failed => NavStatus::Failed { goal, code, reason },
            Ending::Blocked => NavStatus::Blocked { goal, code, reason },
        };
        self.ended_by = Some(why);
        self.stop_following();
    }

    fn stop_following(&mut self) {
        self.controller.clear();
        self.path.clear();
        self.path_changed = true;
    }

    /// Cancels a goal in progress.
    pub fn cancel(&mut self, by: &str) {
        if let (true, Some(goal)) = (self.active(), self.goal) {
            self.status = NavStatus::Cancelled {
                goal: goal.dto(),
                by: by.into(),
            };
            self.stop_following();
        }
    }

    /// One control step: the command for the robot at `pose`.
    pub fn step(&mut self, pose: Pose2, dt_s: f64) -> BodyCommand {
        let Some(goal) = self.goal.filter(|_| self.active()) else {
            return BodyCommand::ZERO;
        };
        let (cmd, status) = self.controller.update(pose, dt_s);
        let to_goal = pose.position().distance_to(goal.position);
        if status == FollowStatus::Reached {
            self.status = NavStatus::Reached {
                goal: goal.dto(),
                error_m: to_goal,
            };
            self.stop_following();
            return BodyCommand::ZERO;
        }
        let remaining = remaining_from(&self.path, pose.position());
        if let NavStatus::Following { remaining_m, .. } = &mut self.status {
            *remaining_m = remaining;
        }
        let (least, stalled_s) = &mut self.progress;
        if remaining <= *least - self.config.progress_min_m {
            (*least, *stalled_s) = (remaining, 0.0);
        } else {
            *stalled_s += dt_s;
        }
        if *stalled_s >= self.config.progress_timeout_s {
            let timeout_s = self.config.progress_timeout_s;
            self.fail(
                goal,
                NavError::NoProgress {
                    timeout_s,
                    remaining_m: remaining,
                },
            );
            return BodyCommand::ZERO;
        }
        cmd
    }
}

/// How a goal ends short of it.
enum Ending {
    /// No path to a new goal, or none after the follower's settings changed.
    Failed,
    /// The path was blocked and no new one was found.
    Blocked,
}

fn path_length(path: &[Pose2]) -> f64 {
    path.windows(2)
        .map(|w| w[0].position().distance_to(w[1].position()))
        .sum()
}

/// Length of the path from the point nearest `p` to the end.
fn remaining_from(path: &[Pose2], p: Point2) -> f64 {
    match nearest_segment(path, p) {
        Some(i) => p.distance_to(path[i + 1].position()) + path_length(&path[i + 1..]),
        None => path.last().map_or(0.0, |l| p.distance_to(l.position())),
    }
}

/// Index of the path segment nearest `p`; `None` for a path of fewer than two poses.
fn nearest_segment(path: &[Pose2], p: Point2) -> Option<usize> {
    path.windows(2)
        .enumerate()
        .map(|(i, w)| (i, distance_to_segment(p, w[0].position(), w[1].position())))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_core::grid::OccupancyGrid;
    use std::sync::Arc;

    /// A 2 × 1 m room, 5 cm cells, walled all round, with a wall end sticking up from its floor
    /// at x = 1 m.
    fn room() -> Arc<MapSnapshot> {
        room_with(|_, _| false, 1)
    }

    /// The room, version `version`, with the cells at which `extra` holds occupied too.
    fn room_with(extra: impl Fn(usize, usize) -> bool, version: u64) -> Arc<MapSnapshot> {
        let (w, h, res) = (40usize, 20usize, 0.05);
        let mut cells = vec![-100i8; w * h];
        for y in 0..h {
            for x in 0..w {
                let wall = x == 0 || y == 0 || x == w - 1 || y == h - 1 || (x == 20 && y < 10);
                if wall || extra(x, y) {
                    cells[y * w + x] = 100;
                }
            }
        }
        let grid = OccupancyGrid::from_cells(w, h, res, Point2::default(), cells).expect("grid");
        Arc::new(MapSnapshot {
            version,
            epoch: 0,
            grid,
        })
    }

    /// The default navigation for a round robot of `radius_m`.
    fn navigating(radius_m: f64) -> NavConfig {
        NavConfig {
            robot: RobotGeometry {
                radius_m,
                ..RobotGeometry::default()
            },
            ..NavConfig::default()
        }
    }

    #[test]
    fn every_error_has_its_api_code_and_kind() {
        let refusal = navigating(0.5);
        let invalid = Planner::new(&room().grid, &refusal.robot, refusal.planner)
            .err()
            .map(NavError::InvalidPlanner)
            .expect("a planner the robot does not fit");
        for (error, code, kind) in [
            (NavError::NoMap, "no_map", ErrorKind::Conflict),
            (invalid, "invalid_planner_config", ErrorKind::Unavailable),
            (
                PlanError::GoalInCollision.into(),
                "goal_in_collision",
                ErrorKind::Unprocessable,
            ),
            (
                PlanError::Unreachable.into(),
                "unreachable",
                ErrorKind::Unprocessable,
            ),
            (
                PathError::NonFinitePose { index: 2 }.into(),
                "non_finite_pose",
                ErrorKind::Unprocessable,
            ),
            (
                NavError::NoProgress {
                    timeout_s: 20.0,
                    remaining_m: 1.0,
                },
                "no_progress",
                ErrorKind::Unprocessable,
            ),
        ] {
            assert_eq!((error.code(), error.kind()), (code, kind), "{error:?}");
        }
        assert_eq!(
            NavError::from(PlanError::Unreachable).to_string(),
            PlanError::Unreachable.to_string(),
            "the planner's own words"
        );
    }

    /// A goal across the room, followed, then a new map with `extra` cells occupied.
    fn block_the_goal_across_the_room(extra: impl Fn(usize, usize) -> bool) -> Navigator {
        let mut nav = Navigator::new(NavConfig::default());
        let start = Pose2::new(0.3, 0.5, 0.0);
        goal_across_the_room(&mut nav, start);
        nav.refresh_map(&room_with(extra, 2), 1_000_000, start);
        nav
    }

    #[test]
    fn a_wall_on_the_goal_loses_the_goal_and_any_other_block_does_not() {
        // A speck on the goal itself, (1.7, 0.5): no path can end there now.
        let on_goal = block_the_goal_across_the_room(|x, y| (x, y) == (34, 10));
        assert!(
            matches!(nav_code(&on_goal), Some("goal_in_collision")),
            "{:?}",
            on_goal.status()
        );
        assert!(on_goal.goal_lost());
        // A wall across the room short of it: the goal is there, the way to it is not.
        let walled_off = block_the_goal_across_the_room(|x, _| x == 28);
        assert!(
            matches!(nav_code(&walled_off), Some("unreachable")),
            "{:?}",
            walled_off.status()
        );
        assert!(!walled_off.goal_lost());
    }

    /// The code of a blocked goal.
    fn nav_code(nav: &Navigator) -> Option<&str> {
        match nav.status() {
            NavStatus::Blocked { code, .. } => Some(code),
            _ => None,
        }
    }

    #[test]
    fn from_inside_the_margin_it_steps_out_then_keeps_the_full_margin() {
        let map = room();
        let mut nav = Navigator::new(NavConfig::default());
        // Beside the wall end, 0.14 m from it: inside the 0.18 m margin, clear of the body.
        let start = Pose2::new(1.16, 0.46, 0.0);
        nav.refresh_map(&map, 0, start);
        let goal = Goal {
            position: Point2::new(0.5, 0.3),
            theta: None,
        };
        assert_eq!(nav.set_goal(goal, start), Ok(()));
        let path = nav.path();
        let defaults = NavConfig::default();
        let full = Planner::new(&map.grid, &defaults.robot, defaults.planner).expect("planner");
        assert!(path[0].position().distance_to(start.position()) < 1e-9);
        assert!(
            full.is_traversable(path[1].position()),
            "out: {:?}",
            path[1]
        );
        assert!(path[1].position().distance_to(start.position()) <= EXIT_REACH_M);
        // Round the wall end with the full margin (less the grid's rounding), not the body's.
        let wall_centres: Vec<Point2> = (0..map.grid.cells().len())
            .filter(|&i| map.grid.cells()[i] > 0)
            .map(|i| map.grid.cell_center(map.grid.cell_at_index(i)))
            .collect();
        for w in path[1..].windows(2) {
            let (a, b) = (w[0].position(), w[1].position());
            for k in 0..=20 {
                let t = f64::from(k) / 20.0;
                let p = Point2::new(a.x + t * (b.x - a.x), a.y + t * (b.y - a.y));
                let clearance = wall_centres
                    .iter()
                    .map(|c| c.distance_to(p))
                    .fold(f64::INFINITY, f64::min);
                assert!(clearance > 0.17, "{p:?} is {clearance:.3} m from a wall");
            }
        }
    }

    #[test]
    fn a_planner_the_robot_does_not_fit_refuses_every_goal_saying_why_not_no_map() {
        // The clearance, 0.2 m of robot and the 0.08 m margin, is more than the 0.19 m the
        // obstacle penalty stops growing at.
        let config = navigating(0.2);
        let refused = config
            .validate()
            .expect_err("refused when the file is read");
        assert!(
            refused
                .to_string()
                .starts_with("planner.min_clearance_m = 0.19"),
            "{refused}"
        );
        let mut nav = Navigator::new(config);
        let start = Pose2::new(0.3, 0.5, 0.0);
        let goal = Goal {
            position: Point2::new(1.7, 0.5),
            theta: None,
        };
        for map in [None, Some(room())] {
            if let Some(map) = &map {
                nav.refresh_map(map, 0, start);
            }
            let err = nav.set_goal(goal, start).expect_err("refused");
            assert!(matches!(err, NavError::InvalidPlanner(_)), "{err:?}");
            assert_eq!(err.code(), "invalid_planner_config");
            assert!(err.to_string().contains("min_clearance_m"), "{err}");
        }
        assert_eq!(nav.status(), &NavStatus::Idle);
    }

    fn goal_across_the_room(nav: &mut Navigator, start: Pose2) {
        nav.refresh_map(&room(), 0, start);
        let goal = Goal {
            position: Point2::new(1.7, 0.5),
            theta: None,
        };
        assert_eq!(nav.set_goal(goal, start), Ok(()));
    }

    #[test]
    fn a_goal_without_progress_fails_after_the_timeout_and_stops_the_robot() {
        let mut nav = Navigator::new(NavConfig::default());
        let stuck = Pose2::new(0.3, 0.5, 0.0);
        goal_across_the_room(&mut nav, stuck);
        let dt_s = 0.02;
        let steps = (NavConfig::default().progress_timeout_s / dt_s) as usize;
        for _ in 0..steps - 5 {
            nav.step(stuck, dt_s);
        }
        assert!(nav.active(), "failed before its timeout");
        let mut last = BodyCommand::ZERO;
        for _ in 0..10 {
            last = nav.step(stuck, dt_s);
        }
        match nav.status() {
            NavStatus::Failed { code, reason, .. } => {
                assert_eq!(code, "no_progress");
                assert!(reason.contains("20 s"), "{reason}");
            }
            other => panic!("still {other:?}"),
        }
        assert_eq!(last, BodyCommand::ZERO);
    }

    #[test]
    fn a_goal_that_keeps_moving_closer_does_not_time_out() {
        let mut nav = Navigator::new(NavConfig::default());
        let start = Pose2::new(0.3, 0.5, 0.0);
        goal_across_the_room(&mut nav, start);
        // 1 cm/s: slow, but 5 cm every 5 s.
        for k in 0..3000 {
            let x = 0.3 + 0.01 * f64::from(k) * 0.02;
            nav.step(Pose2::new(x, 0.5, 0.0), 0.02);
        }
        assert!(nav.active(), "{:?}", nav.status());
    }
}
