//! Where camera frames come from: the simulator's rendered view or a real camera behind
//! [`Camera`]. Frames carry the robot time they were taken at, so perception can place what it
//! sees with the pose the robot had then.

use super::state::PoseUpdate;
use image::RgbImage;
use rand::rngs::StdRng;
use rand::SeedableRng;
use robot_core::camera::CameraIntrinsics;
use robot_core::geometry::Pose2;
use robot_core::sim::camera_view::CameraView;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// One image and when it was taken.
#[derive(Debug, Clone)]
pub struct CameraFrame {
    /// Robot time, µs.
    pub time_us: i64,
    /// The pixels.
    pub image: RgbImage,
}

/// Why a camera stopped delivering.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// The device could not be opened, set up or read.
    #[error("{device}: {message}")]
    Device {
        /// The device's path.
        device: String,
        /// What went wrong.
        message: String,
    },
    /// Nothing publishes the robot's pose any more: the runtime stopped.
    #[error("the runtime stopped")]
    Stopped,
}

/// A source of frames (a real boundary: the simulator or a V4L2 device).
pub trait Camera: Send {
    /// What the frames are taken with.
    fn intrinsics(&self) -> &CameraIntrinsics;
    /// The next frame, or `None` when none came within `timeout` (so the caller can check
    /// whether it should stop).
    fn next_frame(&mut self, timeout: Duration) -> Result<Option<CameraFrame>, CameraError>;
    /// `sim` or the device's path, for the status and the logs.
    fn name(&self) -> String;
}

/// The robot's clock as the runtime last published it, carried forward by the wall clock:
/// what a frame arriving now is stamped with.
#[derive(Clone)]
pub struct RobotClock {
    pose: watch::Receiver<PoseUpdate>,
}

impl RobotClock {
    /// Reads the clock off the runtime's pose stream.
    pub fn new(pose: watch::Receiver<PoseUpdate>) -> Self {
        RobotClock { pose }
    }

    /// Robot time now, µs.
    pub fn now_us(&self) -> i64 {
        let latest = *self.pose.borrow();
        let since_us = super::wall_us().saturating_sub(latest.published_us);
        latest.time_us + i64::try_from(since_us).unwrap_or(i64::MAX / 2)
    }
}

/// The simulated camera: renders the simulator's world from the robot's true pose, at the
/// camera's rate of robot time but never more often than that rate of wall time, so that a
/// simulator run faster than real time (`--speed`) does not spend more of the machine on
/// rendering and detection than a real-time one (a frame is ~30 ms of one core).
pub struct SimCamera {
    view: CameraView,
    pose: watch::Receiver<PoseUpdate>,
    period_us: i64,
    next_us: i64,
    wall_period: Duration,
    last_wall: Option<Instant>,
    rng: StdRng,
}

impl SimCamera {
    /// A camera taking its view's `rate_hz` frames per second of robot time (and at most per
    /// second of wall time) of the simulator whose poses `pose` carries.
    pub fn new(view: CameraView, seed: u64, pose: watch::Receiver<PoseUpdate>) -> Self {
        let period_s = 1.0 / view.config().rate_hz.max(0.1);
        SimCamera {
            view,
            pose,
            period_us: (period_s * 1e6) as i64,
            next_us: 0,
            wall_period: Duration::from_secs_f64(period_s),
            last_wall: None,
            rng: StdRng::seed_from_u64(seed),
        }
    }
}

/// How often the simulated camera looks at the pose stream for the next frame's time.
const POLL: Duration = Duration::from_millis(5);

impl Camera for SimCamera {
    fn intrinsics(&self) -> &CameraIntrinsics {
        self.view.intrinsics()
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Option<CameraFrame>, CameraError> {
        let started = Instant::now();
        loop {
            if self.pose.has_changed().is_err() {
                return Err(CameraError::Stopped);
            }
            let latest = *self.pose.borrow_and_update();
            let wall_due = self
                .last_wall
                .is_none_or(|last| last.elapsed() >= self.wall_period);
            let due = wall_due && latest.time_us >= self.next_us;
            if let Some(truth) = latest.truth.filter(|_| due) {
                self.next_us = latest.time_us + self.period_us;
                self.last_wall = Some(Instant::now());
                let pose = Pose2::new(truth.x, truth.y, truth.theta);
                let image = self.view.render(pose, &mut self.rng);
                return Ok(Some(CameraFrame {
                    time_us: latest.time_us,
                    image,
                }));
            }
            if started.elapsed() >= timeout {
                return Ok(None);
            }
            std::thread::sleep(POLL);
        }
    }

    fn name(&self) -> String {
        "sim".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_core::camera::CameraMount;
    use robot_core::sim::camera_view::CameraViewConfig;
    use robot_core::sim::WorldFile;

    fn small_camera() -> CameraIntrinsics {
        CameraIntrinsics {
            width: 64,
            height: 48,
            fx: 50.0,
            fy: 50.0,
            cx: 32.0,
            cy: 24.0,
            distortion: None,
        }
    }

    fn sim_camera(rate_hz: f64) -> (SimCamera, watch::Sender<PoseUpdate>) {
        let world = WorldFile::parse("start 0 0 0\nwall -1 -1 1 -1\nwall 1 -1 1 1\n")
            .expect("a valid world");
        let config = CameraViewConfig {
            rate_hz,
            ..CameraViewConfig::default()
        };
        let view = CameraView::new(&world, small_camera(), CameraMount::default(), config)
            .expect("a valid camera");
        let (tx, rx) = watch::channel(PoseUpdate::default());
        (SimCamera::new(view, 1, rx), tx)
    }

    fn at(time_us: i64) -> PoseUpdate {
        PoseUpdate {
            time_us,
            truth: Some(Pose2::new(0.0, 0.0, 0.0).into()),
            ..PoseUpdate::default()
        }
    }

    #[test]
    fn frames_follow_robot_time_at_the_camera_rate() {
        let (mut camera, tx) = sim_camera(10.0);
        tx.send_replace(at(1_000_000));
        let first = camera.next_frame(Duration::from_secs(1)).expect("a camera");
        assert_eq!(first.map(|f| f.time_us), Some(1_000_000));
        // 50 ms of robot time later the next frame is not due yet.
        tx.send_replace(at(1_050_000));
        let early = camera
            .next_frame(Duration::from_millis(20))
            .expect("a camera");
        assert!(early.is_none());
    }

    #[test]
    fn a_fast_simulator_gets_no_more_frames_per_wall_second_than_the_rate() {
        let (mut camera, tx) = sim_camera(20.0);
        // Robot time runs 100 × faster than the wall clock.
        let started = Instant::now();
        let mut frames = 0;
        while started.elapsed() < Duration::from_millis(500) {
            let robot_us = i64::try_from(started.elapsed().as_micros()).unwrap_or(0) * 100;
            tx.send_replace(at(robot_us));
            if camera
                .next_frame(Duration::from_millis(5))
                .expect("a camera")
                .is_some()
            {
                frames += 1;
            }
        }
        // 20 Hz of wall time over 0.5 s, where robot time alone would allow 1000.
        assert!((8..=11).contains(&frames), "{frames} frames");
    }

    #[test]
    fn a_stopped_runtime_stops_the_camera() {
        let (mut camera, tx) = sim_camera(10.0);
        drop(tx);
        assert!(matches!(
            camera.next_frame(Duration::from_millis(10)),
            Err(CameraError::Stopped)
        ));
    }
}
