//! Sensor models: how well a pose explains a lidar scan on a map. The likelihood field scores
//! each beam end point by its distance to the nearest obstacle (a Gaussian mixed with a uniform
//! term); the course's endpoint model scores the log-odds found at and around the end point.

use crate::geometry::{Point2, Pose2};
use crate::grid::{is_occupied, OccupancyGrid};
use crate::scan::LidarScan;
use serde::{Deserialize, Serialize};

/// A beam ready for scoring, in the robot frame at the scan's reference time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// Where the beam left the sensor (not the robot origin when the robot moved during the
    /// scan).
    pub origin: Point2,
    /// Where it hit.
    pub end: Point2,
}

/// The returns of a scan, every `stride`-th beam, with the motion during the scan removed:
/// each beam is brought from the odometry pose at its own time to the pose at the reference
/// time, so a particle only needs one transform per beam.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PreparedScan {
    /// The reference time the rays are expressed at, µs.
    pub time_us: i64,
    /// The rays.
    pub rays: Vec<Ray>,
}

impl PreparedScan {
    /// Prepares `scan` for scoring at `time_us`, with `odometry_at` giving the odometry pose at
    /// any time (beams whose time it cannot answer use the reference pose).
    pub fn new(
        scan: &LidarScan,
        time_us: i64,
        odometry_at: impl Fn(i64) -> Option<Pose2>,
        stride: usize,
        max_range_m: f32,
    ) -> Self {
        let reference = odometry_at(time_us);
        let rays = scan
            .beams
            .iter()
            .step_by(stride.max(1))
            .filter(|b| scan.is_return(b) && b.range_m <= max_range_m)
            .map(|beam| {
                let motion = match (reference, odometry_at(beam.time_us)) {
                    (Some(r), Some(b)) => r.between(b),
                    _ => Pose2::default(),
                };
                let (range, angle) = (f64::from(beam.range_m), f64::from(beam.angle_rad));
                Ray {
                    origin: motion.position(),
                    end: motion
                        .transform_point(Point2::new(range * angle.cos(), range * angle.sin())),
                }
            })
            .collect();
        Self { time_us, rays }
    }
}

/// Scores poses against a scan.
pub trait SensorModel: Sync {
    /// The log-likelihood of `scan` seen from `pose` (up to a constant shared by all poses).
    fn log_likelihood(&self, pose: Pose2, scan: &PreparedScan) -> f64;
}

/// Which sensor model to use, and its parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorModelConfig {
    /// The model.
    pub kind: SensorModelKind,
    /// Score every `beam_stride`-th beam.
    pub beam_stride: usize,
    /// Beams longer than this are not scored, metres.
    pub max_range_m: f32,
    /// σ of the Gaussian on the end point's distance to the nearest obstacle, metres.
    pub sigma_hit_m: f64,
    /// Weight of the Gaussian term.
    pub z_hit: f64,
    /// Weight of the uniform term (unexplained readings, moving people, glass).
    pub z_rand: f64,
    /// Multiplies each beam's log-likelihood: below 1 it accounts for beams not being
    /// independent and keeps the particle weights from collapsing onto one particle.
    pub beam_weight: f64,
}

/// The closed set of sensor models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SensorModelKind {
    /// Likelihood field on the obstacle distance grid.
    #[default]
    LikelihoodField,
    /// The course's endpoint scoring on the log-odds.
    Endpoint,
}

impl Default for SensorModelConfig {
    fn default() -> Self {
        Self {
            kind: SensorModelKind::LikelihoodField,
            beam_stride: 2,
            max_range_m: 20.0,
            sigma_hit_m: 0.05,
            z_hit: 0.9,
            z_rand: 0.1,
            beam_weight: 0.2,
        }
    }
}

/// The likelihood field's kernel reaches at most this many cells from an obstacle (4σ is 40
/// cells at the finest grid and the default σ): whatever σ and the cell size are, building the
/// field costs at most (2·64 + 1)² cells per occupied cell.
pub const MAX_KERNEL_REACH_CELLS: i64 = 64;

/// The likelihood field: a table of per-cell log-likelihoods of a beam ending there. The
/// Gaussian is cut at 4σ, so each occupied cell only raises the cells within 4σ of it: the
/// field is built by stamping that small kernel around every occupied cell, which is exact and
/// much cheaper than a distance transform of the whole window (occupied cells are few).
#[derive(Debug, Clone)]
pub struct LikelihoodField {
    origin: Point2,
    resolution_m: f64,
    width: usize,
    height: usize,
    log_p: Vec<f32>,
    /// The log-likelihood of an end point far from every obstacle, or off the map.
    floor: f32,
    /// Cell offsets within 4σ and their log-likelihoods, nearest first.
    kernel: Vec<(i64, i64, f32)>,
    /// The weight every beam's log-likelihood carries.
    beam_weight: f64,
}

impl LikelihoodField {
    /// The field of a whole map.
    pub fn new(grid: &OccupancyGrid, config: SensorModelConfig) -> Self {
        let c = &config;
        let log_p_at = |distance_m: f64| {
            let z = distance_m / c.sigma_hit_m;
            let gaussian = if z > 4.0 { 0.0 } else { (-0.5 * z * z).exp() };
            ((c.z_hit * gaussian + c.z_rand).ln() * c.beam_weight) as f32
        };
        let floor = log_p_at(f64::INFINITY);
        let res = grid.resolution_m();
        let reach = ((4.0 * c.sigma_hit_m / res).floor() as i64).clamp(0, MAX_KERNEL_REACH_CELLS);
        let mut kernel: Vec<(i64, i64, f32)> = (-reach..=reach)
            .flat_map(|dy| (-reach..=reach).map(move |dx| (dx, dy)))
            .filter_map(|(dx, dy)| {
                let d = ((dx * dx + dy * dy) as f64).sqrt() * res;
                (d <= 4.0 * c.sigma_hit_m).then(|| (dx, dy, log_p_at(d)))
            })
            .collect();
        kernel.sort_by(|a, b| b.2.total_cmp(&a.2));
        let mut field = Self {
            origin: grid.origin(),
            resolution_m: res,
            width: grid.width(),
            height: grid.height(),
            log_p: vec![floor; grid.cells().len()],
            floor,
            kernel,
            beam_weight: c.beam_weight,
        };
        field.stamp(grid, 0, 0, grid.width(), grid.height());
        field
    }

    /// Recomputes the field within `radius_m` of `center` after the map changed there.
    pub fn refresh(&mut self, grid: &OccupancyGrid, center: Point2, radius_m: f64) {
        let cell = grid.cell_of(center);
        let reach = (radius_m / self.resolution_m).ceil() as i64;
        let clamp_x = |x: i64| x.clamp(0, grid.width() as i64) as usize;
        let clamp_y = |y: i64| y.clamp(0, grid.height() as i64) as usize;
        let (x0, x1) = (
            clamp_x(cell.x.saturating_sub(reach)),
            clamp_x(cell.x.saturating_add(reach + 1)),
        );
        let (y0, y1) = (
            clamp_y(cell.y.saturating_sub(reach)),
            clamp_y(cell.y.saturating_add(reach + 1)),
        );
        if x0 < x1 && y0 < y1 {
            self.stamp(grid, x0, y0, x1, y1);
        }
    }

    /// Rewrites the cells of `[x0, x1) × [y0, y1)` from the occupied cells within 4σ of them.
    fn stamp(&mut self, grid: &OccupancyGrid, x0: usize, y0: usize, x1: usize, y1: usize) {
        for row in self.log_p[y0 * self.width..y1 * self.width].chunks_mut(self.width) {
            row[x0..x1].fill(self.floor);
        }
        let margin = self.kernel.iter().map(|k| k.0.abs()).max().unwrap_or(0) as usize;
        let (sx0, sy0) = (x0.saturating_sub(margin), y0.saturating_sub(margin));
        let (sx1, sy1) = (
            (x1 + margin).min(self.width),
            (y1 + margin).min(self.height),
        );
        let cells = grid.cells();
        for y in sy0..sy1 {
            for x in sx0..sx1 {
                if !is_occupied(cells[y * self.width + x]) {
                    continue;
                }
                for &(dx, dy, value) in &self.kernel {
                    let (tx, ty) = (x as i64 + dx, y as i64 + dy);
                    if tx < x0 as i64 || ty < y0 as i64 || tx >= x1 as i64 || ty >= y1 as i64 {
                        continue;
                    }
                    let target = &mut self.log_p[ty as usize * self.width + tx as usize];
                    *target = target.max(value);
                }
            }
        }
    }

    fn lookup(&self, p: Point2) -> f32 {
        let x = (p.x - self.origin.x) / self.resolution_m;
        let y = (p.y - self.origin.y) / self.resolution_m;
        // Truncation is floor for the non-negative values that pass the test.
        if !(x >= 0.0 && y >= 0.0 && x < self.width as f64 && y < self.height as f64) {
            return self.floor;
        }
        self.log_p[y as usize * self.width + x as usize]
    }
}

impl LikelihoodField {
    /// The field bilinearly interpolated between cell centres: smooth, for refining a pose
    /// below the cell size.
    fn lookup_smooth(&self, p: Point2) -> f32 {
        let x = (p.x - self.origin.x) / self.resolution_m - 0.5;
        let y = (p.y - self.origin.y) / self.resolution_m - 0.5;
        if !(x >= 0.0 && y >= 0.0 && x < (self.width - 1) as f64 && y < (self.height - 1) as f64) {
            return self.floor;
        }
        let (x0, y0) = (x as usize, y as usize);
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let at = |xx: usize, yy: usize| self.log_p[yy * self.width + xx];
        let bottom = at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx;
        let top = at(x0, y0 + 1) * (1.0 - fx) + at(x0 + 1, y0 + 1) * fx;
        bottom * (1.0 - fy) + top * fy
    }

    /// The sum of `lookup` over the end points of `scan` seen from `pose` (generic, so the
    /// particle filter's lookup stays inlined).
    fn sum_over_ends(
        &self,
        pose: Pose2,
        scan: &PreparedScan,
        lookup: impl Fn(&Self, Point2) -> f32,
    ) -> f64 {
        let (s, c) = pose.theta.sin_cos();
        let mut total = 0.0f32;
        for ray in &scan.rays {
            let end = Point2::new(
                pose.x + c * ray.end.x - s * ray.end.y,
                pose.y + s * ray.end.x + c * ray.end.y,
            );
            total += lookup(self, end);
        }
        f64::from(total)
    }

    /// The mean log-likelihood of one beam of `scan` from `pose`, without the beam weight:
    /// 0 when every end point lies on an obstacle, ln z_rand (about −2.3) when none is near
    /// one. How well the map explains a scan, comparable across scans.
    pub fn mean_beam_log_likelihood(&self, pose: Pose2, scan: &PreparedScan) -> f64 {
        if scan.rays.is_empty() {
            return 0.0;
        }
        self.log_likelihood(pose, scan) / (scan.rays.len() as f64 * self.beam_weight)
    }

    /// The smooth log-likelihood of `scan` from `pose`.
    pub fn smooth_log_likelihood(&self, pose: Pose2, scan: &PreparedScan) -> f64 {
        self.sum_over_ends(pose, scan, Self::lookup_smooth)
    }

    /// The pose near `guess` (within ± `xy_m` and ± `theta_rad`) that best explains `scan`
    /// on the smooth field: coordinate steps that halve until they are below a millimetre.
    pub fn refine(&self, guess: Pose2, scan: &PreparedScan, xy_m: f64, theta_rad: f64) -> Pose2 {
        let score = |p: Pose2| self.smooth_log_likelihood(p, scan);
        let (mut best, mut best_score) = (guess, score(guess));
        let (mut step_xy, mut step_theta) = (xy_m / 2.0, theta_rad / 2.0);
        while step_xy > 0.001 {
            let mut improved = false;
            for (dx, dy, dt) in [
                (step_xy, 0.0, 0.0),
                (-step_xy, 0.0, 0.0),
                (0.0, step_xy, 0.0),
                (0.0, -step_xy, 0.0),
                (0.0, 0.0, step_theta),
                (0.0, 0.0, -step_theta),
            ] {
                let p = Pose2::new(best.x + dx, best.y + dy, best.theta + dt);
                if (p.x - guess.x).abs() > xy_m
                    || (p.y - guess.y).abs() > xy_m
                    || (p.theta - guess.theta).abs() > theta_rad
                {
                    continue;
                }
                let s = score(p);
                if s > best_score {
                    (best, best_score, improved) = (p, s, true);
                }
            }
            if !improved {
                step_xy /= 2.0;
                step_theta /= 2.0;
            }
        }
        best
    }
}

impl SensorModel for LikelihoodField {
    fn log_likelihood(&self, pose: Pose2, scan: &PreparedScan) -> f64 {
        self.sum_over_ends(pose, scan, Self::lookup)
    }
}

/// The course's endpoint model: a beam scores the log-odds of its end cell when occupied,
/// else half the log-odds of an occupied cell just before or after it along the beam.
#[derive(Debug, Clone)]
pub struct EndpointModel<'a> {
    grid: &'a OccupancyGrid,
    beam_weight: f64,
}

impl<'a> EndpointModel<'a> {
    /// The model on a map.
    pub fn new(grid: &'a OccupancyGrid, config: &SensorModelConfig) -> Self {
        Self {
            grid,
            beam_weight: config.beam_weight,
        }
    }
}

impl SensorModel for EndpointModel<'_> {
    fn log_likelihood(&self, pose: Pose2, scan: &PreparedScan) -> f64 {
        let mut score = 0.0;
        let step_m = self.grid.resolution_m();
        for ray in &scan.rays {
            let (origin, end) = (
                pose.transform_point(ray.origin),
                pose.transform_point(ray.end),
            );
            let length = origin.distance_to(end).max(1e-9);
            let (ux, uy) = ((end.x - origin.x) / length, (end.y - origin.y) / length);
            let odds_at = |k: f64| {
                self.grid
                    .get(self.grid.cell_of(Point2::new(
                        end.x + k * step_m * ux,
                        end.y + k * step_m * uy,
                    )))
                    .filter(|&v| is_occupied(v))
                    .map_or(0.0, f64::from)
            };
            let here = odds_at(0.0);
            score += if here > 0.0 {
                here
            } else {
                0.5 * odds_at(-1.0).max(odds_at(1.0))
            };
        }
        // The course weights particles by the score itself; here the score is raised to
        // beam_weight × rays, as sharp as the likelihood field.
        (1.0 + score).ln() * self.beam_weight * scan.rays.len().max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Cell;
    use crate::scan::Beam;

    /// A 4 m × 4 m room at 5 cm with walls on all sides.
    fn room() -> OccupancyGrid {
        crate::test_support::walled_room(80, 80, Point2::new(-2.0, -2.0))
    }

    #[test]
    fn refining_an_offset_guess_comes_back_to_the_true_pose() {
        let grid = room();
        let truth = Pose2::new(0.3, -0.4, 0.2);
        let scan = crate::test_support::synthetic_scan(&grid, truth, 180, 0);
        let prepared = PreparedScan::new(&scan, 0, |_| Some(Pose2::default()), 1, 10.0);
        let field = LikelihoodField::new(&grid, SensorModelConfig::default());
        let guess = Pose2::new(0.34, -0.43, 0.215);
        let refined = field.refine(guess, &prepared, 0.1, 0.01);
        let (off, left) = (
            guess.position().distance_to(truth.position()),
            refined.position().distance_to(truth.position()),
        );
        assert!(
            left < 0.015 && left < off / 3.0,
            "{refined:?}: {left} m from the truth"
        );
        assert!((refined.theta - truth.theta).abs() < 0.01, "{refined:?}");
        // The window bounds the answer.
        let bounded = field.refine(guess, &prepared, 0.01, 0.001);
        assert!((bounded.x - guess.x).abs() <= 0.01 + 1e-12, "{bounded:?}");
        assert!(
            (bounded.theta - guess.theta).abs() <= 0.001 + 1e-12,
            "{bounded:?}"
        );
    }

    #[test]
    fn true_pose_scores_best_in_both_models() {
        let grid = room();
        let truth = Pose2::new(0.3, -0.4, 0.2);
        let scan = crate::test_support::synthetic_scan(&grid, truth, 90, 0);
        let prepared = PreparedScan::new(&scan, 0, |_| Some(Pose2::default()), 1, 10.0);
        let field = LikelihoodField::new(&grid, SensorModelConfig::default());
        let endpoint = EndpointModel::new(&grid, &SensorModelConfig::default());
        for model in [&field as &dyn SensorModel, &endpoint] {
            let best = model.log_likelihood(truth, &prepared);
            for off in [
                Pose2::new(0.4, -0.4, 0.2),
                Pose2::new(0.3, -0.2, 0.2),
                Pose2::new(0.3, -0.4, 0.4),
            ] {
                assert!(best > model.log_likelihood(off, &prepared), "{off:?}");
            }
        }
    }

    #[test]
    fn stamped_field_equals_the_field_of_the_exact_distance_transform() {
        let mut grid = room();
        grid.set(Cell::new(33, 47), 100);
        grid.set(Cell::new(34, 47), 100);
        let config = SensorModelConfig::default();
        let field = LikelihoodField::new(&grid, config.clone());
        let distances = crate::planning::ObstacleDistanceGrid::exact(&grid);
        for (i, &value) in field.log_p.iter().enumerate() {
            let z = distances.at_index(i) / config.sigma_hit_m;
            let gaussian = if z > 4.0 { 0.0 } else { (-0.5 * z * z).exp() };
            let expected =
                ((config.z_hit * gaussian + config.z_rand).ln() * config.beam_weight) as f32;
            assert!(
                (value - expected).abs() < 1e-6,
                "cell {i}: {value} vs {expected}"
            );
        }
    }

    #[test]
    fn the_kernel_is_bounded_whatever_sigma_and_the_cell_size() {
        let grid = OccupancyGrid::new(8, 8, crate::grid::MIN_RESOLUTION_M, Point2::default())
            .expect("grid");
        let config = SensorModelConfig {
            sigma_hit_m: 1e6,
            ..Default::default()
        };
        let field = LikelihoodField::new(&grid, config);
        let side = (2 * MAX_KERNEL_REACH_CELLS + 1) as usize;
        assert!(field.kernel.len() <= side * side, "{}", field.kernel.len());
    }

    #[test]
    fn refreshed_window_equals_a_full_recompute() {
        let mut grid = room();
        let config = SensorModelConfig::default();
        let mut field = LikelihoodField::new(&grid, config.clone());
        for x in 30..50 {
            grid.set(Cell::new(x, 40), 100);
        }
        field.refresh(&grid, Point2::new(0.0, 0.0), 0.8);
        let full = LikelihoodField::new(&grid, config);
        assert_eq!(field.log_p, full.log_p);
    }

    #[test]
    fn moving_scan_is_deskewed_by_odometry() {
        let scan = LidarScan {
            time_us: 100,
            beams: vec![Beam {
                range_m: 1.0,
                angle_rad: 0.0,
                time_us: 0,
            }],
            max_range_m: 10.0,
        };
        // The robot drove 0.5 m forward between the beam (t = 0) and the reference (t = 100).
        let odometry = |t: i64| Some(Pose2::new(t as f64 * 0.005, 0.0, 0.0));
        let prepared = PreparedScan::new(&scan, 100, odometry, 1, 10.0);
        let ray = prepared.rays[0];
        assert!((ray.origin.x + 0.5).abs() < 1e-12 && (ray.end.x - 0.5).abs() < 1e-12);
    }
}
