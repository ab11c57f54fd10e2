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
/// camera's rate of robot time.
pub struct SimCamera {
    view: CameraView,
    pose: watch::Receiver<PoseUpdate>,
    period_us: i64,
    next_us: i64,
    rng: StdRng,
}

impl SimCamera {
    /// A camera taking `rate_hz` frames per second of robot time of the simulator whose poses
    /// `pose` carries.
    pub fn new(
        view: CameraView,
        rate_hz: f64,
        seed: u64,
        pose: watch::Receiver<PoseUpdate>,
    ) -> Self {
        SimCamera {
            view,
            pose,
            period_us: (1e6 / rate_hz.max(0.1)) as i64,
            next_us: 0,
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
            if let Some(truth) = latest.truth.filter(|_| latest.time_us >= self.next_us) {
                self.next_us = latest.time_us + self.period_us;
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
