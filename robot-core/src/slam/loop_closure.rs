//! Loop closure over the poses of the filter SLAM: keyframes joined by the filter's relative
//! motions, scan matching of each keyframe against the submaps of keyframes from much earlier
//! that lie near it, and pose-graph optimisation after every closure. The filter alone keeps
//! neighbouring poses consistent; this makes the whole trajectory consistent where it loops.

use super::pose_graph::{Edge, PoseGraph};
use crate::geometry::{Point2, Pose2};
use crate::grid::OccupancyGrid;
use crate::localization::{LikelihoodField, PreparedScan, Ray, SensorModel, SensorModelConfig};
use crate::scan::{pose_at, LidarScan, StampedPose};
use serde::{Deserialize, Serialize};

/// Parameters of loop closure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoopClosureConfig {
    /// A new keyframe after this much travel, metres...
    pub keyframe_distance_m: f64,
    /// ...or this much turning, radians.
    pub keyframe_rotation_rad: f64,
    /// Only keyframes at least this far back along the path are loop candidates, metres.
    pub min_loop_travel_m: f64,
    /// Candidates must be within this distance of the current estimate, metres.
    pub search_radius_m: f64,
    /// The scan matcher searches ± this around the estimate, metres.
    pub window_xy_m: f64,
    /// ... and ± this in heading, radians.
    pub window_theta_rad: f64,
    /// Keyframes on each side of a candidate that make up its submap.
    pub submap_keyframes: usize,
    /// Try to close a loop at every n-th keyframe.
    pub attempt_every: usize,
    /// A match is accepted when the mean per-beam log-likelihood reaches this (0 is every
    /// beam on a wall; ln 0.1 ≈ −2.3 none).
    pub min_score: f64,
    /// ... and no pose farther than `ambiguity_radius_m` from it scores within this margin.
    pub ambiguity_margin: f64,
    /// Radius of the ambiguity test, metres.
    pub ambiguity_radius_m: f64,
    /// Beams longer than this are not matched, metres.
    pub max_range_m: f32,
    /// A closure that raises the graph's χ² by more than this after optimisation is undone.
    pub max_chi2_increase: f64,
    /// Scale of the Cauchy kernel on closure edges (`None`: plain least squares).
    pub closure_robust_scale: Option<f64>,
}

impl Default for LoopClosureConfig {
    fn default() -> Self {
        Self {
            keyframe_distance_m: 0.4,
            keyframe_rotation_rad: 0.4,
            min_loop_travel_m: 15.0,
            search_radius_m: 10.0,
            window_xy_m: 3.0,
            window_theta_rad: 0.25,
            submap_keyframes: 20,
            attempt_every: 2,
            min_score: -0.8,
            ambiguity_margin: 0.05,
            ambiguity_radius_m: 0.5,
            max_range_m: 20.0,
            max_chi2_increase: 100.0,
            closure_robust_scale: None,
        }
    }
}

/// The corrected trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopClosureResult {
    /// One pose per input estimate.
    pub poses: Vec<StampedPose>,
    /// Keyframes in the graph.
    pub keyframes: usize,
    /// Loops closed.
    pub closures: usize,
}

struct Keyframe {
    /// Index into the inputs.
    input: usize,
    /// The filter's pose.
    frontend: Pose2,
    /// Returns in the robot frame.
    points: Vec<Point2>,
    /// Path length up to here, metres.
    travel_m: f64,
}

/// Closes loops over `inputs`: the scans with the filter's estimates at their times, in order.
pub fn close_loops(
    inputs: &[(&LidarScan, StampedPose)],
    odometry: &[StampedPose],
    config: &LoopClosureConfig,
) -> LoopClosureResult {
    let mut keyframes: Vec<Keyframe> = Vec::new();
    let mut travel_m = 0.0;
    let mut last_pose: Option<Pose2> = None;
    for (input, (scan, estimate)) in inputs.iter().enumerate() {
        if let Some(last) = last_pose {
            travel_m += last.position().distance_to(estimate.pose.position());
        }
        last_pose = Some(estimate.pose);
        let is_keyframe = keyframes.last().is_none_or(|k| {
            let motion = k.frontend.between(estimate.pose);
            motion.position().distance_to(Point2::default()) >= config.keyframe_distance_m
                || motion.theta.abs() >= config.keyframe_rotation_rad
        });
        if is_keyframe {
            let prepared = PreparedScan::new(
                scan,
                estimate.time_us,
                |t| pose_at(odometry, t),
                1,
                config.max_range_m,
            );
            keyframes.push(Keyframe {
                input,
                frontend: estimate.pose,
                points: prepared.rays.iter().map(|r| r.end).collect(),
                travel_m,
            });
        }
    }

    let mut graph = PoseGraph::default();
    let mut closures = 0;
    for i in 0..keyframes.len() {
        if i == 0 {
            graph.nodes.push(keyframes[0].frontend);
            continue;
        }
        let motion = keyframes[i - 1].frontend.between(keyframes[i].frontend);
        graph.nodes.push(graph.nodes[i - 1].compose(motion));
        graph.edges.push(Edge {
            from: i - 1,
            to: i,
            measurement: motion,
            information: motion_information(motion),
            robust_scale: None,
        });
        if i % config.attempt_every.max(1) != 0 {
            continue;
        }
        let here = graph.nodes[i];
        let candidate = (0..i)
            .filter(|&j| keyframes[i].travel_m - keyframes[j].travel_m >= config.min_loop_travel_m)
            .map(|j| (j, graph.nodes[j].position().distance_to(here.position())))
            .filter(|&(_, d)| d <= config.search_radius_m)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((j, _)) = candidate else { continue };
        let lo = j.saturating_sub(config.submap_keyframes);
        let hi = (j + config.submap_keyframes).min(i - 1);
        let submap: Vec<Point2> = (lo..=hi)
            .filter(|&k| keyframes[i].travel_m - keyframes[k].travel_m >= config.min_loop_travel_m)
            .flat_map(|k| {
                let pose = graph.nodes[k];
                keyframes[k]
                    .points
                    .iter()
                    .map(move |&p| pose.transform_point(p))
            })
            .collect();
        let Some(matched) = match_scan(&keyframes[i].points, &submap, here, config) else {
            continue;
        };
        let previous = graph.nodes.clone();
        let chi2_before = graph.least_squares_chi2();
        graph.edges.push(Edge {
            from: j,
            to: i,
            measurement: graph.nodes[j].between(matched),
            information: [400.0, 400.0, 2500.0],
            robust_scale: config.closure_robust_scale,
        });
        graph.optimize(10);
        // A closure the rest of the graph cannot agree with is a false match: undo it.
        // (Measured without the kernel, which would hide a false closure's own error.)
        if graph.least_squares_chi2() - chi2_before > config.max_chi2_increase {
            graph.edges.pop();
            graph.nodes = previous;
        } else {
            closures += 1;
        }
    }

    // Every input pose rides on the keyframe before it.
    let mut poses = Vec::with_capacity(inputs.len());
    let mut k = 0;
    for (input, (_, estimate)) in inputs.iter().enumerate() {
        while k + 1 < keyframes.len() && keyframes[k + 1].input <= input {
            k += 1;
        }
        let pose = match keyframes.get(k) {
            Some(kf) => graph.nodes[k].compose(kf.frontend.between(estimate.pose)),
            None => estimate.pose,
        };
        poses.push(StampedPose {
            time_us: estimate.time_us,
            pose,
        });
    }
    LoopClosureResult {
        poses,
        keyframes: keyframes.len(),
        closures,
    }
}

/// Odometry edges trust short motions more: σ grows with the distance and the turn.
fn motion_information(motion: Pose2) -> [f64; 3] {
    let distance = motion.position().distance_to(Point2::default());
    let sigma_xy = 0.02 + 0.05 * distance;
    let sigma_theta = 0.01 + 0.05 * motion.theta.abs();
    [
        1.0 / (sigma_xy * sigma_xy),
        1.0 / (sigma_xy * sigma_xy),
        1.0 / (sigma_theta * sigma_theta),
    ]
}

/// A 5 cm grid with `points` occupied and a metre of margin around them: the map a scan or a
/// submap is matched against.
pub(crate) fn points_grid(points: &[Point2]) -> Option<OccupancyGrid> {
    let mut grid = OccupancyGrid::around(points.iter().copied(), 1.0, 0.05).ok()?;
    for p in points {
        grid.set(grid.cell_of(*p), 100);
    }
    Some(grid)
}

/// The likelihood field of a [`points_grid`] with Gaussians of `sigma_hit_m`, every beam at full
/// weight (a match score, not a filter weight).
pub(crate) fn points_field(grid: &OccupancyGrid, sigma_hit_m: f64) -> LikelihoodField {
    LikelihoodField::new(
        grid,
        SensorModelConfig {
            sigma_hit_m,
            beam_weight: 1.0,
            ..SensorModelConfig::default()
        },
    )
}

/// Matches robot-frame `points` against world-frame `submap` near `guess`: an exhaustive
/// coarse search on a wide likelihood field, then a fine one around the best. `None` when the
/// best match is weak or not unique.
fn match_scan(
    points: &[Point2],
    submap: &[Point2],
    guess: Pose2,
    config: &LoopClosureConfig,
) -> Option<Pose2> {
    if points.len() < 30 || submap.len() < 30 {
        return None;
    }
    let grid = points_grid(submap)?;
    let field = |sigma_hit_m| points_field(&grid, sigma_hit_m);
    let (coarsest, coarse, fine) = (field(0.3), field(0.1), field(0.05));
    let scan = PreparedScan {
        time_us: 0,
        rays: points
            .iter()
            .step_by(2)
            .map(|&end| Ray {
                origin: Point2::default(),
                end,
            })
            .collect(),
    };
    let n = scan.rays.len() as f64;
    let best_near =
        |f: &LikelihoodField, center: Pose2, xy: f64, xy_step: f64, theta: f64, theta_step: f64| {
            let steps_xy = (xy / xy_step).round() as i64;
            let steps_theta = (theta / theta_step).round() as i64;
            let mut results = Vec::new();
            for t in -steps_theta..=steps_theta {
                for dy in -steps_xy..=steps_xy {
                    for dx in -steps_xy..=steps_xy {
                        let pose = Pose2::new(
                            center.x + dx as f64 * xy_step,
                            center.y + dy as f64 * xy_step,
                            center.theta + t as f64 * theta_step,
                        );
                        results.push((f.log_likelihood(pose, &scan) / n, pose));
                    }
                }
            }
            results
        };
    let best =
        |results: &[(f64, Pose2)]| results.iter().copied().max_by(|a, b| a.0.total_cmp(&b.0));
    // The whole window on a wide field, then finer fields around the best.
    let wide = best_near(
        &coarsest,
        guess,
        config.window_xy_m,
        0.2,
        config.window_theta_rad,
        0.04,
    );
    let (best_wide, wide_pose) = best(&wide)?;
    let rival = wide
        .iter()
        .filter(|(_, p)| p.position().distance_to(wide_pose.position()) > config.ambiguity_radius_m)
        .map(|r| r.0)
        .fold(f64::NEG_INFINITY, f64::max);
    if best_wide - rival < config.ambiguity_margin {
        return None;
    }
    let (_, coarse_pose) = best(&best_near(&coarse, wide_pose, 0.2, 0.05, 0.04, 0.01))?;
    let (best_fine, pose) = best(&best_near(&fine, coarse_pose, 0.05, 0.01, 0.01, 0.005))?;
    (best_fine >= config.min_score).then_some(pose)
}
