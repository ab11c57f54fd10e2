//! What the system tests share: the server as a child process (killed when dropped), requests
//! through ureq, a WebSocket client (tungstenite) and the client side of the binary map frames.

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::{self, Message};

/// A running `botlab serve`, killed and reaped when dropped.
pub struct Server {
    child: Child,
    /// Where to connect (loopback, also when bound to 0.0.0.0).
    pub addr: SocketAddr,
    /// The token the server printed, if any.
    pub token: Option<String>,
    /// Lines the server printed to stdout after the first ones.
    _stdout: Receiver<String>,
}

impl Server {
    /// `botlab serve --bind 127.0.0.1:0 --speed 10 --camera off`: at ten times real time the
    /// simulated camera renders all a core can, and a dozen servers at once would starve each
    /// other; a test of the camera starts its server `with_args`.
    pub fn start() -> Server {
        Server::with_args(&["--bind", "127.0.0.1:0", "--speed", "10", "--camera", "off"])
    }

    /// `botlab serve ARGS`; waits for the address line (and the token line if one follows).
    pub fn with_args(args: &[&str]) -> Server {
        let mut command = Command::new(env!("CARGO_BIN_EXE_botlab"));
        command.arg("serve").args(args);
        Server::spawn(command)
    }

    /// `botlab serve ARGS` with at most `fds` open files, as a service gets by default (1024).
    pub fn with_fd_limit(fds: u32, args: &[&str]) -> Server {
        let mut command = Command::new("sh");
        command
            .arg("-c")
            .arg(format!("ulimit -n {fds} && exec \"$0\" serve \"$@\""))
            .arg(env!("CARGO_BIN_EXE_botlab"))
            .args(args);
        Server::spawn(command)
    }

    fn spawn(mut command: Command) -> Server {
        let mut child = command
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("botlab starts");
        let rx = stdout_lines(&mut child);
        let first = match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(line) => line,
            Err(e) => {
                let _ = child.kill();
                let _ = child.wait();
                panic!("botlab serve printed no address line: {e}");
            }
        };
        let url = first
            .strip_prefix("listening on http://")
            .unwrap_or_else(|| panic!("unexpected first line {first:?}"));
        let printed: SocketAddr = url.parse().expect("the first line has an address");
        let addr = SocketAddr::from(([127, 0, 0, 1], printed.port()));
        // The token line is written and flushed together with the address line.
        let token = rx
            .recv_timeout(Duration::from_millis(500))
            .ok()
            .map(|line| {
                let rest = line
                    .strip_prefix("token: ")
                    .unwrap_or_else(|| panic!("unexpected second line {line:?}"));
                rest.split_whitespace()
                    .next()
                    .expect("a token after `token: `")
                    .to_string()
            });
        Server {
            child,
            addr,
            token,
            _stdout: rx,
        }
    }

    /// The server's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// How many file descriptors the server has open (its connections among them).
    pub fn open_fds(&self) -> usize {
        std::fs::read_dir(format!("/proc/{}/fd", self.pid()))
            .map(|d| d.count())
            .unwrap_or_else(|e| panic!("cannot list the server's descriptors: {e}"))
    }

    /// The server's resident memory, MiB.
    pub fn rss_mib(&self) -> f64 {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.pid()))
            .unwrap_or_else(|e| panic!("cannot read the server's status: {e}"));
        status
            .lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|kb| kb.parse::<f64>().ok())
            .map(|kb| kb / 1024.0)
            .expect("a VmRSS line")
    }

    /// Waits up to `limit` for the process to exit.
    pub fn wait_timeout(&mut self, limit: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + limit;
        loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return Some(status);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn auth(&self) -> Vec<(String, String)> {
        self.token
            .iter()
            .map(|t| ("Authorization".to_string(), format!("Bearer {t}")))
            .collect()
    }

    async fn call(&self, method: &str, path: &str, extra: &[(&str, &str)], body: &[u8]) -> Reply {
        let auth = self.auth();
        let mut headers: Vec<(&str, &str)> =
            auth.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
        headers.extend_from_slice(extra);
        http(self.addr, method, path, &headers, body).await
    }

    /// `GET path`.
    pub async fn get(&self, path: &str) -> Reply {
        self.call("GET", path, &[], b"").await
    }

    /// `DELETE path`.
    pub async fn delete(&self, path: &str) -> Reply {
        self.call("DELETE", path, &[], b"").await
    }

    /// `POST path` with a JSON body (sent as given, so it may be malformed).
    pub async fn post(&self, path: &str, json: &str) -> Reply {
        let ct = [("Content-Type", "application/json")];
        self.call("POST", path, &ct, json.as_bytes()).await
    }

    /// `POST path` without a body.
    pub async fn post_empty(&self, path: &str) -> Reply {
        self.call("POST", path, &[], b"").await
    }

    /// `PUT path` with a JSON body.
    pub async fn put(&self, path: &str, json: &str) -> Reply {
        let ct = [("Content-Type", "application/json")];
        self.call("PUT", path, &ct, json.as_bytes()).await
    }

    /// Any request.
    pub async fn request(
        &self,
        method: &str,
        path: &str,
        headers: &[(&str, &str)],
        body: &[u8],
    ) -> Reply {
        self.call(method, path, headers, body).await
    }

    /// `GET /api/status`, which must succeed.
    pub async fn status(&self) -> Value {
        let r = self.get("/api/status").await;
        assert_eq!(r.status, 200, "GET /api/status: {}", r.text());
        r.json()
    }

    /// Polls the status until `done` holds; panics with `what` and the last status after
    /// `limit` of wall time.
    pub async fn wait_for(
        &self,
        what: &str,
        limit: Duration,
        mut done: impl FnMut(&Value) -> bool,
    ) -> Value {
        let deadline = Instant::now() + limit;
        loop {
            let status = self.status().await;
            if done(&status) {
                return status;
            }
            assert!(
                Instant::now() < deadline,
                "timed out after {limit:?} waiting for {what}; last status: {status}"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// Waits until the simulator runs, SLAM has processed scans and the truth is known.
    pub async fn ready(&self) -> Value {
        self.wait_for("the robot to come up", Duration::from_secs(20), |s| {
            s["link"]["connected"] == true
                && s["slam"]["scans"].as_u64().unwrap_or(0) >= 3
                && s["truth"].is_object()
        })
        .await
    }

    /// Posts a goal, retrying while the planner has no map yet (409 `no_map`).
    pub async fn goal(&self, x: f64, y: f64) -> Reply {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            let r = self
                .post("/api/goal", &format!(r#"{{"x":{x},"y":{y}}}"#))
                .await;
            if r.status == 409 && r.error_code() == "no_map" && Instant::now() < deadline {
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
            return r;
        }
    }

    /// Connects to `/ws` with the server's token, if any.
    pub fn ws(&self) -> WsClient {
        let path = match &self.token {
            Some(t) => format!("/ws?token={t}"),
            None => "/ws".to_string(),
        };
        WsClient::connect(self.addr, &path)
            .unwrap_or_else(|e| panic!("the WebSocket did not connect: {e}"))
    }
}

/// How a `botlab serve` that was expected to refuse to start ended.
pub struct Refusal {
    /// Its exit status.
    pub status: ExitStatus,
    /// What it printed to stdout (a server that listened printed its address there).
    pub stdout: String,
    /// What it printed to stderr.
    pub stderr: String,
}

/// `botlab serve ARGS` that is expected to refuse to start; panics if it still runs after 10 s.
pub fn serve_refused(args: &[&str]) -> Refusal {
    let mut child = Command::new(env!("CARGO_BIN_EXE_botlab"))
        .arg("serve")
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("botlab starts");
    let deadline = Instant::now() + Duration::from_secs(10);
    while child.try_wait().expect("try_wait").is_none() {
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("botlab serve {args:?} was still running after 10 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let output = child.wait_with_output().expect("the output");
    Refusal {
        status: output.status,
        stdout: String::from_utf8_lossy(&output.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&output.stderr).into_owned(),
    }
}

/// A child's stdout, line by line, read on a thread of its own.
pub fn stdout_lines(child: &mut Child) -> Receiver<String> {
    let stdout = child.stdout.take().expect("stdout is piped");
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// An HTTP response.
#[derive(Debug)]
pub struct Reply {
    /// Status code.
    pub status: u16,
    /// Headers, names lower-cased.
    pub headers: Vec<(String, String)>,
    /// The body.
    pub body: Vec<u8>,
}

impl Reply {
    /// A header's value.
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    /// Asserts a 200, with the body in the message if not.
    #[track_caller]
    pub fn assert_ok(&self) {
        assert_eq!(self.status, 200, "{}", self.text());
    }

    /// The body as text.
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }

    /// The body as JSON, which it must be.
    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("body is not JSON ({e}): {}", self.text()))
    }

    /// The error's code, after checking the error shape `{"error":{"code":..,"message":..}}`
    /// and the JSON content type.
    pub fn error_code(&self) -> String {
        assert!(
            self.header("content-type")
                .is_some_and(|c| c.starts_with("application/json")),
            "error response is not JSON: {:?} {}",
            self.headers,
            self.text()
        );
        let v = self.json();
        let error = v
            .get("error")
            .and_then(Value::as_object)
            .unwrap_or_else(|| panic!("no `error` object in {v}"));
        assert!(
            error.get("message").is_some_and(Value::is_string),
            "no error message in {v}"
        );
        assert_eq!(error.len(), 2, "error has only code and message: {v}");
        error
            .get("code")
            .and_then(Value::as_str)
            .unwrap_or_else(|| panic!("no error code in {v}"))
            .to_string()
    }
}

/// How long one request may take, its answer read to the end.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(20);

/// One HTTP/1.1 request through ureq, on a blocking thread. A caller's own `Host` replaces the
/// address's; the body is sent as given (so it may be malformed), with a `Content-Length`
/// unless it is empty on a method that takes none. Any status is an answer.
pub async fn http(
    addr: SocketAddr,
    method: &str,
    target: &str,
    headers: &[(&str, &str)],
    body: &[u8],
) -> Reply {
    let what = format!("{method} {target}");
    let request = {
        let mut builder = ureq::http::Request::builder()
            .method(method)
            .uri(format!("http://{addr}{target}"));
        for (k, v) in headers {
            builder = builder.header(*k, *v);
        }
        builder
            .body(body.to_vec())
            .unwrap_or_else(|e| panic!("{what}: not a request: {e}"))
    };
    let exchange = tokio::task::spawn_blocking(move || {
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .max_redirects(0)
            .timeout_global(Some(REQUEST_TIMEOUT))
            .build()
            .into();
        let (parts, body) = request.into_parts();
        let bodyless =
            body.is_empty() && matches!(parts.method.as_str(), "GET" | "HEAD" | "DELETE");
        let mut response = if bodyless {
            agent.run(ureq::http::Request::from_parts(parts, ()))
        } else {
            agent.run(ureq::http::Request::from_parts(parts, body))
        }?;
        let headers = response
            .headers()
            .iter()
            .map(|(k, v)| {
                (
                    k.as_str().to_string(),
                    String::from_utf8_lossy(v.as_bytes()).into_owned(),
                )
            })
            .collect();
        let body = response
            .body_mut()
            .with_config()
            .limit(u64::MAX)
            .read_to_vec()?;
        Ok::<_, ureq::Error>(Reply {
            status: response.status().as_u16(),
            headers,
            body,
        })
    });
    tokio::time::timeout(REQUEST_TIMEOUT, exchange)
        .await
        .unwrap_or_else(|_| panic!("{what}: no answer within {REQUEST_TIMEOUT:?}"))
        .unwrap_or_else(|e| panic!("{what}: the request task failed: {e}"))
        .unwrap_or_else(|e| panic!("{what}: {e}"))
}

/// What the WebSocket client receives.
#[derive(Debug)]
pub enum WsMsg {
    /// A JSON text message.
    Text(Value),
    /// A binary frame.
    Binary(Vec<u8>),
}

impl WsMsg {
    /// A text message's `type`.
    pub fn text_type(&self) -> Option<&str> {
        match self {
            WsMsg::Text(v) => v.get("type").and_then(Value::as_str),
            WsMsg::Binary(_) => None,
        }
    }

    /// A binary frame's type byte.
    pub fn binary_type(&self) -> Option<u8> {
        match self {
            WsMsg::Binary(b) => b.first().copied(),
            WsMsg::Text(_) => None,
        }
    }
}

/// How a WebSocket connection attempt failed.
#[derive(Debug)]
pub enum WsRefused {
    /// The server answered the upgrade with this HTTP status.
    Status(u16),
    /// Anything else.
    Other(String),
}

impl std::fmt::Display for WsRefused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WsRefused::Status(s) => write!(f, "refused with HTTP {s}"),
            WsRefused::Other(m) => f.write_str(m),
        }
    }
}

/// A blocking WebSocket client (tungstenite, through tokio-tungstenite's re-export), safe to
/// call from the multi-threaded test runtime.
pub struct WsClient {
    ws: tungstenite::WebSocket<std::net::TcpStream>,
}

impl WsClient {
    /// Connects to `ws://addr{path}`.
    pub fn connect(addr: SocketAddr, path: &str) -> Result<WsClient, WsRefused> {
        WsClient::connect_with(addr, path, &[])
    }

    /// Connects to `ws://addr{path}` with extra handshake headers (`Origin`, `Host`).
    pub fn connect_with(
        addr: SocketAddr,
        path: &str,
        headers: &[(&str, &str)],
    ) -> Result<WsClient, WsRefused> {
        use tungstenite::client::IntoClientRequest;
        use tungstenite::http::{HeaderName, HeaderValue};
        tokio::task::block_in_place(|| {
            let stream =
                std::net::TcpStream::connect(addr).map_err(|e| WsRefused::Other(e.to_string()))?;
            stream
                .set_read_timeout(Some(Duration::from_secs(10)))
                .map_err(|e| WsRefused::Other(e.to_string()))?;
            let url = format!("ws://{addr}{path}");
            let mut request = url
                .as_str()
                .into_client_request()
                .map_err(|e| WsRefused::Other(e.to_string()))?;
            for (k, v) in headers {
                let name = HeaderName::from_bytes(k.as_bytes())
                    .map_err(|e| WsRefused::Other(e.to_string()))?;
                let value =
                    HeaderValue::from_str(v).map_err(|e| WsRefused::Other(e.to_string()))?;
                request.headers_mut().insert(name, value);
            }
            match tungstenite::client(request, stream) {
                Ok((ws, _)) => Ok(WsClient { ws }),
                Err(tungstenite::HandshakeError::Failure(tungstenite::Error::Http(r))) => {
                    Err(WsRefused::Status(r.status().as_u16()))
                }
                Err(tungstenite::HandshakeError::Failure(e)) => {
                    Err(WsRefused::Other(e.to_string()))
                }
                Err(tungstenite::HandshakeError::Interrupted(_)) => {
                    Err(WsRefused::Other("handshake interrupted".into()))
                }
            }
        })
    }

    /// Reads messages for at most `limit`, handing each to `take` until it returns
    /// `Some(Some(v))` (then `Some(v)`) or `Some(None)` (then `None`); `None` after `limit`.
    /// A read error other than the timeout goes to `failed`.
    fn read_within<T>(
        &mut self,
        limit: Duration,
        mut take: impl FnMut(Message) -> Option<Option<T>>,
        failed: impl Fn(tungstenite::Error) -> Option<T>,
    ) -> Option<T> {
        let deadline = Instant::now() + limit;
        tokio::task::block_in_place(|| loop {
            let left = deadline.checked_duration_since(Instant::now())?;
            if left.is_zero() {
                return None;
            }
            self.ws
                .get_mut()
                .set_read_timeout(Some(left))
                .expect("set_read_timeout");
            match self.ws.read() {
                Ok(message) => {
                    if let Some(outcome) = take(message) {
                        return outcome;
                    }
                }
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(e) => return failed(e),
            }
        })
    }

    /// The next text or binary message within `limit`, or `None`.
    pub fn next(&mut self, limit: Duration) -> Option<WsMsg> {
        self.read_within(
            limit,
            |message| match message {
                Message::Text(t) => {
                    let v = serde_json::from_str(t.as_str())
                        .unwrap_or_else(|e| panic!("text message is not JSON ({e}): {t}"));
                    Some(Some(WsMsg::Text(v)))
                }
                Message::Binary(b) => Some(Some(WsMsg::Binary(b.to_vec()))),
                Message::Close(_) => Some(None),
                _ => None,
            },
            |e| panic!("the WebSocket failed: {e}"),
        )
    }

    /// Reads until the server closes: its close code, or `None` if the connection ended
    /// without a close frame or stayed open for `limit`.
    pub fn close_code(&mut self, limit: Duration) -> Option<u16> {
        self.read_within(
            limit,
            |message| match message {
                Message::Close(frame) => Some(frame.map(|f| u16::from(f.code))),
                _ => None,
            },
            |_| None,
        )
    }

    /// Sends a text message; `false` if the connection is gone.
    pub fn try_send_text(&mut self, text: &str) -> bool {
        tokio::task::block_in_place(|| self.ws.send(Message::text(text.to_string())).is_ok())
    }

    /// Sends a text message.
    pub fn send_text(&mut self, text: &str) {
        tokio::task::block_in_place(|| {
            self.ws
                .send(Message::text(text.to_string()))
                .expect("the WebSocket message is sent")
        });
    }
}

/// The client's copy of the map, as the binary frames build it.
#[derive(Debug, Clone, PartialEq)]
pub struct MapCopy {
    /// Grid replacements so far.
    pub epoch: u32,
    /// Changes so far.
    pub version: u32,
    /// Cells across.
    pub width: usize,
    /// Cells up.
    pub height: usize,
    /// m per cell.
    pub resolution_m: f32,
    /// Map-frame corner, m.
    pub origin: [f32; 2],
    /// Log-odds, row-major from the origin.
    pub cells: Vec<i8>,
}

fn u32_at(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes(b[i..i + 4].try_into().expect("4 bytes"))
}

fn u16_at(b: &[u8], i: usize) -> usize {
    usize::from(u16::from_le_bytes(b[i..i + 2].try_into().expect("2 bytes")))
}

fn f32_at(b: &[u8], i: usize) -> f32 {
    f32::from_le_bytes(b[i..i + 4].try_into().expect("4 bytes"))
}

impl MapCopy {
    /// Reads a keyframe (type 1).
    pub fn from_keyframe(frame: &[u8]) -> MapCopy {
        assert!(frame.len() >= 32, "keyframe header is 32 bytes");
        assert_eq!(&frame[..4], &[1, 0, 0, 0], "keyframe type bytes");
        let (width, height) = (u32_at(frame, 12) as usize, u32_at(frame, 16) as usize);
        assert_eq!(
            frame.len(),
            32 + width * height,
            "keyframe length for {width}×{height}"
        );
        MapCopy {
            epoch: u32_at(frame, 4),
            version: u32_at(frame, 8),
            width,
            height,
            resolution_m: f32_at(frame, 20),
            origin: [f32_at(frame, 24), f32_at(frame, 28)],
            cells: frame[32..].iter().map(|&c| c as i8).collect(),
        }
    }

    /// Applies a delta (type 2); returns the number of tiles. The frame must belong to this
    /// epoch, its tiles must lie inside the map, and its length must be exactly its tiles.
    pub fn apply_delta(&mut self, frame: &[u8]) -> usize {
        assert!(frame.len() >= 16, "delta header is 16 bytes");
        assert_eq!(&frame[..4], &[2, 0, 0, 0], "delta type bytes");
        assert_eq!(u32_at(frame, 4), self.epoch, "a delta of another epoch");
        let version = u32_at(frame, 8);
        assert!(
            version >= self.version,
            "delta version {version} after {}",
            self.version
        );
        let tiles = u32_at(frame, 12) as usize;
        let mut at = 16;
        for _ in 0..tiles {
            assert!(frame.len() >= at + 8, "truncated tile header");
            let (x, y, w, h) = (
                u16_at(frame, at),
                u16_at(frame, at + 2),
                u16_at(frame, at + 4),
                u16_at(frame, at + 6),
            );
            at += 8;
            assert!(
                x + w <= self.width && y + h <= self.height,
                "tile {x},{y} {w}×{h} outside the {}×{} map",
                self.width,
                self.height
            );
            assert!(frame.len() >= at + w * h, "truncated tile cells");
            for row in y..y + h {
                for col in x..x + w {
                    self.cells[row * self.width + col] = frame[at] as i8;
                    at += 1;
                }
            }
        }
        assert_eq!(at, frame.len(), "delta frame has bytes beyond its tiles");
        self.version = version;
        tiles
    }

    /// Cells that differ from `other`'s.
    pub fn differing_cells(&self, other: &MapCopy) -> usize {
        self.cells
            .iter()
            .zip(&other.cells)
            .filter(|(a, b)| a != b)
            .count()
    }
}
