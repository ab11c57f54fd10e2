//! `botlab square --sim`: the 1 m square of the course's odometry checkpoint, driven by a motion
//! controller on the firmware's dead reckoning; prints the dead-reckoning and true end-pose
//! errors and writes the trajectory (Fig. 4) and velocity profile (Fig. 5) as CSV and PNG.

use super::sim_robot::SimRobot;
use super::RobotCli;
use crate::files::write_atomically;
use crate::plot::{render, Panel};
use anyhow::{ensure, Result};
use robot_core::control::{ControllerKind, FollowStatus, MotionController, MotionControllerConfig};
use robot_core::geometry::{wrap_angle, Pose2};
use robot_core::sim::SimConfig;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The controller runs every this many firmware ticks (220 Hz / 4 = 55 Hz).
const CONTROL_EVERY_TICKS: u32 = 4;
/// Give up after this long, s.
const TIME_LIMIT_S: f64 = 300.0;

#[derive(Serialize)]
struct Report {
    controller: &'static str,
    laps: u32,
    speed_mps: f64,
    reached: bool,
    sim_s: f64,
    /// Where the firmware's odometry thinks the robot ended, against the start.
    dead_reckoning_error_m: f64,
    dead_reckoning_heading_error_rad: f64,
    /// Where the robot really ended, against the start.
    true_error_m: f64,
    true_heading_error_rad: f64,
    /// Largest distance of the true trajectory from the square's edges.
    max_cross_track_m: f64,
}

fn square_path(laps: u32) -> Vec<Pose2> {
    use std::f64::consts::{FRAC_PI_2, PI};
    let corners = [
        (1.0, 0.0, 0.0),
        (1.0, 1.0, FRAC_PI_2),
        (0.0, 1.0, PI),
        (0.0, 0.0, -FRAC_PI_2),
    ];
    let mut path = vec![Pose2::new(0.0, 0.0, 0.0)];
    for _ in 0..laps {
        path.extend(corners.iter().map(|&(x, y, t)| Pose2::new(x, y, t)));
    }
    // End facing the way it started, so the heading error is measured too.
    if let Some(last) = path.last_mut() {
        last.theta = 0.0;
    }
    path
}

fn distance_to_square(x: f64, y: f64) -> f64 {
    let inside = (0.0..=1.0).contains(&x) && (0.0..=1.0).contains(&y);
    let dx = (x - x.clamp(0.0, 1.0)).abs();
    let dy = (y - y.clamp(0.0, 1.0)).abs();
    if inside {
        x.min(1.0 - x).min(y).min(1.0 - y)
    } else {
        dx.hypot(dy)
    }
}

/// Motion controllers on the command line.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum Controller {
    PurePursuit,
    Pid,
}

/// `botlab square`'s arguments.
#[derive(clap::Args, Debug)]
pub struct SquareCli {
    #[command(flatten)]
    robot: RobotCli,
    /// The motion controller.
    #[arg(long, value_enum, default_value_t = Controller::PurePursuit)]
    controller: Controller,
    /// Times round the square.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=100))]
    laps: u32,
    /// Top speed, m/s.
    #[arg(long, default_value_t = 0.5)]
    speed: f64,
    /// Write trajectory and velocity CSV and PNG files into this directory.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Drives the square; `Ok(false)` when the controller did not finish it.
pub fn run(cli: SquareCli) -> Result<bool> {
    cli.robot.require_sim()?;
    let kind = match cli.controller {
        Controller::PurePursuit => ControllerKind::PurePursuit,
        Controller::Pid => ControllerKind::Pid,
    };
    drive_square(
        kind,
        cli.laps,
        cli.speed,
        cli.robot.seed,
        cli.out.as_deref(),
        cli.robot.json,
    )
}

fn drive_square(
    kind: ControllerKind,
    laps: u32,
    speed: f64,
    seed: u64,
    out: Option<&Path>,
    json: bool,
) -> Result<bool> {
    ensure!(
        speed.is_finite() && (0.05..=0.8).contains(&speed),
        "--speed must be between 0.05 and 0.8 m/s"
    );
    let mut config = MotionControllerConfig {
        kind,
        ..Default::default()
    };
    config.pure_pursuit.limits.max_speed_mps = speed;
    config.pid.limits.max_speed_mps = speed;
    let mut controller = MotionController::new(&config);
    controller.set_path(&square_path(laps))?;
    let mut robot = SimRobot::in_open_space(SimConfig {
        seed,
        ..Default::default()
    });
    let mut trajectory =
        String::from("t_s,true_x_m,true_y_m,true_theta_rad,odom_x_m,odom_y_m,odom_theta_rad\n");
    let mut velocity =
        String::from("t_s,cmd_vx_mps,cmd_wz_radps,measured_vx_mps,measured_wz_radps\n");
    let (mut true_xy, mut odom_xy, mut cmd_v, mut meas_v, mut cmd_w, mut meas_w) = (
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
    );
    let mut max_cross_track = 0.0f64;
    let mut ticks = 0u32;
    let mut last_control_us = robot.sim.time_us();
    let mut reached = false;
    while (robot.sim.time_us() as f64) * 1e-6 < TIME_LIMIT_S {
        if ticks % CONTROL_EVERY_TICKS == 0 {
            let now = robot.sim.time_us();
            let dt_s = ((now - last_control_us) as f64 * 1e-6).max(1e-3);
            last_control_us = now;
            let (cmd, status) = controller.update(robot.odometry_pose(), dt_s);
            robot.drive(cmd.vx_mps, cmd.wz_radps);
            if status == FollowStatus::Reached {
                reached = true;
                break;
            }
        }
        robot.tick();
        ticks += 1;
        let t = robot.sim.time_us() as f64 * 1e-6;
        let p = robot.sim.true_pose();
        let o = robot.odometry_pose();
        max_cross_track = max_cross_track.max(distance_to_square(p.x, p.y));
        if ticks % 2 == 0 {
            writeln!(
                trajectory,
                "{t:.4},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5}",
                p.x, p.y, p.theta, o.x, o.y, o.theta
            )?;
            true_xy.push((p.x, p.y));
            odom_xy.push((o.x, o.y));
            if let Some(tel) = robot.latest.telemetry {
                writeln!(
                    velocity,
                    "{t:.4},{:.4},{:.4},{:.4},{:.4}",
                    tel.cmd[0], tel.cmd[1], tel.measured[0], tel.measured[1]
                )?;
                cmd_v.push((t, f64::from(tel.cmd[0])));
                meas_v.push((t, f64::from(tel.measured[0])));
                cmd_w.push((t, f64::from(tel.cmd[1])));
                meas_w.push((t, f64::from(tel.measured[1])));
            }
        }
    }
    // Let the robot come to rest before judging where it ended.
    robot.drive(0.0, 0.0);
    robot.run_for(1.0, |_, _| {});
    let (p, o) = (robot.sim.true_pose(), robot.odometry_pose());
    let report = Report {
        controller: kind.name(),
        laps,
        speed_mps: speed,
        reached,
        sim_s: robot.sim.time_us() as f64 * 1e-6,
        dead_reckoning_error_m: o.x.hypot(o.y),
        dead_reckoning_heading_error_rad: wrap_angle(o.theta).abs(),
        true_error_m: p.x.hypot(p.y),
        true_heading_error_rad: wrap_angle(p.theta).abs(),
        max_cross_track_m: max_cross_track,
    };
    if let Some(dir) = out {
        std::fs::create_dir_all(dir)?;
        write_atomically(&dir.join("trajectory.csv"), trajectory.as_bytes())?;
        write_atomically(&dir.join("velocity.csv"), velocity.as_bytes())?;
        let reference = vec![(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)];
        let fig4 = render(
            &[Panel {
                series: vec![
                    (reference, [180, 180, 180]),
                    (odom_xy, [220, 60, 40]),
                    (true_xy, [30, 90, 200]),
                ],
                equal_axes: true,
            }],
            640,
            640,
        )?;
        write_atomically(&dir.join("trajectory.png"), &fig4)?;
        let fig5 = render(
            &[
                Panel {
                    series: vec![(cmd_v, [160, 160, 160]), (meas_v, [30, 90, 200])],
                    equal_axes: false,
                },
                Panel {
                    series: vec![(cmd_w, [160, 160, 160]), (meas_w, [220, 60, 40])],
                    equal_axes: false,
                },
            ],
            900,
            300,
        )?;
        write_atomically(&dir.join("velocity.png"), &fig5)?;
    }
    if json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(reached);
    }
    println!(
        "{} square, {} lap(s) at ≤ {} m/s: {} in {:.1} s of simulated time",
        report.controller,
        laps,
        speed,
        if reached { "finished" } else { "NOT finished" },
        report.sim_s
    );
    println!(
        "  dead reckoning says it ended {:.4} m / {:.2}° from the start",
        report.dead_reckoning_error_m,
        report.dead_reckoning_heading_error_rad.to_degrees()
    );
    println!(
        "  it really ended {:.4} m / {:.2}° from the start; largest distance from the square {:.4} m",
        report.true_error_m,
        report.true_heading_error_rad.to_degrees(),
        report.max_cross_track_m
    );
    if let Some(dir) = out {
        println!("  wrote trajectory.csv/.png (Fig. 4: grey reference, red odometry, blue true) and velocity.csv/.png (Fig. 5: vx and wz, grey commanded) to {}", dir.display());
    }
    Ok(reached)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_controllers_finish_the_square_on_their_dead_reckoning() {
        for kind in [ControllerKind::PurePursuit, ControllerKind::Pid] {
            assert!(
                drive_square(kind, 1, 0.5, 1, None, true).expect("runs"),
                "{kind:?}"
            );
        }
    }

    #[test]
    fn distance_to_the_square_is_zero_on_its_edges() {
        assert_eq!(distance_to_square(0.5, 0.0), 0.0);
        assert!((distance_to_square(0.5, 0.2) - 0.2).abs() < 1e-12);
        assert!((distance_to_square(1.3, 1.4) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_bad_speed_is_refused() {
        assert!(drive_square(ControllerKind::Pid, 1, f64::NAN, 1, None, true).is_err());
        assert!(drive_square(ControllerKind::Pid, 1, 5.0, 1, None, true).is_err());
    }
}
