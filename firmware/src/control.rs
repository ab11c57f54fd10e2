//! The wheel speed loop: acceleration-limited body command → angular-velocity PID → body→wheel
//! kinematics → per-wheel feed-forward from the calibration plus PID, saturated with anti-windup.

use crate::bounds::{check, OutOfRange};
use crate::calibration::WheelCalibration;
use crate::odometry::Kinematics;
use crate::protocol::{ControlMode, Gains};
use libm::fabsf;

/// PID gains.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct PidGains {
    /// Proportional gain.
    pub kp: f32,
    /// Integral gain, per second.
    pub ki: f32,
    /// Derivative gain, seconds.
    pub kd: f32,
}

impl PidGains {
    /// Each gain finite, non-negative and at most `max`: what a running loop accepts.
    pub fn validate(&self, max: f32) -> Result<(), OutOfRange> {
        let max = f64::from(max);
        check("kp", f64::from(self.kp), 0.0, max)?;
        check("ki", f64::from(self.ki), 0.0, max)?;
        check("kd", f64::from(self.kd), 0.0, max)
    }
}

/// A PID on error with a filtered derivative on the measurement (no kick when the setpoint
/// steps) and conditional integration (the integral stops growing while the output saturates).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pid {
    /// Gains in force.
    pub gains: PidGains,
    integral: f32,
    last_measured: Option<f32>,
    derivative: f32,
}

/// Time constant of the derivative's low-pass, s: encoder speeds are quantised, so the raw
/// derivative is mostly noise.
const DERIVATIVE_TAU_S: f32 = 0.02;

impl Pid {
    /// A PID with zero state.
    pub fn new(gains: PidGains) -> Self {
        Pid {
            gains,
            ..Default::default()
        }
    }

    /// Forgets the integral and the derivative's history.
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.last_measured = None;
        self.derivative = 0.0;
    }

    /// One step, the output bounded to `lo..=hi`. The integral grows only while the output is
    /// not pinned at a bound in the error's direction (anti-windup against the real limits).
    /// Non-finite inputs or a non-positive step leave the state alone and give 0.
    pub fn update(&mut self, setpoint: f32, measured: f32, dt_s: f32, lo: f32, hi: f32) -> f32 {
        if !(setpoint.is_finite() && measured.is_finite() && dt_s.is_finite() && dt_s > 0.0) {
            return 0.0;
        }
        let error = setpoint - measured;
        if let Some(last) = self.last_measured {
            let raw = -(measured - last) / dt_s;
            let alpha = dt_s / (DERIVATIVE_TAU_S + dt_s);
            self.derivative += alpha * (raw - self.derivative);
        }
        self.last_measured = Some(measured);
        let g = self.gains;
        let output = |integral: f32| g.kp * error + g.ki * integral + g.kd * self.derivative;
        let candidate = self.integral + error * dt_s;
        let pinned = |u: f32| (u >= hi && error > 0.0) || (u <= lo && error < 0.0);
        if !pinned(output(candidate)) {
            self.integral = candidate;
        }
        output(self.integral).clamp(lo, hi)
    }
}

/// Limits how fast a command may change: quick to speed up, gentle to slow down.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SlewFilter {
    value: f32,
}

impl SlewFilter {
    /// Moves towards `target` by at most `accel · dt` when |value| grows, `decel · dt` when it
    /// shrinks or changes sign.
    pub fn update(&mut self, target: f32, accel: f32, decel: f32, dt_s: f32) -> f32 {
        let delta = target - self.value;
        let speeding_up = fabsf(target) > fabsf(self.value) && target * self.value >= 0.0;
        let step = if speeding_up { accel } else { decel } * dt_s;
        self.value += delta.clamp(-step, step);
        self.value
    }

    /// The current output.
    pub fn value(&self) -> f32 {
        self.value
    }

    /// Jumps to `value` (a safety stop is immediate).
    pub fn set(&mut self, value: f32) {
        self.value = value;
    }
}

/// The wheel speed loop's settings. Defaults are the seed report's Fig. 3 values.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct ControllerConfig {
    /// Feed-forward only, PID only, or both.
    pub mode: ControlMode,
    /// Angular-velocity PID (on the gyro's or the wheels' turn rate).
    pub angular: PidGains,
    /// Wheel speed PIDs (duty per rad/s of error).
    pub wheel: PidGains,
    /// Body acceleration limit when speeding up, m/s².
    pub accel_mps2: f32,
    /// Body acceleration limit when slowing down, m/s².
    pub decel_mps2: f32,
    /// Most the angular PID may add to the commanded turn rate, rad/s.
    pub angular_correction_max_radps: f32,
    /// Time constant of the low-pass on the measured wheel speeds the PIDs close on, s.
    pub measured_speed_tau_s: f32,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            mode: ControlMode::FeedForwardPid,
            angular: PidGains {
                kp: 0.15,
                ki: 0.0,
                kd: 0.001,
            },
            wheel: PidGains {
                kp: 0.35,
                ki: 0.0,
                kd: 0.01,
            },
            accel_mps2: 15.0,
            decel_mps2: 1.0,
            angular_correction_max_radps: 2.0,
            measured_speed_tau_s: 0.02,
        }
    }
}

impl ControllerConfig {
    /// Accepts only what a running motor loop can survive: gains 0…10, acceleration limits
    /// 0.01…100 m/s², a turn correction of at most 20 rad/s and a filter of at most 1 s.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        self.angular
            .validate(10.0)
            .map_err(|e| e.within("angular"))?;
        self.wheel.validate(10.0).map_err(|e| e.within("wheel"))?;
        check("accel_mps2", f64::from(self.accel_mps2), 0.01, 100.0)?;
        check("decel_mps2", f64::from(self.decel_mps2), 0.01, 100.0)?;
        check(
            "angular_correction_max_radps",
            f64::from(self.angular_correction_max_radps),
            0.0,
            20.0,
        )?;
        check(
            "measured_speed_tau_s",
            f64::from(self.measured_speed_tau_s),
            0.0,
            1.0,
        )
    }

    /// The tunable part of these settings as the gains topic carries it.
    pub fn to_gains(&self, cmd_timeout_ms: u32) -> Gains {
        Gains {
            utime: 0,
            mode: self.mode,
            angular: [self.angular.kp, self.angular.ki, self.angular.kd],
            wheel: [self.wheel.kp, self.wheel.ki, self.wheel.kd],
            accel_mps2: self.accel_mps2,
            decel_mps2: self.decel_mps2,
            cmd_timeout_ms,
        }
    }

    /// These settings with the gains of a gains message.
    pub fn with_gains(&self, g: &Gains) -> Self {
        ControllerConfig {
            mode: g.mode,
            angular: PidGains {
                kp: g.angular[0],
                ki: g.angular[1],
                kd: g.angular[2],
            },
            wheel: PidGains {
                kp: g.wheel[0],
                ki: g.wheel[1],
                kd: g.wheel[2],
            },
            accel_mps2: g.accel_mps2,
            decel_mps2: g.decel_mps2,
            ..*self
        }
    }
}

/// What one step of the loop computed, for telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LoopState {
    /// Body command after the acceleration limit: vx m/s, wz rad/s.
    pub cmd_filtered: [f32; 2],
    /// Wheel speed setpoints, rad/s.
    pub wheel_target: [f32; 2],
    /// Wheel speeds the PIDs closed on (low-passed), rad/s.
    pub wheel_measured: [f32; 2],
    /// Duty applied.
    pub pwm: [f32; 2],
}

/// The wheel speed controller of Fig. 3.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelSpeedController {
    config: ControllerConfig,
    vx: SlewFilter,
    wz: SlewFilter,
    angular: Pid,
    wheels: [Pid; 2],
    measured: [f32; 2],
}

impl WheelSpeedController {
    /// A controller at rest.
    pub fn new(config: ControllerConfig) -> Self {
        WheelSpeedController {
            config,
            vx: SlewFilter::default(),
            wz: SlewFilter::default(),
            angular: Pid::new(config.angular),
            wheels: [Pid::new(config.wheel); 2],
            measured: [0.0; 2],
        }
    }

    /// The settings in force.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// Applies new settings, keeping the filters' state so the robot does not jerk.
    pub fn set_config(&mut self, config: ControllerConfig) {
        self.config = config;
        self.angular.gains = config.angular;
        for pid in &mut self.wheels {
            pid.gains = config.wheel;
        }
    }

    /// Drops every state to rest (after a safety stop).
    pub fn stop(&mut self) {
        self.vx.set(0.0);
        self.wz.set(0.0);
        self.angular.reset();
        self.wheels.iter_mut().for_each(Pid::reset);
        self.measured = [0.0; 2];
    }

    /// Takes up control again after the loop did not run it (a raw PWM override such as the
    /// e-stop, or a watchdog stop): the acceleration limit starts from the measured body speed
    /// (vx m/s, wz rad/s) and the PIDs from nothing, so the first command after the pause is
    /// followed from where the robot is, not from where the loop left off.
    pub fn restart(&mut self, measured_body: [f32; 2], measured_wheels: [f32; 2]) {
        let finite = |v: f32| if v.is_finite() { v } else { 0.0 };
        self.vx.set(finite(measured_body[0]));
        self.wz.set(finite(measured_body[1]));
        self.angular.reset();
        self.wheels.iter_mut().for_each(Pid::reset);
        self.measured = measured_wheels.map(finite);
    }

    /// One step from a body command. `measured_wheels` are wheel speeds in their own senses and
    /// `measured_wz` the turn rate the angular PID closes on.
    pub fn step_body(
        &mut self,
        cmd: [f32; 2],
        measured_wheels: [f32; 2],
        measured_wz: f32,
        kin: &Kinematics,
        calibration: &[WheelCalibration; 2],
        dt_s: f32,
    ) -> LoopState {
        let c = self.config;
        let vx = self.vx.update(cmd[0], c.accel_mps2, c.decel_mps2, dt_s);
        // The same limits at the wheel rim for the turn rate.
        let rim = kin.base_radius_m.max(1e-3);
        let wz = self
            .wz
            .update(cmd[1], c.accel_mps2 / rim, c.decel_mps2 / rim, dt_s);
        let at_rest = vx == 0.0 && wz == 0.0;
        let closed_loop = !matches!(c.mode, ControlMode::FeedForward);
        let wz_target = if closed_loop && !at_rest {
            let lim = c.angular_correction_max_radps;
            wz + self.angular.update(wz, measured_wz, dt_s, -lim, lim)
        } else {
            self.angular.reset();
            wz
        };
        let target = kin.wheels_from_body(vx, wz_target);
        let mut state = self.drive_wheels(target, measured_wheels, calibration, dt_s, at_rest);
        state.cmd_filtered = [vx, wz];
        state
    }

    /// One step from wheel speed setpoints (the motor-velocity topic). The body filters are
    /// reset, so a later body command ramps from rest.
    pub fn step_wheels(
        &mut self,
        target: [f32; 2],
        measured_wheels: [f32; 2],
        calibration: &[WheelCalibration; 2],
        dt_s: f32,
    ) -> LoopState {
        self.vx.set(0.0);
        self.wz.set(0.0);
        self.angular.reset();
        self.drive_wheels(
            target,
            measured_wheels,
            calibration,
            dt_s,
            target == [0.0; 2],
        )
    }

    fn drive_wheels(
        &mut self,
        target: [f32; 2],
        measured_wheels: [f32; 2],
        calibration: &[WheelCalibration; 2],
        dt_s: f32,
        at_rest: bool,
    ) -> LoopState {
        let tau = self.config.measured_speed_tau_s.max(0.0);
        let alpha = if dt_s > 0.0 { dt_s / (tau + dt_s) } else { 0.0 };
        let mut pwm = [0.0; 2];
        for i in 0..2 {
            let m = measured_wheels[i];
            if m.is_finite() {
                // One encoder count per tick is ~0.37 rad/s at 220 Hz: the raw speed is mostly
                // quantisation, so the PIDs see it low-passed.
                self.measured[i] += alpha * (m - self.measured[i]);
            }
            if at_rest || !target[i].is_finite() {
                // At rest: no duty and no integral creeping the robot forward.
                self.wheels[i].reset();
                continue;
            }
            let ff = match self.config.mode {
                ControlMode::Pid => 0.0,
                _ => calibration[i].duty_for(target[i]),
            };
            let ff = if ff.is_finite() {
                ff.clamp(-1.0, 1.0)
            } else {
                0.0
            };
            let fb = match self.config.mode {
                ControlMode::FeedForward => 0.0,
                _ => self.wheels[i].update(target[i], self.measured[i], dt_s, -1.0 - ff, 1.0 - ff),
            };
            pwm[i] = (ff + fb).clamp(-1.0, 1.0);
        }
        LoopState {
            cmd_filtered: [self.vx.value(), self.wz.value()],
            wheel_target: target,
            wheel_measured: self.measured,
            pwm,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::Line;

    #[test]
    fn the_slew_filter_speeds_up_fast_and_slows_down_gently() {
        let mut f = SlewFilter::default();
        let mut t = 0;
        while f.update(0.5, 15.0, 1.0, 0.01) < 0.5 {
            t += 1;
        }
        assert!(t <= 4, "0 → 0.5 m/s at 15 m/s² takes ~3.3 ticks, took {t}");
        let mut t = 0;
        while f.update(0.0, 15.0, 1.0, 0.01) > 0.0 {
            t += 1;
        }
        assert!(
            (49..=51).contains(&t),
            "0.5 → 0 at 1 m/s² takes 50 ticks, took {t}"
        );
    }

    #[test]
    fn reversing_through_zero_uses_the_deceleration_limit() {
        let mut f = SlewFilter::default();
        f.set(0.2);
        let v = f.update(-0.2, 15.0, 1.0, 0.01);
        assert!((v - 0.19).abs() < 1e-6);
    }

    #[test]
    fn pid_integral_removes_a_steady_offset() {
        let mut pid = Pid::new(PidGains {
            kp: 0.5,
            ki: 2.0,
            kd: 0.0,
        });
        // Plant: y = u − 0.3 (a constant disturbance).
        let mut y = 0.0;
        for _ in 0..2000 {
            let u = pid.update(1.0, y, 0.01, -10.0, 10.0);
            y += (u - 0.3 - y) * 0.1;
        }
        assert!((y - 1.0).abs() < 1e-3, "{y}");
    }

    #[test]
    fn pid_integral_does_not_wind_up_while_saturated() {
        let mut pid = Pid::new(PidGains {
            kp: 1.0,
            ki: 5.0,
            kd: 0.0,
        });
        for _ in 0..1000 {
            assert!(pid.update(100.0, 0.0, 0.01, -1.0, 1.0) <= 1.0);
        }
        // Once the error flips, the output follows at once instead of unwinding for seconds.
        let out = pid.update(0.0, 1.0, 0.01, -1.0, 1.0);
        assert!(out < 0.0, "{out}");
    }

    #[test]
    fn the_derivative_acts_on_the_measurement_so_a_setpoint_step_does_not_kick() {
        let mut pid = Pid::new(PidGains {
            kp: 0.0,
            ki: 0.0,
            kd: 1.0,
        });
        pid.update(0.0, 0.0, 0.01, -10.0, 10.0);
        assert_eq!(pid.update(5.0, 0.0, 0.01, -10.0, 10.0), 0.0);
    }

    fn calibration() -> [WheelCalibration; 2] {
        let line = Line {
            slope: 0.05,
            intercept: 0.1,
        };
        [WheelCalibration {
            positive: line,
            negative: line,
        }; 2]
    }

    #[test]
    fn feed_forward_only_gives_the_calibration_duty() {
        let mut c = WheelSpeedController::new(ControllerConfig {
            mode: ControlMode::FeedForward,
            ..Default::default()
        });
        let s = c.step_wheels([10.0, -10.0], [0.0, 0.0], &calibration(), 0.01);
        assert!((s.pwm[0] - 0.6).abs() < 1e-6 && (s.pwm[1] + 0.6).abs() < 1e-6);
    }

    #[test]
    fn a_body_command_turns_into_opposite_wheel_signs_when_driving_straight() {
        let kin = Kinematics::default();
        let mut c = WheelSpeedController::new(ControllerConfig::default());
        let mut s = LoopState::default();
        for _ in 0..10 {
            s = c.step_body([0.3, 0.0], [0.0; 2], 0.0, &kin, &calibration(), 0.01);
        }
        assert!((s.cmd_filtered[0] - 0.3).abs() < 1e-6);
        assert!(s.wheel_target[0] > 0.0 && s.wheel_target[1] < 0.0);
        assert!(s.pwm[0] > 0.0 && s.pwm[1] < 0.0);
        assert!(s.pwm.iter().all(|p| p.abs() <= 1.0));
    }

    #[test]
    fn at_rest_the_output_is_exactly_zero() {
        let kin = Kinematics::default();
        let mut c = WheelSpeedController::new(ControllerConfig::default());
        let s = c.step_body([0.0, 0.0], [0.3, -0.2], 0.1, &kin, &calibration(), 0.01);
        assert_eq!(s.pwm, [0.0, 0.0]);
    }

    #[test]
    fn insane_gains_are_refused() {
        let mut cfg = ControllerConfig::default();
        assert!(cfg.validate().is_ok());
        cfg.wheel.kp = f32::NAN;
        assert!(cfg.validate().is_err());
        cfg = ControllerConfig {
            decel_mps2: 0.0,
            ..Default::default()
        };
        assert!(cfg.validate().is_err());
        cfg.decel_mps2 = 1.0;
        cfg.angular.ki = -1.0;
        assert!(cfg.validate().is_err());
    }

    #[test]
    fn the_wheel_integral_does_not_wind_up_while_the_duty_is_pinned_at_full() {
        let mut c = WheelSpeedController::new(ControllerConfig {
            wheel: PidGains {
                kp: 0.35,
                ki: 2.0,
                kd: 0.0,
            },
            ..Default::default()
        });
        let cal = calibration();
        // A motor that tops out at 18 rad/s: asking for 19 pins the duty at 1 for 2 s.
        let mut speed = 0.0f32;
        let mut step = |c: &mut WheelSpeedController, target: f32| {
            let s = c.step_wheels([target, target], [speed, speed], &cal, 0.005);
            let steady = ((s.pwm[0].abs() - 0.1).max(0.0) / 0.05).min(18.0) * s.pwm[0].signum();
            speed += (steady - speed) * 0.1;
            s
        };
        for _ in 0..400 {
            step(&mut c, 19.0);
        }
        // Then 12 rad/s: the wheel must get there within 0.3 s, not unwind for seconds.
        for _ in 0..60 {
            step(&mut c, 12.0);
        }
        assert!((speed - 12.0).abs() < 0.5, "{speed}");
    }

    #[test]
    fn a_non_finite_measurement_leaves_the_pid_usable() {
        let mut pid = Pid::new(PidGains {
            kp: 1.0,
            ki: 1.0,
            kd: 0.1,
        });
        assert_eq!(pid.update(1.0, f32::NAN, 0.01, -1.0, 1.0), 0.0);
        assert_eq!(pid.update(1.0, 0.0, 0.0, -1.0, 1.0), 0.0);
        let out = pid.update(1.0, 0.0, 0.01, -1.0, 1.0);
        assert!(out.is_finite() && out > 0.9);
    }
}
