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
mod tests;
