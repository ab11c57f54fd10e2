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
//!
//! `sighting` checks what comes in and `track` fuses it into one landmark; the map here
//! associates sightings with landmarks, merges those that are one object and prints the crates.

mod sighting;
mod track;

pub use sighting::{sighting_covariance, Sighting, SightingError, SightingNoiseConfig};

use std::collections::BTreeMap;

use mbot_firmware::bounds::{check, OutOfRange};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::{tag36h11, ConeColour};
use crate::geometry::Point2;
use sighting::Measurement;
use track::{gate, majority, Entry, Identity, Track};

/// χ² of 2 degrees of freedom at 99 %: a correct sighting falls outside the gate once in 100.
pub const CHI2_2DOF_99: f64 = 9.21;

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

/// Why a landmark map could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum LandmarkError {
    /// A setting is outside its range.
    #[error("landmarks: {0}")]
    Config(#[from] OutOfRange),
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
