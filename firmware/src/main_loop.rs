//! The Pico's main loop: commands in, watchdogs, odometry, the wheel speed loop, telemetry out.
//! The board binary and the simulator both run exactly this, through the [`Hardware`] trait.

use crate::bounds::{check, OutOfRange};
use crate::calibration::WheelCalibration;
use crate::control::{ControllerConfig, WheelSpeedController};
use crate::odometry::{Kinematics, Odometry, OdometryConfig, OdometryInput};
use crate::protocol::Line;
use crate::protocol::{
    Analog, CalibrationMsg, Encoders, Gains, Imu, Message, MotorPwm, MotorVel, Pose2D, Telemetry,
    Twist2D,
};

/// What the loop needs from the board (or the simulator).
pub trait Hardware {
    /// A monotonic clock, µs.
    fn now_us(&mut self) -> u64;
    /// Accumulated encoder counts (left, right), in each wheel's own sense.
    fn encoder_counts(&mut self) -> [i64; 2];
    /// The latest IMU sample, if the board has an IMU.
    fn imu(&mut self) -> Option<Imu>;
    /// Sets the motor duties, −1…1 (left, right).
    fn set_pwm(&mut self, duty: [f32; 2]);
    /// The analog inputs (battery on channel 3), if the board reads them.
    fn analog(&mut self) -> Option<Analog> {
        None
    }
}

/// Safety timeouts.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct WatchdogConfig {
    /// Motors stop when no velocity command came for this long, µs (the stock firmware has none).
    pub cmd_timeout_us: u64,
    /// Motors stop and telemetry pauses when no timesync came for this long, µs (stock rule: 1 s).
    pub timesync_timeout_us: u64,
}

impl Default for WatchdogConfig {
    fn default() -> Self {
        WatchdogConfig {
            cmd_timeout_us: 250_000,
            timesync_timeout_us: 1_000_000,
        }
    }
}

/// Everything the firmware is configured with.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct FirmwareConfig {
    /// Robot geometry.
    pub kinematics: Kinematics,
    /// Odometry heading source.
    pub odometry: OdometryConfig,
    /// Wheel speed loop.
    pub controller: ControllerConfig,
    /// Feed-forward per wheel (left, right).
    pub calibration: [WheelCalibration; 2],
    /// Safety timeouts.
    pub watchdog: WatchdogConfig,
}

impl WatchdogConfig {
    /// The command watchdog 10 ms…10 s, the timesync watchdog 0.1…60 s.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("cmd_timeout_us", self.cmd_timeout_us as f64, 1e4, 1e7)?;
        check(
            "timesync_timeout_us",
            self.timesync_timeout_us as f64,
            1e5,
            6e7,
        )
    }
}

impl FirmwareConfig {
    /// Every field against its range, named by its path in the config.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        self.kinematics
            .validate()
            .map_err(|e| e.within("kinematics"))?;
        self.odometry.validate().map_err(|e| e.within("odometry"))?;
        self.controller
            .validate()
            .map_err(|e| e.within("controller"))?;
        for (wheel, name) in self
            .calibration
            .iter()
            .zip(["calibration[0]", "calibration[1]"])
        {
            wheel.validate().map_err(|e| e.within(name))?;
        }
        self.watchdog.validate().map_err(|e| e.within("watchdog"))
    }
}

/// Telemetry flag: the velocity command timed out.
pub const FLAG_CMD_TIMEOUT: u32 = 1;
/// Telemetry flag: no timesync (motors off).
pub const FLAG_NO_TIMESYNC: u32 = 2;
/// Telemetry flag: raw PWM override in force.
pub const FLAG_PWM_OVERRIDE: u32 = 4;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Command {
    Body([f32; 2]),
    Wheels([f32; 2]),
    Pwm([f32; 2]),
}

/// The messages one tick publishes, in the stock firmware's order plus botlab's telemetry.
pub type TickTelemetry = [Message; 8];

/// The firmware's state.
#[derive(Debug, Clone)]
pub struct Firmware {
    config: FirmwareConfig,
    controller: WheelSpeedController,
    odometry: Odometry,
    command: Command,
    last_cmd_us: Option<u64>,
    last_timesync_us: Option<u64>,
    /// Unix µs minus local µs, from the last timesync.
    unix_offset_us: i64,
    last_tick_us: Option<u64>,
    last_counts: Option<[i64; 2]>,
    /// Added to the hardware counts (the encoder-reset topic).
    count_offset: [i64; 2],
    /// Counts asked for by an encoder reset, applied at the next tick's reading.
    pending_count_reset: Option<[i64; 2]>,
    /// Set by a gains or calibration message: echo what was applied on the next tick.
    pending_echo: Option<Message>,
    /// The speed loop did not run last tick (PWM override or safety stop): it restarts from the
    /// measured speeds when it runs again.
    loop_paused: bool,
}

impl Firmware {
    /// Firmware at rest, waiting for a timesync.
    pub fn new(config: FirmwareConfig) -> Self {
        Firmware {
            config,
            controller: WheelSpeedController::new(config.controller),
            odometry: Odometry::new(config.odometry),
            command: Command::Body([0.0; 2]),
            last_cmd_us: None,
            last_timesync_us: None,
            unix_offset_us: 0,
            last_tick_us: None,
            last_counts: None,
            count_offset: [0; 2],
            pending_count_reset: None,
            pending_echo: None,
            loop_paused: true,
        }
    }

    /// The configuration in force (gains included).
    pub fn config(&self) -> &FirmwareConfig {
        &self.config
    }

    /// Handles one message from the Pi at local time `now_us`.
    pub fn handle(&mut self, msg: &Message, now_us: u64) {
        match *msg {
            Message::Timesync { utime } => {
                self.unix_offset_us = utime.wrapping_sub(now_us as i64);
                self.last_timesync_us = Some(now_us);
            }
            Message::VelCmd(t) if t.vx.is_finite() && t.wz.is_finite() => {
                self.command = Command::Body([t.vx, t.wz]);
                self.last_cmd_us = Some(now_us);
            }
            Message::MotorVelCmd(m) if m.velocity[..2].iter().all(|v| v.is_finite()) => {
                self.command = Command::Wheels([m.velocity[0], m.velocity[1]]);
                self.last_cmd_us = Some(now_us);
            }
            Message::MotorPwmCmd(m) if m.pwm[..2].iter().all(|v| v.is_finite()) => {
                self.command = Command::Pwm([m.pwm[0].clamp(-1.0, 1.0), m.pwm[1].clamp(-1.0, 1.0)]);
                self.last_cmd_us = Some(now_us);
            }
            Message::OdometryReset(p)
                if p.x.is_finite() && p.y.is_finite() && p.theta.is_finite() =>
            {
                self.odometry.reset(p.x, p.y, p.theta);
            }
            Message::EncodersReset(e) => {
                self.pending_count_reset = Some([e.ticks[0], e.ticks[1]]);
            }
            Message::Gains(g) => {
                let candidate = self.config.controller.with_gains(&g);
                let timeout_ok = (10..=10_000).contains(&g.cmd_timeout_ms);
                if candidate.validate().is_ok() && timeout_ok {
                    self.config.controller = candidate;
                    self.config.watchdog.cmd_timeout_us = u64::from(g.cmd_timeout_ms) * 1000;
                    self.controller.set_config(candidate);
                }
                self.pending_echo = Some(Message::Gains(self.gains()));
            }
            Message::Calibration(c) => {
                if c.positive.iter().chain(&c.negative).all(Line::is_plausible) {
                    for i in 0..2 {
                        self.config.calibration[i] = WheelCalibration {
                            positive: c.positive[i],
                            negative: c.negative[i],
                        };
                    }
                }
                self.pending_echo = Some(Message::Calibration(self.calibration_msg()));
            }
            _ => {}
        }
    }

    /// The gains in force, as the gains topic carries them.
    pub fn gains(&self) -> Gains {
        let cmd_timeout_ms = (self.config.watchdog.cmd_timeout_us / 1000) as u32;
        self.config.controller.to_gains(cmd_timeout_ms)
    }

    fn calibration_msg(&self) -> CalibrationMsg {
        let cal = &self.config.calibration;
        CalibrationMsg {
            utime: 0,
            positive: [cal[0].positive, cal[1].positive],
            negative: [cal[0].negative, cal[1].negative],
        }
    }

    /// Takes the echo of the last gains or calibration message, if one is due, stamped at local
    /// time `now_us`.
    pub fn take_echo(&mut self, now_us: u64) -> Option<Message> {
        self.pending_echo.take().map(|mut m| {
            let utime = self.unix_offset_us.wrapping_add(now_us as i64);
            match &mut m {
                Message::Gains(g) => g.utime = utime,
                Message::Calibration(c) => c.utime = utime,
                _ => {}
            }
            m
        })
    }

    /// One control tick: reads the sensors, applies the watchdogs, runs the loop, sets the
    /// motors. Returns the telemetry to publish, or `None` while there is no timesync (the stock
    /// firmware is silent then too).
    pub fn tick<H: Hardware>(&mut self, hw: &mut H) -> Option<TickTelemetry> {
        let now = hw.now_us();
        let raw = hw.encoder_counts();
        if let Some(wanted) = self.pending_count_reset.take() {
            self.count_offset = [wanted[0] - raw[0], wanted[1] - raw[1]];
            // The reset is not motion: the next delta starts from the new counts.
            self.last_counts = Some(wanted);
        }
        let counts = [raw[0] + self.count_offset[0], raw[1] + self.count_offset[1]];
        let imu = hw.imu();
        let dt_us = self.last_tick_us.map_or(0, |t| now.saturating_sub(t));
        self.last_tick_us = Some(now);
        let delta = self.last_counts.map_or([0; 2], |c| {
            [clamp_i32(counts[0] - c[0]), clamp_i32(counts[1] - c[1])]
        });
        self.last_counts = Some(counts);
        let dt_s = dt_us as f32 * 1e-6;
        let kin = self.config.kinematics;
        self.odometry.update(
            &kin,
            OdometryInput {
                delta_ticks: delta,
                dt_s,
                gyro_z_radps: imu.map(|m| m.gyro[2]),
                imu_yaw_rad: imu.map(|m| m.angles_rpy[2]),
            },
        );
        let wheels = kin.wheel_speeds(delta, dt_s);
        let (vx, wz_wheels) = kin.body_from_wheels(wheels);
        // One bad gyro sample must not poison the angular PID: fall back on the wheels.
        let measured_wz = imu
            .map(|m| m.gyro[2])
            .filter(|w| w.is_finite())
            .unwrap_or(wz_wheels);

        let synced = self
            .last_timesync_us
            .is_some_and(|t| now.saturating_sub(t) < self.config.watchdog.timesync_timeout_us);
        let cmd_fresh = self
            .last_cmd_us
            .is_some_and(|t| now.saturating_sub(t) < self.config.watchdog.cmd_timeout_us);
        let mut flags = 0;
        if !synced {
            flags |= FLAG_NO_TIMESYNC;
        }
        if !cmd_fresh {
            flags |= FLAG_CMD_TIMEOUT;
        }
        let stopped = !synced || !cmd_fresh || dt_s <= 0.0 || dt_s > 0.5;
        let loop_runs = !stopped && !matches!(self.command, Command::Pwm(_));
        if loop_runs && core::mem::take(&mut self.loop_paused) {
            self.controller.restart([vx, measured_wz], wheels);
        }
        self.loop_paused |= !loop_runs;
        let (cmd, state) = if stopped {
            // Safety stop (or no usable time step yet): immediate, not through the
            // deceleration limit.
            self.controller.stop();
            ([0.0; 2], Default::default())
        } else {
            match self.command {
                Command::Body(c) => {
                    let s = self.controller.step_body(
                        c,
                        wheels,
                        measured_wz,
                        &kin,
                        &self.config.calibration,
                        dt_s,
                    );
                    (c, s)
                }
                Command::Wheels(w) => (
                    [0.0; 2],
                    self.controller
                        .step_wheels(w, wheels, &self.config.calibration, dt_s),
                ),
                Command::Pwm(p) => {
                    flags |= FLAG_PWM_OVERRIDE;
                    (
                        [0.0; 2],
                        crate::control::LoopState {
                            pwm: p,
                            ..Default::default()
                        },
                    )
                }
            }
        };
        let mut state = state;
        if !state.pwm.iter().all(|p| p.is_finite()) {
            state.pwm = [0.0; 2];
        }
        hw.set_pwm(state.pwm);
        let analog = hw.analog();
        if !synced {
            return None;
        }
        let utime = self.unix_offset_us.wrapping_add(now as i64);
        let odo = &self.odometry;
        Some([
            Message::Encoders(Encoders {
                utime,
                ticks: [counts[0], counts[1], 0],
                delta_ticks: [delta[0], delta[1], 0],
                delta_time: dt_us.min(i32::MAX as u64) as i32,
            }),
            Message::Odometry(Pose2D {
                utime,
                x: odo.x_m,
                y: odo.y_m,
                theta: odo.theta_rad,
            }),
            Message::Imu(imu.map_or(
                Imu {
                    utime,
                    ..Default::default()
                },
                |m| Imu { utime, ..m },
            )),
            Message::Vel(Twist2D {
                utime,
                vx,
                vy: 0.0,
                wz: odo.wz_radps,
            }),
            Message::MotorVel(MotorVel {
                utime,
                velocity: [wheels[0], wheels[1], 0.0],
            }),
            Message::MotorPwm(MotorPwm {
                utime,
                pwm: [state.pwm[0], state.pwm[1], 0.0],
            }),
            Message::Telemetry(Telemetry {
                utime,
                cmd,
                cmd_filtered: state.cmd_filtered,
                measured: [vx, measured_wz],
                wheel_target: state.wheel_target,
                wheel_measured: state.wheel_measured,
                pwm: state.pwm,
                flags,
            }),
            Message::AnalogIn(analog.map_or(
                Analog {
                    utime,
                    ..Default::default()
                },
                |a| Analog { utime, ..a },
            )),
        ])
    }

    /// The dead-reckoned pose: x m, y m, heading rad.
    pub fn pose(&self) -> (f32, f32, f32) {
        (
            self.odometry.x_m,
            self.odometry.y_m,
            self.odometry.theta_rad,
        )
    }
}

fn clamp_i32(v: i64) -> i32 {
    v.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{ControlMode, Line};

    /// A board whose wheels settle at speed = (duty − 0.1) / 0.05 with a 50 ms time constant.
    struct IdealBoard {
        now_us: u64,
        counts: [f64; 2],
        pwm: [f32; 2],
        speed: [f32; 2],
        gyro_z: Option<f32>,
    }

    impl Hardware for IdealBoard {
        fn now_us(&mut self) -> u64 {
            self.now_us
        }
        fn encoder_counts(&mut self) -> [i64; 2] {
            [self.counts[0] as i64, self.counts[1] as i64]
        }
        fn imu(&mut self) -> Option<Imu> {
            self.gyro_z.map(|g| Imu {
                gyro: [0.0, 0.0, g],
                ..Default::default()
            })
        }
        fn set_pwm(&mut self, duty: [f32; 2]) {
            self.pwm = duty;
        }
        fn analog(&mut self) -> Option<Analog> {
            Some(Analog {
                volts: [0.0, 0.0, 0.0, 11.1],
                ..Default::default()
            })
        }
    }

    impl IdealBoard {
        fn new(now_us: u64, counts: [f64; 2]) -> Self {
            IdealBoard {
                now_us,
                counts,
                pwm: [0.5; 2],
                speed: [0.0; 2],
                gyro_z: None,
            }
        }

        /// Runs `ticks` ticks of 5 ms, re-sending `cmd` and a timesync every tick.
        fn run(&mut self, fw: &mut Firmware, cmd: &Message, ticks: usize) -> Option<TickTelemetry> {
            let kin = fw.config().kinematics;
            let mut last = None;
            for _ in 0..ticks {
                fw.handle(&Message::Timesync { utime: 0 }, self.now_us);
                fw.handle(cmd, self.now_us);
                last = fw.tick(self);
                self.advance(5000, &kin);
            }
            last
        }

        fn advance(&mut self, dt_us: u64, kin: &Kinematics) {
            for i in 0..2 {
                let d = self.pwm[i];
                let steady = ((d.abs() - 0.1).max(0.0) / 0.05) * d.signum();
                let dt_s = dt_us as f32 * 1e-6;
                self.speed[i] += (steady - self.speed[i]) * (dt_s / 0.05).min(1.0);
                self.counts[i] += f64::from(self.speed[i] / kin.rad_per_tick() * dt_s);
            }
            self.now_us += dt_us;
        }
    }

    fn config() -> FirmwareConfig {
        let line = Line {
            slope: 0.05,
            intercept: 0.1,
        };
        FirmwareConfig {
            calibration: [WheelCalibration {
                positive: line,
                negative: line,
            }; 2],
            ..Default::default()
        }
    }

    fn vel(vx: f32, wz: f32) -> Message {
        Message::VelCmd(Twist2D {
            utime: 0,
            vx,
            vy: 0.0,
            wz,
        })
    }

    #[test]
    fn without_timesync_the_motors_stay_off_and_nothing_is_published() {
        let mut fw = Firmware::new(config());
        let mut hw = IdealBoard::new(0, [0.0; 2]);
        fw.handle(&vel(0.3, 0.0), 0);
        for _ in 0..10 {
            assert!(fw.tick(&mut hw).is_none());
            assert_eq!(hw.pwm, [0.0; 2]);
            hw.now_us += 5000;
        }
    }

    #[test]
    fn a_velocity_command_drives_the_robot_and_odometry_follows() {
        let cfg = config();
        let mut fw = Firmware::new(cfg);
        let mut hw = IdealBoard::new(1000, [0.0; 2]);
        fw.handle(
            &Message::Timesync {
                utime: 1_000_000_000,
            },
            hw.now_us,
        );
        let dt = 4545; // 220 Hz
        let mut last = None;
        for k in 0..220 {
            if k % 10 == 0 {
                fw.handle(&vel(0.25, 0.0), hw.now_us);
            }
            last = fw.tick(&mut hw);
            hw.advance(dt, &cfg.kinematics);
        }
        let (x, y, theta) = fw.pose();
        assert!((0.2..0.26).contains(&x), "1 s at 0.25 m/s: x = {x}");
        assert!(y.abs() < 0.01 && theta.abs() < 0.02);
        let Some(Message::Vel(v)) = last.map(|t| t[3]) else {
            panic!("telemetry")
        };
        assert!((v.vx - 0.25).abs() < 0.02, "{v:?}");
        assert!(v.utime > 1_000_000_000);
    }

    #[test]
    fn the_command_watchdog_stops_the_motors_after_250_ms() {
        let cfg = config();
        let mut fw = Firmware::new(cfg);
        let mut hw = IdealBoard::new(0, [0.0; 2]);
        fw.handle(&Message::Timesync { utime: 0 }, 0);
        fw.handle(&vel(0.3, 0.0), 0);
        let mut stopped_at = None;
        for _ in 0..100 {
            fw.handle(&Message::Timesync { utime: 0 }, hw.now_us);
            let t = fw.tick(&mut hw);
            if hw.pwm == [0.0; 2] && hw.now_us > 0 && stopped_at.is_none() {
                stopped_at = Some(hw.now_us);
                let Some(Message::Telemetry(tel)) = t.map(|t| t[6]) else {
                    panic!()
                };
                assert_ne!(tel.flags & FLAG_CMD_TIMEOUT, 0);
            }
            hw.advance(5000, &cfg.kinematics);
        }
        assert_eq!(stopped_at, Some(250_000));
    }

    #[test]
    fn losing_timesync_for_a_second_stops_the_motors() {
        let cfg = config();
        let mut fw = Firmware::new(cfg);
        let mut hw = IdealBoard::new(0, [0.0; 2]);
        fw.handle(&Message::Timesync { utime: 0 }, 0);
        let mut stopped_at = None;
        for _ in 0..300 {
            fw.handle(&vel(0.3, 0.0), hw.now_us);
            if fw.tick(&mut hw).is_none() && stopped_at.is_none() {
                assert_eq!(hw.pwm, [0.0; 2]);
                stopped_at = Some(hw.now_us);
            }
            hw.advance(5000, &cfg.kinematics);
        }
        assert_eq!(stopped_at, Some(1_000_000));
    }

    #[test]
    fn sane_gains_are_applied_and_echoed_and_insane_ones_are_refused() {
        let mut fw = Firmware::new(config());
        let mut g = fw.gains();
        g.wheel = [0.5, 0.1, 0.0];
        g.mode = ControlMode::Pid;
        fw.handle(&Message::Gains(g), 0);
        assert_eq!(fw.config().controller.wheel.kp, 0.5);
        assert_eq!(fw.config().controller.mode, ControlMode::Pid);
        assert!(matches!(fw.take_echo(0), Some(Message::Gains(e)) if e.wheel == [0.5, 0.1, 0.0]));
        g.wheel[0] = f32::INFINITY;
        fw.handle(&Message::Gains(g), 0);
        assert_eq!(fw.config().controller.wheel.kp, 0.5);
        assert!(matches!(fw.take_echo(0), Some(Message::Gains(e)) if e.wheel[0] == 0.5));
        assert!(fw.take_echo(0).is_none());
    }

    #[test]
    fn raw_pwm_and_wheel_speed_commands_are_obeyed() {
        let cfg = config();
        let mut fw = Firmware::new(cfg);
        let mut hw = IdealBoard::new(0, [0.0; 2]);
        fw.handle(&Message::Timesync { utime: 0 }, 0);
        fw.tick(&mut hw);
        hw.advance(5000, &cfg.kinematics);
        fw.handle(
            &Message::MotorPwmCmd(MotorPwm {
                utime: 0,
                pwm: [0.4, 7.0, 0.0],
            }),
            hw.now_us,
        );
        fw.tick(&mut hw);
        assert_eq!(hw.pwm, [0.4, 1.0]);
        let mut last = None;
        for _ in 0..100 {
            let cmd = MotorVel {
                utime: 0,
                velocity: [5.0, -5.0, 0.0],
            };
            fw.handle(&Message::MotorVelCmd(cmd), hw.now_us);
            hw.advance(5000, &cfg.kinematics);
            last = fw.tick(&mut hw);
        }
        let Some(Message::MotorVel(v)) = last.map(|t| t[4]) else {
            panic!("telemetry")
        };
        let [l, r, _] = v.velocity;
        // One tick of counts is 0.34 rad/s at this rate: the reading is quantised.
        assert!((l - 5.0).abs() < 0.4 && (r + 5.0).abs() < 0.4, "{v:?}");
    }

    #[test]
    fn non_finite_commands_are_ignored() {
        let mut fw = Firmware::new(config());
        fw.handle(&vel(f32::NAN, 0.0), 0);
        fw.handle(
            &Message::OdometryReset(Pose2D {
                utime: 0,
                x: f32::INFINITY,
                y: 0.0,
                theta: 0.0,
            }),
            0,
        );
        assert_eq!(fw.pose(), (0.0, 0.0, 0.0));
        assert!(fw.last_cmd_us.is_none());
    }

    #[test]
    fn encoder_reset_sets_the_reported_counts() {
        let cfg = config();
        let mut fw = Firmware::new(cfg);
        let mut hw = IdealBoard::new(0, [500.0, -300.0]);
        fw.handle(&Message::Timesync { utime: 0 }, 0);
        fw.tick(&mut hw);
        fw.handle(
            &Message::EncodersReset(Encoders {
                ticks: [10, 20, 0],
                ..Default::default()
            }),
            0,
        );
        hw.advance(5000, &cfg.kinematics);
        let Some(Message::Encoders(e)) = fw.tick(&mut hw).map(|t| t[0]) else {
            panic!()
        };
        assert_eq!(&e.ticks[..2], &[10, 20]);
        assert_eq!(&e.delta_ticks[..2], &[0, 0]);
    }

    #[test]
    fn a_non_finite_gyro_sample_does_not_poison_the_motors() {
        let mut fw = Firmware::new(config());
        let mut hw = IdealBoard::new(0, [0.0; 2]);
        hw.gyro_z = Some(0.0);
        hw.run(&mut fw, &vel(0.2, 0.5), 50);
        hw.gyro_z = Some(f32::NAN);
        hw.run(&mut fw, &vel(0.2, 0.5), 1);
        hw.gyro_z = Some(0.5);
        hw.run(&mut fw, &vel(0.2, 0.5), 50);
        assert!(
            hw.pwm.iter().all(|p| p.is_finite() && p.abs() > 0.05),
            "{:?}",
            hw.pwm
        );
    }

    fn pwm(duty: f32) -> Message {
        Message::MotorPwmCmd(MotorPwm {
            utime: 0,
            pwm: [duty, duty, 0.0],
        })
    }

    /// Metres the robot's wheels roll while `cmd` is sent for `ticks` ticks of 5 ms.
    fn rolled_m(hw: &mut IdealBoard, fw: &mut Firmware, cmd: &Message, ticks: usize) -> f32 {
        let kin = fw.config().kinematics;
        let before = hw.counts;
        hw.run(fw, cmd, ticks);
        let ticks_rolled = (hw.counts[0] - before[0])
            .abs()
            .max((hw.counts[1] - before[1]).abs());
        ticks_rolled as f32 * kin.rad_per_tick() * kin.wheel_radius_m
    }

    #[test]
    fn a_stop_after_a_raw_pwm_stop_does_not_lurch() {
        let mut fw = Firmware::new(config());
        let mut hw = IdealBoard::new(0, [0.0; 2]);
        assert!(rolled_m(&mut hw, &mut fw, &vel(0.4, 0.0), 200) > 0.2);
        // The e-stop: zero duty, then the robot at rest.
        rolled_m(&mut hw, &mut fw, &pwm(0.0), 100);
        let lurch = rolled_m(&mut hw, &mut fw, &vel(0.0, 0.0), 200);
        assert!(lurch < 0.005, "rolled {lurch} m after the release");
        assert_eq!(hw.pwm, [0.0; 2]);
    }

    #[test]
    fn a_command_after_a_watchdog_stop_starts_from_the_measured_speed() {
        let mut fw = Firmware::new(config());
        let mut hw = IdealBoard::new(0, [0.0; 2]);
        rolled_m(&mut hw, &mut fw, &vel(0.4, 0.3), 200);
        // No command for 0.5 s: the watchdog stops the motors and the robot comes to rest.
        rolled_m(&mut hw, &mut fw, &Message::Timesync { utime: 0 }, 100);
        let lurch = rolled_m(&mut hw, &mut fw, &vel(0.0, 0.0), 200);
        assert!(lurch < 0.005, "rolled {lurch} m after the watchdog stop");
    }

    #[test]
    fn the_speed_loop_restarts_from_the_wheels_after_a_raw_pwm_command() {
        let mut fw = Firmware::new(config());
        let mut hw = IdealBoard::new(0, [0.0; 2]);
        rolled_m(&mut hw, &mut fw, &vel(0.4, 0.0), 200);
        rolled_m(&mut hw, &mut fw, &pwm(0.0), 100);
        // Driving again ramps up from rest at the acceleration limit, as from a standing start.
        let mut fresh = Firmware::new(config());
        let mut fresh_hw = IdealBoard::new(0, [0.0; 2]);
        let after = rolled_m(&mut hw, &mut fw, &vel(0.3, 0.0), 40);
        let from_rest = rolled_m(&mut fresh_hw, &mut fresh, &vel(0.3, 0.0), 40);
        assert!(
            (after - from_rest).abs() < 0.003,
            "{after} vs {from_rest} m"
        );
    }

    #[test]
    fn a_zero_wheel_speed_command_after_a_body_command_stops_the_motors() {
        let mut fw = Firmware::new(config());
        let mut hw = IdealBoard::new(0, [0.0; 2]);
        hw.run(&mut fw, &vel(0.3, 0.0), 100);
        assert!(hw.pwm[0] > 0.1);
        let zero = Message::MotorVelCmd(MotorVel {
            utime: 0,
            velocity: [0.0; 3],
        });
        hw.run(&mut fw, &zero, 1);
        assert_eq!(hw.pwm, [0.0; 2]);
    }

    #[test]
    fn an_encoder_reset_before_the_first_tick_sets_the_counts() {
        let mut fw = Firmware::new(config());
        let mut hw = IdealBoard::new(0, [500.0, -300.0]);
        fw.handle(
            &Message::EncodersReset(Encoders {
                ticks: [0, 0, 0],
                ..Default::default()
            }),
            0,
        );
        let t = hw.run(&mut fw, &vel(0.0, 0.0), 1);
        let Some(Message::Encoders(e)) = t.map(|t| t[0]) else {
            panic!("telemetry")
        };
        assert_eq!(&e.ticks[..2], &[0, 0]);
    }

    #[test]
    fn echoes_are_stamped_at_the_time_they_leave() {
        let mut fw = Firmware::new(config());
        fw.handle(&Message::Timesync { utime: 1_000_000 }, 500);
        fw.handle(&Message::Gains(fw.gains()), 600);
        let Some(Message::Gains(g)) = fw.take_echo(2_500) else {
            panic!("echo")
        };
        assert_eq!(g.utime, 1_002_000);
    }

    #[test]
    fn every_tick_publishes_the_battery_like_the_stock_firmware() {
        let mut fw = Firmware::new(config());
        let mut hw = IdealBoard::new(0, [0.0; 2]);
        let t = hw.run(&mut fw, &vel(0.0, 0.0), 2);
        let Some(Message::AnalogIn(a)) = t.map(|t| t[7]) else {
            panic!("telemetry")
        };
        assert_eq!(a.volts[3], 11.1);
    }
}
