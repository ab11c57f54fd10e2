//! The landmark map: crates (known by their AprilTags) and cones (known by colour) placed in the
//! map frame from many noisy per-frame sightings. A false report costs more than a late one, so
//! a landmark is reported only once it has been seen often, over several frames and some time,
//! in agreement with itself and precisely.
//!
//! Each landmark is a Gaussian in information form (Λ = Σ R⁻¹, η = Σ R⁻¹ z), so fusing and
//! merging are sums. A crate's tag IDs decide which landmark a sighting belongs to; the gate only
//! decides whether it is fused. A tentative crate also keeps a challenger — the refused
//! sightings that agree with each other — and swaps to it once it holds more, so a crate whose
//! first sighting was an outlier is not held at the wrong place.

use std::collections::BTreeMap;

use mbot_firmware::bounds::{check, OutOfRange};
use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::{tag36h11, ConeColour};
use crate::geometry::{Point2, Pose2};

/// χ² of 2 degrees of freedom at 99 %: a correct sighting falls outside the gate once in 100.
pub const CHI2_2DOF_99: f64 = 9.21;

/// Positions further than this from the origin are refused, m: no arena is a kilometre wide.
const MAX_COORDINATE_M: f64 = 1000.0;
/// A sighting's stds lie within this range, m: tighter is a bug upstream, looser says nothing.
const SIGHTING_STD_M: (f64, f64) = (1e-4, 10.0);
/// A sighting's largest std is at most this many times its smallest. Bounding the condition
/// number keeps every sum of covariances (or of their inverses) invertible in floating point.
const MAX_STD_RATIO: f64 = 1000.0;
/// The longest range [`sighting_covariance`] accepts, m.
const MAX_RANGE_M: f64 = 100.0;
/// The colours, in the order of a track's votes.
const COLOURS: [ConeColour; 4] = [
    ConeColour::Red,
    ConeColour::Green,
    ConeColour::Blue,
    ConeColour::Yellow,
];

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

/// The landmark map's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LandmarkConfig {
    /// A sighting is fused when its squared Mahalanobis distance from the landmark is at most
    /// this ([`CHI2_2DOF_99`])…
    pub gate_chi2: f64,
    /// … or it lies within this of the landmark: a floor for when the covariances are too
    /// optimistic (the robot's pose error is not in them), m.
    pub gate_floor_m: f64,
    /// A landmark is confirmed after at least this many fused sightings…
    pub min_sightings: u32,
    /// … from at least this many distinct frames…
    pub min_frames: u32,
    /// … spread over at least this long, s…
    pub min_span_s: f64,
    /// … once its largest std is at most this, m…
    pub max_std_m: f64,
    /// … while at most this share of the sightings associated with it were outliers.
    pub max_outlier_ratio: f64,
    /// A tentative landmark not seen for longer than this is dropped, s.
    pub forget_after_s: f64,
    /// A crate's colour needs at least this many frames' votes…
    pub min_colour_votes: u32,
    /// … and at least this share of them.
    pub min_colour_share: f64,
    /// A crate's side: two crates (or two cones of one colour) whose centres are closer are one
    /// object, and are merged, m.
    pub merge_distance_m: f64,
    /// At most this many landmarks, tentative and confirmed; further new ones are refused.
    pub max_landmarks: usize,
    /// The sightings' uncertainty, for [`sighting_covariance`].
    pub noise: SightingNoiseConfig,
}

impl Default for LandmarkConfig {
    fn default() -> Self {
        LandmarkConfig {
            gate_chi2: CHI2_2DOF_99,
            gate_floor_m: 0.03,
            min_sightings: 5,
            min_frames: 3,
            min_span_s: 0.5,
            max_std_m: 0.02,
            max_outlier_ratio: 0.3,
            forget_after_s: 10.0,
            min_colour_votes: 3,
            min_colour_share: 0.7,
            merge_distance_m: 0.1,
            max_landmarks: 64,
            noise: SightingNoiseConfig::default(),
        }
    }
}

impl LandmarkConfig {
    /// Every field within its documented sense; the noise's as [`SightingNoiseConfig`] says.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("gate_chi2", self.gate_chi2, 1.0, 100.0)?;
        check("gate_floor_m", self.gate_floor_m, 0.0, 1.0)?;
        check("min_sightings", f64::from(self.min_sightings), 1.0, 1e4)?;
        check("min_frames", f64::from(self.min_frames), 1.0, 1e4)?;
        check("min_span_s", self.min_span_s, 0.0, 600.0)?;
        check("max_std_m", self.max_std_m, 1e-3, 1.0)?;
        check("max_outlier_ratio", self.max_outlier_ratio, 0.0, 1.0)?;
        check("forget_after_s", self.forget_after_s, 0.0, 3600.0)?;
        check(
            "min_colour_votes",
            f64::from(self.min_colour_votes),
            1.0,
            1e4,
        )?;
        check("min_colour_share", self.min_colour_share, 0.5, 1.0)?;
        check("merge_distance_m", self.merge_distance_m, 0.0, 1.0)?;
        check("max_landmarks", self.max_landmarks as f64, 1.0, 4096.0)?;
        self.noise.validate().map_err(|e| e.within("noise"))
    }
}

/// One thing seen in one camera frame, in the map frame. The frame's number and time come with
/// the [`LandmarkMap::update`] that brings it.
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

/// Why a landmark map could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum LandmarkError {
    /// A setting is outside its range.
    #[error("landmarks: {0}")]
    Config(#[from] OutOfRange),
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

/// What became of one sighting. The ids are those of the moment: a merge at the end of the
/// update may fold that landmark into another.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Fused into landmark `id` (a new tag: into the crate it joined).
    Fused(u32),
    /// Associated with landmark `id` by its tag but outside its gate: counted, not fused.
    Outlier(u32),
    /// Started the tentative landmark `id`.
    Created(u32),
    /// Not stored.
    Refused(SightingError),
}

/// Counts since the map was built.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LandmarkStats {
    /// Sightings refused as invalid (non-finite, bad covariance, unknown tag).
    pub refused_invalid: u64,
    /// New landmarks refused because the map was full.
    pub refused_full: u64,
    /// Sightings outside the gate of their tag's crate.
    pub outliers: u64,
    /// Tentative landmarks dropped unseen.
    pub forgotten: u64,
    /// Pairs of landmarks found to be one object.
    pub merged: u64,
}

/// What a landmark is.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum LandmarkKind {
    /// A crate: its tag IDs, sorted, and its cone's colour (none while the votes are unclear).
    Crate {
        /// Tag IDs, ascending (at most 2).
        ids: Vec<u32>,
        /// The cone on it.
        colour: Option<ConeColour>,
    },
    /// A cone on the floor.
    Cone {
        /// Its colour.
        colour: ConeColour,
    },
}

/// A landmark as the map holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Landmark {
    /// Assigned on creation, never reused.
    pub id: u32,
    /// A crate or a cone.
    pub kind: LandmarkKind,
    /// Its centre, map frame, m.
    pub mean: Point2,
    /// The largest std of `mean`, m.
    pub std_m: f64,
    /// The covariance of `mean` by rows, m².
    pub covariance_m2: [[f64; 2]; 2],
    /// Sightings fused.
    pub sightings: u32,
    /// Distinct frames among them.
    pub frames: u32,
    /// Sightings associated but not fused.
    pub outliers: u32,
    /// Robot time of the first fused sighting, s.
    pub first_seen_s: f64,
    /// Robot time of the last associated sighting, s.
    pub last_seen_s: f64,
    /// Seen enough to be reported; once confirmed, always confirmed.
    pub confirmed: bool,
}

/// A sighting's position and covariance, checked.
#[derive(Debug, Clone, Copy)]
struct Measurement {
    z: Vector2<f64>,
    r: Matrix2<f64>,
    r_inv: Matrix2<f64>,
}

impl Measurement {
    fn new(position: Point2, covariance: &Matrix2<f64>) -> Result<Self, SightingError> {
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
fn eigenvalues(m: &Matrix2<f64>) -> (f64, f64) {
    let mean = 0.5 * (m[(0, 0)] + m[(1, 1)]);
    let half_gap = (0.5 * (m[(0, 0)] - m[(1, 1)])).hypot(m[(0, 1)]);
    (mean - half_gap, mean + half_gap)
}

/// The inverse of a symmetric positive definite 2 × 2 matrix. Everything inverted here is a sum
/// of checked covariances, or of their inverses, whose condition number is at most 10⁶, so the
/// determinant is positive in floating point too.
fn inverse_spd(m: &Matrix2<f64>) -> Matrix2<f64> {
    let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
    Matrix2::new(m[(1, 1)], -m[(0, 1)], -m[(1, 0)], m[(0, 0)]) / det
}

/// The squared Mahalanobis distance of `delta`, between two estimates whose covariances sum to
/// `sum`, when it passes the gate.
fn gate(delta: &Vector2<f64>, sum: &Matrix2<f64>, config: &LandmarkConfig) -> Option<f64> {
    let d2 = delta.dot(&(inverse_spd(sum) * delta));
    (d2 <= config.gate_chi2 || delta.norm() <= config.gate_floor_m).then_some(d2)
}

/// The clear majority of a crate's colour votes, if there is one.
fn majority(votes: &[u32; 4], config: &LandmarkConfig) -> Option<ConeColour> {
    // In u64, so that no count can overflow.
    let total: u64 = votes.iter().map(|&v| u64::from(v)).sum();
    let (best, &count) = votes.iter().enumerate().max_by_key(|&(_, v)| *v)?;
    let clear = count >= config.min_colour_votes
        && 2 * u64::from(count) > total
        && f64::from(count) >= config.min_colour_share * total as f64;
    clear.then_some(COLOURS[best])
}

/// One hypothesis of where a landmark is: the sightings fused into it and what they said.
#[derive(Debug, Clone)]
struct Track {
    information: Matrix2<f64>,
    information_mean: Vector2<f64>,
    mean: Vector2<f64>,
    covariance: Matrix2<f64>,
    sightings: u32,
    frames: u32,
    last_frame: u64,
    first_seen_s: f64,
    last_seen_s: f64,
    /// Frames that saw a cone on it, by colour (in the order of [`COLOURS`]).
    votes: [u32; 4],
    last_vote_frame: Option<u64>,
}

impl Track {
    fn new(frame: u64, time_s: f64, m: &Measurement, cone: Option<ConeColour>) -> Self {
        let mut track = Track {
            information: m.r_inv,
            information_mean: m.r_inv * m.z,
            mean: m.z,
            covariance: m.r,
            sightings: 1,
            frames: 1,
            last_frame: frame,
            first_seen_s: time_s,
            last_seen_s: time_s,
            votes: [0; 4],
            last_vote_frame: None,
        };
        track.vote(frame, cone);
        track
    }

    /// The squared Mahalanobis distance of `m` when the gate takes it.
    fn gate(&self, m: &Measurement, config: &LandmarkConfig) -> Option<f64> {
        gate(&(m.z - self.mean), &(self.covariance + m.r), config)
    }

    fn fuse(&mut self, frame: u64, time_s: f64, m: &Measurement, cone: Option<ConeColour>) {
        self.information += m.r_inv;
        self.information_mean += m.r_inv * m.z;
        self.settle();
        self.sightings = self.sightings.saturating_add(1);
        // A frame is one look, however many of its sightings land here.
        if frame != self.last_frame {
            self.frames = self.frames.saturating_add(1);
            self.last_frame = frame;
        }
        self.first_seen_s = self.first_seen_s.min(time_s);
        self.last_seen_s = self.last_seen_s.max(time_s);
        self.vote(frame, cone);
    }

    /// Takes in another track of the same object. Its frames may be the same as this one's, so
    /// the distinct frames are counted low: the larger of the two.
    fn absorb(&mut self, other: &Track) {
        self.information += other.information;
        self.information_mean += other.information_mean;
        self.settle();
        self.sightings = self.sightings.saturating_add(other.sightings);
        self.frames = self.frames.max(other.frames);
        self.last_frame = self.last_frame.max(other.last_frame);
        self.first_seen_s = self.first_seen_s.min(other.first_seen_s);
        self.last_seen_s = self.last_seen_s.max(other.last_seen_s);
        for (v, o) in self.votes.iter_mut().zip(other.votes) {
            *v = v.saturating_add(o);
        }
        self.last_vote_frame = self.last_vote_frame.max(other.last_vote_frame);
    }

    /// The mean and covariance from the information.
    fn settle(&mut self) {
        self.covariance = inverse_spd(&self.information);
        self.mean = self.covariance * self.information_mean;
    }

    /// One vote per frame, so a frame with both faces in view does not count twice.
    fn vote(&mut self, frame: u64, cone: Option<ConeColour>) {
        let Some(colour) = cone else { return };
        if self.last_vote_frame != Some(frame) {
            let index = match colour {
                ConeColour::Red => 0,
                ConeColour::Green => 1,
                ConeColour::Blue => 2,
                ConeColour::Yellow => 3,
            };
            self.votes[index] = self.votes[index].saturating_add(1);
            self.last_vote_frame = Some(frame);
        }
    }

    fn std_m(&self) -> f64 {
        eigenvalues(&self.covariance).1.max(0.0).sqrt()
    }
}

/// What a stored landmark is: a crate by its tag IDs (sorted, at most 2), a cone by colour.
#[derive(Debug, Clone, PartialEq)]
enum Identity {
    Crate(Vec<u32>),
    Cone(ConeColour),
}

/// A stored landmark.
#[derive(Debug, Clone)]
struct Entry {
    identity: Identity,
    track: Track,
    /// A tentative crate's refused sightings that agree with each other.
    challenger: Option<Track>,
    /// Sightings associated with it, fused or not.
    associated: u32,
    last_seen_s: f64,
    confirmed: bool,
}

impl Entry {
    fn outliers(&self) -> u32 {
        self.associated.saturating_sub(self.track.sightings)
    }

    fn fuse(&mut self, frame: u64, time_s: f64, m: &Measurement, cone: Option<ConeColour>) {
        self.associated = self.associated.saturating_add(1);
        self.last_seen_s = self.last_seen_s.max(time_s);
        self.track.fuse(frame, time_s, m, cone);
    }

    /// A sighting of this crate's tag that its gate refused.
    fn refuse(
        &mut self,
        frame: u64,
        time_s: f64,
        m: &Measurement,
        cone: Option<ConeColour>,
        config: &LandmarkConfig,
    ) {
        self.associated = self.associated.saturating_add(1);
        self.last_seen_s = self.last_seen_s.max(time_s);
        if self.confirmed {
            return;
        }
        match &mut self.challenger {
            Some(c) if c.gate(m, config).is_some() => {
                c.fuse(frame, time_s, m, cone);
            }
            // Disagreeing with an established challenger: a stray, dropped.
            Some(c) if c.sightings > 1 => {}
            _ => self.challenger = Some(Track::new(frame, time_s, m, cone)),
        }
        if let Some(c) = self.challenger.take() {
            self.challenger = Some(if c.sightings > self.track.sightings {
                std::mem::replace(&mut self.track, c)
            } else {
                c
            });
        }
    }

    fn meets_confirmation(&self, config: &LandmarkConfig) -> bool {
        let t = &self.track;
        t.sightings >= config.min_sightings
            && t.frames >= config.min_frames
            && t.last_seen_s - t.first_seen_s >= config.min_span_s
            && t.std_m() <= config.max_std_m
            && f64::from(self.outliers()) <= config.max_outlier_ratio * f64::from(self.associated)
    }

    fn absorb(&mut self, other: Entry) {
        self.track.absorb(&other.track);
        self.challenger = None;
        self.associated = self.associated.saturating_add(other.associated);
        self.last_seen_s = self.last_seen_s.max(other.last_seen_s);
        self.confirmed |= other.confirmed;
        if let (Identity::Crate(ids), Identity::Crate(more)) = (&mut self.identity, other.identity)
        {
            ids.extend(more);
            ids.sort_unstable();
        }
    }
}

/// Crates and cones from the sightings of many frames; see the module's documentation.
#[derive(Debug, Clone)]
pub struct LandmarkMap {
    config: LandmarkConfig,
    entries: BTreeMap<u32, Entry>,
    /// Each assigned tag ID's crate.
    tags: BTreeMap<u32, u32>,
    next_id: u32,
    stats: LandmarkStats,
}

impl LandmarkMap {
    /// An empty map.
    pub fn new(config: LandmarkConfig) -> Result<Self, LandmarkError> {
        config.validate()?;
        Ok(LandmarkMap {
            config,
            entries: BTreeMap::new(),
            tags: BTreeMap::new(),
            next_id: 0,
            stats: LandmarkStats::default(),
        })
    }

    /// The settings.
    pub fn config(&self) -> &LandmarkConfig {
        &self.config
    }

    /// Counts since the map was built.
    pub fn stats(&self) -> LandmarkStats {
        self.stats
    }

    /// Takes in the sightings of camera frame `frame`, taken at robot time `time_s`: one
    /// outcome per sighting, in order. Frames are told apart by their numbers (a frame's
    /// sightings come in one update); tentative landmarks unseen for `forget_after_s` are
    /// dropped first, confirmations and merges follow.
    pub fn update(&mut self, frame: u64, time_s: f64, sightings: &[Sighting]) -> Vec<Outcome> {
        if !time_s.is_finite() {
            self.stats.refused_invalid = self
                .stats
                .refused_invalid
                .saturating_add(sightings.len() as u64);
            return vec![Outcome::Refused(SightingError::Time); sightings.len()];
        }
        self.forget(time_s);
        let outcomes = sightings
            .iter()
            .map(|s| {
                self.take(frame, time_s, s).unwrap_or_else(|e| {
                    let count = match e {
                        SightingError::Full(_) => &mut self.stats.refused_full,
                        _ => &mut self.stats.refused_invalid,
                    };
                    *count = count.saturating_add(1);
                    Outcome::Refused(e)
                })
            })
            .collect();
        for entry in self.entries.values_mut() {
            if !entry.confirmed && entry.meets_confirmation(&self.config) {
                entry.confirmed = true;
                entry.challenger = None;
            }
        }
        self.merge();
        outcomes
    }

    /// Every landmark, tentative and confirmed, by id.
    pub fn landmarks(&self) -> Vec<Landmark> {
        self.entries
            .iter()
            .map(|(&id, e)| {
                let t = &e.track;
                let kind = match &e.identity {
                    Identity::Crate(ids) => LandmarkKind::Crate {
                        ids: ids.clone(),
                        colour: majority(&t.votes, &self.config),
                    },
                    Identity::Cone(colour) => LandmarkKind::Cone { colour: *colour },
                };
                let p = &t.covariance;
                Landmark {
                    id,
                    kind,
                    mean: Point2::new(t.mean.x, t.mean.y),
                    std_m: t.std_m(),
                    covariance_m2: [[p[(0, 0)], p[(0, 1)]], [p[(1, 0)], p[(1, 1)]]],
                    sightings: t.sightings,
                    frames: t.frames,
                    outliers: e.outliers(),
                    first_seen_s: t.first_seen_s,
                    last_seen_s: e.last_seen_s,
                    confirmed: e.confirmed,
                }
            })
            .collect()
    }

    /// The course's printout, one line per confirmed crate by id:
    /// `Pos: (14.4, 10.0), ID: 1 & 2, Color: Red`.
    ///
    /// Positions are in centimetres with one decimal, in the map frame. Centimetres because the
    /// course's example reads as centimetres (metres would put crates 14 m away, millimetres
    /// under the robot) and its scoring bands are 2, 5 and 15 cm: one decimal keeps the
    /// millimetres the estimate has. The map frame's origin is the robot's start, which is the
    /// course's origin in levels 1 and 2; in level 3 the map must be the one the start was
    /// localized in. A crate whose colour votes are unclear prints `Color: Unknown`.
    pub fn report_lines(&self) -> Vec<String> {
        self.landmarks()
            .into_iter()
            .filter(|l| l.confirmed)
            .filter_map(|l| match l.kind {
                LandmarkKind::Crate { ids, colour } => Some(report_line(l.mean, &ids, colour)),
                LandmarkKind::Cone { .. } => None,
            })
            .collect()
    }

    fn take(&mut self, frame: u64, time_s: f64, s: &Sighting) -> Result<Outcome, SightingError> {
        match *s {
            Sighting::Crate {
                tag_id,
                centre,
                ref covariance,
                cone,
            } => {
                if tag_id >= tag36h11::CODE_COUNT {
                    return Err(SightingError::TagId(tag_id));
                }
                let m = Measurement::new(centre, covariance)?;
                Ok(self.crate_sighting(frame, time_s, tag_id, &m, cone)?)
            }
            Sighting::Cone {
                colour,
                position,
                ref covariance,
            } => {
                let m = Measurement::new(position, covariance)?;
                let identity = Identity::Cone(colour);
                match self.nearest(&m, |i| *i == identity) {
                    Some(id) => Ok(self.fuse_into(id, frame, time_s, &m, None)),
                    None => self.create(identity, frame, time_s, &m, None),
                }
            }
        }
    }

    /// A tag already assigned goes to its crate, fused or refused by the gate; a new tag joins
    /// the nearest one-tag crate whose gate takes it, or starts a crate.
    fn crate_sighting(
        &mut self,
        frame: u64,
        time_s: f64,
        tag_id: u32,
        m: &Measurement,
        cone: Option<ConeColour>,
    ) -> Result<Outcome, SightingError> {
        if let Some(&id) = self.tags.get(&tag_id) {
            if let Some(entry) = self.entries.get_mut(&id) {
                if entry.track.gate(m, &self.config).is_some() {
                    entry.fuse(frame, time_s, m, cone);
                    return Ok(Outcome::Fused(id));
                }
                entry.refuse(frame, time_s, m, cone, &self.config);
                self.stats.outliers = self.stats.outliers.saturating_add(1);
                return Ok(Outcome::Outlier(id));
            }
        }
        let one_tag = |i: &Identity| matches!(i, Identity::Crate(ids) if ids.len() < 2);
        match self.nearest(m, one_tag) {
            Some(id) => {
                if let Some(Entry {
                    identity: Identity::Crate(ids),
                    ..
                }) = self.entries.get_mut(&id)
                {
                    ids.push(tag_id);
                    ids.sort_unstable();
                }
                self.tags.insert(tag_id, id);
                Ok(self.fuse_into(id, frame, time_s, m, cone))
            }
            None => self.create(Identity::Crate(vec![tag_id]), frame, time_s, m, cone),
        }
    }

    /// The landmark of a matching identity whose gate takes `m` most easily.
    fn nearest(&self, m: &Measurement, matches: impl Fn(&Identity) -> bool) -> Option<u32> {
        self.entries
            .iter()
            .filter(|(_, e)| matches(&e.identity))
            .filter_map(|(&id, e)| e.track.gate(m, &self.config).map(|d2| (id, d2)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(id, _)| id)
    }

    fn fuse_into(
        &mut self,
        id: u32,
        frame: u64,
        time_s: f64,
        m: &Measurement,
        cone: Option<ConeColour>,
    ) -> Outcome {
        if let Some(entry) = self.entries.get_mut(&id) {
            entry.fuse(frame, time_s, m, cone);
        }
        Outcome::Fused(id)
    }

    fn create(
        &mut self,
        identity: Identity,
        frame: u64,
        time_s: f64,
        m: &Measurement,
        cone: Option<ConeColour>,
    ) -> Result<Outcome, SightingError> {
        if self.entries.len() >= self.config.max_landmarks || self.next_id == u32::MAX {
            return Err(SightingError::Full(self.config.max_landmarks));
        }
        let id = self.next_id;
        self.next_id += 1;
        if let Identity::Crate(ids) = &identity {
            for &tag in ids {
                self.tags.insert(tag, id);
            }
        }
        let entry = Entry {
            identity,
            track: Track::new(frame, time_s, m, cone),
            challenger: None,
            associated: 1,
            last_seen_s: time_s,
            confirmed: false,
        };
        self.entries.insert(id, entry);
        Ok(Outcome::Created(id))
    }

    /// Drops the tentative landmarks unseen for longer than `forget_after_s`, and their tags.
    fn forget(&mut self, time_s: f64) {
        let before = self.entries.len();
        let limit = self.config.forget_after_s;
        self.entries
            .retain(|_, e| e.confirmed || time_s - e.last_seen_s <= limit);
        let entries = &self.entries;
        self.tags.retain(|_, id| entries.contains_key(id));
        let dropped = (before - self.entries.len()) as u64;
        self.stats.forgotten = self.stats.forgotten.saturating_add(dropped);
    }

    /// Folds together landmarks that are one object, until none are.
    fn merge(&mut self) {
        while let Some((keep, gone)) = self.one_object() {
            let Some(other) = self.entries.remove(&gone) else {
                return;
            };
            let Some(entry) = self.entries.get_mut(&keep) else {
                return;
            };
            entry.absorb(other);
            if !entry.confirmed && entry.meets_confirmation(&self.config) {
                entry.confirmed = true;
            }
            if let Identity::Crate(ids) = &entry.identity {
                for &tag in ids {
                    self.tags.insert(tag, keep);
                }
            }
            self.stats.merged = self.stats.merged.saturating_add(1);
        }
    }

    /// Two landmarks that are one object — compatible identities (one colour; at most two tags
    /// together) closer than a crate, and either both confirmed or within each other's gate —
    /// as (kept, folded in): the confirmed one is kept, else the older.
    fn one_object(&self) -> Option<(u32, u32)> {
        let c = &self.config;
        for (i, (&a, ea)) in self.entries.iter().enumerate() {
            for (&b, eb) in self.entries.iter().skip(i + 1) {
                let compatible = match (&ea.identity, &eb.identity) {
                    (Identity::Crate(x), Identity::Crate(y)) => x.len() + y.len() <= 2,
                    (Identity::Cone(x), Identity::Cone(y)) => x == y,
                    _ => false,
                };
                let delta = ea.track.mean - eb.track.mean;
                let same = compatible
                    && delta.norm() < c.merge_distance_m
                    && ((ea.confirmed && eb.confirmed)
                        || gate(&delta, &(ea.track.covariance + eb.track.covariance), c).is_some());
                if same {
                    return Some(if eb.confirmed && !ea.confirmed {
                        (b, a)
                    } else {
                        (a, b)
                    });
                }
            }
        }
        None
    }
}

/// One line of the printout (see [`LandmarkMap::report_lines`]).
fn report_line(centre: Point2, ids: &[u32], colour: Option<ConeColour>) -> String {
    let ids: Vec<String> = ids.iter().map(u32::to_string).collect();
    let colour = match colour {
        Some(ConeColour::Red) => "Red",
        Some(ConeColour::Green) => "Green",
        Some(ConeColour::Blue) => "Blue",
        Some(ConeColour::Yellow) => "Yellow",
        None => "Unknown",
    };
    format!(
        "Pos: ({}, {}), ID: {}, Color: {colour}",
        centimetres(centre.x),
        centimetres(centre.y),
        ids.join(" & ")
    )
}

/// Metres as centimetres with one decimal; never `-0.0`.
fn centimetres(m: f64) -> String {
    // Adding +0.0 turns −0.0 into +0.0.
    format!("{:.1}", (m * 1000.0).round() / 10.0 + 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::wrap_angle;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};
    use rand_distr::StandardNormal;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    /// A crate of the simulated warehouse: the normal of its first tagged face, the second's a
    /// quarter turn on.
    struct SimCrate {
        centre: Point2,
        face_yaw_rad: f64,
        tags: [u32; 2],
        cone: ConeColour,
    }

    fn warehouse() -> (Vec<SimCrate>, Vec<(ConeColour, Point2)>) {
        let crates = vec![
            SimCrate {
                centre: Point2::new(1.0, 0.8),
                face_yaw_rad: -2.5,
                tags: [1, 2],
                cone: ConeColour::Red,
            },
            SimCrate {
                centre: Point2::new(2.2, -0.5),
                face_yaw_rad: 1.9,
                tags: [7, 8],
                cone: ConeColour::Green,
            },
            SimCrate {
                centre: Point2::new(3.0, 1.1),
                face_yaw_rad: 0.4,
                tags: [12, 13],
                cone: ConeColour::Red,
            },
        ];
        let cones = vec![
            (ConeColour::Blue, Point2::new(0.3, -1.2)),
            (ConeColour::Yellow, Point2::new(3.5, -0.9)),
        ];
        (crates, cones)
    }

    type Frames = Vec<(u64, f64, Vec<Sighting>)>;

    /// The sightings of a robot that drives up to each crate (towards the corner between its
    /// tagged faces) and each cone in turn, 10 frames a second, 40 frames per approach: a
    /// camera of ±31°, 0.3…1.6 m, tags readable up to 65° off their face, each object found in
    /// 30 % of the frames it is in view, positions with the default noise model's errors, the
    /// crate's cone right in 85 % of them, wrong in 5 %.
    fn drive_by(seed: u64) -> Frames {
        let (crates, cones) = warehouse();
        let noise = SightingNoiseConfig::default();
        let mut rng = StdRng::seed_from_u64(seed);
        let mut targets: Vec<(Point2, f64)> = crates
            .iter()
            .map(|c| (c.centre, c.face_yaw_rad + FRAC_PI_4))
            .collect();
        targets.extend(cones.iter().map(|&(_, p)| (p, p.y.atan2(p.x) + PI)));
        let mut frames = Vec::new();
        for (k, &(target, approach)) in targets.iter().enumerate() {
            let offset = rng.random_range(-0.3..0.3);
            for step in 0..40 {
                let frame = (k * 40 + step) as u64;
                let s = step as f64 / 39.0;
                let distance = 1.5 - 1.0 * s;
                let side = approach + offset * (1.0 - 2.0 * s);
                let robot = Point2::new(
                    target.x + distance * side.cos(),
                    target.y + distance * side.sin(),
                );
                let heading = (target.y - robot.y).atan2(target.x - robot.x)
                    + 0.15 * (step as f64 * 0.5).sin();
                let pose = Pose2::new(robot.x, robot.y, heading);
                let mut seen = Vec::new();
                let look = |rng: &mut StdRng, at: Point2| {
                    let (dx, dy) = (at.x - robot.x, at.y - robot.y);
                    let (range, bearing) = (dx.hypot(dy), wrap_angle(dy.atan2(dx) - heading));
                    let visible = (0.3..1.6).contains(&range) && bearing.abs() < 0.54;
                    if !(visible && rng.random_bool(0.3)) {
                        return None;
                    }
                    let covariance = sighting_covariance(range, bearing, pose, &noise).ok()?;
                    let along = noise.floor_std_m + noise.range_std_per_m2 * range * range;
                    let across = noise.floor_std_m + noise.bearing_std_rad * range;
                    let (a, b): (f64, f64) =
                        (rng.sample(StandardNormal), rng.sample(StandardNormal));
                    let (u, v) = (dx / range, dy / range);
                    let error = (
                        a * along * u - b * across * v,
                        a * along * v + b * across * u,
                    );
                    Some((Point2::new(at.x + error.0, at.y + error.1), covariance))
                };
                for c in &crates {
                    for (face, &tag_id) in c.tags.iter().enumerate() {
                        let normal = c.face_yaw_rad + face as f64 * FRAC_PI_2;
                        let to_robot = (robot.y - c.centre.y).atan2(robot.x - c.centre.x);
                        if wrap_angle(to_robot - normal).abs() > 65f64.to_radians() {
                            continue;
                        }
                        if let Some((centre, covariance)) = look(&mut rng, c.centre) {
                            let other = match c.cone {
                                ConeColour::Red => ConeColour::Green,
                                _ => ConeColour::Red,
                            };
                            let roll: f64 = rng.random();
                            let cone =
                                (roll < 0.9).then_some(if roll < 0.85 { c.cone } else { other });
                            seen.push(Sighting::Crate {
                                tag_id,
                                centre,
                                covariance,
                                cone,
                            });
                        }
                    }
                }
                for &(colour, at) in &cones {
                    if let Some((position, covariance)) = look(&mut rng, at) {
                        seen.push(Sighting::Cone {
                            colour,
                            position,
                            covariance,
                        });
                    }
                }
                frames.push((frame, frame as f64 * 0.1, seen));
            }
        }
        frames
    }

    /// The same sightings with `share` of them moved 0.3…1 m in a random direction.
    fn with_outliers(frames: &Frames, share: f64, seed: u64) -> Frames {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut corrupted = frames.clone();
        for (_, _, sightings) in &mut corrupted {
            for s in sightings.iter_mut() {
                if !rng.random_bool(share) {
                    continue;
                }
                let (distance, angle) = (rng.random_range(0.3..1.0), rng.random_range(-PI..PI));
                let (Sighting::Crate { centre: p, .. } | Sighting::Cone { position: p, .. }) = s;
                *p = Point2::new(
                    p.x + distance * f64::cos(angle),
                    p.y + distance * f64::sin(angle),
                );
            }
        }
        corrupted
    }

    fn run(frames: &Frames) -> LandmarkMap {
        let mut map = LandmarkMap::new(LandmarkConfig::default()).expect("default config");
        for (frame, time_s, sightings) in frames {
            map.update(*frame, *time_s, sightings);
        }
        map
    }

    /// The landmark holding `tag`.
    fn crate_of(map: &LandmarkMap, tag: u32) -> Landmark {
        let holding =
            |l: &Landmark| matches!(&l.kind, LandmarkKind::Crate { ids, .. } if ids.contains(&tag));
        let found: Vec<Landmark> = map.landmarks().into_iter().filter(holding).collect();
        assert_eq!(found.len(), 1, "tag {tag}: {found:?}");
        found[0].clone()
    }

    /// Checks that exactly the warehouse's crates and cones are confirmed, with their tags and
    /// colours; returns the crates' centre errors, m.
    fn assert_confirms_the_warehouse(map: &LandmarkMap) -> Vec<f64> {
        let (crates, cones) = warehouse();
        let confirmed: Vec<Landmark> = map
            .landmarks()
            .into_iter()
            .filter(|l| l.confirmed)
            .collect();
        assert_eq!(
            confirmed.len(),
            crates.len() + cones.len(),
            "{confirmed:#?}"
        );
        for &(colour, at) in &cones {
            let cone = confirmed
                .iter()
                .find(|l| l.kind == LandmarkKind::Cone { colour })
                .expect("the cone is confirmed");
            assert!(cone.mean.distance_to(at) < 0.02, "{cone:?}");
        }
        crates
            .iter()
            .map(|c| {
                let l = crate_of(map, c.tags[0]);
                let kind = LandmarkKind::Crate {
                    ids: c.tags.to_vec(),
                    colour: Some(c.cone),
                };
                assert!(l.confirmed && l.kind == kind, "{l:?}");
                l.mean.distance_to(c.centre)
            })
            .collect()
    }

    fn median(mut values: Vec<f64>) -> f64 {
        values.sort_by(f64::total_cmp);
        values[values.len() / 2]
    }

    fn isotropic(std_m: f64) -> Matrix2<f64> {
        Matrix2::identity() * std_m * std_m
    }

    fn tag_seen(tag_id: u32, x: f64, y: f64, std_m: f64, cone: Option<ConeColour>) -> Sighting {
        Sighting::Crate {
            tag_id,
            centre: Point2::new(x, y),
            covariance: isotropic(std_m),
            cone,
        }
    }

    fn crate_at(tag_id: u32, x: f64, y: f64) -> Sighting {
        tag_seen(tag_id, x, y, 0.01, None)
    }

    fn cone_at(colour: ConeColour, x: f64, y: f64) -> Sighting {
        Sighting::Cone {
            colour,
            position: Point2::new(x, y),
            covariance: isotropic(0.01),
        }
    }

    /// Each of `frames`, half a second apart, sees `sightings` twice.
    fn feed(map: &mut LandmarkMap, frames: std::ops::Range<u64>, sightings: &[Sighting]) {
        for frame in frames {
            let twice: Vec<Sighting> = sightings.iter().chain(sightings).copied().collect();
            map.update(frame, frame as f64 * 0.5, &twice);
        }
    }

    fn default_map() -> LandmarkMap {
        LandmarkMap::new(LandmarkConfig::default()).expect("default config")
    }

    #[test]
    fn crates_driven_past_are_confirmed_once_each_with_both_ids_and_their_colour() {
        let mut errors = Vec::new();
        let mut sightings = Vec::new();
        for seed in 0..20 {
            let map = run(&drive_by(seed));
            errors.extend(assert_confirms_the_warehouse(&map));
            sightings.extend(
                warehouse()
                    .0
                    .iter()
                    .map(|c| crate_of(&map, c.tags[0]).sightings),
            );
        }
        let (median_error, worst) = (
            median(errors.clone()),
            errors.iter().cloned().fold(0.0, f64::max),
        );
        let median_sightings = median(sightings.iter().map(|&s| f64::from(s)).collect());
        assert!(
            (15.0..=40.0).contains(&median_sightings),
            "{median_sightings} sightings"
        );
        assert!(median_error < 0.004, "median centre error {median_error} m");
        assert!(worst < 0.015, "worst centre error {worst} m");
    }

    #[test]
    fn ten_percent_gross_outliers_barely_move_the_means_and_confirm_nothing() {
        let mut shifts = Vec::new();
        for seed in 0..20 {
            let clean = drive_by(seed);
            let (clean_map, map) = (run(&clean), run(&with_outliers(&clean, 0.1, seed + 100)));
            assert_confirms_the_warehouse(&map);
            assert!(map.stats().outliers > 0);
            for c in &warehouse().0 {
                let moved = crate_of(&map, c.tags[0]).mean;
                shifts.push(moved.distance_to(crate_of(&clean_map, c.tags[0]).mean));
            }
        }
        let worst = shifts.iter().cloned().fold(0.0, f64::max);
        assert!(
            median(shifts) < 0.002 && worst < 0.006,
            "worst shift {worst} m"
        );
    }

    #[test]
    fn a_tag_seen_in_only_two_frames_is_never_confirmed_and_is_then_forgotten() {
        let mut map = default_map();
        for frame in [0, 1] {
            map.update(frame, frame as f64 * 2.0, &[crate_at(42, 1.0, 1.0); 6]);
        }
        let l = &map.landmarks()[0];
        assert!(!l.confirmed && l.sightings == 12 && l.frames == 2, "{l:?}");
        map.update(2, 12.1, &[]);
        assert!(map.landmarks().is_empty());
        assert_eq!(map.stats().forgotten, 1);
        // Its id is not reused.
        assert_eq!(
            map.update(3, 12.2, &[crate_at(42, 1.0, 1.0)]),
            [Outcome::Created(1)]
        );
    }

    #[test]
    fn sightings_of_one_tag_in_one_frame_count_as_one_frame() {
        let mut map = default_map();
        let outcomes = map.update(7, 0.0, &[crate_at(3, 1.0, 1.0); 10]);
        assert_eq!(outcomes[0], Outcome::Created(0));
        assert!(outcomes[1..].iter().all(|&o| o == Outcome::Fused(0)));
        let l = &map.landmarks()[0];
        assert!(!l.confirmed && l.sightings == 10 && l.frames == 1, "{l:?}");
        map.update(8, 0.3, &[crate_at(3, 1.0, 1.0)]);
        assert!(!map.landmarks()[0].confirmed);
        map.update(9, 0.6, &[crate_at(3, 1.0, 1.0)]);
        let l = &map.landmarks()[0];
        assert!(l.confirmed && l.frames == 3, "{l:?}");
    }

    #[test]
    fn non_finite_or_malformed_sightings_are_refused_not_stored() {
        let mut map = default_map();
        let with = |covariance| Sighting::Crate {
            tag_id: 1,
            centre: Point2::new(1.0, 1.0),
            covariance,
            cone: None,
        };
        let bad = [
            crate_at(1, f64::NAN, 0.0),
            crate_at(1, 0.0, f64::INFINITY),
            crate_at(1, 1e6, 0.0),
            cone_at(ConeColour::Blue, f64::NAN, f64::NAN),
            with(Matrix2::new(f64::NAN, 0.0, 0.0, 1e-4)),
            with(Matrix2::new(f64::INFINITY, 0.0, 0.0, 1e-4)),
            with(-isotropic(0.01)),
            with(Matrix2::zeros()),
            with(Matrix2::new(1e-4, 5e-5, -5e-5, 1e-4)),
            // 1 m along, 0.1 mm across: 10⁴ apart.
            with(Matrix2::new(1.0, 0.0, 0.0, 1e-8)),
        ];
        let outcomes = map.update(0, 0.0, &bad);
        let position = Outcome::Refused(SightingError::Position);
        let covariance = Outcome::Refused(SightingError::Covariance);
        assert_eq!(outcomes[..4], [position; 4]);
        assert_eq!(outcomes[4..], [covariance; 6]);
        let late = map.update(1, f64::NAN, &[crate_at(1, 1.0, 1.0)]);
        assert_eq!(late, [Outcome::Refused(SightingError::Time)]);
        assert!(map.landmarks().is_empty());
        assert_eq!(map.stats().refused_invalid, 11);
    }

    #[test]
    fn tag_ids_beyond_the_family_are_refused() {
        let mut map = default_map();
        let outcomes = map.update(
            0,
            0.0,
            &[
                crate_at(587, 1.0, 1.0),
                crate_at(u32::MAX, 1.0, 1.0),
                crate_at(586, 1.0, 1.0),
            ],
        );
        assert_eq!(
            outcomes,
            [
                Outcome::Refused(SightingError::TagId(587)),
                Outcome::Refused(SightingError::TagId(u32::MAX)),
                Outcome::Created(0),
            ]
        );
    }

    #[test]
    fn a_full_map_refuses_new_landmarks_and_keeps_its_confirmed_ones() {
        let mut map = LandmarkMap::new(LandmarkConfig {
            max_landmarks: 3,
            ..LandmarkConfig::default()
        })
        .expect("valid config");
        feed(
            &mut map,
            0..3,
            &[crate_at(1, 0.0, 0.0), crate_at(2, 5.0, 0.0)],
        );
        let tentative = map.update(3, 1.5, &[cone_at(ConeColour::Blue, 2.0, 2.0)]);
        assert_eq!(tentative, [Outcome::Created(2)]);
        let more = map.update(
            4,
            2.0,
            &[cone_at(ConeColour::Blue, 3.0, 3.0), crate_at(9, -2.0, 0.0)],
        );
        assert_eq!(more, [Outcome::Refused(SightingError::Full(3)); 2]);
        assert_eq!(map.stats().refused_full, 2);
        // Long unseen, the tentative cone goes and frees its place; the crates stay.
        let later = map.update(5, 100.0, &[cone_at(ConeColour::Yellow, 1.0, 1.0)]);
        assert_eq!(later, [Outcome::Created(3)]);
        let kept: Vec<(u32, bool)> = map
            .landmarks()
            .iter()
            .map(|l| (l.id, l.confirmed))
            .collect();
        assert_eq!(kept, [(0, true), (1, true), (3, false)]);
    }

    #[test]
    fn the_report_prints_confirmed_crates_in_centimetres_both_ids_on_one_line() {
        let mut map = default_map();
        let red = Some(ConeColour::Red);
        feed(
            &mut map,
            0..3,
            &[
                tag_seen(2, 0.144, 0.1, 0.01, red),
                tag_seen(1, 0.144, 0.1, 0.01, red),
            ],
        );
        map.update(3, 1.5, &[crate_at(5, 1.0, 1.0)]);
        assert_eq!(
            map.report_lines(),
            ["Pos: (14.4, 10.0), ID: 1 & 2, Color: Red"]
        );
        let line = report_line(Point2::new(-0.0004, -1.23456), &[7], None);
        assert_eq!(line, "Pos: (0.0, -123.5), ID: 7, Color: Unknown");
    }

    #[test]
    fn confirmed_crates_closer_than_a_crate_are_merged_into_one() {
        let mut map = LandmarkMap::new(LandmarkConfig {
            gate_floor_m: 0.0,
            ..LandmarkConfig::default()
        })
        .expect("valid config");
        // 5 cm apart at 2 mm: too far to join, too close to be two crates.
        let (one, two) = (
            tag_seen(1, 1.0, 1.0, 0.002, None),
            tag_seen(2, 1.05, 1.0, 0.002, None),
        );
        feed(&mut map, 0..2, &[one, two]);
        assert_eq!(map.landmarks().len(), 2);
        feed(&mut map, 2..3, &[one, two]);
        let merged = map.landmarks();
        assert_eq!(merged.len(), 1, "{merged:?}");
        let l = &merged[0];
        assert_eq!((l.id, l.sightings, l.confirmed), (0, 12, true));
        assert_eq!(
            l.kind,
            LandmarkKind::Crate {
                ids: vec![1, 2],
                colour: None
            }
        );
        assert!((l.mean.x - 1.025).abs() < 1e-9, "{l:?}");
        assert_eq!(map.stats().merged, 1);
        assert_eq!(map.update(3, 1.5, &[two])[0], Outcome::Outlier(0));
    }

    #[test]
    fn a_crate_first_seen_through_an_outlier_moves_to_where_its_tag_is_seen() {
        let mut map = default_map();
        assert_eq!(
            map.update(0, 0.0, &[crate_at(5, 2.0, 2.0)]),
            [Outcome::Created(0)]
        );
        let outcomes: Vec<Outcome> = (1..=6)
            .flat_map(|frame| map.update(frame, frame as f64 * 0.2, &[crate_at(5, 1.0, 1.0)]))
            .collect();
        let (outlier, fused) = (Outcome::Outlier(0), Outcome::Fused(0));
        assert_eq!(outcomes, [outlier, outlier, fused, fused, fused, fused]);
        let l = &map.landmarks()[0];
        assert!(l.mean.distance_to(Point2::new(1.0, 1.0)) < 1e-9, "{l:?}");
        assert!(l.confirmed && l.sightings == 6 && l.outliers == 1, "{l:?}");
    }

    #[test]
    fn a_new_tag_joins_a_one_tag_crate_within_its_gate_never_a_two_tag_one() {
        let mut map = default_map();
        let outcomes = map.update(
            0,
            0.0,
            &[
                crate_at(1, 1.0, 1.0),
                crate_at(2, 1.01, 1.0),
                crate_at(3, 1.0, 1.01),
                crate_at(4, 3.0, 3.0),
            ],
        );
        use Outcome::{Created, Fused};
        assert_eq!(outcomes, [Created(0), Fused(0), Created(1), Created(2)]);
        let ids: Vec<LandmarkKind> = map.landmarks().into_iter().map(|l| l.kind).collect();
        let crate_of = |ids: Vec<u32>| LandmarkKind::Crate { ids, colour: None };
        assert_eq!(
            ids,
            [crate_of(vec![1, 2]), crate_of(vec![3]), crate_of(vec![4])]
        );
    }

    #[test]
    fn cones_associate_by_colour_and_position() {
        let mut map = default_map();
        let outcomes = map.update(
            0,
            0.0,
            &[
                cone_at(ConeColour::Blue, 0.0, 0.0),
                cone_at(ConeColour::Yellow, 0.0, 0.0),
                cone_at(ConeColour::Blue, 2.0, 0.0),
                cone_at(ConeColour::Blue, 0.01, 0.0),
                crate_at(1, 2.0, 0.0),
            ],
        );
        use Outcome::{Created, Fused};
        assert_eq!(
            outcomes,
            [Created(0), Created(1), Created(2), Fused(0), Created(3)]
        );
    }

    #[test]
    fn a_crates_colour_needs_a_clear_majority_of_frames() {
        let config = LandmarkConfig::default();
        assert_eq!(majority(&[5, 1, 0, 0], &config), Some(ConeColour::Red));
        assert_eq!(majority(&[0, 8, 0, 2], &config), Some(ConeColour::Green));
        assert_eq!(majority(&[3, 3, 0, 0], &config), None);
        assert_eq!(majority(&[0, 6, 0, 4], &config), None);
        assert_eq!(majority(&[2, 0, 0, 0], &config), None);
        assert_eq!(majority(&[u32::MAX; 4], &config), None);
        // Both faces in one frame are one vote.
        let mut map = default_map();
        let red = tag_seen(1, 1.0, 1.0, 0.01, Some(ConeColour::Red));
        feed(&mut map, 0..2, &[red, red]);
        let colour = |map: &LandmarkMap| match &map.landmarks()[0].kind {
            LandmarkKind::Crate { colour, .. } => *colour,
            LandmarkKind::Cone { .. } => None,
        };
        assert_eq!(colour(&map), None);
        feed(&mut map, 2..3, &[red]);
        assert_eq!(colour(&map), Some(ConeColour::Red));
    }

    #[test]
    fn outliers_of_a_confirmed_crate_are_counted_not_fused() {
        let mut map = default_map();
        feed(&mut map, 0..3, &[crate_at(1, 1.0, 1.0)]);
        let before = map.landmarks()[0].clone();
        assert!(before.confirmed);
        for frame in 3..10 {
            assert_eq!(
                map.update(frame, 2.0, &[crate_at(1, 1.5, 1.0)]),
                [Outcome::Outlier(0)]
            );
        }
        let after = &map.landmarks()[0];
        assert_eq!(
            (after.mean, after.sightings, after.outliers),
            (before.mean, 6, 7)
        );
        assert!(after.confirmed && map.landmarks().len() == 1);
        assert_eq!(map.stats().outliers, 7);
    }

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

    #[test]
    fn a_configuration_out_of_range_is_refused_naming_the_field() {
        let default = LandmarkConfig::default();
        assert_eq!(default.validate(), Ok(()));
        let e = LandmarkMap::new(LandmarkConfig {
            gate_chi2: 0.0,
            ..default
        })
        .expect_err("gate 0");
        assert_eq!(
            e.to_string(),
            "landmarks: gate_chi2 = 0 is outside its range 1…100"
        );
        let noise = SightingNoiseConfig {
            floor_std_m: -1.0,
            ..SightingNoiseConfig::default()
        };
        let e = LandmarkConfig { noise, ..default }
            .validate()
            .expect_err("negative std");
        assert!(e.to_string().starts_with("noise.floor_std_m = -1"), "{e}");
        let empty = LandmarkConfig {
            max_landmarks: 0,
            ..default
        };
        assert!(empty.validate().is_err());
    }
}
