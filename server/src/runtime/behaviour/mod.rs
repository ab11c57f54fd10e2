//! What drives the robot: one behaviour at a time. Teleop, a goal and exploration are
//! behaviours (the warehouse task is the next). Every control step the robot loop asks the
//! active one for a command, and only when the safety gate is open; a behaviour never talks to
//! the link, so it can be tested with a map, a pose and a clock.
//!
//! To add one: a file here with a struct and its `step`, a variant of [`Behaviour`], and the
//! request that starts it in `requests.rs`.

mod exploration;
mod goal;
mod teleop;

pub use exploration::Exploration;
pub use goal::GoalFollowing;
pub use teleop::Teleop;

use super::navigation::Navigator;
use super::state::MapSnapshot;
use robot_core::control::BodyCommand;
use robot_core::geometry::Pose2;
use std::sync::Arc;
use std::time::Instant;

/// What a behaviour sees of the robot in one control step.
pub struct Context<'a> {
    /// Robot time, µs.
    pub now_us: i64,
    /// Wall time: the teleop deadman is about the client, not the robot.
    pub wall: Instant,
    /// Robot time since the last control step, s.
    pub dt_s: f64,
    /// The fused pose.
    pub pose: Pose2,
    /// SLAM's newest map, once there is one.
    pub map: Option<&'a Arc<MapSnapshot>>,
    /// Plans and follows paths for the behaviours that go somewhere.
    pub nav: &'a mut Navigator,
}

/// A behaviour's answer for one control step.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// Send this command.
    Drive(BodyCommand),
    /// Send nothing this step (the firmware keeps the last command until its watchdog).
    Hold,
    /// Finished, and why: the loop sends one stop and drops the behaviour.
    Done(String),
}

/// The active behaviour.
pub enum Behaviour {
    /// Driven from a client, with a deadman.
    Teleop(Teleop),
    /// Following a path to a goal.
    Goal(GoalFollowing),
    /// Frontier exploration, then the way home (boxed: the explorer is large).
    Exploration(Box<Exploration>),
}

impl Behaviour {
    /// Its name in logs.
    pub fn name(&self) -> &'static str {
        match self {
            Behaviour::Teleop(_) => "teleop",
            Behaviour::Goal(_) => "goal",
            Behaviour::Exploration(_) => "exploration",
        }
    }

    /// One control step.
    pub fn step(&mut self, ctx: &mut Context<'_>) -> Step {
        match self {
            Behaviour::Teleop(b) => b.step(ctx),
            Behaviour::Goal(b) => b.step(ctx),
            Behaviour::Exploration(b) => b.step(ctx),
        }
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::runtime::navigation::NavConfig;
    use robot_core::geometry::Point2;
    use robot_core::grid::OccupancyGrid;

    /// A 3 × 1 m corridor at 5 cm, walled above, below and on the left, known free for its
    /// first 2 m and unknown beyond (a frontier at x = 2 m).
    pub fn room() -> Arc<MapSnapshot> {
        let (w, h, res) = (60usize, 20usize, 0.05);
        let mut cells = vec![0i8; w * h];
        for y in 0..h {
            for x in 0..w {
                let wall = y == 0 || y == h - 1 || x == 0;
                cells[y * w + x] = match (wall, x < 40) {
                    (true, _) => 100,
                    (false, true) => -100,
                    (false, false) => 0,
                };
            }
        }
        let grid = OccupancyGrid::from_cells(w, h, res, Point2::default(), cells).expect("grid");
        Arc::new(MapSnapshot {
            version: 1,
            epoch: 0,
            grid,
        })
    }

    /// What a behaviour under test sees: a navigator, a pose, a map, robot and wall time that
    /// advance 20 ms a step.
    pub struct TestContext {
        pub nav: Navigator,
        pub pose: Pose2,
        pub map: Option<Arc<MapSnapshot>>,
        pub now_us: i64,
        pub wall: Instant,
    }

    impl TestContext {
        pub fn new(map: Arc<MapSnapshot>) -> Self {
            TestContext {
                map: Some(map),
                ..TestContext::without_map()
            }
        }

        pub fn without_map() -> Self {
            TestContext {
                nav: Navigator::new(NavConfig::default()),
                pose: Pose2::default(),
                map: None,
                now_us: 0,
                wall: Instant::now(),
            }
        }

        /// Builds the navigator's planner on the map, as the loop does every step.
        pub fn use_map(&mut self) {
            if let Some(map) = &self.map {
                self.nav.use_map(map, self.now_us, self.pose);
            }
        }

        /// One control step of `f`, then the clocks advance.
        pub fn step(&mut self, f: impl FnOnce(&mut Context<'_>) -> Step) -> Step {
            let mut ctx = Context {
                now_us: self.now_us,
                wall: self.wall,
                dt_s: 0.02,
                pose: self.pose,
                map: self.map.as_ref(),
                nav: &mut self.nav,
            };
            let step = f(&mut ctx);
            self.now_us += 20_000;
            self.wall += std::time::Duration::from_millis(20);
            step
        }
    }

    /// Runs `f` on a context with no map at wall time `wall`.
    pub fn with_context(wall: Instant, f: impl FnOnce(&mut Context<'_>)) {
        let mut t = TestContext::without_map();
        t.wall = wall;
        t.step(|ctx| {
            f(ctx);
            Step::Hold
        });
    }
}
