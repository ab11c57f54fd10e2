//! What the runtime publishes: latest-value snapshots that the API reads and streams. Each is
//! behind a `tokio::sync::watch` channel, so a slow reader skips values and never holds up the
//! robot.

use super::link::LinkHealth;
use robot_core::exploration::{ExplorationState, Transition};
use robot_core::geometry::Pose2;
use robot_core::grid::OccupancyGrid;
use serde::Serialize;
use std::sync::Arc;
use tokio::sync::watch;

/// A pose as the API shows it: metres and radians.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Default)]
pub struct PoseDto {
    /// m.
    pub x: f64,
    /// m.
    pub y: f64,
    /// rad.
    pub theta: f64,
}

impl From<Pose2> for PoseDto {
    fn from(p: Pose2) -> Self {
        PoseDto {
            x: p.x,
            y: p.y,
            theta: p.theta,
        }
    }
}

/// The robot's pose, at the control rate.
#[derive(Debug, Clone, Copy, Serialize, Default, PartialEq)]
pub struct PoseUpdate {
    /// Robot time, µs.
    pub time_us: i64,
    /// SLAM's estimate carried forward by odometry.
    pub pose: PoseDto,
    /// The firmware's dead reckoning.
    pub odometry: PoseDto,
    /// The simulator's truth, when there is one.
    pub truth: Option<PoseDto>,
    /// Wall clock when published, µs since the Unix epoch (for latency measurements).
    pub published_us: u64,
}

impl Status {
    /// Logs what changed from `before` that a user would want to read afterwards: the
    /// emergency stop, pauses, goals, exploration, SLAM's mode, the link and a failure.
    pub fn log_changes(&self, before: &Status) {
        if self.estop != before.estop {
            if self.estop {
                tracing::warn!("emergency stop engaged: motors stopped");
            } else {
                tracing::info!("emergency stop released");
            }
        }
        if self.paused != before.paused {
            match &self.paused {
                Some(why) => tracing::warn!("autonomy paused: {why}"),
                None => tracing::info!("autonomy resumed"),
            }
        }
        let kind = std::mem::discriminant::<NavStatus>;
        if kind(&self.navigation) != kind(&before.navigation) {
            tracing::info!("navigation: {:?}", self.navigation);
        }
        let e = (&self.exploration.state, self.exploration.active);
        if e != (&before.exploration.state, before.exploration.active) {
            tracing::info!(
                "exploration: {:?}, active {} ({})",
                self.exploration.state,
                self.exploration.active,
                self.exploration.reason.as_deref().unwrap_or("")
            );
        }
        if self.slam.mode != before.slam.mode {
            tracing::info!("SLAM mode: {}", self.slam.mode);
        }
        let link = |s: &Status| (s.link.connected, s.link.lidar_connected, s.link.firmware);
        if link(self) != link(before) {
            tracing::info!(
                "link: robot {}, lidar {}, firmware {}",
                if self.link.connected {
                    "connected"
                } else {
                    "disconnected"
                },
                if self.link.lidar_connected {
                    "connected"
                } else {
                    "disconnected"
                },
                self.link.firmware.unwrap_or("unknown")
            );
        }
        if self.failure != before.failure {
            if let Some(why) = &self.failure {
                tracing::error!("robot loop failed: {why}");
            }
        }
    }
}

/// The SLAM map with a version that changes with every update.
#[derive(Debug, Clone)]
pub struct MapSnapshot {
    /// Increases with every change.
    pub version: u64,
    /// Increases when the grid is replaced (reset, load): clients need a new keyframe.
    pub epoch: u64,
    /// The grid.
    pub grid: OccupancyGrid,
}

/// One lidar scan in the robot frame, with the pose it was taken from.
#[derive(Debug, Clone, Default)]
pub struct ScanUpdate {
    /// The estimated pose at the scan's end.
    pub pose: Pose2,
    /// (angle rad, range m) per beam; range 0 for no return.
    pub beams: Vec<(f32, f32)>,
}

/// One sample of the wheel speed loop, for live plots.
#[derive(Debug, Clone, Copy, Serialize, Default, PartialEq)]
pub struct TelemetrySample {
    /// Sequence number, rising by one per sample.
    pub seq: u64,
    /// Robot time, s.
    pub t: f64,
    /// Commanded body velocity: vx m/s, wz rad/s.
    pub cmd: [f32; 2],
    /// Measured body velocity.
    pub measured: [f32; 2],
    /// Wheel speed setpoints, rad/s.
    pub wheel_target: [f32; 2],
    /// Measured wheel speeds, rad/s.
    pub wheel_measured: [f32; 2],
    /// Duty.
    pub pwm: [f32; 2],
}

/// Navigation's state.
#[derive(Debug, Clone, Serialize, PartialEq, Default)]
#[serde(rename_all = "snake_case", tag = "state")]
pub enum NavStatus {
    /// No goal.
    #[default]
    Idle,
    /// Driving to the goal.
    Following {
        /// The goal.
        goal: PoseDto,
        /// Distance left along the path, m.
        remaining_m: f64,
    },
    /// Arrived.
    Reached {
        /// The goal.
        goal: PoseDto,
        /// Distance from the goal at arrival, m.
        error_m: f64,
    },
    /// The planner found no path to a new goal, or none after the follower's settings changed.
    Failed {
        /// The goal.
        goal: PoseDto,
        /// The planner's code.
        code: String,
        /// Its message.
        reason: String,
    },
    /// The path was blocked and no new one was found.
    Blocked {
        /// The goal.
        goal: PoseDto,
        /// The planner's code: `goal_in_collision` when the new map puts the goal itself too
        /// close to a wall.
        code: String,
        /// Why re-planning failed.
        reason: String,
    },
    /// Cancelled by the user, teleop or the emergency stop.
    Cancelled {
        /// The goal.
        goal: PoseDto,
        /// What cancelled it.
        by: String,
    },
}

impl NavStatus {
    /// The state's name, as the JSON's `state` says it.
    pub fn name(&self) -> &'static str {
        match self {
            NavStatus::Idle => "idle",
            NavStatus::Following { .. } => "following",
            NavStatus::Reached { .. } => "reached",
            NavStatus::Failed { .. } => "failed",
            NavStatus::Blocked { .. } => "blocked",
            NavStatus::Cancelled { .. } => "cancelled",
        }
    }
}

/// SLAM's part of the status.
#[derive(Debug, Clone, Serialize, PartialEq, Default)]
pub struct SlamStatus {
    /// `full`, `mapping-only`, `localization-only` or `action-only`.
    pub mode: String,
    /// Effective sample size of the particles.
    pub n_eff: f64,
    /// Particles.
    pub particles: usize,
    /// Scans processed.
    pub scans: u64,
    /// Scans dropped because SLAM was still busy with an earlier one.
    pub scans_dropped: u64,
    /// Mean time per SLAM update, ms.
    pub update_ms: f64,
    /// Whether global localization is still converging.
    pub global: bool,
}

/// Everything `GET /api/status` returns.
#[derive(Debug, Clone, Serialize, PartialEq, Default)]
pub struct Status {
    /// Robot time, s.
    pub time_s: f64,
    /// The link.
    pub link: LinkHealth,
    /// SLAM.
    pub slam: SlamStatus,
    /// The current pose estimate.
    pub pose: PoseDto,
    /// Where the robot really is, when the link knows (the simulator).
    pub truth: Option<PoseDto>,
    /// Navigation.
    pub navigation: NavStatus,
    /// Exploration (not available until the exploration state machine lands).
    pub exploration: ExplorationStatus,
    /// Emergency stop engaged.
    pub estop: bool,
    /// Why the autonomy is paused: a device of the link is down (the robot is stopped).
    pub paused: Option<String>,
    /// Teleop in control.
    pub teleop: bool,
    /// Control steps per second of wall time.
    pub control_hz: f64,
    /// Contacts the simulated robot made with walls.
    pub contacts: Option<u64>,
    /// How far the simulated robot really drove, m.
    pub truth_distance_m: Option<f64>,
    /// Why the robot loop failed, once it has: the motors were stopped, the loop is gone and
    /// the server is shutting down.
    pub failure: Option<String>,
}

/// Exploration's part of the status.
#[derive(Debug, Clone, Serialize, PartialEq, Default)]
pub struct ExplorationStatus {
    /// Whether exploration can be started (always, now).
    pub available: bool,
    /// Whether an exploration is running.
    pub active: bool,
    /// `INITIALIZING`, `EXPLORING_MAP`, `RETURNING_HOME`, `COMPLETED_EXPLORATION` or
    /// `FAILED_EXPLORATION`; `null` before the first start.
    pub state: Option<ExplorationState>,
    /// The LCM `exploration_status_t` codes of the state and the status.
    pub state_code: Option<i8>,
    /// In progress 0, complete 1, failed 2.
    pub status_code: Option<i8>,
    /// Why the last transition happened.
    pub reason: Option<String>,
    /// Every transition so far.
    pub transitions: Vec<Transition>,
    /// Reachable frontiers at the last detection.
    pub frontiers: usize,
    /// Frontier goals given up on.
    pub blacklist: Vec<PoseDto>,
    /// Where it started and returns to.
    pub home: Option<PoseDto>,
    /// Robot time since the start, s.
    pub elapsed_s: f64,
    /// Area the map knows as free, m².
    pub mapped_m2: f64,
    /// Share of the world's reachable free space the map knows as free, where the link knows
    /// the world (the simulator).
    pub coverage: Option<f64>,
    /// Frontier detection time per update, ms.
    pub frontier_ms: Option<TimingDto>,
}

/// Mean and maximum of a timing, ms.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Default)]
pub struct TimingDto {
    /// Mean.
    pub mean: f64,
    /// Maximum.
    pub max: f64,
}

/// A frontier for the overlay.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Default)]
pub struct FrontierDto {
    /// Centroid, m.
    pub x: f64,
    /// Centroid, m.
    pub y: f64,
    /// Length, m.
    pub size_m: f64,
    /// Driven distance from the robot, m.
    pub path_distance_m: f64,
}

/// The senders of every stream (the runtime's side).
pub struct Publishers {
    /// The robot's status.
    pub status: watch::Sender<Status>,
    /// The fused pose, every control step.
    pub pose: watch::Sender<PoseUpdate>,
    /// SLAM's map.
    pub map: watch::Sender<Arc<MapSnapshot>>,
    /// SLAM's particles (x, y, heading, weight).
    pub particles: watch::Sender<Arc<Vec<[f32; 4]>>>,
    /// The latest lidar scan.
    pub scan: watch::Sender<Arc<ScanUpdate>>,
    /// The path being followed.
    pub path: watch::Sender<Arc<Vec<PoseDto>>>,
    /// The firmware loop's recent telemetry.
    pub telemetry: watch::Sender<Arc<Vec<TelemetrySample>>>,
    /// Exploration's frontiers.
    pub frontiers: watch::Sender<Arc<Vec<FrontierDto>>>,
}

/// The receivers (the API's side); cheap to clone.
#[derive(Clone)]
pub struct Streams {
    /// The robot's status.
    pub status: watch::Receiver<Status>,
    /// The fused pose, every control step.
    pub pose: watch::Receiver<PoseUpdate>,
    /// SLAM's map.
    pub map: watch::Receiver<Arc<MapSnapshot>>,
    /// SLAM's particles (x, y, heading, weight).
    pub particles: watch::Receiver<Arc<Vec<[f32; 4]>>>,
    /// The latest lidar scan.
    pub scan: watch::Receiver<Arc<ScanUpdate>>,
    /// The path being followed.
    pub path: watch::Receiver<Arc<Vec<PoseDto>>>,
    /// The firmware loop's recent telemetry.
    pub telemetry: watch::Receiver<Arc<Vec<TelemetrySample>>>,
    /// Exploration's frontiers.
    pub frontiers: watch::Receiver<Arc<Vec<FrontierDto>>>,
}

/// A connected pair of publishers and streams, starting from `map`.
pub fn channels(map: MapSnapshot) -> (Publishers, Streams) {
    let (status, status_rx) = watch::channel(Status::default());
    let (pose, pose_rx) = watch::channel(PoseUpdate::default());
    let (map, map_rx) = watch::channel(Arc::new(map));
    let (particles, particles_rx) = watch::channel(Arc::new(Vec::new()));
    let (scan, scan_rx) = watch::channel(Arc::new(ScanUpdate::default()));
    let (path, path_rx) = watch::channel(Arc::new(Vec::new()));
    let (telemetry, telemetry_rx) = watch::channel(Arc::new(Vec::new()));
    let (frontiers, frontiers_rx) = watch::channel(Arc::new(Vec::new()));
    (
        Publishers {
            status,
            pose,
            map,
            particles,
            scan,
            path,
            telemetry,
            frontiers,
        },
        Streams {
            status: status_rx,
            pose: pose_rx,
            map: map_rx,
            particles: particles_rx,
            scan: scan_rx,
            path: path_rx,
            telemetry: telemetry_rx,
            frontiers: frontiers_rx,
        },
    )
}
