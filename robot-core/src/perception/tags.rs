//! Finding tag36h11 tags in a grey image with the AprilRobotics detector (the `apriltag`
//! crate builds the C library from source). Its detections are taken as they are: corners in
//! the library's order, sub-pixel, and what it says about how sure it is.

use image::GrayImage;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::tag36h11;
use crate::camera::MAX_SIDE_PX;
use mbot_firmware::bounds::{check, OutOfRange};

/// The detector's settings; the defaults are the library's own.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TagDetectorConfig {
    /// Quads are looked for on an image this many times smaller; decoding uses all pixels.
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
    /// Decimation 1…8, blur 0…5 px, up to 3 bits corrected, margin 0…255.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("decimation", self.decimation, 1.0, 8.0)?;
        check("blur_sigma_px", self.blur_sigma_px, 0.0, 5.0)?;
        check("max_hamming", f64::from(self.max_hamming), 0.0, 3.0)?;
        check("min_decision_margin", self.min_decision_margin, 0.0, 255.0)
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

/// Why detection could not run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TagDetectorError {
    /// A setting is outside its range.
    #[error("tag detector: {0}")]
    Config(#[from] OutOfRange),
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

    /// Every tag36h11 tag in `image`, in the library's order.
    pub fn detect(&mut self, image: &GrayImage) -> Result<Vec<TagDetection>, TagDetectorError> {
        let (width, height) = image.dimensions();
        if width == 0 || height == 0 || width > MAX_SIDE_PX || height > MAX_SIDE_PX {
            return Err(TagDetectorError::ImageSize { width, height });
        }
        let (w, h) = (width as usize, height as usize);
        let mut buffer = apriltag::Image::zeros_with_stride(w, h, w)
            .map_err(|e| TagDetectorError::Library(e.to_string()))?;
        buffer.as_slice_mut().copy_from_slice(image.as_raw());
        let min_margin = self.config.min_decision_margin;
        Ok(self
            .detector
            .detect(&buffer)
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
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
