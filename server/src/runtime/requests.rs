//! What the robot loop does with each request from the API. Answers wait until the status
//! that shows their effect has been published.

use super::behaviour::{Behaviour, Exploration, GoalFollowing, Teleop};
use super::error::{ErrorKind, RuntimeError};
use super::navigation::Goal;
use super::robot_loop::RobotLoop;
use super::slam_worker::SlamCommand;
use super::state::PoseDto;
use super::{PidSettings, Reply, Request};
use mbot_firmware::protocol::Message;
use robot_core::control::BodyCommand;
use robot_core::slam::SlamMode;
use std::time::Duration;

impl RobotLoop {
    /// Handles one request; true when the loop must end.
    pub(super) fn handle(&mut self, request: Request) -> bool {
        match request {
            Request::Goal(goal, reply) => {
                let result = self.goal(goal);
                self.answer(reply, result);
            }
            Request::CancelGoal(reply) => {
                if self.nav.active() {
                    self.nav.cancel("user");
                    self.send_body(BodyCommand::ZERO);
                }
                self.publish_path();
                self.answer(reply, Ok(()));
            }
            Request::ExplorationStart(reply) => {
                let result = self.start_exploration();
                self.answer(reply, result);
            }
            Request::ExplorationStop(reply) => {
                if matches!(self.behaviour, Some(Behaviour::Exploration(_))) {
                    self.end_behaviour("stopped by the user");
                    self.nav.cancel("exploration stopped");
                    self.send_body(BodyCommand::ZERO);
                    self.publish_path();
                }
                self.answer(reply, Ok(()));
            }
            Request::Teleop(vx, wz, reply) => {
                let result = self.teleop(BodyCommand {
                    vx_mps: vx,
                    wz_radps: wz,
                });
                self.answer(reply, result);
            }
            Request::EStop(engage, reply) => {
                self.estop(engage);
                self.answer(reply, Ok(self.link.now_us()));
            }
            Request::SetPid(settings, reply) => {
                let result = self.set_pid(*settings);
                self.answer(reply, result);
            }
            Request::SlamMode(mode, reply) => {
                let result = if mode == SlamMode::MappingOnly && self.truth.is_empty() {
                    Err(RuntimeError::new(
                        ErrorKind::Conflict,
                        "no_ground_truth",
                        "mapping-only needs ground-truth poses, which this link does not have",
                    ))
                } else {
                    self.slam_commands([SlamCommand::SetMode(mode, None)])
                        .map(|()| self.set_slam_mode(mode))
                };
                self.answer(reply, result);
            }
            Request::SlamReset(reply) => {
                // An empty map to localize on would stay empty: a reset maps again.
                let result = if self.slam_mode == SlamMode::LocalizationOnly {
                    self.slam_commands([
                        SlamCommand::SetMode(SlamMode::Full, None),
                        SlamCommand::Reset,
                    ])
                    .map(|()| self.set_slam_mode(SlamMode::Full))
                } else {
                    self.slam_commands([SlamCommand::Reset])
                };
                if result.is_ok() {
                    tracing::info!("SLAM reset: mapping again on an empty map");
                }
                self.answer(reply, result);
            }
            Request::LoadMap(grid, reply) => {
                let mode = SlamMode::LocalizationOnly;
                let (w, h, r) = (grid.width(), grid.height(), grid.resolution_m());
                let result = self
                    .slam_commands([SlamCommand::SetMode(mode, Some(*grid))])
                    .map(|()| self.set_slam_mode(mode));
                if result.is_ok() {
                    tracing::info!("map loaded: {w} × {h} cells of {r} m, localizing on it");
                }
                self.answer(reply, result);
            }
            Request::Localize(pose, reply) => {
                let result = match pose {
                    Some(p) => self.slam_commands([SlamCommand::InitialPose(p)]).map(|()| {
                        tracing::info!("initial pose set: {p:?}");
                        self.fusion.set_pose(p)
                    }),
                    None => self.slam_commands([SlamCommand::Global]).map(|()| {
                        tracing::info!("global localization started");
                    }),
                };
                self.answer(reply, result);
            }
            Request::Shutdown(reply) => {
                self.stop_motors();
                self.answer(reply, Ok(()));
                return true;
            }
        }
        false
    }

    /// Answers a request once the status has been published.
    fn answer<T: Send + 'static>(&mut self, reply: Reply<T>, result: Result<T, RuntimeError>) {
        self.answers.push(Box::new(move || {
            let _ = reply.send(result);
        }));
    }

    /// Plans to `goal` and follows the path; a goal that cannot be planned changes nothing
    /// else.
    fn goal(&mut self, goal: Goal) -> Result<Vec<PoseDto>, RuntimeError> {
        self.safety.check_motion_request()?;
        let planned = self.nav.set_goal(goal, self.pose());
        self.publish_path();
        planned.map_err(RuntimeError::from)?;
        if !matches!(self.behaviour, Some(Behaviour::Goal(_))) {
            self.start_behaviour(Behaviour::Goal(GoalFollowing));
        }
        let path: Vec<PoseDto> = self.nav.path().iter().map(|p| PoseDto::from(*p)).collect();
        tracing::info!(
            "goal accepted: ({:.2}, {:.2}), a path of {} poses",
            goal.position.x,
            goal.position.y,
            path.len()
        );
        Ok(path)
    }

    fn start_exploration(&mut self) -> Result<(), RuntimeError> {
        self.safety.check_motion_request()?;
        if matches!(self.behaviour, Some(Behaviour::Exploration(_))) {
            return Err(RuntimeError::new(
                ErrorKind::Conflict,
                "already_exploring",
                "exploration is already running",
            ));
        }
        self.nav.cancel("exploration");
        let home = self.home.unwrap_or(self.start);
        let exploration = Exploration::new(
            self.config.exploration.clone(),
            home,
            self.config.frontier_period_s,
        );
        self.start_behaviour(Behaviour::Exploration(Box::new(exploration)));
        Ok(())
    }

    /// Drives `cmd` now and until the deadman, replacing a goal or an exploration.
    fn teleop(&mut self, cmd: BodyCommand) -> Result<(), RuntimeError> {
        self.safety.check_motion_request()?;
        let c = &self.config;
        if cmd.vx_mps.abs() > c.teleop_max_speed_mps || cmd.wz_radps.abs() > c.teleop_max_turn_radps
        {
            return Err(RuntimeError::new(
                ErrorKind::BadRequest,
                "out_of_range",
                format!(
                    "|vx| ≤ {} m/s and |wz| ≤ {} rad/s",
                    c.teleop_max_speed_mps, c.teleop_max_turn_radps
                ),
            ));
        }
        self.nav.cancel("teleop");
        self.publish_path();
        let now = self.wall_now();
        match &mut self.behaviour {
            Some(Behaviour::Teleop(t)) => t.update(cmd, now),
            _ => {
                let timeout = Duration::from_secs_f64(self.config.teleop_timeout_s);
                self.start_behaviour(Behaviour::Teleop(Teleop::new(cmd, now, timeout)));
            }
        }
        self.send_body(cmd);
        Ok(())
    }

    fn estop(&mut self, engage: bool) {
        if engage {
            self.safety.set_estop(true);
            self.end_behaviour("emergency stop");
            self.nav.cancel("estop");
            self.publish_path();
            self.stop_motors();
        } else if self.safety.set_estop(false) {
            // The first command after a release is a stop, through the normal loop.
            self.send_body(BodyCommand::ZERO);
        }
    }

    fn set_pid(&mut self, settings: PidSettings) -> Result<PidSettings, RuntimeError> {
        let stock = self.link.health().firmware == Some("stock");
        if stock && settings.firmware != self.pid.borrow().firmware {
            return Err(RuntimeError::new(
                ErrorKind::Conflict,
                "stock_firmware",
                "the stock firmware has no gain topics (its loop is open): only the path follower's settings can change",
            ));
        }
        settings.validate().map_err(|e| {
            RuntimeError::new(ErrorKind::BadRequest, "invalid_gains", e.to_string())
        })?;
        tracing::info!("gains changed: {settings:?}");
        self.link
            .send(Message::Gains(settings.firmware.to_message()));
        self.nav.set_motion(settings.motion.clone(), self.pose());
        self.pid.send_replace(settings.clone());
        Ok(settings)
    }

    /// Hands SLAM changes to make, or refuses them while its queue is full.
    fn slam_commands<const N: usize>(
        &mut self,
        commands: [SlamCommand; N],
    ) -> Result<(), RuntimeError> {
        self.slam.command(commands).map_err(|busy| {
            RuntimeError::new(ErrorKind::Unavailable, "slam_busy", busy.to_string())
        })
    }

    fn set_slam_mode(&mut self, mode: SlamMode) {
        self.slam_mode = mode;
        self.slam_status.mode = mode.name().into();
    }
}
