//! Goal navigation: the navigator follows its path to the goal the user set, and the
//! behaviour ends when the navigator stops following (reached, failed, blocked, cancelled).

use super::{Context, Step};

/// Following the navigator's path.
#[derive(Debug, Clone, Default)]
pub struct GoalFollowing;

impl GoalFollowing {
    /// The navigator's command while it follows; done with its status once it stops.
    pub fn step(&mut self, ctx: &mut Context<'_>) -> Step {
        if ctx.nav.active() {
            let command = ctx.nav.step(ctx.pose, ctx.dt_s);
            if ctx.nav.active() {
                return Step::Drive(command);
            }
        }
        Step::Done(format!("navigation {}", ctx.nav.status().name()))
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{room, TestContext};
    use super::*;
    use crate::runtime::navigation::Goal;
    use robot_core::geometry::{Point2, Pose2};

    fn goal(x: f64, y: f64) -> Goal {
        Goal {
            position: Point2::new(x, y),
            theta: None,
        }
    }

    #[test]
    fn drives_towards_the_goal_and_ends_when_it_is_reached() {
        let mut t = TestContext::new(room());
        t.pose = Pose2::new(0.5, 0.5, 0.0);
        t.use_map();
        t.nav.set_goal(goal(1.5, 0.5), t.pose).expect("a path");
        let mut following = GoalFollowing;
        let Step::Drive(first) = t.step(|ctx| following.step(ctx)) else {
            panic!("no command");
        };
        assert!(first.vx_mps > 0.0, "{first:?}");
        // The robot arrives.
        t.pose = Pose2::new(1.5, 0.5, 0.0);
        let mut last = Step::Hold;
        for _ in 0..50 {
            last = t.step(|ctx| following.step(ctx));
            if matches!(last, Step::Done(_)) {
                break;
            }
        }
        assert!(
            matches!(&last, Step::Done(why) if why.contains("reached")),
            "{last:?}"
        );
    }

    #[test]
    fn a_cancelled_goal_ends_the_behaviour() {
        let mut t = TestContext::new(room());
        t.pose = Pose2::new(0.5, 0.5, 0.0);
        t.use_map();
        t.nav.set_goal(goal(1.5, 0.5), t.pose).expect("a path");
        t.nav.cancel("user");
        let step = t.step(|ctx| GoalFollowing.step(ctx));
        assert!(
            matches!(&step, Step::Done(why) if why.contains("cancelled")),
            "{step:?}"
        );
    }
}
