//! The robot loop, on its own thread: read the link, fuse the pose, ask the active behaviour
//! for a command, pass it through the safety gate, send it. Requests from the API are handled
//! between link events (`requests.rs`), and the status is published from here (`status.rs`).

use super::behaviour::{Behaviour, Context, Exploration, Step};
use super::link::{Link, LinkEvent};
use super::navigation::Navigator;
use super::safety::SafetyGate;
use super::slam_worker::{SlamResult, SlamWorker};
use super::state::{
    self, MapSnapshot, PoseDto, PoseUpdate, Publishers, SlamStatus, Streams, TelemetrySample,
};
use super::status::StatusReport;
use super::{wall_us, FirmwareGains, PidSettings, Request, RuntimeConfig};
use mbot_firmware::protocol::{Message, MotorPwm, Twist2D};
use mbot_firmware::FirmwareConfig;
use robot_core::control::BodyCommand;
use robot_core::geometry::{Point2, Pose2};
use robot_core::grid::OccupancyGrid;
use robot_core::localization::{PoseFusion, PoseHistory};
use robot_core::scan::LidarScan;
use robot_core::slam::SlamMode;
use std::collections::VecDeque;
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// Wall time, injectable: the teleop deadman is measured on it.
pub(super) type Clock = Box<dyn Fn() -> Instant + Send>;

/// Telemetry samples kept for clients that read the stream less often than the loop writes it:
/// about 2 s of the firmware's 220 Hz.
pub(super) const TELEMETRY_KEPT: usize = 500;
/// Odometry and truth kept for SLAM, robot time, s.
const HISTORY_S: f64 = 5.0;
/// Timesync twice a second: the firmware stops after a second without one.
const TIMESYNC_PERIOD_US: i64 = 500_000;
/// How far (robot time) a simulated robot may drive past a scan SLAM is still working on: about
/// what an update takes on a Pi, so that a simulation's outcome does not depend on how busy the
/// machine running it is.
const SLAM_LAG_US: i64 = 100_000;
/// Scans waiting for odometry to cover their last beam; older ones are dropped.
pub(super) const PENDING_SCANS: usize = 2;

/// How the robot loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum LoopEnd {
    /// It was asked to.
    Shutdown,
    /// The link's events ended: nothing tells the loop where the robot is any more.
    LinkClosed,
}

/// When the loop last did its periodic work, robot time, µs.
#[derive(Debug, Default)]
struct Timing {
    last_sync_us: Option<i64>,
    next_control_us: Option<i64>,
    last_control_us: Option<i64>,
}

/// What a new loop publishes, for its [`super::Runtime`].
pub(super) struct Outputs {
    pub(super) streams: Streams,
    pub(super) pid: watch::Receiver<PidSettings>,
    pub(super) slam_results: Receiver<SlamResult>,
}

/// The robot loop's state.
pub(super) struct RobotLoop {
    pub(super) config: RuntimeConfig,
    pub(super) link: Box<dyn Link>,
    clock: Clock,
    pub(super) slam: SlamWorker,
    pub(super) slam_mode: SlamMode,
    pub(super) slam_status: SlamStatus,
    pub(super) latest_map: Option<Arc<MapSnapshot>>,
    pub(super) pending_scans: VecDeque<LidarScan>,
    pub(super) fusion: PoseFusion,
    pub(super) truth: PoseHistory,
    /// Where the robot started, and the first SLAM pose: exploration's home.
    pub(super) start: Pose2,
    pub(super) home: Option<Pose2>,
    pub(super) nav: Navigator,
    pub(super) behaviour: Option<Behaviour>,
    /// The last exploration once it ended: the status keeps showing it.
    pub(super) explored: Option<Box<Exploration>>,
    pub(super) safety: SafetyGate,
    timing: Timing,
    /// The last few seconds of loop telemetry; clients take the samples newer than the last
    /// one they saw.
    pub(super) telemetry: VecDeque<TelemetrySample>,
    pub(super) telemetry_seq: u64,
    pub(super) publishers: Arc<Publishers>,
    pub(super) pid: watch::Sender<PidSettings>,
    /// Answers to requests, sent once the status shows their effect.
    pub(super) answers: Vec<Box<dyn FnOnce() + Send>>,
    pub(super) report: StatusReport,
}

impl RobotLoop {
    /// The loop's state on `link`, with SLAM started on an empty map around the link's
    /// initial pose, and what it publishes.
    pub(super) fn new(
        link: Box<dyn Link>,
        config: RuntimeConfig,
        firmware: &FirmwareConfig,
        clock: Clock,
    ) -> anyhow::Result<(Self, Outputs)> {
        let start = link.initial_pose();
        let half = config.map_size_m / 2.0;
        let grid = OccupancyGrid::around(
            [
                Point2::new(start.x - half, start.y - half),
                Point2::new(start.x + half, start.y + half),
            ],
            0.0,
            config.map_resolution_m,
        )?;
        let (publishers, streams) = state::channels(MapSnapshot {
            version: 0,
            epoch: 0,
            grid: grid.clone(),
        });
        let publishers = Arc::new(publishers);
        let pid = PidSettings {
            firmware: FirmwareGains::of(
                &firmware.controller,
                (firmware.watchdog.cmd_timeout_us / 1000) as u32,
            ),
            motion: config.navigation.motion.clone(),
        };
        let (pid_tx, pid_rx) = watch::channel(pid);
        let (slam_tx, slam_results) = channel();
        let slam = SlamWorker::start(
            config.slam_mode,
            config.slam.clone(),
            grid,
            start,
            Arc::clone(&publishers),
            slam_tx,
        );
        let slam_mode = config.slam_mode;
        let robot = RobotLoop {
            nav: Navigator::new(config.navigation.clone()),
            config,
            link,
            clock,
            slam,
            slam_mode,
            slam_status: SlamStatus {
                mode: slam_mode.name().into(),
                ..SlamStatus::default()
            },
            latest_map: None,
            pending_scans: VecDeque::new(),
            fusion: PoseFusion::new(start, HISTORY_S),
            truth: PoseHistory::new(HISTORY_S),
            start,
            home: None,
            behaviour: None,
            explored: None,
            safety: SafetyGate::default(),
            timing: Timing::default(),
            telemetry: VecDeque::new(),
            telemetry_seq: 0,
            publishers,
            pid: pid_tx,
            answers: Vec::new(),
            report: StatusReport::default(),
        };
        let outputs = Outputs {
            streams,
            pid: pid_rx,
            slam_results,
        };
        Ok((robot, outputs))
    }

    /// Runs until a shutdown request or the end of the link's events.
    pub(super) fn run(
        &mut self,
        events: Receiver<LinkEvent>,
        requests: Receiver<Request>,
        slam_results: Receiver<SlamResult>,
    ) -> LoopEnd {
        loop {
            if self.handle_requests(&requests) {
                return LoopEnd::Shutdown;
            }
            self.timesync();
            match events.recv_timeout(Duration::from_millis(5)) {
                Ok(event) => {
                    self.event(event);
                    // Take what else is waiting, but come back for requests regularly.
                    for _ in 0..64 {
                        match events.try_recv() {
                            Ok(e) => self.event(e),
                            Err(_) => break,
                        }
                    }
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return LoopEnd::LinkClosed,
            }
            let pace = self.pace_until_us();
            while let Ok(result) = slam_results.try_recv() {
                self.slam_result(result);
            }
            self.link.pace(pace);
            self.publish_status(false);
        }
    }

    /// Handles the requests waiting; true when the loop must end.
    pub(super) fn handle_requests(&mut self, requests: &Receiver<Request>) -> bool {
        let (mut handled, mut last) = (false, false);
        while let Ok(request) = requests.try_recv() {
            handled = true;
            last = self.handle(request);
            if last {
                break;
            }
        }
        if handled {
            // A client that reads the status after its answer sees the request's effect.
            self.publish_status(true);
            for answer in self.answers.drain(..) {
                answer();
            }
        }
        last
    }

    fn timesync(&mut self) {
        let now = self.link.now_us();
        if self
            .timing
            .last_sync_us
            .is_none_or(|t| now - t >= TIMESYNC_PERIOD_US || now < t)
        {
            self.link.send(Message::Timesync { utime: now });
            self.timing.last_sync_us = Some(now);
        }
    }

    /// How far the robot may run before this loop has caught up: two control periods past the
    /// last control step and, while SLAM is busy, [`SLAM_LAG_US`] past its scan. Taken before
    /// reading SLAM's results, since a scan counts as finished once its result is sent.
    fn pace_until_us(&self) -> i64 {
        let period_us = (self.config.control_period_s * 1e6) as i64;
        let control = self
            .timing
            .last_control_us
            .map_or(i64::MAX, |t| t.saturating_add(2 * period_us));
        let slam = self
            .slam
            .pending_through_us()
            .map_or(i64::MAX, |t| t.saturating_add(SLAM_LAG_US));
        control.min(slam)
    }

    /// Raw zero duty: immediate, not through the firmware's deceleration limit.
    pub(super) fn stop_motors(&mut self) {
        self.link.send(Message::MotorPwmCmd(MotorPwm {
            utime: self.link.now_us(),
            pwm: [0.0; 3],
        }));
    }

    pub(super) fn send_body(&mut self, cmd: BodyCommand) {
        self.link.send(Message::VelCmd(Twist2D {
            utime: self.link.now_us(),
            vx: cmd.vx_mps as f32,
            vy: 0.0,
            wz: cmd.wz_radps as f32,
        }));
    }

    /// SLAM's estimate carried forward by odometry since.
    pub(super) fn pose(&self) -> Pose2 {
        self.fusion.pose()
    }

    /// Wall time now.
    pub(super) fn wall_now(&self) -> Instant {
        (self.clock)()
    }

    /// Makes `behaviour` the active one.
    pub(super) fn start_behaviour(&mut self, behaviour: Behaviour) {
        let name = behaviour.name();
        self.end_behaviour(&format!("{name} started"));
        tracing::info!("{name} started");
        self.behaviour = Some(behaviour);
    }

    /// Ends the active behaviour, if any, and says why.
    pub(super) fn end_behaviour(&mut self, why: &str) {
        if let Some(behaviour) = self.behaviour.take() {
            tracing::info!("{} ended: {why}", behaviour.name());
            if let Behaviour::Exploration(e) = behaviour {
                self.explored = Some(e);
            }
        }
    }

    /// A control step when one is due at `now_us` (robot time).
    pub(super) fn maybe_control(&mut self, now_us: i64) {
        let period_us = (self.config.control_period_s * 1e6) as i64;
        let next = *self.timing.next_control_us.get_or_insert(now_us);
        if now_us < next {
            return;
        }
        self.timing.next_control_us =
            Some(next + period_us * ((now_us - next) / period_us.max(1) + 1));
        let dt_s = self
            .timing
            .last_control_us
            .map_or(self.config.control_period_s, |t| (now_us - t) as f64 * 1e-6);
        self.timing.last_control_us = Some(now_us);
        self.control(now_us, dt_s);
    }

    /// One control step: the behaviour's command through the safety gate.
    fn control(&mut self, now_us: i64, dt_s: f64) {
        let pose = self.pose();
        if let Some(map) = &self.latest_map {
            self.nav.refresh_map(map, now_us, pose);
        }
        if !self.safety.is_open() {
            self.stop_motors();
        } else if let Some(behaviour) = &mut self.behaviour {
            let mut ctx = Context {
                now_us,
                wall: (self.clock)(),
                dt_s,
                pose,
                map: self.latest_map.as_ref(),
                nav: &mut self.nav,
            };
            match behaviour.step(&mut ctx) {
                Step::Drive(cmd) => self.send_body(cmd),
                Step::Hold => {}
                Step::Done(why) => {
                    self.send_body(BodyCommand::ZERO);
                    self.end_behaviour(&why);
                }
            }
        }
        if let Some(Behaviour::Exploration(e)) = &mut self.behaviour {
            if let Some(frontiers) = e.take_frontiers() {
                self.publishers.frontiers.send_replace(Arc::new(frontiers));
            }
        }
        self.publish_path();
        self.report.control_steps += 1;
        let odometry = self
            .fusion
            .odometry()
            .last()
            .map_or(Pose2::default(), |o| o.pose);
        self.publishers.pose.send_replace(PoseUpdate {
            time_us: now_us,
            pose: pose.into(),
            odometry: odometry.into(),
            truth: self.truth.last().map(|t| PoseDto::from(t.pose)),
            published_us: wall_us(),
        });
        self.publishers
            .telemetry
            .send_replace(Arc::new(self.telemetry.iter().copied().collect()));
    }

    pub(super) fn publish_path(&mut self) {
        if self.nav.take_path_changed() {
            let path = self.nav.path().iter().map(|p| PoseDto::from(*p)).collect();
            self.publishers.path.send_replace(Arc::new(path));
        }
    }

    /// After the loop failed: the motors stopped and the failure in the status, as far as the
    /// loop's state still allows.
    pub(super) fn fail(&mut self, why: &str) {
        tracing::error!("{why}; stopping the motors");
        let stopped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            self.stop_motors();
        }));
        if stopped.is_err() {
            tracing::error!("the stop could not be sent");
        }
        self.report.failure = Some(why.to_string());
        let published = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            self.publish_status(true);
        }));
        if published.is_err() {
            let mut status = self.publishers.status.borrow().clone();
            status.failure = self.report.failure.clone();
            self.publishers.status.send_replace(status);
        }
    }
}
