//! The robot loop driven by hand: a test link, odometry fed step by step, a wall clock the
//! test moves. Nothing here waits on a thread or a timer, so every run is the same.

use super::behaviour::Behaviour;
use super::link::{Device, LinkEvent};
use super::navigation::Goal;
use super::robot_loop::RobotLoop;
use super::slam_worker::SlamResult;
use super::state::{MapSnapshot, Status};
use super::test_link::{Controls, TestLink};
use super::{ErrorKind, Reply, Request, RuntimeConfig, RuntimeError};
use mbot_firmware::protocol::{Message, MotorPwm, Pose2D, Twist2D};
use robot_core::geometry::{Point2, Pose2};
use robot_core::grid::OccupancyGrid;
use robot_core::scan::StampedPose;
use robot_core::slam::SlamMode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::oneshot;

/// A loop on a test link, with its streams and a hand-moved wall clock.
struct Rig {
    robot: RobotLoop,
    controls: Controls,
    status: tokio::sync::watch::Receiver<Status>,
    wall: Arc<Mutex<Instant>>,
    /// Robot time of the next odometry sample, µs.
    now_us: i64,
}

impl Rig {
    fn new() -> Self {
        let (link, controls) = TestLink::new();
        let wall = Arc::new(Mutex::new(Instant::now()));
        let clock = Arc::clone(&wall);
        let (robot, outputs) = RobotLoop::new(
            Box::new(link),
            RuntimeConfig::default(),
            &mbot_firmware::FirmwareConfig::default(),
            Box::new(move || *clock.lock().expect("the clock")),
        )
        .expect("the loop starts");
        Rig {
            robot,
            controls,
            status: outputs.streams.status,
            wall,
            now_us: 1_000_000,
        }
    }

    /// Sends a request and takes its answer.
    fn ask<T>(&mut self, make: impl FnOnce(Reply<T>) -> Request) -> Result<T, RuntimeError> {
        let (tx, mut rx) = oneshot::channel();
        self.robot.handle(make(tx));
        self.robot.publish_status(true);
        for answer in self.robot.answers.drain(..) {
            answer();
        }
        rx.try_recv().expect("the loop answered at once")
    }

    /// `ms` of robot and wall time, odometry at 200 Hz standing still.
    fn run_ms(&mut self, ms: i64) {
        for _ in 0..ms / 5 {
            self.now_us += 5_000;
            *self.wall.lock().expect("the clock") += Duration::from_millis(5);
            self.robot
                .event(LinkEvent::Telemetry(Message::Odometry(Pose2D {
                    utime: self.now_us,
                    ..Pose2D::default()
                })));
        }
    }

    /// What the loop sent since the last call.
    fn take_sent(&self) -> Vec<Message> {
        std::mem::take(&mut *self.controls.sent.lock().expect("the link"))
    }

    fn status(&mut self) -> Status {
        self.robot.publish_status(true);
        self.status.borrow().clone()
    }
}

fn is_motor_stop(m: &Message) -> bool {
    matches!(m, Message::MotorPwmCmd(MotorPwm { pwm, .. }) if *pwm == [0.0; 3])
}

fn velocities(sent: &[Message]) -> Vec<(f32, f32)> {
    sent.iter()
        .filter_map(|m| match m {
            Message::VelCmd(Twist2D { vx, wz, .. }) => Some((*vx, *wz)),
            _ => None,
        })
        .collect()
}

#[test]
fn teleop_drives_at_the_control_rate_until_the_deadman_then_stops_once() {
    let mut rig = Rig::new();
    rig.run_ms(100);
    rig.take_sent();
    rig.ask(|r| Request::Teleop(0.2, 0.0, r)).expect("teleop");
    assert_eq!(
        velocities(&rig.take_sent()),
        [(0.2, 0.0)],
        "not sent at once"
    );
    assert!(rig.status().teleop);
    // 0.4 s: within the 0.5 s deadman, one command every 20 ms control step.
    rig.run_ms(400);
    let driving = velocities(&rig.take_sent());
    assert!(
        (19..=21).contains(&driving.len()),
        "{} commands",
        driving.len()
    );
    assert!(driving.iter().all(|&v| v == (0.2, 0.0)));
    // The client goes quiet: one stop, then nothing.
    rig.run_ms(400);
    let after = velocities(&rig.take_sent());
    assert_eq!(after.last(), Some(&(0.0, 0.0)), "{after:?}");
    assert_eq!(after.iter().filter(|v| **v == (0.0, 0.0)).count(), 1);
    assert!(!rig.status().teleop);
    rig.run_ms(200);
    assert!(velocities(&rig.take_sent()).is_empty());
}

#[test]
fn the_estop_stops_the_motors_every_step_and_refuses_motion_until_released() {
    let mut rig = Rig::new();
    rig.run_ms(100);
    rig.ask(|r| Request::Teleop(0.2, 0.0, r)).expect("teleop");
    rig.ask(|r| Request::EStop(true, r)).expect("estop");
    assert!(rig.take_sent().iter().any(is_motor_stop));
    let status = rig.status();
    assert!(status.estop && !status.teleop);
    let refused = rig
        .ask(|r| Request::Teleop(0.2, 0.0, r))
        .expect_err("teleop during an estop");
    assert_eq!(
        (refused.kind, refused.code),
        (ErrorKind::Conflict, "estop_engaged")
    );
    let goal = Goal {
        position: Point2::new(1.0, 0.0),
        theta: None,
    };
    let refused = rig
        .ask(|r| Request::Goal(goal, r))
        .expect_err("a goal during an estop");
    assert_eq!(refused.code, "estop_engaged");
    assert_eq!(
        rig.ask(Request::ExplorationStart)
            .expect_err("exploration during an estop")
            .code,
        "estop_engaged"
    );
    rig.run_ms(100);
    let sent = rig.take_sent();
    assert_eq!(sent.iter().filter(|m| is_motor_stop(m)).count(), 5);
    assert!(velocities(&sent).is_empty(), "drove during the estop");
    rig.ask(|r| Request::EStop(false, r)).expect("release");
    assert_eq!(velocities(&rig.take_sent()), [(0.0, 0.0)]);
    rig.ask(|r| Request::Teleop(0.1, 0.0, r))
        .expect("teleop after the release");
}

#[test]
fn a_device_down_pauses_the_behaviour_with_a_reason_and_it_resumes_after() {
    let mut rig = Rig::new();
    rig.run_ms(100);
    rig.ask(|r| Request::Teleop(0.2, 0.0, r)).expect("teleop");
    rig.robot
        .event(LinkEvent::DeviceDown(Device::Lidar, "no rotations".into()));
    rig.take_sent();
    rig.run_ms(100);
    let sent = rig.take_sent();
    assert!(velocities(&sent).is_empty(), "drove while paused");
    assert_eq!(sent.iter().filter(|m| is_motor_stop(m)).count(), 5);
    assert_eq!(
        rig.status().paused.as_deref(),
        Some("lidar down: no rotations")
    );
    rig.robot.event(LinkEvent::DeviceUp(Device::Lidar));
    rig.ask(|r| Request::Teleop(0.2, 0.0, r)).expect("teleop");
    rig.take_sent();
    rig.run_ms(100);
    assert_eq!(velocities(&rig.take_sent()).len(), 5);
    assert_eq!(rig.status().paused, None);
}

#[test]
fn a_goal_before_any_map_is_a_conflict_and_starts_nothing() {
    let mut rig = Rig::new();
    let goal = Goal {
        position: Point2::new(1.0, 0.0),
        theta: None,
    };
    let refused = rig.ask(|r| Request::Goal(goal, r)).expect_err("no map yet");
    assert_eq!(
        (refused.kind, refused.code),
        (ErrorKind::Conflict, "no_map")
    );
    assert!(rig.robot.behaviour.is_none());
}

/// SLAM's answer for the scan ending at `time_us`: the robot at `pose` on a free 4 × 4 m map.
fn slam_result(time_us: i64, pose: Pose2) -> SlamResult {
    let cells = vec![-100i8; 80 * 80];
    let grid =
        OccupancyGrid::from_cells(80, 80, 0.05, Point2::new(-2.0, -2.0), cells).expect("a grid");
    SlamResult {
        estimate: StampedPose { time_us, pose },
        map: Arc::new(MapSnapshot {
            version: 1,
            epoch: 0,
            grid,
        }),
        n_eff: 100.0,
        particles: 100,
        update_ms: 5.0,
        mode: SlamMode::Full,
        dropped: 0,
        global: false,
    }
}

#[test]
fn a_slam_estimate_moves_the_pose_and_is_carried_forward() {
    let mut rig = Rig::new();
    rig.run_ms(100);
    let at = rig.now_us;
    rig.robot
        .slam_result(slam_result(at, Pose2::new(0.3, -0.2, 0.0)));
    rig.run_ms(100);
    let status = rig.status();
    assert!((status.pose.x - 0.3).abs() < 1e-6 && (status.pose.y + 0.2).abs() < 1e-6);
    assert_eq!(status.slam.scans, 1);
}

#[test]
fn a_goal_on_the_map_is_followed_and_teleop_takes_over_from_it() {
    let mut rig = Rig::new();
    rig.run_ms(100);
    rig.robot
        .slam_result(slam_result(rig.now_us, Pose2::default()));
    // The next control step builds the planner on the map.
    rig.run_ms(20);
    let goal = Goal {
        position: Point2::new(1.0, 0.0),
        theta: None,
    };
    let path = rig.ask(|r| Request::Goal(goal, r)).expect("a path");
    assert!(path.len() >= 2);
    assert!(matches!(rig.robot.behaviour, Some(Behaviour::Goal(_))));
    rig.take_sent();
    rig.run_ms(100);
    assert!(velocities(&rig.take_sent())
        .iter()
        .any(|&(vx, wz)| vx != 0.0 || wz != 0.0));
    rig.ask(|r| Request::Teleop(0.0, 0.5, r)).expect("teleop");
    let status = rig.status();
    assert!(status.teleop);
    assert_eq!(status.navigation.name(), "cancelled");
}

#[test]
fn exploration_stopped_or_replaced_stays_in_the_status_as_inactive() {
    let mut rig = Rig::new();
    rig.run_ms(100);
    rig.ask(Request::ExplorationStart).expect("exploration");
    let refused = rig.ask(Request::ExplorationStart).expect_err("twice");
    assert_eq!(refused.code, "already_exploring");
    let status = rig.status();
    assert!(status.exploration.active && status.exploration.state.is_some());
    rig.ask(|r| Request::Teleop(0.1, 0.0, r)).expect("teleop");
    let status = rig.status();
    assert!(!status.exploration.active && status.exploration.state.is_some());
    rig.ask(Request::ExplorationStart).expect("again");
    rig.ask(Request::ExplorationStop).expect("stop");
    assert!(!rig.status().exploration.active);
}

#[test]
fn odometry_out_of_order_does_not_step_the_control() {
    let mut rig = Rig::new();
    rig.run_ms(100);
    rig.ask(|r| Request::Teleop(0.2, 0.0, r)).expect("teleop");
    rig.take_sent();
    let stale = rig.now_us - 50_000;
    for _ in 0..10 {
        rig.robot
            .event(LinkEvent::Telemetry(Message::Odometry(Pose2D {
                utime: stale,
                ..Pose2D::default()
            })));
    }
    assert!(velocities(&rig.take_sent()).is_empty());
}

#[test]
fn a_shutdown_stops_the_motors_and_ends_the_loop() {
    let mut rig = Rig::new();
    let (tx, _rx) = oneshot::channel();
    assert!(rig.robot.handle(Request::Shutdown(tx)));
    assert!(rig.take_sent().iter().any(is_motor_stop));
}
