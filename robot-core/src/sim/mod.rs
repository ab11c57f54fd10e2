//! The simulated MBot: a world, the motors and wheels, encoders, an IMU and a spinning lidar,
//! with the real firmware logic (`mbot-firmware`) in the loop at its own rate.
//!
//! Deterministic: a seed fixes every noise draw, so a run repeats exactly. It runs as fast as
//! the caller steps it; one [`Simulator::step`] is one firmware tick.

pub mod camera_view;
mod coverage;
mod lidar;
mod plant;
mod world;

pub use coverage::ReachableArea;
pub use lidar::{Lidar, LidarConfig};
pub use plant::{Floor, ImuParams, MotorParams};
pub use world::{
    ConeSpec, CrateSpec, Segment, World, WorldError, WorldFile, MAX_CONES, MAX_CRATES,
};

use crate::geometry::{wrap_angle, Pose2};
use crate::robot::RobotGeometry;
use crate::scan::LidarScan;
use mbot_firmware::bounds::{check, OutOfRange};
use mbot_firmware::calibration::WheelCalibration;
use mbot_firmware::odometry::Kinematics;
use mbot_firmware::protocol::{Analog, Imu, Line, Message};
use mbot_firmware::{Firmware, FirmwareConfig, Hardware};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// Everything about the simulated robot that is neither its geometry nor the firmware's own
/// configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Firmware ticks per second (the stock firmware's 220 Hz).
    pub tick_hz: f64,
    /// Physics steps per firmware tick.
    pub substeps: u32,
    /// The robot's true wheels and encoders (the firmware has its own, nominal ones).
    pub body: Kinematics,
    /// Left and right motors.
    pub motors: [MotorParams; 2],
    /// Wheel slip.
    pub floor: Floor,
    /// IMU errors.
    pub imu: ImuParams,
    /// Whether the robot has an IMU (the firmware then uses its gyro).
    pub imu_present: bool,
    /// The lidar; `None` turns it off.
    pub lidar: Option<LidarConfig>,
    /// Seed of every noise draw.
    pub seed: u64,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            tick_hz: 220.0,
            substeps: 5,
            body: Kinematics::default(),
            motors: [MotorParams::default(), MotorParams::right_default()],
            floor: Floor::default(),
            imu: ImuParams::default(),
            imu_present: true,
            lidar: Some(LidarConfig::default()),
            seed: 1,
        }
    }
}

impl SimConfig {
    /// Firmware settings with the calibration a perfect sweep of these motors would give (the
    /// lines without their bend), so a fresh simulated robot drives straight away.
    pub fn calibrated_firmware(&self) -> FirmwareConfig {
        let line = |m: f64, b: f64| Line {
            slope: m as f32,
            intercept: b as f32,
        };
        FirmwareConfig {
            calibration: self.motors.map(|m| WheelCalibration {
                positive: line(m.m_pos, m.b_pos),
                negative: line(m.m_neg, m.b_neg),
            }),
            ..Default::default()
        }
    }
}

/// What one tick produced.
#[derive(Debug, Clone, Default)]
pub struct StepOutput {
    /// The firmware's telemetry (none while it has no timesync).
    pub telemetry: Option<mbot_firmware::main_loop::TickTelemetry>,
    /// The firmware's answer to a gains or calibration message.
    pub echo: Option<Message>,
    /// A lidar rotation completed during the tick.
    pub scan: Option<LidarScan>,
}

/// The simulated robot in its world.
#[derive(Debug, Clone)]
pub struct Simulator {
    robot: RobotGeometry,
    config: SimConfig,
    world: World,
    firmware: Firmware,
    rng: StdRng,
    time_us: i64,
    /// Fractional µs carried between ticks so the tick rate is exact on average.
    tick_carry: f64,
    pose: Pose2,
    wheel_angle_rad: [f64; 2],
    wheel_speed_radps: [f64; 2],
    pwm: [f32; 2],
    body_wz_radps: f64,
    /// The IMU's fused yaw: the true turn integrated with the part of the gyro's bias and noise
    /// its fusion leaves.
    imu_yaw_rad: f64,
    lidar: Option<Lidar>,
    in_contact: bool,
    contacts: u64,
    distance_m: f64,
}

struct SimBoard {
    now_us: u64,
    counts: [i64; 2],
    imu: Option<Imu>,
    pwm: [f32; 2],
}

/// The battery's open-circuit voltage and its sag at full duty on both motors, V.
const BATTERY_V: f32 = 11.1;
const BATTERY_SAG_V: f32 = 0.6;

impl Hardware for SimBoard {
    fn now_us(&mut self) -> u64 {
        self.now_us
    }
    fn encoder_counts(&mut self) -> [i64; 2] {
        self.counts
    }
    fn imu(&mut self) -> Option<Imu> {
        self.imu
    }
    fn set_pwm(&mut self, duty: [f32; 2]) {
        self.pwm = duty;
    }
    fn analog(&mut self) -> Option<Analog> {
        let load = (self.pwm[0].abs() + self.pwm[1].abs()) / 2.0;
        let volts = BATTERY_V - BATTERY_SAG_V * load;
        // Raw ADC counts are not simulated; the battery voltage is.
        Some(Analog {
            utime: 0,
            raw: [0; 4],
            volts: [0.0, 0.0, 0.0, volts],
        })
    }
}

impl Simulator {
    /// A robot of `robot`'s size, its lidar where `robot` mounts it, at rest at `start`, its
    /// firmware waiting for a timesync.
    pub fn new(
        robot: RobotGeometry,
        config: SimConfig,
        firmware: FirmwareConfig,
        world: World,
        start: Pose2,
    ) -> Self {
        Simulator {
            robot,
            config,
            world,
            firmware: Firmware::new(firmware),
            rng: StdRng::seed_from_u64(config.seed),
            time_us: 0,
            tick_carry: 0.0,
            pose: start,
            wheel_angle_rad: [0.0; 2],
            wheel_speed_radps: [0.0; 2],
            pwm: [0.0; 2],
            body_wz_radps: 0.0,
            imu_yaw_rad: start.theta,
            lidar: config.lidar.map(Lidar::new),
            in_contact: false,
            contacts: 0,
            distance_m: 0.0,
        }
    }

    /// Delivers a message from the Pi to the firmware now.
    pub fn send(&mut self, msg: &Message) {
        self.firmware.handle(msg, self.time_us as u64);
    }

    /// Simulated time, µs since the start (the Pi's clock too, in simulation).
    pub fn time_us(&self) -> i64 {
        self.time_us
    }

    /// Where the robot really is.
    pub fn true_pose(&self) -> Pose2 {
        self.pose
    }

    /// How often the robot ran into something.
    pub fn contacts(&self) -> u64 {
        self.contacts
    }

    /// How far the robot really travelled, m.
    pub fn distance_m(&self) -> f64 {
        self.distance_m
    }

    /// The firmware in the loop.
    pub fn firmware(&self) -> &Firmware {
        &self.firmware
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The robot's wheel speeds, rad/s, each in the wheel's own sense.
    pub fn wheel_speeds_radps(&self) -> [f64; 2] {
        self.wheel_speed_radps
    }

    /// The lidar beams of the rotation in progress (an emulated lidar streams them).
    pub fn lidar_in_progress(&self) -> &[crate::scan::Beam] {
        self.lidar.as_ref().map_or(&[], |l| l.in_progress())
    }

    /// Its configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// One firmware tick: the firmware reads the sensors and sets the motors, then the world
    /// moves on by one tick period.
    pub fn step(&mut self) -> StepOutput {
        let rad_per_tick = f64::from(self.config.body.rad_per_tick());
        let counts = self
            .wheel_angle_rad
            .map(|a| (a / rad_per_tick).floor() as i64);
        let imu = self.config.imu_present.then(|| self.imu_sample());
        let mut board = SimBoard {
            now_us: self.time_us.max(0) as u64,
            counts,
            imu,
            pwm: self.pwm,
        };
        let telemetry = self.firmware.tick(&mut board);
        self.pwm = board.pwm;
        let echo = self.firmware.take_echo(board.now_us);

        let period_us = 1e6 / self.config.tick_hz.max(1.0) + self.tick_carry;
        let whole_us = period_us.floor();
        self.tick_carry = period_us - whole_us;
        let substeps = self.config.substeps.max(1);
        let [x, y] = self.robot.lidar.position_m;
        let lidar_on_robot = Pose2::new(x, y, self.robot.lidar.yaw_rad);
        let mut scan = None;
        let mut t_done = 0i64;
        for k in 1..=substeps {
            let t_next = (whole_us * f64::from(k) / f64::from(substeps)).round() as i64;
            self.physics((t_next - t_done) as f64 * 1e-6);
            t_done = t_next;
            let now = self.time_us + t_done;
            if let Some(lidar) = &mut self.lidar {
                let lidar_pose = self.pose.compose(lidar_on_robot);
                if let Some(s) = lidar.advance(now, lidar_pose, &self.world, &mut self.rng) {
                    scan = Some(s);
                }
            }
        }
        self.time_us += whole_us as i64;
        StepOutput {
            telemetry,
            echo,
            scan,
        }
    }

    fn imu_sample(&mut self) -> Imu {
        let p = self.config.imu;
        let gyro_z = self.body_wz_radps
            + p.gyro_bias_radps
            + p.gyro_noise_radps * self.rng.sample::<f64, _>(StandardNormal);
        let yaw = wrap_angle(self.imu_yaw_rad);
        Imu {
            utime: 0,
            gyro: [0.0, 0.0, gyro_z as f32],
            accel: [0.0, 0.0, 9.81],
            angles_rpy: [0.0, 0.0, yaw as f32],
            angles_quat: [(yaw / 2.0).cos() as f32, 0.0, 0.0, (yaw / 2.0).sin() as f32],
            temp: 25.0,
            ..Default::default()
        }
    }

    fn physics(&mut self, dt_s: f64) {
        if dt_s <= 0.0 {
            return;
        }
        let body = self.config.body;
        let mut linear = [0.0; 2];
        for (i, motor) in self.config.motors.iter().enumerate() {
            let load = 1.0 + motor.load_noise * self.rng.sample::<f64, _>(StandardNormal);
            let target = motor.steady_speed(f64::from(self.pwm[i])) * load;
            let alpha = 1.0 - (-dt_s / motor.time_constant_s.max(1e-4)).exp();
            self.wheel_speed_radps[i] += (target - self.wheel_speed_radps[i]) * alpha;
            self.wheel_angle_rad[i] += self.wheel_speed_radps[i] * dt_s;
            linear[i] = self.wheel_speed_radps[i]
                * f64::from(body.wheel_sign[i])
                * f64::from(body.wheel_radius_m);
        }
        let floor = self.config.floor;
        let noise =
            |rng: &mut StdRng| 1.0 + floor.slip_noise * rng.sample::<f64, _>(StandardNormal);
        let forward_loss = (floor.forward_slip * noise(&mut self.rng)).clamp(0.0, 1.0);
        let turn_loss = (floor.turn_slip * noise(&mut self.rng)).clamp(0.0, 1.0);
        let v = (linear[0] + linear[1]) / 2.0 * (1.0 - forward_loss);
        let w = (linear[1] - linear[0]) / (2.0 * f64::from(body.base_radius_m)) * (1.0 - turn_loss);
        let before = self.pose;
        let mid = self.pose.theta + w * dt_s / 2.0;
        let next = Pose2::new(
            self.pose.x + v * dt_s * mid.cos(),
            self.pose.y + v * dt_s * mid.sin(),
            wrap_angle(self.pose.theta + w * dt_s),
        );
        let blocked = self
            .world
            .disc_collides(next.position(), self.robot.radius_m);
        if blocked {
            // Against a wall the robot can still turn on the spot, not push through.
            if !self.in_contact {
                self.contacts += 1;
            }
            self.pose.theta = next.theta;
        } else {
            self.distance_m += self.pose.position().distance_to(next.position());
            self.pose = next;
        }
        self.in_contact = blocked;
        let turned = wrap_angle(self.pose.theta - before.theta);
        self.body_wz_radps = turned / dt_s;
        let imu = self.config.imu;
        let noise = imu.gyro_noise_radps * self.rng.sample::<f64, _>(StandardNormal);
        self.imu_yaw_rad += turned + (imu.yaw_bias_fraction * imu.gyro_bias_radps + noise) * dt_s;
    }
}

impl SimConfig {
    /// 10…2000 ticks per second in 1…100 substeps, and the body, motors, floor, IMU and lidar
    /// in their ranges.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("tick_hz", self.tick_hz, 10.0, 2000.0)?;
        check("substeps", f64::from(self.substeps), 1.0, 100.0)?;
        self.body.validate().map_err(|e| e.within("body"))?;
        for (motor, name) in self.motors.iter().zip(["motors[0]", "motors[1]"]) {
            motor.validate().map_err(|e| e.within(name))?;
        }
        self.floor.validate().map_err(|e| e.within("floor"))?;
        self.imu.validate().map_err(|e| e.within("imu"))?;
        if let Some(lidar) = &self.lidar {
            lidar.validate().map_err(|e| e.within("lidar"))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::LidarMount;
    use mbot_firmware::protocol::Twist2D;

    fn open_box() -> WorldFile {
        WorldFile::parse("start 1 1 0\nwall 0 0 3 0\nwall 3 0 3 2\nwall 3 2 0 2\nwall 0 2 0 0\n")
            .expect("valid")
    }

    fn sim(seed: u64) -> Simulator {
        let w = open_box();
        Simulator::new(
            RobotGeometry::default(),
            SimConfig {
                seed,
                ..Default::default()
            },
            SimConfig::default().calibrated_firmware(),
            w.world,
            w.start,
        )
    }

    /// The default robot with a lidar that neither drops beams nor adds noise.
    fn exact_lidar() -> SimConfig {
        SimConfig {
            lidar: Some(LidarConfig {
                dropout: 0.0,
                range_noise_m: 0.0,
                ..Default::default()
            }),
            ..Default::default()
        }
    }

    fn drive(sim: &mut Simulator, vx: f32, wz: f32, seconds: f64) -> Vec<LidarScan> {
        let mut scans = Vec::new();
        let ticks = (seconds * sim.config().tick_hz) as usize;
        for k in 0..ticks {
            if k % 22 == 0 {
                let now = sim.time_us();
                sim.send(&Message::Timesync { utime: now });
                sim.send(&Message::VelCmd(Twist2D {
                    utime: now,
                    vx,
                    vy: 0.0,
                    wz,
                }));
            }
            if let Some(s) = sim.step().scan {
                scans.push(s);
            }
        }
        scans
    }

    #[test]
    fn the_robot_drives_forward_at_the_commanded_speed() {
        let mut s = sim(1);
        drive(&mut s, 0.3, 0.0, 2.0);
        let p = s.true_pose();
        // ~0.3 m/s for 2 s, less the time to speed up.
        assert!((1.55..1.6).contains(&p.x), "{p:?}");
        assert!((p.y - 1.0).abs() < 0.01 && p.theta.abs() < 0.02, "{p:?}");
        assert_eq!(s.contacts(), 0);
    }

    #[test]
    fn the_same_seed_repeats_the_run_exactly_and_another_seed_does_not() {
        let (mut a, mut b, mut c) = (sim(5), sim(5), sim(6));
        let scans_a = drive(&mut a, 0.2, 0.5, 1.0);
        let scans_b = drive(&mut b, 0.2, 0.5, 1.0);
        drive(&mut c, 0.2, 0.5, 1.0);
        assert_eq!(a.true_pose(), b.true_pose());
        assert_eq!(scans_a, scans_b);
        assert_ne!(a.true_pose(), c.true_pose());
    }

    #[test]
    fn the_lidar_turns_at_8_hz_with_360_stamped_beams() {
        let mut s = sim(2);
        let scans = drive(&mut s, 0.0, 1.0, 1.0);
        assert!((7..=9).contains(&scans.len()), "{}", scans.len());
        let scan = &scans[scans.len() - 1];
        assert_eq!(scan.beams.len(), 360);
        let (t0, t1) = scan.time_span_us();
        assert!((124_000..=126_000).contains(&(t1 - t0 + 347)), "{t0} {t1}");
        assert!(scan.beams.windows(2).all(|w| w[0].time_us < w[1].time_us));
        let returns = scan.beams.iter().filter(|b| scan.is_return(b)).count();
        assert!(returns > 330, "dropouts ~2 %: {returns}");
    }

    #[test]
    fn each_beam_is_measured_from_the_pose_at_its_own_time() {
        let config = exact_lidar();
        let w = open_box();
        let mut s = Simulator::new(
            RobotGeometry::default(),
            config,
            config.calibrated_firmware(),
            w.world,
            w.start,
        );
        let mut poses = vec![crate::scan::StampedPose {
            time_us: 0,
            pose: s.true_pose(),
        }];
        let mut scans = Vec::new();
        for k in 0..440 {
            if k % 22 == 0 {
                let now = s.time_us();
                s.send(&Message::Timesync { utime: now });
                s.send(&Message::VelCmd(Twist2D {
                    utime: now,
                    vx: 0.0,
                    vy: 0.0,
                    wz: 2.0,
                }));
            }
            scans.extend(s.step().scan);
            poses.push(crate::scan::StampedPose {
                time_us: s.time_us(),
                pose: s.true_pose(),
            });
        }
        let scan = scans.last().expect("a scan");
        let range = |pose: Pose2, beam: &crate::scan::Beam| {
            let a = pose.theta + f64::from(beam.angle_rad);
            s.world()
                .ray_distance(pose.position(), a, 12.0)
                .unwrap_or(0.0)
        };
        let start_pose = crate::scan::pose_at(&poses, scan.time_us).expect("pose");
        let (mut own, mut start) = (0.0f64, 0.0f64);
        for b in &scan.beams {
            let at = crate::scan::pose_at(&poses, b.time_us).expect("pose");
            own = own.max((range(at, b) - f64::from(b.range_m)).abs());
            start = start.max((range(start_pose, b) - f64::from(b.range_m)).abs());
        }
        // Turning at 2 rad/s, the head sweeps 0.25 rad more per rotation than it would standing
        // still: measured from the scan's start pose, the far beams miss by decimetres.
        assert!(own < 0.02, "{own}");
        assert!(start > 0.1, "{start}");
    }

    #[test]
    fn driving_into_a_wall_is_a_contact_and_the_robot_does_not_pass_through() {
        let mut s = sim(3);
        drive(&mut s, 0.4, 0.0, 8.0);
        assert!(s.contacts() >= 1);
        assert!(s.true_pose().x < 3.0 - 0.1 + 1e-6);
    }

    #[test]
    fn a_wider_robot_stops_farther_from_the_wall() {
        let w = open_box();
        let wide = RobotGeometry {
            radius_m: 0.25,
            ..RobotGeometry::default()
        };
        let config = SimConfig::default();
        let mut s = Simulator::new(wide, config, config.calibrated_firmware(), w.world, w.start);
        drive(&mut s, 0.4, 0.0, 8.0);
        assert!(s.contacts() >= 1);
        let x = s.true_pose().x;
        assert!((3.0 - 0.25 - 0.02..=3.0 - 0.25).contains(&x), "{x}");
    }

    #[test]
    fn the_lidar_measures_from_where_it_is_mounted() {
        let exact = exact_lidar();
        let first_beam = |lidar: LidarMount| {
            let w = open_box();
            let robot = RobotGeometry {
                lidar,
                ..RobotGeometry::default()
            };
            let mut s = Simulator::new(robot, exact, exact.calibrated_firmware(), w.world, w.start);
            drive(&mut s, 0.0, 0.0, 0.2)[0].beams[0].range_m
        };
        // From (1, 1) facing +x in the 3 × 2 m box: the wall ahead is 2 m from the centre.
        let centre = first_beam(LidarMount::default());
        let forward = first_beam(LidarMount {
            position_m: [0.1, 0.0],
            yaw_rad: 0.0,
        });
        let left = first_beam(LidarMount {
            position_m: [0.0, 0.0],
            yaw_rad: std::f64::consts::FRAC_PI_2,
        });
        assert!((centre - 2.0).abs() < 1e-3, "{centre}");
        assert!((forward - 1.9).abs() < 1e-3, "{forward}");
        assert!((left - 1.0).abs() < 1e-3, "{left}");
    }

    #[test]
    fn without_timesync_the_robot_does_not_move() {
        let mut s = sim(4);
        for _ in 0..200 {
            s.send(&Message::VelCmd(Twist2D {
                utime: 0,
                vx: 0.3,
                vy: 0.0,
                wz: 0.0,
            }));
            assert!(s.step().telemetry.is_none());
        }
        assert_eq!(s.true_pose(), Pose2::new(1.0, 1.0, 0.0));
    }

    const MAZE: &str = include_str!("../../../static/worlds/maze.world");
    const CONVEX: &str = include_str!("../../../static/worlds/convex.world");

    #[test]
    fn every_cell_of_the_built_in_maze_is_reachable_from_the_start_with_the_robot_radius() {
        use crate::geometry::Point2;
        use crate::planning::{Planner, PlannerConfig};
        let maze = WorldFile::parse(MAZE).expect("the maze parses");
        let (lo, hi) = maze.world.bounds();
        assert!((hi.x - lo.x - 3.05).abs() < 1e-9 && (hi.y - lo.y - 2.44).abs() < 1e-9);
        let grid = maze.world.rasterize(0.025).expect("rasterizes");
        let mut planner = Planner::new(&grid, &RobotGeometry::default(), PlannerConfig::default())
            .expect("planner");
        for i in 0..5 {
            for j in 0..4 {
                let goal = Point2::new(0.305 + 0.61 * f64::from(i), 0.305 + 0.61 * f64::from(j));
                let path = planner.plan(maze.start.position(), goal);
                assert!(path.is_ok(), "cell ({i}, {j}): {path:?}");
            }
        }
    }

    #[test]
    fn the_lidar_sees_the_maze_walls_from_the_start() {
        let maze = WorldFile::parse(MAZE).expect("the maze parses");
        let config = SimConfig {
            lidar: Some(LidarConfig {
                dropout: 0.0,
                ..Default::default()
            }),
            ..Default::default()
        };
        let mut s = Simulator::new(
            RobotGeometry::default(),
            config,
            config.calibrated_firmware(),
            maze.world,
            maze.start,
        );
        let scans = drive(&mut s, 0.0, 0.0, 0.5);
        let scan = &scans[0];
        // Straight ahead (beam 0) the first wall is the cell boundary at x = 1.22 (0.915 m away);
        // straight back the outer wall at x = 0 (0.305 m).
        let ahead = scan.beams[0].range_m;
        let behind = scan.beams[180].range_m;
        assert!((ahead - 0.915).abs() < 0.05, "{ahead}");
        assert!((behind - 0.305).abs() < 0.05, "{behind}");
        assert!(
            scan.beams.iter().all(|b| scan.is_return(b)),
            "a closed maze returns every beam"
        );
    }

    #[test]
    fn the_convex_arena_is_convex_and_holds_its_start() {
        let arena = WorldFile::parse(CONVEX).expect("the arena parses");
        let World::Walls(walls) = &arena.world else {
            panic!("walls")
        };
        let p = arena.start.position();
        for w in walls {
            let cross = (w.b.x - w.a.x) * (p.y - w.a.y) - (w.b.y - w.a.y) * (p.x - w.a.x);
            assert!(
                cross > 0.0,
                "the start is left of every counter-clockwise wall"
            );
        }
        for (w, next) in walls.iter().zip(walls.iter().cycle().skip(1)) {
            assert_eq!(w.b, next.a, "the walls close a polygon");
            let turn =
                (w.b.x - w.a.x) * (next.b.y - next.a.y) - (w.b.y - w.a.y) * (next.b.x - next.a.x);
            assert!(turn > 0.0, "every corner turns left: convex");
        }
        assert!(!arena.world.disc_collides(p, 0.1));
    }
}
