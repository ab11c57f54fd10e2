//! The simulated robot's body: DC motors with a deadband, a time constant and a slightly bent
//! duty→speed curve that differs per wheel; wheel slip on the floor; a noisy, biased gyro.

use mbot_firmware::bounds::{check, OutOfRange};
use serde::{Deserialize, Serialize};

/// One DC motor with its gearbox, seen from the wheel.
///
/// Beyond the deadband its steady speed follows the stock calibration's model, duty =
/// m·speed + b, bent by `curvature` (a fraction of the speed at mid-duty) so a straight-line fit is
/// close but not exact, as on a real motor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotorParams {
    /// Forward: duty per rad/s.
    pub m_pos: f64,
    /// Forward: the duty below which the wheel does not turn.
    pub b_pos: f64,
    /// Backward: |duty| per rad/s.
    pub m_neg: f64,
    /// Backward: the |duty| below which the wheel does not turn.
    pub b_neg: f64,
    /// Speed response time constant, s.
    pub time_constant_s: f64,
    /// Bend of the duty→speed curve, as a fraction of the linear speed at mid-range.
    pub curvature: f64,
    /// Relative standard deviation of the load on the wheel from step to step, so repeated
    /// calibration runs differ a little, as real ones do.
    pub load_noise: f64,
}

impl Default for MotorParams {
    fn default() -> Self {
        MotorParams {
            m_pos: 0.045,
            b_pos: 0.08,
            m_neg: 0.046,
            b_neg: 0.085,
            time_constant_s: 0.08,
            curvature: 0.01,
            load_noise: 0.02,
        }
    }
}

impl MotorParams {
    /// The MBot's right motor: a little weaker and with less friction than the left.
    pub fn right_default() -> Self {
        MotorParams {
            m_pos: 0.0475,
            b_pos: 0.07,
            m_neg: 0.047,
            b_neg: 0.075,
            time_constant_s: 0.09,
            curvature: 0.02,
            ..Default::default()
        }
    }

    /// The wheel speed this duty settles at, rad/s.
    pub fn steady_speed(&self, duty: f64) -> f64 {
        let (m, b) = if duty >= 0.0 {
            (self.m_pos, self.b_pos)
        } else {
            (self.m_neg, self.b_neg)
        };
        let d = duty.abs().min(1.0);
        if d <= b {
            return 0.0;
        }
        let u = (d - b) / (1.0 - b);
        let linear = (d - b) / m;
        duty.signum() * linear * (1.0 + self.curvature * (std::f64::consts::PI * u).sin())
    }
}

/// How the floor lets the wheels slip.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Floor {
    /// Fraction of the wheels' forward travel lost, 0…1.
    pub forward_slip: f64,
    /// Fraction of the wheels' turning lost (the tyres scrub sideways when turning), 0…1.
    pub turn_slip: f64,
    /// Relative standard deviation of both slips from step to step.
    pub slip_noise: f64,
}

impl Default for Floor {
    fn default() -> Self {
        Floor::carpet()
    }
}

impl Floor {
    /// A grippy floor: the wheels barely slip.
    pub fn carpet() -> Self {
        Floor {
            forward_slip: 0.005,
            turn_slip: 0.02,
            slip_noise: 0.2,
        }
    }

    /// A slippery floor (polished concrete, the seed report's Table II experiments).
    pub fn slippery() -> Self {
        Floor {
            forward_slip: 0.03,
            turn_slip: 0.12,
            slip_noise: 0.3,
        }
    }
}

/// The IMU's errors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImuParams {
    /// Constant gyro bias, rad/s.
    pub gyro_bias_radps: f64,
    /// Gyro white noise per sample, rad/s.
    pub gyro_noise_radps: f64,
    /// Share of the gyro bias the IMU's own fusion leaves in its yaw (it integrates the gyro;
    /// without a magnetometer fix the bias drifts the yaw).
    pub yaw_bias_fraction: f64,
}

impl Default for ImuParams {
    fn default() -> Self {
        ImuParams {
            gyro_bias_radps: 0.003,
            gyro_noise_radps: 0.01,
            yaw_bias_fraction: 0.5,
        }
    }
}

impl MotorParams {
    /// Slopes 1e-4…1 duty per rad/s, dead bands 0…0.9 duty, a time constant 1 ms…10 s, and
    /// curvature and load noise 0…1.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("m_pos", self.m_pos, 1e-4, 1.0)?;
        check("b_pos", self.b_pos, 0.0, 0.9)?;
        check("m_neg", self.m_neg, 1e-4, 1.0)?;
        check("b_neg", self.b_neg, 0.0, 0.9)?;
        check("time_constant_s", self.time_constant_s, 0.001, 10.0)?;
        check("curvature", self.curvature, 0.0, 1.0)?;
        check("load_noise", self.load_noise, 0.0, 1.0)
    }
}

impl Floor {
    /// Slips 0…0.9 (a floor that takes all of the wheels' travel is no floor) and their noise
    /// 0…1.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("forward_slip", self.forward_slip, 0.0, 0.9)?;
        check("turn_slip", self.turn_slip, 0.0, 0.9)?;
        check("slip_noise", self.slip_noise, 0.0, 1.0)
    }
}

impl ImuParams {
    /// A gyro bias of ±1 rad/s, noise 0…1 rad/s, a yaw bias share 0…1.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("gyro_bias_radps", self.gyro_bias_radps, -1.0, 1.0)?;
        check("gyro_noise_radps", self.gyro_noise_radps, 0.0, 1.0)?;
        check("yaw_bias_fraction", self.yaw_bias_fraction, 0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_motor_does_not_turn_inside_its_deadband_and_follows_the_line_beyond() {
        let m = MotorParams {
            curvature: 0.0,
            ..Default::default()
        };
        assert_eq!(m.steady_speed(0.05), 0.0);
        assert!((m.steady_speed(0.53) - 10.0).abs() < 1e-9);
        assert!((m.steady_speed(-0.545) + 10.0).abs() < 1e-9);
        assert_eq!(m.steady_speed(2.0), m.steady_speed(1.0));
    }

    #[test]
    fn the_bend_keeps_the_curve_within_its_fraction_of_the_line() {
        let m = MotorParams::default();
        for k in 9..=100 {
            let d = k as f64 / 100.0;
            let linear = (d - m.b_pos) / m.m_pos;
            let s = m.steady_speed(d);
            assert!(s >= linear && s <= linear * (1.0 + m.curvature) + 1e-12);
        }
    }
}
