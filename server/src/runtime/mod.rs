//! The autonomy runtime: one thread runs the robot loop (telemetry in, pose fusion, navigation,
//! teleop and the emergency stop, commands out at the control rate), SLAM runs on its own
//! thread, the link on its own. The API talks to it through requests and reads its streams.

pub mod camera;
mod config;
mod error;
pub mod link;
pub mod navigation;
pub mod perception;
pub mod serial_link;
pub mod sim_link;
pub mod slam_worker;
pub mod state;
#[cfg(test)]
pub mod test_link;

pub use config::{FirmwareGains, InvalidSetting, PidSettings, RuntimeConfig};
pub use error::{ErrorKind, RuntimeError};
use link::{Link, LinkEvent};
use mbot_firmware::control::ControllerConfig;
use mbot_firmware::protocol::{Message, MotorPwm, Twist2D};
use navigation::{Goal, Navigator};
use robot_core::control::BodyCommand;
use robot_core::exploration::{Explorer, ExplorerCommand, NavFeedback};
use robot_core::geometry::{Point2, Pose2};
use robot_core::grid::{is_free, OccupancyGrid};
use robot_core::scan::{pose_at, StampedPose};
use robot_core::slam::SlamMode;
use slam_worker::{SlamCommand, SlamJob, SlamResult, SlamWorker};
use state::{
    MapSnapshot, PoseDto, PoseUpdate, Publishers, ScanUpdate, SlamStatus, Status, Streams,
    TelemetrySample,
};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tokio::sync::{oneshot, watch};

type Reply<T> = oneshot::Sender<Result<T, RuntimeError>>;

/// What the API asks of the runtime.
pub enum Request {
    /// Plan to a goal and follow it; replies with the path.
    Goal(Goal, Reply<Vec<PoseDto>>),
    /// Cancel the goal.
    CancelGoal(Reply<()>),
    /// Start frontier exploration from the current pose.
    ExplorationStart(Reply<()>),
    /// Stop exploring (and driving).
    ExplorationStop(Reply<()>),
    /// Drive directly (vx m/s, wz rad/s), for the teleop timeout.
    Teleop(f64, f64, Reply<()>),
    /// Engage (true) or release the emergency stop; replies with the robot time it was sent.
    EStop(bool, Reply<i64>),
    /// New gains.
    SetPid(Box<PidSettings>, Reply<PidSettings>),
    /// Switch SLAM's mode.
    SlamMode(SlamMode, Reply<()>),
    /// Start SLAM over with an empty map.
    SlamReset(Reply<()>),
    /// Replace the map (and localize on it).
    LoadMap(Box<OccupancyGrid>, Reply<()>),
    /// Set the pose (`Some`) or start global localization.
    Localize(Option<Pose2>, Reply<()>),
    /// Stop the motors and end the loop.
    Shutdown(Reply<()>),
}

/// The API's handle on the running runtime.
pub struct Runtime {
    requests: Sender<Request>,
    /// The streams.
    pub streams: Streams,
    /// The gains in force.
    pub pid: watch::Receiver<PidSettings>,
    /// Why the robot loop failed, once it has.
    failure: watch::Receiver<Option<String>>,
    thread: std::sync::Mutex<Option<JoinHandle<()>>>,
}

/// How the robot loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LoopEnd {
    /// It was asked to.
    Shutdown,
    /// The link's events ended: nothing tells the loop where the robot is any more.
    LinkClosed,
}

/// A panic's message, as far as it has one.
fn panic_text(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}

impl Runtime {
    /// Starts the runtime on `link`.
    pub fn start(
        mut link: Box<dyn Link>,
        config: RuntimeConfig,
        firmware: &mbot_firmware::FirmwareConfig,
    ) -> anyhow::Result<Self> {
        let events = link
            .events()
            .ok_or_else(|| anyhow::anyhow!("the link's events were already taken"))?;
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
        let (req_tx, req_rx) = channel();
        let (slam_tx, slam_rx) = channel();
        let slam = SlamWorker::start(
            config.slam_mode,
            config.slam.clone(),
            grid,
            start,
            Arc::clone(&publishers),
            slam_tx,
        );
        let mut robot = RobotLoop {
            answers: Vec::new(),
            nav: Navigator::new(config.navigation.clone()),
            config,
            link,
            slam,
            slam_mode: SlamMode::Full,
            publishers,
            pid: pid_tx,
            odometry: Vec::new(),
            truth: Vec::new(),
            pending_scans: Vec::new(),
            anchor: None,
            start,
            latest_map: None,
            slam_status: SlamStatus::default(),
            estop: false,
            down: Vec::new(),
            teleop: None,
            last_sync_us: None,
            next_control_us: None,
            last_control_us: None,
            telemetry: std::collections::VecDeque::new(),
            telemetry_seq: 0,
            nav_driving: false,
            explorer: None,
            exploring: false,
            explore_goal_failed: false,
            explore_seen: (u64::MAX, u64::MAX, i64::MIN),
            home: None,
            control_steps: 0,
            map_measures: None,
            rate_mark: (Instant::now(), 0, 0.0),
            last_status: Instant::now(),
            failure: None,
        };
        robot.slam_mode = robot.config.slam_mode;
        robot.slam_status.mode = robot.slam_mode.name().into();
        let (failure_tx, failure_rx) = watch::channel(None);
        let thread = std::thread::Builder::new()
            .name("robot".into())
            .spawn(move || {
                let ended = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    robot.run(events, req_rx, slam_rx)
                }));
                let failure = match ended {
                    Ok(LoopEnd::Shutdown) => return,
                    Ok(LoopEnd::LinkClosed) => "the link to the robot closed".to_string(),
                    Err(panic) => format!("the robot loop panicked: {}", panic_text(&*panic)),
                };
                robot.fail(&failure);
                let _ = failure_tx.send(Some(failure));
            })?;
        Ok(Runtime {
            requests: req_tx,
            streams,
            pid: pid_rx,
            failure: failure_rx,
            thread: std::sync::Mutex::new(Some(thread)),
        })
    }

    /// Waits until the robot loop fails, and says why; never returns while it runs or after
    /// a shutdown.
    pub async fn failed(&self) -> String {
        let mut failure = self.failure.clone();
        loop {
            if let Some(why) = failure.borrow_and_update().clone() {
                return why;
            }
            if failure.changed().await.is_err() {
                // Ended without failing: a shutdown.
                std::future::pending::<()>().await;
            }
        }
    }

    /// Sends a request and waits for its answer.
    pub async fn request<T>(
        &self,
        make: impl FnOnce(Reply<T>) -> Request,
    ) -> Result<T, RuntimeError> {
        let (tx, rx) = oneshot::channel();
        let gone = || {
            RuntimeError::new(
                ErrorKind::Unavailable,
                "runtime_stopped",
                "the robot runtime has stopped",
            )
        };
        self.requests.send(make(tx)).map_err(|_| gone())?;
        rx.await.map_err(|_| gone())?
    }

    /// Stops the motors, then the loop, SLAM and the link.
    pub async fn shutdown(&self) {
        let _ = self.request(Request::Shutdown).await;
        let thread = self.thread.lock().ok().and_then(|mut t| t.take());
        if let Some(t) = thread {
            let _ = tokio::task::spawn_blocking(move || t.join()).await;
        }
    }
}

/// The robot loop's state.
struct RobotLoop {
    /// Answers to requests, sent once the status shows their effect.
    answers: Vec<Box<dyn FnOnce() + Send>>,
    config: RuntimeConfig,
    link: Box<dyn Link>,
    slam: SlamWorker,
    slam_mode: SlamMode,
    nav: Navigator,
    publishers: Arc<Publishers>,
    pid: watch::Sender<PidSettings>,
    /// Odometry poses, robot time, the last few seconds.
    odometry: Vec<StampedPose>,
    truth: Vec<StampedPose>,
    /// Scans waiting for odometry to cover their last beam.
    pending_scans: Vec<robot_core::scan::LidarScan>,
    /// The last SLAM estimate and the odometry pose at its time.
    anchor: Option<(Pose2, Pose2)>,
    start: Pose2,
    latest_map: Option<Arc<MapSnapshot>>,
    slam_status: SlamStatus,
    estop: bool,
    /// Devices of the link that are down, and why: the autonomy waits for them.
    down: Vec<(crate::hw::Device, String)>,
    /// The teleop command and when it came (wall time: the deadman is about the client).
    teleop: Option<(BodyCommand, Instant)>,
    last_sync_us: Option<i64>,
    next_control_us: Option<i64>,
    last_control_us: Option<i64>,
    /// The last few seconds of loop telemetry; clients take the samples newer than the last
    /// one they saw.
    telemetry: std::collections::VecDeque<TelemetrySample>,
    telemetry_seq: u64,
    /// Whether navigation sent motion last step, so its end sends a stop.
    nav_driving: bool,
    /// The exploration, running or finished.
    explorer: Option<Explorer>,
    /// Whether the explorer runs (it stays for its status after a stop).
    exploring: bool,
    /// The explorer's last goal could not even be planned.
    explore_goal_failed: bool,
    /// Map version the explorer last saw, and when (robot time, µs).
    explore_seen: (u64, u64, i64),
    /// The first SLAM pose: exploration's home.
    home: Option<Pose2>,
    control_steps: u64,
    /// The map's free area and coverage, and the map (epoch, version) they were measured on.
    map_measures: Option<((u64, u64), MapMeasures)>,
    rate_mark: (Instant, u64, f64),
    last_status: Instant,
    /// Why the loop failed, once it has.
    failure: Option<String>,
}

/// Telemetry samples kept for clients that read the stream less often than the loop writes it:
/// about 2 s of the firmware's 220 Hz.
const TELEMETRY_KEPT: usize = 500;

/// Odometry and truth kept for SLAM, robot time.
const HISTORY_US: i64 = 5_000_000;
/// Timesync twice a second: the firmware stops after a second without one.
const TIMESYNC_PERIOD_US: i64 = 500_000;
/// How far (robot time) a simulated robot may drive past a scan SLAM is still working on: about
/// what an update takes on a Pi, so that a simulation's outcome does not depend on how busy the
/// machine running it is.
const SLAM_LAG_US: i64 = 100_000;

impl RobotLoop {
    fn run(
        &mut self,
        events: Receiver<LinkEvent>,
        requests: Receiver<Request>,
        slam_results: Receiver<SlamResult>,
    ) -> LoopEnd {
        loop {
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
            if last {
                return LoopEnd::Shutdown;
            }
            let now = self.link.now_us();
            if self
                .last_sync_us
                .is_none_or(|t| now - t >= TIMESYNC_PERIOD_US || now < t)
            {
                self.link.send(Message::Timesync { utime: now });
                self.last_sync_us = Some(now);
            }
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

    /// How far the robot may run before this loop has caught up: two control periods past the
    /// last control step and, while SLAM is busy, [`SLAM_LAG_US`] past its scan. Taken before
    /// reading SLAM's results, since a scan counts as finished once its result is sent.
    fn pace_until_us(&self) -> i64 {
        let period_us = (self.config.control_period_s * 1e6) as i64;
        let control = self
            .last_control_us
            .map_or(i64::MAX, |t| t.saturating_add(2 * period_us));
        let slam = self
            .slam
            .pending_through_us()
            .map_or(i64::MAX, |t| t.saturating_add(SLAM_LAG_US));
        control.min(slam)
    }

    /// Why the autonomy waits, if it does.
    fn paused(&self) -> Option<String> {
        (!self.down.is_empty()).then(|| {
            let what: Vec<String> = self
                .down
                .iter()
                .map(|(d, why)| format!("{} down: {why}", d.name()))
                .collect();
            what.join("; ")
        })
    }

    /// Answers a request once the status has been published.
    fn answer<T: Send + 'static>(&mut self, reply: Reply<T>, result: Result<T, RuntimeError>) {
        self.answers.push(Box::new(move || {
            let _ = reply.send(result);
        }));
    }

    /// Handles one request; true when the loop must end.
    fn handle(&mut self, request: Request) -> bool {
        match request {
            Request::Goal(goal, reply) => {
                let result = if self.estop {
                    Err(RuntimeError::estop_engaged())
                } else {
                    let pose = self.pose();
                    let planned = self.nav.set_goal(goal, pose);
                    if planned.is_ok() {
                        self.teleop = None;
                        self.exploring = false;
                    }
                    planned
                        .map(|()| self.nav.path().iter().map(|p| PoseDto::from(*p)).collect())
                        .map_err(RuntimeError::from)
                };
                self.publish_path();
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
                let result = if self.estop {
                    Err(RuntimeError::estop_engaged())
                } else if self.exploring {
                    Err(RuntimeError::new(
                        ErrorKind::Conflict,
                        "already_exploring",
                        "exploration is already running",
                    ))
                } else {
                    self.teleop = None;
                    self.nav.cancel("exploration");
                    let home = self.home.unwrap_or(self.start);
                    self.explorer = Some(Explorer::new(self.config.exploration.clone(), home));
                    self.exploring = true;
                    self.explore_goal_failed = false;
                    self.explore_seen = (u64::MAX, u64::MAX, i64::MIN);
                    Ok(())
                };
                self.answer(reply, result);
            }
            Request::ExplorationStop(reply) => {
                if self.exploring {
                    self.exploring = false;
                    self.nav.cancel("exploration stopped");
                    self.send_body(BodyCommand::ZERO);
                    self.publish_path();
                }
                self.answer(reply, Ok(()));
            }
            Request::Teleop(vx, wz, reply) => {
                let c = &self.config;
                let result = if self.estop {
                    Err(RuntimeError::estop_engaged())
                } else if vx.abs() > c.teleop_max_speed_mps || wz.abs() > c.teleop_max_turn_radps {
                    Err(RuntimeError::new(
                        ErrorKind::BadRequest,
                        "out_of_range",
                        format!(
                            "|vx| ≤ {} m/s and |wz| ≤ {} rad/s",
                            c.teleop_max_speed_mps, c.teleop_max_turn_radps
                        ),
                    ))
                } else {
                    self.nav.cancel("teleop");
                    self.exploring = false;
                    self.publish_path();
                    self.teleop = Some((
                        BodyCommand {
                            vx_mps: vx,
                            wz_radps: wz,
                        },
                        Instant::now(),
                    ));
                    self.send_body(self.teleop.map_or(BodyCommand::ZERO, |t| t.0));
                    Ok(())
                };
                self.answer(reply, result);
            }
            Request::EStop(engage, reply) => {
                if engage {
                    self.estop = true;
                    self.teleop = None;
                    self.exploring = false;
                    self.nav.cancel("estop");
                    self.publish_path();
                    self.stop_motors();
                } else if self.estop {
                    self.estop = false;
                    // The first command after a release is a stop, through the normal loop.
                    self.send_body(BodyCommand::ZERO);
                }
                self.answer(reply, Ok(self.link.now_us()));
            }
            Request::SetPid(settings, reply) => {
                let settings = *settings;
                let stock = self.link.health().firmware == Some("stock");
                let result = if stock && settings.firmware != self.pid.borrow().firmware {
                    Err(RuntimeError::new(
                        ErrorKind::Conflict,
                        "stock_firmware",
                        "the stock firmware has no gain topics (its loop is open): only the path follower's settings can change",
                    ))
                } else {
                    settings.validate().map_err(|e| {
                        RuntimeError::new(ErrorKind::BadRequest, "invalid_gains", e.to_string())
                    })
                };
                let result = result.map(|()| {
                    tracing::info!("gains changed: {settings:?}");
                    self.link
                        .send(Message::Gains(settings.firmware.to_message()));
                    self.nav.set_motion(settings.motion.clone(), self.pose());
                    self.pid.send_replace(settings.clone());
                    settings
                });
                self.answer(reply, result);
            }
            Request::SlamMode(mode, reply) => {
                let has_truth = !self.truth.is_empty();
                let result = if mode == SlamMode::MappingOnly && !has_truth {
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
                self.answer(reply, result);
            }
            Request::LoadMap(grid, reply) => {
                let mode = SlamMode::LocalizationOnly;
                let result = self
                    .slam_commands([SlamCommand::SetMode(mode, Some(*grid))])
                    .map(|()| self.set_slam_mode(mode));
                self.answer(reply, result);
            }
            Request::Localize(pose, reply) => {
                let result = match pose {
                    Some(p) => self
                        .slam_commands([SlamCommand::InitialPose(p)])
                        .map(|()| self.anchor = self.odometry.last().map(|o| (p, o.pose))),
                    None => self.slam_commands([SlamCommand::Global]),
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

    /// After the loop failed: the motors stopped and the failure in the status, as far as the
    /// loop's state still allows.
    fn fail(&mut self, why: &str) {
        tracing::error!("{why}; stopping the motors");
        let stopped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            self.stop_motors();
        }));
        if stopped.is_err() {
            tracing::error!("the stop could not be sent");
        }
        self.failure = Some(why.to_string());
        let published = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            self.publish_status(true);
        }));
        if published.is_err() {
            let mut status = self.publishers.status.borrow().clone();
            status.failure = self.failure.clone();
            self.publishers.status.send_replace(status);
        }
    }

    fn stop_motors(&mut self) {
        // Raw zero duty: immediate, not through the firmware's deceleration limit.
        self.link.send(Message::MotorPwmCmd(MotorPwm {
            utime: self.link.now_us(),
            pwm: [0.0; 3],
        }));
    }

    fn send_body(&mut self, cmd: BodyCommand) {
        self.link.send(Message::VelCmd(Twist2D {
            utime: self.link.now_us(),
            vx: cmd.vx_mps as f32,
            vy: 0.0,
            wz: cmd.wz_radps as f32,
        }));
    }

    fn event(&mut self, event: LinkEvent) {
        match event {
            LinkEvent::Telemetry(Message::Odometry(p)) => {
                let sample = StampedPose {
                    time_us: p.utime,
                    pose: Pose2::new(f64::from(p.x), f64::from(p.y), f64::from(p.theta)),
                };
                if self
                    .odometry
                    .last()
                    .is_some_and(|l| l.time_us >= sample.time_us)
                {
                    return;
                }
                self.odometry.push(sample);
                trim(&mut self.odometry, sample.time_us);
                self.submit_ready_scans();
                self.maybe_control(sample.time_us);
            }
            LinkEvent::Telemetry(Message::Telemetry(t)) => {
                self.telemetry_seq += 1;
                if self.telemetry.len() >= TELEMETRY_KEPT {
                    self.telemetry.pop_front();
                }
                self.telemetry.push_back(TelemetrySample {
                    seq: self.telemetry_seq,
                    t: t.utime as f64 * 1e-6,
                    cmd: t.cmd,
                    measured: t.measured,
                    wheel_target: t.wheel_target,
                    wheel_measured: t.wheel_measured,
                    pwm: t.pwm,
                });
            }
            LinkEvent::Telemetry(Message::Gains(g)) => {
                // The firmware's echo: what it really applied.
                self.pid.send_modify(|s| {
                    s.firmware = FirmwareGains::of(
                        &ControllerConfig::default().with_gains(&g),
                        g.cmd_timeout_ms,
                    )
                });
            }
            LinkEvent::Telemetry(_) => {}
            LinkEvent::Scan(scan) => {
                let pose = self.pose();
                self.publishers.scan.send_replace(Arc::new(ScanUpdate {
                    pose,
                    beams: scan
                        .beams
                        .iter()
                        .map(|b| (b.angle_rad, b.range_m))
                        .collect(),
                }));
                if self.pending_scans.len() >= 2 {
                    self.pending_scans.remove(0);
                }
                self.pending_scans.push(scan);
                self.submit_ready_scans();
            }
            LinkEvent::Truth(t) => {
                self.truth.push(t);
                trim(&mut self.truth, t.time_us);
            }
            LinkEvent::DeviceDown(device, reason) => {
                self.down.retain(|(d, _)| *d != device);
                self.down.push((device, reason));
                self.stop_motors();
                self.publish_status(true);
            }
            LinkEvent::DeviceUp(device) => {
                self.down.retain(|(d, _)| *d != device);
                self.publish_status(true);
            }
        }
    }

    fn submit_ready_scans(&mut self) {
        let Some(latest) = self.odometry.last().map(|o| o.time_us) else {
            return;
        };
        while let Some(scan) = self.pending_scans.first() {
            let (first, last) = scan.time_span_us();
            if last > latest {
                return;
            }
            let scan = self.pending_scans.remove(0);
            // From a little before the previous scan: SLAM interpolates the motion since then.
            let from = first - 500_000;
            let span = |traj: &[StampedPose]| -> Vec<StampedPose> {
                traj.iter().filter(|p| p.time_us >= from).copied().collect()
            };
            let truth = if self.slam_mode == SlamMode::MappingOnly {
                span(&self.truth)
            } else {
                Vec::new()
            };
            self.slam.submit(SlamJob {
                odometry: span(&self.odometry),
                truth,
                scan,
            });
        }
    }

    fn slam_result(&mut self, result: SlamResult) {
        self.home.get_or_insert(result.estimate.pose);
        if let Some(odom) = pose_at(&self.odometry, result.estimate.time_us) {
            self.anchor = Some((result.estimate.pose, odom));
        }
        self.slam_status = SlamStatus {
            mode: result.mode.name().into(),
            n_eff: result.n_eff,
            particles: result.particles,
            scans: self.slam_status.scans + 1,
            scans_dropped: result.dropped,
            update_ms: if self.slam_status.scans == 0 {
                result.update_ms
            } else {
                0.9 * self.slam_status.update_ms + 0.1 * result.update_ms
            },
            global: result.global,
        };
        self.latest_map = Some(result.map);
    }

    /// SLAM's estimate carried forward by odometry since.
    fn pose(&self) -> Pose2 {
        let Some(odom_now) = self.odometry.last() else {
            return self.anchor.map_or(self.start, |a| a.0);
        };
        let (base, odom_then) = self.anchor.unwrap_or((self.start, self.odometry[0].pose));
        base.compose(odom_then.between(odom_now.pose))
    }

    fn maybe_control(&mut self, now_us: i64) {
        let period_us = (self.config.control_period_s * 1e6) as i64;
        let next = *self.next_control_us.get_or_insert(now_us);
        if now_us < next {
            return;
        }
        self.next_control_us = Some(next + period_us * ((now_us - next) / period_us.max(1) + 1));
        let dt_s = self
            .last_control_us
            .map_or(self.config.control_period_s, |t| (now_us - t) as f64 * 1e-6);
        self.last_control_us = Some(now_us);
        let pose = self.pose();
        if let Some(map) = self.latest_map.clone() {
            self.nav.refresh_map(&map, now_us, pose);
        }
        let teleop_timeout = Duration::from_secs_f64(self.config.teleop_timeout_s);
        if self
            .teleop
            .is_some_and(|(_, at)| at.elapsed() > teleop_timeout)
        {
            // Deadman: the client went quiet.
            self.teleop = None;
            self.send_body(BodyCommand::ZERO);
        }
        if self.estop || !self.down.is_empty() {
            self.stop_motors();
        } else if let Some((cmd, _)) = self.teleop {
            self.send_body(cmd);
        } else {
            if self.exploring {
                self.explore(now_us, pose);
            }
            let cmd = self.nav.step(pose, dt_s);
            // While navigation drives, and once more when it stops (reached, failed, blocked).
            if self.nav.active() || self.nav_driving {
                self.send_body(cmd);
            }
            self.nav_driving = self.nav.active();
        }
        self.publish_path();
        self.control_steps += 1;
        let odometry = self.odometry.last().map_or(Pose2::default(), |o| o.pose);
        let truth = self.truth.last().map(|t| PoseDto::from(t.pose));
        self.publishers.pose.send_replace(PoseUpdate {
            time_us: now_us,
            pose: pose.into(),
            odometry: odometry.into(),
            truth,
            published_us: wall_us(),
        });
        self.publishers
            .telemetry
            .send_replace(Arc::new(self.telemetry.iter().copied().collect()));
    }

    /// One exploration step: the explorer decides, the navigator plans and drives.
    fn explore(&mut self, now_us: i64, pose: Pose2) {
        let (Some(explorer), Some(map)) = (self.explorer.as_mut(), self.latest_map.clone()) else {
            return;
        };
        let period_us = (self.config.frontier_period_s * 1e6) as i64;
        let (epoch, version, at) = self.explore_seen;
        let map_changed =
            (map.epoch, map.version) != (epoch, version) && now_us.saturating_sub(at) >= period_us;
        if map_changed {
            self.explore_seen = (map.epoch, map.version, now_us);
        }
        let feedback = if std::mem::take(&mut self.explore_goal_failed) {
            NavFeedback::Failed
        } else {
            match self.nav.status() {
                state::NavStatus::Following { .. } => NavFeedback::Following,
                state::NavStatus::Reached { .. } => NavFeedback::Reached,
                state::NavStatus::Blocked { .. } if self.nav.goal_lost() => NavFeedback::GoalLost,
                state::NavStatus::Failed { .. } | state::NavStatus::Blocked { .. } => {
                    NavFeedback::Failed
                }
                state::NavStatus::Idle | state::NavStatus::Cancelled { .. } => NavFeedback::Idle,
            }
        };
        let command = explorer.update(now_us as f64 * 1e-6, pose, &map.grid, map_changed, feedback);
        let frontiers = explorer
            .frontiers()
            .iter()
            .map(|f| state::FrontierDto {
                x: f.centroid.x,
                y: f.centroid.y,
                size_m: f.size_m,
                path_distance_m: f.path_distance_m,
            })
            .collect();
        if map_changed || !matches!(command, ExplorerCommand::Continue) {
            self.publishers.frontiers.send_replace(Arc::new(frontiers));
        }
        match command {
            ExplorerCommand::Continue => {}
            ExplorerCommand::GoTo(position, theta) => {
                self.nav.use_map(&map, now_us, pose);
                if self.nav.set_goal(Goal { position, theta }, pose).is_err() {
                    self.explore_goal_failed = true;
                }
                self.publish_path();
            }
            ExplorerCommand::Stop => {
                self.exploring = false;
                self.nav.cancel("exploration finished");
                self.send_body(BodyCommand::ZERO);
            }
        }
    }

    /// The map's free area and coverage, measured once per map version.
    fn map_measures(&mut self) -> MapMeasures {
        let Some(map) = &self.latest_map else {
            return MapMeasures::default();
        };
        let key = (map.epoch, map.version);
        if let Some((k, m)) = self.map_measures {
            if k == key {
                return m;
            }
        }
        let g = &map.grid;
        let free = g.cells().iter().filter(|&&c| is_free(c)).count();
        let measures = MapMeasures {
            mapped_m2: free as f64 * g.resolution_m() * g.resolution_m(),
            coverage: self.link.reachable_area().map(|area| area.coverage(g)),
        };
        self.map_measures = Some((key, measures));
        measures
    }

    fn exploration_status(&self, measures: MapMeasures) -> state::ExplorationStatus {
        let now_s = self.link.now_us() as f64 * 1e-6;
        let MapMeasures {
            mapped_m2,
            coverage,
        } = measures;
        let Some(e) = &self.explorer else {
            return state::ExplorationStatus {
                available: true,
                mapped_m2,
                coverage,
                ..Default::default()
            };
        };
        let ms = e.detection_ms();
        state::ExplorationStatus {
            available: true,
            active: self.exploring,
            state: Some(e.state()),
            state_code: Some(e.state().code()),
            status_code: Some(e.state().status_code()),
            reason: e.transitions().last().map(|t| t.reason.clone()),
            transitions: e.transitions().to_vec(),
            frontiers: e.frontiers().len(),
            blacklist: e
                .blacklist()
                .iter()
                .map(|p| PoseDto {
                    x: p.x,
                    y: p.y,
                    theta: 0.0,
                })
                .collect(),
            home: Some(e.home().into()),
            elapsed_s: e.elapsed_s(now_s),
            mapped_m2,
            coverage,
            frontier_ms: (!ms.is_empty()).then(|| state::TimingDto {
                mean: ms.iter().sum::<f64>() / ms.len() as f64,
                max: ms.iter().copied().fold(0.0, f64::max),
            }),
        }
    }

    fn publish_path(&mut self) {
        if self.nav.take_path_changed() {
            let path = self.nav.path().iter().map(|p| PoseDto::from(*p)).collect();
            self.publishers.path.send_replace(Arc::new(path));
        }
    }

    fn publish_status(&mut self, now: bool) {
        if !now && self.last_status.elapsed() < Duration::from_millis(100) {
            return;
        }
        self.last_status = Instant::now();
        let (mark_at, mark_steps, rate) = self.rate_mark;
        let control_hz = if mark_at.elapsed() >= Duration::from_secs(1) {
            let hz = (self.control_steps - mark_steps) as f64 / mark_at.elapsed().as_secs_f64();
            self.rate_mark = (Instant::now(), self.control_steps, hz);
            hz
        } else {
            rate
        };
        let measures = self.map_measures();
        let status = Status {
            time_s: self.link.now_us() as f64 * 1e-6,
            link: self.link.health(),
            slam: self.slam_status.clone(),
            pose: self.pose().into(),
            truth: self.truth.last().map(|t| t.pose.into()),
            navigation: self.nav.status().clone(),
            exploration: self.exploration_status(measures),
            estop: self.estop,
            paused: self.paused(),
            teleop: self.teleop.is_some(),
            control_hz,
            contacts: self.link.contacts(),
            truth_distance_m: self.link.truth_distance_m(),
            failure: self.failure.clone(),
        };
        status.log_changes(&self.publishers.status.borrow());
        self.publishers.status.send_replace(status);
    }
}

/// What the status says of the map as a whole.
#[derive(Debug, Clone, Copy, Default)]
struct MapMeasures {
    /// Area known as free, m².
    mapped_m2: f64,
    /// Share of the world's reachable free space known as free (a simulator only).
    coverage: Option<f64>,
}

/// Drops samples older than the history window.
fn trim(trajectory: &mut Vec<StampedPose>, now_us: i64) {
    let keep_from = now_us - HISTORY_US;
    let stale = trajectory
        .iter()
        .take_while(|p| p.time_us < keep_from)
        .count();
    if stale > 256 {
        trajectory.drain(..stale);
    }
}

/// Wall clock, µs since the Unix epoch.
pub(crate) fn wall_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

#[cfg(test)]
mod tests {
    use super::test_link::start;
    use super::*;
    use std::sync::atomic::Ordering;

    fn is_motor_stop(msg: &Message) -> bool {
        matches!(msg, Message::MotorPwmCmd(MotorPwm { pwm, .. }) if *pwm == [0.0; 3])
    }

    #[tokio::test]
    async fn a_panicking_loop_stops_the_motors_and_reports_why() {
        let h = start();
        h.runtime
            .request(Request::CancelGoal)
            .await
            .expect("the loop answers while it runs");
        let stops_before = h
            .sent_messages()
            .iter()
            .filter(|m| is_motor_stop(m))
            .count();
        h.panic_armed.store(true, Ordering::SeqCst);
        let why = h.failure().await;
        assert!(
            why.contains("panicked") && why.contains("a bug in the loop"),
            "{why}"
        );
        let stops_after = h
            .sent_messages()
            .iter()
            .filter(|m| is_motor_stop(m))
            .count();
        assert!(stops_after > stops_before, "no stop sent after the failure");
        let status = h.runtime.streams.status.borrow().clone();
        assert_eq!(status.failure.as_deref(), Some(why.as_str()));
        let refused = h.runtime.request(Request::CancelGoal).await;
        assert!(refused.is_err(), "a failed loop answered a request");
    }

    #[tokio::test]
    async fn a_closed_link_is_a_failure_not_a_shutdown() {
        let mut h = start();
        drop(h.events.take());
        let why = h.failure().await;
        assert!(why.contains("link"), "{why}");
        assert!(h.sent_messages().iter().any(is_motor_stop));
        assert!(h.runtime.streams.status.borrow().failure.is_some());
    }

    #[tokio::test]
    async fn a_shutdown_is_not_a_failure() {
        let h = start();
        h.runtime.shutdown().await;
        let waited = tokio::time::timeout(Duration::from_millis(300), h.runtime.failed()).await;
        assert!(waited.is_err(), "a shutdown was reported as a failure");
    }
}
