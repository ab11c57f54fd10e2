//! System tests of the real-robot link: `botlab serve --serial --lidar` against `botlab
//! emulate`, the simulated MBot behind two pseudo-terminals that speak the Pico's and the
//! RPLidar's byte protocols. Both are the real binary, as separate processes.

#[path = "support/mod.rs"]
#[allow(dead_code)]
mod support;

use serde_json::Value;
use std::io::Write;
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};
use support::{stdout_lines, Server};

/// A running `botlab emulate`: commands in on stdin, JSON events out.
struct Emulator {
    child: Child,
    stdin: ChildStdin,
    /// Its stdout: JSON lines.
    events: Receiver<String>,
    pico: PathBuf,
    lidar: PathBuf,
    _dir: TempDir,
}

/// A directory removed when dropped.
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

impl Emulator {
    fn start(extra: &[&str]) -> Emulator {
        let dir = std::env::temp_dir().join(format!(
            "botlab-serial-{}-{}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos())
        ));
        let mut child = Command::new(env!("CARGO_BIN_EXE_botlab"))
            .arg("emulate")
            .arg("--dir")
            .arg(&dir)
            .args(extra)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("botlab emulate starts");
        let stdin = child.stdin.take().expect("stdin is piped");
        let events = stdout_lines(&mut child);
        let mut emulator = Emulator {
            pico: PathBuf::new(),
            lidar: PathBuf::new(),
            child,
            stdin,
            events,
            _dir: TempDir(dir),
        };
        let ports = emulator.event(Duration::from_secs(30), |v| v["pico"].is_string());
        let path = |k: &str| PathBuf::from(ports[k].as_str().expect("a port path"));
        (emulator.pico, emulator.lidar) = (path("pico"), path("lidar"));
        emulator
    }

    fn send(&mut self, command: &str) {
        writeln!(self.stdin, "{command}").expect("the emulator reads commands");
        self.stdin.flush().expect("flush");
    }

    /// The next event that `matches`, within `limit`.
    fn event(&mut self, limit: Duration, matches: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + limit;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.events.recv_timeout(left) {
                Ok(line) => match serde_json::from_str::<Value>(&line) {
                    Ok(v) if matches(&v) => return v,
                    _ => {}
                },
                Err(e) => panic!("no such event from the emulator within {limit:?}: {e}"),
            }
        }
    }

    /// The emulator's status: the true pose, wheel speeds, commands and their latency.
    fn status(&mut self) -> Value {
        self.send("status");
        self.event(Duration::from_secs(5), |v| v["event"] == "status")
    }

    /// `botlab serve` on this emulator's ports.
    fn serve(&self) -> Server {
        Server::with_args(&[
            "--bind",
            "127.0.0.1:0",
            "--serial",
            self.pico.to_str().expect("a UTF-8 path"),
            "--lidar",
            self.lidar.to_str().expect("a UTF-8 path"),
        ])
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// One emulator and server pair at a time: each runs in real time, with limits of a second.
async fn one_at_a_time() -> tokio::sync::MutexGuard<'static, ()> {
    static TURN: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());
    TURN.lock().await
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// Both devices up and SLAM running on the lidar's scans.
async fn ready(server: &Server) -> Value {
    server
        .wait_for(
            "both ports up and SLAM running",
            Duration::from_secs(20),
            |s| {
                s["link"]["connected"] == true
                    && s["link"]["lidar_connected"] == true
                    && s["slam"]["scans"].as_u64().unwrap_or(0) >= 5
            },
        )
        .await
}

/// Waits up to `limit` for `link[flag]` to go false, and checks the autonomy paused for it.
async fn goes_down(server: &Server, flag: &str, limit: Duration, why: &str) -> Value {
    let s = server
        .wait_for(&format!("{flag} to go false"), limit, |s| {
            s["link"][flag] == false
        })
        .await;
    assert!(
        s["paused"].as_str().is_some_and(|p| p.contains(why)),
        "paused: {}",
        s["paused"]
    );
    s
}

/// Waits for `link[flag]` to come back and the pause to end.
async fn comes_back(server: &Server, flag: &str) -> Value {
    server
        .wait_for(
            &format!("{flag} to come back"),
            Duration::from_secs(5),
            |s| s["link"][flag] == true && s["paused"].is_null(),
        )
        .await
}

/// Sends a goal and waits until the emulated wheels turn.
async fn drive_off(server: &Server, emulator: &mut Emulator) {
    server.goal(0.6, 0.0).await.assert_ok();
    let deadline = Instant::now() + Duration::from_secs(10);
    while num(&emulator.status()["wheel_speeds_radps"][0]).abs() < 2.0 {
        assert!(Instant::now() < deadline, "the robot never drove");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Signals the server and waits for it to exit.
fn signal(server: &mut Server, signal: &str) {
    let sent = Command::new("kill")
        .args([signal, &server.pid().to_string()])
        .status()
        .expect("kill runs");
    assert!(sent.success());
    assert!(server.wait_timeout(Duration::from_secs(5)).is_some());
}

/// The emulator's status, checking that its wheels stand (almost) still.
fn stopped(emulator: &mut Emulator) -> Value {
    let s = emulator.status();
    let speeds = &s["wheel_speeds_radps"];
    assert!(
        num(&speeds[0]).abs() < 0.5 && num(&speeds[1]).abs() < 0.5,
        "the wheels still turn: {speeds}"
    );
    s
}

/// One emulator, the server on its ports, both devices up and SLAM running; one at a time.
struct Rig {
    emulator: Emulator,
    server: Server,
    /// The status once ready.
    ready: Value,
    _turn: tokio::sync::MutexGuard<'static, ()>,
}

async fn rig(emulate_args: &[&str]) -> Rig {
    let turn = one_at_a_time().await;
    let emulator = Emulator::start(emulate_args);
    let server = emulator.serve();
    let ready = ready(&server).await;
    Rig {
        emulator,
        server,
        ready,
        _turn: turn,
    }
}

/// The first message the Pico heard since it was (re)connected is a stop.
fn assert_first_message_is_a_stop(emulator: &mut Emulator) {
    let first = emulator.event(Duration::from_secs(10), |v| v["event"] == "first_message");
    assert_eq!(first["message"]["topic"], "MBOT_VEL_CMD", "{first}");
    assert_eq!(num(&first["message"]["vx"]), 0.0);
    assert_eq!(num(&first["message"]["wz"]), 0.0);
}

/// The maze's start, where the map frame's origin is on the real robot.
const START: (f64, f64) = (0.305, 0.305);

/// Drives 0.6 m ahead and checks the emulated robot really got there.
async fn drive_to_a_goal(server: &Server, emulator: &mut Emulator) {
    server.goal(0.6, 0.0).await.assert_ok();
    let s = server
        .wait_for("the goal to be reached", Duration::from_secs(30), |s| {
            s["navigation"]["state"] != "following"
        })
        .await;
    assert_eq!(s["navigation"]["state"], "reached", "{}", s["navigation"]);
    let truth = emulator.status();
    let (x, y) = (num(&truth["pose"]["x"]), num(&truth["pose"]["y"]));
    let off = (x - (START.0 + 0.6)).hypot(y - START.1);
    assert!(
        off < 0.1,
        "the emulated robot is at ({x:.3}, {y:.3}), {off:.3} m off"
    );
    assert_eq!(truth["contacts"], 0);
}

#[tokio::test(flavor = "current_thread")]
async fn the_server_drives_the_emulated_robot_to_a_goal_through_both_ports() {
    let mut rig = rig(&[]).await;
    // The first thing the Pico hears from a new connection is a stop.
    assert_first_message_is_a_stop(&mut rig.emulator);
    let (emulator, server) = (&mut rig.emulator, &rig.server);
    // Rates are measured over a second.
    let s = server
        .wait_for("the telemetry rate", Duration::from_secs(3), |s| {
            num(&s["link"]["telemetry_hz"]) > 0.0
        })
        .await;
    assert_eq!(s["link"]["kind"], "serial");
    assert_eq!(s["link"]["firmware"], "botlab");
    assert!(
        s["link"]["lidar"]
            .as_str()
            .is_some_and(|l| l.contains("RPLidar")),
        "{}",
        s["link"]
    );
    let hz = num(&s["link"]["telemetry_hz"]);
    assert!((150.0..=300.0).contains(&hz), "telemetry at {hz} Hz");
    // Gains go down the wire to the running firmware loop.
    let mut pid = server.get("/api/pid").await.json();
    pid["firmware"]["wheel"]["kp"] = serde_json::json!(0.4);
    server.put("/api/pid", &pid.to_string()).await.assert_ok();
    let deadline = Instant::now() + Duration::from_secs(2);
    while (num(&emulator.status()["wheel_gains"][0]) - 0.4).abs() > 1e-6 {
        assert!(
            Instant::now() < deadline,
            "the gains never reached the firmware"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    drive_to_a_goal(server, emulator).await;
}

#[tokio::test(flavor = "current_thread")]
async fn the_stock_firmware_drives_open_loop_and_refuses_gain_changes() {
    let mut rig = rig(&["--stock"]).await;
    let (emulator, server) = (&mut rig.emulator, &rig.server);
    server
        .wait_for("the firmware to be known", Duration::from_secs(5), |s| {
            s["link"]["firmware"] == "stock"
        })
        .await;
    let pid = server.get("/api/pid").await.json();
    let mut changed = pid.clone();
    changed["firmware"]["wheel"]["kp"] = serde_json::json!(0.5);
    let r = server.put("/api/pid", &changed.to_string()).await;
    assert_eq!(r.status, 409, "{}", r.text());
    assert_eq!(r.error_code(), "stock_firmware");
    drive_to_a_goal(server, emulator).await;
}

#[tokio::test(flavor = "current_thread")]
async fn unplugging_the_pico_pauses_the_autonomy_and_reconnecting_sends_a_stop_first() {
    let mut rig = rig(&[]).await;
    let (emulator, server) = (&mut rig.emulator, &rig.server);
    assert_first_message_is_a_stop(emulator);
    emulator.send("unplug pico");
    goes_down(server, "connected", Duration::from_secs(2), "pico").await;
    emulator.send("plug pico");
    assert_first_message_is_a_stop(emulator);
    comes_back(server, "connected").await;
    drive_to_a_goal(server, emulator).await;
}

#[tokio::test(flavor = "current_thread")]
async fn garbage_and_corrupted_frames_are_counted_and_skipped_without_losing_the_streams() {
    let mut rig = rig(&[]).await;
    let (emulator, server, before) = (&mut rig.emulator, &rig.server, &rig.ready);
    emulator.send("garbage pico 600");
    emulator.send("corrupt pico 25");
    emulator.send("garbage lidar 400");
    let scans = before["slam"]["scans"].as_u64().unwrap_or(0);
    let s = server
        .wait_for("the damage to be counted", Duration::from_secs(5), |s| {
            s["link"]["dropped_frames"].as_u64().unwrap_or(0) >= 25
                && s["link"]["garbage_bytes"].as_u64().unwrap_or(0) >= 600
        })
        .await;
    // Both streams go on.
    let s = server
        .wait_for(
            "scans and telemetry to go on",
            Duration::from_secs(5),
            |later| {
                later["slam"]["scans"].as_u64().unwrap_or(0) > scans + 8
                    && later["time_s"].as_f64() > s["time_s"].as_f64()
            },
        )
        .await;
    assert_eq!(s["link"]["connected"], true);
    assert_eq!(s["link"]["lidar_connected"], true);
    drive_to_a_goal(server, emulator).await;
}

#[tokio::test(flavor = "current_thread")]
async fn a_lidar_that_stops_sending_is_reported_within_a_second_and_recovers() {
    let mut rig = rig(&[]).await;
    let (emulator, server) = (&mut rig.emulator, &rig.server);
    emulator.send("silence lidar");
    goes_down(server, "lidar_connected", Duration::from_secs(1), "lidar").await;
    emulator.send("resume lidar");
    comes_back(server, "lidar_connected").await;
}

#[tokio::test(flavor = "current_thread")]
async fn a_stalled_lidar_motor_is_reported_and_the_lidar_restarted() {
    let mut rig = rig(&[]).await;
    let (emulator, server) = (&mut rig.emulator, &rig.server);
    emulator.send("stall lidar");
    goes_down(server, "lidar_connected", Duration::from_secs(3), "motor").await;
    emulator.send("resume lidar");
    let s = comes_back(server, "lidar_connected").await;
    let scans = s["slam"]["scans"].as_u64().unwrap_or(0);
    server
        .wait_for("scans to flow again", Duration::from_secs(3), |s| {
            s["slam"]["scans"].as_u64().unwrap_or(0) > scans + 3
        })
        .await;
}

#[tokio::test(flavor = "current_thread")]
async fn the_emulated_pico_stops_the_motors_when_the_server_dies() {
    let mut rig = rig(&[]).await;
    let (emulator, server) = (&mut rig.emulator, &mut rig.server);
    drive_off(server, emulator).await;
    signal(server, "-KILL");
    // The firmware's 250 ms command timeout, and the wheels' spin-down.
    tokio::time::sleep(Duration::from_millis(600)).await;
    stopped(emulator);
}

#[tokio::test(flavor = "current_thread")]
async fn a_server_that_shuts_down_leaves_the_robot_stopped_and_the_lidar_motor_off() {
    let mut rig = rig(&["--stock"]).await;
    let (emulator, server) = (&mut rig.emulator, &mut rig.server);
    assert_eq!(emulator.status()["lidar_motor"], true);
    drive_off(server, emulator).await;
    signal(server, "-TERM");
    // The stock firmware has no command timeout: only the server's last stop halts it this
    // soon (its timesync rule would take a second).
    tokio::time::sleep(Duration::from_millis(400)).await;
    let s = stopped(emulator);
    assert_eq!(s["lidar_motor"], false, "the lidar's motor is still on");
}
