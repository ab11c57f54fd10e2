//! How late a log stamps its scans relative to its odometry, estimated from the data alone.
//! A laser that sends its scan over a slow link is stamped when the scan arrives, not when it
//! was measured (a SICK LMS at 38.4 kbaud needs about 0.2 s per scan); paired with odometry at
//! the arrival time, every turn then looks different to the odometry and to the laser, and
//! the filter fights the odometry. Matching consecutive scans gives how far the robot really
//! turned between them; the latency is the shift of the odometry's clock that makes the
//! odometry agree with those turns.

use super::loop_closure::{points_field, points_grid};
use crate::geometry::{wrap_angle, Point2, Pose2};
use crate::localization::{PreparedScan, SensorModel};
use crate::scan::{pose_at, LidarScan, StampedPose};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Parameters of the latency estimate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScanLatencyConfig {
    /// Latencies from −this to +this are tried, seconds.
    pub max_latency_s: f64,
    /// In steps of this, seconds.
    pub step_s: f64,
    /// Only scan pairs over which the odometry turns at least this much are used (a straight
    /// drive says nothing about the clocks), radians.
    pub min_turn_rad: f64,
    /// Scan pairs further apart than this are not matched, seconds.
    pub max_gap_s: f64,
    /// At most this many pairs are matched, spread over the log.
    pub max_pairs: usize,
    /// A match counts when its mean per-beam log-likelihood reaches this (0 is every beam on
    /// an end point of the other scan, ln 0.1 ≈ −2.3 none).
    pub min_score: f64,
    /// Residuals are capped at this before averaging, so a few wrong matches cannot pull the
    /// estimate, radians.
    pub residual_cap_rad: f64,
    /// Beams longer than this are not matched, metres.
    pub max_range_m: f32,
}

impl Default for ScanLatencyConfig {
    fn default() -> Self {
        Self {
            max_latency_s: 0.3,
            step_s: 0.005,
            min_turn_rad: 0.03,
            max_gap_s: 0.5,
            max_pairs: 1500,
            min_score: -0.5,
            residual_cap_rad: 0.05,
            max_range_m: 20.0,
        }
    }
}

/// The estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ScanLatency {
    /// How long after it was measured a scan is stamped, seconds (negative: before).
    pub latency_s: f64,
    /// Turning scan pairs matched.
    pub pairs: usize,
    /// Mean disagreement between the odometry's and the scans' turns at that latency, radians.
    pub residual_rad: f64,
    /// ... and at zero latency.
    pub residual_at_zero_rad: f64,
}

/// Why no latency could be estimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ScanLatencyError {
    /// The search range or step is not a positive, finite number of seconds (or has more than
    /// 10,000 steps).
    #[error("scan latency search: max_latency_s must be ≥ 0 and step_s > 0, at most 10,000 steps")]
    BadSearch,
    /// Too few scan pairs turn and match.
    #[error("only {0} turning scan pairs matched (at least {MIN_PAIRS} are needed)")]
    TooFewPairs(usize),
}

/// Fewer matched pairs than this give no estimate.
const MIN_PAIRS: usize = 20;

/// Estimates the scans' latency behind `odometry` (time-sorted) from `scans` (time-sorted):
/// delaying the odometry's stamps by it pairs each scan with the odometry of its moment.
pub fn estimate_scan_latency(
    scans: &[LidarScan],
    odometry: &[StampedPose],
    config: &ScanLatencyConfig,
) -> Result<ScanLatency, ScanLatencyError> {
    let steps = config.max_latency_s / config.step_s;
    if !(config.max_latency_s >= 0.0 && config.step_s > 0.0 && steps <= 10_000.0) {
        return Err(ScanLatencyError::BadSearch);
    }
    let steps = steps.floor() as i64;
    let latencies_us: Vec<i64> = (-steps..=steps)
        .map(|k| (k as f64 * config.step_s * 1e6).round() as i64)
        .collect();
    let max_us = latencies_us.last().copied().unwrap_or(0);
    // The odometry's turn between two stamps when its clock runs `latency_us` behind.
    let turn = |a: i64, b: i64, latency_us: i64| {
        let from = pose_at(odometry, a - latency_us)?;
        let to = pose_at(odometry, b - latency_us)?;
        Some(from.between(to))
    };
    // Pairs close in time that the odometry covers at every latency tried and that turn at
    // one of its ends, with the odometry's turn at zero latency as the match's guess.
    let candidates: Vec<(&LidarScan, &LidarScan, i64, i64, Pose2)> = scans
        .windows(2)
        .filter_map(|w| {
            let (ta, tb) = (mid_time_us(&w[0]), mid_time_us(&w[1]));
            if !(tb > ta && ((tb - ta) as f64) * 1e-6 <= config.max_gap_s) {
                return None;
            }
            let [early, guess, late] = [-max_us, 0, max_us].map(|l| turn(ta, tb, l));
            let (early, guess, late) = (early?, guess?, late?);
            [early, guess, late]
                .iter()
                .any(|m| m.theta.abs() >= config.min_turn_rad)
                .then_some((&w[0], &w[1], ta, tb, guess))
        })
        .collect();
    let every = candidates.len().div_ceil(config.max_pairs.max(1)).max(1);
    let matched: Vec<(i64, i64, f64)> = candidates
        .par_iter()
        .step_by(every)
        .filter_map(|&(a, b, ta, tb, guess)| Some((ta, tb, match_turn(a, b, guess, config)?)))
        .collect();
    if matched.len() < MIN_PAIRS {
        return Err(ScanLatencyError::TooFewPairs(matched.len()));
    }
    let residual = |latency_us: i64| {
        let total: f64 = matched
            .iter()
            .map(|&(ta, tb, theta)| {
                turn(ta, tb, latency_us).map_or(config.residual_cap_rad, |m| {
                    wrap_angle(m.theta - theta)
                        .abs()
                        .min(config.residual_cap_rad)
                })
            })
            .sum();
        total / matched.len() as f64
    };
    let (best_us, best) = latencies_us
        .iter()
        .map(|&l| (l, residual(l)))
        .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.abs().cmp(&b.0.abs())))
        .unwrap_or((0, f64::INFINITY));
    Ok(ScanLatency {
        latency_s: best_us as f64 * 1e-6,
        pairs: matched.len(),
        residual_rad: best,
        residual_at_zero_rad: residual(0),
    })
}

/// The middle of a scan's sweep: where a scan matched without removing the motion during the
/// sweep sits on average.
fn mid_time_us(scan: &LidarScan) -> i64 {
    let (first, last) = scan.time_span_us();
    first + (last - first) / 2
}

/// How far the robot turned from scan `a` to scan `b` by matching `b` against `a`'s end points
/// near the odometry's `guess`: an exhaustive search on a wide field, then a refinement on a
/// sharp one. `None` when the match is weak.
fn match_turn(
    a: &LidarScan,
    b: &LidarScan,
    guess: Pose2,
    config: &ScanLatencyConfig,
) -> Option<f64> {
    let prepare = |scan: &LidarScan, stride| {
        PreparedScan::new(
            scan,
            mid_time_us(scan),
            |_| None,
            stride,
            config.max_range_m,
        )
    };
    let reference: Vec<Point2> = prepare(a, 1).rays.iter().map(|r| r.end).collect();
    let scan = prepare(b, 2);
    if reference.len() < 30 || scan.rays.len() < 15 {
        return None;
    }
    let grid = points_grid(&reference)?;
    let (wide, sharp) = (points_field(&grid, 0.1), points_field(&grid, 0.05));
    let mut best = (f64::NEG_INFINITY, guess);
    for t in -15..=15 {
        for dy in -4..=4 {
            for dx in -4..=4 {
                let pose = Pose2::new(
                    guess.x + f64::from(dx) * 0.025,
                    guess.y + f64::from(dy) * 0.025,
                    guess.theta + f64::from(t) * 0.01,
                );
                let score = wide.log_likelihood(pose, &scan);
                if score > best.0 {
                    best = (score, pose);
                }
            }
        }
    }
    let pose = sharp.refine(best.1, &scan, 0.03, 0.01);
    (sharp.mean_beam_log_likelihood(pose, &scan) >= config.min_score).then_some(pose.theta)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Point2;
    use crate::test_support::{fill_block, synthetic_scan, walled_room};

    /// A drive through a room with a pillar that turns left and right, scanned every 0.1 s;
    /// the odometry is exact, and each scan is stamped `lag_us` after it was measured.
    fn turning_log(lag_us: i64) -> (Vec<LidarScan>, Vec<StampedPose>) {
        let mut world = walled_room(120, 80, Point2::new(-3.0, -2.0));
        fill_block(&mut world, 70, 76, 50, 60);
        let pose_at_time = |t_us: i64| {
            let t = t_us as f64 * 1e-6;
            Pose2::new(-1.0 + 0.1 * t, -0.5 + 0.05 * t, 0.6 * (1.5 * t).sin())
        };
        let scans = (0..80)
            .map(|k| {
                let t = k * 100_000;
                synthetic_scan(&world, pose_at_time(t - lag_us), 180, t)
            })
            .collect();
        let odometry = (-40..160)
            .map(|k| {
                let t = k * 50_000;
                StampedPose {
                    time_us: t,
                    pose: pose_at_time(t),
                }
            })
            .collect();
        (scans, odometry)
    }

    #[test]
    fn the_latency_of_late_stamped_scans_is_found() {
        for lag_us in [0, 120_000, -80_000] {
            let (scans, odometry) = turning_log(lag_us);
            let estimate = estimate_scan_latency(&scans, &odometry, &ScanLatencyConfig::default())
                .expect("the drive turns");
            assert!(
                (estimate.latency_s - lag_us as f64 * 1e-6).abs() <= 0.011,
                "lag {lag_us} µs: {estimate:?}"
            );
            if lag_us != 0 {
                assert!(
                    estimate.residual_rad < estimate.residual_at_zero_rad - 0.001,
                    "{estimate:?}"
                );
            }
        }
    }

    #[test]
    fn a_search_without_steps_is_refused() {
        let (scans, odometry) = turning_log(0);
        for (max_latency_s, step_s) in [(0.3, 0.0), (0.3, f64::NAN), (-0.1, 0.01), (1e9, 1e-9)] {
            let config = ScanLatencyConfig {
                max_latency_s,
                step_s,
                ..ScanLatencyConfig::default()
            };
            assert_eq!(
                estimate_scan_latency(&scans, &odometry, &config),
                Err(ScanLatencyError::BadSearch)
            );
        }
    }

    #[test]
    fn a_straight_drive_gives_no_estimate() {
        let world = walled_room(120, 80, Point2::new(-3.0, -2.0));
        let pose = |k: i64| Pose2::new(-1.0 + 0.01 * k as f64, 0.0, 0.0);
        let scans: Vec<_> = (0..50)
            .map(|k| synthetic_scan(&world, pose(k), 180, k * 100_000))
            .collect();
        let odometry: Vec<_> = (-10..60)
            .map(|k| StampedPose {
                time_us: k * 100_000,
                pose: pose(k),
            })
            .collect();
        assert_eq!(
            estimate_scan_latency(&scans, &odometry, &ScanLatencyConfig::default()),
            Err(ScanLatencyError::TooFewPairs(0))
        );
    }
}
