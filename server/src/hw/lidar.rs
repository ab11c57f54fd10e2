//! The RPLidar on its serial port: stop, health (reset on an error), info, motor on (DTR low for
//! the A1's USB adapter, MOTOR_PWM for the A2), SCAN, then one scan per rotation to the runtime.
//! A lidar that goes quiet, or sends without completing rotations (a stalled motor), is
//! reported and restarted; a port that disappears is reopened. When the link closes, the lidar
//! is stopped and its motor switched off.

use super::rplidar::{self, Command, Descriptor, Health, Info, ScanDecoder};
use super::{unix_us, Device, SharedHealth};
use crate::runtime::link::LinkEvent;
use std::path::PathBuf;
use std::sync::mpsc::Sender;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::{SerialPort, SerialStream};

const BAUD: u32 = 115_200;
const RETRY: Duration = Duration::from_millis(250);
/// No bytes for this long: the lidar stopped sending.
const QUIET: Duration = Duration::from_millis(500);
/// Bytes but no completed rotation for this long: the motor is not turning.
const NO_ROTATION: Duration = Duration::from_millis(1500);
/// How long an answer to a request may take.
const ANSWER: Duration = Duration::from_millis(500);
/// The A2's default motor duty.
const MOTOR_PWM: u16 = 660;

/// Why a session with the lidar ended.
enum End {
    /// The port is gone: reopen it.
    Port(String),
    /// The lidar misbehaved: restart it on the same port.
    Device(String),
    /// The link was dropped.
    Stop,
}

/// Runs the lidar's port until `close` says so (it is acknowledged on `closed`) or `events`
/// is gone.
pub async fn run(
    path: PathBuf,
    max_range_m: f32,
    events: Sender<LinkEvent>,
    health: SharedHealth,
    mut close: tokio::sync::watch::Receiver<bool>,
    closed: std::sync::mpsc::Sender<()>,
) {
    let mut port = None;
    let work = async {
        loop {
            let p = match SerialStream::open(&tokio_serial::new(path.to_string_lossy(), BAUD)) {
                Ok(p) => port.insert(p),
                Err(e) => {
                    health.update(|h| h.last_error = Some(format!("{}: {e}", path.display())));
                    tokio::time::sleep(RETRY).await;
                    continue;
                }
            };
            loop {
                match session(p, max_range_m, &events, &health).await {
                    End::Stop => return,
                    End::Device(reason) => health.went_down(Device::Lidar, &events, reason),
                    End::Port(reason) => {
                        health.went_down(Device::Lidar, &events, reason);
                        break;
                    }
                }
                tokio::time::sleep(RETRY).await;
            }
            port = None;
            tokio::time::sleep(RETRY).await;
        }
    };
    tokio::select! {
        () = work => {}
        _ = close.wait_for(|c| *c) => {}
    }
    if let Some(p) = &mut port {
        // Stop scanning, the A2's motor off, and DTR high: the A1's adapter stops its motor.
        let _ = send(p, &rplidar::request(Command::Stop)).await;
        let _ = send(p, &rplidar::motor_pwm_request(0)).await;
        let _ = p.write_data_terminal_ready(true);
    }
    let _ = closed.send(());
}

/// Start-up and scanning, until something goes wrong.
async fn session(
    port: &mut SerialStream,
    max_range_m: f32,
    events: &Sender<LinkEvent>,
    health: &SharedHealth,
) -> End {
    match start(port).await {
        Ok(identity) => health.update(|h| h.identity = Some(identity)),
        Err(end) => return end,
    }
    let mut decoder = ScanDecoder::new(max_range_m);
    let mut buf = [0u8; 2048];
    let mut last_rotation = Instant::now();
    loop {
        let read = tokio::time::timeout(QUIET, port.read(&mut buf)).await;
        let n = match read {
            Err(_) => {
                return End::Device(format!(
                    "the lidar sent nothing for {} ms",
                    QUIET.as_millis()
                ))
            }
            Ok(Ok(0)) => return End::Port("the lidar's port closed".into()),
            Ok(Ok(n)) => n,
            Ok(Err(e)) => return End::Port(format!("lidar read failed: {e}")),
        };
        let mut closed = false;
        let mut rotations = 0;
        decoder.feed(&buf[..n], unix_us(), |scan| {
            rotations += 1;
            closed |= events.send(LinkEvent::Scan(scan)).is_err();
        });
        if closed {
            return End::Stop;
        }
        if rotations > 0 {
            last_rotation = Instant::now();
            if !health.came_up(Device::Lidar, events) {
                return End::Stop;
            }
        } else if last_rotation.elapsed() > NO_ROTATION {
            return End::Device(format!(
                "no rotation completed for {} ms: is the motor turning?",
                NO_ROTATION.as_millis()
            ));
        }
        let stats = decoder.stats();
        health.update(|h| {
            h.frames = stats.rotations;
            h.garbage_bytes = stats.garbage_bytes;
            h.corrupt_frames = stats.bad_nodes;
        });
    }
}

/// Stop, health (reset on error), info, motor on, SCAN; the lidar's identity.
async fn start(port: &mut SerialStream) -> Result<String, End> {
    send(port, &rplidar::request(Command::Stop)).await?;
    tokio::time::sleep(Duration::from_millis(20)).await;
    drain(port).await?;
    send(port, &rplidar::request(Command::GetHealth)).await?;
    let mut health = [0u8; 3];
    answer(port, Descriptor::HEALTH, &mut health).await?;
    let health = Health::decode(&health);
    if health.status == 2 {
        send(port, &rplidar::request(Command::Reset)).await?;
        tokio::time::sleep(Duration::from_secs(1)).await;
        drain(port).await?;
        return Err(End::Device(format!(
            "the lidar reports error {:#06x}; it was reset",
            health.error_code
        )));
    }
    send(port, &rplidar::request(Command::GetInfo)).await?;
    let mut info = [0u8; 20];
    answer(port, Descriptor::INFO, &mut info).await?;
    let info = Info::decode(&info);
    // The A1's adapter runs the motor while DTR is low; a pseudo-terminal has no DTR.
    let _ = port.write_data_terminal_ready(false);
    send(port, &rplidar::motor_pwm_request(MOTOR_PWM)).await?;
    send(port, &rplidar::request(Command::Scan)).await?;
    let mut none = [0u8; 0];
    answer(port, Descriptor::SCAN, &mut none).await?;
    Ok(format!(
        "RPLidar model {:#04x}, firmware {}.{:02}, hardware {}{}",
        info.model,
        info.firmware[1],
        info.firmware[0],
        info.hardware,
        if health.status == 1 {
            format!(", health warning {:#06x}", health.error_code)
        } else {
            String::new()
        }
    ))
}

async fn send(port: &mut SerialStream, bytes: &[u8]) -> Result<(), End> {
    port.write_all(bytes)
        .await
        .map_err(|e| End::Port(format!("lidar write failed: {e}")))
}

/// Reads and drops whatever is waiting; a lidar that will not be quiet is an error.
async fn drain(port: &mut SerialStream) -> Result<(), End> {
    let mut buf = [0u8; 1024];
    let started = Instant::now();
    loop {
        if started.elapsed() > ANSWER {
            return Err(End::Device("the lidar does not stop sending".into()));
        }
        match tokio::time::timeout(Duration::from_millis(20), port.read(&mut buf)).await {
            Err(_) => return Ok(()),
            Ok(Ok(0)) => return Err(End::Port("the lidar's port closed".into())),
            Ok(Ok(_)) => {}
            Ok(Err(e)) => return Err(End::Port(format!("lidar read failed: {e}"))),
        }
    }
}

/// Reads the descriptor `expected` (skipping bytes before it) and then `data`.
async fn answer(port: &mut SerialStream, expected: Descriptor, data: &mut [u8]) -> Result<(), End> {
    let deadline = tokio::time::Instant::now() + ANSWER;
    let mut window = [0u8; 7];
    let mut have = 0;
    let mut byte = [0u8; 1];
    let no_answer = || End::Device(format!("no answer from the lidar (expected {expected:?})"));
    loop {
        read_exact(port, &mut byte, deadline)
            .await
            .map_err(|e| e.unwrap_or_else(no_answer))?;
        if have < 7 {
            window[have] = byte[0];
            have += 1;
        } else {
            window.rotate_left(1);
            window[6] = byte[0];
        }
        if have == 7 && Descriptor::decode(&window) == Some(expected) {
            break;
        }
    }
    read_exact(port, data, deadline)
        .await
        .map_err(|e| e.unwrap_or_else(no_answer))
}

/// `Err(None)` on timeout.
async fn read_exact(
    port: &mut SerialStream,
    buf: &mut [u8],
    deadline: tokio::time::Instant,
) -> Result<(), Option<End>> {
    match tokio::time::timeout_at(deadline, port.read_exact(buf)).await {
        Err(_) => Err(None),
        Ok(Ok(_)) => Ok(()),
        Ok(Err(e)) => Err(Some(End::Port(format!("lidar read failed: {e}")))),
    }
}
