//! The particle filter of Monte Carlo localization: weights kept in log space, normalisation,
//! N_eff, low-variance resampling, the weighted mean pose, initialisation at a pose or over all
//! free space, and augmented MCL's random particles for kidnapped-robot recovery.

use super::action_model::MotionModel;
use super::sensor_model::{PreparedScan, SensorModel};
use crate::geometry::{wrap_angle, Pose2};
use crate::grid::{is_free, OccupancyGrid};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Parameters of the filter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ParticleFilterConfig {
    /// Number of particles.
    pub particles: usize,
    /// Resample when N_eff falls below this fraction of the particle count.
    pub resample_below_fraction: f64,
    /// σ of the initial cloud around a given pose, metres.
    pub initial_sigma_xy_m: f64,
    /// σ of the initial cloud's heading, radians.
    pub initial_sigma_theta_rad: f64,
    /// Updates after a global initialisation that always resample and jitter.
    pub burn_in_scans: usize,
    /// Inject random particles when the recent likelihood drops (augmented MCL).
    pub augmented: bool,
    /// Smoothing rate of the long-term likelihood average.
    pub alpha_slow: f64,
    /// Smoothing rate of the short-term likelihood average.
    pub alpha_fast: f64,
    /// Seed of the filter's random numbers.
    pub seed: u64,
    /// Score particles on all cores (results are identical to one core).
    pub parallel: bool,
}

impl Default for ParticleFilterConfig {
    fn default() -> Self {
        Self {
            particles: 500,
            resample_below_fraction: 0.5,
            initial_sigma_xy_m: 0.02,
            initial_sigma_theta_rad: 0.02,
            burn_in_scans: 5,
            augmented: false,
            alpha_slow: 0.001,
            alpha_fast: 0.1,
            seed: 1,
            parallel: false,
        }
    }
}

/// One hypothesis of the robot pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Particle {
    /// The pose.
    pub pose: Pose2,
    /// Normalised log weight (the weights' exponentials sum to 1).
    pub log_weight: f64,
}

/// The particle filter.
#[derive(Debug, Clone)]
pub struct ParticleFilter {
    config: ParticleFilterConfig,
    particles: Vec<Particle>,
    rng: StdRng,
    /// Free cells to draw random particles from (global initialisation, augmented MCL).
    free_cells: Vec<Pose2>,
    burn_in_left: usize,
    w_slow: f64,
    w_fast: f64,
    scratch: Vec<f64>,
}

impl ParticleFilter {
    /// A filter with all particles at the origin until initialised.
    pub fn new(config: ParticleFilterConfig) -> Self {
        let n = config.particles.max(1);
        let rng = StdRng::seed_from_u64(config.seed);
        Self {
            particles: vec![
                Particle {
                    pose: Pose2::default(),
                    log_weight: -(n as f64).ln(),
                };
                n
            ],
            config,
            rng,
            free_cells: Vec::new(),
            burn_in_left: 0,
            w_slow: 0.0,
            w_fast: 0.0,
            scratch: Vec::new(),
        }
    }

    /// The parameters.
    pub fn config(&self) -> &ParticleFilterConfig {
        &self.config
    }

    /// The particles.
    pub fn particles(&self) -> &[Particle] {
        &self.particles
    }

    /// Spreads the particles around `pose` with the configured σ.
    pub fn initialize_at(&mut self, pose: Pose2) {
        let uniform = -(self.particles.len() as f64).ln();
        for p in &mut self.particles {
            p.pose = pose;
            p.log_weight = uniform;
        }
        self.roughen();
        self.burn_in_left = 0;
    }

    /// Spreads the particles uniformly over the free cells of `grid` (global localization);
    /// the next `burn_in_scans` updates (the robot meant to stand still) resample every time
    /// and jitter the copies, so the cloud can condense with no motion to spread it.
    pub fn initialize_global(&mut self, grid: &OccupancyGrid) {
        self.remember_free_space(grid);
        let uniform = -(self.particles.len() as f64).ln();
        for i in 0..self.particles.len() {
            let pose = self.random_free_pose();
            self.particles[i] = Particle {
                pose,
                log_weight: uniform,
            };
        }
        self.burn_in_left = self.config.burn_in_scans;
    }

    /// Records where random particles may be drawn (needed for augmented MCL).
    pub fn remember_free_space(&mut self, grid: &OccupancyGrid) {
        self.free_cells = (0..grid.cells().len())
            .filter(|&i| is_free(grid.cells()[i]))
            .map(|i| {
                let c = grid.cell_center(grid.cell_at_index(i));
                Pose2::new(c.x, c.y, 0.0)
            })
            .collect();
    }

    fn random_free_pose(&mut self) -> Pose2 {
        let theta = self
            .rng
            .random_range(-std::f64::consts::PI..std::f64::consts::PI);
        if self.free_cells.is_empty() {
            return Pose2::new(0.0, 0.0, theta);
        }
        let cell = self.free_cells[self.rng.random_range(0..self.free_cells.len())];
        Pose2::new(cell.x, cell.y, theta)
    }

    /// One filter step: move every particle by the odometry motion `from` → `to`, weigh it with
    /// the scan, resample when N_eff is low, and return the weighted mean pose.
    pub fn update<M: MotionModel, S: SensorModel>(
        &mut self,
        from: Pose2,
        to: Pose2,
        scan: &PreparedScan,
        motion: &M,
        sensor: &S,
    ) -> Pose2 {
        let burning_in = self.burn_in_left > 0;
        self.burn_in_left = self.burn_in_left.saturating_sub(1);
        for p in &mut self.particles {
            p.pose = motion.sample(p.pose, from, to, &mut self.rng);
        }
        self.weigh(scan, sensor);
        if burning_in
            || self.n_eff() < self.config.resample_below_fraction * self.particles.len() as f64
        {
            self.resample();
        }
        if burning_in {
            self.roughen();
        }
        self.mean_pose()
    }

    /// Jitters every particle by the initial σ: without motion, resampled copies would
    /// otherwise never spread to refine a global estimate.
    fn roughen(&mut self) {
        let (sxy, st) = (
            self.config.initial_sigma_xy_m,
            self.config.initial_sigma_theta_rad,
        );
        for p in &mut self.particles {
            let mut n = || self.rng.sample::<f64, _>(StandardNormal);
            p.pose = Pose2::new(
                p.pose.x + sxy * n(),
                p.pose.y + sxy * n(),
                p.pose.theta + st * n(),
            );
        }
    }

    /// Moves every particle by the rigid motion that takes `from` to `to` (a correction of
    /// the estimate, applied to the whole cloud).
    pub fn shift(&mut self, from: Pose2, to: Pose2) {
        let motion = from.between(to);
        for p in &mut self.particles {
            let relative = from.between(p.pose);
            p.pose = from.compose(motion).compose(relative);
        }
    }

    /// Moves the particles by odometry alone (action-only mode).
    pub fn predict<M: MotionModel>(&mut self, from: Pose2, to: Pose2, motion: &M) -> Pose2 {
        for p in &mut self.particles {
            p.pose = motion.sample(p.pose, from, to, &mut self.rng);
        }
        self.mean_pose()
    }

    /// Multiplies the weights by the scan's likelihood and normalises, all in log space.
    fn weigh<S: SensorModel>(&mut self, scan: &PreparedScan, sensor: &S) {
        let mut likelihoods = std::mem::take(&mut self.scratch);
        likelihoods.clear();
        if self.config.parallel {
            self.particles
                .par_iter()
                .map(|p| sensor.log_likelihood(p.pose, scan))
                .collect_into_vec(&mut likelihoods);
        } else {
            likelihoods.extend(
                self.particles
                    .iter()
                    .map(|p| sensor.log_likelihood(p.pose, scan)),
            );
        }
        if self.config.augmented {
            // Average likelihood per beam, so that its exponential stays in range.
            let beams = scan.rays.len().max(1) as f64;
            let mean = likelihoods.iter().sum::<f64>() / (likelihoods.len() as f64 * beams);
            let w_avg = mean.exp();
            if self.w_slow == 0.0 {
                (self.w_slow, self.w_fast) = (w_avg, w_avg);
            }
            self.w_slow += self.config.alpha_slow * (w_avg - self.w_slow);
            self.w_fast += self.config.alpha_fast * (w_avg - self.w_fast);
        }
        for (p, l) in self.particles.iter_mut().zip(&likelihoods) {
            p.log_weight += l;
        }
        self.scratch = likelihoods;
        self.normalize();
    }

    /// Shifts the log weights so that their exponentials sum to 1 (log-sum-exp, no underflow).
    fn normalize(&mut self) {
        let max = self
            .particles
            .iter()
            .map(|p| p.log_weight)
            .fold(f64::NEG_INFINITY, f64::max);
        if !max.is_finite() {
            let uniform = -(self.particles.len() as f64).ln();
            self.particles
                .iter_mut()
                .for_each(|p| p.log_weight = uniform);
            return;
        }
        let sum: f64 = self
            .particles
            .iter()
            .map(|p| (p.log_weight - max).exp())
            .sum();
        let log_total = max + sum.ln();
        self.particles
            .iter_mut()
            .for_each(|p| p.log_weight -= log_total);
    }

    /// The effective sample size 1 / Σ w².
    pub fn n_eff(&self) -> f64 {
        1.0 / self
            .particles
            .iter()
            .map(|p| (2.0 * p.log_weight).exp())
            .sum::<f64>()
    }

    /// Low-variance (systematic) resampling; with augmented MCL, a share
    /// max(0, 1 − w_fast / w_slow) of the new particles is drawn uniformly from free space.
    pub fn resample(&mut self) {
        let n = self.particles.len();
        let inject = if self.config.augmented && self.w_slow > 0.0 && !self.free_cells.is_empty() {
            (1.0 - self.w_fast / self.w_slow).max(0.0)
        } else {
            0.0
        };
        let step = 1.0 / n as f64;
        let mut target = self.rng.random_range(0.0..step);
        let mut cumulative = self.particles[0].log_weight.exp();
        let mut i = 0;
        let mut resampled = Vec::with_capacity(n);
        let uniform = -(n as f64).ln();
        for _ in 0..n {
            while target > cumulative && i + 1 < n {
                i += 1;
                cumulative += self.particles[i].log_weight.exp();
            }
            resampled.push(Particle {
                pose: self.particles[i].pose,
                log_weight: uniform,
            });
            target += step;
        }
        if inject > 0.0 {
            for p in &mut resampled {
                if self.rng.random_bool(inject.min(1.0)) {
                    p.pose = self.random_free_pose();
                }
            }
        }
        self.particles = resampled;
    }

    /// The weighted RMS distance of the particles from their weighted mean position, metres:
    /// small once the cloud has settled on one pose.
    pub fn spread_m(&self) -> f64 {
        let mean = self.mean_pose().position();
        self.particles
            .iter()
            .map(|p| p.log_weight.exp() * p.pose.position().distance_to(mean).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    /// The weighted mean pose, with the circular mean of the headings.
    pub fn mean_pose(&self) -> Pose2 {
        let (mut x, mut y, mut s, mut c) = (0.0, 0.0, 0.0, 0.0);
        for p in &self.particles {
            let w = p.log_weight.exp();
            x += w * p.pose.x;
            y += w * p.pose.y;
            s += w * p.pose.theta.sin();
            c += w * p.pose.theta.cos();
        }
        Pose2::new(x, y, wrap_angle(s.atan2(c)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Point2;
    use crate::localization::action_model::{OdometryModel, OdometryModelConfig};
    use crate::localization::sensor_model::{LikelihoodField, SensorModelConfig};
    use crate::scan::LidarScan;
    use crate::test_support::{fill_block, walled_room};

    fn prepared(scan: &LidarScan) -> PreparedScan {
        PreparedScan::new(scan, 0, |_| Some(Pose2::default()), 1, 10.0)
    }

    /// An L-shaped 6 m × 4 m room with a pillar: no symmetry to be fooled by.
    fn asymmetric_room() -> OccupancyGrid {
        let mut g = walled_room(120, 80, Point2::new(0.0, 0.0));
        fill_block(&mut g, 80, 120, 50, 80);
        fill_block(&mut g, 30, 36, 20, 26);
        g
    }

    fn synthetic_scan(grid: &OccupancyGrid, pose: Pose2, beams: usize) -> LidarScan {
        crate::test_support::synthetic_scan(grid, pose, beams, 0)
    }

    #[test]
    fn the_spread_is_centimetres_around_a_pose_and_metres_over_a_room() {
        let mut pf = ParticleFilter::new(ParticleFilterConfig::default());
        pf.initialize_at(Pose2::new(1.0, 1.0, 0.0));
        // Two axes of σ = 2 cm.
        assert!(
            (pf.spread_m() - 0.02 * 2f64.sqrt()).abs() < 0.005,
            "{}",
            pf.spread_m()
        );
        pf.initialize_global(&asymmetric_room());
        assert!(pf.spread_m() > 1.0, "{}", pf.spread_m());
    }

    #[test]
    fn a_shift_moves_the_cloud_rigidly_with_its_estimate() {
        let mut filter = ParticleFilter::new(ParticleFilterConfig::default());
        filter.initialize_at(Pose2::new(1.0, 2.0, 0.5));
        let (from, to) = (filter.mean_pose(), Pose2::new(1.05, 1.97, 0.52));
        let before: Vec<Pose2> = filter.particles().iter().map(|p| p.pose).collect();
        filter.shift(from, to);
        let after = filter.mean_pose();
        assert!(
            after.position().distance_to(to.position()) < 1e-9,
            "{after:?}"
        );
        assert!((after.theta - to.theta).abs() < 1e-9, "{after:?}");
        // Each particle keeps its place relative to the estimate.
        for (b, p) in before.iter().zip(filter.particles()) {
            let (was, is) = (from.between(*b), to.between(p.pose));
            assert!(was.position().distance_to(is.position()) < 1e-9);
            assert!((was.theta - is.theta).abs() < 1e-9);
        }
    }

    #[test]
    fn log_weights_do_not_underflow() {
        let mut pf = ParticleFilter::new(ParticleFilterConfig {
            particles: 3,
            ..ParticleFilterConfig::default()
        });
        pf.particles[0].log_weight = -5000.0;
        pf.particles[1].log_weight = -5001.0;
        pf.particles[2].log_weight = -9000.0;
        pf.normalize();
        let total: f64 = pf.particles.iter().map(|p| p.log_weight.exp()).sum();
        assert!((total - 1.0).abs() < 1e-12);
        assert!(pf.particles[0].log_weight > pf.particles[1].log_weight);
        assert!((pf.n_eff() - 1.0 / (0.731f64.powi(2) + 0.269f64.powi(2))).abs() < 0.01);
    }

    #[test]
    fn low_variance_resampling_keeps_heavy_particles_in_proportion() {
        let mut pf = ParticleFilter::new(ParticleFilterConfig {
            particles: 1000,
            ..ParticleFilterConfig::default()
        });
        for (i, p) in pf.particles.iter_mut().enumerate() {
            p.pose = Pose2::new(i as f64, 0.0, 0.0);
            p.log_weight = if i < 250 {
                (0.003f64).ln()
            } else {
                (0.25f64 / 750.0).ln()
            };
        }
        pf.normalize();
        pf.resample();
        let heavy = pf.particles.iter().filter(|p| p.pose.x < 250.0).count();
        assert!((745..=755).contains(&heavy), "{heavy}");
    }

    #[test]
    fn mean_heading_is_circular() {
        let mut pf = ParticleFilter::new(ParticleFilterConfig {
            particles: 2,
            ..ParticleFilterConfig::default()
        });
        pf.particles[0].pose = Pose2::new(0.0, 0.0, 3.1);
        pf.particles[1].pose = Pose2::new(2.0, 0.0, -3.1);
        let mean = pf.mean_pose();
        assert!((mean.theta.abs() - std::f64::consts::PI).abs() < 1e-9);
        assert!((mean.x - 1.0).abs() < 1e-12);
    }

    #[test]
    fn robot_in_a_corridor_stays_localized_while_driving() {
        let grid = asymmetric_room();
        let field = LikelihoodField::new(&grid, SensorModelConfig::default());
        let motion = OdometryModel::new(OdometryModelConfig::default());
        let mut pf = ParticleFilter::new(ParticleFilterConfig {
            particles: 300,
            ..ParticleFilterConfig::default()
        });
        let mut truth = Pose2::new(1.0, 1.0, 0.0);
        pf.initialize_at(truth);
        // Odometry that overestimates distance by 10 %: the filter must correct it.
        let mut odom = truth;
        for _ in 0..30 {
            let step = Pose2::new(0.1, 0.0, 0.02);
            let next_truth = truth.compose(step);
            let next_odom = odom.compose(Pose2::new(0.11, 0.0, 0.02));
            let scan = synthetic_scan(&grid, next_truth, 90);
            let estimate = pf.update(odom, next_odom, &prepared(&scan), &motion, &field);
            truth = next_truth;
            odom = next_odom;
            let error = estimate.position().distance_to(truth.position());
            assert!(error < 0.08, "lost the robot: {error} m");
        }
    }

    #[test]
    fn global_localization_converges_in_a_non_symmetric_room() {
        let grid = asymmetric_room();
        // A wider σ than for tracking, so that a coarse cloud of 10,000 particles finds the basin.
        let sensor = SensorModelConfig {
            sigma_hit_m: 0.1,
            ..SensorModelConfig::default()
        };
        let field = LikelihoodField::new(&grid, sensor);
        let motion = OdometryModel::new(OdometryModelConfig::default());
        let mut pf = ParticleFilter::new(ParticleFilterConfig {
            particles: 10_000,
            seed: 4,
            ..ParticleFilterConfig::default()
        });
        pf.initialize_global(&grid);
        // Five scans standing still (the burn-in), then the robot turns in place.
        let mut truth = Pose2::new(4.2, 1.1, 2.0);
        let mut odom = Pose2::default();
        let mut estimate = Pose2::default();
        for step in 0..15 {
            let turn = if step < 5 { 0.0 } else { 0.1 };
            let next_odom = odom.compose(Pose2::new(0.0, 0.0, turn));
            truth = truth.compose(Pose2::new(0.0, 0.0, turn));
            let scan = synthetic_scan(&grid, truth, 120);
            estimate = pf.update(odom, next_odom, &prepared(&scan), &motion, &field);
            odom = next_odom;
        }
        let error = estimate.position().distance_to(truth.position());
        assert!(
            error < 0.1,
            "global localization ended {error} m away at {estimate:?}"
        );
        assert!(wrap_angle(estimate.theta - truth.theta).abs() < 0.1);
    }

    #[test]
    fn augmented_mcl_recovers_a_kidnapped_robot() {
        let grid = asymmetric_room();
        let field = LikelihoodField::new(&grid, SensorModelConfig::default());
        let motion = OdometryModel::new(OdometryModelConfig::default());
        let mut pf = ParticleFilter::new(ParticleFilterConfig {
            particles: 3000,
            augmented: true,
            seed: 8,
            ..ParticleFilterConfig::default()
        });
        pf.remember_free_space(&grid);
        let before = Pose2::new(1.0, 1.0, 0.0);
        pf.initialize_at(before);
        let scan = synthetic_scan(&grid, before, 120);
        for _ in 0..5 {
            pf.update(
                Pose2::default(),
                Pose2::default(),
                &prepared(&scan),
                &motion,
                &field,
            );
        }
        // Kidnapped: the robot is carried across the room without odometry.
        let mut after = Pose2::new(4.5, 1.5, -1.0);
        let mut odom = Pose2::default();
        let mut estimate = before;
        for k in 0..60 {
            // Turning while shuffling forwards and back, as a robot does when it is lost.
            let step = Pose2::new(if k % 2 == 0 { 0.05 } else { -0.05 }, 0.0, 0.1);
            let next_odom = odom.compose(step);
            after = after.compose(step);
            let scan = synthetic_scan(&grid, after, 120);
            estimate = pf.update(odom, next_odom, &prepared(&scan), &motion, &field);
            odom = next_odom;
        }
        let error = estimate.position().distance_to(after.position());
        assert!(error < 0.15, "not recovered: {error} m at {estimate:?}");
    }
}
