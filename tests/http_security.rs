//! System tests of the HTTP server's limits and of what it refuses: slow and silent clients,
//! too many connections, oversized bodies and WebSocket messages, requests from other web
//! pages (their `Origin`), host names a loopback server does not serve, and tokens that guard
//! nothing. Each test starts the real `botlab serve` on a free loopback port.

#[path = "support/mod.rs"]
#[allow(dead_code)]
mod support;

use std::time::{Duration, Instant};
use support::{http, serve_refused, Server, WsClient, WsRefused};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// The documented header timeout.
const HEADER_TIMEOUT: Duration = Duration::from_secs(10);
/// The documented connection cap.
const MAX_CONNECTIONS: usize = 256;
/// A page on another site.
const EVIL: &str = "http://evil.example";

fn secs(s: f64) -> Duration {
    Duration::from_secs_f64(s)
}

/// The simulated robot at real time: these tests need the server, not a fast robot.
fn start() -> Server {
    Server::with_args(&["--bind", "127.0.0.1:0", "--speed", "1"])
}

/// The start of a request whose head never ends.
const HALF_REQUEST: &[u8] = b"GET /api/status HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ";

/// Opens `n` connections that each send half a request head and then nothing.
async fn half_open(server: &Server, n: usize) -> Vec<TcpStream> {
    let mut streams = Vec::with_capacity(n);
    for _ in 0..n {
        let mut s = TcpStream::connect(server.addr).await.expect("connects");
        s.write_all(HALF_REQUEST).await.expect("half a request");
        streams.push(s);
    }
    streams
}

/// Whether the server has closed this connection (EOF, a reset, or an answer and EOF).
async fn is_closed(s: &mut TcpStream) -> bool {
    let mut buf = [0u8; 1024];
    loop {
        match tokio::time::timeout(Duration::from_millis(5), s.read(&mut buf)).await {
            Err(_) => return false,
            Ok(Ok(0) | Err(_)) => return true,
            Ok(Ok(_)) => {}
        }
    }
}

/// Waits up to `limit` for the server to close the connection; how long it took.
async fn closed_within(s: &mut TcpStream, limit: Duration) -> Option<Duration> {
    let t0 = Instant::now();
    let mut buf = [0u8; 1024];
    loop {
        let left = limit.checked_sub(t0.elapsed())?;
        match tokio::time::timeout(left, s.read(&mut buf)).await {
            Err(_) => return None,
            Ok(Ok(0) | Err(_)) => return Some(t0.elapsed()),
            Ok(Ok(_)) => {}
        }
    }
}

/// `POST /api/estop` as curl sends it; how long the answer took.
async fn estop_latency(server: &Server) -> Duration {
    let t0 = Instant::now();
    let r = server.post_empty("/api/estop").await;
    let took = t0.elapsed();
    r.assert_ok();
    took
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    sorted[((sorted.len() as f64 * p) as usize).min(sorted.len() - 1)]
}

// ---------------------------------------------------------------------------------------------
// Slow clients and connections

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_half_sent_request_and_a_silent_connection_are_dropped_after_10_s() {
    let server = start();
    let mut half = TcpStream::connect(server.addr).await.expect("connects");
    half.write_all(HALF_REQUEST).await.expect("half a request");
    let mut silent = TcpStream::connect(server.addr).await.expect("connects");
    let limit = HEADER_TIMEOUT + secs(3.0);
    let (half_after, silent_after) = tokio::join!(
        closed_within(&mut half, limit),
        closed_within(&mut silent, limit)
    );
    for (what, after) in [("half-sent", half_after), ("silent", silent_after)] {
        let after =
            after.unwrap_or_else(|| panic!("the {what} connection is open after {limit:?}"));
        assert!(
            after >= HEADER_TIMEOUT - secs(1.0),
            "the {what} connection was dropped after {after:?}, before the header timeout"
        );
    }
    // The server goes on serving.
    server.get("/api/status").await.assert_ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn past_256_connections_the_oldest_that_sent_no_request_make_room() {
    let server = start();
    server.ready().await;
    let before = server.open_fds();
    let extra = 44;
    let mut streams = half_open(&server, MAX_CONNECTIONS + extra).await;
    tokio::time::sleep(secs(0.5)).await;
    let mut closed = Vec::new();
    for (i, s) in streams.iter_mut().enumerate() {
        if is_closed(s).await {
            closed.push(i);
        }
    }
    assert!(
        closed.len() >= extra,
        "{} of {} half-sent connections closed; the cap is {MAX_CONNECTIONS}",
        closed.len(),
        MAX_CONNECTIONS + extra
    );
    assert!(
        closed.iter().all(|&i| i < 2 * extra),
        "the oldest connections make room: closed {closed:?}"
    );
    let held = server.open_fds().saturating_sub(before);
    assert!(
        held <= MAX_CONNECTIONS + 2,
        "the server holds {held} more descriptors with {} connections open",
        MAX_CONNECTIONS + extra
    );
    // A new client is served at once, making room the same way.
    let took = estop_latency(&server).await;
    assert!(took < secs(1.0), "the e-stop took {took:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_estop_answers_within_a_second_under_1100_half_open_connections_and_1024_files() {
    // A service's default descriptor limit: without a cap, 1100 connections exhaust it.
    let server = Server::with_fd_limit(1024, &["--bind", "127.0.0.1:0", "--speed", "1"]);
    server.ready().await;
    let rss_before = server.rss_mib();
    let _streams = half_open(&server, 1100).await;
    let mut latencies = Vec::new();
    for _ in 0..20 {
        latencies.push(estop_latency(&server).await);
        tokio::time::sleep(secs(0.05)).await;
    }
    latencies.sort();
    let (median, p99) = (percentile(&latencies, 0.5), percentile(&latencies, 0.99));
    eprintln!(
        "e-stop under 1100 half-open connections: median {median:?}, p99 {p99:?}; RSS {rss_before:.1} → {:.1} MiB",
        server.rss_mib()
    );
    assert!(p99 < secs(1.0), "e-stop latency p99 {p99:?}");
    assert_eq!(server.status().await["estop"], true);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_stops_the_server_within_5_s_with_half_sent_requests_open() {
    let mut server = start();
    server.ready().await;
    let _streams = half_open(&server, 20).await;
    let _ws = server.ws();
    let status = std::process::Command::new("kill")
        .arg("-TERM")
        .arg(server.pid().to_string())
        .status()
        .expect("kill runs");
    assert!(status.success());
    let exit = server
        .wait_timeout(secs(5.0))
        .expect("the server exited within 5 s of SIGTERM");
    assert!(exit.success(), "exit status {exit:?}");
}

// ---------------------------------------------------------------------------------------------
// Bodies, WebSocket messages and slow bodies

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_body_over_the_limit_is_refused_before_the_endpoint_acts() {
    let server = start();
    server.ready().await;
    let body = vec![b' '; 100 * 1024];
    let r = server
        .request(
            "POST",
            "/api/estop",
            &[("Content-Type", "application/json")],
            &body,
        )
        .await;
    assert_eq!(r.status, 413, "{}", r.text());
    assert_eq!(r.error_code(), "body_too_large");
    assert_eq!(
        server.status().await["estop"],
        false,
        "the e-stop did not act"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_body_that_never_ends_is_answered_408_after_30_s() {
    let server = start();
    let mut s = TcpStream::connect(server.addr).await.expect("connects");
    let head = format!(
        "POST /api/goal HTTP/1.1\r\nHost: {}\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{{\"x\":1,",
        server.addr
    );
    s.write_all(head.as_bytes()).await.expect("the head");
    let t0 = Instant::now();
    let mut raw = Vec::new();
    let read = tokio::time::timeout(secs(40.0), async {
        let mut buf = [0u8; 4096];
        loop {
            match s.read(&mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(n) => raw.extend_from_slice(&buf[..n]),
            }
            if raw.windows(4).any(|w| w == b"\r\n\r\n") && raw.ends_with(b"}}") {
                break;
            }
        }
    })
    .await;
    let took = t0.elapsed();
    assert!(read.is_ok(), "no answer within 40 s");
    let text = String::from_utf8_lossy(&raw);
    assert!(
        text.starts_with("HTTP/1.1 408"),
        "a 408 after {took:?}: {text}"
    );
    assert!(
        text.contains("\"request_timeout\""),
        "the error shape: {text}"
    );
    assert!(took >= secs(29.0), "answered after {took:?}, before 30 s");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_websocket_message_over_64_kib_closes_the_socket_with_1009() {
    let server = start();
    let mut ws = server.ws();
    assert!(ws.next(secs(5.0)).is_some(), "the streams start");
    // Just under the limit: answered, and the socket stays.
    ws.send_text(&"x".repeat(60 * 1024));
    let deadline = Instant::now() + secs(5.0);
    loop {
        let m = ws
            .next(secs(1.0))
            .expect("the socket stays open after a 60 KiB message");
        if m.text_type() == Some("error") {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "no error reply to a 60 KiB message"
        );
    }
    // Over it: closed with 1009 (message too big).
    ws.try_send_text(&"x".repeat(100 * 1024));
    assert_eq!(
        ws.close_code(secs(5.0)),
        Some(1009),
        "a 100 KiB message closes the socket with 1009"
    );
    server.get("/api/status").await.assert_ok();
}

// ---------------------------------------------------------------------------------------------
// Other origins and content types

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cross_origin_form_and_text_posts_are_refused_with_403_and_change_nothing() {
    let server = start();
    server.ready().await;
    let forms: [(&str, &[u8]); 3] = [
        ("text/plain", b"{}"),
        ("application/x-www-form-urlencoded", b"a=1"),
        ("multipart/form-data; boundary=x", b"--x--\r\n"),
    ];
    for path in ["/api/exploration/start", "/api/slam/reset", "/api/estop"] {
        for (content_type, body) in forms {
            let r = server
                .request(
                    "POST",
                    path,
                    &[("Origin", EVIL), ("Content-Type", content_type)],
                    body,
                )
                .await;
            assert_eq!(r.status, 403, "{path} {content_type}: {}", r.text());
            assert_eq!(r.error_code(), "forbidden_origin", "{path} {content_type}");
        }
        // A browser that names the site in Sec-Fetch-Site is refused too, JSON or not.
        let r = server
            .request(
                "POST",
                path,
                &[
                    ("Origin", EVIL),
                    ("Sec-Fetch-Site", "cross-site"),
                    ("Content-Type", "application/json"),
                ],
                b"{}",
            )
            .await;
        assert_eq!(r.status, 403, "{path} JSON cross-site: {}", r.text());
        assert_eq!(r.error_code(), "forbidden_origin");
    }
    for method in ["DELETE", "PUT"] {
        let path = if method == "PUT" {
            "/api/slam/mode"
        } else {
            "/api/estop"
        };
        let r = server
            .request(
                method,
                path,
                &[("Origin", EVIL), ("Content-Type", "application/json")],
                br#"{"mode":"full"}"#,
            )
            .await;
        assert_eq!(r.status, 403, "{method} {path}: {}", r.text());
        assert_eq!(r.error_code(), "forbidden_origin");
    }
    let s = server.status().await;
    assert_eq!(s["estop"], false, "{s}");
    assert_eq!(s["exploration"]["active"], false, "{s}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_text_or_form_post_to_a_bodyless_endpoint_is_refused_with_415() {
    let server = start();
    server.ready().await;
    for content_type in ["text/plain", "application/x-www-form-urlencoded"] {
        for path in ["/api/estop", "/api/exploration/start", "/api/slam/reset"] {
            let r = server
                .request("POST", path, &[("Content-Type", content_type)], b"a=1")
                .await;
            assert_eq!(r.status, 415, "{path} {content_type}: {}", r.text());
            assert_eq!(r.error_code(), "expected_json", "{path} {content_type}");
        }
    }
    let s = server.status().await;
    assert_eq!(s["estop"], false, "{s}");
    assert_eq!(s["exploration"]["active"], false, "{s}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn curl_like_and_same_origin_requests_keep_working() {
    let server = start();
    server.ready().await;
    // curl -X POST: no Content-Type, no Origin.
    server.post_empty("/api/estop").await.assert_ok();
    assert_eq!(server.status().await["estop"], true);
    server.delete("/api/estop").await.assert_ok();
    // The dashboard: its own origin, as the browser names it.
    let own = format!("http://{}", server.addr);
    let same = [("Origin", own.as_str()), ("Sec-Fetch-Site", "same-origin")];
    server
        .request("POST", "/api/estop", &same, b"")
        .await
        .assert_ok();
    server
        .request("DELETE", "/api/estop", &same, b"")
        .await
        .assert_ok();
    let json_same = [
        ("Origin", own.as_str()),
        ("Content-Type", "application/json"),
    ];
    server
        .request("PUT", "/api/slam/mode", &json_same, br#"{"mode":"full"}"#)
        .await
        .assert_ok();
    // The same page opened as localhost.
    let port = server.addr.port();
    let host = format!("localhost:{port}");
    let origin = format!("http://localhost:{port}");
    server
        .request(
            "POST",
            "/api/estop",
            &[("Host", host.as_str()), ("Origin", origin.as_str())],
            b"",
        )
        .await
        .assert_ok();
    // A JSON client without an Origin.
    server
        .put("/api/slam/mode", r#"{"mode":"full"}"#)
        .await
        .assert_ok();
    let mut ws = WsClient::connect_with(server.addr, "/ws", &[("Origin", own.as_str())])
        .expect("a same-origin WebSocket connects");
    assert!(ws.next(secs(5.0)).is_some(), "and streams");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_map_upload_takes_text_or_octets_and_refuses_a_form() {
    let server = start();
    server.ready().await;
    let map = server.get("/api/map.map").await;
    map.assert_ok();
    let r = server
        .request(
            "PUT",
            "/api/map",
            &[("Content-Type", "application/x-www-form-urlencoded")],
            &map.body,
        )
        .await;
    assert_eq!(r.status, 415, "{}", r.text());
    assert_eq!(r.error_code(), "expected_text");
    assert_eq!(server.status().await["slam"]["mode"], "full", "unchanged");
    for content_type in [
        Some("text/plain"),
        Some("text/plain; charset=utf-8"),
        Some("application/octet-stream"),
        None,
    ] {
        let headers: Vec<(&str, &str)> = content_type
            .map(|c| ("Content-Type", c))
            .into_iter()
            .collect();
        let r = server.request("PUT", "/api/map", &headers, &map.body).await;
        assert_eq!(r.status, 200, "{content_type:?}: {}", r.text());
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cross_origin_websocket_upgrade_is_refused_with_403() {
    let server = start();
    for origin in [EVIL, "null", "http://127.0.0.1:1"] {
        match WsClient::connect_with(server.addr, "/ws", &[("Origin", origin)]) {
            Err(WsRefused::Status(403)) => {}
            Err(e) => panic!("/ws from {origin}: {e}"),
            Ok(_) => panic!("/ws from {origin} was accepted"),
        }
    }
    let own = format!("http://{}", server.addr);
    let mut ws = WsClient::connect_with(server.addr, "/ws", &[("Origin", own.as_str())])
        .expect("the page's own origin connects");
    assert!(ws.next(secs(5.0)).is_some());
}

// ---------------------------------------------------------------------------------------------
// Host names and tokens

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_loopback_server_serves_only_loopback_host_names() {
    let server = start();
    let port = server.addr.port();
    for host in [
        format!("evil.example:{port}"),
        "evil.example".to_string(),
        format!("192.168.1.20:{port}"),
        format!("0.0.0.0:{port}"),
    ] {
        for path in ["/api/status", "/"] {
            let r = http(server.addr, "GET", path, &[("Host", host.as_str())], b"").await;
            assert_eq!(r.status, 403, "Host {host} {path}: {}", r.text());
            assert_eq!(r.error_code(), "forbidden_host", "Host {host} {path}");
        }
        match WsClient::connect_with(server.addr, "/ws", &[("Host", host.as_str())]) {
            Err(WsRefused::Status(403)) => {}
            Err(e) => panic!("/ws with Host {host}: {e}"),
            Ok(_) => panic!("/ws with Host {host} was accepted"),
        }
    }
    for host in [
        format!("localhost:{port}"),
        format!("LocalHost:{port}"),
        "localhost".to_string(),
        format!("127.0.0.1:{port}"),
        format!("[::1]:{port}"),
        // An ssh tunnel's local port.
        "localhost:9000".to_string(),
    ] {
        let r = http(
            server.addr,
            "GET",
            "/api/status",
            &[("Host", host.as_str())],
            b"",
        )
        .await;
        assert_eq!(r.status, 200, "Host {host}: {}", r.text());
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_network_bind_serves_any_host_name_with_the_token() {
    let server = Server::with_args(&["--bind", "0.0.0.0:0", "--speed", "1"]);
    let token = server.token.clone().expect("a generated token");
    let host = format!("robot.lab:{}", server.addr.port());
    let bearer = format!("Bearer {token}");
    for (auth, status) in [(Some(bearer.as_str()), 200), (None, 401)] {
        let mut headers = vec![("Host", host.as_str())];
        headers.extend(auth.map(|a| ("Authorization", a)));
        let r = http(server.addr, "GET", "/api/status", &headers, b"").await;
        assert_eq!(
            r.status,
            status,
            "with the token: {}; {}",
            auth.is_some(),
            r.text()
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_empty_a_short_or_an_unquotable_token_is_refused_at_start() {
    for (what, token) in [
        ("empty", ""),
        ("short", "s3cret"),
        ("15 characters", "abcdefghijklmno"),
        ("a space", "abcdefgh ijklmnopq"),
        ("an ampersand", "abcdefgh&ijklmnopq"),
    ] {
        for bind in ["127.0.0.1:0", "0.0.0.0:0"] {
            let refusal = serve_refused(&["--bind", bind, "--token", token]);
            let (status, stderr) = (refusal.status, refusal.stderr);
            assert_eq!(
                status.code(),
                Some(2),
                "a token that is {what} on {bind}: {status:?} {stderr}"
            );
            assert!(
                stderr.contains("--token"),
                "the error names the flag ({what}): {stderr}"
            );
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_16_character_token_is_accepted() {
    let server = Server::with_args(&[
        "--bind",
        "127.0.0.1:0",
        "--speed",
        "1",
        "--token",
        "abcdefghijklmnop",
    ]);
    assert_eq!(server.token.as_deref(), Some("abcdefghijklmnop"));
    server.get("/api/status").await.assert_ok();
}
