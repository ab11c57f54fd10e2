//! Where the robot is: a [`Link`] carries commands to the robot's Pico and brings its telemetry
//! and lidar scans back. The runtime does not know which link it has.

use mbot_firmware::protocol::Message;
use robot_core::geometry::Pose2;
use robot_core::scan::{LidarScan, StampedPose};
use robot_core::sim::ReachableArea;
use serde::Serialize;
use std::sync::mpsc::Receiver;
use std::sync::Mutex;
use std::time::Instant;

/// The robot's devices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Device {
    /// The control board.
    Pico,
    /// The lidar.
    Lidar,
}

impl Device {
    /// Its name in messages.
    pub fn name(self) -> &'static str {
        match self {
            Device::Pico => "pico",
            Device::Lidar => "lidar",
        }
    }
}

/// What a link delivers.
#[derive(Debug, Clone)]
pub enum LinkEvent {
    /// A telemetry message from the Pico.
    Telemetry(Message),
    /// One lidar rotation.
    Scan(LidarScan),
    /// Where the robot really is (only a simulator knows).
    Truth(StampedPose),
    /// A device came up (again). The Pico's link has already sent it a stop.
    DeviceUp(Device),
    /// A device went away or stopped sending, and why.
    DeviceDown(Device, String),
}

/// How the link is doing, for the status and the dashboard.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct LinkHealth {
    /// `sim`, `serial` or `replay`.
    pub kind: &'static str,
    /// Whether the Pico (or the simulator) is there.
    pub connected: bool,
    /// Whether the lidar sends rotations.
    pub lidar_connected: bool,
    /// Telemetry ticks (odometry messages) per second of wall time (N times the robot's rate
    /// at `--speed N`).
    pub telemetry_hz: f64,
    /// Lidar rotations per second of wall time.
    pub scan_hz: f64,
    /// Pico frames dropped for a bad header or checksum, and lidar nodes out of range, since
    /// the start.
    pub dropped_frames: u64,
    /// Bytes skipped on both ports to find the next frame or node.
    pub garbage_bytes: u64,
    /// Frames decoded from the Pico's port since the start (0 on the simulator, which sends
    /// no bytes).
    pub frames: u64,
    /// `botlab` (its controller telemetry arrives) or `stock`, once known.
    pub firmware: Option<&'static str>,
    /// What the lidar said about itself.
    pub lidar: Option<String>,
    /// The last problem, if any.
    pub last_error: Option<String>,
}

/// Rates from counters, measured over windows of at least a second of wall time.
#[derive(Debug)]
pub struct RateMeter {
    mark: Mutex<(Instant, [u64; 2], [f64; 2])>,
}

impl Default for RateMeter {
    fn default() -> Self {
        RateMeter {
            mark: Mutex::new((Instant::now(), [0; 2], [0.0; 2])),
        }
    }
}

impl RateMeter {
    /// The rates of two counters: the last full window's.
    pub fn rates(&self, counts: [u64; 2]) -> [f64; 2] {
        let Ok(mut mark) = self.mark.lock() else {
            return [0.0; 2];
        };
        let wall_s = mark.0.elapsed().as_secs_f64();
        if wall_s >= 1.0 {
            let per_s = |k: usize| counts[k].saturating_sub(mark.1[k]) as f64 / wall_s;
            *mark = (Instant::now(), counts, [per_s(0), per_s(1)]);
        }
        mark.2
    }
}

/// A connection to a robot.
pub trait Link: Send {
    /// Sends a message to the Pico; never blocks.
    fn send(&self, msg: Message);
    /// The robot's clock, µs: what telemetry is stamped with and timesync carries.
    fn now_us(&self) -> i64;
    /// Where SLAM should start: the simulator's world start, the origin on a real robot.
    fn initial_pose(&self) -> Pose2;
    /// The link's health.
    fn health(&self) -> LinkHealth;
    /// The runtime has acted on what the robot did and lets it run up to this robot time, µs.
    /// A simulated robot waits for it, so that a busy machine slows the simulation down instead
    /// of changing its outcome; a real robot waits for no one.
    fn pace(&self, _until_us: i64) {}
    /// Takes the event stream (once).
    fn events(&mut self) -> Option<Receiver<LinkEvent>>;
    /// Collisions so far, where the link can know (a simulator).
    fn contacts(&self) -> Option<u64> {
        None
    }
    /// How far the robot really drove, where the link can know (a simulator), m.
    fn truth_distance_m(&self) -> Option<f64> {
        None
    }
    /// The free space the robot can reach, where the link knows the world (a simulator): what
    /// exploration's coverage is measured against.
    fn reachable_area(&self) -> Option<&ReachableArea> {
        None
    }
}
