//! `botlab load-test`: everything a crowd or an attacker on the network can throw at a running
//! `botlab serve` at once — half-open requests that never end, a WebSocket crowd with some
//! readers that stall, a request flood and oversized bodies and WebSocket messages — while the
//! e-stop is timed and the server's memory is sampled. Without `--addr` it starts its own
//! `botlab serve` child on loopback.

use super::start_server;
use anyhow::{ensure, Context, Result};
use futures_util::{SinkExt, StreamExt};
use robot_core::eval::Summary;
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;
use tokio_tungstenite::tungstenite::Message;

/// `botlab load-test`'s arguments.
#[derive(clap::Args, Debug)]
pub struct LoadTestCli {
    /// The server, `HOST:PORT`; without it, a `botlab serve --bind 127.0.0.1:0` child.
    #[arg(long)]
    addr: Option<String>,
    /// The server's token, if it has one.
    #[arg(long)]
    token: Option<String>,
    /// The server's process, for its memory; found from the port when not given.
    #[arg(long)]
    pid: Option<u32>,
    /// How long to load the server, s.
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Connections that send half a request head and then nothing (reconnecting when dropped).
    #[arg(long, default_value_t = 1000)]
    half_open: usize,
    /// WebSocket clients on every stream; one in ten never reads.
    #[arg(long, default_value_t = 100)]
    ws_clients: usize,
    /// Request loops, each sending `GET /api/status` back to back.
    #[arg(long, default_value_t = 4)]
    flood: usize,
    /// Pause before a dropped half-open client reconnects, ms.
    #[arg(long, default_value_t = 100)]
    reconnect_ms: u64,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

/// How long one probe or request may take before it counts as failed.
const REQUEST_LIMIT: Duration = Duration::from_secs(5);
/// The e-stop is timed this often.
const ESTOP_PERIOD: Duration = Duration::from_millis(200);
/// An oversized body and an oversized WebSocket message go out this often.
const OVERSIZED_PERIOD: Duration = Duration::from_secs(1);
/// Half a request head: the line and a header that never ends.
const HALF_REQUEST: &[u8] = b"GET /api/status HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ";

#[derive(Serialize)]
struct Report {
    addr: String,
    seconds: f64,
    estop_ms: Option<Latency>,
    estop_failures: u64,
    /// Why the failed e-stops failed, and how often.
    estop_errors: BTreeMap<String, u64>,
    rss_mib: Vec<Sample>,
    rss_mib_peak: Option<f64>,
    half_open: HalfOpenOut,
    ws: WsOut,
    flood: FloodOut,
    oversized: OversizedOut,
}

#[derive(Serialize)]
struct Latency {
    n: usize,
    median: f64,
    p99: f64,
    max: f64,
}

#[derive(Serialize, Clone, Copy)]
struct Sample {
    t_s: f64,
    rss_mib: f64,
    fds: usize,
}

#[derive(Serialize)]
struct HalfOpenOut {
    clients: usize,
    connections: u64,
    /// Dropped within 1 s: closed to make room at the connection cap.
    dropped_at_cap: u64,
    /// Dropped after 1 s or more, mostly by the header timeout.
    dropped_later: u64,
    /// How long those were held, s.
    held_s: Option<Latency>,
}

#[derive(Serialize)]
struct WsOut {
    clients: usize,
    stalled: usize,
    connections: u64,
    refused: u64,
    messages: u64,
    bytes: u64,
}

#[derive(Serialize)]
struct FloodOut {
    requests: u64,
    per_s: f64,
    ok: u64,
    failed: u64,
}

#[derive(Serialize)]
struct OversizedOut {
    bodies_sent: u64,
    bodies_413: u64,
    ws_messages_sent: u64,
    ws_closed_1009: u64,
}

/// Counters every task adds to.
#[derive(Default)]
struct Tally {
    half_connections: AtomicU64,
    half_at_cap: AtomicU64,
    half_later: AtomicU64,
    ws_connections: AtomicU64,
    ws_refused: AtomicU64,
    ws_messages: AtomicU64,
    ws_bytes: AtomicU64,
    flood_ok: AtomicU64,
    flood_failed: AtomicU64,
    bodies_sent: AtomicU64,
    bodies_413: AtomicU64,
    ws_big_sent: AtomicU64,
    ws_big_1009: AtomicU64,
    estop_failures: AtomicU64,
    estop_errors: Mutex<BTreeMap<String, u64>>,
    held_s: Mutex<Vec<f64>>,
    estop_ms: Mutex<Vec<f64>>,
}

fn add(counter: &AtomicU64) {
    counter.fetch_add(1, Ordering::Relaxed);
}

fn push(values: &Mutex<Vec<f64>>, v: f64) {
    values
        .lock()
        .unwrap_or_else(PoisonError::into_inner)
        .push(v);
}

fn latency(values: &Mutex<Vec<f64>>) -> Option<Latency> {
    let mut v = values
        .lock()
        .unwrap_or_else(PoisonError::into_inner)
        .clone();
    let s = Summary::of(&v)?;
    v.sort_by(f64::total_cmp);
    let p99 = v[((v.len() as f64 * 0.99) as usize).min(v.len() - 1)];
    Some(Latency {
        n: s.n,
        median: s.median,
        p99,
        max: s.max,
    })
}

/// One request on its own connection; the response's status.
async fn request(
    addr: &str,
    token: Option<&str>,
    method: &str,
    path: &str,
    content_type: Option<&str>,
    body: &[u8],
) -> Result<u16> {
    let exchange = async {
        let mut stream = TcpStream::connect(addr).await?;
        let mut head = format!(
            "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Length: {}\r\n",
            body.len()
        );
        if let Some(t) = token {
            head.push_str(&format!("Authorization: Bearer {t}\r\n"));
        }
        if let Some(c) = content_type {
            head.push_str(&format!("Content-Type: {c}\r\n"));
        }
        head.push_str("\r\n");
        stream.write_all(head.as_bytes()).await?;
        // A server refusing the body may answer and close before reading all of it.
        let _ = stream.write_all(body).await;
        let mut response = Vec::new();
        let mut buf = [0u8; 8192];
        loop {
            match stream.read(&mut buf).await {
                Ok(0) => break,
                Ok(n) => response.extend_from_slice(&buf[..n]),
                Err(_) if !response.is_empty() => break,
                Err(e) => return Err(e.into()),
            }
        }
        let status = std::str::from_utf8(&response)
            .ok()
            .and_then(|r| r.split(' ').nth(1))
            .and_then(|s| s.parse::<u16>().ok())
            .context("no status line in the response")?;
        anyhow::Ok(status)
    };
    tokio::time::timeout(REQUEST_LIMIT, exchange)
        .await
        .context("no answer within 5 s")?
}

/// Keeps one half-open request open, reconnecting when the server drops it.
async fn half_open(addr: String, until: Instant, reconnect: Duration, tally: Arc<Tally>) {
    while Instant::now() < until {
        let Ok(Ok(mut stream)) =
            tokio::time::timeout(REQUEST_LIMIT, TcpStream::connect(&addr)).await
        else {
            tokio::time::sleep(reconnect).await;
            continue;
        };
        if stream.write_all(HALF_REQUEST).await.is_err() {
            continue;
        }
        add(&tally.half_connections);
        let opened = Instant::now();
        let mut buf = [0u8; 1024];
        let dropped = loop {
            match tokio::time::timeout_at(until.into(), stream.read(&mut buf)).await {
                Err(_) => break false,
                Ok(Ok(0) | Err(_)) => break true,
                Ok(Ok(_)) => {}
            }
        };
        if dropped {
            let held = opened.elapsed().as_secs_f64();
            if held < 1.0 {
                add(&tally.half_at_cap);
            } else {
                add(&tally.half_later);
                push(&tally.held_s, held);
            }
            tokio::time::sleep(reconnect).await;
        }
    }
}

/// One WebSocket viewer, reconnecting when closed; a stalled one never reads.
async fn ws_client(url: String, stalled: bool, until: Instant, tally: Arc<Tally>) {
    while Instant::now() < until {
        let connect = tokio::time::timeout(REQUEST_LIMIT, tokio_tungstenite::connect_async(&url));
        let Ok(Ok((mut ws, _))) = connect.await else {
            add(&tally.ws_refused);
            tokio::time::sleep(Duration::from_millis(500)).await;
            continue;
        };
        add(&tally.ws_connections);
        if stalled {
            tokio::time::sleep_until(until.into()).await;
            return;
        }
        while let Ok(Some(Ok(msg))) = tokio::time::timeout_at(until.into(), ws.next()).await {
            add(&tally.ws_messages);
            tally
                .ws_bytes
                .fetch_add(msg.len() as u64, Ordering::Relaxed);
        }
    }
}

/// `GET /api/status` back to back.
async fn flood(addr: String, token: Option<String>, until: Instant, tally: Arc<Tally>) {
    while Instant::now() < until {
        match request(&addr, token.as_deref(), "GET", "/api/status", None, b"").await {
            Ok(200) => add(&tally.flood_ok),
            _ => add(&tally.flood_failed),
        }
    }
}

/// A 1 MiB JSON body and a 100 KiB WebSocket message, once a period each.
async fn oversized(
    addr: String,
    ws_url: String,
    token: Option<String>,
    until: Instant,
    tally: Arc<Tally>,
) {
    let body = vec![b' '; 1024 * 1024];
    let message = "x".repeat(100 * 1024);
    let mut tick = tokio::time::interval(OVERSIZED_PERIOD);
    while Instant::now() < until {
        tick.tick().await;
        add(&tally.bodies_sent);
        let r = request(
            &addr,
            token.as_deref(),
            "POST",
            "/api/goal",
            Some("application/json"),
            &body,
        )
        .await;
        if matches!(r, Ok(413)) {
            add(&tally.bodies_413);
        }
        let exchange = async {
            let (mut ws, _) = tokio_tungstenite::connect_async(&ws_url).await.ok()?;
            ws.send(Message::text(message.clone())).await.ok()?;
            add(&tally.ws_big_sent);
            while let Some(Ok(msg)) = ws.next().await {
                if let Message::Close(frame) = msg {
                    return frame.map(|f| f.code);
                }
            }
            None
        };
        if let Ok(Some(CloseCode::Size)) = tokio::time::timeout(REQUEST_LIMIT, exchange).await {
            add(&tally.ws_big_1009);
        }
    }
}

/// `POST /api/estop` every period, timed.
async fn estop(addr: String, token: Option<String>, until: Instant, tally: Arc<Tally>) {
    let mut tick = tokio::time::interval(ESTOP_PERIOD);
    while Instant::now() < until {
        tick.tick().await;
        let t0 = Instant::now();
        match request(&addr, token.as_deref(), "POST", "/api/estop", None, b"").await {
            Ok(200) => push(&tally.estop_ms, t0.elapsed().as_secs_f64() * 1e3),
            other => {
                add(&tally.estop_failures);
                let why = match other {
                    Ok(status) => format!("HTTP {status}"),
                    Err(e) => format!("{e:#}"),
                };
                *tally
                    .estop_errors
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .entry(why)
                    .or_default() += 1;
            }
        }
    }
}

/// A process's resident memory (MiB) and open descriptors.
fn sample(pid: u32) -> Option<(f64, usize)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let kb: f64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .split_whitespace()
        .next()?
        .parse()
        .ok()?;
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).map_or(0, |d| d.count());
    Some((kb / 1024.0, fds))
}

/// The process listening on `port`, from /proc's socket tables and descriptors.
fn find_pid(port: u16) -> Option<u32> {
    let port_hex = format!(":{port:04X}");
    let mut inodes = Vec::new();
    for table in ["/proc/net/tcp", "/proc/net/tcp6"] {
        let Ok(text) = std::fs::read_to_string(table) else {
            continue;
        };
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            // local_address, state 0A (listening), inode.
            if f.len() > 9 && f[1].ends_with(&port_hex) && f[3] == "0A" {
                inodes.push(format!("socket:[{}]", f[9]));
            }
        }
    }
    if inodes.is_empty() {
        return None;
    }
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|p| {
        let pid: u32 = p.file_name().to_str()?.parse().ok()?;
        let fds = std::fs::read_dir(p.path().join("fd")).ok()?;
        fds.flatten()
            .filter_map(|fd| std::fs::read_link(fd.path()).ok())
            .any(|link| inodes.iter().any(|i| link.as_os_str() == i.as_str()))
            .then_some(pid)
    })
}

/// Runs the load test; `Ok(false)` if the e-stop ever failed to answer.
pub fn run(cli: LoadTestCli) -> Result<bool> {
    ensure!(
        cli.seconds.is_finite() && (1.0..=3600.0).contains(&cli.seconds),
        "--seconds must be 1…3600"
    );
    ensure!(cli.half_open <= 10_000, "--half-open must be at most 10000");
    ensure!(cli.ws_clients <= 1000, "--ws-clients must be at most 1000");
    ensure!(cli.flood <= 64, "--flood must be at most 64");
    let (_child, addr, pid) = match &cli.addr {
        Some(addr) => {
            let port = addr
                .rsplit_once(':')
                .and_then(|(_, p)| p.parse::<u16>().ok())
                .context("--addr must be HOST:PORT")?;
            (None, addr.clone(), cli.pid.or_else(|| find_pid(port)))
        }
        None => {
            let (child, addr, pid) = start_server()?;
            (Some(child), addr, Some(pid))
        }
    };
    if pid.is_none() {
        eprintln!("botlab: the server's process was not found: no memory samples (give --pid)");
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let tally = Arc::new(Tally::default());
    let token = cli.token.clone();
    let ws_url = match &token {
        Some(t) => format!("ws://{addr}/ws?token={t}"),
        None => format!("ws://{addr}/ws"),
    };
    let stalled = cli.ws_clients / 10;
    let samples = runtime.block_on(async {
        // The server is up and answers before the load starts.
        let status = request(&addr, token.as_deref(), "GET", "/api/status", None, b"").await;
        ensure!(
            matches!(status, Ok(200)),
            "GET /api/status on {addr} did not answer 200: {status:?}"
        );
        let t0 = Instant::now();
        let until = t0 + Duration::from_secs_f64(cli.seconds);
        let reconnect = Duration::from_millis(cli.reconnect_ms);
        let mut tasks = Vec::new();
        for _ in 0..cli.half_open {
            tasks.push(tokio::spawn(half_open(
                addr.clone(),
                until,
                reconnect,
                Arc::clone(&tally),
            )));
        }
        for i in 0..cli.ws_clients {
            tasks.push(tokio::spawn(ws_client(
                ws_url.clone(),
                i < stalled,
                until,
                Arc::clone(&tally),
            )));
        }
        for _ in 0..cli.flood {
            tasks.push(tokio::spawn(flood(
                addr.clone(),
                token.clone(),
                until,
                Arc::clone(&tally),
            )));
        }
        tasks.push(tokio::spawn(oversized(
            addr.clone(),
            ws_url.clone(),
            token.clone(),
            until,
            Arc::clone(&tally),
        )));
        tasks.push(tokio::spawn(estop(
            addr.clone(),
            token.clone(),
            until,
            Arc::clone(&tally),
        )));
        let mut samples = Vec::new();
        let mut tick = tokio::time::interval(Duration::from_secs(1));
        while Instant::now() < until {
            tick.tick().await;
            if let Some((rss_mib, fds)) = pid.and_then(sample) {
                samples.push(Sample {
                    t_s: t0.elapsed().as_secs_f64(),
                    rss_mib,
                    fds,
                });
            }
        }
        for t in tasks {
            t.await?;
        }
        anyhow::Ok(samples)
    })?;
    let t = &tally;
    let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
    let flood_requests = get(&t.flood_ok) + get(&t.flood_failed);
    let report = Report {
        addr: addr.clone(),
        seconds: cli.seconds,
        estop_ms: latency(&t.estop_ms),
        estop_failures: get(&t.estop_failures),
        estop_errors: t
            .estop_errors
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone(),
        rss_mib_peak: samples.iter().map(|s| s.rss_mib).reduce(f64::max),
        rss_mib: samples,
        half_open: HalfOpenOut {
            clients: cli.half_open,
            connections: get(&t.half_connections),
            dropped_at_cap: get(&t.half_at_cap),
            dropped_later: get(&t.half_later),
            held_s: latency(&t.held_s),
        },
        ws: WsOut {
            clients: cli.ws_clients,
            stalled,
            connections: get(&t.ws_connections),
            refused: get(&t.ws_refused),
            messages: get(&t.ws_messages),
            bytes: get(&t.ws_bytes),
        },
        flood: FloodOut {
            requests: flood_requests,
            per_s: flood_requests as f64 / cli.seconds,
            ok: get(&t.flood_ok),
            failed: get(&t.flood_failed),
        },
        oversized: OversizedOut {
            bodies_sent: get(&t.bodies_sent),
            bodies_413: get(&t.bodies_413),
            ws_messages_sent: get(&t.ws_big_sent),
            ws_closed_1009: get(&t.ws_big_1009),
        },
    };
    if cli.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_table(&report);
    }
    if cli.addr.is_some() {
        eprintln!("botlab: the e-stop stays engaged; DELETE /api/estop releases it");
    }
    Ok(report.estop_failures == 0 && report.estop_ms.is_some())
}

fn print_table(r: &Report) {
    println!("load on {} for {:.0} s:", r.addr, r.seconds);
    match &r.estop_ms {
        Some(l) => println!(
            "  e-stop: {} answered, {} failed; latency ms median {:.1}, p99 {:.1}, max {:.1}",
            l.n, r.estop_failures, l.median, l.p99, l.max
        ),
        None => println!("  e-stop: none answered, {} failed", r.estop_failures),
    }
    for (why, n) in &r.estop_errors {
        println!("    {n} failed: {why}");
    }
    let h = &r.half_open;
    print!(
        "  half-open: {} clients, {} connections; {} dropped at the cap (< 1 s), {} later",
        h.clients, h.connections, h.dropped_at_cap, h.dropped_later
    );
    match &h.held_s {
        Some(l) => println!(" (held median {:.1} s, max {:.1} s)", l.median, l.max),
        None => println!(),
    }
    let w = &r.ws;
    println!(
        "  WebSocket: {} clients ({} stalled), {} connections, {} refused, {} messages, {:.1} MB",
        w.clients,
        w.stalled,
        w.connections,
        w.refused,
        w.messages,
        w.bytes as f64 / 1e6
    );
    let f = &r.flood;
    println!(
        "  flood: {} requests ({:.0}/s), {} ok, {} failed",
        f.requests, f.per_s, f.ok, f.failed
    );
    let o = &r.oversized;
    println!(
        "  oversized: {} 1 MiB bodies, {} refused 413; {} 100 KiB WebSocket messages, {} closed 1009",
        o.bodies_sent, o.bodies_413, o.ws_messages_sent, o.ws_closed_1009
    );
    if let Some(peak) = r.rss_mib_peak {
        let series: Vec<String> = r
            .rss_mib
            .iter()
            .map(|s| format!("{:.0}", s.rss_mib))
            .collect();
        let fds = r.rss_mib.iter().map(|s| s.fds).max().unwrap_or(0);
        println!(
            "  server RSS MiB each second: {} (peak {peak:.1}); open descriptors at most {fds}",
            series.join(" ")
        );
    }
}
