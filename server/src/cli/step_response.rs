//! `botlab step-response --sim`: a forward-speed step on the simulated robot with feed-forward
//! only, PID only and both, measured on the true wheel speeds.

use super::sim_robot::SimRobot;
use super::RobotCli;
use anyhow::Result;
use mbot_firmware::protocol::ControlMode;
use robot_core::control::{analyze_step, StepAnalysisConfig, StepMetrics};
use robot_core::geometry::Pose2;
use robot_core::sim::{SimConfig, World};
use serde::Serialize;

/// Time before the step, s.
const BEFORE_S: f64 = 0.2;
/// Time recorded after the step, s.
const AFTER_S: f64 = 3.0;
/// The true wheel speeds are noise-free: a tight band, held for half a second.
const ANALYSIS: StepAnalysisConfig = StepAnalysisConfig {
    band_fraction: 0.02,
    settled_for_s: 0.5,
};

#[derive(Serialize)]
struct Response {
    mode: &'static str,
    rise_s: f64,
    overshoot_pct: f64,
    settling_s: Option<f64>,
    steady_state_error_mps: f64,
}

#[derive(Serialize)]
struct Report {
    speed_mps: f64,
    results: Vec<Response>,
}

/// The step in `mode`, measured on the true wheel speeds.
fn respond(mode: ControlMode, speed: f64, seed: u64) -> Result<StepMetrics> {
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
    let body = robot.sim.config().body;
    let (mut t_s, mut commanded, mut measured) = (Vec::new(), Vec::new(), Vec::new());
    for (command, seconds) in [(0.0, BEFORE_S), (speed, AFTER_S)] {
        robot.drive(command, 0.0);
        robot.run_for(seconds, |r, _| {
            let w = r.sim.wheel_speeds_radps();
            let (l, rt) = (
                w[0] * f64::from(body.wheel_sign[0]),
                w[1] * f64::from(body.wheel_sign[1]),
            );
            t_s.push(r.sim.time_us() as f64 * 1e-6);
            commanded.push(command);
            measured.push((l + rt) / 2.0 * f64::from(body.wheel_radius_m));
        });
    }
    Ok(analyze_step(&t_s, &commanded, &measured, speed, &ANALYSIS)?)
}

fn mode_name(mode: ControlMode) -> &'static str {
    match mode {
        ControlMode::FeedForward => "feed-forward",
        ControlMode::Pid => "pid",
        ControlMode::FeedForwardPid => "feed-forward+pid",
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
    let mut results = Vec::new();
    for mode in [
        ControlMode::FeedForward,
        ControlMode::Pid,
        ControlMode::FeedForwardPid,
    ] {
        let m = respond(mode, speed, seed)?;
        results.push(Response {
            mode: mode_name(mode),
            rise_s: m.rise_time_s,
            overshoot_pct: m.overshoot_pct,
            settling_s: m.settling_time_s,
            steady_state_error_mps: m.steady_state_error_mps,
        });
    }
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
        "Step to {speed} m/s on the simulated robot (true wheel speeds; settling band ±{:.0}% of the final speed)",
        100.0 * ANALYSIS.band_fraction
    );
    println!(
        "{:<18} {:>8} {:>12} {:>12} {:>16}",
        "mode", "rise s", "overshoot %", "settling s", "steady err m/s"
    );
    for r in &report.results {
        println!(
            "{:<18} {:>8.3} {:>12.1} {:>12} {:>16.4}",
            r.mode,
            r.rise_s,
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
        .map(|m| respond(m, 0.5, 1).expect("a step to measure"));
        assert!(both.steady_state_error_mps.abs() < ff.steady_state_error_mps.abs());
        assert!(both.steady_state_error_mps.abs() < pid.steady_state_error_mps.abs());
        assert!(both.rise_time_s < 0.3, "{both:?}");
        assert!(
            both.onset_s >= BEFORE_S,
            "the step starts after the rest: {both:?}"
        );
    }
}
