//! `botlab emulate`: the simulated MBot behind two pseudo-terminals, speaking the real byte
//! protocols — a Pico (the firmware library in the loop with the simulator's plant; `--stock`
//! for the stock firmware's open loop, no gain topics and no command timeout) and an RPLidar
//! (an A2: the simulator's lidar as SCAN nodes, streamed as they are measured, while MOTOR_PWM
//! keeps its motor on) — so `botlab serve
//! --serial DIR/pico --lidar DIR/lidar` drives it exactly as the real robot.
//!
//! It prints one JSON line with the two paths, then a JSON line per event. Lines on stdin
//! change it: `unplug pico|lidar`, `plug pico|lidar`, `garbage pico|lidar N` (N random bytes
//! between frames), `corrupt pico N` (the next N frames with a bad checksum), `silence lidar`
//! (it stops sending), `stall lidar` (its motor stops: nodes keep coming, rotations do not),
//! `resume lidar`, `status`, `quit`.

use crate::files::read_world;
use crate::hw::rplidar::{self, Command, Descriptor, Health, Info, Node};
use crate::hw::unix_us;
use anyhow::{bail, Context, Result};
use mbot_firmware::protocol::{ControlMode, Decoder, Message};
use rand::{Rng, SeedableRng};
use robot_core::robot::RobotGeometry;
use robot_core::sim::{SimConfig, Simulator};
use serde_json::json;
use serialport::{SerialPort, TTYPort};
use std::io::{BufRead, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// `botlab emulate`'s arguments.
#[derive(clap::Args, Debug)]
pub struct EmulateCli {
    /// The world: `maze`, `convex`, `warehouse` or a `.world` file.
    #[arg(default_value = "maze")]
    world: String,
    /// Seed of the simulator's noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Where the `pico` and `lidar` links to the pseudo-terminals go (made if missing).
    #[arg(long, default_value = "/tmp/botlab-emulate")]
    dir: PathBuf,
    /// Behave as the stock firmware: open loop, no gain or controller-telemetry topics, no
    /// command timeout (only the 1 s timesync rule).
    #[arg(long)]
    stock: bool,
}

/// One emulated serial device: its pseudo-terminal, while plugged in.
struct Port {
    master: TTYPort,
    /// The emulator's own handle on the device side, so the master reads block (instead of
    /// failing) while nobody has the device open.
    _device: TTYPort,
}

#[derive(Default)]
struct Device {
    port: Option<Port>,
    /// Random bytes to send between frames.
    garbage: usize,
    /// Frames still to corrupt.
    corrupt: usize,
    /// Whether the first message since the last plug was reported.
    greeted: bool,
}

#[derive(Default)]
struct State {
    pico: Device,
    lidar: Device,
    /// The lidar was told to SCAN (and not to STOP since).
    scanning: bool,
    /// The test's `silence lidar`: the lidar stops sending.
    silenced: bool,
    /// `stall lidar`: the motor stops, the head keeps measuring in one direction.
    stalled: bool,
    /// The lidar's motor was switched on (MOTOR_PWM above zero): no scan without it.
    lidar_motor: bool,
    /// Latency of each velocity command from the sender's stamp to the tick that applies it,
    /// µs.
    latencies_us: Vec<i64>,
    /// …and to its arrival, decoded: the transport's share, µs.
    arrivals_us: Vec<i64>,
    /// The simulator's last status line, for `status`.
    last_status: Option<serde_json::Value>,
    quit: bool,
}

type Shared = Arc<Mutex<State>>;

fn lock(shared: &Shared) -> MutexGuard<'_, State> {
    shared.lock().unwrap_or_else(|p| p.into_inner())
}

fn event(value: serde_json::Value) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{value}");
    let _ = out.flush();
}

/// Makes a pseudo-terminal and points `link` at its device side.
fn plug(link: &Path) -> Result<Port> {
    let (mut master, device) = TTYPort::pair().context("cannot make a pseudo-terminal")?;
    // Writes never wait: with nobody reading, the terminal's buffer fills and bytes are lost,
    // as on a USB port nobody has open; the simulation keeps real time.
    master.set_timeout(Duration::ZERO)?;
    let name = device
        .name()
        .context("the pseudo-terminal has no device name")?;
    // Opening it as a serial port puts the terminal in raw mode, so the line discipline neither
    // echoes nor translates bytes; closing it again releases its lock for the server.
    drop(
        serialport::new(&name, 115_200)
            .open_native()
            .with_context(|| format!("cannot open {name}"))?,
    );
    let tmp = link.with_extension("new");
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(&name, &tmp)
        .with_context(|| format!("cannot link {}", tmp.display()))?;
    std::fs::rename(&tmp, link).with_context(|| format!("cannot link {}", link.display()))?;
    Ok(Port {
        master,
        _device: device,
    })
}

/// Runs the emulator until `quit` or the end of stdin.
pub fn run(cli: EmulateCli) -> Result<bool> {
    let world = read_world(&cli.world)?;
    std::fs::create_dir_all(&cli.dir)
        .with_context(|| format!("cannot make {}", cli.dir.display()))?;
    let (pico_link, lidar_link) = (cli.dir.join("pico"), cli.dir.join("lidar"));
    let sim_config = SimConfig {
        seed: cli.seed,
        ..SimConfig::default()
    };
    let mut firmware = sim_config.calibrated_firmware();
    if cli.stock {
        firmware.controller.mode = ControlMode::FeedForward;
        firmware.watchdog.cmd_timeout_us = u64::MAX;
    }
    let sim = Simulator::new(
        RobotGeometry::default(),
        sim_config,
        firmware,
        world.world,
        world.start,
    );
    let shared: Shared = Arc::default();
    {
        let mut s = lock(&shared);
        s.pico.port = Some(plug(&pico_link)?);
        s.lidar.port = Some(plug(&lidar_link)?);
    }
    event(json!({"pico": pico_link, "lidar": lidar_link, "stock": cli.stock}));
    let (to_sim, from_pico) = channel();
    let stock = cli.stock;
    let readers = [
        spawn("pico-rx", {
            let shared = Arc::clone(&shared);
            move || pico_reader(&shared, &to_sim, stock)
        }),
        spawn("lidar-rx", {
            let shared = Arc::clone(&shared);
            move || lidar_reader(&shared)
        }),
        spawn("control", {
            let shared = Arc::clone(&shared);
            let links = (pico_link, lidar_link);
            move || control(&shared, &links)
        }),
    ];
    simulate(sim, &shared, &from_pico, stock);
    for r in readers.into_iter().flatten() {
        let _ = r.join();
    }
    Ok(true)
}

fn spawn(name: &str, f: impl FnOnce() + Send + 'static) -> Option<std::thread::JoinHandle<()>> {
    std::thread::Builder::new().name(name.into()).spawn(f).ok()
}

/// A clone of a device's master for reading, while it is plugged in.
fn reader_of(shared: &Shared, pick: fn(&mut State) -> &mut Device) -> Option<TTYPort> {
    let mut s = lock(shared);
    let mut port = pick(&mut s).port.as_ref()?.master.try_clone_native().ok()?;
    port.set_timeout(Duration::from_millis(50)).ok()?;
    Some(port)
}

/// Reads a device's master while it is plugged in, handing each chunk to `on_bytes`.
fn read_loop(
    shared: &Shared,
    pick: fn(&mut State) -> &mut Device,
    mut on_bytes: impl FnMut(&[u8]),
) {
    let mut buf = [0u8; 1024];
    while !lock(shared).quit {
        let Some(mut port) = reader_of(shared, pick) else {
            std::thread::sleep(Duration::from_millis(20));
            continue;
        };
        loop {
            let unplugged = {
                let mut s = lock(shared);
                s.quit || pick(&mut s).port.is_none()
            };
            if unplugged {
                break;
            }
            match port.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => on_bytes(&buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(_) => {
                    std::thread::sleep(Duration::from_millis(20));
                    break;
                }
            }
        }
    }
}

fn pico_reader(shared: &Shared, to_sim: &Sender<Message>, stock: bool) {
    let mut decoder = Decoder::new();
    read_loop(
        shared,
        |s| &mut s.pico,
        |bytes| {
            decoder.feed(bytes, |msg| {
            // The stock firmware drops topics it does not know.
            if stock && matches!(msg, Message::Gains(_) | Message::Calibration(_)) {
                return;
            }
            let mut s = lock(shared);
            if !s.pico.greeted {
                s.pico.greeted = true;
                event(json!({"event": "first_message", "device": "pico", "message": describe(&msg)}));
            }
            if let Message::VelCmd(v) = msg {
                s.arrivals_us.push(unix_us() - v.utime);
            }
            drop(s);
            let _ = to_sim.send(msg);
        });
        },
    );
}

/// A message as the events print it.
fn describe(msg: &Message) -> serde_json::Value {
    match msg {
        Message::VelCmd(v) => json!({"topic": "MBOT_VEL_CMD", "vx": v.vx, "wz": v.wz}),
        Message::MotorPwmCmd(p) => json!({"topic": "MBOT_MOTOR_PWM_CMD", "pwm": p.pwm}),
        Message::Timesync { .. } => json!({"topic": "MBOT_TIMESYNC"}),
        Message::OdometryReset(_) => json!({"topic": "MBOT_ODOMETRY_RESET"}),
        other => json!({"topic": other.topic()}),
    }
}

fn lidar_reader(shared: &Shared) {
    let mut pending: Vec<u8> = Vec::new();
    read_loop(
        shared,
        |s| &mut s.lidar,
        |bytes| {
            pending.extend_from_slice(bytes);
            loop {
                let Some(at) = pending.iter().position(|&b| b == rplidar::SYNC) else {
                    pending.clear();
                    return;
                };
                pending.drain(..at);
                if pending.len() < 2 {
                    return;
                }
                let command = Command::from_byte(pending[1]);
                // Requests with a payload: A5 cmd size payload checksum.
                let len = if pending[1] & 0x80 != 0 {
                    match pending.get(2) {
                        Some(&size) => 4 + usize::from(size),
                        None => return,
                    }
                } else {
                    2
                };
                if pending.len() < len {
                    return;
                }
                let request: Vec<u8> = pending.drain(..len).collect();
                if command == Some(Command::MotorPwm) && len == 6 {
                    // The A2's motor: it turns while the duty is above zero.
                    lock(shared).lidar_motor = u16::from_le_bytes([request[3], request[4]]) > 0;
                }
                answer_lidar(shared, command);
            }
        },
    );
}

fn answer_lidar(shared: &Shared, command: Option<Command>) {
    let mut s = lock(shared);
    let reply: Vec<u8> = match command {
        Some(Command::GetHealth) => [
            &Descriptor::HEALTH.encode()[..],
            &Health {
                status: 0,
                error_code: 0,
            }
            .encode(),
        ]
        .concat(),
        Some(Command::GetInfo) => [
            &Descriptor::INFO.encode()[..],
            &Info {
                model: 0x18,
                firmware: [29, 1],
                hardware: 7,
                serial: *b"botlab-emulated\0",
            }
            .encode(),
        ]
        .concat(),
        Some(Command::Scan) => {
            s.scanning = true;
            Descriptor::SCAN.encode().to_vec()
        }
        Some(Command::Stop | Command::Reset) => {
            s.scanning = false;
            Vec::new()
        }
        Some(Command::MotorPwm) | None => Vec::new(),
    };
    if let Some(port) = &mut s.lidar.port {
        let _ = port.master.write_all(&reply);
    }
}

/// Writes to a device's master; a full buffer (nobody reading) drops the bytes.
fn write_to(device: &mut Device, bytes: &[u8], rng: &mut impl Rng) {
    let Some(port) = &mut device.port else {
        return;
    };
    if device.garbage > 0 {
        let junk: Vec<u8> = (0..device.garbage).map(|_| rng.random()).collect();
        device.garbage = 0;
        let _ = port.master.write_all(&junk);
    }
    let _ = port.master.write_all(bytes);
}

/// The simulator at real time: commands in, telemetry and lidar nodes out.
fn simulate(mut sim: Simulator, shared: &Shared, commands: &Receiver<Message>, stock: bool) {
    let period = Duration::from_secs_f64(1.0 / sim.config().tick_hz);
    let started = Instant::now();
    let mut rng = rand::rngs::StdRng::seed_from_u64(sim.config().seed);
    let (mut ticks, mut beams_sent) = (0u32, 0usize);
    let mut frame = [0u8; 128];
    while !lock(shared).quit {
        while let Ok(msg) = commands.try_recv() {
            sim.send(&msg);
            if let Message::VelCmd(v) = msg {
                lock(shared).latencies_us.push(unix_us() - v.utime);
            }
        }
        let out = sim.step();
        let mut bytes = Vec::with_capacity(512);
        let mut s = lock(shared);
        let messages = out.telemetry.iter().flatten().chain(out.echo.iter());
        for m in messages {
            if stock
                && matches!(
                    m,
                    Message::Telemetry(_) | Message::Gains(_) | Message::Calibration(_)
                )
            {
                continue;
            }
            if let Ok(n) = m.encode(&mut frame) {
                if s.pico.corrupt > 0 {
                    s.pico.corrupt -= 1;
                    frame[n - 1] ^= 0x5A;
                }
                bytes.extend_from_slice(&frame[..n]);
            }
        }
        write_to(&mut s.pico, &bytes, &mut rng);
        // The lidar streams each beam as it is measured; a finished rotation first sends the
        // rest of its own.
        let mut nodes = Vec::new();
        if let Some(scan) = &out.scan {
            nodes.extend(
                scan.beams
                    .iter()
                    .enumerate()
                    .skip(beams_sent)
                    .map(|(k, b)| (k, *b)),
            );
            beams_sent = 0;
        }
        let current = sim.lidar_in_progress();
        nodes.extend(
            current
                .iter()
                .enumerate()
                .skip(beams_sent)
                .map(|(k, b)| (k, *b)),
        );
        beams_sent = current.len();
        if s.scanning && s.lidar_motor && !s.silenced {
            let stalled = s.stalled;
            let bytes: Vec<u8> = nodes
                .iter()
                .flat_map(|(k, b)| {
                    let mut node = Node::from_beam(b, *k == 0);
                    if stalled {
                        (node.start, node.angle_deg) = (false, 0.0);
                    }
                    node.encode()
                })
                .collect();
            write_to(&mut s.lidar, &bytes, &mut rng);
        }
        drop(s);
        ticks += 1;
        if let Some(wait) = (period * ticks).checked_sub(started.elapsed()) {
            std::thread::sleep(wait);
        }
        if ticks % 22 == 0 {
            let mut s = lock(shared);
            s.last_status = Some(status_of(&sim, &s));
            // The latest commands are the ones a measurement is about.
            let s = &mut *s;
            for v in [&mut s.latencies_us, &mut s.arrivals_us] {
                if v.len() > 2 * LATENCIES_KEPT {
                    v.drain(..v.len() - LATENCIES_KEPT);
                }
            }
        }
    }
}

/// Latencies kept for the status: the last minute or so of commands at 50 Hz.
const LATENCIES_KEPT: usize = 4096;

/// Median, 99th percentile and maximum.
fn quantiles(values: &[i64]) -> serde_json::Value {
    let mut v = values.to_vec();
    v.sort_unstable();
    let at = |q: f64| {
        v.get(((v.len() as f64 * q) as usize).min(v.len().saturating_sub(1)))
            .copied()
    };
    json!({"median": at(0.5), "p99": at(0.99), "max": v.last()})
}

/// The simulator's side of the status; the latencies are added when it is asked for.
fn status_of(sim: &Simulator, s: &State) -> serde_json::Value {
    let pose = sim.true_pose();
    json!({
        "event": "status",
        "time_s": sim.time_us() as f64 * 1e-6,
        "pose": {"x": pose.x, "y": pose.y, "theta": pose.theta},
        "wheel_speeds_radps": sim.wheel_speeds_radps(),
        "contacts": sim.contacts(),
        "wheel_gains": sim.firmware().gains().wheel,
        "scanning": s.scanning,
        "lidar_motor": s.lidar_motor,
        "pico_plugged": s.pico.port.is_some(),
        "lidar_plugged": s.lidar.port.is_some(),
    })
}

/// The stdin commands.
fn control(shared: &Shared, links: &(PathBuf, PathBuf)) {
    let stdin = std::io::stdin();
    for line in stdin.lock().lines() {
        let Ok(line) = line else { break };
        let words: Vec<&str> = line.split_whitespace().collect();
        match apply(shared, links, &words) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => event(json!({"event": "error", "message": format!("{e:#}")})),
        }
    }
    lock(shared).quit = true;
}

/// One stdin command; `Ok(false)` to quit.
fn apply(shared: &Shared, links: &(PathBuf, PathBuf), words: &[&str]) -> Result<bool> {
    let device = |name: &str| -> Result<fn(&mut State) -> &mut Device> {
        match name {
            "pico" => Ok(|s| &mut s.pico),
            "lidar" => Ok(|s| &mut s.lidar),
            other => bail!("no device {other:?}: pico or lidar"),
        }
    };
    let count = |w: Option<&&str>| -> Result<usize> {
        w.context("a count is missing")?
            .parse()
            .context("the count must be a whole number")
    };
    match words {
        ["quit"] => return Ok(false),
        ["status"] => {
            let s = lock(shared);
            let mut status = s.last_status.clone().unwrap_or(json!({"event": "status"}));
            status["commands"] = json!(s.latencies_us.len());
            status["latency_us"] = quantiles(&s.latencies_us);
            status["transport_us"] = quantiles(&s.arrivals_us);
            event(status);
        }
        ["unplug", name] => {
            let pick = device(name)?;
            pick(&mut lock(shared)).port = None;
            // Gone, as a USB device's node is: the freed terminal's number is soon another's.
            let link = if *name == "pico" { &links.0 } else { &links.1 };
            let _ = std::fs::remove_file(link);
            event(json!({"event": "unplugged", "device": name}));
        }
        ["plug", name] => {
            let pick = device(name)?;
            let link = if *name == "pico" { &links.0 } else { &links.1 };
            let port = plug(link)?;
            let mut s = lock(shared);
            let d = pick(&mut s);
            d.port = Some(port);
            d.greeted = false;
            event(json!({"event": "plugged", "device": name}));
        }
        ["garbage", name, n @ ..] => {
            let n = count(n.first())?;
            device(name)?(&mut lock(shared)).garbage += n;
        }
        ["corrupt", "pico", n @ ..] => {
            let n = count(n.first())?;
            lock(shared).pico.corrupt += n;
        }
        ["silence", "lidar"] => lock(shared).silenced = true,
        ["stall", "lidar"] => lock(shared).stalled = true,
        ["resume", "lidar"] => {
            let mut s = lock(shared);
            (s.silenced, s.stalled) = (false, false);
        }
        [] => {}
        other => bail!("unknown command {:?}", other.join(" ")),
    }
    Ok(true)
}
