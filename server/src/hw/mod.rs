//! The real robot's devices on their serial ports: the Pico (the MBot protocol, stock firmware
//! or botlab's) and the RPLidar. Each runs as a tokio task that opens its port, keeps it open,
//! and reopens it when it disappears; what they receive goes to the runtime as link events.

pub mod lidar;
pub mod pico;
pub mod rplidar;

use std::sync::{Arc, Mutex};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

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

/// How one port is doing, shared between its task and the link's health.
#[derive(Debug, Clone, Default)]
pub struct PortHealth {
    /// Open and talking.
    pub connected: bool,
    /// Frames decoded (Pico) or rotations completed (lidar).
    pub frames: u64,
    /// Odometry messages: one per firmware tick (Pico).
    pub ticks: u64,
    /// `botlab` once its controller telemetry arrives, `stock` after a second of odometry
    /// without it (Pico).
    pub firmware: Option<&'static str>,
    /// Bytes skipped while looking for a frame or node.
    pub garbage_bytes: u64,
    /// Frames with a bad header or payload checksum (Pico), or bad nodes (lidar).
    pub corrupt_frames: u64,
    /// Times the port was (re)opened.
    pub connects: u64,
    /// The last problem.
    pub last_error: Option<String>,
    /// When data last arrived.
    pub last_data: Option<Instant>,
    /// What the device said about itself (the lidar's model and health).
    pub identity: Option<String>,
}

/// A [`PortHealth`] behind a lock, tolerant of a poisoned one (health is only reported).
#[derive(Debug, Clone, Default)]
pub struct SharedHealth(Arc<Mutex<PortHealth>>);

impl SharedHealth {
    /// Changes it.
    pub fn update(&self, f: impl FnOnce(&mut PortHealth)) {
        match self.0.lock() {
            Ok(mut h) => f(&mut h),
            Err(poisoned) => f(&mut poisoned.into_inner()),
        }
    }

    /// A copy.
    pub fn get(&self) -> PortHealth {
        match self.0.lock() {
            Ok(h) => h.clone(),
            Err(poisoned) => poisoned.into_inner().clone(),
        }
    }
}

/// Unix time, µs: the robot's clock once timesync has set the Pico's.
pub fn unix_us() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as i64)
}
