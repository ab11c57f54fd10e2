//! One camera frame through perception: tags and their poses, crate centres, cones (the red
//! and green ones attached to the crate they stand on), all placed in the map with the robot's
//! pose at the frame's time, and the landmark map updated with what is sure enough to count.

use super::cones::{cone_centre, ConeDetection, ConeDetector, ConeDetectorConfig};
use super::image_input::rgb_to_grey;
use super::landmarks::{sighting_covariance, LandmarkConfig, LandmarkError, LandmarkMap, Sighting};
use super::tag_pose::{crate_centre, estimate_pose, TagPose};
use super::tags::{TagDetection, TagDetector, TagDetectorConfig, TagDetectorError};
use super::ConeColour;
use crate::camera::{CameraIntrinsics, CameraMount};
use crate::geometry::Pose2;
use image::RgbImage;
use mbot_firmware::bounds::{check, OutOfRange};
use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// What the warehouse looks like to perception, and how sure a sighting must be to count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerceptionConfig {
    /// The tags' black square, edge, m.
    pub tag_size_m: f64,
    /// The crates' edge (cubes, a tag centred on a face), m.
    pub crate_size_m: f64,
    /// The drop-off cones' base radius, m: a cone's position is its base's centre, this far
    /// beyond the edge the camera sees.
    pub cone_base_radius_m: f64,
    /// Tags farther than this are shown but not placed: their error grows with the square of
    /// the range.
    pub max_range_m: f64,
    /// Tags the detector is less sure of are shown but not placed.
    pub min_decision_margin: f64,
    /// Tags whose pose reprojects worse than this are shown but not placed, px.
    pub max_reprojection_px: f64,
    /// The tag detector.
    pub detector: TagDetectorConfig,
    /// The cone detector.
    pub cones: ConeDetectorConfig,
    /// The landmark map.
    pub landmarks: LandmarkConfig,
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        PerceptionConfig {
            tag_size_m: 0.10,
            crate_size_m: 0.15,
            cone_base_radius_m: 0.08,
            max_range_m: 1.5,
            min_decision_margin: 30.0,
            max_reprojection_px: 2.0,
            detector: TagDetectorConfig::default(),
            cones: ConeDetectorConfig::default(),
            landmarks: LandmarkConfig::default(),
        }
    }
}

impl PerceptionConfig {
    /// Tags 1 cm…1 m, crates larger than their tags, up to 5 m of range.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("tag_size_m", self.tag_size_m, 0.01, 1.0)?;
        check("crate_size_m", self.crate_size_m, self.tag_size_m, 2.0)?;
        check("cone_base_radius_m", self.cone_base_radius_m, 0.0, 0.5)?;
        check("max_range_m", self.max_range_m, 0.1, 5.0)?;
        check("min_decision_margin", self.min_decision_margin, 0.0, 255.0)?;
        check("max_reprojection_px", self.max_reprojection_px, 0.01, 50.0)?;
        self.detector.validate().map_err(|e| e.within("detector"))?;
        self.cones.validate().map_err(|e| e.within("cones"))?;
        self.landmarks.validate().map_err(|e| e.within("landmarks"))
    }
}

/// Why perception cannot start.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PerceptionError {
    /// A setting is outside its range.
    #[error("perception: {0}")]
    Config(#[from] OutOfRange),
    /// The detector could not be made (boxed: its own settings' error is large).
    #[error(transparent)]
    Detector(Box<TagDetectorError>),
}

/// A tag on a frame and, when it was good enough, where it puts its crate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeenTag {
    /// What the detector found.
    #[serde(flatten)]
    pub detection: TagDetection,
    /// Its pose in the camera frame, when the pose could be solved.
    pub pose: Option<TagPose>,
    /// The crate's centre in the map, when the tag was close and sure enough to place it.
    pub crate_centre: Option<[f64; 2]>,
}

/// A cone on a frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeenCone {
    /// What the detector found.
    #[serde(flatten)]
    pub detection: ConeDetection,
    /// The crate it stands on, by one of its tags.
    pub on_tag: Option<u32>,
    /// Where it stands in the map, for a cone on the floor.
    pub position: Option<[f64; 2]>,
}

/// Everything found on one frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct FrameResult {
    /// Tags.
    pub tags: Vec<SeenTag>,
    /// Cones.
    pub cones: Vec<SeenCone>,
    /// Sightings given to the landmark map.
    pub sightings: usize,
}

/// Perception's state: the detectors and the landmark map.
pub struct Perception {
    config: PerceptionConfig,
    intrinsics: CameraIntrinsics,
    mount: CameraMount,
    tags: TagDetector,
    cones: ConeDetector,
    landmarks: LandmarkMap,
}

impl Perception {
    /// Perception for frames from `intrinsics`' camera mounted at `mount`.
    pub fn new(
        config: PerceptionConfig,
        intrinsics: CameraIntrinsics,
        mount: CameraMount,
    ) -> Result<Self, PerceptionError> {
        Self::validate(&config, &intrinsics, &mount)?;
        Ok(Perception {
            tags: TagDetector::new(config.detector)
                .map_err(|e| PerceptionError::Detector(Box::new(e)))?,
            cones: ConeDetector::new(config.cones.clone())?,
            landmarks: LandmarkMap::new(config.landmarks).map_err(|e| match e {
                LandmarkError::Config(e) => PerceptionError::Config(e.within("landmarks")),
            })?,
            config,
            intrinsics,
            mount,
        })
    }

    /// Whether [`Perception::new`] takes these: every setting within its range. Checks without
    /// making a detector (the library's are not `Send`, and each leaks its tag family).
    pub fn validate(
        config: &PerceptionConfig,
        intrinsics: &CameraIntrinsics,
        mount: &CameraMount,
    ) -> Result<(), PerceptionError> {
        config.validate()?;
        intrinsics.validate()?;
        mount.validate()?;
        Ok(())
    }

    /// The landmarks so far.
    pub fn landmarks(&self) -> &LandmarkMap {
        &self.landmarks
    }

    /// Finds what is on `image`, taken at `time_s` from `robot` (the map pose then), and gives
    /// the sure sightings to the landmark map. A frame of another size than the camera's is
    /// not looked at (its intrinsics would be wrong).
    pub fn process(
        &mut self,
        frame: u64,
        time_s: f64,
        image: &RgbImage,
        robot: Pose2,
    ) -> FrameResult {
        if image.dimensions() != (self.intrinsics.width, self.intrinsics.height) {
            return FrameResult::default();
        }
        let grey = rgb_to_grey(image);
        let detections = self.tags.detect(&grey).unwrap_or_default();
        let camera_to_robot = self.mount.camera_to_robot();
        let mut sightings = Vec::new();
        let mut tags = Vec::with_capacity(detections.len());
        for detection in detections {
            let pose = estimate_pose(&detection, &self.intrinsics, self.config.tag_size_m);
            let placed = pose.as_ref().filter(|p| {
                p.translation_m.norm() <= self.config.max_range_m
                    && p.reprojection_px <= self.config.max_reprojection_px
                    && detection.decision_margin >= self.config.min_decision_margin
                    && detection.hamming == 0
            });
            let centre =
                placed.map(|p| crate_centre(p, self.config.crate_size_m, &camera_to_robot, robot));
            if let (Some(centre), Some(p)) = (centre, placed) {
                let in_robot = camera_to_robot * Point3::from(p.translation_m);
                let range_m = in_robot.coords.xy().norm();
                let bearing_rad = in_robot.y.atan2(in_robot.x);
                let noise = &self.config.landmarks.noise;
                if let Ok(covariance) = sighting_covariance(range_m, bearing_rad, robot, noise) {
                    sightings.push(Sighting::Crate {
                        tag_id: detection.id,
                        centre,
                        covariance,
                        cone: None,
                    });
                }
            }
            tags.push(SeenTag {
                detection,
                pose,
                crate_centre: centre.map(|c| [c.x, c.y]),
            });
        }
        let cones = self.cones.detect(image);
        let mut seen_cones = Vec::with_capacity(cones.len());
        for cone in cones {
            let on_tag = matches!(cone.colour, ConeColour::Red | ConeColour::Green)
                .then(|| self.crate_under(&cone, &tags))
                .flatten();
            let position = match on_tag {
                Some(id) => {
                    // The crate's sighting carries the colour.
                    if let Some(Sighting::Crate { cone: c, .. }) = sightings
                        .iter_mut()
                        .find(|s| matches!(s, Sighting::Crate { tag_id, .. } if *tag_id == id))
                    {
                        *c = Some(cone.colour);
                    }
                    None
                }
                None => cone_centre(
                    &self.intrinsics,
                    &self.mount,
                    robot,
                    cone.base_px,
                    0.0,
                    self.config.cone_base_radius_m,
                ),
            };
            let near =
                position.filter(|p| p.distance_to(robot.position()) <= self.config.max_range_m);
            if let Some(p) = near {
                let range_m = p.distance_to(robot.position());
                let bearing_rad = (p.y - robot.y).atan2(p.x - robot.x) - robot.theta;
                let noise = &self.config.landmarks.noise;
                if let Ok(covariance) = sighting_covariance(range_m, bearing_rad, robot, noise) {
                    sightings.push(Sighting::Cone {
                        colour: cone.colour,
                        position: p,
                        covariance,
                    });
                }
            }
            seen_cones.push(SeenCone {
                detection: cone,
                on_tag,
                position: position.map(|p| [p.x, p.y]),
            });
        }
        let count = sightings.len();
        self.landmarks.update(frame, time_s, &sightings);
        FrameResult {
            tags,
            cones: seen_cones,
            sightings: count,
        }
    }

    /// The tag of the crate whose top `cone` stands on: the one whose crate-top centre,
    /// projected into the image, is nearest the cone's base, within half a crate's width.
    fn crate_under(&self, cone: &ConeDetection, tags: &[SeenTag]) -> Option<u32> {
        let half = self.config.crate_size_m / 2.0;
        let base = nalgebra::Point2::new(cone.base_px[0], cone.base_px[1]);
        tags.iter()
            .filter_map(|t| {
                let pose = t.pose.as_ref()?;
                // Camera frame: the crate's centre is half a crate behind the tag, its top
                // half a crate above the centre (the tag's −y points up on an upright tag).
                let normal = pose.rotation * Vector3::z();
                let up = pose.rotation * -Vector3::y();
                let top = Point3::from(pose.translation_m + normal * half + up * half);
                let at = self.intrinsics.project(&top)?;
                let scale_px = self.config.crate_size_m * self.intrinsics.fx / top.z;
                let d = (at - base).norm();
                (d <= scale_px * 0.5).then_some((d, t.detection.id))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, id)| id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_of_the_wrong_size_is_not_looked_at() {
        let mut p = Perception::new(
            PerceptionConfig::default(),
            CameraIntrinsics::default(),
            CameraMount::default(),
        )
        .expect("perception");
        let found = p.process(0, 0.0, &RgbImage::new(64, 48), Pose2::default());
        assert_eq!(found, FrameResult::default());
    }

    #[test]
    fn settings_outside_their_range_are_refused() {
        let config = PerceptionConfig {
            crate_size_m: 0.01,
            ..PerceptionConfig::default()
        };
        let made = Perception::new(config, CameraIntrinsics::default(), CameraMount::default());
        assert!(matches!(made, Err(PerceptionError::Config(_))));
    }
}
