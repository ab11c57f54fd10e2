//! The Pico on its serial port: MBot protocol frames both ways. On every (re)connect the first
//! command is a stop, then the odometry is set to where it last was (a Pico that rebooted
//! starts from zero) and the clock is synced; commands queued while the port was away are
//! dropped, never replayed. The Pico counts as up while odometry arrives: one that goes quiet
//! on an open port is down too, and is told to stop.

use super::{unix_us, Device, SharedHealth};
use crate::runtime::link::LinkEvent;
use mbot_firmware::protocol::{Decoder, Message, Pose2D, Twist2D};
use std::path::PathBuf;
use std::sync::mpsc::Sender;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt, WriteHalf};
use tokio::sync::mpsc::UnboundedReceiver;
use tokio_serial::SerialStream;

/// The stock firmware's nominal rate (USB CDC ignores it).
const BAUD: u32 = 115_200;
/// Between attempts to open a missing port.
const RETRY: Duration = Duration::from_millis(250);
/// No odometry for this long: the Pico is down (its ticks come at 25 or 220 Hz).
const SILENT: Duration = Duration::from_millis(300);
/// Odometry ticks without botlab's controller telemetry after which the firmware is the stock
/// one (a second at 220 Hz; the controller telemetry comes with every tick).
const STOCK_AFTER_TICKS: u64 = 220;
/// A write the port does not take in this long: the Pico stopped reading.
const WRITE_LIMIT: Duration = Duration::from_millis(500);

/// What the link asks of the Pico's task.
pub enum PicoCommand {
    /// Send a message (dropped while the port is away).
    Send(Message),
    /// Send these last messages, then close the port and acknowledge.
    Close(Vec<Message>, std::sync::mpsc::Sender<()>),
}

/// Runs the Pico's port until told to close or the command channel closes.
pub async fn run(
    path: PathBuf,
    mut commands: UnboundedReceiver<PicoCommand>,
    events: Sender<LinkEvent>,
    health: SharedHealth,
) {
    let mut last_odometry: Option<Pose2D> = None;
    loop {
        let port = match SerialStream::open(&tokio_serial::new(path.to_string_lossy(), BAUD)) {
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
        if let Err(e) = greet(&mut writer, last_odometry).await {
            health.update(|h| h.last_error = Some(e));
            if wait_or_closed(&mut commands, RETRY).await {
                return;
            }
            continue;
        }
        // Found out again: the Pico may have been flashed meanwhile.
        health.update(|h| h.firmware = None);
        let mut decoder = Decoder::new();
        let mut ticks_here = 0u64;
        let mut last_tick = Instant::now();
        let mut buf = [0u8; 1024];
        let mut check = tokio::time::interval(Duration::from_millis(50));
        let reason = loop {
            tokio::select! {
                read = reader.read(&mut buf) => match read {
                    Ok(0) => break "the port closed".to_string(),
                    Ok(n) => {
                        let (mut ticks, mut ours) = (0, false);
                        decoder.feed(&buf[..n], |msg| {
                            match msg {
                                Message::Odometry(p) => {
                                    last_odometry = Some(p);
                                    ticks += 1;
                                }
                                Message::Telemetry(_) => ours = true,
                                _ => {}
                            }
                            // The runtime may be gone already while its link, still to be
                            // dropped, has the last stop to send: the task ends with the
                            // link's commands, not with the events.
                            let _ = events.send(LinkEvent::Telemetry(msg));
                        });
                        ticks_here += ticks;
                        let stats = decoder.stats();
                        health.update(|h| {
                            h.ticks += ticks;
                            if ours {
                                h.firmware = Some("botlab");
                            } else if h.firmware.is_none() && ticks_here >= STOCK_AFTER_TICKS {
                                h.firmware = Some("stock");
                            }
                            h.frames = u64::from(stats.frames);
                            h.garbage_bytes = u64::from(stats.garbage_bytes);
                            h.corrupt_frames = u64::from(stats.bad_headers) + u64::from(stats.bad_checksums);
                        });
                        if ticks > 0 {
                            last_tick = Instant::now();
                            health.came_up(Device::Pico, &events);
                        }
                    }
                    Err(e) => break format!("read failed: {e}"),
                },
                command = commands.recv() => match command {
                    Some(PicoCommand::Send(msg)) => {
                        if let Err(e) = write_all(&mut writer, &[msg]).await {
                            break e;
                        }
                    }
                    Some(PicoCommand::Close(last, ack)) => {
                        let _ = write_all(&mut writer, &last).await;
                        let _ = ack.send(());
                        return;
                    }
                    None => return,
                },
                _ = check.tick() => {
                    if health.is_connected() && last_tick.elapsed() > SILENT {
                        let why = format!("no odometry for {} ms", SILENT.as_millis());
                        health.went_down(Device::Pico, &events, why);
                        // Whatever the Pico still hears: stop, and again a stop first when
                        // it is back.
                        if greet(&mut writer, last_odometry).await.is_err() {
                            break "write failed".into();
                        }
                    }
                }
            }
        };
        health.went_down(Device::Pico, &events, reason);
        if wait_or_closed(&mut commands, RETRY).await {
            return;
        }
    }
}

/// A stop, the odometry where it was, the clock.
async fn greet(
    writer: &mut WriteHalf<SerialStream>,
    odometry: Option<Pose2D>,
) -> Result<(), String> {
    let now = unix_us();
    let mut greeting = vec![Message::VelCmd(Twist2D {
        utime: now,
        vx: 0.0,
        vy: 0.0,
        wz: 0.0,
    })];
    if let Some(p) = odometry {
        greeting.push(Message::OdometryReset(Pose2D { utime: now, ..p }));
    }
    greeting.push(Message::Timesync { utime: now });
    write_all(writer, &greeting).await
}

async fn write_all(
    writer: &mut WriteHalf<SerialStream>,
    messages: &[Message],
) -> Result<(), String> {
    let mut out = Vec::with_capacity(96 * messages.len());
    let mut frame = [0u8; 128];
    for m in messages {
        if let Ok(n) = m.encode(&mut frame) {
            out.extend_from_slice(&frame[..n]);
        }
    }
    let write = async {
        writer.write_all(&out).await?;
        writer.flush().await
    };
    match tokio::time::timeout(WRITE_LIMIT, write).await {
        Ok(Ok(())) => Ok(()),
        Ok(Err(e)) => Err(format!("write failed: {e}")),
        Err(_) => Err(format!(
            "the port took no bytes for {} ms",
            WRITE_LIMIT.as_millis()
        )),
    }
}

/// Waits `d`, dropping commands meanwhile; true when told to close.
async fn wait_or_closed(commands: &mut UnboundedReceiver<PicoCommand>, d: Duration) -> bool {
    let deadline = tokio::time::Instant::now() + d;
    loop {
        tokio::select! {
            c = commands.recv() => match c {
                None => return true,
                Some(PicoCommand::Close(_, ack)) => {
                    let _ = ack.send(());
                    return true;
                }
                Some(PicoCommand::Send(_)) => {}
            },
            _ = tokio::time::sleep_until(deadline) => return false,
        }
    }
}
