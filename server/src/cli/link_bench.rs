//! `botlab link-bench`: the serial link measured end to end, as on the robot. A `botlab
//! emulate` child (the Pico at the stock 220 Hz, the RPLidar) and a `botlab serve --serial
//! --lidar` child on its pseudo-terminals; the robot turns on the spot under teleop. Measures
//! the latency from the server stamping a velocity command to the emulated Pico's tick that
//! applies it, the telemetry the server takes in, and the server's CPU.

use super::{cpu_seconds, http_request, ChildGuard, MeasureCli};
use anyhow::{bail, ensure, Context, Result};
use serde::Serialize;
use serde_json::Value;
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

#[derive(Serialize)]
struct Report {
    seconds: f64,
    commands: u64,
    /// Stamped by the server → applied by the Pico's next tick.
    latency_ms: Latency,
    /// Stamped → decoded by the Pico: the transport's share.
    transport_ms: Latency,
    telemetry_ticks_per_s: f64,
    frames_per_s: f64,
    scans_per_s: f64,
    dropped_frames: u64,
    server_cpu_percent_of_one_core: f64,
}

#[derive(Serialize)]
struct Latency {
    median: f64,
    p99: f64,
    max: f64,
}

/// `botlab link-bench`'s arguments.
#[derive(clap::Args, Debug)]
pub struct LinkBenchCli {
    #[command(flatten)]
    measure: MeasureCli,
}

/// Runs the benchmark for `--seconds`.
pub fn run(cli: LinkBenchCli) -> Result<bool> {
    let MeasureCli { seconds, json } = cli.measure;
    ensure!(
        seconds.is_finite() && (1.0..=600.0).contains(&seconds),
        "--seconds must be 1…600"
    );
    let exe = std::env::current_exe().context("cannot find the botlab binary")?;
    let dir = std::env::temp_dir().join(format!("botlab-link-bench-{}", std::process::id()));
    let mut emulator = Command::new(&exe)
        .arg("emulate")
        .arg("--dir")
        .arg(&dir)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .context("cannot start botlab emulate")?;
    let mut to_emulator = emulator.stdin.take().context("no stdin")?;
    let events = lines(emulator.stdout.take().context("no stdout")?);
    let _emulator = ChildGuard(emulator);
    let ports: Value = serde_json::from_str(&next_line(&events)?)?;
    let (pico, lidar) = (
        ports["pico"].as_str().context("no pico port")?,
        ports["lidar"].as_str().context("no lidar port")?,
    );
    let mut server = Command::new(&exe)
        .args([
            "serve",
            "--bind",
            "127.0.0.1:0",
            "--serial",
            pico,
            "--lidar",
            lidar,
        ])
        .stdout(Stdio::piped())
        .spawn()
        .context("cannot start botlab serve")?;
    let server_lines = lines(server.stdout.take().context("no stdout")?);
    let pid = server.id();
    let _server = ChildGuard(server);
    let first = next_line(&server_lines)?;
    let Some(addr) = first
        .strip_prefix("listening on http://")
        .map(str::to_string)
    else {
        bail!("unexpected first line from the server: {first:?}");
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let (start, end, cpu, wall) = runtime.block_on(async {
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let s = get_json(&addr, "/api/status").await?;
            if s["link"]["connected"] == true && s["link"]["lidar_connected"] == true {
                break;
            }
            ensure!(
                Instant::now() < deadline,
                "the link did not come up: {}",
                s["link"]
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let start = get_json(&addr, "/api/status").await?;
        let cpu0 = cpu_seconds(pid)?;
        let t0 = Instant::now();
        while t0.elapsed().as_secs_f64() < seconds {
            post(&addr, "/api/teleop", r#"{"vx":0.0,"wz":0.8}"#).await?;
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let (cpu, wall) = (cpu_seconds(pid)? - cpu0, t0.elapsed().as_secs_f64());
        let end = get_json(&addr, "/api/status").await?;
        anyhow::Ok((start, end, cpu, wall))
    })?;
    writeln!(to_emulator, "status")?;
    let status = loop {
        let v: Value = serde_json::from_str(&next_line(&events)?)?;
        if v["event"] == "status" {
            break v;
        }
    };
    let count = |s: &Value, k: &str| s["link"][k].as_u64().unwrap_or(0);
    let ms = |what: &str| {
        let at = |k: &str| status[what][k].as_f64().unwrap_or(f64::NAN) / 1e3;
        Latency {
            median: at("median"),
            p99: at("p99"),
            max: at("max"),
        }
    };
    let scans =
        end["slam"]["scans"].as_u64().unwrap_or(0) - start["slam"]["scans"].as_u64().unwrap_or(0);
    let report = Report {
        seconds: wall,
        commands: status["commands"].as_u64().unwrap_or(0),
        latency_ms: ms("latency_us"),
        transport_ms: ms("transport_us"),
        telemetry_ticks_per_s: end["link"]["telemetry_hz"].as_f64().unwrap_or(0.0),
        frames_per_s: (count(&end, "frames") - count(&start, "frames")) as f64 / wall,
        scans_per_s: scans as f64 / wall,
        dropped_frames: count(&end, "dropped_frames"),
        server_cpu_percent_of_one_core: 100.0 * cpu / wall,
    };
    let _ = std::fs::remove_dir_all(&dir);
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "serial link, {:.1} s of teleop on the emulated MBot:",
            report.seconds
        );
        println!(
            "  command → applied by the Pico's tick: median {:.2} ms, p99 {:.2} ms, max {:.2} ms ({} commands)",
            report.latency_ms.median, report.latency_ms.p99, report.latency_ms.max, report.commands
        );
        println!(
            "  of which transport (stamp → decoded on the Pico): median {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            report.transport_ms.median, report.transport_ms.p99, report.transport_ms.max
        );
        println!(
            "  telemetry in: {:.0} ticks/s, {:.0} frames/s, {} dropped; {:.1} scans/s through SLAM",
            report.telemetry_ticks_per_s,
            report.frames_per_s,
            report.dropped_frames,
            report.scans_per_s
        );
        println!(
            "  server CPU {:.1}% of one core",
            report.server_cpu_percent_of_one_core
        );
    }
    Ok(true)
}

/// A child's stdout, line by line.
fn lines(out: impl std::io::Read + Send + 'static) -> Receiver<String> {
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

fn next_line(lines: &Receiver<String>) -> Result<String> {
    lines
        .recv_timeout(Duration::from_secs(30))
        .context("the child printed nothing for 30 s")
}

async fn post(addr: &str, path: &str, body: &str) -> Result<()> {
    let response = http_request(addr, "POST", path, body).await?;
    ensure!(
        response.starts_with("HTTP/1.1 200"),
        "POST {path}: {response}"
    );
    Ok(())
}

async fn get_json(addr: &str, path: &str) -> Result<Value> {
    let response = http_request(addr, "GET", path, "").await?;
    let body = response
        .split_once("\r\n\r\n")
        .map(|(_, b)| b)
        .context("no HTTP body")?;
    serde_json::from_str(body).with_context(|| format!("GET {path}: not JSON"))
}
