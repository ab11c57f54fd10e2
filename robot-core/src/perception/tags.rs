//! Finding tag36h11 tags in a grey image with the AprilRobotics detector (the `apriltag`
//! crate builds the C library from source). Its detections are taken as they are: corners in
//! the library's order, sub-pixel, and what it says about how sure it is.

use image::GrayImage;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::tag36h11;
use crate::camera::MAX_SIDE_PX;
use mbot_firmware::bounds::{check, OutOfRange};

/// The side of the library's threshold tiles, px of the decimated image.
const THRESHOLD_TILE_PX: u32 = 4;

/// The detector's settings; the defaults are the library's own.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TagDetectorConfig {
    /// Quads are looked for on an image this many times smaller; decoding uses all pixels.
    /// 1.5 or a whole number: the library decimates by the whole part but scales the corners
    /// back by the value, so 2.5 puts every quad in the wrong place.
    pub decimation: f64,
    /// Gaussian blur before segmentation, px (0 = none).
    pub blur_sigma_px: f64,
    /// Snap the quads' edges to the strongest gradients nearby.
    pub refine_edges: bool,
    /// Bit errors corrected: 0…3; more finds worn tags and reads more noise as tags.
    pub max_hamming: u32,
    /// Detections the library is less sure of than this are dropped (0 keeps all).
    pub min_decision_margin: f64,
}

impl Default for TagDetectorConfig {
    fn default() -> Self {
        TagDetectorConfig {
            decimation: 2.0,
            blur_sigma_px: 0.0,
            refine_edges: true,
            max_hamming: 2,
            min_decision_margin: 0.0,
        }
    }
}

impl TagDetectorConfig {
    /// Decimation 1…8, blur 0…5 px, up to 3 bits corrected, margin 0…255 (the detector also
    /// needs the decimation to be 1.5 or whole).
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("decimation", self.decimation, 1.0, 8.0)?;
        check("blur_sigma_px", self.blur_sigma_px, 0.0, 5.0)?;
        check("max_hamming", f64::from(self.max_hamming), 0.0, 3.0)?;
        check("min_decision_margin", self.min_decision_margin, 0.0, 255.0)
    }

    /// A side after decimation, as the library computes it.
    fn decimated(&self, side_px: u32) -> u32 {
        if self.decimation == 1.5 {
            side_px / 3 * 2
        } else {
            // Validated: a whole number 1…8.
            1 + side_px.saturating_sub(1) / self.decimation as u32
        }
    }
}

/// One tag found in an image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TagDetection {
    /// The tag's ID in tag36h11.
    pub id: u32,
    /// Bits that had to be corrected.
    pub hamming: u32,
    /// The library's confidence: the mean difference between the bits' grey levels and the
    /// black/white threshold.
    pub decision_margin: f64,
    /// The tag's centre, px.
    pub center_px: [f64; 2],
    /// The black square's corners, px, in the library's order (counter-clockwise in the image
    /// from the tag's bottom-left as printed).
    pub corners_px: [[f64; 2]; 4],
}

impl TagDetection {
    /// The corners in OpenCV's pixel convention, the camera model's: a pixel's centre at whole
    /// numbers. The library puts the image's corner at (0, 0), so its pixel centres are at
    /// +0.5 (measured on renders: its corners sit half a pixel right of and below the true
    /// projections).
    pub fn corners_centred_px(&self) -> [[f64; 2]; 4] {
        self.corners_px
            .map(|[x, y]| [x - LIBRARY_PIXEL_OFFSET, y - LIBRARY_PIXEL_OFFSET])
    }
}

/// Where the library puts a pixel's centre, px from its corner.
pub const LIBRARY_PIXEL_OFFSET: f64 = 0.5;

/// Why detection could not run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TagDetectorError {
    /// A setting is outside its range.
    #[error("tag detector: {0}")]
    Config(#[from] OutOfRange),
    /// A decimation the library cannot undo.
    #[error("tag detector: decimation = {0} must be 1.5 or a whole number")]
    Decimation(f64),
    /// The image is empty or larger than a camera delivers.
    #[error("image is {width} × {height} px; sides must be 1…{MAX_SIDE_PX}")]
    ImageSize {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
    /// The C library could not allocate.
    #[error("tag detector: {0}")]
    Library(String),
}

/// The detector, with its buffers. The library's detector is not `Send`: make one per thread.
pub struct TagDetector {
    detector: apriltag::Detector,
    config: TagDetectorConfig,
}

impl TagDetector {
    /// A tag36h11 detector on one thread (the library's results do not depend on threads, its
    /// time does; the robot runs detection beside the autonomy on two cores).
    pub fn new(config: TagDetectorConfig) -> Result<Self, TagDetectorError> {
        config.validate()?;
        if config.decimation != 1.5 && config.decimation.fract() != 0.0 {
            return Err(TagDetectorError::Decimation(config.decimation));
        }
        let mut detector = apriltag::Detector::builder()
            .add_family_bits(apriltag::Family::tag_36h11(), config.max_hamming as usize)
            .build()
            .map_err(|e| TagDetectorError::Library(e.to_string()))?;
        detector.set_thread_number(1);
        detector.set_decimation(config.decimation as f32);
        detector.set_sigma(config.blur_sigma_px as f32);
        detector.set_refine_edges(config.refine_edges);
        Ok(TagDetector { detector, config })
    }

    /// The settings it was made with.
    pub fn config(&self) -> &TagDetectorConfig {
        &self.config
    }

    /// Every tag36h11 tag in `image`, in the library's order. A frame less than one of the
    /// library's 4 px threshold tiles across after decimation holds no tag, and is not given
    /// to the library: its thresholding reads outside the image then (found by fuzzing).
    pub fn detect(&mut self, image: &GrayImage) -> Result<Vec<TagDetection>, TagDetectorError> {
        let min_margin = self.config.min_decision_margin;
        Ok(self
            .detect_raw(image)?
            .into_iter()
            .filter(|d| f64::from(d.decision_margin()) >= min_margin)
            .filter_map(|d| {
                let id = u32::try_from(d.id())
                    .ok()
                    .filter(|&id| id < tag36h11::CODE_COUNT)?;
                Some(TagDetection {
                    id,
                    hamming: u32::try_from(d.hamming()).ok()?,
                    decision_margin: f64::from(d.decision_margin()),
                    center_px: d.center(),
                    corners_px: d.corners(),
                })
            })
            .collect())
    }

    /// The library's own detections, before any is dropped.
    fn detect_raw(
        &mut self,
        image: &GrayImage,
    ) -> Result<Vec<apriltag::Detection>, TagDetectorError> {
        let (width, height) = image.dimensions();
        if width == 0 || height == 0 || width > MAX_SIDE_PX || height > MAX_SIDE_PX {
            return Err(TagDetectorError::ImageSize { width, height });
        }
        if self.config.decimated(width) < THRESHOLD_TILE_PX
            || self.config.decimated(height) < THRESHOLD_TILE_PX
        {
            return Ok(Vec::new());
        }
        let (w, h) = (width as usize, height as usize);
        let mut buffer = apriltag::Image::zeros_with_stride(w, h, w)
            .map_err(|e| TagDetectorError::Library(e.to_string()))?;
        buffer.as_slice_mut().copy_from_slice(image.as_raw());
        Ok(self.detector.detect(&buffer))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::CameraIntrinsics;
    use crate::perception::image_input::{load_image, to_grey};
    use crate::perception::tag_pose::solve_tag_pose;
    use nalgebra::{Matrix3, Point3, Rotation3, UnitQuaternion, Vector3};

    /// Tag `id` drawn upright, `cell_px` pixels a cell, on a grey page.
    fn drawn_tag(id: u32, cell_px: u32) -> GrayImage {
        let cells = tag36h11::cells(id).expect("id in the family");
        let margin = 2 * cell_px;
        let side = tag36h11::TOTAL_CELLS as u32 * cell_px + 2 * margin;
        GrayImage::from_fn(side, side, |x, y| {
            let inside = |v: u32| v >= margin && v < side - margin;
            let level = if inside(x) && inside(y) {
                let (cx, cy) = ((x - margin) / cell_px, (y - margin) / cell_px);
                if cells[cy as usize][cx as usize] {
                    230
                } else {
                    20
                }
            } else {
                128
            };
            image::Luma([level])
        })
    }

    #[test]
    fn drawn_tags_are_read_back_with_their_ids() {
        let mut detector = TagDetector::new(TagDetectorConfig::default()).expect("detector");
        for id in [0, 1, 7, 42, 100, 333, 586] {
            let found = detector.detect(&drawn_tag(id, 8)).expect("detect");
            assert_eq!(found.len(), 1, "tag {id}: {found:?}");
            assert_eq!((found[0].id, found[0].hamming), (id, 0));
            // The black square spans cells 1…9 of the drawn tag, 16 px of margin away.
            let [x, y] = found[0].center_px;
            assert!((x - 56.0).abs() < 1.0 && (y - 56.0).abs() < 1.0, "{x} {y}");
        }
    }

    #[test]
    fn an_empty_image_is_refused() {
        let mut detector = TagDetector::new(TagDetectorConfig::default()).expect("detector");
        let err = detector.detect(&GrayImage::new(0, 0)).expect_err("empty");
        assert!(matches!(err, TagDetectorError::ImageSize { .. }));
    }

    #[test]
    fn a_frame_smaller_than_a_threshold_tile_has_no_tags() {
        for decimation in [1.0, 1.5, 2.0, 8.0] {
            let config = TagDetectorConfig {
                decimation,
                ..TagDetectorConfig::default()
            };
            let mut detector = TagDetector::new(config).expect("detector");
            // The fuzzer's 4 × 3 frame, and the largest still too small at each decimation.
            let side = (4.0 * decimation).ceil() as u32 - 1;
            for (w, h) in [(4, 3), (side, 200), (200, side)] {
                let frame = GrayImage::from_pixel(w, h, image::Luma([128]));
                assert_eq!(detector.detect(&frame), Ok(Vec::new()), "{w} × {h}");
            }
        }
    }

    #[test]
    fn a_decimation_the_library_cannot_undo_is_refused() {
        for decimation in [2.5, 3.7] {
            let config = TagDetectorConfig {
                decimation,
                ..TagDetectorConfig::default()
            };
            assert!(matches!(
                TagDetector::new(config),
                Err(TagDetectorError::Decimation(_))
            ));
        }
    }

    #[test]
    fn a_page_without_tags_has_no_detections() {
        let mut detector = TagDetector::new(TagDetectorConfig::default()).expect("detector");
        let page = GrayImage::from_fn(320, 240, |x, y| {
            image::Luma([((x * 7 + y * 3) % 256) as u8])
        });
        assert!(detector.detect(&page).expect("detect").is_empty());
    }

    #[test]
    fn settings_outside_their_range_are_refused() {
        let config = TagDetectorConfig {
            max_hamming: 4,
            ..TagDetectorConfig::default()
        };
        assert!(matches!(
            TagDetector::new(config),
            Err(TagDetectorError::Config(_))
        ));
    }

    /// The AprilRobotics library's test photos, beside the corners it publishes for them.
    const PHOTOS: [&str; 3] = [
        "33369213973_9d9bb4cc96_c",
        "34085369442_304b6bafd9_c",
        "34139872896_defdb2f8d9_c",
    ];

    fn photo_path(name: &str, extension: &str) -> String {
        format!(
            "{}/../tests/data/apriltag/{name}.{extension}",
            env!("CARGO_MANIFEST_DIR")
        )
    }

    fn photo(name: &str) -> GrayImage {
        let bytes = std::fs::read(photo_path(name, "jpg")).expect("the photo");
        to_grey(&load_image(&bytes).expect("a JPEG"))
    }

    /// `id, (x y), (x y), (x y), (x y)` per line.
    fn published(name: &str) -> Vec<(u32, [[f64; 2]; 4])> {
        let text = std::fs::read_to_string(photo_path(name, "txt")).expect("the corners");
        text.lines()
            .filter(|l| !l.trim().is_empty())
            .map(|line| {
                let numbers: Vec<f64> = line
                    .split(|c: char| c == ',' || c == '(' || c == ')' || c.is_whitespace())
                    .filter(|s| !s.is_empty())
                    .map(|s| s.parse().expect("a number"))
                    .collect();
                assert_eq!(numbers.len(), 9, "{line}");
                let corner = |k: usize| [numbers[1 + 2 * k], numbers[2 + 2 * k]];
                (
                    numbers[0] as u32,
                    [corner(0), corner(1), corner(2), corner(3)],
                )
            })
            .collect()
    }

    /// For each published tag, the largest corner distance to the nearest detection of its ID
    /// (none farther than 5 px: missed); and how many detections matched no published tag.
    fn compare(
        found: &[TagDetection],
        published: &[(u32, [[f64; 2]; 4])],
    ) -> (Vec<Option<f64>>, usize) {
        let error = |d: &TagDetection, corners: &[[f64; 2]; 4]| {
            (0..4)
                .map(|k| {
                    let [x, y] = d.corners_px[k];
                    (x - corners[k][0]).hypot(y - corners[k][1])
                })
                .fold(0.0, f64::max)
        };
        let mut matched = vec![false; found.len()];
        let errors = published
            .iter()
            .map(|(id, corners)| {
                let (i, e) = found
                    .iter()
                    .enumerate()
                    .filter(|(_, d)| d.id == *id)
                    .map(|(i, d)| (i, error(d, corners)))
                    .min_by(|a, b| a.1.total_cmp(&b.1))?;
                (e <= 5.0).then(|| {
                    matched[i] = true;
                    e
                })
            })
            .collect();
        (errors, matched.iter().filter(|m| !**m).count())
    }

    /// What the library's test sets (test/test_detection.c from 3.4.5 on): every pixel for
    /// quads, edges as fitted. Its published corners were made with these.
    fn library_test_settings() -> TagDetectorConfig {
        TagDetectorConfig {
            decimation: 1.0,
            refine_edges: false,
            ..TagDetectorConfig::default()
        }
    }

    #[test]
    fn the_library_test_photos_give_its_published_corners_at_its_test_settings() {
        let mut detector = TagDetector::new(library_test_settings()).expect("detector");
        for name in PHOTOS {
            let found = detector.detect(&photo(name)).expect("detect");
            let (errors, extra) = compare(&found, &published(name));
            // Measured: 0.12, 0.21 and 0.31 px at most; the rest is the JPEG decoders'
            // difference (the library's own decoder reads the luma plane).
            assert!(
                errors.iter().all(|e| e.is_some_and(|e| e < 1.0)) && extra == 0,
                "{name}: {errors:?}, {extra} extra"
            );
        }
    }

    #[test]
    fn at_the_default_settings_the_photos_show_fewer_tags_each_as_published() {
        // Quads looked for at half resolution miss the tags 15–20 px across; the edges
        // refined on the full image move the corners by up to 1.9 px from the published ones.
        let mut detector = TagDetector::new(TagDetectorConfig::default()).expect("detector");
        for (name, expected) in PHOTOS.into_iter().zip([9, 18, 7]) {
            let found = detector.detect(&photo(name)).expect("detect");
            let (errors, extra) = compare(&found, &published(name));
            let seen: Vec<f64> = errors.iter().flatten().copied().collect();
            assert_eq!((seen.len(), extra), (expected, 0), "{name}: {errors:?}");
            assert!(seen.iter().all(|e| *e < 2.0), "{name}: {errors:?}");
        }
    }

    #[test]
    fn poses_use_the_librarys_tag_frame() {
        // A camera for the photos (theirs is unknown); no distortion, as the library assumes.
        let camera = CameraIntrinsics {
            width: 799,
            height: 533,
            fx: 800.0,
            fy: 800.0,
            cx: 399.5,
            cy: 266.5,
            distortion: None,
        };
        let size_m = 0.1;
        let params = apriltag::TagParams {
            tagsize: size_m,
            fx: camera.fx,
            fy: camera.fy,
            cx: camera.cx,
            cy: camera.cy,
        };
        // The library's tag frame: its corners 0…3 at (−s, s), (s, s), (s, −s), (−s, −s).
        let s = size_m / 2.0;
        let model = [[-s, s], [s, s], [s, -s], [-s, -s]].map(|[x, y]| Point3::new(x, y, 0.0));
        let reprojection = |r: &Rotation3<f64>, t: &Vector3<f64>, corners: &[[f64; 2]; 4]| {
            let squares: f64 = model
                .iter()
                .zip(corners)
                .map(|(p, [u, v])| {
                    let at = camera.project(&(r * p + t)).expect("in front");
                    (at.x - u).powi(2) + (at.y - v).powi(2)
                })
                .sum();
            (squares / 4.0).sqrt()
        };
        let mut detector = TagDetector::new(library_test_settings()).expect("detector");
        let (mut tags, mut same) = (0, 0);
        for name in PHOTOS {
            for d in detector.detect_raw(&photo(name)).expect("detect") {
                let corners = d.corners();
                let ours = solve_tag_pose(&corners, &camera, size_m).expect("our pose");
                // Theirs: both local minima of its orthogonal iteration, when it finds two.
                let theirs: Vec<(Rotation3<f64>, Vector3<f64>)> = d
                    .estimate_tag_pose_orthogonal_iteration(&params, 50)
                    .iter()
                    .map(|e| {
                        let r = Matrix3::from_row_slice(e.pose.rotation().data());
                        let t = Vector3::from_row_slice(e.pose.translation().data());
                        (Rotation3::from_matrix(&r), t)
                    })
                    .collect();
                let best_theirs = theirs
                    .iter()
                    .map(|(r, t)| reprojection(r, t, &corners))
                    .fold(f64::INFINITY, f64::min);
                // Ours minimises the pixel error; theirs an error in space.
                assert!(
                    ours.reprojection_px <= best_theirs + 1e-3,
                    "{name}: {ours:?}"
                );
                tags += 1;
                let q = |r: &Rotation3<f64>| UnitQuaternion::from_rotation_matrix(r);
                same += usize::from(theirs.iter().any(|(r, t)| {
                    q(&ours.rotation).angle_to(&q(r)) < 1f64.to_radians()
                        && (ours.translation_m - t).norm() < 0.01 * t.norm()
                }));
            }
        }
        // Measured: 33 of 47 within 1° and 1 %; the rest are far tags whose two minima are
        // nearly as good, where the library keeps one that reprojects worse.
        assert_eq!(tags, 47);
        assert!(same >= 30, "{same} of {tags}");
    }
}
