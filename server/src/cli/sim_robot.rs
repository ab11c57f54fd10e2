//! A simulated robot driven the way the Pi drives a real one: a timesync twice a second and the
//! current command re-sent at 20 Hz, with the latest telemetry of each topic kept.

use mbot_firmware::protocol::{Encoders, Imu, Message, Pose2D, Telemetry, Twist2D};
use mbot_firmware::FirmwareConfig;
use robot_core::geometry::Pose2;
use robot_core::robot::RobotGeometry;
use robot_core::sim::{SimConfig, Simulator, StepOutput, World};

/// Twice a second: the firmware stops after 1 s without one, so one late sync must not stop it.
const TIMESYNC_PERIOD_US: i64 = 500_000;
const COMMAND_PERIOD_US: i64 = 50_000;

/// The latest message of each telemetry topic.
#[derive(Debug, Clone, Copy, Default)]
pub struct Latest {
    pub encoders: Option<Encoders>,
    pub odometry: Option<Pose2D>,
    pub imu: Option<Imu>,
    pub vel: Option<Twist2D>,
    pub telemetry: Option<Telemetry>,
}

pub struct SimRobot {
    pub sim: Simulator,
    command: Option<Message>,
    last_sync_us: Option<i64>,
    last_cmd_us: i64,
    pub latest: Latest,
}

impl SimRobot {
    /// The MBot Classic, as these tools drive it: in open space, where its size does not count.
    pub fn new(config: SimConfig, firmware: FirmwareConfig, world: World, start: Pose2) -> Self {
        SimRobot {
            sim: Simulator::new(RobotGeometry::default(), config, firmware, world, start),
            command: None,
            last_sync_us: None,
            last_cmd_us: 0,
            latest: Latest::default(),
        }
    }

    /// A robot with the simulator's default motors, perfectly calibrated, in an empty world
    /// with the lidar off (the tools that use it only drive).
    pub fn in_open_space(config: SimConfig) -> Self {
        let firmware = config.calibrated_firmware();
        Self::new(
            SimConfig {
                lidar: None,
                ..config
            },
            firmware,
            World::Walls(Vec::new()),
            Pose2::new(0.0, 0.0, 0.0),
        )
    }

    /// Sends `msg` now and keeps re-sending it.
    pub fn command(&mut self, msg: Message) {
        self.sim.send(&msg);
        self.last_cmd_us = self.sim.time_us();
        self.command = Some(msg);
    }

    /// A body velocity command.
    pub fn drive(&mut self, vx_mps: f64, wz_radps: f64) {
        let utime = self.sim.time_us();
        self.command(Message::VelCmd(Twist2D {
            utime,
            vx: vx_mps as f32,
            vy: 0.0,
            wz: wz_radps as f32,
        }));
    }

    /// One firmware tick.
    pub fn tick(&mut self) -> StepOutput {
        let now = self.sim.time_us();
        if self
            .last_sync_us
            .is_none_or(|t| now - t >= TIMESYNC_PERIOD_US)
        {
            self.sim.send(&Message::Timesync { utime: now });
            self.last_sync_us = Some(now);
        }
        if let Some(cmd) = self.command {
            if now - self.last_cmd_us >= COMMAND_PERIOD_US {
                self.sim.send(&cmd);
                self.last_cmd_us = now;
            }
        }
        let out = self.sim.step();
        for msg in out.telemetry.iter().flatten() {
            match *msg {
                Message::Encoders(e) => self.latest.encoders = Some(e),
                Message::Odometry(p) => self.latest.odometry = Some(p),
                Message::Imu(m) => self.latest.imu = Some(m),
                Message::Vel(v) => self.latest.vel = Some(v),
                Message::Telemetry(t) => self.latest.telemetry = Some(t),
                _ => {}
            }
        }
        out
    }

    /// Ticks for `seconds` of simulated time, calling `each` after every tick.
    pub fn run_for(&mut self, seconds: f64, mut each: impl FnMut(&mut Self, &StepOutput)) {
        let end = self.sim.time_us() + (seconds * 1e6) as i64;
        while self.sim.time_us() < end {
            let out = self.tick();
            each(self, &out);
        }
    }

    /// The firmware's odometry pose.
    pub fn odometry_pose(&self) -> Pose2 {
        self.latest.odometry.map_or(Pose2::new(0.0, 0.0, 0.0), |p| {
            Pose2::new(f64::from(p.x), f64::from(p.y), f64::from(p.theta))
        })
    }
}
