//! Lidar scans in the robot frame, and poses stamped with time.

use crate::geometry::Pose2;
use serde::{Deserialize, Serialize};

/// One lidar return.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Beam {
    /// Measured range, metres; 0 or anything ≥ the scan's `max_range_m` means no return.
    pub range_m: f32,
    /// Direction in the robot frame, radians, counter-clockwise from +x (forward).
    pub angle_rad: f32,
    /// When the beam was measured, µs (same clock as the poses).
    pub time_us: i64,
}

/// One rotation of the lidar.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LidarScan {
    /// The scan's own timestamp, µs (usually its first or last beam).
    pub time_us: i64,
    /// The beams, in the order measured.
    pub beams: Vec<Beam>,
    /// Ranges at or beyond this are "no return", metres.
    pub max_range_m: f32,
}

impl LidarScan {
    /// Whether a beam measured an obstacle (not a no-return or max-range reading).
    pub fn is_return(&self, beam: &Beam) -> bool {
        beam.range_m.is_finite() && beam.range_m > 0.0 && beam.range_m < self.max_range_m
    }

    /// Time of the first and the last beam (the scan's own time when it has none), µs.
    pub fn time_span_us(&self) -> (i64, i64) {
        let first = self.beams.iter().map(|b| b.time_us).min();
        let last = self.beams.iter().map(|b| b.time_us).max();
        (first.unwrap_or(self.time_us), last.unwrap_or(self.time_us))
    }
}

/// A pose at a time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StampedPose {
    /// µs.
    pub time_us: i64,
    /// The pose.
    pub pose: Pose2,
}

/// Interpolates between two stamped poses (linear in x, y; shortest way round in heading),
/// clamped to the interval.
pub fn interpolate(a: &StampedPose, b: &StampedPose, time_us: i64) -> Pose2 {
    if b.time_us <= a.time_us {
        return b.pose;
    }
    // In i128: log stamps can be anything, and their differences must not overflow.
    let span = i128::from(b.time_us) - i128::from(a.time_us);
    let t = ((i128::from(time_us) - i128::from(a.time_us)) as f64 / span as f64).clamp(0.0, 1.0);
    let dtheta = crate::geometry::wrap_angle(b.pose.theta - a.pose.theta);
    Pose2::new(
        a.pose.x + t * (b.pose.x - a.pose.x),
        a.pose.y + t * (b.pose.y - a.pose.y),
        a.pose.theta + t * dtheta,
    )
}

/// The pose at `time_us` in a time-sorted trajectory, interpolated between its neighbours;
/// `None` outside the trajectory's span.
pub fn pose_at(trajectory: &[StampedPose], time_us: i64) -> Option<Pose2> {
    let after = trajectory.partition_point(|p| p.time_us < time_us);
    if after == trajectory.len() {
        return None;
    }
    if trajectory[after].time_us == time_us {
        return Some(trajectory[after].pose);
    }
    let before = after.checked_sub(1)?;
    Some(interpolate(
        &trajectory[before],
        &trajectory[after],
        time_us,
    ))
}

/// Re-expresses `poses` in the frame whose origin is `origin` (a pose in their frame).
pub fn reframe(poses: &mut [StampedPose], origin: Pose2) {
    let to_origin = origin.inverse();
    for p in poses {
        p.pose = to_origin.compose(p.pose);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::stamped;

    #[test]
    fn reframed_poses_start_at_the_origin_and_keep_their_motion() {
        let start = Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2);
        let ahead = start.compose(Pose2::new(0.5, 0.0, 0.1));
        let mut poses = [start, ahead].map(|pose| StampedPose { time_us: 0, pose });
        reframe(&mut poses, start);
        let (a, b) = (poses[0].pose, poses[1].pose);
        assert!(
            a.x.abs() < 1e-12 && a.y.abs() < 1e-12 && a.theta.abs() < 1e-12,
            "{a:?}"
        );
        assert!(
            (b.x - 0.5).abs() < 1e-12 && b.y.abs() < 1e-12 && (b.theta - 0.1).abs() < 1e-12,
            "{b:?}"
        );
        reframe(&mut poses, start.inverse());
        assert!((poses[1].pose.x - ahead.x).abs() < 1e-12, "{:?}", poses[1]);
    }

    #[test]
    fn interpolation_takes_the_short_way_round() {
        let a = stamped(0, 0.0, 3.0);
        let b = stamped(100, 1.0, -3.0);
        let mid = interpolate(&a, &b, 50);
        assert!((mid.x - 0.5).abs() < 1e-12);
        assert!(
            (mid.theta.abs() - std::f64::consts::PI).abs() < 1e-9,
            "{}",
            mid.theta
        );
    }

    #[test]
    fn pose_at_is_none_outside_the_trajectory() {
        let t = [
            stamped(10, 0.0, 0.0),
            stamped(20, 1.0, 0.0),
            stamped(40, 2.0, 0.0),
        ];
        assert_eq!(pose_at(&t, 5), None);
        assert_eq!(pose_at(&t, 41), None);
        assert_eq!(pose_at(&t, 10).map(|p| p.x), Some(0.0));
        assert!((pose_at(&t, 30).expect("inside").x - 1.5).abs() < 1e-12);
    }
}
