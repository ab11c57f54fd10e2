//! What the map takes in: a sighting of a crate or a cone, the covariance a sighting's range
//! and bearing give it, and the checks that make it a `Measurement`.

use mbot_firmware::bounds::{check, OutOfRange};
use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::geometry::{Point2, Pose2};
use crate::perception::ConeColour;

/// Positions further than this from the origin are refused, m: no arena is a kilometre wide.
const MAX_COORDINATE_M: f64 = 1000.0;
/// A sighting's stds lie within this range, m: tighter is a bug upstream, looser says nothing.
const SIGHTING_STD_M: (f64, f64) = (1e-4, 10.0);
/// A sighting's largest std is at most this many times its smallest. Bounding the condition
/// number keeps every sum of covariances (or of their inverses) invertible in floating point.
const MAX_STD_RATIO: f64 = 1000.0;
/// The longest range [`sighting_covariance`] accepts, m.
const MAX_RANGE_M: f64 = 100.0;

/// How uncertain a sighting's centre is: a tag's pose from one image is good across the line of
/// sight and poor along it, and both worsen with range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SightingNoiseConfig {
    /// Std on both axes at zero range (corner quantisation, the tag's print, the crate's size), m.
    pub floor_std_m: f64,
    /// Along the line of sight the std grows by this times the range squared: depth comes from
    /// the tag's apparent size, 1/m.
    pub range_std_per_m2: f64,
    /// Across it, by the range times this (the bearing's and the robot heading's error), rad.
    pub bearing_std_rad: f64,
}

impl Default for SightingNoiseConfig {
    /// 1.5 cm along and across the line of sight at 1 m, 4.5 cm along it at 2 m.
    fn default() -> Self {
        SightingNoiseConfig {
            floor_std_m: 0.005,
            range_std_per_m2: 0.01,
            bearing_std_rad: 0.01,
        }
    }
}

impl SightingNoiseConfig {
    /// Floor 0.1 mm…1 m, range growth 0…1 /m, bearing 0…0.5 rad.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("floor_std_m", self.floor_std_m, SIGHTING_STD_M.0, 1.0)?;
        check("range_std_per_m2", self.range_std_per_m2, 0.0, 1.0)?;
        check("bearing_std_rad", self.bearing_std_rad, 0.0, 0.5)
    }
}

/// One thing seen in one camera frame, in the map frame. The frame's number and time come with
/// the [`LandmarkMap::update`](super::LandmarkMap::update) that brings it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum Sighting {
    /// A crate, through one of its tags: the tag's pose moved half the crate inwards.
    Crate {
        /// The tag's ID in tag36h11 (0…586).
        tag_id: u32,
        /// The crate's centre, map frame, m.
        centre: Point2,
        /// The centre's covariance, m² (see [`sighting_covariance`]).
        #[serde(with = "rows")]
        covariance: Matrix2<f64>,
        /// The colour of the cone seen on the crate in this frame, if one was.
        cone: Option<ConeColour>,
    },
    /// A cone on the floor: a drop-off (blue, yellow), or a red or green one.
    Cone {
        /// Its colour.
        colour: ConeColour,
        /// Its position, map frame, m.
        position: Point2,
        /// The position's covariance, m².
        #[serde(with = "rows")]
        covariance: Matrix2<f64>,
    },
}

/// nalgebra is built without serde here: a covariance travels as its rows.
mod rows {
    use nalgebra::Matrix2;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(m: &Matrix2<f64>, s: S) -> Result<S::Ok, S::Error> {
        [[m[(0, 0)], m[(0, 1)]], [m[(1, 0)], m[(1, 1)]]].serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Matrix2<f64>, D::Error> {
        let [[xx, xy], [yx, yy]] = <[[f64; 2]; 2]>::deserialize(d)?;
        Ok(Matrix2::new(xx, xy, yx, yy))
    }
}

/// The covariance of a sighting's centre in the map frame, m²: `range_m` and `bearing_rad`
/// (from the robot's heading, counter-clockwise) locate it from `robot_pose`, whose heading
/// turns the line of sight into the map frame.
pub fn sighting_covariance(
    range_m: f64,
    bearing_rad: f64,
    robot_pose: Pose2,
    config: &SightingNoiseConfig,
) -> Result<Matrix2<f64>, SightingError> {
    if !((0.0..=MAX_RANGE_M).contains(&range_m)
        && bearing_rad.is_finite()
        && robot_pose.theta.is_finite())
    {
        return Err(SightingError::RangeBearing);
    }
    let along = config.floor_std_m + config.range_std_per_m2 * range_m * range_m;
    let across = config.floor_std_m + config.bearing_std_rad * range_m;
    let (s, c) = (robot_pose.theta + bearing_rad).sin_cos();
    let rotation = Matrix2::new(c, -s, s, c);
    let polar = Matrix2::new(along * along, 0.0, 0.0, across * across);
    Ok(rotation * polar * rotation.transpose())
}

/// Why a sighting was not stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SightingError {
    /// The frame's time is not a finite number.
    #[error("the frame's time is not a finite number")]
    Time,
    /// The position is not finite, or absurdly far away.
    #[error("the position is not finite or lies more than {MAX_COORDINATE_M} m from the origin")]
    Position,
    /// The covariance is not a usable one.
    #[error(
        "the covariance is not symmetric positive definite with stds of 0.1 mm…10 m at most \
         {MAX_STD_RATIO} times apart"
    )]
    Covariance,
    /// The tag is not in the family.
    #[error("tag ID {0} is not in tag36h11 (0…586)")]
    TagId(u32),
    /// [`sighting_covariance`] was given a range or bearing it cannot use.
    #[error("range and bearing must be finite, the range 0…{MAX_RANGE_M} m")]
    RangeBearing,
    /// The sighting would start a new landmark and the map holds its most.
    #[error("the map already holds its {0} landmarks")]
    Full(usize),
}

/// A sighting's position and covariance, checked.
#[derive(Debug, Clone, Copy)]
pub(super) struct Measurement {
    pub(super) z: Vector2<f64>,
    pub(super) r: Matrix2<f64>,
    pub(super) r_inv: Matrix2<f64>,
}

impl Measurement {
    pub(super) fn new(position: Point2, covariance: &Matrix2<f64>) -> Result<Self, SightingError> {
        // False for NaN as well.
        let inside = |v: f64| v.abs() <= MAX_COORDINATE_M;
        if !(inside(position.x) && inside(position.y)) {
            return Err(SightingError::Position);
        }
        let c = covariance;
        let scale = c[(0, 0)].abs().max(c[(1, 1)].abs());
        if !(c.iter().all(|v| v.is_finite()) && (c[(0, 1)] - c[(1, 0)]).abs() <= 1e-6 * scale) {
            return Err(SightingError::Covariance);
        }
        let r = (c + c.transpose()) * 0.5;
        let (low, high) = eigenvalues(&r);
        let (min, max) = SIGHTING_STD_M;
        if !(low >= min * min && high <= max * max && high <= MAX_STD_RATIO.powi(2) * low) {
            return Err(SightingError::Covariance);
        }
        Ok(Measurement {
            z: Vector2::new(position.x, position.y),
            r,
            r_inv: inverse_spd(&r),
        })
    }
}

/// The eigenvalues of a symmetric 2 × 2 matrix, smallest first.
pub(super) fn eigenvalues(m: &Matrix2<f64>) -> (f64, f64) {
    let mean = 0.5 * (m[(0, 0)] + m[(1, 1)]);
    let half_gap = (0.5 * (m[(0, 0)] - m[(1, 1)])).hypot(m[(0, 1)]);
    (mean - half_gap, mean + half_gap)
}

/// The inverse of a symmetric positive definite 2 × 2 matrix. Everything inverted here is a sum
/// of checked covariances, or of their inverses, whose condition number is at most 10⁶, so the
/// determinant is positive in floating point too.
pub(super) fn inverse_spd(m: &Matrix2<f64>) -> Matrix2<f64> {
    let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
    Matrix2::new(m[(1, 1)], -m[(0, 1)], -m[(1, 0)], m[(0, 0)]) / det
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn a_sightings_covariance_grows_with_range_along_the_line_of_sight() {
        let noise = SightingNoiseConfig::default();
        let facing_y = Pose2::new(3.0, -1.0, FRAC_PI_2);
        let at =
            |range, bearing| sighting_covariance(range, bearing, facing_y, &noise).expect("valid");
        let (near, far) = (at(0.5, 0.0), at(2.0, 0.0));
        // Along y: 0.5 cm + 1 cm × 2²; across: 0.5 cm + 1 cm × 2.
        assert!(
            (far[(1, 1)].sqrt() - 0.045).abs() < 1e-12
                && (far[(0, 0)].sqrt() - 0.025).abs() < 1e-12
        );
        assert!(far[(0, 1)].abs() < 1e-15 && near[(1, 1)] < far[(1, 1)]);
        let sideways = at(2.0, -FRAC_PI_2);
        assert!((sideways[(0, 0)].sqrt() - 0.045).abs() < 1e-12);
        assert!(Measurement::new(Point2::new(1.0, 1.0), &at(1.5, 0.3)).is_ok());
        for (range, bearing) in [
            (f64::NAN, 0.0),
            (-1.0, 0.0),
            (1.0, f64::INFINITY),
            (1e3, 0.0),
        ] {
            let refused = sighting_covariance(range, bearing, facing_y, &noise);
            assert_eq!(refused, Err(SightingError::RangeBearing));
        }
    }
}
