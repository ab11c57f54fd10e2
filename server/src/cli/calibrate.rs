//! `botlab calibrate --sim`: the stock firmware's calibration sweep on the simulated robot,
//! fitted per wheel and direction, summarised over runs as the seed report's Table I.

use super::sim_robot::SimRobot;
use super::RobotCli;
use anyhow::{bail, Result};
use mbot_firmware::calibration::{
    fit_wheel, sweep_duties, FitConfig, SweepPoint, WheelCalibration, WheelStats,
};
use mbot_firmware::protocol::{Message, MotorPwm};
use robot_core::sim::{MotorParams, SimConfig};
use serde::Serialize;

/// Time to let the wheel settle at each duty step, s.
const SETTLE_S: f64 = 0.5;
/// Time to average its speed over, s.
const MEASURE_S: f64 = 0.5;
/// The fit must recover the simulator's motors this closely.
const TOLERANCE: f64 = 0.05;

#[derive(Serialize)]
struct WheelReport {
    wheel: &'static str,
    #[serde(flatten)]
    stats: WheelStats,
    truth: [f64; 4],
    max_rel_error: f64,
}

#[derive(Serialize)]
struct Report {
    runs: usize,
    wheels: Vec<WheelReport>,
}

/// One sweep of both wheels: the robot spins in place through 21 duty steps each way.
fn sweep(seed: u64) -> Result<[WheelCalibration; 2]> {
    let mut robot = SimRobot::in_open_space(SimConfig {
        seed,
        ..Default::default()
    });
    let rad_per_tick = f64::from(robot.sim.config().body.rad_per_tick());
    let mut points: [Vec<SweepPoint>; 2] = Default::default();
    for duty in sweep_duties() {
        let utime = robot.sim.time_us();
        robot.command(Message::MotorPwmCmd(MotorPwm {
            utime,
            pwm: [duty, duty, 0.0],
        }));
        robot.run_for(SETTLE_S, |_, _| {});
        let (Some(before), t0) = (robot.latest.encoders, robot.sim.time_us()) else {
            bail!("the simulated firmware sent no encoder telemetry");
        };
        robot.run_for(MEASURE_S, |_, _| {});
        let Some(after) = robot.latest.encoders else {
            bail!("the simulated firmware sent no encoder telemetry");
        };
        let dt_s = (robot.sim.time_us() - t0) as f64 * 1e-6;
        for (wheel, points) in points.iter_mut().enumerate() {
            let speed = (after.ticks[wheel] - before.ticks[wheel]) as f64 * rad_per_tick / dt_s;
            points.push(SweepPoint {
                duty,
                speed_radps: speed as f32,
            });
        }
    }
    let config = FitConfig::default();
    let fit =
        |w: usize| fit_wheel(&points[w], &config).map_err(|e| anyhow::anyhow!("wheel {w}: {e}"));
    Ok([fit(0)?, fit(1)?])
}

fn truth(m: &MotorParams) -> [f64; 4] {
    [m.m_pos, m.b_pos, m.m_neg, m.b_neg]
}

/// `botlab calibrate`'s arguments.
#[derive(clap::Args, Debug)]
pub struct CalibrateCli {
    #[command(flatten)]
    robot: RobotCli,
    /// Repeat the sweep this many times for the mean and variance.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=100))]
    runs: u32,
}

/// Runs the sweeps and prints Table I; `Ok(false)` when a fitted value misses the truth by more
/// than 5 %.
pub fn run(cli: CalibrateCli) -> Result<bool> {
    cli.robot.require_sim()?;
    let (runs, seed, json) = (cli.runs as usize, cli.robot.seed, cli.robot.json);
    let mut fits = Vec::with_capacity(runs);
    for r in 0..runs {
        fits.push(sweep(seed.wrapping_add(r as u64))?);
    }
    let motors = SimConfig::default().motors;
    let wheels: Vec<WheelReport> = ["left", "right"]
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let runs: Vec<WheelCalibration> = fits.iter().map(|f| f[i]).collect();
            let stats = WheelStats::of(&runs);
            let truth = truth(&motors[i]);
            let fitted = [
                stats.m_p.mean,
                stats.b_p.mean,
                stats.m_n.mean,
                stats.b_n.mean,
            ];
            let max_rel_error = fitted
                .iter()
                .zip(truth)
                .map(|(f, t)| (f64::from(*f) - t).abs() / t)
                .fold(0.0, f64::max);
            WheelReport {
                wheel: name,
                stats,
                truth,
                max_rel_error,
            }
        })
        .collect();
    let ok = wheels.iter().all(|w| w.max_rel_error <= TOLERANCE);
    let report = Report { runs, wheels };
    if json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(ok);
    }
    println!(
        "Calibration over {runs} run(s) on the simulated robot: pwm = m·speed + b (speed in rad/s)"
    );
    println!(
        "{:<6} {:>22} {:>22} {:>22} {:>22} {:>9}",
        "wheel", "m_p", "b_p", "m_n", "b_n", "max err"
    );
    for w in &report.wheels {
        let cell = |mv: &mbot_firmware::calibration::MeanVariance| {
            format!("{:.5} (σ² {:.1e})", mv.mean, mv.variance)
        };
        println!(
            "{:<6} {:>22} {:>22} {:>22} {:>22} {:>8.2}%",
            w.wheel,
            cell(&w.stats.m_p),
            cell(&w.stats.b_p),
            cell(&w.stats.m_n),
            cell(&w.stats.b_n),
            100.0 * w.max_rel_error
        );
        println!(
            "{:<6} {:>22.5} {:>22.5} {:>22.5} {:>22.5}",
            "  true", w.truth[0], w.truth[1], w.truth[2], w.truth[3]
        );
    }
    if !ok {
        println!(
            "FAILED: a fitted value is more than {:.0}% from the simulator's motor",
            100.0 * TOLERANCE
        );
    }
    Ok(ok)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sweep_recovers_the_simulated_motors_within_five_percent() {
        let fit = sweep(3).expect("the sweep fits");
        for (wheel, motor) in fit.iter().zip(SimConfig::default().motors) {
            let fitted = [
                wheel.positive.slope,
                wheel.positive.intercept,
                wheel.negative.slope,
                wheel.negative.intercept,
            ];
            for (f, t) in fitted.iter().zip(truth(&motor)) {
                assert!(
                    (f64::from(*f) - t).abs() / t <= TOLERANCE,
                    "{fitted:?} vs {motor:?}"
                );
            }
        }
    }
}
