//! System test of exploration on `botlab serve`: the real binary, the simulated robot, started
//! and watched through the REST API as the dashboard would. Each world and seed must map the
//! world, come home and touch nothing.

#[path = "support/mod.rs"]
#[allow(dead_code)]
mod support;

use serde_json::Value;
use std::time::Duration;
use support::Server;

/// Simulated time an exploration may take, s (the maze takes 35–45 s).
const TIME_LIMIT_S: f64 = 120.0;
/// Slow enough that SLAM keeps up on two busy cores.
const SPEED: f64 = 4.0;

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// Runs one exploration to its end; the outcome line, or why it fell short.
async fn explore(world: &str, seed: u64) -> Result<String, String> {
    let (seed_arg, speed_arg) = (seed.to_string(), SPEED.to_string());
    let server = Server::with_args(&[
        "--bind",
        "127.0.0.1:0",
        "--speed",
        &speed_arg,
        "--world",
        world,
        "--seed",
        &seed_arg,
    ]);
    server.ready().await;
    let r = server.post_empty("/api/exploration/start").await;
    if r.status != 200 {
        return Err(format!("start: {} {}", r.status, r.text()));
    }
    // Twice the wall time the simulated limit takes, for a machine that falls behind.
    let wall_limit = Duration::from_secs_f64(2.0 * TIME_LIMIT_S / SPEED);
    let s = server
        .wait_for("exploration to end", wall_limit, |s| {
            let e = &s["exploration"];
            e["active"] == false || num(&e["elapsed_s"]) > TIME_LIMIT_S
        })
        .await;
    let e = &s["exploration"];
    let (home, truth) = (&e["home"], &s["truth"]);
    let return_error_m =
        (num(&truth["x"]) - num(&home["x"])).hypot(num(&truth["y"]) - num(&home["y"]));
    let (coverage, elapsed_s, contacts) =
        (num(&e["coverage"]), num(&e["elapsed_s"]), &s["contacts"]);
    let line = format!(
        "{world} seed {seed}: {} after {elapsed_s:.1} s, coverage {coverage:.3}, home within {return_error_m:.3} m, {contacts} contacts, {} scans dropped ({})",
        e["state"], s["slam"]["scans_dropped"], e["reason"]
    );
    let ok = e["state"] == "COMPLETED_EXPLORATION"
        && elapsed_s <= TIME_LIMIT_S
        && coverage >= 0.95
        && return_error_m <= 0.05
        && contacts == 0;
    if ok {
        Ok(line)
    } else {
        Err(line)
    }
}

#[tokio::test(flavor = "current_thread")]
async fn exploration_maps_the_maze_and_the_arena_and_comes_home_on_every_seed() {
    let mut failures = Vec::new();
    for (world, seed) in [
        ("maze", 1),
        ("maze", 2),
        ("maze", 3),
        ("convex", 1),
        ("convex", 2),
    ] {
        match explore(world, seed).await {
            Ok(line) => eprintln!("{line}"),
            Err(line) => {
                eprintln!("FAILED {line}");
                failures.push(line);
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
