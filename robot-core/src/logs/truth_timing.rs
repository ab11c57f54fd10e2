//! Re-timing ground truth that was stamped on arrival. The 2018 Sweep logs' `TRUE_POSE` comes
//! from a fixed-rate source but is stamped when it reached the logger, in bursts up to 1.6 s
//! late, and the source drops frames (a moving robot shows double and triple steps). Spread
//! at a constant rate, messages would have to arrive up to 0.4 s before they were made, so the
//! constant rate is only a first guess: the robot's own odometry, stamped on the robot's clock
//! like the lidar, says when each stretch of the truth's motion happened.

use super::RobotLog;
use crate::geometry::wrap_angle;
use crate::scan::StampedPose;
use thiserror::Error;

/// Metres of progress one radian of turning counts for, so turns in place time the truth too.
const TURN_RADIUS_M: f64 = 0.3;
/// A pose is moving while its progress over the next 100 ms exceeds this, metres.
const MOVING_PROGRESS_M: f64 = 0.005;
const MOVING_WINDOW_US: i64 = 100_000;
/// Runs of motion shorter than this many poses are noise, not motion.
const MIN_RUN_POSES: usize = 10;
/// Runs closer than this are one run: a short pause may not show in both trajectories.
const MIN_PAUSE_US: i64 = 500_000;
/// Legs of one kind of motion shorter than this are part of the leg before.
const MIN_LEG_US: i64 = 300_000;

/// Why the truth could not be re-timed against the odometry.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum TruthTimingError {
    /// Too few poses to re-time.
    #[error("too few truth or odometry poses to re-time")]
    TooFew,
    /// The truth and the odometry do not move in the same number of runs.
    #[error("the truth moves in {truth} runs, the odometry in {odometry}: they cannot be paired")]
    RunsDiffer {
        /// Runs of motion in the truth.
        truth: usize,
        /// Runs of motion in the odometry.
        odometry: usize,
    },
}

/// Each pose's step from the one before: (distance, `TURN_RADIUS_M` per radian turned), metres.
fn steps(poses: &[StampedPose]) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(poses.len());
    out.push((0.0, 0.0));
    out.extend(poses.windows(2).map(|w| {
        (
            w[0].pose.position().distance_to(w[1].pose.position()),
            TURN_RADIUS_M * wrap_angle(w[1].pose.theta - w[0].pose.theta).abs(),
        )
    }));
    out
}

/// Cumulative progress along a trajectory: distance plus `TURN_RADIUS_M` per radian turned.
fn progress(steps: &[(f64, f64)]) -> Vec<f64> {
    steps
        .iter()
        .scan(0.0, |total, (d, t)| {
            *total += d + t;
            Some(*total)
        })
        .collect()
}

/// How a trajectory moves over the window ahead of a pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Motion {
    Still,
    Drive,
    Turn,
}

/// A run cut into legs (inclusive index ranges) of one kind of motion each: a run that drives,
/// turns and drives on has three. A leg shorter than `MIN_LEG_US` joins the one before.
fn legs(
    steps: &[(f64, f64)],
    times_us: &[i64],
    (a, b): (usize, usize),
) -> Vec<(usize, usize, Motion)> {
    let mut legs: Vec<(usize, usize, Motion)> = Vec::new();
    let mut ahead = a;
    for k in a..=b {
        ahead = ahead.max(k);
        while ahead < b && times_us[ahead + 1] <= times_us[k] + MOVING_WINDOW_US {
            ahead += 1;
        }
        let (d, t) = steps[k + 1..=ahead]
            .iter()
            .fold((0.0, 0.0), |(d, t), s| (d + s.0, t + s.1));
        let motion = match (d + t > MOVING_PROGRESS_M, d >= t) {
            (false, _) => Motion::Still,
            (true, true) => Motion::Drive,
            (true, false) => Motion::Turn,
        };
        match legs.last_mut() {
            Some(last) if last.2 == motion => last.1 = k,
            _ => legs.push((k, k, motion)),
        }
    }
    // Short legs join the one before, and legs of one kind that then meet become one.
    let mut merged: Vec<(usize, usize, Motion)> = Vec::new();
    for leg in legs {
        match merged.last_mut() {
            Some(last) if times_us[leg.1] - times_us[leg.0] < MIN_LEG_US || last.2 == leg.2 => {
                last.1 = leg.1;
            }
            _ => merged.push(leg),
        }
    }
    merged
}

/// The index ranges (inclusive) over which a trajectory moves.
fn runs(progress: &[f64], times_us: &[i64]) -> Vec<(usize, usize)> {
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let mut push = |run: (usize, usize)| match runs.last_mut() {
        Some(last) if times_us[run.0] - times_us[last.1] < MIN_PAUSE_US => last.1 = run.1,
        _ => runs.push(run),
    };
    let mut start: Option<usize> = None;
    let mut ahead = 0;
    for k in 0..progress.len() {
        ahead = ahead.max(k);
        while ahead + 1 < progress.len() && times_us[ahead + 1] <= times_us[k] + MOVING_WINDOW_US {
            ahead += 1;
        }
        let moving = progress[ahead] - progress[k] > MOVING_PROGRESS_M;
        match (moving, start) {
            (true, None) => start = Some(k),
            (false, Some(s)) => {
                if k - s >= MIN_RUN_POSES {
                    push((s, k));
                }
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        if progress.len() - s >= MIN_RUN_POSES {
            push((s, progress.len() - 1));
        }
    }
    runs
}

/// The time at which a non-decreasing `progress` (over `times_us`) reaches `target`.
fn time_at_progress(progress: &[f64], times_us: &[i64], target: f64) -> i64 {
    let after = progress.partition_point(|&p| p < target);
    if after == 0 {
        return times_us[0];
    }
    if after == progress.len() {
        return times_us[progress.len() - 1];
    }
    let (p0, p1) = (progress[after - 1], progress[after]);
    let (t0, t1) = (times_us[after - 1], times_us[after]);
    let f = if p1 > p0 {
        (target - p0) / (p1 - p0)
    } else {
        0.0
    };
    t0 + ((t1 - t0) as f64 * f).round() as i64
}

/// Stamps spread evenly by index between the first and the last.
fn even_times(poses: &[StampedPose]) -> Vec<i64> {
    let n = poses.len();
    let (Some(first), Some(last)) = (poses.first(), poses.last()) else {
        return Vec::new();
    };
    let (first, last) = (first.time_us, last.time_us);
    (0..n)
        .map(|k| first + ((last - first) as i128 * k as i128 / (n.max(2) as i128 - 1)) as i64)
        .collect()
}

impl RobotLog {
    /// Re-times the ground truth at a constant rate, by message index between its first and
    /// last stamp. Returns the largest change, µs.
    pub fn retime_truth_at_constant_rate(&mut self) -> i64 {
        let even = even_times(&self.truth);
        let mut largest = 0;
        for (pose, time_us) in self.truth.iter_mut().zip(even) {
            largest = largest.max((pose.time_us - time_us).abs());
            pose.time_us = time_us;
        }
        largest
    }

    /// Re-times the ground truth on the odometry's clock: both trajectories are cut into runs
    /// of motion, paired in order, and each truth pose of a run gets the time at which the
    /// odometry had made the same share of that run's progress (distance, and turning at
    /// 0.3 m per radian); leg by leg when both runs drive and turn in the same order, so each
    /// start and end of a turn is an anchor. Standing still, poses are spread evenly between
    /// the runs. The truth's message order is kept; its stamps are not used except to find its
    /// runs, at a constant rate. Returns the largest change from the original stamps, µs; on an error
    /// the truth is left as it was.
    pub fn retime_truth_by_odometry(&mut self) -> Result<i64, TruthTimingError> {
        let n = self.truth.len();
        if n < 2 || self.odometry.len() < 2 {
            return Err(TruthTimingError::TooFew);
        }
        let original: Vec<i64> = self.truth.iter().map(|p| p.time_us).collect();
        let even_us = even_times(&self.truth);
        let odometry_us: Vec<i64> = self.odometry.iter().map(|p| p.time_us).collect();
        let (truth_steps, odometry_steps) = (steps(&self.truth), steps(&self.odometry));
        let (truth_progress, odometry_progress) =
            (progress(&truth_steps), progress(&odometry_steps));
        let truth_runs = runs(&truth_progress, &even_us);
        let odometry_runs = runs(&odometry_progress, &odometry_us);
        if truth_runs.len() != odometry_runs.len() || truth_runs.is_empty() {
            return Err(TruthTimingError::RunsDiffer {
                truth: truth_runs.len(),
                odometry: odometry_runs.len(),
            });
        }
        // (truth index, time) of every pose in a run, in order. Paired runs whose legs pair
        // up too are timed leg by leg: the odometry's turns and drives are off scale by
        // different amounts, and over a whole run that would shift the truth's turns in time.
        let mut anchors: Vec<(usize, i64)> = Vec::new();
        for (&truth_run, &odometry_run) in truth_runs.iter().zip(&odometry_runs) {
            let truth_legs = legs(&truth_steps, &even_us, truth_run);
            let odometry_legs = legs(&odometry_steps, &odometry_us, odometry_run);
            let kinds =
                |legs: &[(usize, usize, Motion)]| legs.iter().map(|l| l.2).collect::<Vec<_>>();
            let pairs: Vec<((usize, usize), (usize, usize))> =
                if kinds(&truth_legs) == kinds(&odometry_legs) {
                    truth_legs
                        .iter()
                        .zip(&odometry_legs)
                        .map(|(t, o)| ((t.0, t.1), (o.0, o.1)))
                        .collect()
                } else {
                    vec![(truth_run, odometry_run)]
                };
            for ((a, b), (c, d)) in pairs {
                let truth_span = truth_progress[b] - truth_progress[a];
                let odometry_span = odometry_progress[d] - odometry_progress[c];
                if truth_span <= 0.0 || odometry_span <= 0.0 {
                    continue;
                }
                let scale = odometry_span / truth_span;
                anchors.extend((a..=b).map(|k| {
                    let target =
                        odometry_progress[c] + (truth_progress[k] - truth_progress[a]) * scale;
                    let time_us =
                        time_at_progress(&odometry_progress[c..=d], &odometry_us[c..=d], target);
                    (k, time_us)
                }));
            }
        }
        let (Some(&first), Some(&last)) = (anchors.first(), anchors.last()) else {
            return Err(TruthTimingError::TooFew);
        };
        // Before the first run and after the last, the constant rate's spacing; between two
        // runs, evenly by index.
        let mut next = 0;
        let times: Vec<i64> = (0..n)
            .map(|k| {
                while next < anchors.len() && anchors[next].0 < k {
                    next += 1;
                }
                match anchors.get(next) {
                    Some(&(j, t)) if j == k => t,
                    _ if k < first.0 => first.1 - (even_us[first.0] - even_us[k]),
                    _ if k > last.0 => last.1 + (even_us[k] - even_us[last.0]),
                    Some(&(j, tj)) => {
                        let (i, ti) = anchors[next - 1];
                        ti + ((tj - ti) as i128 * (k - i) as i128 / (j - i) as i128) as i64
                    }
                    None => last.1,
                }
            })
            .collect();
        let mut largest = 0;
        let mut previous = i64::MIN;
        for ((pose, &time_us), &stamp) in self.truth.iter_mut().zip(&times).zip(&original) {
            // Strictly increasing, so interpolation stays defined.
            let time_us = time_us.max(previous.saturating_add(1));
            largest = largest.max((stamp - time_us).abs());
            pose.time_us = time_us;
            previous = time_us;
        }
        Ok(largest)
    }

    /// Re-times the ground truth on the odometry's clock where the runs pair up, else at its
    /// constant rate. Returns the largest change, µs, and why the odometry could not be used.
    pub fn retime_truth(&mut self) -> (i64, Option<TruthTimingError>) {
        match self.retime_truth_by_odometry() {
            Ok(moved_us) => (moved_us, None),
            Err(e) => (self.retime_truth_at_constant_rate(), Some(e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Pose2;
    use crate::test_support::stamped;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn truth_is_retimed_evenly_between_its_ends() {
        let mut log = RobotLog::default();
        for t in [0, 10, 500, 505, 510, 50] {
            log.truth.push(stamped(t, 0.0, 0.0));
        }
        assert_eq!(log.retime_truth_at_constant_rate(), 500 - 20);
        let times: Vec<i64> = log.truth.iter().map(|p| p.time_us).collect();
        assert_eq!(times, [0, 10, 20, 30, 40, 50]);
    }

    /// The robot stands 1 s, drives 1 m at 0.5 m/s, stands 1 s, turns π/2 in 1 s, stands 1 s.
    fn true_pose(t_s: f64) -> (f64, f64) {
        match t_s {
            t if t < 1.0 => (0.0, 0.0),
            t if t < 3.0 => (0.5 * (t - 1.0), 0.0),
            t if t < 4.0 => (1.0, 0.0),
            t if t < 5.0 => (1.0, std::f64::consts::FRAC_PI_2 * (t - 4.0)),
            _ => (1.0, std::f64::consts::FRAC_PI_2),
        }
    }

    #[test]
    fn truth_stamped_on_arrival_is_retimed_on_the_odometry_clock() {
        let mut log = RobotLog::default();
        // Odometry at 50 Hz, 3 % long and on a clock 0.2 s behind the truth's.
        for k in 0..=300 {
            let t = f64::from(k) * 0.02;
            let (x, theta) = true_pose(t);
            log.odometry
                .push(stamped((t * 1e6) as i64 - 200_000, 1.03 * x, theta));
        }
        // Truth made at 100 Hz with every 7th frame dropped, delivered in bursts every 0.3 s.
        let mut made = Vec::new();
        for k in (0..=600).filter(|k| k % 7 != 3) {
            let t = f64::from(k) * 0.01;
            let (x, theta) = true_pose(t);
            let arrival = ((t / 0.3).ceil() * 0.3 * 1e6) as i64 + k as i64;
            log.truth.push(stamped(arrival, x, theta));
            made.push((t * 1e6) as i64 - 200_000);
        }
        let mut constant_rate = log.clone();
        constant_rate.retime_truth_at_constant_rate();
        log.retime_truth_by_odometry().expect("runs pair up");
        let worst_us = |log: &RobotLog, range: std::ops::Range<f64>| {
            log.truth
                .iter()
                .zip(&made)
                .filter(|(_, &m)| range.contains(&((m + 200_000) as f64 * 1e-6)))
                .map(|(p, &m)| (p.time_us - m).abs())
                .max()
                .expect("poses in range")
        };
        // While moving, within a 20 ms odometry step; the constant rate is far off.
        for moving in [1.05..2.95, 4.05..4.95] {
            let (retimed, even) = (
                worst_us(&log, moving.clone()),
                worst_us(&constant_rate, moving),
            );
            assert!(
                retimed <= 20_000 && even > 100_000,
                "{retimed} µs, constant rate {even} µs"
            );
        }
        assert!(log.truth.windows(2).all(|w| w[0].time_us < w[1].time_us));
    }

    /// Stands 1 s, drives 1 m in 2 s, turns π/2 in place in 1 s, drives 0.5 m in 1 s, stands.
    /// `drive` and `turn` scale the distances and the turn (an odometry off scale).
    fn drive_turn_drive(t_s: f64, drive: f64, turn: f64) -> Pose2 {
        let heading = turn * FRAC_PI_2;
        let second = |d: f64| Pose2::new(drive + heading.cos() * d, heading.sin() * d, heading);
        match t_s {
            t if t < 1.0 => Pose2::default(),
            t if t < 3.0 => Pose2::new(drive * 0.5 * (t - 1.0), 0.0, 0.0),
            t if t < 4.0 => Pose2::new(drive, 0.0, heading * (t - 3.0)),
            t if t < 5.0 => second(drive * 0.5 * (t - 4.0)),
            _ => second(drive * 0.5),
        }
    }

    #[test]
    fn a_run_that_drives_and_turns_is_timed_leg_by_leg() {
        let mut log = RobotLog::default();
        // Odometry driving 10 % long and turning 10 % short: shared out over the whole run,
        // the truth's drive would end about 90 ms early.
        for k in 0..=350 {
            let t = f64::from(k) * 0.02;
            log.odometry.push(StampedPose {
                time_us: (t * 1e6) as i64,
                pose: drive_turn_drive(t, 1.1, 0.9),
            });
        }
        // Truth made at 100 Hz with every 7th frame dropped, delivered in bursts every 0.3 s.
        let mut made = Vec::new();
        for k in (0..=700).filter(|k| k % 7 != 3) {
            let t = f64::from(k) * 0.01;
            let arrival = ((t / 0.3).ceil() * 0.3 * 1e6) as i64 + k as i64;
            log.truth.push(StampedPose {
                time_us: arrival,
                pose: drive_turn_drive(t, 1.0, 1.0),
            });
            made.push((t * 1e6) as i64);
        }
        log.retime_truth_by_odometry().expect("runs pair up");
        let worst_us = log
            .truth
            .iter()
            .zip(&made)
            .filter(|(_, &m)| (1_050_000..4_950_000).contains(&m))
            .map(|(p, &m)| (p.time_us - m).abs())
            .max()
            .expect("moving poses");
        assert!(worst_us <= 30_000, "{worst_us} µs");
    }

    #[test]
    fn truth_and_odometry_that_move_differently_are_left_alone() {
        let mut log = RobotLog::default();
        for k in 0..=300 {
            let t = f64::from(k) * 0.02;
            let (x, theta) = true_pose(t);
            log.odometry.push(stamped((t * 1e6) as i64, x, theta));
            // The truth never moves.
            log.truth.push(stamped((t * 1e6) as i64 + 5, 0.0, 0.0));
        }
        let before = log.truth.clone();
        let refused = Err(TruthTimingError::RunsDiffer {
            truth: 0,
            odometry: 2,
        });
        assert_eq!(log.retime_truth_by_odometry(), refused);
        assert_eq!(log.truth, before);
        // The fallback spreads it at its constant rate instead, and says why.
        let mut even = log.clone();
        even.retime_truth_at_constant_rate();
        assert_eq!(log.retime_truth().1, refused.err());
        assert_eq!(log.truth, even.truth);
    }
}
