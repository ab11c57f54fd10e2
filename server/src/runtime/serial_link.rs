//! The real robot as a [`Link`]: a Pico and an RPLidar on their serial ports
//! ([`crate::hw`]), each on its own tokio task, their telemetry and scans merged into one event
//! stream. Its clock is Unix time, which timesync sets the Pico's to.

use super::link::{Link, LinkEvent, LinkHealth, RateMeter};
use crate::hw::{self, SharedHealth};
use mbot_firmware::protocol::Message;
use robot_core::geometry::Pose2;
use std::path::PathBuf;
use std::sync::mpsc::{channel, Receiver};
use tokio::sync::mpsc::{unbounded_channel, UnboundedSender};

/// The lidar's range: RPLidar A1/A2 measure to 12 m.
const LIDAR_MAX_RANGE_M: f32 = 12.0;

/// A Pico and a lidar on serial ports.
pub struct SerialLink {
    commands: UnboundedSender<Message>,
    events: Option<Receiver<LinkEvent>>,
    pico: SharedHealth,
    lidar: SharedHealth,
    rates: RateMeter,
}

impl SerialLink {
    /// Opens (and keeps reopening) both ports; must be called inside a tokio runtime.
    pub fn start(pico_port: PathBuf, lidar_port: PathBuf) -> Self {
        let (cmd_tx, cmd_rx) = unbounded_channel();
        let (ev_tx, ev_rx) = channel();
        let (pico, lidar) = (SharedHealth::default(), SharedHealth::default());
        tokio::spawn(hw::pico::run(
            pico_port,
            cmd_rx,
            ev_tx.clone(),
            pico.clone(),
        ));
        tokio::spawn(hw::lidar::run(
            lidar_port,
            LIDAR_MAX_RANGE_M,
            ev_tx,
            lidar.clone(),
        ));
        SerialLink {
            commands: cmd_tx,
            events: Some(ev_rx),
            pico,
            lidar,
            rates: RateMeter::default(),
        }
    }
}

impl Link for SerialLink {
    fn send(&self, msg: Message) {
        // Only fails once the Pico's task has ended, with the link.
        let _ = self.commands.send(msg);
    }

    fn now_us(&self) -> i64 {
        hw::unix_us()
    }

    fn initial_pose(&self) -> Pose2 {
        Pose2::default()
    }

    fn health(&self) -> LinkHealth {
        let (pico, lidar) = (self.pico.get(), self.lidar.get());
        let [telemetry_hz, scan_hz] = self.rates.rates([pico.ticks, lidar.frames]);
        LinkHealth {
            kind: "serial",
            connected: pico.connected,
            lidar_connected: lidar.connected,
            telemetry_hz,
            scan_hz,
            dropped_frames: pico.corrupt_frames + lidar.corrupt_frames,
            garbage_bytes: pico.garbage_bytes + lidar.garbage_bytes,
            frames: pico.frames,
            firmware: pico.firmware,
            lidar: lidar.identity,
            last_error: pico
                .last_error
                .map(|e| format!("pico: {e}"))
                .or(lidar.last_error.map(|e| format!("lidar: {e}"))),
        }
    }

    fn events(&mut self) -> Option<Receiver<LinkEvent>> {
        self.events.take()
    }
}
