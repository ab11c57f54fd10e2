//! The measures of a speed step response: when the step was commanded, where the measured speed
//! settled, its rise time, delay, overshoot, settling time and steady-state error. One analysis
//! for `botlab step-response` and the dashboard's step (which posts its recording to the
//! server), so that both say the same of the same samples.
//!
//! The step is found in the command: it starts at the first sample commanding 5 % of the target
//! and lasts while the command stays above half of it. The final value is the mean measured
//! speed over the step's last quarter; rise time (10 → 90 %), overshoot and the settling band
//! are relative to it, as in the textbook definitions, so a controller with a steady-state
//! error still has a rise time and an overshoot of its own.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Parameters of [`analyze_step`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StepAnalysisConfig {
    /// The settling band, as a fraction of the final value.
    pub band_fraction: f64,
    /// A response counts as settled only if it then stays in the band this long before the
    /// step ends, seconds (0: in the band at the step's last sample).
    pub settled_for_s: f64,
}

impl Default for StepAnalysisConfig {
    fn default() -> Self {
        Self {
            band_fraction: 0.05,
            settled_for_s: 0.0,
        }
    }
}

/// What a step response measures. Speeds are in the samples' unit (m/s for the robot's).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepMetrics {
    /// When the step was commanded, s (the samples' clock).
    pub onset_s: f64,
    /// The mean measured speed over the step's last quarter.
    pub final_mps: f64,
    /// From 10 % to 90 % of the final value, s.
    pub rise_time_s: f64,
    /// From the onset to 10 % of the final value, s.
    pub delay_s: f64,
    /// The peak above the final value, % of it (0 when there is none).
    pub overshoot_pct: f64,
    /// The highest measured speed during the step.
    pub peak_mps: f64,
    /// From the onset to the last time outside the band, s; `None` when the response never
    /// settled (for long enough).
    pub settling_time_s: Option<f64>,
    /// The target less the final value.
    pub steady_state_error_mps: f64,
}

/// Why a recording has no step response to measure. Stable codes for the API:
/// [`StepError::code`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum StepError {
    /// The target is not a positive, finite speed.
    #[error("the step's target must be a positive, finite speed")]
    BadTarget,
    /// The time, command and measurement columns differ in length.
    #[error("the time, command and measurement columns differ in length")]
    LengthsDiffer,
    /// A sample is not a finite number.
    #[error("sample {0} is not a finite number")]
    NotFinite(usize),
    /// No sample commands the step.
    #[error("the recording has no step in the command")]
    NoStep,
    /// The step has fewer than 8 samples after its first, or takes no time.
    #[error("the step is too short to measure")]
    TooShort,
    /// The measured speed at the step's end is not forward.
    #[error("the robot did not move forward")]
    DidNotMove,
    /// The measured speed never came within 90 % of its final value.
    #[error("the speed never reached 90 % of its final value")]
    NeverRose,
}

impl StepError {
    /// A stable machine-readable code.
    pub fn code(&self) -> &'static str {
        match self {
            StepError::BadTarget => "bad_target",
            StepError::LengthsDiffer => "lengths_differ",
            StepError::NotFinite(_) => "not_finite",
            StepError::NoStep => "no_step",
            StepError::TooShort => "step_too_short",
            StepError::DidNotMove => "did_not_move",
            StepError::NeverRose => "never_rose",
        }
    }

    /// Whether the samples themselves are malformed, rather than a response that cannot be
    /// measured.
    pub fn is_malformed(&self) -> bool {
        matches!(
            self,
            StepError::BadTarget | StepError::LengthsDiffer | StepError::NotFinite(_)
        )
    }
}

/// Measures the response of `measured` to the step of height `target` in `commanded`, sampled
/// at times `t_s` (increasing).
pub fn analyze_step(
    t_s: &[f64],
    commanded: &[f64],
    measured: &[f64],
    target: f64,
    config: &StepAnalysisConfig,
) -> Result<StepMetrics, StepError> {
    if !(target.is_finite() && target > 0.0) {
        return Err(StepError::BadTarget);
    }
    let n = t_s.len();
    if commanded.len() != n || measured.len() != n {
        return Err(StepError::LengthsDiffer);
    }
    if let Some(i) = (0..n)
        .find(|&i| !(t_s[i].is_finite() && commanded[i].is_finite() && measured[i].is_finite()))
    {
        return Err(StepError::NotFinite(i));
    }
    let onset = commanded
        .iter()
        .position(|&c| c >= 0.05 * target)
        .ok_or(StepError::NoStep)?;
    let end = onset
        + commanded[onset..]
            .iter()
            .take_while(|&&c| c >= 0.5 * target)
            .count()
            .saturating_sub(1);
    let step_s = t_s[end] - t_s[onset];
    if end - onset < 8 || step_s <= 0.0 {
        return Err(StepError::TooShort);
    }
    let tail_from_s = t_s[onset] + 0.75 * step_s;
    let tail: Vec<f64> = (onset..=end)
        .filter(|&i| t_s[i] >= tail_from_s)
        .map(|i| measured[i])
        .collect();
    let final_value = tail.iter().sum::<f64>() / tail.len().max(1) as f64;
    if final_value <= 0.0 {
        return Err(StepError::DidNotMove);
    }
    let during = onset..=end;
    let first_at = |fraction: f64| {
        during
            .clone()
            .find(|&i| measured[i] >= fraction * final_value)
            .map(|i| t_s[i])
    };
    let (t10, t90) = (first_at(0.1), first_at(0.9));
    let (Some(t10), Some(t90)) = (t10, t90) else {
        return Err(StepError::NeverRose);
    };
    let peak = during
        .clone()
        .map(|i| measured[i])
        .fold(f64::NEG_INFINITY, f64::max);
    let band = config.band_fraction * final_value;
    let last_outside = during
        .clone()
        .rev()
        .find(|&i| (measured[i] - final_value).abs() > band);
    let settled_at_s = match last_outside {
        None => Some(t_s[onset]),
        Some(i) if i < end => Some(t_s[i + 1]),
        Some(_) => None,
    };
    let settling_time_s = settled_at_s
        .filter(|&at| t_s[end] - at >= config.settled_for_s)
        .map(|at| at - t_s[onset]);
    Ok(StepMetrics {
        onset_s: t_s[onset],
        final_mps: final_value,
        rise_time_s: t90 - t10,
        delay_s: t10 - t_s[onset],
        overshoot_pct: (100.0 * (peak - final_value) / final_value).max(0.0),
        peak_mps: peak,
        settling_time_s,
        steady_state_error_mps: target - final_value,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1.0 / 220.0;

    /// A step of `target` from 0.1 s to 2.1 s through `response(time since the step)`, then
    /// zero, sampled at 220 Hz to 2.6 s.
    fn record(target: f64, response: impl Fn(f64) -> f64) -> [Vec<f64>; 3] {
        let (mut t, mut cmd, mut measured) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..(2.6 / DT) as usize {
            let ti = i as f64 * DT;
            let on = (0.1..2.1).contains(&ti);
            t.push(ti);
            cmd.push(if on { target } else { 0.0 });
            measured.push(if on { target * response(ti - 0.1) } else { 0.0 });
        }
        [t, cmd, measured]
    }

    fn analyze(r: &[Vec<f64>; 3], target: f64) -> Result<StepMetrics, StepError> {
        analyze_step(&r[0], &r[1], &r[2], target, &StepAnalysisConfig::default())
    }

    #[test]
    fn a_first_order_response_rises_in_tau_ln_9_without_overshoot() {
        let tau = 0.05;
        let m = analyze(&record(0.3, |t| 1.0 - (-t / tau).exp()), 0.3).expect("measured");
        assert!((m.rise_time_s - tau * 9f64.ln()).abs() < 2.0 * DT, "{m:?}");
        assert!(m.overshoot_pct < 1e-6, "{m:?}");
        assert!((m.final_mps - 0.3).abs() < 1e-6, "{m:?}");
        assert!(m.steady_state_error_mps.abs() < 1e-6, "{m:?}");
        // The 5 % band is reached after τ·ln 20.
        let settling = m.settling_time_s.expect("settled");
        assert!((settling - tau * 20f64.ln()).abs() < 2.0 * DT, "{m:?}");
        assert!((m.onset_s - 0.1).abs() < DT, "{m:?}");
    }

    #[test]
    fn an_underdamped_response_overshoots_by_exp_of_minus_zeta_pi_over_its_damped_share() {
        let (zeta, wn) = (0.3f64, 30.0f64);
        let damped = (1.0 - zeta * zeta).sqrt();
        let response = |t: f64| {
            1.0 - (-zeta * wn * t).exp()
                * ((wn * damped * t).cos() + zeta / damped * (wn * damped * t).sin())
        };
        let m = analyze(&record(0.3, response), 0.3).expect("measured");
        let expected = 100.0 * (-zeta * std::f64::consts::PI / damped).exp();
        assert!(
            (m.overshoot_pct - expected).abs() < 1.0,
            "{m:?} vs {expected}"
        );
        assert!(m.peak_mps > 0.3, "{m:?}");
    }

    #[test]
    fn rise_and_overshoot_are_relative_to_where_the_speed_settles_not_the_target() {
        // A feed-forward that reaches only 80 % of the target, with a 10 % bump above that.
        let response =
            |t: f64| 0.8 * (1.0 - (-t / 0.05).exp()) + 0.08 * (-((t - 0.2) / 0.05).powi(2)).exp();
        let m = analyze(&record(0.5, response), 0.5).expect("measured");
        assert!((m.final_mps - 0.4).abs() < 1e-3, "{m:?}");
        assert!((m.steady_state_error_mps - 0.1).abs() < 1e-3, "{m:?}");
        assert!(m.overshoot_pct > 5.0, "{m:?}");
    }

    #[test]
    fn a_response_that_must_stay_settled_longer_than_the_step_has_not_settled() {
        let r = record(0.3, |t| 1.0 - (-t / 0.05).exp());
        let strict = StepAnalysisConfig {
            band_fraction: 0.02,
            settled_for_s: 5.0,
        };
        let m = analyze_step(&r[0], &r[1], &r[2], 0.3, &strict).expect("measured");
        assert_eq!(m.settling_time_s, None);
        // A response still ringing at the step's end has not settled either.
        let ringing = record(0.3, |t| 1.0 + 0.2 * (40.0 * t).sin());
        let m = analyze(&ringing, 0.3).expect("measured");
        assert_eq!(m.settling_time_s, None, "{m:?}");
    }

    #[test]
    fn says_why_when_there_is_nothing_to_measure() {
        let flat = record(0.3, |_| 0.0);
        let no_command = [flat[0].clone(), vec![0.0; flat[0].len()], flat[2].clone()];
        assert_eq!(analyze(&no_command, 0.3), Err(StepError::NoStep));
        assert_eq!(analyze(&flat, 0.3), Err(StepError::DidNotMove));
        let backwards = record(0.3, |_| -1.0);
        assert_eq!(analyze(&backwards, 0.3), Err(StepError::DidNotMove));
        let short: [Vec<f64>; 3] = std::array::from_fn(|k| flat[k][..25].to_vec());
        assert_eq!(analyze(&short, 0.3), Err(StepError::TooShort));
    }

    #[test]
    fn malformed_samples_are_refused_by_what_is_wrong() {
        let mut r = record(0.3, |t| 1.0 - (-t / 0.05).exp());
        assert_eq!(analyze(&r, 0.0), Err(StepError::BadTarget));
        assert_eq!(analyze(&r, f64::NAN), Err(StepError::BadTarget));
        r[2][40] = f64::INFINITY;
        assert_eq!(analyze(&r, 0.3), Err(StepError::NotFinite(40)));
        r[2].pop();
        assert_eq!(analyze(&r, 0.3), Err(StepError::LengthsDiffer));
        assert!(StepError::LengthsDiffer.is_malformed() && !StepError::NoStep.is_malformed());
    }
}
