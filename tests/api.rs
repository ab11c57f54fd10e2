//! System tests of `botlab serve`: each test starts the real binary on a free loopback port
//! (the simulated MBot in the built-in maze, 10× real time unless said otherwise) and drives it
//! through its REST API and its WebSocket, as the dashboard would. What a request alone shows
//! (bodies refused, codes, limits, the token) is tested in-process, next to the handlers in
//! `server/src/api/`.

#[path = "support/mod.rs"]
#[allow(dead_code)]
mod support;

use serde_json::{json, Value};
use std::time::{Duration, Instant};
use support::{http, serve_refused, MapCopy, Reply, Server, WsClient, WsMsg, WsRefused};

/// The robot's start in the maze (map frame == world frame in simulation).
const START: (f64, f64) = (0.305, 0.305);
/// The centre of the maze's far corner cell.
const FAR_CORNER: (f64, f64) = (2.745, 2.135);

fn secs(s: f64) -> Duration {
    Duration::from_secs_f64(s)
}

fn num(v: &Value, what: &str) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("{what} is not a number: {v}"))
}

/// A pose object's (x, y, theta).
fn pose(v: &Value) -> (f64, f64, f64) {
    (
        num(&v["x"], "x"),
        num(&v["y"], "y"),
        num(&v["theta"], "theta"),
    )
}

fn distance(a: (f64, f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

fn moved(a: (f64, f64, f64), b: (f64, f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1) + (a.2 - b.2).abs()
}

/// The course's `.map` text: header, then `height` rows of `width` cells.
struct TextMap {
    origin: (f64, f64),
    width: usize,
    height: usize,
    resolution_m: f64,
    cells: Vec<i32>,
}

impl TextMap {
    fn parse(text: &str) -> TextMap {
        let mut lines = text.lines();
        let header: Vec<&str> = lines
            .next()
            .expect("a header line")
            .split_whitespace()
            .collect();
        assert_eq!(
            header.len(),
            5,
            "header is `origin_x origin_y width height resolution`: {header:?}"
        );
        let f = |i: usize| -> f64 { header[i].parse().expect("a number in the header") };
        let (width, height): (usize, usize) = (
            header[2].parse().expect("an integer width"),
            header[3].parse().expect("an integer height"),
        );
        let mut cells = Vec::with_capacity(width * height);
        let mut rows = 0;
        for line in lines.filter(|l| !l.trim().is_empty()) {
            let row: Vec<i32> = line
                .split_whitespace()
                .map(|c| c.parse().expect("an integer cell"))
                .collect();
            assert_eq!(row.len(), width, "row {rows} has {} cells", row.len());
            cells.extend(row);
            rows += 1;
        }
        assert_eq!(rows, height, "the map has {height} rows");
        assert!(
            cells.iter().all(|c| (-128..=127).contains(c)),
            "cells are i8"
        );
        TextMap {
            origin: (f(0), f(1)),
            width,
            height,
            resolution_m: f(4),
            cells,
        }
    }

    fn at(&self, x: f64, y: f64) -> i32 {
        let col = ((x - self.origin.0) / self.resolution_m).floor() as usize;
        let row = ((y - self.origin.1) / self.resolution_m).floor() as usize;
        self.cells[row * self.width + col]
    }
}

/// Asserts a 4xx refusal with this code.
#[track_caller]
fn assert_refused(r: &Reply, code: &str) {
    assert!(
        (400..500).contains(&r.status),
        "4xx: {} {}",
        r.status,
        r.text()
    );
    assert_eq!(r.error_code(), code, "{}", r.text());
}

/// Sends the robot to the far corner and waits until it has driven 10 cm.
async fn under_way_to_the_far_corner(server: &Server, start: (f64, f64, f64)) {
    let r = server.goal(FAR_CORNER.0, FAR_CORNER.1).await;
    r.assert_ok();
    server
        .wait_for("the robot to be under way", secs(10.0), |s| {
            s["navigation"]["state"] == "following"
                && distance(pose(&s["truth"]), (start.0, start.1)) > 0.1
        })
        .await;
}

/// After `settle_ms`, two statuses half a second apart: the robot's truth moved less than 5 mm
/// between them.
async fn stands_still(server: &Server, settle_ms: u64) -> (Value, Value) {
    tokio::time::sleep(Duration::from_millis(settle_ms)).await;
    let a = server.status().await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let b = server.status().await;
    let (ta, tb) = (pose(&a["truth"]), pose(&b["truth"]));
    assert!(moved(ta, tb) < 0.005, "the robot stopped: {ta:?} → {tb:?}");
    (a, b)
}

/// The next map frame (keyframe or delta), skipping everything else.
fn next_map_frame(ws: &mut WsClient, limit: Duration) -> Vec<u8> {
    let deadline = Instant::now() + limit;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match ws.next(left) {
            Some(WsMsg::Binary(b)) if matches!(b.first(), Some(1 | 2)) => return b,
            Some(_) => {}
            None => panic!("no map frame within {limit:?}"),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Status and navigation

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn status_reports_a_finite_pose_a_connected_link_full_slam_and_idle_exploration() {
    let server = Server::start();
    let s = server
        .wait_for("the link to connect", secs(10.0), |s| {
            s["link"]["connected"] == true
        })
        .await;
    let (x, y, theta) = pose(&s["pose"]);
    assert!(x.is_finite() && y.is_finite() && theta.is_finite(), "{s}");
    assert!(
        distance((x, y, theta), START) < 0.1,
        "pose near the start: {s}"
    );
    assert_eq!(s["slam"]["mode"], "full", "{s}");
    assert_eq!(s["exploration"]["available"], true, "{s}");
    assert_eq!(s["exploration"]["active"], false, "{s}");
    assert_eq!(s["navigation"]["state"], "idle", "{s}");
    assert_eq!(s["estop"], false, "{s}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_goal_across_the_maze_is_reached_without_touching_a_wall() {
    let server = Server::start();
    server.ready().await;
    let r = server.goal(FAR_CORNER.0, FAR_CORNER.1).await;
    assert_eq!(r.status, 200, "goal accepted: {}", r.text());
    let path = r.json()["path"].as_array().cloned().expect("a path");
    assert!(path.len() >= 2, "a path of waypoints: {path:?}");
    let last = pose(path.last().expect("a last waypoint"));
    assert!(
        distance(last, FAR_CORNER) < 1e-6,
        "the path ends at the goal"
    );
    // The status is published at 10 Hz: the new state shows within a few of them.
    server
        .wait_for("navigation following", secs(0.5), |s| {
            s["navigation"]["state"] != "idle"
        })
        .await;
    let s = server
        .wait_for("the goal to be reached", secs(60.0), |s| {
            assert_eq!(s["contacts"], 0, "the robot touched a wall: {s}");
            let state = &s["navigation"]["state"];
            assert!(
                state == "following" || state == "reached",
                "navigation gave up: {s}"
            );
            state == "reached"
        })
        .await;
    let truth = pose(&s["truth"]);
    assert!(
        distance(truth, FAR_CORNER) < 0.1,
        "the simulator's truth {truth:?} within 0.1 m of the goal"
    );
    assert_eq!(s["contacts"], 0, "{s}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_goal_outside_the_map_is_refused_within_a_second() {
    let server = Server::start();
    server.ready().await;
    // Until SLAM's first map reaches the planner the answer is `no_map`; either way it is fast.
    let deadline = Instant::now() + secs(10.0);
    let (r, took) = loop {
        let asked = Instant::now();
        let r = server.post("/api/goal", r#"{"x":50,"y":1}"#).await;
        let took = asked.elapsed();
        assert!(took < secs(1.0), "answered in {took:?}");
        if r.status == 409 && r.error_code() == "no_map" && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(50)).await;
            continue;
        }
        break (r, took);
    };
    assert_refused(&r, "goal_outside_map");
    assert!(took < secs(1.0));
    let s = server.status().await;
    assert_eq!(s["navigation"]["state"], "idle", "nothing to follow: {s}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refused_goal_leaves_the_goal_in_progress_alone() {
    let server = Server::start();
    server.ready().await;
    let r = server.goal(FAR_CORNER.0, FAR_CORNER.1).await;
    r.assert_ok();
    server
        .wait_for("navigation following", secs(0.5), |s| {
            s["navigation"]["state"] == "following"
        })
        .await;
    let r = server.post("/api/goal", r#"{"x":50,"y":1}"#).await;
    assert_eq!(r.status, 422, "{}", r.text());
    assert_eq!(r.error_code(), "goal_outside_map");
    let s = server
        .wait_for("the first goal reached", secs(60.0), |s| {
            let state = &s["navigation"]["state"];
            assert!(state == "following" || state == "reached", "{s}");
            state == "reached"
        })
        .await;
    let goal = pose(&s["navigation"]["goal"]);
    assert!(distance(goal, FAR_CORNER) < 1e-9, "the first goal: {s}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_goal_on_a_mapped_wall_is_refused_with_the_planners_code() {
    let server = Server::start();
    server.ready().await;
    // The outer wall below the start cell, in the robot's view from the start.
    let wall = (0.61, 0.0);
    let deadline = Instant::now() + secs(20.0);
    loop {
        let map = TextMap::parse(&server.get("/api/map.map").await.text());
        if map.at(wall.0, wall.1) >= 20 {
            break;
        }
        assert!(Instant::now() < deadline, "the wall never got mapped");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    // Give the planner time to pick up the map (it refreshes every 0.5 s of robot time).
    tokio::time::sleep(Duration::from_millis(300)).await;
    let r = server.goal(wall.0, wall.1).await;
    assert_refused(&r, "goal_in_collision");
    let s = server.status().await;
    assert_eq!(s["navigation"]["state"], "idle", "{s}");
}

// ---------------------------------------------------------------------------------------------
// Teleop and the emergency stop

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn teleop_drives_the_robot_and_the_deadman_stops_it_half_a_second_later() {
    let server = Server::start();
    let start = pose(&server.ready().await["truth"]);
    // 0.1 m/s: the 0.5 s deadman at 10× is 5 s of robot time, 0.5 m, short of the wall
    // ahead of the start (x = 1.22 m), so a robot that keeps going would hit it.
    let r = server.post("/api/teleop", r#"{"vx":0.1,"wz":0}"#).await;
    let sent = Instant::now();
    r.assert_ok();
    assert_eq!(r.json()["ok"], true);
    server
        .wait_for("teleop in control", secs(0.45), |s| s["teleop"] == true)
        .await;
    server
        .wait_for("the robot to move", secs(2.0), |s| {
            pose(&s["truth"]).0 > start.0 + 0.02
        })
        .await;
    let stopped = server
        .wait_for("the deadman", secs(3.0), |s| s["teleop"] == false)
        .await;
    let after = sent.elapsed();
    assert!(after >= secs(0.4), "the deadman waits 0.5 s, not {after:?}");
    assert!(after < secs(1.5), "the deadman fired after {after:?}");
    assert_eq!(stopped["navigation"]["state"], "idle", "{stopped}");
    // Let it brake, then it must stand still.
    let (a, b) = stands_still(&server, 300).await;
    let tb = pose(&b["truth"]);
    // SLAM's estimate of a robot at rest still jitters by millimetres and milliradians.
    assert!(
        moved(pose(&a["pose"]), pose(&b["pose"])) < 0.02,
        "the estimate stopped too: {a} → {b}"
    );
    assert!(tb.0 > start.0 + 0.1 && tb.0 < 1.0, "drove ~0.5 m: {tb:?}");
    assert_eq!(b["contacts"], 0, "{b}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_estop_cancels_the_goal_stops_the_motors_and_refuses_commands_until_released() {
    let server = Server::start();
    let start = pose(&server.ready().await["truth"]);
    let mut ws = server.ws();
    ws.send_text(r#"{"subscribe":["telemetry"]}"#);
    under_way_to_the_far_corner(&server, start).await;
    let r = server.post_empty("/api/estop").await;
    let engaged = Instant::now();
    r.assert_ok();
    let s = server.status().await;
    assert_eq!(s["estop"], true, "{s}");
    assert_eq!(s["navigation"]["state"], "cancelled", "{s}");
    assert_eq!(s["navigation"]["by"], "estop", "{s}");
    // The firmware's own telemetry shows zero duty within one controller tick (20 ms of robot
    // time) of the moment the stop was sent, and from then on.
    let stopped_s = r.json()["time_us"]
        .as_f64()
        .expect("the e-stop's robot time")
        * 1e-6;
    let tick_s = 0.02;
    let mut after = Vec::new();
    while engaged.elapsed() < secs(2.0) && after.len() < 50 {
        let Some(WsMsg::Text(v)) = ws.next(secs(0.5)) else {
            continue;
        };
        if v["type"] != "telemetry" {
            continue;
        }
        for t in v["samples"].as_array().cloned().unwrap_or_default() {
            if t["t"].as_f64().is_some_and(|t| t > stopped_s + tick_s) {
                after.push(t);
            }
        }
    }
    assert!(!after.is_empty(), "telemetry after the e-stop");
    for t in &after {
        assert_eq!(
            t["pwm"],
            json!([0.0, 0.0]),
            "duty one tick after the stop: {t}"
        );
    }
    // And the robot stands still.
    stands_still(&server, 300).await;
    // Goals and teleop are refused while it is engaged.
    let r = server.goal(FAR_CORNER.0, FAR_CORNER.1).await;
    assert_eq!(r.status, 409, "a goal during the e-stop: {}", r.text());
    assert_eq!(r.error_code(), "estop_engaged");
    let r = server.post("/api/teleop", r#"{"vx":0.1,"wz":0}"#).await;
    assert_eq!(r.status, 409, "teleop during the e-stop: {}", r.text());
    assert_eq!(r.error_code(), "estop_engaged");
    let s = server.status().await;
    assert_eq!(s["teleop"], false, "{s}");
    assert_eq!(s["navigation"]["state"], "cancelled", "{s}");
    // Released, the robot takes goals again.
    let r = server.delete("/api/estop").await;
    r.assert_ok();
    let s = server.status().await;
    assert_eq!(s["estop"], false, "{s}");
    let r = server.goal(FAR_CORNER.0, FAR_CORNER.1).await;
    assert_eq!(r.status, 200, "a goal after the release: {}", r.text());
    server
        .wait_for("following again", secs(0.5), |s| {
            s["navigation"]["state"] == "following"
        })
        .await;
}

// ---------------------------------------------------------------------------------------------
// Gains, SLAM, maps, localization, exploration

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn releasing_the_estop_does_not_move_the_robot() {
    let server = Server::start();
    let start = pose(&server.ready().await["truth"]);
    server
        .post("/api/teleop", r#"{"vx":0.4,"wz":0}"#)
        .await
        .assert_ok();
    server
        .wait_for("the robot to drive", secs(3.0), |s| {
            pose(&s["truth"]).0 > start.0 + 0.15
        })
        .await;
    server.post_empty("/api/estop").await.assert_ok();
    // At rest under the e-stop (0.3 s is 3 s of robot time at 10×).
    tokio::time::sleep(Duration::from_millis(300)).await;
    let before = pose(&server.status().await["truth"]);
    server.delete("/api/estop").await.assert_ok();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let after = pose(&server.status().await["truth"]);
    let lurch = (after.0 - before.0).hypot(after.1 - before.1);
    assert!(lurch < 0.005, "the release moved the robot {lurch} m");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancelling_a_goal_stops_the_robot() {
    let server = Server::start();
    let start = pose(&server.ready().await["truth"]);
    under_way_to_the_far_corner(&server, start).await;
    let r = server.delete("/api/goal").await;
    r.assert_ok();
    assert_eq!(r.json()["ok"], true);
    let s = server
        .wait_for("the goal cancelled", secs(0.5), |s| {
            s["navigation"]["state"] == "cancelled"
        })
        .await;
    assert_eq!(s["navigation"]["by"], "user", "{s}");
    let (_, b) = stands_still(&server, 500).await;
    assert_eq!(b["contacts"], 0, "{b}");
    // Cancelling with nothing to cancel is fine too.
    let r = server.delete("/api/goal").await;
    r.assert_ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn changed_gains_are_applied_echoed_by_the_firmware_streamed_and_saved() {
    let config = std::env::temp_dir().join(format!("botlab-api-gains-{}.toml", std::process::id()));
    let _ = std::fs::remove_file(&config);
    let config_arg = config.to_str().expect("a UTF-8 temp path").to_string();
    let server = Server::with_args(&[
        "--bind",
        "127.0.0.1:0",
        "--speed",
        "10",
        "--config",
        &config_arg,
    ]);
    server.ready().await;
    let mut ws = server.ws();
    ws.send_text(r#"{"subscribe":["pid"]}"#);
    let before = server.get("/api/pid").await.json();
    let old_kp = num(&before["firmware"]["wheel"]["kp"], "wheel kp");
    let new_kp = if (old_kp - 0.5).abs() < 1e-6 {
        0.75
    } else {
        0.5
    };
    let mut gains = before.clone();
    gains["firmware"]["wheel"]["kp"] = json!(new_kp);
    let r = server.put("/api/pid", &gains.to_string()).await;
    r.assert_ok();
    assert_eq!(num(&r.json()["firmware"]["wheel"]["kp"], "kp"), new_kp);
    // The firmware's echo keeps it.
    let deadline = Instant::now() + secs(2.0);
    loop {
        let now = server.get("/api/pid").await.json();
        let kp = num(&now["firmware"]["wheel"]["kp"], "kp");
        if kp == new_kp {
            let mut want = gains.clone();
            want["firmware"]["wheel"]["kp"] = json!(new_kp);
            assert_eq!(now, want, "only the wheel kp changed");
            break;
        }
        assert!(Instant::now() < deadline, "GET /api/pid shows kp {kp}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    // The `pid` stream shows it.
    let deadline = Instant::now() + secs(3.0);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let msg = ws
            .next(left)
            .expect("a pid message with the new kp within 3 s");
        if msg.text_type() == Some("pid") {
            let WsMsg::Text(v) = msg else { continue };
            if v["pid"]["firmware"]["wheel"]["kp"].as_f64() == Some(new_kp) {
                break;
            }
        }
    }
    // And the configuration file has it.
    let text = std::fs::read_to_string(&config).expect("the configuration file was written");
    let saved: toml::Value = toml::from_str(&text).expect("the configuration file is TOML");
    let kp = saved["firmware"]["controller"]["wheel"]["kp"]
        .as_float()
        .expect("firmware.controller.wheel.kp in the file");
    assert_eq!(kp, new_kp, "saved kp");
    drop(server);
    let _ = std::fs::remove_file(&config);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_slam_mode_switches_an_invalid_one_is_refused_and_reset_works() {
    let server = Server::start();
    server.ready().await;
    let r = server.put("/api/slam/mode", r#"{"mode":"bogus"}"#).await;
    assert_eq!(r.status, 400, "{}", r.text());
    r.error_code();
    let r = server.put("/api/slam/mode", r#"{"mode":1}"#).await;
    assert_eq!(r.status, 400, "{}", r.text());
    r.error_code();
    assert_eq!(server.status().await["slam"]["mode"], "full");
    let r = server
        .put("/api/slam/mode", r#"{"mode":"localization-only"}"#)
        .await;
    r.assert_ok();
    assert_eq!(r.json()["mode"], "localization-only");
    server
        .wait_for("localization-only in the status", secs(3.0), |s| {
            s["slam"]["mode"] == "localization-only"
        })
        .await;
    // It stays so as scans come in.
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(server.status().await["slam"]["mode"], "localization-only");
    let r = server.post_empty("/api/slam/reset").await;
    r.assert_ok();
    assert_eq!(r.json()["ok"], true);
    let r = server.put("/api/slam/mode", r#"{"mode":"full"}"#).await;
    r.assert_ok();
    server
        .wait_for("full in the status", secs(3.0), |s| {
            s["slam"]["mode"] == "full"
        })
        .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_map_downloads_as_course_map_png_pgm_and_yaml() {
    let server = Server::start();
    server.ready().await;
    let r = server.get("/api/map.map").await;
    r.assert_ok();
    let map = TextMap::parse(&r.text());
    // 10 m square, 5 cm cells, centred on the start.
    assert_eq!((map.width, map.height), (200, 200));
    assert!((map.resolution_m - 0.05).abs() < 1e-9);
    assert!(
        (map.origin.0 - (START.0 - 5.0)).abs() < 1e-3,
        "{:?}",
        map.origin
    );
    assert!(
        (map.origin.1 - (START.1 - 5.0)).abs() < 1e-3,
        "{:?}",
        map.origin
    );
    assert!(
        map.cells.iter().any(|&c| c < 0) && map.cells.iter().any(|&c| c > 0),
        "SLAM has mapped free and occupied cells"
    );
    let png = server.get("/api/map.png").await;
    assert_eq!(png.status, 200);
    assert_eq!(png.header("content-type"), Some("image/png"));
    assert!(png
        .body
        .starts_with(&[0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n']));
    let pgm = server.get("/api/map.pgm").await;
    assert_eq!(pgm.status, 200);
    assert!(pgm.body.starts_with(b"P5"), "a binary PGM");
    // Header fields (comments skipped), then one byte per cell.
    let (mut fields, mut at) = (Vec::new(), 0);
    while fields.len() < 4 {
        let end = at
            + pgm.body[at..]
                .iter()
                .position(|&b| b == b'\n')
                .expect("a header line");
        let line = std::str::from_utf8(&pgm.body[at..end]).expect("a text header");
        if !line.starts_with('#') {
            fields.extend(line.split_whitespace().map(str::to_string));
        }
        at = end + 1;
    }
    assert_eq!(fields, ["P5", "200", "200", "255"], "PGM header");
    assert_eq!(pgm.body.len() - at, 200 * 200, "one byte per cell");
    let yaml = server.get("/api/map.yaml").await;
    assert_eq!(yaml.status, 200);
    let yaml = yaml.text();
    assert!(yaml.contains("resolution:"), "{yaml}");
    assert!(yaml.contains("image: map.pgm"), "{yaml}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_global_localizations_does_not_stop_slam_from_processing_scans() {
    let server = Server::start();
    server.ready().await;
    // On a large map, where spreading the particles takes milliseconds.
    let side = 1200;
    let mut map = format!("-30 -30 {side} {side} 0.05\n").into_bytes();
    let row = vec!["-100"; side].join(" ") + "\n";
    for _ in 0..side {
        map.extend_from_slice(row.as_bytes());
    }
    server
        .request("PUT", "/api/map", &[], &map)
        .await
        .assert_ok();
    // 3000 of these, 16 at a time, once kept SLAM from any scan for seconds.
    let addr = server.addr;
    let senders: Vec<_> = (0..16)
        .map(|_| {
            tokio::spawn(async move {
                for _ in 0..3000 / 16 {
                    let json = [("Content-Type", "application/json")];
                    let body = br#"{"global":true}"#;
                    let r = http(addr, "POST", "/api/localization", &json, body).await;
                    match r.status {
                        200 => {}
                        503 => assert_eq!(r.error_code(), "slam_busy"),
                        other => panic!("{other}: {}", r.text()),
                    }
                }
            })
        })
        .collect();
    // SLAM keeps processing scans all the while (8 per second of robot time at --speed 10).
    let (mut last, mut since, mut longest) = (0, Instant::now(), Duration::ZERO);
    while !senders.iter().all(|s| s.is_finished()) {
        let scans = server.status().await["slam"]["scans"].as_u64().unwrap_or(0);
        if scans > last {
            (last, since) = (scans, Instant::now());
        }
        longest = longest.max(since.elapsed());
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    for sender in senders {
        sender.await.expect("the sender ran");
    }
    eprintln!("longest time without a scan during the flood: {longest:?}");
    // Wall time, with room for a machine busy with other builds: the bug was seconds.
    assert!(longest < secs(2.0), "no scan for {longest:?}");
    let scans = server.status().await["slam"]["scans"].as_u64().unwrap_or(0);
    server
        .wait_for("SLAM's next scans", secs(3.0), |s| {
            s["slam"]["scans"].as_u64().unwrap_or(0) >= scans + 3
        })
        .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_config_value_out_of_range_stops_serve_naming_the_field() {
    let dir = std::env::temp_dir().join(format!("botlab-api-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("robot.toml");
    // Once a panic in the robot thread while the API kept answering.
    std::fs::write(&path, "[runtime]\nteleop_timeout_s = -1\n").expect("write");
    let path_arg = path.to_string_lossy();
    let out = serve_refused(&["--bind", "127.0.0.1:0", "--config", &path_arg]);
    let stderr = &out.stderr;
    assert!(!out.status.success(), "serve started: {stderr}");
    assert!(
        stderr.contains("robot.toml") && stderr.contains("runtime.teleop_timeout_s = -1"),
        "{stderr}"
    );
    assert!(!out.stdout.contains("listening"), "it listened");
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn localization_takes_a_pose_or_global_and_refuses_half_a_pose() {
    let server = Server::start();
    server.ready().await;
    let r = server
        .post("/api/localization", r#"{"x":0.305,"y":0.305,"theta":0}"#)
        .await;
    r.assert_ok();
    assert_eq!(r.json()["ok"], true);
    let s = server
        .wait_for("the pose near where it was set", secs(3.0), |s| {
            distance(pose(&s["pose"]), START) < 0.1
        })
        .await;
    assert!(pose(&s["pose"]).0.is_finite());
    let r = server.post("/api/localization", r#"{"global":true}"#).await;
    r.assert_ok();
    assert_eq!(r.json()["ok"], true);
    for body in [
        r#"{"x":1}"#,
        r#"{"global":true,"x":1,"y":1}"#,
        r#"{"x":1,"y":"a"}"#,
        r#"{"x":1,"y":1,"w":0}"#,
    ] {
        let r = server.post("/api/localization", body).await;
        assert_eq!(r.status, 400, "{body}: {}", r.text());
        r.error_code();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn exploration_starts_streams_frontiers_refuses_a_second_start_and_stops() {
    let server = Server::start();
    server.ready().await;
    let mut ws = server.ws();
    ws.send_text(r#"{"subscribe":["frontiers"]}"#);
    let r = server.post_empty("/api/exploration/start").await;
    r.assert_ok();
    let r = server.post_empty("/api/exploration/start").await;
    assert_eq!(r.status, 409, "{}", r.text());
    assert_eq!(r.error_code(), "already_exploring");
    let s = server
        .wait_for("exploring, driving to a frontier", secs(10.0), |s| {
            s["exploration"]["state"] == "EXPLORING_MAP" && s["navigation"]["state"] == "following"
        })
        .await;
    let e = &s["exploration"];
    assert_eq!(
        (e["active"].clone(), e["state_code"].clone()),
        (json!(true), json!(1)),
        "{s}"
    );
    assert_eq!(e["transitions"][0]["to"], "EXPLORING_MAP", "{s}");
    assert!(e["frontier_ms"]["mean"].as_f64().is_some(), "{s}");
    // The frontiers for the overlay.
    let deadline = Instant::now() + secs(5.0);
    let mut frontiers = None;
    while frontiers.is_none() && Instant::now() < deadline {
        if let Some(WsMsg::Text(v)) = ws.next(secs(0.5)) {
            if v["type"] == "frontiers" && v["frontiers"].as_array().is_some_and(|f| !f.is_empty())
            {
                frontiers = Some(v);
            }
        }
    }
    let frontiers = frontiers.expect("a frontiers message");
    assert!(
        frontiers["frontiers"][0]["size_m"]
            .as_f64()
            .is_some_and(|m| m > 0.0),
        "{frontiers}"
    );
    // Stopping ends it and the robot.
    let r = server.post_empty("/api/exploration/stop").await;
    r.assert_ok();
    let s = server.status().await;
    assert_eq!(s["exploration"]["active"], false, "{s}");
    assert_eq!(s["navigation"]["state"], "cancelled", "{s}");
}

// ---------------------------------------------------------------------------------------------
// The WebSocket

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn map_deltas_keep_the_clients_copy_equal_to_a_fresh_keyframe() {
    let server = Server::start();
    server.ready().await;
    let mut a = server.ws();
    let first = next_map_frame(&mut a, secs(5.0));
    assert_eq!(first[0], 1, "the first map frame is a keyframe");
    let mut copy = MapCopy::from_keyframe(&first);
    assert_eq!((copy.width, copy.height), (200, 200));
    assert!((copy.resolution_m - 0.05).abs() < 1e-6);
    assert!((f64::from(copy.origin[0]) - (START.0 - 5.0)).abs() < 1e-3);
    let initial = copy.clone();
    // Drive across the maze and back so that most of the map changes.
    let (mut deltas, mut tiles) = (0, 0);
    for goal in [FAR_CORNER, START] {
        let r = server.goal(goal.0, goal.1).await;
        r.assert_ok();
        let (mut left, deadline) = (false, Instant::now() + secs(60.0));
        loop {
            assert!(
                Instant::now() < deadline,
                "the goal {goal:?} was not reached"
            );
            let Some(msg) = a.next(secs(1.0)) else {
                continue;
            };
            match msg {
                WsMsg::Binary(b) if b[0] == 2 => {
                    tiles += copy.apply_delta(&b);
                    deltas += 1;
                }
                WsMsg::Binary(b) if b[0] == 1 => panic!("a keyframe without a map reset"),
                WsMsg::Text(v) if v["type"] == "status" => {
                    // The previous goal's `reached` may still show for one status.
                    match v["status"]["navigation"]["state"].as_str() {
                        Some("following") => left = true,
                        Some("reached") if left => break,
                        _ => {}
                    }
                }
                _ => {}
            }
        }
    }
    assert!(deltas >= 5, "deltas arrived: {deltas}");
    assert!(tiles >= deltas, "every delta has tiles");
    assert!(
        copy.differing_cells(&initial) > 1000,
        "the map changed: {} cells",
        copy.differing_cells(&initial)
    );
    // Localizing only, the map stops changing (a mode change keeps the grid: no keyframe).
    // The two connections sample it at different moments, so compare fresh keyframes with the
    // states the deltas produced until one matches; a state of the same version must match
    // exactly.
    let r = server
        .put("/api/slam/mode", r#"{"mode":"localization-only"}"#)
        .await;
    r.assert_ok();
    let mut history: Vec<MapCopy> = vec![copy.clone()];
    let mut closest = Vec::new();
    let matched = (0..20).any(|_| {
        let mut b = server.ws();
        let key = MapCopy::from_keyframe(&next_map_frame(&mut b, secs(5.0)));
        drop(b);
        assert_eq!(
            (
                key.epoch,
                key.width,
                key.height,
                key.resolution_m,
                key.origin
            ),
            (
                copy.epoch,
                copy.width,
                copy.height,
                copy.resolution_m,
                copy.origin
            ),
            "the same map"
        );
        let until = Instant::now() + secs(0.4);
        while let Some(msg) = a.next(until.saturating_duration_since(Instant::now())) {
            if let WsMsg::Binary(f) = msg {
                assert_ne!(f[0], 1, "a keyframe without a map reset");
                if f[0] == 2 {
                    copy.apply_delta(&f);
                    history.push(copy.clone());
                }
            }
        }
        let mut best = usize::MAX;
        for h in &history {
            let diff = h.differing_cells(&key);
            if h.version == key.version {
                assert_eq!(diff, 0, "version {}: {diff} cells differ", h.version);
            }
            best = best.min(diff);
        }
        closest.push(best);
        history = vec![copy.clone()];
        best == 0
    });
    assert!(
        matched,
        "the client's copy never matched a fresh keyframe; cells differing at best: {closest:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slam_reset_or_a_new_map_subscription_starts_with_a_keyframe() {
    let server = Server::start();
    server.ready().await;
    let mut ws = server.ws();
    let first = MapCopy::from_keyframe(&next_map_frame(&mut ws, secs(5.0)));
    let r = server.post_empty("/api/slam/reset").await;
    r.assert_ok();
    // Deltas of the old epoch may still be under way; then a keyframe of a new one.
    let deadline = Instant::now() + secs(3.0);
    let reset = loop {
        let frame = next_map_frame(&mut ws, deadline.saturating_duration_since(Instant::now()));
        if frame[0] == 1 {
            break MapCopy::from_keyframe(&frame);
        }
        assert_eq!(
            u32::from_le_bytes(frame[4..8].try_into().expect("4 bytes")),
            first.epoch,
            "a delta of a new epoch without a keyframe"
        );
    };
    assert!(reset.epoch > first.epoch, "a new epoch after the reset");
    let known = |m: &MapCopy| m.cells.iter().filter(|&&c| c != 0).count();
    assert!(
        known(&reset) < known(&first),
        "the reset map knows less: {} vs {} cells",
        known(&reset),
        known(&first)
    );
    // Subscribing to the map again starts over with a keyframe.
    ws.send_text(r#"{"subscribe":["map"]}"#);
    let deadline = Instant::now() + secs(3.0);
    loop {
        let frame = next_map_frame(&mut ws, deadline.saturating_duration_since(Instant::now()));
        if frame[0] == 1 {
            break;
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn poses_stream_at_10_hz_or_more_in_real_time() {
    let server = Server::with_args(&["--bind", "127.0.0.1:0", "--speed", "1"]);
    let mut ws = server.ws();
    let deadline = Instant::now() + secs(10.0);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let msg = ws.next(left).expect("a first pose within 10 s");
        if msg.text_type() == Some("pose") {
            break;
        }
    }
    let (mut poses, mut last_time) = (0, None::<i64>);
    let counting = Instant::now();
    while counting.elapsed() < secs(2.0) {
        let Some(msg) = ws.next(secs(2.0).saturating_sub(counting.elapsed())) else {
            break;
        };
        if let WsMsg::Text(v) = &msg {
            if v["type"] == "pose" {
                let (x, y, theta) = pose(&v["pose"]["pose"]);
                assert!(x.is_finite() && y.is_finite() && theta.is_finite(), "{v}");
                let t = v["pose"]["time_us"].as_i64().expect("time_us");
                assert!(last_time.is_none_or(|l| t > l), "pose times increase");
                last_time = Some(t);
                poses += 1;
            }
        }
    }
    assert!(poses >= 20, "{poses} poses in 2 s (want ≥ 10 Hz)");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_subscription_limits_the_stream_to_poses() {
    let server = Server::start();
    server.ready().await;
    let mut ws = server.ws();
    ws.send_text(r#"{"subscribe":["pose"]}"#);
    // What was already under way may still arrive.
    let settle = Instant::now() + secs(0.3);
    while ws
        .next(settle.saturating_duration_since(Instant::now()))
        .is_some()
    {}
    let (mut poses, mut others) = (0, Vec::new());
    let counting = Instant::now();
    while counting.elapsed() < secs(1.0) {
        let Some(msg) = ws.next(secs(1.0).saturating_sub(counting.elapsed())) else {
            break;
        };
        match msg.text_type() {
            Some("pose") => poses += 1,
            _ => others.push(match msg {
                WsMsg::Text(v) => v.to_string(),
                WsMsg::Binary(b) => format!("binary type {}", b[0]),
            }),
        }
    }
    assert!(poses >= 10, "poses still arrive: {poses}");
    assert!(others.is_empty(), "only poses: also {others:?}");
    // A malformed subscription is answered with an error and changes nothing.
    ws.send_text(r#"{"subscribe":"pose"}"#);
    let deadline = Instant::now() + secs(2.0);
    loop {
        let msg = ws
            .next(deadline.saturating_duration_since(Instant::now()))
            .expect("an error message");
        match msg.text_type() {
            Some("pose") => {}
            Some("error") => {
                let WsMsg::Text(v) = msg else { unreachable!() };
                assert!(v["error"]["code"].is_string(), "{v}");
                break;
            }
            _ => panic!("only poses and the error: {msg:?}"),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn particles_and_scans_stream_as_binary_frames() {
    let server = Server::start();
    server.ready().await;
    let mut ws = server.ws();
    let (mut particles, mut scans) = (0, 0);
    let deadline = Instant::now() + secs(5.0);
    while (particles == 0 || scans == 0) && Instant::now() < deadline {
        let Some(msg) = ws.next(deadline.saturating_duration_since(Instant::now())) else {
            continue;
        };
        let Some(kind) = msg.binary_type() else {
            continue;
        };
        let WsMsg::Binary(b) = msg else { continue };
        assert_eq!(b[..4], [kind, 0, 0, 0], "type byte then three zero bytes");
        let count = |b: &[u8]| u32::from_le_bytes(b[4..8].try_into().expect("4 bytes")) as usize;
        match b[..4] {
            [3, 0, 0, 0] => {
                let n = count(&b);
                assert_eq!(b.len(), 8 + 16 * n, "particle frame length");
                assert!(n > 0, "particles");
                particles += 1;
            }
            [4, 0, 0, 0] => {
                let n = count(&b);
                assert_eq!(b.len(), 8 + 12 + 8 * n, "scan frame length");
                assert!(n > 0, "beams");
                scans += 1;
            }
            _ => {}
        }
    }
    assert!(particles > 0, "a particle frame (type 3) arrived");
    assert!(scans > 0, "a scan frame (type 4) arrived");
}

// ---------------------------------------------------------------------------------------------
// The token and shutdown

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_token_guards_the_api_and_the_websocket_but_not_the_page() {
    let server = Server::with_args(&[
        "--bind",
        "127.0.0.1:0",
        "--speed",
        "10",
        "--token",
        "s3cret-0123456789",
    ]);
    assert_eq!(
        server.token.as_deref(),
        Some("s3cret-0123456789"),
        "the token is printed"
    );
    let addr = server.addr;
    let r = http(addr, "GET", "/api/status", &[], b"").await;
    assert_eq!(r.status, 401, "{}", r.text());
    assert_eq!(r.error_code(), "unauthorized");
    let r = http(
        addr,
        "GET",
        "/api/status",
        &[("Authorization", "Bearer wrong")],
        b"",
    )
    .await;
    assert_eq!(r.status, 401, "{}", r.text());
    r.error_code();
    let r = http(addr, "GET", "/api/status?token=wrong", &[], b"").await;
    assert_eq!(r.status, 401, "{}", r.text());
    let r = http(
        addr,
        "GET",
        "/api/status",
        &[("Authorization", "Bearer s3cret-0123456789")],
        b"",
    )
    .await;
    r.assert_ok();
    assert!(r.json()["pose"].is_object());
    let r = http(addr, "GET", "/api/status?token=s3cret-0123456789", &[], b"").await;
    r.assert_ok();
    // Changing requests too.
    let r = http(addr, "POST", "/api/estop", &[], b"").await;
    assert_eq!(r.status, 401, "{}", r.text());
    match WsClient::connect(addr, "/ws") {
        Err(WsRefused::Status(401)) => {}
        Err(e) => panic!("/ws without the token: {e:?}"),
        Ok(_) => panic!("/ws without the token was accepted"),
    }
    let mut ws =
        WsClient::connect(addr, "/ws?token=s3cret-0123456789").expect("/ws with the token");
    assert!(ws.next(secs(5.0)).is_some(), "messages with the token");
    let page = http(addr, "GET", "/", &[], b"").await;
    assert_eq!(page.status, 200, "the page loads without the token");
    assert!(page
        .header("content-type")
        .is_some_and(|c| c.starts_with("text/html")));
    assert!(page.text().to_ascii_lowercase().contains("<html"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn binding_beyond_loopback_generates_a_token_and_requires_it() {
    let server = Server::with_args(&["--bind", "0.0.0.0:0", "--speed", "10"]);
    let token = server
        .token
        .clone()
        .expect("a generated token on the second line");
    assert!(token.len() >= 16, "a long enough token: {token:?}");
    let addr = server.addr;
    let r = http(addr, "GET", "/api/status", &[], b"").await;
    assert_eq!(r.status, 401, "{}", r.text());
    assert_eq!(r.error_code(), "unauthorized");
    let bearer = format!("Bearer {token}");
    let r = http(
        addr,
        "GET",
        "/api/status",
        &[("Authorization", bearer.as_str())],
        b"",
    )
    .await;
    r.assert_ok();
    let r = http(addr, "GET", &format!("/api/status?token={token}"), &[], b"").await;
    r.assert_ok();
    assert!(matches!(
        WsClient::connect(addr, "/ws"),
        Err(WsRefused::Status(401))
    ));
    // A second server has a different token.
    let other = Server::with_args(&["--bind", "0.0.0.0:0", "--speed", "10"]);
    assert_ne!(other.token.as_deref(), Some(token.as_str()));
}

fn sigterm(server: &Server) {
    let status = std::process::Command::new("kill")
        .arg("-TERM")
        .arg(server.pid().to_string())
        .status()
        .expect("kill runs");
    assert!(status.success(), "kill -TERM succeeded");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_stops_the_server_within_5_s_with_status_0() {
    let mut server = Server::start();
    server.ready().await;
    sigterm(&server);
    let sent = Instant::now();
    let status = server
        .wait_timeout(secs(5.0))
        .expect("the server exited within 5 s of SIGTERM");
    assert!(status.success(), "exit status {status:?}");
    assert!(sent.elapsed() < secs(5.0));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_stops_a_moving_robot_and_the_server_with_a_websocket_open() {
    let mut server = Server::start();
    server.ready().await;
    let mut ws = server.ws();
    assert!(ws.next(secs(5.0)).is_some());
    let r = server.goal(FAR_CORNER.0, FAR_CORNER.1).await;
    r.assert_ok();
    sigterm(&server);
    let status = server
        .wait_timeout(secs(5.0))
        .expect("the server exited within 5 s of SIGTERM with a WebSocket open");
    assert!(status.success(), "exit status {status:?}");
    drop(ws);
}
