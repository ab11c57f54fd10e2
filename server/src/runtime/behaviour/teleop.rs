//! Teleop: a client's command, driven until the client goes quiet (the deadman).

use super::{Context, Step};
use robot_core::control::BodyCommand;
use std::time::{Duration, Instant};

/// The last command a client sent and when (wall time).
#[derive(Debug, Clone)]
pub struct Teleop {
    command: BodyCommand,
    at: Instant,
    timeout: Duration,
}

impl Teleop {
    /// `command`, received at `at`, stops `timeout` after the last command.
    pub fn new(command: BodyCommand, at: Instant, timeout: Duration) -> Self {
        Teleop {
            command,
            at,
            timeout,
        }
    }

    /// A newer command from the client.
    pub fn update(&mut self, command: BodyCommand, at: Instant) {
        self.command = command;
        self.at = at;
    }

    /// The command, or done once no command came for the timeout.
    pub fn step(&mut self, ctx: &Context<'_>) -> Step {
        if ctx.wall.saturating_duration_since(self.at) > self.timeout {
            return Step::Done(format!(
                "deadman: no command for {:.1} s",
                self.timeout.as_secs_f64()
            ));
        }
        Step::Drive(self.command)
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::with_context;
    use super::*;

    const FORWARD: BodyCommand = BodyCommand {
        vx_mps: 0.2,
        wz_radps: 0.1,
    };

    #[test]
    fn drives_the_command_until_the_deadman_expires() {
        let t0 = Instant::now();
        let mut teleop = Teleop::new(FORWARD, t0, Duration::from_millis(500));
        with_context(t0 + Duration::from_millis(499), |ctx| {
            assert_eq!(teleop.step(ctx), Step::Drive(FORWARD));
        });
        with_context(t0 + Duration::from_millis(501), |ctx| {
            assert!(matches!(teleop.step(ctx), Step::Done(why) if why.contains("deadman")));
        });
    }

    #[test]
    fn a_new_command_restarts_the_deadman() {
        let t0 = Instant::now();
        let mut teleop = Teleop::new(FORWARD, t0, Duration::from_millis(500));
        let turn = BodyCommand {
            vx_mps: 0.0,
            wz_radps: 1.0,
        };
        teleop.update(turn, t0 + Duration::from_millis(400));
        with_context(t0 + Duration::from_millis(800), |ctx| {
            assert_eq!(teleop.step(ctx), Step::Drive(turn));
        });
    }

    #[test]
    fn a_clock_behind_the_command_does_not_stop_it() {
        let t0 = Instant::now() + Duration::from_secs(1);
        let mut teleop = Teleop::new(FORWARD, t0, Duration::from_millis(500));
        with_context(t0 - Duration::from_millis(100), |ctx| {
            assert_eq!(teleop.step(ctx), Step::Drive(FORWARD));
        });
    }
}
