//! Where the robot is: a [`Link`] carries commands to the robot's Pico and brings its telemetry
//! and lidar scans back. The runtime does not know which link it has.

use mbot_firmware::protocol::Message;
use robot_core::geometry::Pose2;
use robot_core::scan::{LidarScan, StampedPose};
use robot_core::sim::ReachableArea;
use serde::Serialize;
use std::sync::mpsc::Receiver;

/// What a link delivers.
#[derive(Debug, Clone)]
pub enum LinkEvent {
    /// A telemetry message from the Pico.
    Telemetry(Message),
    /// One lidar rotation.
    Scan(LidarScan),
    /// Where the robot really is (only a simulator knows).
    Truth(StampedPose),
}

/// How the link is doing, for the status and the dashboard.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct LinkHealth {
    /// `sim`, `serial` or `replay`.
    pub kind: &'static str,
    /// Whether telemetry arrives.
    pub connected: bool,
    /// Telemetry ticks per second of wall time (N times the robot's rate at `--speed N`).
    pub telemetry_hz: f64,
    /// Lidar rotations per second of wall time.
    pub scan_hz: f64,
    /// Frames dropped (bad checksums, garbage) since the start.
    pub dropped_frames: u64,
    /// The last problem, if any.
    pub last_error: Option<String>,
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
