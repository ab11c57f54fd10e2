//! One landmark's estimate: its sightings fused in information form behind a gate, its colour
//! votes, a tentative crate's challenger, and when it has been seen enough to be confirmed.

use nalgebra::{Matrix2, Vector2};

use super::sighting::{eigenvalues, inverse_spd, Measurement};
use super::LandmarkConfig;
use crate::perception::ConeColour;

/// The colours, in the order of a track's votes.
const COLOURS: [ConeColour; 4] = [
    ConeColour::Red,
    ConeColour::Green,
    ConeColour::Blue,
    ConeColour::Yellow,
];

/// The squared Mahalanobis distance of `delta`, between two estimates whose covariances sum to
/// `sum`, when it passes the gate.
pub(super) fn gate(
    delta: &Vector2<f64>,
    sum: &Matrix2<f64>,
    config: &LandmarkConfig,
) -> Option<f64> {
    let d2 = delta.dot(&(inverse_spd(sum) * delta));
    (d2 <= config.gate_chi2 || delta.norm() <= config.gate_floor_m).then_some(d2)
}

/// The clear majority of a crate's colour votes, if there is one.
pub(super) fn majority(votes: &[u32; 4], config: &LandmarkConfig) -> Option<ConeColour> {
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
pub(super) struct Track {
    information: Matrix2<f64>,
    information_mean: Vector2<f64>,
    pub(super) mean: Vector2<f64>,
    pub(super) covariance: Matrix2<f64>,
    pub(super) sightings: u32,
    pub(super) frames: u32,
    last_frame: u64,
    pub(super) first_seen_s: f64,
    last_seen_s: f64,
    /// Frames that saw a cone on it, by colour (in the order of [`COLOURS`]).
    pub(super) votes: [u32; 4],
    last_vote_frame: Option<u64>,
}

impl Track {
    pub(super) fn new(frame: u64, time_s: f64, m: &Measurement, cone: Option<ConeColour>) -> Self {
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
    pub(super) fn gate(&self, m: &Measurement, config: &LandmarkConfig) -> Option<f64> {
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

    pub(super) fn std_m(&self) -> f64 {
        eigenvalues(&self.covariance).1.max(0.0).sqrt()
    }
}

/// What a stored landmark is: a crate by its tag IDs (sorted, at most 2), a cone by colour.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Identity {
    Crate(Vec<u32>),
    Cone(ConeColour),
}

/// A stored landmark.
#[derive(Debug, Clone)]
pub(super) struct Entry {
    pub(super) identity: Identity,
    pub(super) track: Track,
    /// A tentative crate's refused sightings that agree with each other.
    pub(super) challenger: Option<Track>,
    /// Sightings associated with it, fused or not.
    pub(super) associated: u32,
    pub(super) last_seen_s: f64,
    pub(super) confirmed: bool,
}

impl Entry {
    pub(super) fn outliers(&self) -> u32 {
        self.associated.saturating_sub(self.track.sightings)
    }

    pub(super) fn fuse(
        &mut self,
        frame: u64,
        time_s: f64,
        m: &Measurement,
        cone: Option<ConeColour>,
    ) {
        self.associated = self.associated.saturating_add(1);
        self.last_seen_s = self.last_seen_s.max(time_s);
        self.track.fuse(frame, time_s, m, cone);
    }

    /// A sighting of this crate's tag that its gate refused.
    pub(super) fn refuse(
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

    pub(super) fn meets_confirmation(&self, config: &LandmarkConfig) -> bool {
        let t = &self.track;
        t.sightings >= config.min_sightings
            && t.frames >= config.min_frames
            && t.last_seen_s - t.first_seen_s >= config.min_span_s
            && t.std_m() <= config.max_std_m
            && f64::from(self.outliers()) <= config.max_outlier_ratio * f64::from(self.associated)
    }

    pub(super) fn absorb(&mut self, other: Entry) {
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
