//! The error of an estimated trajectory against ground truth interpolated to its timestamps
//! (the BotLab report's Table VIII).

use crate::geometry::wrap_angle;
use crate::scan::{pose_at, StampedPose};
use serde::Serialize;

/// RMS and standard deviation of the errors in x and y, and the RMS heading error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrajectoryError {
    /// Estimates with a ground-truth pose to compare with.
    pub compared: usize,
    /// RMS error in x, metres.
    pub rms_x_m: f64,
    /// RMS error in y, metres.
    pub rms_y_m: f64,
    /// RMS position error, metres.
    pub rms_pos_m: f64,
    /// Standard deviation of the x error, metres.
    pub std_x_m: f64,
    /// Standard deviation of the y error, metres.
    pub std_y_m: f64,
    /// RMS heading error, radians.
    pub rms_theta_rad: f64,
    /// Largest position error, metres.
    pub max_pos_m: f64,
}

/// Compares `estimates` with `truth` (time-sorted); estimates outside the truth's time span are
/// left out. `None` when nothing could be compared.
pub fn trajectory_error(
    estimates: &[StampedPose],
    truth: &[StampedPose],
) -> Option<TrajectoryError> {
    let errors: Vec<(f64, f64, f64)> = estimates
        .iter()
        .filter_map(|e| {
            let t = pose_at(truth, e.time_us)?;
            Some((
                e.pose.x - t.x,
                e.pose.y - t.y,
                wrap_angle(e.pose.theta - t.theta),
            ))
        })
        .collect();
    if errors.is_empty() {
        return None;
    }
    let n = errors.len() as f64;
    let rms = |f: &dyn Fn(&(f64, f64, f64)) -> f64| {
        (errors.iter().map(|e| f(e).powi(2)).sum::<f64>() / n).sqrt()
    };
    let std = |f: &dyn Fn(&(f64, f64, f64)) -> f64| {
        let mean = errors.iter().map(f).sum::<f64>() / n;
        (errors.iter().map(|e| (f(e) - mean).powi(2)).sum::<f64>() / n).sqrt()
    };
    Some(TrajectoryError {
        compared: errors.len(),
        rms_x_m: rms(&|e| e.0),
        rms_y_m: rms(&|e| e.1),
        rms_pos_m: rms(&|e| e.0.hypot(e.1)),
        std_x_m: std(&|e| e.0),
        std_y_m: std(&|e| e.1),
        rms_theta_rad: rms(&|e| e.2),
        max_pos_m: errors.iter().map(|e| e.0.hypot(e.1)).fold(0.0, f64::max),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::stamped_at as at;

    #[test]
    fn constant_offset_has_rms_but_no_spread() {
        let truth = [at(0, 0.0, 0.0, 0.0), at(100, 1.0, 0.0, 0.0)];
        let estimates = [
            at(0, 0.03, -0.04, 0.1),
            at(50, 0.53, -0.04, 0.1),
            at(200, 9.0, 9.0, 0.0),
        ];
        let e = trajectory_error(&estimates, &truth).expect("overlap");
        assert_eq!(e.compared, 2);
        assert!((e.rms_x_m - 0.03).abs() < 1e-12 && (e.rms_y_m - 0.04).abs() < 1e-12);
        assert!((e.rms_pos_m - 0.05).abs() < 1e-12);
        assert!(e.std_x_m < 1e-12 && e.std_y_m < 1e-12);
        assert!((e.rms_theta_rad - 0.1).abs() < 1e-12);
        assert_eq!(trajectory_error(&estimates[2..], &truth), None);
    }
}
