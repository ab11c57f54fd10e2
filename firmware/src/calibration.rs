//! Motor calibration: the feed-forward lines `pwm = slope · speed + intercept` per wheel and
//! direction, fitted by least squares from a duty sweep, with the checks that catch a bad sweep.

use crate::bounds::{check, OutOfRange};
use crate::protocol::Line;
use libm::fabsf;

impl Line {
    /// What a DC motor's line can be: more duty, more speed; a little static friction, never
    /// more than half the duty. Checked on a fit and on a calibration the Pi sends.
    pub fn is_plausible(&self) -> bool {
        self.slope.is_finite()
            && self.slope > 0.0
            && self.intercept.is_finite()
            && self.intercept > -0.05
            && self.intercept < 0.5
    }
}

/// One sweep step: the duty applied and the wheel speed it settled at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepPoint {
    /// Duty, −1…1.
    pub duty: f32,
    /// Measured wheel speed, rad/s, in the wheel's own sense.
    pub speed_radps: f32,
}

/// The feed-forward of one wheel: a line for each direction.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct WheelCalibration {
    /// For positive speeds: duty = slope · speed + intercept.
    pub positive: Line,
    /// For negative speeds: |duty| = slope · |speed| + intercept.
    pub negative: Line,
}

impl WheelCalibration {
    /// Uncalibrated (all zero), or plausible lines: slope 1e-6…10 duty per rad/s, intercept
    /// −0.05…0.5 duty (see [`Line::is_plausible`]).
    pub fn validate(&self) -> Result<(), OutOfRange> {
        if *self == WheelCalibration::default() {
            return Ok(());
        }
        for (line, name) in [(self.positive, "positive"), (self.negative, "negative")] {
            check("slope", f64::from(line.slope), 1e-6, 10.0).map_err(|e| e.within(name))?;
            check("intercept", f64::from(line.intercept), -0.05, 0.5)
                .map_err(|e| e.within(name))?;
        }
        Ok(())
    }

    /// The duty that gives `speed_radps` (0 at rest, so a stopped robot draws no current).
    pub fn duty_for(&self, speed_radps: f32) -> f32 {
        if speed_radps > 0.0 {
            self.positive.slope * speed_radps + self.positive.intercept
        } else if speed_radps < 0.0 {
            -(self.negative.slope * -speed_radps + self.negative.intercept)
        } else {
            0.0
        }
    }
}

/// Why a sweep could not be turned into a calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CalibrationError {
    /// Fewer moving points than a line needs in one direction.
    TooFewPoints {
        /// Direction: +1 forward, −1 backward.
        direction: i8,
        /// Points where the wheel moved.
        moving: usize,
    },
    /// The wheel turned against the duty: motor or encoder wired backwards.
    Reversed {
        /// Direction: +1 forward, −1 backward.
        direction: i8,
    },
    /// The points are not on a line (r² below the minimum).
    PoorFit {
        /// Direction: +1 forward, −1 backward.
        direction: i8,
        /// The fit's coefficient of determination.
        r_squared: f32,
    },
    /// Slope or intercept outside what a DC motor can have.
    Implausible {
        /// Direction: +1 forward, −1 backward.
        direction: i8,
        /// The fitted line.
        line: Line,
    },
}

impl core::fmt::Display for CalibrationError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let dir = |d: &i8| if *d > 0 { "forward" } else { "backward" };
        match self {
            CalibrationError::TooFewPoints { direction, moving } => write!(
                f,
                "{}: the wheel moved at only {moving} duty steps",
                dir(direction)
            ),
            CalibrationError::Reversed { direction } => write!(
                f,
                "{}: the wheel turns against the duty (motor or encoder wired backwards)",
                dir(direction)
            ),
            CalibrationError::PoorFit {
                direction,
                r_squared,
            } => write!(
                f,
                "{}: speeds are not linear in duty (r² = {r_squared:.3})",
                dir(direction)
            ),
            CalibrationError::Implausible { direction, line } => write!(
                f,
                "{}: implausible line slope {} intercept {}",
                dir(direction),
                line.slope,
                line.intercept
            ),
        }
    }
}

impl core::error::Error for CalibrationError {}

/// Sweep fitting settings.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct FitConfig {
    /// Points slower than this are in the deadband and left out of the fit, rad/s.
    pub min_speed_radps: f32,
    /// Fewest moving points per direction.
    pub min_points: usize,
    /// Lowest acceptable r².
    pub min_r_squared: f32,
}

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig {
            min_speed_radps: 0.5,
            min_points: 4,
            min_r_squared: 0.98,
        }
    }
}

/// Fits both directions of one wheel from its sweep.
pub fn fit_wheel(
    points: &[SweepPoint],
    config: &FitConfig,
) -> Result<WheelCalibration, CalibrationError> {
    Ok(WheelCalibration {
        positive: fit_direction(points, 1, config)?,
        negative: fit_direction(points, -1, config)?,
    })
}

fn fit_direction(
    points: &[SweepPoint],
    direction: i8,
    config: &FitConfig,
) -> Result<Line, CalibrationError> {
    let sign = direction as f32;
    let (mut n, mut sx, mut sy, mut sxx, mut sxy, mut syy) =
        (0usize, 0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut reversed = 0usize;
    for p in points
        .iter()
        .filter(|p| p.duty * sign > 0.0 && p.duty.is_finite() && p.speed_radps.is_finite())
    {
        let speed = p.speed_radps * sign;
        if speed <= -config.min_speed_radps {
            reversed += 1;
            continue;
        }
        if speed < config.min_speed_radps {
            continue;
        }
        let (x, y) = (f64::from(speed), f64::from(fabsf(p.duty)));
        n += 1;
        sx += x;
        sy += y;
        sxx += x * x;
        sxy += x * y;
        syy += y * y;
    }
    if reversed > n {
        return Err(CalibrationError::Reversed { direction });
    }
    if n < config.min_points.max(2) {
        return Err(CalibrationError::TooFewPoints {
            direction,
            moving: n,
        });
    }
    let nf = n as f64;
    let var_x = sxx - sx * sx / nf;
    let var_y = syy - sy * sy / nf;
    let cov = sxy - sx * sy / nf;
    if var_x <= 0.0 {
        return Err(CalibrationError::TooFewPoints {
            direction,
            moving: 1,
        });
    }
    let slope = cov / var_x;
    let intercept = (sy - slope * sx) / nf;
    let r_squared = if var_y > 0.0 {
        (cov * cov / (var_x * var_y)) as f32
    } else {
        1.0
    };
    let line = Line {
        slope: slope as f32,
        intercept: intercept as f32,
    };
    if r_squared < config.min_r_squared {
        return Err(CalibrationError::PoorFit {
            direction,
            r_squared,
        });
    }
    // A DC motor: more duty, more speed; a little static friction, never more than half duty.
    if !(line.slope > 0.0
        && line.slope.is_finite()
        && line.intercept > -0.05
        && line.intercept < 0.5)
    {
        return Err(CalibrationError::Implausible { direction, line });
    }
    Ok(line)
}

/// Mean and sample variance of a value over repeated calibration runs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct MeanVariance {
    /// Mean.
    pub mean: f32,
    /// Sample variance (n − 1); 0 for one run.
    pub variance: f32,
}

impl MeanVariance {
    /// Statistics of `values`.
    pub fn of(values: impl Iterator<Item = f32> + Clone) -> Self {
        let (n, sum) = values
            .clone()
            .fold((0usize, 0.0f64), |(n, s), v| (n + 1, s + f64::from(v)));
        if n == 0 {
            return MeanVariance::default();
        }
        let mean = sum / n as f64;
        let ss: f64 = values
            .map(|v| (f64::from(v) - mean) * (f64::from(v) - mean))
            .sum();
        MeanVariance {
            mean: mean as f32,
            variance: if n > 1 {
                (ss / (n as f64 - 1.0)) as f32
            } else {
                0.0
            },
        }
    }
}

/// The Table I summary of one wheel over runs: m_p, b_p, m_n, b_n.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct WheelStats {
    /// Forward slope.
    pub m_p: MeanVariance,
    /// Forward intercept.
    pub b_p: MeanVariance,
    /// Backward slope.
    pub m_n: MeanVariance,
    /// Backward intercept.
    pub b_n: MeanVariance,
}

impl WheelStats {
    /// Statistics over runs of one wheel's calibration.
    pub fn of(runs: &[WheelCalibration]) -> Self {
        WheelStats {
            m_p: MeanVariance::of(runs.iter().map(|r| r.positive.slope)),
            b_p: MeanVariance::of(runs.iter().map(|r| r.positive.intercept)),
            m_n: MeanVariance::of(runs.iter().map(|r| r.negative.slope)),
            b_n: MeanVariance::of(runs.iter().map(|r| r.negative.intercept)),
        }
    }
}

/// The stock firmware's sweep: 21 duty steps each way, 0 to ±1 (a step of 0.05).
pub fn sweep_duties() -> impl Iterator<Item = f32> {
    (0..=20)
        .map(|i| i as f32 * 0.05)
        .chain((0..=20).map(|i| -(i as f32) * 0.05))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A motor with a deadband: speed = (|duty| − b) / m beyond it.
    fn sweep(m: f32, b: f32, noise: impl Fn(usize) -> f32) -> [SweepPoint; 42] {
        let mut out = [SweepPoint {
            duty: 0.0,
            speed_radps: 0.0,
        }; 42];
        for (i, duty) in sweep_duties().enumerate() {
            let speed = ((duty.abs() - b) / m).max(0.0) * duty.signum();
            out[i] = SweepPoint {
                duty,
                speed_radps: if duty == 0.0 { 0.0 } else { speed + noise(i) },
            };
        }
        out
    }

    #[test]
    fn a_clean_sweep_recovers_the_motor_line_exactly() {
        let fit = fit_wheel(&sweep(0.05, 0.1, |_| 0.0), &FitConfig::default()).expect("fits");
        assert!((fit.positive.slope - 0.05).abs() < 1e-5, "{fit:?}");
        assert!((fit.positive.intercept - 0.1).abs() < 1e-5);
        assert!((fit.negative.slope - 0.05).abs() < 1e-5);
        assert!((fit.duty_for(10.0) - 0.6).abs() < 1e-4);
        assert!((fit.duty_for(-10.0) + 0.6).abs() < 1e-4);
        assert_eq!(fit.duty_for(0.0), 0.0);
    }

    #[test]
    fn a_noisy_sweep_stays_within_a_few_percent() {
        let noise = |i: usize| if i % 2 == 0 { 0.1 } else { -0.1 };
        let fit = fit_wheel(&sweep(0.05, 0.1, noise), &FitConfig::default()).expect("fits");
        assert!((fit.positive.slope / 0.05 - 1.0).abs() < 0.03, "{fit:?}");
    }

    #[test]
    fn a_reversed_wheel_is_reported() {
        let mut points = sweep(0.05, 0.1, |_| 0.0);
        points
            .iter_mut()
            .for_each(|p| p.speed_radps = -p.speed_radps);
        assert_eq!(
            fit_wheel(&points, &FitConfig::default()),
            Err(CalibrationError::Reversed { direction: 1 })
        );
    }

    #[test]
    fn a_stalled_wheel_has_too_few_points() {
        let points = sweep(0.05, 0.1, |_| 0.0).map(|p| SweepPoint {
            speed_radps: 0.0,
            ..p
        });
        assert!(matches!(
            fit_wheel(&points, &FitConfig::default()),
            Err(CalibrationError::TooFewPoints {
                direction: 1,
                moving: 0
            })
        ));
    }

    #[test]
    fn scattered_speeds_are_a_poor_fit() {
        let noise = |i: usize| if i % 3 == 0 { 6.0 } else { -3.0 };
        assert!(matches!(
            fit_wheel(&sweep(0.05, 0.1, noise), &FitConfig::default()),
            Err(CalibrationError::PoorFit { .. })
        ));
    }

    #[test]
    fn mean_and_sample_variance_over_runs() {
        let s = MeanVariance::of([1.0f32, 2.0, 3.0].into_iter());
        assert!((s.mean - 2.0).abs() < 1e-6 && (s.variance - 1.0).abs() < 1e-6);
        assert_eq!(MeanVariance::of([5.0f32].into_iter()).variance, 0.0);
        assert_eq!(
            MeanVariance::of(core::iter::empty()),
            MeanVariance::default()
        );
    }
}
