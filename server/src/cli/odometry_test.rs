//! `botlab odometry-test --sim`: the seed report's Table II experiments — 1 m straight and a
//! 180° turn in place — on a slippery floor, with the true end pose against dead reckoning from
//! the wheels, gyrodometry and the IMU's heading, all computed from the same telemetry.

use super::sim_robot::SimRobot;
use super::RobotCli;
use anyhow::Result;
use mbot_firmware::odometry::{HeadingSource, Kinematics, Odometry, OdometryConfig, OdometryInput};
use mbot_firmware::protocol::Message;
use robot_core::geometry::{wrap_angle, Pose2};
use robot_core::sim::{Floor, SimConfig, StepOutput};
use serde::Serialize;

#[derive(Serialize, Clone, Copy)]
struct PoseOut {
    x: f64,
    y: f64,
    theta: f64,
}

impl From<Pose2> for PoseOut {
    fn from(p: Pose2) -> Self {
        PoseOut {
            x: p.x,
            y: p.y,
            theta: p.theta,
        }
    }
}

#[derive(Serialize)]
struct Estimate {
    source: &'static str,
    pose: PoseOut,
    position_error_m: f64,
    heading_error_rad: f64,
}

#[derive(Serialize)]
struct Experiment {
    name: &'static str,
    expected: PoseOut,
    truth: PoseOut,
    estimates: Vec<Estimate>,
}

/// The turn in place runs at this rate: a 180° turn in about 2 s.
const TURN_RATE_RADPS: f64 = 1.5;

const SOURCES: [(&str, HeadingSource); 3] = [
    ("odometry", HeadingSource::Wheels),
    ("gyrodometry", HeadingSource::Gyrodometry),
    ("imu", HeadingSource::Imu),
];

fn pose_of(o: &Odometry) -> Pose2 {
    Pose2::new(f64::from(o.x_m), f64::from(o.y_m), f64::from(o.theta_rad))
}

/// Drives one experiment: `cmd` until the wheels' own odometry says `done`, then stops.
fn experiment(
    name: &'static str,
    seed: u64,
    floor: Floor,
    cmd: (f64, f64),
    expected: Pose2,
    done: impl Fn(Pose2) -> bool,
) -> Experiment {
    let mut robot = SimRobot::in_open_space(SimConfig {
        seed,
        floor,
        ..Default::default()
    });
    let kin: Kinematics = robot.sim.firmware().config().kinematics;
    let mut estimators = SOURCES.map(|(_, heading)| {
        Odometry::new(OdometryConfig {
            heading,
            ..Default::default()
        })
    });
    let update = |out: &StepOutput, estimators: &mut [Odometry; 3]| {
        let Some(telemetry) = &out.telemetry else {
            return;
        };
        let (mut encoders, mut imu) = (None, None);
        for msg in telemetry {
            match *msg {
                Message::Encoders(e) => encoders = Some(e),
                Message::Imu(m) => imu = Some(m),
                _ => {}
            }
        }
        if let (Some(e), Some(imu)) = (encoders, imu) {
            let input = OdometryInput {
                delta_ticks: [e.delta_ticks[0], e.delta_ticks[1]],
                dt_s: e.delta_time as f32 * 1e-6,
                gyro_z_radps: Some(imu.gyro[2]),
                imu_yaw_rad: Some(imu.angles_rpy[2]),
            };
            estimators.iter_mut().for_each(|o| o.update(&kin, input));
        }
    };
    robot.drive(cmd.0, cmd.1);
    let mut limit_ticks = 220 * 30;
    while !done(pose_of(&estimators[0])) && limit_ticks > 0 {
        let out = robot.tick();
        update(&out, &mut estimators);
        limit_ticks -= 1;
    }
    robot.drive(0.0, 0.0);
    robot.run_for(1.5, |_, out| update(out, &mut estimators));
    let truth = robot.sim.true_pose();
    let estimates = SOURCES
        .iter()
        .zip(&estimators)
        .map(|((source, _), o)| {
            let p = pose_of(o);
            Estimate {
                source,
                pose: p.into(),
                position_error_m: p.position().distance_to(truth.position()),
                heading_error_rad: wrap_angle(p.theta - truth.theta).abs(),
            }
        })
        .collect();
    Experiment {
        name,
        expected: expected.into(),
        truth: truth.into(),
        estimates,
    }
}

/// Floors of the simulated robot.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum FloorKind {
    Carpet,
    Slippery,
}

impl FloorKind {
    fn floor(self) -> Floor {
        match self {
            FloorKind::Slippery => Floor::slippery(),
            FloorKind::Carpet => Floor::carpet(),
        }
    }

    fn name(self) -> &'static str {
        match self {
            FloorKind::Slippery => "slippery",
            FloorKind::Carpet => "carpet",
        }
    }
}

/// `botlab odometry-test`'s arguments.
#[derive(clap::Args, Debug)]
pub struct OdometryTestCli {
    #[command(flatten)]
    robot: RobotCli,
    /// The floor the simulated robot drives on.
    #[arg(long, value_enum, default_value_t = FloorKind::Slippery)]
    floor: FloorKind,
}

/// Runs both experiments; `Ok(false)` unless gyrodometry's heading error beats odometry's in
/// the turn.
pub fn run(cli: OdometryTestCli) -> Result<bool> {
    cli.robot.require_sim()?;
    let (seed, json) = (cli.robot.seed, cli.robot.json);
    let floor = cli.floor.floor();
    let experiments = [
        experiment(
            "straight 1 m",
            seed,
            floor,
            (0.25, 0.0),
            Pose2::new(1.0, 0.0, 0.0),
            |p| p.x >= 1.0,
        ),
        experiment(
            "turn 180°",
            seed,
            floor,
            (0.0, TURN_RATE_RADPS),
            Pose2::new(0.0, 0.0, std::f64::consts::PI),
            |p| p.theta >= std::f64::consts::PI - 0.02 || p.theta < -0.5,
        ),
    ];
    let turn = &experiments[1].estimates;
    let ok = turn[1].heading_error_rad < turn[0].heading_error_rad;
    if json {
        println!("{}", serde_json::to_string(&experiments)?);
        return Ok(ok);
    }
    let floor_name = cli.floor.name();
    println!("Odometry on the simulated robot ({floor_name} floor); each run stops when the wheels' odometry says it is there.");
    for e in &experiments {
        println!(
            "\n{}: expected ({:.3}, {:.3}, {:.1}°), true end pose ({:.3}, {:.3}, {:.1}°)",
            e.name,
            e.expected.x,
            e.expected.y,
            e.expected.theta.to_degrees(),
            e.truth.x,
            e.truth.y,
            e.truth.theta.to_degrees()
        );
        println!(
            "  {:<12} {:>8} {:>8} {:>9} {:>12} {:>13}",
            "source", "x m", "y m", "θ °", "pos err m", "heading err °"
        );
        for s in &e.estimates {
            println!(
                "  {:<12} {:>8.3} {:>8.3} {:>9.2} {:>12.4} {:>13.2}",
                s.source,
                s.pose.x,
                s.pose.y,
                s.pose.theta.to_degrees(),
                s.position_error_m,
                s.heading_error_rad.to_degrees()
            );
        }
    }
    if !ok {
        println!("\nFAILED: gyrodometry's heading error is not lower than odometry's in the turn");
    }
    Ok(ok)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_a_slippery_floor_gyrodometry_turns_truer_than_wheel_odometry() {
        let turn = experiment(
            "turn",
            1,
            Floor::slippery(),
            (0.0, TURN_RATE_RADPS),
            Pose2::new(0.0, 0.0, 0.0),
            |p| p.theta >= std::f64::consts::PI - 0.02 || p.theta < -0.5,
        );
        let [odometry, gyrodometry, imu] = [0, 1, 2].map(|i| turn.estimates[i].heading_error_rad);
        assert!(
            odometry > 0.2,
            "the slippery floor makes the wheels over-count: {odometry}"
        );
        assert!(
            gyrodometry < odometry && imu < gyrodometry,
            "{odometry} {gyrodometry} {imu}"
        );
    }
}
