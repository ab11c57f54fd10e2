//! Where the robot is between SLAM updates: SLAM's last estimate carried forward by the
//! odometry since its scan. SLAM answers a few times a second and late; odometry comes at the
//! control rate and drifts. Composing the two gives a pose that is as fresh as the odometry and
//! as right as SLAM.

use crate::geometry::Pose2;
use crate::scan::{pose_at, StampedPose};

/// A time-sorted window of poses (robot time), the last `window_us` of them kept.
#[derive(Debug, Clone)]
pub struct PoseHistory {
    window_us: i64,
    samples: Vec<StampedPose>,
}

/// Stale samples are dropped in batches of at least this many, not one by one.
const TRIM_BATCH: usize = 256;

impl PoseHistory {
    /// An empty history keeping `window_s` seconds.
    pub fn new(window_s: f64) -> Self {
        PoseHistory {
            window_us: (window_s * 1e6) as i64,
            samples: Vec::new(),
        }
    }

    /// Adds a sample newer than the last; an older or repeated one is refused (false).
    pub fn push(&mut self, sample: StampedPose) -> bool {
        if self
            .samples
            .last()
            .is_some_and(|l| l.time_us >= sample.time_us)
        {
            return false;
        }
        self.samples.push(sample);
        let keep_from = sample.time_us.saturating_sub(self.window_us);
        let stale = self.samples.partition_point(|p| p.time_us < keep_from);
        if stale > TRIM_BATCH {
            self.samples.drain(..stale);
        }
        true
    }

    /// The newest sample.
    pub fn last(&self) -> Option<StampedPose> {
        self.samples.last().copied()
    }

    /// The pose at `time_us`, interpolated; `None` outside the history.
    pub fn at(&self, time_us: i64) -> Option<Pose2> {
        pose_at(&self.samples, time_us)
    }

    /// The samples from `from_us` on.
    pub fn since(&self, from_us: i64) -> &[StampedPose] {
        let first = self.samples.partition_point(|p| p.time_us < from_us);
        &self.samples[first..]
    }

    /// Whether no sample came yet.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
}

/// SLAM's estimate carried forward by odometry.
#[derive(Debug, Clone)]
pub struct PoseFusion {
    odometry: PoseHistory,
    /// A pose in the map and the odometry pose at the same instant.
    anchor: Option<(Pose2, Pose2)>,
    start: Pose2,
}

impl PoseFusion {
    /// Starts at `start` (in the map), keeping `history_s` of odometry for late estimates.
    pub fn new(start: Pose2, history_s: f64) -> Self {
        PoseFusion {
            odometry: PoseHistory::new(history_s),
            anchor: None,
            start,
        }
    }

    /// Adds an odometry sample; false (and ignored) when it is not newer than the last.
    /// The first one anchors the start pose.
    pub fn push_odometry(&mut self, sample: StampedPose) -> bool {
        if !self.odometry.push(sample) {
            return false;
        }
        self.anchor.get_or_insert((self.start, sample.pose));
        true
    }

    /// SLAM's estimate of the pose at `time_us`; ignored (false) when that time is outside the
    /// odometry kept, which could not carry it forward.
    pub fn correct(&mut self, estimate: Pose2, time_us: i64) -> bool {
        let Some(odometry) = self.odometry.at(time_us) else {
            return false;
        };
        self.anchor = Some((estimate, odometry));
        true
    }

    /// The robot is at `pose` now (a user's initial pose).
    pub fn set_pose(&mut self, pose: Pose2) {
        match self.odometry.last() {
            Some(o) => self.anchor = Some((pose, o.pose)),
            None => self.start = pose,
        }
    }

    /// The pose now.
    pub fn pose(&self) -> Pose2 {
        match (self.anchor, self.odometry.last()) {
            (Some((base, odometry_then)), Some(now)) => {
                base.compose(odometry_then.between(now.pose))
            }
            _ => self.start,
        }
    }

    /// The odometry kept.
    pub fn odometry(&self) -> &PoseHistory {
        &self.odometry
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::stamped_at as at;

    fn close(a: Pose2, b: Pose2) -> bool {
        (a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9 && (a.theta - b.theta).abs() < 1e-9
    }

    #[test]
    fn before_any_odometry_the_pose_is_the_start() {
        let start = Pose2::new(1.0, 2.0, 0.5);
        assert!(close(PoseFusion::new(start, 5.0).pose(), start));
    }

    #[test]
    fn odometry_moves_the_start_in_the_start_frame() {
        let mut f = PoseFusion::new(Pose2::new(1.0, 0.0, std::f64::consts::FRAC_PI_2), 5.0);
        // Odometry starts wherever the firmware's counters were.
        f.push_odometry(at(0, 5.0, 5.0, 0.0));
        f.push_odometry(at(1000, 5.5, 5.0, 0.0));
        assert!(close(
            f.pose(),
            Pose2::new(1.0, 0.5, std::f64::consts::FRAC_PI_2)
        ));
    }

    #[test]
    fn a_late_slam_estimate_is_carried_forward_by_the_odometry_since() {
        let mut f = PoseFusion::new(Pose2::default(), 5.0);
        for i in 0..=10 {
            f.push_odometry(at(i * 100_000, i as f64 * 0.1, 0.0, 0.0));
        }
        // SLAM says that at 0.5 s the robot was at (0.45, 0.1), not odometry's (0.5, 0).
        assert!(f.correct(Pose2::new(0.45, 0.1, 0.0), 500_000));
        assert!(close(f.pose(), Pose2::new(0.95, 0.1, 0.0)));
    }

    #[test]
    fn an_estimate_older_than_the_odometry_kept_is_ignored() {
        let mut f = PoseFusion::new(Pose2::default(), 1.0);
        for i in 0..2000 {
            f.push_odometry(at(i * 1000, 0.0, 0.0, 0.0));
        }
        assert!(!f.correct(Pose2::new(9.0, 9.0, 0.0), -5));
        assert!(!f.correct(Pose2::new(9.0, 9.0, 0.0), 2_000_000_000));
        assert!(close(f.pose(), Pose2::default()));
    }

    #[test]
    fn trimming_old_odometry_does_not_move_the_pose() {
        let mut f = PoseFusion::new(Pose2::default(), 0.1);
        for i in 0..5000 {
            f.push_odometry(at(i * 1000, i as f64 * 0.001, 0.0, 0.0));
        }
        assert!(f.odometry().since(i64::MIN).len() < 1000, "kept everything");
        assert!((f.pose().x - 4.999).abs() < 1e-9, "{:?}", f.pose());
    }

    #[test]
    fn odometry_out_of_order_is_refused() {
        let mut f = PoseFusion::new(Pose2::default(), 5.0);
        assert!(f.push_odometry(at(10, 0.0, 0.0, 0.0)));
        assert!(!f.push_odometry(at(10, 1.0, 0.0, 0.0)));
        assert!(!f.push_odometry(at(5, 1.0, 0.0, 0.0)));
        assert!(close(f.pose(), Pose2::default()));
    }

    #[test]
    fn an_initial_pose_applies_now_and_odometry_continues_from_it() {
        let mut f = PoseFusion::new(Pose2::default(), 5.0);
        f.push_odometry(at(0, 0.0, 0.0, 0.0));
        f.push_odometry(at(1, 3.0, 0.0, 0.0));
        f.set_pose(Pose2::new(-1.0, -1.0, 0.0));
        assert!(close(f.pose(), Pose2::new(-1.0, -1.0, 0.0)));
        f.push_odometry(at(2, 3.5, 0.0, 0.0));
        assert!(close(f.pose(), Pose2::new(-0.5, -1.0, 0.0)));
    }

    #[test]
    fn since_returns_the_samples_from_a_time_on() {
        let mut h = PoseHistory::new(5.0);
        for i in 0..10 {
            h.push(at(i, 0.0, 0.0, 0.0));
        }
        assert_eq!(h.since(7).len(), 3);
        assert_eq!(h.since(100).len(), 0);
    }
}
