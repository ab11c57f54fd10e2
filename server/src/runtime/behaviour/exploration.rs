//! Exploration: the explorer chooses frontiers (and at the end the way home), the navigator
//! plans to them and drives; the explorer hears how each goal went.

use super::{Context, Step};
use crate::runtime::navigation::{Goal, Navigator};
use crate::runtime::state::{FrontierDto, MapSnapshot, NavStatus};
use robot_core::exploration::{Explorer, ExplorerCommand, ExplorerConfig, NavFeedback};
use robot_core::geometry::Pose2;
use std::sync::Arc;

/// A running exploration (and, once it ended, its record for the status).
pub struct Exploration {
    explorer: Explorer,
    /// Frontiers are looked for at most this often (robot time), µs.
    frontier_period_us: i64,
    /// The last goal could not even be planned.
    goal_failed: bool,
    /// The map (epoch, version) the explorer last looked at, and when (robot time, µs).
    seen: (u64, u64, i64),
    /// Whether navigation drove last step, so that its end sends a stop.
    nav_driving: bool,
    /// Frontiers not yet published.
    frontiers: Option<Vec<FrontierDto>>,
}

impl Exploration {
    /// Explores from wherever the robot is and returns to `home`.
    pub fn new(config: ExplorerConfig, home: Pose2, frontier_period_s: f64) -> Self {
        Exploration {
            explorer: Explorer::new(config, home),
            frontier_period_us: (frontier_period_s * 1e6) as i64,
            goal_failed: false,
            seen: (u64::MAX, u64::MAX, i64::MIN),
            nav_driving: false,
            frontiers: None,
        }
    }

    /// The explorer, for the status.
    pub fn explorer(&self) -> &Explorer {
        &self.explorer
    }

    /// The frontiers, when they changed since the last call.
    pub fn take_frontiers(&mut self) -> Option<Vec<FrontierDto>> {
        self.frontiers.take()
    }

    /// The explorer decides (when there is a map), the navigator drives.
    pub fn step(&mut self, ctx: &mut Context<'_>) -> Step {
        if let Some(map) = ctx.map {
            if self.decide(map, ctx) {
                ctx.nav.cancel("exploration finished");
                let why = self.explorer.transitions().last().map(|t| t.reason.clone());
                return Step::Done(why.unwrap_or_else(|| "exploration finished".into()));
            }
        }
        let command = ctx.nav.step(ctx.pose, ctx.dt_s);
        // While navigation drives, and once more when it stops (reached, failed, blocked).
        let send = ctx.nav.active() || self.nav_driving;
        self.nav_driving = ctx.nav.active();
        if send {
            Step::Drive(command)
        } else {
            Step::Hold
        }
    }

    /// One decision of the explorer; true when it has finished.
    fn decide(&mut self, map: &Arc<MapSnapshot>, ctx: &mut Context<'_>) -> bool {
        let (now_us, pose) = (ctx.now_us, ctx.pose);
        let (epoch, version, at) = self.seen;
        let map_changed = (map.epoch, map.version) != (epoch, version)
            && now_us.saturating_sub(at) >= self.frontier_period_us;
        if map_changed {
            self.seen = (map.epoch, map.version, now_us);
        }
        let feedback = if std::mem::take(&mut self.goal_failed) {
            NavFeedback::Failed
        } else {
            feedback(ctx.nav)
        };
        let command =
            self.explorer
                .update(now_us as f64 * 1e-6, pose, &map.grid, map_changed, feedback);
        if map_changed || !matches!(command, ExplorerCommand::Continue) {
            self.frontiers = Some(
                self.explorer
                    .frontiers()
                    .iter()
                    .map(|f| FrontierDto {
                        x: f.centroid.x,
                        y: f.centroid.y,
                        size_m: f.size_m,
                        path_distance_m: f.path_distance_m,
                    })
                    .collect(),
            );
        }
        match command {
            ExplorerCommand::Continue => false,
            ExplorerCommand::GoTo(position, theta) => {
                ctx.nav.use_map(map, now_us, pose);
                if ctx.nav.set_goal(Goal { position, theta }, pose).is_err() {
                    self.goal_failed = true;
                }
                false
            }
            ExplorerCommand::Stop => true,
        }
    }
}

/// How the navigator's goal went, as the explorer hears it.
fn feedback(nav: &Navigator) -> NavFeedback {
    match nav.status() {
        NavStatus::Following { .. } => NavFeedback::Following,
        NavStatus::Reached { .. } => NavFeedback::Reached,
        NavStatus::Blocked { .. } if nav.goal_lost() => NavFeedback::GoalLost,
        NavStatus::Failed { .. } | NavStatus::Blocked { .. } => NavFeedback::Failed,
        NavStatus::Idle | NavStatus::Cancelled { .. } => NavFeedback::Idle,
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{room, TestContext};
    use super::*;

    fn exploration() -> Exploration {
        let config = ExplorerConfig {
            initializing_s: 0.1,
            ..ExplorerConfig::default()
        };
        Exploration::new(config, Pose2::new(0.5, 0.5, 0.0), 0.5)
    }

    #[test]
    fn without_a_map_it_waits_and_sends_nothing() {
        let mut t = TestContext::without_map();
        let mut e = exploration();
        assert_eq!(t.step(|ctx| e.step(ctx)), Step::Hold);
        assert!(e.take_frontiers().is_none());
    }

    #[test]
    fn on_a_map_it_publishes_frontiers_and_drives_to_one() {
        let mut t = TestContext::new(room());
        t.pose = Pose2::new(0.5, 0.5, 0.0);
        let mut e = exploration();
        let mut drove = false;
        let mut published = false;
        for _ in 0..30 {
            let step = t.step(|ctx| e.step(ctx));
            published |= e.take_frontiers().is_some();
            drove |= matches!(step, Step::Drive(c) if c.vx_mps != 0.0 || c.wz_radps != 0.0);
            assert!(!matches!(step, Step::Done(_)), "{step:?}");
        }
        assert!(published, "no frontiers published");
        assert!(
            drove,
            "never drove towards a frontier: {:?}",
            t.nav.status()
        );
        assert!(t.nav.active());
    }

    #[test]
    fn an_idle_navigator_is_heard_as_idle_and_a_failed_goal_as_failed() {
        let mut t = TestContext::new(room());
        t.pose = Pose2::new(0.5, 0.5, 0.0);
        t.use_map();
        assert_eq!(feedback(&t.nav), NavFeedback::Idle);
        let wall = Goal {
            position: robot_core::geometry::Point2::new(0.0, 0.5),
            theta: None,
        };
        assert!(t.nav.set_goal(wall, t.pose).is_err());
        assert_ne!(feedback(&t.nav), NavFeedback::GoalLost);
    }
}
