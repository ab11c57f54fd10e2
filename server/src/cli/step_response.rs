//! `botlab step-response --sim`: a forward-speed step on the simulated robot with feed-forward
//! only, PID only and both, measured on the true wheel speeds.

use super::sim_robot::SimRobot;
use super::RobotCli;
use anyhow::Result;
use mbot_firmware::protocol::ControlMode;
use robot_core::geometry::Pose2;
use robot_core::sim::{SimConfig, World};
use serde::Serialize;

/// Time before the step, s.
const BEFORE_S: f64 = 0.2;
/// Time recorded after the step, s.
const AFTER_S: f64 = 3.0;
/// The settling band, as a fraction of the step.
const BAND: f64 = 0.02;
/// A response counts as settled only if it then stays in the band at least this long, s.
const SETTLED_FOR_S: f64 = 0.5;

#[derive(Serialize)]
struct Response {
    mode: &'static str,
    rise_s: Option<f64>,
    overshoot_pct: f64,
    settling_s: Option<f64>,
    steady_state_error_mps: f64,
}

#[derive(Serialize)]
struct Report {
    speed_mps: f64,
    results: Vec<Response>,
}

fn respond(mode: ControlMode, speed: f64, seed: u64) -> Response {
    let config = SimConfig {
        seed,
        lidar: None,
        ..Default::default()
    };
    let mut firmware = config.calibrated_firmware();
    firmware.controller.mode = mode;
    let mut robot = SimRobot::new(
        config,
        firmware,
        World::Walls(Vec::new()),
        Pose2::new(0.0, 0.0, 0.0),
    );
    robot.drive(0.0, 0.0);
    robot.run_for(BEFORE_S, |_, _| {});
    robot.drive(speed, 0.0);
    let t0 = robot.sim.time_us();
    let body = robot.sim.config().body;
    let mut samples = Vec::new();
    robot.run_for(AFTER_S, |r, _| {
        let w = r.sim.wheel_speeds_radps();
        let (l, rt) = (
            w[0] * f64::from(body.wheel_sign[0]),
            w[1] * f64::from(body.wheel_sign[1]),
        );
        let v = (l + rt) / 2.0 * f64::from(body.wheel_radius_m);
        samples.push(((r.sim.time_us() - t0) as f64 * 1e-6, v));
    });
    metrics(mode, speed, &samples)
}

fn metrics(mode: ControlMode, target: f64, samples: &[(f64, f64)]) -> Response {
    let first = |frac: f64| {
        samples
            .iter()
            .find(|(_, v)| *v >= frac * target)
            .map(|(t, _)| *t)
    };
    let rise_s = first(0.9).zip(first(0.1)).map(|(b, a)| b - a);
    let peak = samples
        .iter()
        .map(|(_, v)| *v)
        .fold(f64::NEG_INFINITY, f64::max);
    let outside = samples
        .iter()
        .rposition(|(_, v)| (v - target).abs() > BAND * target);
    let end = samples.last().map_or(0.0, |(t, _)| *t);
    let settling_s = match outside {
        None => Some(0.0),
        Some(i) => samples
            .get(i + 1)
            .map(|(t, _)| *t)
            .filter(|t| end - t >= SETTLED_FOR_S),
    };
    let tail: Vec<f64> = samples
        .iter()
        .filter(|(t, _)| *t >= AFTER_S - 0.5)
        .map(|(_, v)| *v)
        .collect();
    let mean_tail = tail.iter().sum::<f64>() / tail.len().max(1) as f64;
    Response {
        mode: match mode {
            ControlMode::FeedForward => "feed-forward",
            ControlMode::Pid => "pid",
            ControlMode::FeedForwardPid => "feed-forward+pid",
        },
        rise_s,
        overshoot_pct: (100.0 * (peak - target) / target).max(0.0),
        settling_s,
        steady_state_error_mps: mean_tail - target,
    }
}

/// `botlab step-response`'s arguments.
#[derive(clap::Args, Debug)]
pub struct StepResponseCli {
    #[command(flatten)]
    robot: RobotCli,
    /// The step, m/s.
    #[arg(long, default_value_t = 0.5)]
    speed: f64,
}

/// Runs the three steps and prints their figures.
pub fn run(cli: StepResponseCli) -> Result<bool> {
    cli.robot.require_sim()?;
    let (speed, seed, json) = (cli.speed, cli.robot.seed, cli.robot.json);
    anyhow::ensure!(
        speed.is_finite() && (0.05..=0.8).contains(&speed),
        "--speed must be between 0.05 and 0.8 m/s"
    );
    let results: Vec<Response> = [
        ControlMode::FeedForward,
        ControlMode::Pid,
        ControlMode::FeedForwardPid,
    ]
    .into_iter()
    .map(|m| respond(m, speed, seed))
    .collect();
    let report = Report {
        speed_mps: speed,
        results,
    };
    if json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(true);
    }
    let opt = |v: Option<f64>| v.map_or_else(|| "—".to_string(), |s| format!("{:.3}", s));
    println!(
        "Step to {speed} m/s on the simulated robot (true wheel speeds; settling band ±{:.0}%)",
        100.0 * BAND
    );
    println!(
        "{:<18} {:>8} {:>12} {:>12} {:>16}",
        "mode", "rise s", "overshoot %", "settling s", "steady err m/s"
    );
    for r in &report.results {
        println!(
            "{:<18} {:>8} {:>12.1} {:>12} {:>16.4}",
            r.mode,
            opt(r.rise_s),
            r.overshoot_pct,
            opt(r.settling_s),
            r.steady_state_error_mps
        );
    }
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn feed_forward_plus_pid_tracks_the_step_closer_than_either_alone() {
        let [ff, pid, both] = [
            ControlMode::FeedForward,
            ControlMode::Pid,
            ControlMode::FeedForwardPid,
        ]
        .map(|m| respond(m, 0.5, 1));
        assert!(both.steady_state_error_mps.abs() < ff.steady_state_error_mps.abs());
        assert!(both.steady_state_error_mps.abs() < pid.steady_state_error_mps.abs());
        assert!(both.rise_s.is_some_and(|r| r < 0.3), "{:?}", both.rise_s);
    }

    #[test]
    fn metrics_of_a_clean_first_order_step() {
        let samples: Vec<(f64, f64)> = (0..3000)
            .map(|k| {
                let t = k as f64 * 0.001;
                (t, 1.0 - (-t / 0.1).exp())
            })
            .collect();
        let r = metrics(ControlMode::FeedForward, 1.0, &samples);
        // 10–90 % rise of a first-order lag is τ·ln 9; 2 % settling is τ·ln 50.
        assert!((r.rise_s.unwrap_or(0.0) - 0.1 * 9f64.ln()).abs() < 0.002);
        assert!((r.settling_s.unwrap_or(0.0) - 0.1 * 50f64.ln()).abs() < 0.002);
        assert_eq!(r.overshoot_pct, 0.0);
    }
}
