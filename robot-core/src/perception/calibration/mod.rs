//! Camera calibration from an AprilTag grid board, as Zhang (2000) and OpenCV's
//! `calibrateCamera` do it with a checkerboard: the tag detector gives each tag's corners and
//! ID, so every corner's place on the board is known without a corner finder.
//!
//! Pixel coordinates are OpenCV's and [`CameraIntrinsics`]': a pixel's centre at whole
//! numbers (the detector's corners are moved there, see
//! [`TagDetection::corners_centred_px`]), so a camera file from here and one from OpenCV's
//! `calibrateCamera` mean the same.
//!
//! `board` is the board's geometry and pictures; `zhang` gives the closed-form start and
//! `refine` the final fit over the lens and every view's pose, both solved by `least_squares`.

mod board;
#[cfg(test)]
mod fixtures;
mod least_squares;
mod refine;
mod zhang;

pub use board::{board_image, render_view, AprilGrid, BoardError};

use nalgebra::{Matrix3, Point2, Point3, Vector2};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::tag36h11;
use super::tags::TagDetection;
use crate::camera::{CameraIntrinsics, MAX_SIDE_PX};
use least_squares::{levenberg_marquardt, Minimum};
use mbot_firmware::bounds::{check, OutOfRange};
use refine::{Bundle, BundleNormal, Model};
use zhang::{closed_form_intrinsics, fit_homography, pose_from_homography};

/// The calibration's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationConfig {
    /// A view with fewer of the board's tags is left out: a few tags pin its pose badly.
    pub min_tags_per_view: u32,
    /// Usable views needed; Zhang's method needs three planes in different orientations.
    pub min_views: u32,
    /// A tag with a corner nearer the image's edge than this is left out: where the edge cuts
    /// its black square, the detector takes the edge for the square's side.
    pub edge_margin_px: f64,
    /// Keep k3 = 0, as OpenCV users do for lenses with little distortion: the sixth-order term
    /// otherwise fits noise at the image's edges, where the board was seldom seen.
    pub fix_k3: bool,
    /// Levenberg–Marquardt iterations at most, over all intrinsics and view poses.
    pub max_iterations: u32,
    /// A calibration whose focal lengths are more uncertain than this (one standard deviation
    /// over the focal length) is refused: its views did not tilt the board enough.
    pub max_focal_std_fraction: f64,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        CalibrationConfig {
            min_tags_per_view: 4,
            min_views: 3,
            edge_margin_px: 5.0,
            fix_k3: false,
            max_iterations: 100,
            max_focal_std_fraction: 0.005,
        }
    }
}

impl CalibrationConfig {
    /// 1…587 tags a view, 3…10 000 views, margins of 0…100 px, 1…10 000 iterations,
    /// uncertainty 0…1.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        let codes = f64::from(tag36h11::CODE_COUNT);
        check(
            "min_tags_per_view",
            f64::from(self.min_tags_per_view),
            1.0,
            codes,
        )?;
        check("min_views", f64::from(self.min_views), 3.0, 10_000.0)?;
        check("edge_margin_px", self.edge_margin_px, 0.0, 100.0)?;
        check(
            "max_iterations",
            f64::from(self.max_iterations),
            1.0,
            10_000.0,
        )?;
        check(
            "max_focal_std_fraction",
            self.max_focal_std_fraction,
            0.0,
            1.0,
        )
    }
}

/// Why a calibration could not be made.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CalibrationError {
    /// A setting is outside its range.
    #[error("calibration: {0}")]
    Config(#[from] OutOfRange),
    /// The board is not one that can be printed.
    #[error("board: {0}")]
    Board(OutOfRange),
    /// The image size is empty or larger than a camera delivers.
    #[error("image is {width} × {height} px; sides must be 1…{MAX_SIDE_PX}")]
    ImageSize {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
    /// Too few views show enough of the board.
    #[error(
        "{usable} of {total} views are usable and calibration needs {required}: each must show \
         at least {min_tags} of the board's tags, not seen edge-on"
    )]
    TooFewViews {
        /// Views that could be used.
        usable: usize,
        /// Views given.
        total: usize,
        /// Views needed.
        required: usize,
        /// Tags a view needs.
        min_tags: usize,
    },
    /// The views cannot tell the focal lengths and principal point apart.
    #[error(
        "the views do not determine the camera ({0}): tilt the board 20–45° left, right, up \
         and down across the views"
    )]
    Degenerate(&'static str),
    /// The fit converged, but its focal lengths are too uncertain to be used.
    #[error(
        "the focal lengths are uncertain by ±{fx_std_px:.1} / ±{fy_std_px:.1} px (more than \
         {max_percent}%): tilt the board more, in more directions"
    )]
    Uncertain {
        /// One standard deviation of fx, px.
        fx_std_px: f64,
        /// One standard deviation of fy, px.
        fy_std_px: f64,
        /// The largest accepted, percent of the focal length.
        max_percent: f64,
    },
}

/// What happened to one view.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum ViewOutcome {
    /// The view is in the calibration.
    Used {
        /// Mean reprojection error of its corners, px.
        mean_error_px: f64,
        /// Largest reprojection error of its corners, px.
        max_error_px: f64,
        /// The board's rotation in the camera frame, as a rotation vector, rad.
        rotation_rad: [f64; 3],
        /// The board's origin in the camera frame, m.
        translation_m: [f64; 3],
    },
    /// Fewer of the board's tags than the configuration asks for.
    TooFewTags,
    /// The tags' corners do not fix the board's plane (seen edge-on, or in a line).
    Degenerate,
}

/// One view in the calibration's report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ViewReport {
    /// The board's tags found in the view.
    pub tags: usize,
    /// Whether it was used, and how well the calibration explains it.
    pub outcome: ViewOutcome,
}

/// The calibrated camera and how well it explains the views.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Calibration {
    /// The camera file's contents.
    pub intrinsics: CameraIntrinsics,
    /// One standard deviation of `[fx, fy, cx, cy, k1, k2, p1, p2, k3]` (px for the first
    /// four), from the fit's covariance; 0 for a coefficient held fixed.
    pub std_dev: [f64; 9],
    /// Mean distance between a detected corner and its reprojection, px.
    pub mean_error_px: f64,
    /// Root mean square of those distances, px (OpenCV's `calibrateCamera` returns this).
    pub rms_error_px: f64,
    /// The largest of those distances, px.
    pub max_error_px: f64,
    /// Every view given, in order.
    pub views: Vec<ViewReport>,
    /// Levenberg–Marquardt iterations of the final fit.
    pub iterations: u32,
}

/// Calibrates a camera from views of one AprilGrid board.
#[derive(Debug, Clone)]
pub struct CameraCalibrator {
    board: AprilGrid,
    config: CalibrationConfig,
}

/// The lens parameters in the order of [`Calibration::std_dev`].
type Lens = [f64; 9];

/// Where k3 is in [`Lens`].
const K3: usize = 8;

/// One usable view: each corner on the board (z = 0) and where it was detected.
struct ViewPoints {
    board: Vec<Point3<f64>>,
    image: Vec<Point2<f64>>,
}

impl CameraCalibrator {
    /// A calibrator for `board`; refuses a board or settings out of range.
    pub fn new(board: AprilGrid, config: CalibrationConfig) -> Result<Self, CalibrationError> {
        board.validate().map_err(CalibrationError::Board)?;
        config.validate()?;
        Ok(CameraCalibrator { board, config })
    }

    /// The board it calibrates with.
    pub fn board(&self) -> &AprilGrid {
        &self.board
    }

    /// Calibrates from each view's detections (images of `width` × `height` px): Zhang's
    /// closed form from the views' homographies, then Levenberg–Marquardt over the intrinsics,
    /// the distortion and every view's pose, minimising the reprojection error.
    pub fn calibrate(
        &self,
        width: u32,
        height: u32,
        views: &[Vec<TagDetection>],
    ) -> Result<Calibration, CalibrationError> {
        if width == 0 || height == 0 || width > MAX_SIDE_PX || height > MAX_SIDE_PX {
            return Err(CalibrationError::ImageSize { width, height });
        }
        let mut reports = Vec::with_capacity(views.len());
        let mut usable = Vec::new();
        for detections in views {
            let (points, tags) = self.correspondences(detections, width, height);
            let outcome = if tags < self.config.min_tags_per_view as usize {
                ViewOutcome::TooFewTags
            } else {
                match fit_homography(&points.board, &points.image) {
                    Some(h) => {
                        usable.push((reports.len(), points, h));
                        // Until the fit says how well it explains the view.
                        ViewOutcome::Degenerate
                    }
                    None => ViewOutcome::Degenerate,
                }
            };
            reports.push(ViewReport { tags, outcome });
        }
        let too_few = |usable: usize| CalibrationError::TooFewViews {
            usable,
            total: views.len(),
            required: self.config.min_views as usize,
            min_tags: self.config.min_tags_per_view as usize,
        };
        if usable.len() < self.config.min_views as usize {
            return Err(too_few(usable.len()));
        }

        let homographies: Vec<Matrix3<f64>> = usable.iter().map(|(_, _, h)| *h).collect();
        let [fx, fy, cx, cy] = closed_form_intrinsics(&homographies, width, height)?;
        let lens: Lens = [fx, fy, cx, cy, 0.0, 0.0, 0.0, 0.0, 0.0];

        // Each view's pose from its homography, refined with the lens held.
        let mut indices = Vec::new();
        let mut points = Vec::new();
        let mut poses = Vec::new();
        for (index, view, h) in usable {
            let pose = pose_from_homography(&h, &lens).and_then(|start| {
                let one = Bundle {
                    views: std::slice::from_ref(&view),
                    width,
                    height,
                    free: &[],
                };
                let model = Model {
                    lens,
                    poses: vec![start],
                };
                levenberg_marquardt(&one, model, self.config.max_iterations)
                    .and_then(|fit| fit.state.poses.first().copied())
            });
            match pose {
                Some(pose) => {
                    indices.push(index);
                    points.push(view);
                    poses.push(pose);
                }
                None => reports[index].outcome = ViewOutcome::Degenerate,
            }
        }
        if points.len() < self.config.min_views as usize {
            return Err(too_few(points.len()));
        }

        let free: &[usize] = if self.config.fix_k3 {
            &[0, 1, 2, 3, 4, 5, 6, 7]
        } else {
            &[0, 1, 2, 3, 4, 5, 6, 7, K3]
        };
        let bundle = Bundle {
            views: &points,
            width,
            height,
            free,
        };
        let fit = levenberg_marquardt(&bundle, Model { lens, poses }, self.config.max_iterations)
            .ok_or(CalibrationError::Degenerate(
            "the fit put the board behind the camera",
        ))?;
        let std_dev = self.std_dev(&bundle, &fit)?;
        let intrinsics = bundle.intrinsics(&fit.state.lens);
        if intrinsics.validate().is_err() {
            return Err(CalibrationError::Degenerate(
                "the fit left the image's bounds",
            ));
        }

        let mut all_errors = Vec::new();
        let mut offset = 0;
        for ((index, view), pose) in indices.iter().zip(&points).zip(&fit.state.poses) {
            let n = view.board.len();
            let errors: Vec<f64> = (offset..offset + n)
                .map(|k| Vector2::new(fit.residuals[2 * k], fit.residuals[2 * k + 1]).norm())
                .collect();
            offset += n;
            let rotation = pose.rotation.scaled_axis();
            reports[*index].outcome = ViewOutcome::Used {
                mean_error_px: mean(&errors),
                max_error_px: errors.iter().copied().fold(0.0, f64::max),
                rotation_rad: rotation.into(),
                translation_m: pose.translation.vector.into(),
            };
            all_errors.extend(errors);
        }
        let squares: Vec<f64> = all_errors.iter().map(|e| e * e).collect();
        Ok(Calibration {
            intrinsics,
            std_dev,
            mean_error_px: mean(&all_errors),
            rms_error_px: mean(&squares).sqrt(),
            max_error_px: all_errors.iter().copied().fold(0.0, f64::max),
            views: reports,
            iterations: fit.iterations,
        })
    }

    /// The view's corners on the board and in the image, and how many of the board's tags it
    /// shows clear of the image's edges. An ID seen twice is a misread: both are dropped.
    fn correspondences(
        &self,
        detections: &[TagDetection],
        width: u32,
        height: u32,
    ) -> (ViewPoints, usize) {
        let margin = self.config.edge_margin_px;
        let (right, bottom) = (f64::from(width) - margin, f64::from(height) - margin);
        let clear =
            |[u, v]: [f64; 2]| (margin..=right).contains(&u) && (margin..=bottom).contains(&v);
        let mut points = ViewPoints {
            board: Vec::new(),
            image: Vec::new(),
        };
        let mut tags = 0;
        for detection in detections {
            let repeated = detections
                .iter()
                .filter(|other| other.id == detection.id)
                .count()
                > 1;
            let Some(corners) = self.board.corners_m(detection.id) else {
                continue;
            };
            let corners_px = detection.corners_centred_px();
            if repeated || !corners_px.iter().all(|&c| clear(c)) {
                continue;
            }
            tags += 1;
            for (board, [u, v]) in corners.iter().zip(corners_px) {
                points.board.push(*board);
                points.image.push(Point2::new(u, v));
            }
        }
        (points, tags)
    }

    /// The standard deviations of the lens parameters: the residual variance times the
    /// diagonal of the inverse normal matrix.
    fn std_dev(
        &self,
        bundle: &Bundle,
        fit: &Minimum<Model, BundleNormal>,
    ) -> Result<Lens, CalibrationError> {
        let singular = CalibrationError::Degenerate("the fit's normal equations are singular");
        let unknowns = bundle.free.len() + 6 * fit.state.poses.len();
        let Some(dof) = fit.residuals.len().checked_sub(unknowns).filter(|&d| d > 0) else {
            return Err(singular);
        };
        let variance = fit.residuals.norm_squared() / dof as f64;
        let covariance = bundle.lens_covariance(&fit.normal).ok_or(singular)?;
        let mut std_dev = [0.0; 9];
        for (column, &parameter) in bundle.free.iter().enumerate() {
            std_dev[parameter] = (variance * covariance[(column, column)]).max(0.0).sqrt();
        }
        let [fx, fy] = [fit.state.lens[0], fit.state.lens[1]];
        let max = self.config.max_focal_std_fraction;
        let certain = std_dev[0] <= max * fx && std_dev[1] <= max * fy;
        if !certain {
            return Err(CalibrationError::Uncertain {
                fx_std_px: std_dev[0],
                fy_std_px: std_dev[1],
                max_percent: 100.0 * max,
            });
        }
        Ok(std_dev)
    }
}

fn mean(values: &[f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.iter().sum::<f64>() / values.len() as f64
}

#[cfg(test)]
mod tests {
    use super::fixtures::{board, pi_camera, pose};
    use super::*;
    use crate::perception::tags::LIBRARY_PIXEL_OFFSET;
    use crate::perception::tags::{TagDetector, TagDetectorConfig};
    use image::GrayImage;
    use nalgebra::Isometry3;
    use rand::rngs::StdRng;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    use rayon::prelude::*;
    use std::sync::OnceLock;

    /// What a real camera adds to the rendered view: a slight blur and sensor noise of 2 grey
    /// levels.
    fn photograph(camera: &CameraIntrinsics, pose: &Isometry3<f64>, seed: u64) -> GrayImage {
        let sharp = render_view(&board(), camera, pose, 3).expect("a valid camera");
        let mut image = image::imageops::blur(&sharp, 0.6);
        let mut rng = StdRng::seed_from_u64(seed);
        let noise = Normal::new(0.0, 2.0).expect("a valid deviation");
        for pixel in image.pixels_mut() {
            let v = f64::from(pixel[0]) + noise.sample(&mut rng);
            pixel[0] = v.round().clamp(0.0, 255.0) as u8;
        }
        image
    }

    /// Sixteen views at tilts of up to 40° and 0.45–0.7 m, half of them pushed into the
    /// image's corners so that the distortion is seen where it is largest.
    fn view_poses() -> Vec<Isometry3<f64>> {
        vec![
            pose([0.0, 0.0], 0.0, 0.6, [0.0, 0.0]),
            pose([35.0, 0.0], 5.0, 0.55, [0.0, 0.0]),
            pose([-35.0, 0.0], -5.0, 0.55, [0.0, 0.0]),
            pose([0.0, 35.0], 10.0, 0.55, [0.0, 0.0]),
            pose([0.0, -35.0], -10.0, 0.55, [0.0, 0.0]),
            pose([25.0, 25.0], 0.0, 0.5, [0.0, 0.0]),
            pose([-25.0, -25.0], 0.0, 0.5, [0.0, 0.0]),
            pose([40.0, 10.0], 30.0, 0.7, [0.0, 0.0]),
            pose([15.0, -20.0], 0.0, 0.45, [-0.2, -0.15]),
            pose([-15.0, -20.0], 5.0, 0.45, [-0.2, 0.15]),
            pose([15.0, 20.0], -5.0, 0.45, [0.2, -0.15]),
            pose([-15.0, 20.0], 0.0, 0.45, [0.2, 0.15]),
            pose([-20.0, 10.0], 10.0, 0.6, [-0.24, -0.18]),
            pose([20.0, 10.0], -10.0, 0.6, [-0.24, 0.18]),
            pose([-20.0, -10.0], 15.0, 0.6, [0.24, -0.18]),
            pose([20.0, -10.0], 0.0, 0.6, [0.24, 0.18]),
        ]
    }

    /// The detections in every view of [`view_poses`], rendered once for all tests.
    fn rendered_views() -> &'static [Vec<TagDetection>] {
        static VIEWS: OnceLock<Vec<Vec<TagDetection>>> = OnceLock::new();
        VIEWS.get_or_init(|| {
            let camera = pi_camera();
            let start = std::time::Instant::now();
            let views = view_poses()
                .par_iter()
                .enumerate()
                .map(|(k, pose)| {
                    let image = photograph(&camera, pose, k as u64);
                    let mut detector =
                        TagDetector::new(TagDetectorConfig::default()).expect("detector");
                    detector.detect(&image).expect("detect")
                })
                .collect();
            println!("views rendered and detected in {:?}", start.elapsed());
            views
        })
    }

    /// Detections made by projecting the board's corners exactly, plus Gaussian noise: for the
    /// cases that need no image.
    fn projected_view(pose: &Isometry3<f64>, noise_px: f64, rng: &mut StdRng) -> Vec<TagDetection> {
        let (board, camera) = (board(), pi_camera());
        let noise = Normal::new(0.0, noise_px).expect("a valid deviation");
        (board.first_id..board.first_id + board.tag_count())
            .map(|id| {
                let corners = board.corners_m(id).expect("on the board");
                // Where the library would report them: its pixel centres are at +0.5.
                let corners_px = corners.map(|c| {
                    let p = camera.project(&(pose * c)).expect("in front");
                    let shift = LIBRARY_PIXEL_OFFSET;
                    [
                        p.x + shift + noise.sample(rng),
                        p.y + shift + noise.sample(rng),
                    ]
                });
                TagDetection {
                    id,
                    hamming: 0,
                    decision_margin: 100.0,
                    center_px: corners_px[0],
                    corners_px,
                }
            })
            .collect()
    }

    fn calibrator(config: CalibrationConfig) -> CameraCalibrator {
        CameraCalibrator::new(board(), config).expect("valid settings")
    }

    #[test]
    fn rendered_views_calibrate_to_the_true_camera() {
        let views = rendered_views();
        let start = std::time::Instant::now();
        let calibration = calibrator(CalibrationConfig::default())
            .calibrate(640, 480, views)
            .expect("a calibration");
        let fitted = start.elapsed();
        let (truth, found) = (pi_camera(), calibration.intrinsics);
        println!(
            "calibrated in {fitted:?} ({} iterations)\n\
             fx {:+.3}% fy {:+.3}% cx {:+.3} px cy {:+.3} px, distortion {:?}\n\
             mean {:.3} px, rms {:.3} px, max {:.3} px, std {:?}",
            calibration.iterations,
            100.0 * (found.fx / truth.fx - 1.0),
            100.0 * (found.fy / truth.fy - 1.0),
            found.cx - truth.cx,
            found.cy - truth.cy,
            found.distortion,
            calibration.mean_error_px,
            calibration.rms_error_px,
            calibration.max_error_px,
            calibration.std_dev,
        );
        assert!((found.fx / truth.fx - 1.0).abs() < 0.005);
        assert!((found.fy / truth.fy - 1.0).abs() < 0.005);
        assert!((found.cx - truth.cx).abs() < 2.0 && (found.cy - truth.cy).abs() < 2.0);
        assert!(calibration.mean_error_px < 0.5);
        assert_eq!((found.width, found.height), (640, 480));
        assert_eq!(calibration.views.len(), view_poses().len());
        for view in &calibration.views {
            assert!(matches!(view.outcome, ViewOutcome::Used { .. }), "{view:?}");
        }
        // The fitted lens images every direction in the field of view where the true one does.
        let worst = largest_difference(&truth, &found);
        println!("largest difference over the image {worst:.3} px");
        assert!(worst < 0.5, "{worst} px");
    }

    /// The farthest a direction that `truth` images inside the image is imaged by `fitted`, px.
    fn largest_difference(truth: &CameraIntrinsics, fitted: &CameraIntrinsics) -> f64 {
        let mut worst: f64 = 0.0;
        for v in (0..=truth.height).step_by(10) {
            for u in (0..=truth.width).step_by(10) {
                let pixel = Point2::new(f64::from(u), f64::from(v));
                let ray = truth.ray(&pixel);
                let seen = fitted.project(&Point3::from(ray.into_inner()));
                worst = worst.max(seen.map_or(f64::INFINITY, |p| (p - pixel).norm()));
            }
        }
        worst
    }

    #[test]
    fn with_k3_fixed_the_rendered_views_calibrate_as_well() {
        let config = CalibrationConfig {
            fix_k3: true,
            ..CalibrationConfig::default()
        };
        let calibration = calibrator(config)
            .calibrate(640, 480, rendered_views())
            .expect("a calibration");
        let (truth, found) = (pi_camera(), calibration.intrinsics);
        let worst = largest_difference(&truth, &found);
        println!(
            "k3 fixed: fx {:+.3}% fy {:+.3}% cx {:+.3} px cy {:+.3} px, mean {:.3} px, field {worst:.3} px",
            100.0 * (found.fx / truth.fx - 1.0),
            100.0 * (found.fy / truth.fy - 1.0),
            found.cx - truth.cx,
            found.cy - truth.cy,
            calibration.mean_error_px,
        );
        assert_eq!(found.distortion.map(|d| d[4]), Some(0.0));
        assert_eq!(calibration.std_dev[K3], 0.0);
        assert!((found.fx / truth.fx - 1.0).abs() < 0.005);
        assert!((found.fy / truth.fy - 1.0).abs() < 0.005);
        assert!((found.cx - truth.cx).abs() < 2.0 && (found.cy - truth.cy).abs() < 2.0);
        assert!(calibration.mean_error_px < 0.5);
        // The worst is at the image's very corners, beyond the last board corner seen, where
        // a lens with one coefficient fewer extrapolates.
        assert!(worst < 0.6, "{worst} px");
    }

    #[test]
    fn views_all_facing_the_camera_are_refused_as_degenerate() {
        let mut rng = StdRng::seed_from_u64(3);
        let views: Vec<Vec<TagDetection>> = [
            pose([0.0, 0.0], 0.0, 0.5, [0.0, 0.0]),
            pose([0.0, 0.0], 30.0, 0.6, [0.05, 0.0]),
            pose([0.0, 0.0], -20.0, 0.45, [0.0, -0.05]),
            pose([0.0, 0.0], 90.0, 0.7, [-0.03, 0.02]),
        ]
        .iter()
        .map(|p| projected_view(p, 0.1, &mut rng))
        .collect();
        let err = calibrator(CalibrationConfig::default())
            .calibrate(640, 480, &views)
            .expect_err("no tilt");
        assert!(
            matches!(
                err,
                CalibrationError::Degenerate(_) | CalibrationError::Uncertain { .. }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("tilt"), "{err}");
    }

    #[test]
    fn views_tilted_a_little_give_an_uncertain_focal_length() {
        let mut rng = StdRng::seed_from_u64(4);
        let views: Vec<Vec<TagDetection>> = [
            pose([3.0, 0.0], 0.0, 0.5, [0.0, 0.0]),
            pose([0.0, 3.0], 30.0, 0.6, [0.05, 0.0]),
            pose([-3.0, -3.0], -20.0, 0.45, [0.0, -0.05]),
        ]
        .iter()
        .map(|p| projected_view(p, 0.3, &mut rng))
        .collect();
        let err = calibrator(CalibrationConfig::default())
            .calibrate(640, 480, &views)
            .expect_err("too little tilt");
        let CalibrationError::Uncertain { fx_std_px, .. } = err else {
            panic!("{err}");
        };
        assert!(fx_std_px > 0.005 * 612.0, "{err}");
        assert!(err.to_string().contains("tilt the board more"), "{err}");
    }

    #[test]
    fn fewer_than_three_views_are_refused() {
        let views = &rendered_views()[1..3];
        let err = calibrator(CalibrationConfig::default())
            .calibrate(640, 480, views)
            .expect_err("two views");
        assert_eq!(
            err,
            CalibrationError::TooFewViews {
                usable: 2,
                total: 2,
                required: 3,
                min_tags: 4
            }
        );
        assert!(
            err.to_string().starts_with("2 of 2 views are usable"),
            "{err}"
        );
    }

    #[test]
    fn views_without_tags_are_refused_and_reported() {
        let calibrator = calibrator(CalibrationConfig::default());
        let none: Vec<Vec<TagDetection>> = vec![Vec::new(); 5];
        assert!(matches!(
            calibrator.calibrate(640, 480, &none),
            Err(CalibrationError::TooFewViews {
                usable: 0,
                total: 5,
                ..
            })
        ));
        assert!(matches!(
            calibrator.calibrate(640, 480, &[]),
            Err(CalibrationError::TooFewViews {
                usable: 0,
                total: 0,
                ..
            })
        ));
        // A view with three tags is left out; the others still calibrate.
        let mut views = rendered_views().to_vec();
        views[2].truncate(3);
        views.push(Vec::new());
        let calibration = calibrator
            .calibrate(640, 480, &views)
            .expect("enough views");
        assert_eq!(calibration.views[2].tags, 3);
        assert_eq!(calibration.views[2].outcome, ViewOutcome::TooFewTags);
        assert_eq!(
            calibration.views.last().map(|v| &v.outcome),
            Some(&ViewOutcome::TooFewTags)
        );
        assert!(matches!(
            calibration.views[1].outcome,
            ViewOutcome::Used { .. }
        ));
    }

    #[test]
    fn detections_of_nonsense_are_left_out_without_panic() {
        let mut views = rendered_views()[..4].to_vec();
        let nonsense = TagDetection {
            id: 5,
            hamming: 0,
            decision_margin: 1.0,
            center_px: [f64::NAN, 0.0],
            corners_px: [
                [f64::NAN, 1.0],
                [f64::INFINITY, 2.0],
                [0.0, 0.0],
                [1e300, -1e300],
            ],
        };
        // Off the board, not finite, a repeated ID: none of them counts.
        views[0].push(TagDetection {
            id: 500,
            ..nonsense.clone()
        });
        views[1].push(nonsense.clone());
        let repeated = views[2][0].clone();
        views[2].push(repeated);
        let calibration = calibrator(CalibrationConfig::default())
            .calibrate(640, 480, &views)
            .expect("a calibration");
        let tags: Vec<usize> = calibration.views.iter().map(|v| v.tags).collect();
        let found: Vec<usize> = rendered_views()[..4].iter().map(Vec::len).collect();
        assert_eq!(tags, [found[0], found[1] - 1, found[2] - 1, found[3]]);
        // Every corner in one place fits nothing.
        let collapsed: Vec<Vec<TagDetection>> = (0..4)
            .map(|_| {
                (0..6)
                    .map(|id| TagDetection {
                        id,
                        corners_px: [[3.0, 3.0]; 4],
                        ..nonsense.clone()
                    })
                    .collect()
            })
            .collect();
        assert!(matches!(
            calibrator(CalibrationConfig::default()).calibrate(640, 480, &collapsed),
            Err(CalibrationError::TooFewViews { usable: 0, .. })
        ));
    }

    #[test]
    fn settings_and_sizes_out_of_range_are_refused() {
        let config = CalibrationConfig {
            min_views: 2,
            ..CalibrationConfig::default()
        };
        assert!(matches!(
            CameraCalibrator::new(board(), config),
            Err(CalibrationError::Config(_))
        ));
        let bad_board = AprilGrid { cols: 0, ..board() };
        assert!(matches!(
            CameraCalibrator::new(bad_board, CalibrationConfig::default()),
            Err(CalibrationError::Board(_))
        ));
        assert!(matches!(
            calibrator(CalibrationConfig::default()).calibrate(0, 480, rendered_views()),
            Err(CalibrationError::ImageSize { .. })
        ));
        let camera = CameraIntrinsics {
            width: 100_000,
            ..pi_camera()
        };
        assert!(render_view(&board(), &camera, &Isometry3::identity(), 2).is_err());
        assert!(render_view(&board(), &pi_camera(), &Isometry3::identity(), 0).is_err());
    }
}
