//! The autonomy runtime. One thread runs the robot loop (`robot_loop.rs`): telemetry in, pose
//! fusion, the active behaviour (`behaviour/`: teleop, a goal, exploration) through the safety
//! gate (`safety.rs`), commands out at the control rate. SLAM runs on its own thread
//! (`slam_worker.rs`), the link on its own (a [`Link`]: the simulator, the serial ports). The
//! API talks to the loop through [`Request`]s (`requests.rs`) and reads its [`Streams`].

mod behaviour;
pub mod camera;
mod config;
mod error;
mod events;
pub mod link;
#[cfg(test)]
mod loop_tests;
pub mod navigation;
pub mod perception;
mod requests;
mod robot_loop;
mod safety;
pub mod slam_worker;
pub mod state;
mod status;
#[cfg(test)]
pub mod test_link;

pub use config::{FirmwareGains, InvalidSetting, PidSettings, RuntimeConfig};
pub use error::{ErrorKind, RuntimeError};
use link::Link;
use navigation::Goal;
use robot_core::geometry::Pose2;
use robot_core::grid::OccupancyGrid;
use robot_core::slam::SlamMode;
use robot_loop::{LoopEnd, RobotLoop};
use state::{PoseDto, Streams};
use std::sync::mpsc::{channel, Sender};
use std::thread::JoinHandle;
use std::time::{Instant, SystemTime, UNIX_EPOCH};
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
        let (mut robot, outputs) = RobotLoop::new(link, config, firmware, Box::new(Instant::now))?;
        let robot_loop::Outputs {
            streams,
            pid: pid_rx,
            slam_results: slam_rx,
        } = outputs;
        let (req_tx, req_rx) = channel();
        let (failure_tx, failure_rx) = watch::channel(None);
        let thread = std::thread::Builder::new()
            .name("robot".into())
            .spawn(move || {
                let _span = tracing::info_span!("robot").entered();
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
    use mbot_firmware::protocol::{Message, MotorPwm};
    use std::sync::atomic::Ordering;
    use std::time::Duration;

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
