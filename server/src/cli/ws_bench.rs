//! `botlab ws-bench`: many WebSocket clients on every stream of a real `botlab serve` child
//! process, while the simulated robot drives across the maze. Measures the server's CPU share
//! and memory, the latency from a pose's publication to its arrival at a client, and the map
//! stream's bytes per client. Only what it measures: the course's bridge is not run here, so
//! no figure of it is printed beside these.

use super::{cpu_seconds, http_request, start_server, MeasureCli};
use anyhow::{Context, Result};
use futures_util::StreamExt;
use robot_core::eval::Summary;
use serde::Serialize;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tokio_tungstenite::tungstenite::Message;

#[derive(Serialize)]
struct Report {
    clients: usize,
    seconds: f64,
    server_cpu_percent_of_one_core: f64,
    server_rss_mb: f64,
    server_peak_rss_mb: f64,
    pose_latency_ms: LatencyOut,
    pose_hz_per_client: f64,
    map_bytes_per_s_per_client: f64,
    all_bytes_per_s_per_client: f64,
    map_cells: usize,
}

#[derive(Serialize)]
struct LatencyOut {
    median: f64,
    p99: f64,
    max: f64,
}

#[derive(Default)]
struct Tally {
    latencies_ms: Vec<f64>,
    poses: u64,
    map_bytes: u64,
    all_bytes: u64,
    map_cells: usize,
}

fn wall_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

fn rss_mb(pid: u32, field: &str) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with(field)).and_then(|l| {
                l.split_whitespace()
                    .nth(1)
                    .and_then(|v| v.parse::<f64>().ok())
            })
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

async fn client(url: String, tally: Arc<Mutex<Tally>>, until: Instant) -> Result<()> {
    let (mut ws, _) = tokio_tungstenite::connect_async(&url)
        .await
        .context("WebSocket connect")?;
    let mut local = Tally::default();
    while let Ok(Some(msg)) = tokio::time::timeout_at(until.into(), ws.next()).await {
        match msg? {
            Message::Text(text) => {
                local.all_bytes += text.len() as u64;
                if text.starts_with("{\"pose\"") || text.contains("\"type\":\"pose\"") {
                    let v: serde_json::Value = serde_json::from_str(&text)?;
                    if let Some(published) = v["pose"]["published_us"].as_u64() {
                        local
                            .latencies_ms
                            .push(wall_us().saturating_sub(published) as f64 / 1e3);
                        local.poses += 1;
                    }
                }
            }
            Message::Binary(bytes) => {
                local.all_bytes += bytes.len() as u64;
                if matches!(bytes.first(), Some(1 | 2)) {
                    local.map_bytes += bytes.len() as u64;
                }
                if bytes.first() == Some(&1) && bytes.len() >= 20 {
                    let w =
                        u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]) as usize;
                    let h =
                        u32::from_le_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]) as usize;
                    local.map_cells = w * h;
                }
            }
            _ => {}
        }
    }
    let mut t = tally.lock().map_err(|_| anyhow::anyhow!("tally lock"))?;
    t.latencies_ms.extend(local.latencies_ms);
    t.poses += local.poses;
    t.map_bytes += local.map_bytes;
    t.all_bytes += local.all_bytes;
    t.map_cells = t.map_cells.max(local.map_cells);
    Ok(())
}

/// `botlab ws-bench`'s arguments.
#[derive(clap::Args, Debug)]
pub struct WsBenchCli {
    /// Number of clients.
    #[arg(long, default_value_t = 50)]
    clients: usize,
    #[command(flatten)]
    measure: MeasureCli,
}

/// Runs the benchmark.
pub fn run(cli: WsBenchCli) -> Result<bool> {
    let WsBenchCli {
        clients,
        measure: MeasureCli { seconds, json },
    } = cli;
    anyhow::ensure!((1..=1000).contains(&clients), "--clients must be 1…1000");
    anyhow::ensure!(
        seconds.is_finite() && (1.0..=600.0).contains(&seconds),
        "--seconds must be 1…600"
    );
    let (_guard, addr, pid) = start_server()?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let tally = Arc::new(Mutex::new(Tally::default()));
    let (cpu, wall) = runtime.block_on(async {
        // Let SLAM build the first map, then drive across the maze while everyone watches.
        tokio::time::sleep(Duration::from_secs(2)).await;
        http_request(&addr, "POST", "/api/goal", r#"{"x":2.745,"y":2.135}"#).await?;
        let until = Instant::now() + Duration::from_secs_f64(seconds);
        let cpu0 = cpu_seconds(pid)?;
        let t0 = Instant::now();
        let tasks: Vec<_> = (0..clients)
            .map(|_| tokio::spawn(client(format!("ws://{addr}/ws"), Arc::clone(&tally), until)))
            .collect();
        for t in tasks {
            t.await??;
        }
        anyhow::Ok((cpu_seconds(pid)? - cpu0, t0.elapsed().as_secs_f64()))
    })?;
    let t = tally.lock().map_err(|_| anyhow::anyhow!("tally lock"))?;
    let lat = Summary::of(&t.latencies_ms).context("no pose arrived")?;
    let mut sorted = t.latencies_ms.clone();
    sorted.sort_by(f64::total_cmp);
    let p99 = sorted[((sorted.len() as f64 * 0.99) as usize).min(sorted.len() - 1)];
    let per_client = |v: u64| v as f64 / wall / clients as f64;
    let report = Report {
        clients,
        seconds: wall,
        server_cpu_percent_of_one_core: 100.0 * cpu / wall,
        server_rss_mb: rss_mb(pid, "VmRSS:"),
        server_peak_rss_mb: rss_mb(pid, "VmHWM:"),
        pose_latency_ms: LatencyOut {
            median: lat.median,
            p99,
            max: lat.max,
        },
        pose_hz_per_client: per_client(t.poses),
        map_bytes_per_s_per_client: per_client(t.map_bytes),
        all_bytes_per_s_per_client: per_client(t.all_bytes),
        map_cells: t.map_cells,
    };
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{} WebSocket clients on every stream for {:.1} s (the robot driving across the maze):",
            clients, report.seconds
        );
        println!(
            "  server CPU {:.1}% of one core, RSS {:.1} MB (peak {:.1} MB)",
            report.server_cpu_percent_of_one_core, report.server_rss_mb, report.server_peak_rss_mb
        );
        println!(
            "  pose latency ms: median {:.2}, p99 {:.2}, max {:.2}; {:.1} poses/s per client",
            lat.median, p99, lat.max, report.pose_hz_per_client
        );
        println!(
            "  map stream {:.0} B/s per client ({} cells); all streams {:.0} B/s per client",
            report.map_bytes_per_s_per_client, t.map_cells, report.all_bytes_per_s_per_client
        );
    }
    Ok(true)
}
