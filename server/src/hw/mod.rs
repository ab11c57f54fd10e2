//! The real robot's devices on their serial ports: the Pico (the MBot protocol, stock firmware
//! or botlab's) and the RPLidar. Each runs as a tokio task that opens its port, keeps it open,
//! and reopens it when it disappears; what they receive goes to the runtime as link events.

pub mod camera;
pub mod lidar;
pub mod pico;
pub mod rplidar;
pub mod serial_link;

pub use serial_link::SerialLink;

use crate::runtime::link::{Device, LinkEvent};
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::time::{SystemTime, UNIX_EPOCH};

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
    /// The last problem.
    pub last_error: Option<String>,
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

    /// Whether the device is up.
    pub fn is_connected(&self) -> bool {
        let mut connected = false;
        self.update(|h| connected = h.connected);
        connected
    }

    /// The device shows it works: up, and, if it was down, its error cleared and the runtime
    /// told. False once the runtime is gone.
    pub fn came_up(&self, device: Device, events: &Sender<LinkEvent>) -> bool {
        let mut was_up = true;
        self.update(|h| {
            was_up = std::mem::replace(&mut h.connected, true);
            if !was_up {
                h.last_error = None;
            }
        });
        was_up || events.send(LinkEvent::DeviceUp(device)).is_ok()
    }

    /// The device stopped working, and why; the runtime is told if it was up.
    pub fn went_down(&self, device: Device, events: &Sender<LinkEvent>, reason: String) {
        let mut was_up = false;
        self.update(|h| {
            was_up = std::mem::replace(&mut h.connected, false);
            h.last_error = Some(reason.clone());
        });
        if was_up {
            let _ = events.send(LinkEvent::DeviceDown(device, reason));
        }
    }
}

/// Unix time, µs: the robot's clock once timesync has set the Pico's.
pub fn unix_us() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as i64)
}
