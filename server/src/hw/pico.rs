//! The Pico on its serial port: MBot protocol frames both ways. On every (re)connect the first
//! command is a stop, then the odometry is set to where it last was (a Pico that rebooted
//! starts from zero) and the clock is synced; commands queued while the port was away are
//! dropped, never replayed.

use super::{unix_us, Device, SharedHealth};
use crate::runtime::link::LinkEvent;
use mbot_firmware::protocol::{Decoder, Message, Pose2D, Twist2D};
use std::path::PathBuf;
use std::sync::mpsc::Sender;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::mpsc::UnboundedReceiver;

/// The stock firmware's nominal rate (USB CDC ignores it).
const BAUD: u32 = 115_200;
/// Between attempts to open a missing port.
const RETRY: Duration = Duration::from_millis(250);
/// No telemetry for this long, though timesync went out: reported (the port stays open).
const SILENT: Duration = Duration::from_secs(1);
/// Odometry ticks without botlab's controller telemetry after which the firmware is the stock
/// one (a second at its 220 Hz).
const STOCK_AFTER_TICKS: u64 = 220;

/// Runs the Pico's port until the command channel closes (the link was dropped).
pub async fn run(
    path: PathBuf,
    mut commands: UnboundedReceiver<Message>,
    events: Sender<LinkEvent>,
    health: SharedHealth,
) {
    let mut decoder = Decoder::new();
    let mut last_odometry: Option<Pose2D> = None;
    loop {
        let port = match tokio_serial::SerialStream::open(&tokio_serial::new(
            path.to_string_lossy(),
            BAUD,
        )) {
            Ok(p) => p,
            Err(e) => {
                health.update(|h| h.last_error = Some(format!("{}: {e}", path.display())));
                if wait_or_closed(&mut commands, RETRY).await {
                    return;
                }
                continue;
            }
        };
        let (mut reader, mut writer) = tokio::io::split(port);
        // Stale commands were meant for a robot that was not listening.
        while commands.try_recv().is_ok() {}
        let now = unix_us();
        let mut greeting = vec![Message::VelCmd(Twist2D {
            utime: now,
            vx: 0.0,
            vy: 0.0,
            wz: 0.0,
        })];
        if let Some(p) = last_odometry {
            greeting.push(Message::OdometryReset(Pose2D { utime: now, ..p }));
        }
        greeting.push(Message::Timesync { utime: now });
        if write_all(&mut writer, &greeting).await.is_err() {
            continue;
        }
        health.update(|h| {
            h.connected = true;
            h.connects += 1;
            h.last_error = None;
            h.last_data = None;
        });
        let _ = events.send(LinkEvent::DeviceUp(Device::Pico));
        let connected_at = Instant::now();
        let mut buf = [0u8; 1024];
        let mut check = tokio::time::interval(Duration::from_millis(250));
        let reason = loop {
            tokio::select! {
                read = reader.read(&mut buf) => match read {
                    Ok(0) => break "the port closed".to_string(),
                    Ok(n) => {
                        let (mut sent, mut ticks, mut ours) = (true, 0, false);
                        decoder.feed(&buf[..n], |msg| {
                            match msg {
                                Message::Odometry(p) => {
                                    last_odometry = Some(p);
                                    ticks += 1;
                                }
                                Message::Telemetry(_) => ours = true,
                                _ => {}
                            }
                            sent &= events.send(LinkEvent::Telemetry(msg)).is_ok();
                        });
                        if !sent {
                            return;
                        }
                        let stats = decoder.stats();
                        health.update(|h| {
                            h.ticks += ticks;
                            if ours {
                                h.firmware = Some("botlab");
                            } else if h.firmware.is_none() && h.ticks >= STOCK_AFTER_TICKS {
                                h.firmware = Some("stock");
                            }
                            h.frames = u64::from(stats.frames);
                            h.garbage_bytes = u64::from(stats.garbage_bytes);
                            h.corrupt_frames = u64::from(stats.bad_headers) + u64::from(stats.bad_checksums);
                            h.last_data = Some(Instant::now());
                        });
                    }
                    Err(e) => break format!("read failed: {e}"),
                },
                command = commands.recv() => match command {
                    Some(msg) => {
                        if let Err(e) = write_all(&mut writer, &[msg]).await {
                            break format!("write failed: {e}");
                        }
                    }
                    None => return,
                },
                _ = check.tick() => {
                    let last = health.get().last_data.unwrap_or(connected_at);
                    if last.elapsed() > SILENT {
                        health.update(|h| h.last_error = Some(format!("no telemetry for {:.1} s", last.elapsed().as_secs_f64())));
                    }
                }
            }
        };
        health.update(|h| {
            h.connected = false;
            h.last_error = Some(reason.clone());
        });
        let _ = events.send(LinkEvent::DeviceDown(Device::Pico, reason));
        if wait_or_closed(&mut commands, RETRY).await {
            return;
        }
    }
}

async fn write_all(
    writer: &mut (impl AsyncWriteExt + Unpin),
    messages: &[Message],
) -> std::io::Result<()> {
    let mut out = Vec::with_capacity(96 * messages.len());
    let mut frame = [0u8; 128];
    for m in messages {
        if let Ok(n) = m.encode(&mut frame) {
            out.extend_from_slice(&frame[..n]);
        }
    }
    writer.write_all(&out).await?;
    writer.flush().await
}

/// Waits `d`, dropping commands meanwhile; true when the channel closed.
async fn wait_or_closed(commands: &mut UnboundedReceiver<Message>, d: Duration) -> bool {
    let deadline = tokio::time::Instant::now() + d;
    loop {
        tokio::select! {
            c = commands.recv() => if c.is_none() { return true },
            _ = tokio::time::sleep_until(deadline) => return false,
        }
    }
}
