//! System test of the configuration file behind `botlab serve --config`: gains saved by
//! concurrent `PUT /api/pid` requests, each answered, the file left whole, with the gains in
//! force and its user's comments; a symlinked file written through to its target; a broken file
//! refused at start, naming the file and the line; and no broken file after a `kill -9` in the
//! middle of saves.

#[path = "support/mod.rs"]
#[allow(dead_code)]
mod support;

use serde_json::{json, Value};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;
use support::{http, serve_refused, Server};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// A file as a user writes it: a comment, a table, a trailing comment.
const USER_FILE: &str = "# Tuned on the lab's carpet.\n\
                         [firmware.controller.wheel]\n\
                         kp = 0.3 # from the step response\n\
                         ki = 0.1\n\
                         kd = 0.0\n";

/// A directory of its own for each test, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new(test: &str) -> TempDir {
        let dir =
            std::env::temp_dir().join(format!("botlab-config-saves-{}-{test}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        TempDir(dir)
    }

    fn file(&self, name: &str, contents: &str) -> PathBuf {
        let path = self.0.join(name);
        std::fs::write(&path, contents).expect("write the user's file");
        path
    }

    /// The names in the directory other than `keep`.
    fn others(&self, keep: &[&str]) -> Vec<String> {
        std::fs::read_dir(&self.0)
            .expect("list the dir")
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|name| !keep.contains(&name.as_str()))
            .collect()
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn arg(path: &Path) -> String {
    path.to_str().expect("a UTF-8 temp path").to_string()
}

fn serve(config: &Path) -> Server {
    Server::with_args(&[
        "--bind",
        "127.0.0.1:0",
        "--speed",
        "10",
        "--config",
        &arg(config),
    ])
}

fn wheel_kp(v: &Value) -> f64 {
    v["firmware"]["wheel"]["kp"]
        .as_f64()
        .unwrap_or_else(|| panic!("no firmware.wheel.kp in {v}"))
}

/// `firmware.controller.wheel.kp` of a file that must be a whole TOML document.
fn saved_wheel_kp(text: &str) -> f64 {
    let saved: toml::Value =
        toml::from_str(text).unwrap_or_else(|e| panic!("the file is not TOML ({e}):\n{text}"));
    saved["firmware"]["controller"]["wheel"]["kp"]
        .as_float()
        .unwrap_or_else(|| panic!("no firmware.controller.wheel.kp in the file:\n{text}"))
}

async fn put_pid(server: &Server, gains: &Value) {
    server.put("/api/pid", &gains.to_string()).await.assert_ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_gain_saves_all_succeed_and_the_file_keeps_the_gains_in_force() {
    let dir = TempDir::new("concurrent");
    let config = dir.file("robot.toml", USER_FILE);
    let server = serve(&config);
    server.ready().await;
    let before = server.get("/api/pid").await.json();
    assert_eq!(wheel_kp(&before), 0.3, "the file's kp is in force");
    for round in 0..4 {
        let mut puts = tokio::task::JoinSet::new();
        for i in 0..8 {
            let mut gains = before.clone();
            gains["firmware"]["wheel"]["kp"] = json!(0.5 + 0.01 * f64::from(round * 8 + i));
            let addr = server.addr;
            puts.spawn(async move {
                let ct = [("Content-Type", "application/json")];
                http(addr, "PUT", "/api/pid", &ct, gains.to_string().as_bytes()).await
            });
        }
        while let Some(reply) = puts.join_next().await {
            reply.expect("the request task").assert_ok();
        }
        let in_force = wheel_kp(&server.get("/api/pid").await.json());
        let text = std::fs::read_to_string(&config).expect("the configuration file");
        assert_eq!(
            saved_wheel_kp(&text) as f32,
            in_force as f32,
            "round {round}: the file has the gains in force:\n{text}"
        );
    }
    let leftovers = dir.others(&["robot.toml"]);
    assert!(leftovers.is_empty(), "no temporaries left: {leftovers:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_save_keeps_the_users_comments_and_layout_and_writes_only_what_changed() {
    let dir = TempDir::new("comments");
    let config = dir.file("robot.toml", USER_FILE);
    let server = serve(&config);
    server.ready().await;
    let mut gains = server.get("/api/pid").await.json();
    gains["firmware"]["wheel"]["kp"] = json!(0.55);
    put_pid(&server, &gains).await;
    let text = std::fs::read_to_string(&config).expect("the configuration file");
    assert_eq!(
        text,
        "# Tuned on the lab's carpet.\n\
         [firmware.controller.wheel]\n\
         kp = 0.55 # from the step response\n\
         ki = 0.1\n\
         kd = 0.0\n",
        "only the changed value is rewritten, in place"
    );
    // A value the file does not have yet is added, and the file still reads back.
    gains["firmware"]["angular"]["kp"] = json!(0.25);
    put_pid(&server, &gains).await;
    let text = std::fs::read_to_string(&config).expect("the configuration file");
    assert!(
        text.starts_with(
            "# Tuned on the lab's carpet.\n\
             [firmware.controller.wheel]\n\
             kp = 0.55 # from the step response\n"
        ) && text.lines().count() <= 10,
        "the user's file plus the table it lacked:\n{text}"
    );
    drop(server);
    let again = serve(&config);
    let reloaded = again.get("/api/pid").await.json();
    assert_eq!(
        reloaded, gains,
        "the saved file gives the gains that were put"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_symlinked_config_is_written_through_to_its_target() {
    let dir = TempDir::new("symlink");
    let target = dir.file("tuned.toml", USER_FILE);
    let link = dir.0.join("robot.toml");
    std::os::unix::fs::symlink("tuned.toml", &link).expect("a symlink");
    let server = serve(&link);
    server.ready().await;
    let mut gains = server.get("/api/pid").await.json();
    assert_eq!(wheel_kp(&gains), 0.3, "the target's kp is in force");
    gains["firmware"]["wheel"]["kp"] = json!(0.45);
    put_pid(&server, &gains).await;
    let meta = std::fs::symlink_metadata(&link).expect("the link");
    assert!(meta.file_type().is_symlink(), "the link is still a link");
    let text = std::fs::read_to_string(&target).expect("the target");
    assert_eq!(
        saved_wheel_kp(&text) as f32,
        0.45,
        "the target has the save"
    );
    let leftovers = dir.others(&["robot.toml", "tuned.toml"]);
    assert!(leftovers.is_empty(), "no temporaries left: {leftovers:?}");
}

#[test]
fn an_empty_or_unparsable_config_stops_serve_naming_the_file_and_the_line() {
    let dir = TempDir::new("broken");
    let cases = [
        ("empty.toml", "", "line 1"),
        ("blank.toml", "\n \n", "line 1"),
        (
            "garbage.toml",
            "# tuned\n[firmware.controller.wheel]\nkp = = 0.3\n",
            "line 3",
        ),
        (
            "unknown.toml",
            "[firmware.controller.wheel]\nkp = 0.3\nkq = 0.1\n",
            "line 3",
        ),
    ];
    for (name, contents, line) in cases {
        let config = dir.file(name, contents);
        let config_arg = arg(&config);
        let refusal = serve_refused(&["--bind", "127.0.0.1:0", "--config", &config_arg]);
        let (status, stderr) = (refusal.status, refusal.stderr);
        assert!(!status.success(), "{name}: serve exits non-zero: {status}");
        assert!(
            stderr.contains(&arg(&config)) && stderr.contains(line),
            "{name}: the error names the file and {line}:\n{stderr}"
        );
    }
}

#[test]
fn a_planner_the_robot_does_not_fit_or_a_moved_field_stops_serve_naming_the_field() {
    let dir = TempDir::new("refused");
    let cases = [
        // 0.2 m of robot and the planner's 0.08 m margin: more than its 0.19 m least clearance.
        (
            "wide.toml",
            "[robot]\nradius_m = 0.2\n",
            "runtime.navigation.planner.min_clearance_m = 0.19 is outside its range 0.28…2",
        ),
        (
            "old.toml",
            "[runtime.navigation.planner]\nrobot_radius_m = 0.18\n",
            "line 2, column 1: invalid configuration: \
             `runtime.navigation.planner.robot_radius_m` has moved",
        ),
    ];
    for (name, contents, named) in cases {
        let config = arg(&dir.file(name, contents));
        let refusal = serve_refused(&["--bind", "127.0.0.1:0", "--config", &config]);
        assert!(
            !refusal.status.success()
                && refusal.stderr.contains(&config)
                && refusal.stderr.contains(named),
            "{name}: serve exits non-zero ({}) naming the file and saying {named:?}:\n{}",
            refusal.status,
            refusal.stderr
        );
    }
}

/// `PUT /api/pid` whatever happens: the server may be killed in the middle of it.
async fn put_ignoring_errors(addr: SocketAddr, body: String) {
    let Ok(mut stream) = tokio::net::TcpStream::connect(addr).await else {
        return;
    };
    let request = format!(
        "PUT /api/pid HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\
         Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    if stream.write_all(request.as_bytes()).await.is_ok() {
        let mut reply = Vec::new();
        let _ = stream.read_to_end(&mut reply).await;
    }
}

/// Why a file left behind is broken, if it is: empty, not TOML, or without the gains.
fn broken(text: &str) -> Option<String> {
    if text.trim().is_empty() {
        return Some(format!("{} bytes, blank", text.len()));
    }
    let parsed: toml::Value = match toml::from_str(text) {
        Ok(v) => v,
        Err(e) => return Some(format!("not TOML: {e}")),
    };
    match parsed["firmware"]["controller"]["wheel"].get("kp") {
        Some(_) => None,
        None => Some("no firmware.controller.wheel.kp".into()),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_in_the_middle_of_saves_never_leaves_a_broken_file() {
    const RUNS: u32 = 25;
    let dir = TempDir::new("kill");
    let config = dir.0.join("robot.toml");
    let (mut failures, mut saved) = (Vec::new(), 0);
    for run in 0..RUNS {
        std::fs::write(&config, USER_FILE).expect("write the user's file");
        let server = serve(&config);
        let addr = server.addr;
        let gains = server.get("/api/pid").await.json();
        let mut puts = tokio::task::JoinSet::new();
        for client in 0..16 {
            let mut gains = gains.clone();
            puts.spawn(async move {
                for i in 0.. {
                    gains["firmware"]["wheel"]["kp"] = json!(0.4 + 0.001 * f64::from(i % 100));
                    gains["firmware"]["angular"]["kd"] = json!(0.01 * f64::from(client));
                    put_ignoring_errors(addr, gains.to_string()).await;
                }
            });
        }
        // A different moment in the saves on each run.
        tokio::time::sleep(Duration::from_millis(100 + u64::from(run * 37 % 300))).await;
        drop(server); // SIGKILL, then reaped
        puts.shutdown().await;
        let text = std::fs::read_to_string(&config).unwrap_or_default();
        match broken(&text) {
            Some(why) => failures.push(format!("run {run}: {why}")),
            None if saved_wheel_kp(&text) != 0.3 => saved += 1,
            None => {}
        }
    }
    eprintln!(
        "{} of {RUNS} kill -9 runs left a broken file {failures:?}; {saved} had saved gains",
        failures.len()
    );
    assert!(failures.is_empty(), "{failures:#?}");
    assert!(
        saved > 0,
        "the kills came before any save: the test saw no save to break"
    );
}
