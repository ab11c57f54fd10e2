//! The odometry action model: the motion between two odometry poses as rotation–translation–
//! rotation (Thrun et al., Probabilistic Robotics §5.4), each part perturbed by Gaussian noise
//! in the course's simplified form — its variance grows with that part alone
//! (σ_rot = √(k1·|δrot|), σ_trans = √(k2·|δtrans|)), without Thrun's cross terms.

use crate::geometry::{wrap_angle, Pose2};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// How particles move between two odometry readings.
pub trait MotionModel {
    /// A sample of where a robot at `pose` ends up when odometry moved `from` → `to`.
    fn sample<R: Rng + ?Sized>(&self, pose: Pose2, from: Pose2, to: Pose2, rng: &mut R) -> Pose2;
}

/// Noise parameters of [`OdometryModel`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OdometryModelConfig {
    /// Rotation noise: σ_rot = √(k1·|δrot|), with δrot in radians.
    pub k1: f64,
    /// Translation noise: σ_trans = √(k2·|δtrans|), with δtrans in metres.
    pub k2: f64,
    /// Below this translation the motion is a turn in place: no first rotation is read from
    /// the (noisy) direction of a tiny displacement. Metres.
    pub min_translation_m: f64,
}

impl Default for OdometryModelConfig {
    fn default() -> Self {
        Self {
            k1: 0.005,
            k2: 0.025,
            min_translation_m: 1e-4,
        }
    }
}

/// The rotation–translation–rotation decomposition of a motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rtr {
    /// First rotation, radians.
    pub rot1_rad: f64,
    /// Translation, metres; negative when driving backwards.
    pub trans_m: f64,
    /// Second rotation, radians.
    pub rot2_rad: f64,
}

impl Rtr {
    /// Decomposes the motion `from` → `to`. Backward driving gives a negative translation and
    /// a small first rotation, not a half turn each way.
    pub fn between(from: Pose2, to: Pose2, min_translation_m: f64) -> Self {
        let (dx, dy) = (to.x - from.x, to.y - from.y);
        let distance = dx.hypot(dy);
        let dtheta = wrap_angle(to.theta - from.theta);
        if distance < min_translation_m {
            return Self {
                rot1_rad: 0.0,
                trans_m: 0.0,
                rot2_rad: dtheta,
            };
        }
        let mut rot1 = wrap_angle(dy.atan2(dx) - from.theta);
        let mut trans = distance;
        if rot1.abs() > std::f64::consts::FRAC_PI_2 {
            rot1 = wrap_angle(rot1 + std::f64::consts::PI);
            trans = -distance;
        }
        Self {
            rot1_rad: rot1,
            trans_m: trans,
            rot2_rad: wrap_angle(dtheta - rot1),
        }
    }

    /// Applies the motion to `pose`.
    pub fn apply(&self, pose: Pose2) -> Pose2 {
        let heading = pose.theta + self.rot1_rad;
        Pose2::new(
            pose.x + self.trans_m * heading.cos(),
            pose.y + self.trans_m * heading.sin(),
            heading + self.rot2_rad,
        )
    }
}

/// The odometry action model.
#[derive(Debug, Clone)]
pub struct OdometryModel {
    config: OdometryModelConfig,
}

impl OdometryModel {
    /// A model with the given noise.
    pub fn new(config: OdometryModelConfig) -> Self {
        Self { config }
    }

    /// The noise parameters.
    pub fn config(&self) -> &OdometryModelConfig {
        &self.config
    }
}

impl MotionModel for OdometryModel {
    fn sample<R: Rng + ?Sized>(&self, pose: Pose2, from: Pose2, to: Pose2, rng: &mut R) -> Pose2 {
        let motion = Rtr::between(from, to, self.config.min_translation_m);
        if motion.trans_m == 0.0 && motion.rot2_rad == 0.0 {
            // No motion, no spread: a robot standing still does not diffuse.
            return pose;
        }
        let mut noise = |variance: f64| variance.sqrt() * rng.sample::<f64, _>(StandardNormal);
        let noisy = Rtr {
            rot1_rad: motion.rot1_rad + noise(self.config.k1 * motion.rot1_rad.abs()),
            trans_m: motion.trans_m + noise(self.config.k2 * motion.trans_m.abs()),
            rot2_rad: motion.rot2_rad + noise(self.config.k1 * motion.rot2_rad.abs()),
        };
        noisy.apply(pose)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::SeedableRng;

    #[test]
    fn decomposition_reproduces_the_motion_forwards_and_backwards() {
        let from = Pose2::new(1.0, 2.0, 0.3);
        for to in [
            Pose2::new(1.5, 2.2, 0.9),
            Pose2::new(0.5, 1.8, 0.2),
            Pose2::new(1.0, 2.0, -1.0),
        ] {
            let m = Rtr::between(from, to, 1e-4);
            let back = m.apply(from);
            assert!((back.x - to.x).abs() < 1e-12 && (back.y - to.y).abs() < 1e-12);
            assert!(wrap_angle(back.theta - to.theta).abs() < 1e-12);
        }
        let backwards = Rtr::between(Pose2::new(0.0, 0.0, 0.0), Pose2::new(-0.2, 0.0, 0.0), 1e-4);
        assert!(backwards.trans_m < 0.0 && backwards.rot1_rad.abs() < 1e-12);
    }

    #[test]
    fn no_motion_leaves_particles_in_place() {
        let model = OdometryModel::new(OdometryModelConfig::default());
        let mut rng = StdRng::seed_from_u64(1);
        let odom = Pose2::new(3.0, 1.0, 0.5);
        let pose = Pose2::new(-1.0, 0.0, 2.0);
        assert_eq!(model.sample(pose, odom, odom, &mut rng), pose);
    }

    #[test]
    fn cloud_spreads_as_the_noise_model_predicts() {
        let model = OdometryModel::new(OdometryModelConfig::default());
        let mut rng = StdRng::seed_from_u64(9);
        let (from, to) = (Pose2::new(0.0, 0.0, 0.0), Pose2::new(1.0, 0.0, 0.0));
        let samples: Vec<Pose2> = (0..20_000)
            .map(|_| model.sample(Pose2::default(), from, to, &mut rng))
            .collect();
        let n = samples.len() as f64;
        let mean_x = samples.iter().map(|p| p.x).sum::<f64>() / n;
        let var_x = samples.iter().map(|p| (p.x - mean_x).powi(2)).sum::<f64>() / n;
        let var_theta = samples.iter().map(|p| p.theta.powi(2)).sum::<f64>() / n;
        // Straight 1 m: σ_trans² = k2·1 = 0.025, no rotation so no heading noise.
        assert!((mean_x - 1.0).abs() < 0.01, "{mean_x}");
        assert!((var_x - 0.025).abs() < 0.002, "{var_x}");
        assert!(var_theta < 1e-12);
        // A turn in place of 1 rad: σ_rot2² = k1·1 = 0.005.
        let turned: Vec<f64> = (0..20_000)
            .map(|_| {
                model
                    .sample(Pose2::default(), from, Pose2::new(0.0, 0.0, 1.0), &mut rng)
                    .theta
            })
            .collect();
        let var = turned.iter().map(|t| (t - 1.0).powi(2)).sum::<f64>() / n;
        assert!((var - 0.005).abs() < 0.0005, "{var}");
    }
}
