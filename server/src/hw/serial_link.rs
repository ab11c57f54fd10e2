//! The real robot as a [`Link`]: a Pico and an RPLidar on their serial ports
//! ([`crate::hw`]), each on its own tokio task, their telemetry and scans merged into one event
//! stream. Its clock is Unix time, which timesync sets the Pico's to.

use super::pico::PicoCommand;
use super::{self as hw, SharedHealth};
use crate::runtime::link::{Device, Link, LinkEvent, LinkHealth, RateMeter};
use mbot_firmware::protocol::{Message, MotorPwm, Twist2D};
use robot_core::geometry::Pose2;
use std::path::PathBuf;
use std::sync::mpsc::{channel, Receiver};
use std::time::Duration;
use tokio::sync::mpsc::{unbounded_channel, UnboundedSender};
use tracing::Instrument;

/// The lidar's range: RPLidar A1/A2 measure to 12 m.
const LIDAR_MAX_RANGE_M: f32 = 12.0;

/// How long closing waits for the last stop to be written and the lidar to be stopped.
const CLOSE_LIMIT: Duration = Duration::from_millis(500);

/// A Pico and a lidar on serial ports.
pub struct SerialLink {
    commands: UnboundedSender<PicoCommand>,
    close_lidar: tokio::sync::watch::Sender<bool>,
    lidar_closed: std::sync::mpsc::Receiver<()>,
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
        // Nothing is up until it has shown it: the autonomy waits for both.
        for device in [Device::Pico, Device::Lidar] {
            let _ = ev_tx.send(LinkEvent::DeviceDown(device, "not connected yet".into()));
        }
        let (pico, lidar) = (SharedHealth::default(), SharedHealth::default());
        let (close_lidar, close_rx) = tokio::sync::watch::channel(false);
        let (closed_tx, lidar_closed) = channel();
        tokio::spawn(
            hw::pico::run(pico_port, cmd_rx, ev_tx.clone(), pico.clone())
                .instrument(tracing::info_span!("pico")),
        );
        tokio::spawn(
            hw::lidar::run(
                lidar_port,
                LIDAR_MAX_RANGE_M,
                ev_tx,
                lidar.clone(),
                close_rx,
                closed_tx,
            )
            .instrument(tracing::info_span!("lidar")),
        );
        SerialLink {
            commands: cmd_tx,
            close_lidar,
            lidar_closed,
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
        let _ = self.commands.send(PicoCommand::Send(msg));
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

impl Drop for SerialLink {
    /// The last word to the Pico is a stop, written before the port closes; the lidar stops
    /// and its motor goes off. Waits a little for both, never for ever.
    fn drop(&mut self) {
        let utime = hw::unix_us();
        let stop = vec![
            Message::VelCmd(Twist2D {
                utime,
                vx: 0.0,
                vy: 0.0,
                wz: 0.0,
            }),
            Message::MotorPwmCmd(MotorPwm {
                utime,
                pwm: [0.0; 3],
            }),
        ];
        let (ack, written) = channel();
        let _ = self.commands.send(PicoCommand::Close(stop, ack));
        let _ = self.close_lidar.send(true);
        let _ = written.recv_timeout(CLOSE_LIMIT);
        let _ = self.lidar_closed.recv_timeout(CLOSE_LIMIT);
    }
}
