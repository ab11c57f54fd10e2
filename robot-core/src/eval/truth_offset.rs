//! Where the ground truth's tracked point sits on the robot. A motion-capture body is tracked
//! at the centre of its markers, which need not be the robot's centre of rotation, where the
//! odometry and SLAM put the robot; every turn then moves the truth sideways while SLAM's pose
//! turns on the spot, and that lever arm shows up as SLAM error. The offset follows from the
//! truth and the odometry alone: over each turn, the odometry's motion equals the truth's
//! motion carried to the centre of rotation.

use crate::geometry::{Point2, Pose2};
use crate::scan::{pose_at, StampedPose};
use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

/// The fitted offset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TruthOffset {
    /// The robot's centre of rotation in the truth's frame, metres: the truth moved by it is
    /// the pose SLAM estimates.
    pub offset_m: Point2,
    /// The odometry's distance scale against the truth's (1 is exact).
    pub odometry_scale: f64,
    /// Turning steps fitted.
    pub turns: usize,
}

/// Steps over which the truth turns less than this say nothing about the offset, radians.
const MIN_TURN_RAD: f64 = 0.05;
/// Fewer turning steps than this give no fit.
const MIN_TURNS: usize = 10;

/// Fits the offset over steps of `step_us` across the time both time-sorted trajectories
/// cover: for each step, `scale · t_odometry = t_truth + (R_truth − I) · offset`,
/// solved by least squares for the offset and the scale. `None` when the robot never turns
/// enough, or the fit is degenerate.
pub fn fit_truth_offset(
    truth: &[StampedPose],
    odometry: &[StampedPose],
    step_us: i64,
) -> Option<TruthOffset> {
    let start = truth.first()?.time_us.max(odometry.first()?.time_us);
    let end = truth.last()?.time_us.min(odometry.last()?.time_us);
    // Normal equations of the 3 unknowns (offset x, offset y, scale).
    let (mut ata, mut atb) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
    let mut turns = 0;
    let mut a_us = start;
    while step_us > 0 && a_us + step_us <= end {
        let b_us = a_us + step_us;
        let relative = |track: &[StampedPose]| -> Option<Pose2> {
            Some(pose_at(track, a_us)?.between(pose_at(track, b_us)?))
        };
        // Straight steps tell the scale, turning ones the offset.
        if let (Some(t), Some(o)) = (relative(truth), relative(odometry)) {
            let (s, c) = t.theta.sin_cos();
            let rows = [
                (Vector3::new(c - 1.0, -s, -o.x), -t.x),
                (Vector3::new(s, c - 1.0, -o.y), -t.y),
            ];
            for (row, rhs) in rows {
                ata += row * row.transpose();
                atb += row * rhs;
            }
            turns += usize::from(t.theta.abs() >= MIN_TURN_RAD);
        }
        a_us = b_us;
    }
    if turns < MIN_TURNS {
        return None;
    }
    let [x, y, scale] = solve3(&ata, &atb)?.into();
    Some(TruthOffset {
        offset_m: Point2::new(x, y),
        odometry_scale: scale,
        turns,
    })
}

/// `a · x = b`; `None` when `a` is (nearly) singular.
fn solve3(a: &Matrix3<f64>, b: &Vector3<f64>) -> Option<Vector3<f64>> {
    let scale = a.amax();
    let d = a.determinant();
    if !d.is_finite() || d.abs() <= 1e-12 * scale.powi(3) {
        return None;
    }
    a.try_inverse().map(|inverse| inverse * b)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A robot that drives and turns in place, its odometry exact at the centre of rotation
    /// and 3 % long, the truth tracked at `marker` in the robot frame.
    fn drive(marker: Point2) -> (Vec<StampedPose>, Vec<StampedPose>) {
        let (mut truth, mut odometry) = (Vec::new(), Vec::new());
        let mut centre = Pose2::new(1.0, 2.0, 0.3);
        let mut odom = Pose2::default();
        for k in 0..400 {
            let time_us = k * 50_000;
            truth.push(StampedPose {
                time_us,
                pose: centre.compose(Pose2::new(marker.x, marker.y, 0.0)),
            });
            odometry.push(StampedPose {
                time_us,
                pose: odom,
            });
            let step = if (k / 40) % 2 == 0 {
                Pose2::new(0.02, 0.0, 0.0)
            } else {
                Pose2::new(0.002, 0.0, 0.08)
            };
            centre = centre.compose(step);
            odom = odom.compose(Pose2::new(step.x * 1.03, step.y, step.theta));
        }
        (truth, odometry)
    }

    #[test]
    fn the_marker_offset_and_the_odometry_scale_are_recovered() {
        let marker = Point2::new(-0.03, 0.015);
        let (truth, odometry) = drive(marker);
        let fit = fit_truth_offset(&truth, &odometry, 200_000).expect("the robot turns");
        // The centre of rotation, seen from the marker, is the marker's offset reversed.
        assert!(
            fit.offset_m.distance_to(Point2::new(0.03, -0.015)) < 1e-6,
            "{fit:?}"
        );
        assert!((fit.odometry_scale - 1.0 / 1.03).abs() < 1e-6, "{fit:?}");
        let moved = truth[123]
            .pose
            .compose(Pose2::new(fit.offset_m.x, fit.offset_m.y, 0.0));
        let centre = truth[123]
            .pose
            .compose(Pose2::new(-marker.x, -marker.y, 0.0));
        assert!(moved.position().distance_to(centre.position()) < 1e-6);
    }

    #[test]
    fn a_robot_that_never_turns_gives_no_fit() {
        let line: Vec<StampedPose> = (0..100)
            .map(|k| StampedPose {
                time_us: k * 50_000,
                pose: Pose2::new(0.01 * k as f64, 0.0, 0.0),
            })
            .collect();
        assert_eq!(fit_truth_offset(&line, &line, 200_000), None);
        assert_eq!(fit_truth_offset(&line, &line, 0), None);
        assert_eq!(fit_truth_offset(&[], &line, 200_000), None);
    }
}
