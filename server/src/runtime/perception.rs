//! Perception on its own thread: the newest camera frame, never a queue of them, goes through
//! tag and cone detection with the pose the robot had when the frame was taken, and the
//! landmarks it updates go out as latest-value streams with the frame (as JPEG) and what was
//! found on it.

use super::camera::{Camera, CameraError};
use super::state::PoseUpdate;
use image::codecs::jpeg::JpegEncoder;
use robot_core::camera::CameraMount;
use robot_core::geometry::Pose2;
use robot_core::perception::landmarks::Landmark;
use robot_core::perception::pipeline::{
    FrameResult, Perception, PerceptionConfig, PerceptionError,
};
use robot_core::scan::StampedPose;
use serde::Serialize;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// JPEG quality of the frames the dashboard shows: readable tags at a third of PNG's size.
const JPEG_QUALITY: u8 = 75;

/// Poses kept to look up a frame's, robot time (a camera delivers well within this).
const POSE_HISTORY_US: i64 = 2_000_000;

/// The latest frame and what perception found on it.
#[derive(Debug, Clone, Serialize)]
pub struct CameraUpdate {
    /// Rises by one per frame processed.
    pub seq: u64,
    /// Robot time the frame was taken, µs.
    pub time_us: i64,
    /// `sim` or the device.
    pub camera: String,
    /// Size, px.
    pub width: u32,
    /// Size, px.
    pub height: u32,
    /// Detection and placement time, ms.
    pub process_ms: f64,
    /// Tags, cones and sightings.
    #[serde(flatten)]
    pub found: FrameResult,
    /// The frame as JPEG (sent as a binary frame or from `GET /api/camera/frame.jpg`).
    #[serde(skip)]
    pub jpeg: Arc<Vec<u8>>,
}

/// The landmark map as the API shows it.
#[derive(Debug, Clone, Default, Serialize)]
pub struct LandmarksUpdate {
    /// Frames processed so far.
    pub frames: u64,
    /// Every landmark, tentative ones too (`confirmed` tells them apart).
    pub landmarks: Vec<Landmark>,
    /// The course's printout, one line per confirmed crate.
    pub report: Vec<String>,
}

/// What perception publishes (the API's side; cheap to clone).
#[derive(Clone)]
pub struct PerceptionStreams {
    /// The newest frame; `None` before the first or without a camera.
    pub camera: watch::Receiver<Option<Arc<CameraUpdate>>>,
    /// The landmarks.
    pub landmarks: watch::Receiver<Arc<LandmarksUpdate>>,
    /// Why the camera stopped, once it has.
    pub failure: watch::Receiver<Option<String>>,
}

/// The perception thread.
pub struct PerceptionWorker {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// Streams for a robot without a camera: nothing ever arrives.
pub fn no_camera() -> PerceptionStreams {
    let (_camera, camera) = watch::channel(None);
    let (_landmarks, landmarks) = watch::channel(Arc::new(LandmarksUpdate::default()));
    let (_failure, failure) = watch::channel(None);
    PerceptionStreams {
        camera,
        landmarks,
        failure,
    }
}

/// The fused poses of the last seconds, collected from the pose stream by a task.
type PoseHistory = Arc<Mutex<VecDeque<StampedPose>>>;

impl PerceptionWorker {
    /// Starts perception on `camera`'s frames, placing them with the poses `pose` publishes.
    /// Must be called within the tokio runtime (a task collects the poses).
    pub fn start(
        mut camera: Box<dyn Camera>,
        config: PerceptionConfig,
        mount: CameraMount,
        mut pose: watch::Receiver<PoseUpdate>,
    ) -> Result<(Self, PerceptionStreams), PerceptionError> {
        let intrinsics = *camera.intrinsics();
        // The detector is made on the thread it runs on (the C library's is not `Send`); its
        // settings are checked here, so that a bad one stops `serve` before it starts.
        drop(Perception::new(config.clone(), intrinsics, mount)?);
        let (camera_tx, camera_rx) = watch::channel(None);
        let (landmarks_tx, landmarks_rx) = watch::channel(Arc::new(LandmarksUpdate::default()));
        let (failure_tx, failure_rx) = watch::channel(None);
        let history: PoseHistory = Arc::default();
        let collector = Arc::clone(&history);
        tokio::spawn(async move {
            while pose.changed().await.is_ok() {
                let update = *pose.borrow_and_update();
                if let Ok(mut h) = collector.lock() {
                    h.push_back(StampedPose {
                        time_us: update.time_us,
                        pose: Pose2::new(update.pose.x, update.pose.y, update.pose.theta),
                    });
                    while h
                        .front()
                        .is_some_and(|p| p.time_us < update.time_us - POSE_HISTORY_US)
                    {
                        h.pop_front();
                    }
                }
            }
        });
        let stop = Arc::new(AtomicBool::new(false));
        let thread_stop = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("perception".into())
            .spawn(move || {
                let _span = tracing::info_span!("perception").entered();
                let name = camera.name();
                let mut perception = match Perception::new(config, intrinsics, mount) {
                    Ok(p) => p,
                    Err(e) => {
                        let _ = failure_tx.send(Some(e.to_string()));
                        return;
                    }
                };
                tracing::info!("camera {name}");
                let mut seq = 0u64;
                // Landmarks logged as confirmed (ids are never reused).
                let mut confirmed = std::collections::HashSet::new();
                while !thread_stop.load(Ordering::Relaxed) {
                    let frame = match camera.next_frame(Duration::from_millis(200)) {
                        Ok(Some(frame)) => frame,
                        Ok(None) => continue,
                        Err(CameraError::Stopped) => break,
                        Err(e) => {
                            tracing::error!("camera stopped: {e}");
                            let _ = failure_tx.send(Some(e.to_string()));
                            break;
                        }
                    };
                    let Some(robot) = pose_at(&history, frame.time_us) else {
                        continue;
                    };
                    let started = Instant::now();
                    let found =
                        perception.process(seq, frame.time_us as f64 * 1e-6, &frame.image, robot);
                    let process_ms = started.elapsed().as_secs_f64() * 1e3;
                    seq += 1;
                    let landmarks = perception.landmarks();
                    let update = LandmarksUpdate {
                        frames: seq,
                        landmarks: landmarks.landmarks(),
                        report: landmarks.report_lines(),
                    };
                    for l in update.landmarks.iter().filter(|l| l.confirmed) {
                        if confirmed.insert(l.id) {
                            tracing::info!(
                                "landmark {} confirmed: {:?} at ({:.3}, {:.3}) m, std {:.3} m",
                                l.id,
                                l.kind,
                                l.mean.x,
                                l.mean.y,
                                l.std_m
                            );
                        }
                    }
                    landmarks_tx.send_replace(Arc::new(update));
                    let mut jpeg = Vec::new();
                    let encoded = JpegEncoder::new_with_quality(&mut jpeg, JPEG_QUALITY)
                        .encode_image(&frame.image);
                    if encoded.is_err() {
                        continue;
                    }
                    camera_tx.send_replace(Some(Arc::new(CameraUpdate {
                        seq,
                        time_us: frame.time_us,
                        camera: name.clone(),
                        width: frame.image.width(),
                        height: frame.image.height(),
                        process_ms,
                        found,
                        jpeg: Arc::new(jpeg),
                    })));
                }
            })
            .ok();
        Ok((
            PerceptionWorker { stop, thread },
            PerceptionStreams {
                camera: camera_rx,
                landmarks: landmarks_rx,
                failure: failure_rx,
            },
        ))
    }
}

/// The fused pose at `time_us`, interpolated between the two published around it; the newest
/// if the frame is newer than all (a real camera's frame is stamped on arrival, possibly just
/// after the last control step).
fn pose_at(history: &PoseHistory, time_us: i64) -> Option<Pose2> {
    let mut h = history.lock().ok()?;
    let poses = h.make_contiguous();
    robot_core::scan::pose_at(poses, time_us).or_else(|| poses.last().map(|p| p.pose))
}

impl Drop for PerceptionWorker {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
