//! Camera calibration from an AprilTag grid board, as Zhang (2000) and OpenCV's
//! `calibrateCamera` do it with a checkerboard: the tag detector gives each tag's corners and
//! ID, so every corner's place on the board is known without a corner finder.
//!
//! Pixel coordinates are OpenCV's and [`CameraIntrinsics`]': a pixel's centre at whole
//! numbers (the detector's corners are moved there, see
//! [`TagDetection::corners_centred_px`]), so a camera file from here and one from OpenCV's
//! `calibrateCamera` mean the same.

use image::GrayImage;
use nalgebra::{
    DMatrix, DVector, Dyn, Isometry3, Matrix2, Matrix2x3, Matrix3, Matrix6, OMatrix, Point2,
    Point3, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion, Vector2, Vector3, Vector6,
    U6,
};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;
use thiserror::Error;

use super::tag36h11;
use super::tags::TagDetection;
use crate::camera::{CameraIntrinsics, MAX_SIDE_PX};
use mbot_firmware::bounds::{check, OutOfRange};

/// A Kalibr-style AprilGrid: tag36h11 tags in `cols` × `rows`, IDs row-major from `first_id`
/// at the top-left as printed (Kalibr starts at the bottom-left and gives the gap as a share of
/// the tag, not in metres).
///
/// The board frame has its origin at the top-left corner (as printed) of the first tag's black
/// square, x to the right, y down the rows and z into the board, so a camera facing the board
/// upright sees it with the identity rotation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AprilGrid {
    /// Tags across.
    pub cols: u32,
    /// Tags down.
    pub rows: u32,
    /// The black square's edge (the tag size of a pose estimate), m.
    pub tag_size_m: f64,
    /// The white gap between neighbouring black squares, and the margin around them, m.
    pub spacing_m: f64,
    /// The top-left tag's ID.
    pub first_id: u32,
}

/// Why a board was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum BoardError {
    /// The `aprilgrid:…` text does not parse.
    #[error("board {spec:?}: {reason}; expected aprilgrid:COLSxROWS:TAG_M:SPACING_M[:FIRST_ID]")]
    Syntax {
        /// The text given.
        spec: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// A dimension is outside its range, or the IDs run past the family's.
    #[error("board: {0}")]
    Range(#[from] OutOfRange),
    /// The printed board would be empty or larger than an image may be.
    #[error("board image would be {width} × {height} px; sides must be 1…{MAX_SIDE_PX}")]
    ImageSize {
        /// Width, px.
        width: u64,
        /// Height, px.
        height: u64,
    },
}

impl AprilGrid {
    /// 1…100 tags each way, tags of 1 mm…10 m with gaps of one cell (the white border a tag
    /// needs) to ten tags, and every ID in tag36h11.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("cols", f64::from(self.cols), 1.0, 100.0)?;
        check("rows", f64::from(self.rows), 1.0, 100.0)?;
        check("tag_size_m", self.tag_size_m, 0.001, 10.0)?;
        let cell = self.tag_size_m / tag36h11::BORDER_CELLS as f64;
        check("spacing_m", self.spacing_m, cell, 10.0 * self.tag_size_m)?;
        let last_first = f64::from(tag36h11::CODE_COUNT) - f64::from(self.cols * self.rows);
        check("first_id", f64::from(self.first_id), 0.0, last_first)
    }

    /// How many tags the board has.
    pub fn tag_count(&self) -> u32 {
        self.cols * self.rows
    }

    /// From one tag's black square to the next, m.
    fn pitch_m(&self) -> f64 {
        self.tag_size_m + self.spacing_m
    }

    /// The corners of tag `id`'s black square on the board (z = 0), in the detector's order
    /// (counter-clockwise as printed from the bottom-left: bottom-left, bottom-right, top-right,
    /// top-left); `None` if the board has no such tag.
    pub fn corners_m(&self, id: u32) -> Option<[Point3<f64>; 4]> {
        let index = id.checked_sub(self.first_id)?;
        if index >= self.tag_count() {
            return None;
        }
        let x = f64::from(index % self.cols) * self.pitch_m();
        let y = f64::from(index / self.cols) * self.pitch_m();
        let s = self.tag_size_m;
        Some([
            Point3::new(x, y + s, 0.0),
            Point3::new(x + s, y + s, 0.0),
            Point3::new(x + s, y, 0.0),
            Point3::new(x, y, 0.0),
        ])
    }

    /// The printed sheet's extent on the board, `(min, max)` corners, m: the tags with a margin
    /// of one gap around them.
    pub fn extent_m(&self) -> (Point2<f64>, Point2<f64>) {
        let margin = self.spacing_m;
        (
            Point2::new(-margin, -margin),
            Point2::new(
                f64::from(self.cols) * self.pitch_m(),
                f64::from(self.rows) * self.pitch_m(),
            ),
        )
    }
}

impl FromStr for AprilGrid {
    type Err = BoardError;

    /// `aprilgrid:COLSxROWS:TAG_M:SPACING_M[:FIRST_ID]`, e.g. `aprilgrid:6x6:0.04:0.012`.
    fn from_str(spec: &str) -> Result<Self, BoardError> {
        let fail = |reason| BoardError::Syntax {
            spec: spec.to_string(),
            reason,
        };
        let mut fields = spec.split(':');
        if fields.next() != Some("aprilgrid") {
            return Err(fail("not an aprilgrid"));
        }
        let grid = fields.next().ok_or_else(|| fail("no COLSxROWS"))?;
        let (cols, rows) = grid.split_once('x').ok_or_else(|| fail("no COLSxROWS"))?;
        let cols = cols.parse().map_err(|_| fail("COLS is not a count"))?;
        let rows = rows.parse().map_err(|_| fail("ROWS is not a count"))?;
        let number = |field: Option<&str>, reason| {
            field
                .and_then(|f| f.parse::<f64>().ok())
                .ok_or_else(|| fail(reason))
        };
        let tag_size_m = number(fields.next(), "TAG_M is not a number")?;
        let spacing_m = number(fields.next(), "SPACING_M is not a number")?;
        let first_id = match fields.next() {
            Some(id) => id.parse().map_err(|_| fail("FIRST_ID is not an ID"))?,
            None => 0,
        };
        if fields.next().is_some() {
            return Err(fail("too many fields"));
        }
        let board = AprilGrid {
            cols,
            rows,
            tag_size_m,
            spacing_m,
            first_id,
        };
        board.validate()?;
        Ok(board)
    }
}

impl fmt::Display for AprilGrid {
    /// The `aprilgrid:…` text that parses back to this board.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "aprilgrid:{}x{}:{}:{}:{}",
            self.cols, self.rows, self.tag_size_m, self.spacing_m, self.first_id
        )
    }
}

/// The board as printed: its tags' cells, looked up once.
struct Sheet {
    board: AprilGrid,
    tags: Vec<[[bool; tag36h11::TOTAL_CELLS]; tag36h11::TOTAL_CELLS]>,
}

impl Sheet {
    fn new(board: &AprilGrid) -> Self {
        let ids = board.first_id..board.first_id + board.tag_count();
        Sheet {
            board: *board,
            tags: ids.filter_map(tag36h11::cells).collect(),
        }
    }

    /// Whether the sheet is white at `(x, y)` on the board; `None` off the sheet.
    fn is_white(&self, x: f64, y: f64) -> Option<bool> {
        let board = &self.board;
        let (min, max) = board.extent_m();
        if !(min.x..max.x).contains(&x) || !(min.y..max.y).contains(&y) {
            return None;
        }
        let pitch = board.pitch_m();
        let (col, row) = ((x / pitch).floor(), (y / pitch).floor());
        let (u, v) = (x - col * pitch, y - row * pitch);
        if col < 0.0 || row < 0.0 || u >= board.tag_size_m || v >= board.tag_size_m {
            return Some(true);
        }
        let index = row as usize * board.cols as usize + col as usize;
        let Some(cells) = self.tags.get(index) else {
            return Some(true);
        };
        let cell = board.tag_size_m / tag36h11::BORDER_CELLS as f64;
        let last = tag36h11::BORDER_CELLS - 1;
        let (i, j) = (
            ((u / cell) as usize).min(last),
            ((v / cell) as usize).min(last),
        );
        // `cells` has the white border around the black one.
        Some(cells[j + 1][i + 1])
    }
}

/// Grey levels of the printed board and of what is around it in a rendered view.
const WHITE: f64 = 235.0;
const BLACK: f64 = 25.0;
const BACKGROUND: f64 = 110.0;

/// The board to print, `px_per_m` pixels a metre (11 811 is 300 dpi): black tags on white with
/// the margin of [`AprilGrid::extent_m`]. Cells are sharpest when a cell is a whole number of
/// pixels.
pub fn board_image(board: &AprilGrid, px_per_m: f64) -> Result<GrayImage, BoardError> {
    board.validate()?;
    let (min, max) = board.extent_m();
    let side = |length_m: f64| (length_m * px_per_m).round();
    let (width, height) = (side(max.x - min.x), side(max.y - min.y));
    let max_side = f64::from(MAX_SIDE_PX);
    if !(1.0..=max_side).contains(&width) || !(1.0..=max_side).contains(&height) {
        let clamp = |v: f64| {
            if v.is_finite() {
                v.max(0.0) as u64
            } else {
                u64::MAX
            }
        };
        return Err(BoardError::ImageSize {
            width: clamp(width),
            height: clamp(height),
        });
    }
    let sheet = Sheet::new(board);
    Ok(GrayImage::from_fn(width as u32, height as u32, |i, j| {
        let x = min.x + (f64::from(i) + 0.5) / px_per_m;
        let y = min.y + (f64::from(j) + 0.5) / px_per_m;
        let white = sheet.is_white(x, y).unwrap_or(true);
        image::Luma([if white { WHITE } else { BLACK } as u8])
    }))
}

/// What `camera` sees of `board` when the board's frame is `board_to_camera` from the camera:
/// each pixel ray-cast through the lens model, `supersampling`² rays a pixel averaged (1…8),
/// for edges as a sensor blurs them; the sheet on a grey background. Synthetic views with
/// known intrinsics and poses are how calibration is tested end to end.
pub fn render_view(
    board: &AprilGrid,
    camera: &CameraIntrinsics,
    board_to_camera: &Isometry3<f64>,
    supersampling: u32,
) -> Result<GrayImage, OutOfRange> {
    board.validate()?;
    camera.validate()?;
    check("supersampling", f64::from(supersampling), 1.0, 8.0)?;
    let (width, height) = (camera.width as usize, camera.height as usize);
    // The lens is undone exactly at each pixel's corners (half a pixel from its centre) and
    // bilinearly between them: over a pixel the undistortion is flat to 1e-4 px, and 20
    // iterations a ray would dominate.
    let normalised: Vec<Vector2<f64>> = (0..=height)
        .flat_map(|j| {
            (0..=width).map(move |i| {
                let ray = camera.ray(&Point2::new(i as f64 - 0.5, j as f64 - 0.5));
                Vector2::new(ray.x / ray.z, ray.y / ray.z)
            })
        })
        .collect();
    let corner = |i: usize, j: usize| normalised[j * (width + 1) + i];
    let camera_to_board = board_to_camera.inverse();
    let eye = camera_to_board * Point3::origin();
    let sheet = Sheet::new(board);
    let shade = |p: Vector2<f64>| -> f64 {
        let direction = camera_to_board * Vector3::new(p.x, p.y, 1.0);
        let along = -eye.z / direction.z;
        if !along.is_finite() || along <= 0.0 {
            return BACKGROUND;
        }
        let hit = eye + direction * along;
        match sheet.is_white(hit.x, hit.y) {
            Some(true) => WHITE,
            Some(false) => BLACK,
            None => BACKGROUND,
        }
    };
    let n = supersampling;
    let step = 1.0 / f64::from(n);
    Ok(GrayImage::from_fn(camera.width, camera.height, |i, j| {
        let (i, j) = (i as usize, j as usize);
        let (top_left, top_right) = (corner(i, j), corner(i + 1, j));
        let (bottom_left, bottom_right) = (corner(i, j + 1), corner(i + 1, j + 1));
        let mut sum = 0.0;
        for a in 0..n {
            let s = (f64::from(a) + 0.5) * step;
            let (top, bottom) = (
                top_left.lerp(&top_right, s),
                bottom_left.lerp(&bottom_right, s),
            );
            for b in 0..n {
                let t = (f64::from(b) + 0.5) * step;
                sum += shade(top.lerp(&bottom, t));
            }
        }
        image::Luma([(sum / f64::from(n * n)).round() as u8])
    }))
}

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

/// A similarity taking `points` to their centroid at the origin and mean distance √2, as
/// Hartley's normalised DLT needs; `None` if they all coincide.
fn normalising_transform(
    points: impl Iterator<Item = Point2<f64>> + Clone,
) -> Option<Matrix3<f64>> {
    let n = points.clone().count() as f64;
    let centroid = points.clone().fold(Vector2::zeros(), |s, p| s + p.coords) / n;
    let spread = points.map(|p| (p.coords - centroid).norm()).sum::<f64>() / n;
    if !spread.is_finite() || spread <= 0.0 {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / spread;
    Some(Matrix3::new(
        s,
        0.0,
        -s * centroid.x,
        0.0,
        s,
        -s * centroid.y,
        0.0,
        0.0,
        1.0,
    ))
}

/// Applies a plane homography to a point.
fn transfer(h: &Matrix3<f64>, p: &Point2<f64>) -> Option<Point2<f64>> {
    let q = h * Vector3::new(p.x, p.y, 1.0);
    let z = q.z;
    (z.abs() > 1e-12).then(|| Point2::new(q.x / z, q.y / z))
}

/// A view whose DLT solution is not this much better than the next is not a plane seen
/// face-on enough: its points are (nearly) in a line.
const MIN_NULL_SPACE_GAP: f64 = 1e-6;

/// The homography taking the board's plane (x, y) to the image: Hartley's normalised DLT,
/// then refined by minimising the transfer error as Zhang does. `None` if the points do not
/// fix one.
fn fit_homography(board: &[Point3<f64>], image: &[Point2<f64>]) -> Option<Matrix3<f64>> {
    if board.len() < 4 || board.len() != image.len() {
        return None;
    }
    let from_board = normalising_transform(board.iter().map(|p| Point2::new(p.x, p.y)))?;
    let from_image = normalising_transform(image.iter().copied())?;
    let to_image = from_image.try_inverse()?;
    let from = board
        .iter()
        .map(|p| transfer(&from_board, &Point2::new(p.x, p.y)))
        .collect::<Option<Vec<_>>>()?;
    let to = image
        .iter()
        .map(|p| transfer(&from_image, p))
        .collect::<Option<Vec<_>>>()?;
    // Two rows a point; at least nine, so that the SVD has the null vector.
    let rows = (2 * from.len()).max(9);
    let mut a = DMatrix::zeros(rows, 9);
    for (k, (p, q)) in from.iter().zip(&to).enumerate() {
        let (x, y, u, v) = (p.x, p.y, q.x, q.y);
        let r = 2 * k;
        a.row_mut(r)
            .copy_from_slice(&[x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, -u]);
        a.row_mut(r + 1)
            .copy_from_slice(&[0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y, -v]);
    }
    let h = smallest_singular_vector(a, MIN_NULL_SPACE_GAP)?;
    let start = Matrix3::from_row_slice(h.as_slice());
    let problem = HomographyFit {
        from: &from,
        to: &to,
    };
    let refined = levenberg_marquardt(&problem, start, HOMOGRAPHY_ITERATIONS)?.state;
    let h = to_image * refined * from_board;
    h.iter().all(|v| v.is_finite()).then_some(h)
}

/// Iterations refining a homography: it starts close, a few suffice.
const HOMOGRAPHY_ITERATIONS: u32 = 20;

/// The unit vector `a` shrinks most, if only one does: the next smallest singular value must
/// be at least `gap` times the largest, else a whole plane of vectors fits about as well.
fn smallest_singular_vector(a: DMatrix<f64>, gap: f64) -> Option<DVector<f64>> {
    let svd = a.try_svd(false, true, f64::EPSILON, 10_000)?;
    let v_t = svd.v_t.as_ref()?;
    let values = &svd.singular_values;
    let n = values.len();
    let (largest, next) = (values[0], values[n.checked_sub(2)?]);
    (next > gap * largest).then(|| v_t.row(n - 1).transpose())
}

/// The minimisation of a homography's transfer error (in normalised coordinates).
struct HomographyFit<'a> {
    from: &'a [Point2<f64>],
    to: &'a [Point2<f64>],
}

impl LeastSquares for HomographyFit<'_> {
    type State = Matrix3<f64>;
    type Normal = DenseNormal;

    fn residuals(&self, h: &Matrix3<f64>) -> Option<DVector<f64>> {
        let mut r = DVector::zeros(2 * self.from.len());
        for (k, (p, q)) in self.from.iter().zip(self.to).enumerate() {
            let image = transfer(h, p)?;
            r[2 * k] = image.x - q.x;
            r[2 * k + 1] = image.y - q.y;
        }
        Some(r)
    }

    fn normal(&self, h: &Matrix3<f64>, residuals: &DVector<f64>) -> DenseNormal {
        let mut j = DMatrix::zeros(2 * self.from.len(), 9);
        for (k, p) in self.from.iter().enumerate() {
            let q = h * Vector3::new(p.x, p.y, 1.0);
            let (u, v) = (q.x / q.z, q.y / q.z);
            let point = [p.x / q.z, p.y / q.z, 1.0 / q.z];
            for (c, &d) in point.iter().enumerate() {
                j[(2 * k, c)] = d;
                j[(2 * k, 6 + c)] = -u * d;
                j[(2 * k + 1, 3 + c)] = d;
                j[(2 * k + 1, 6 + c)] = -v * d;
            }
        }
        DenseNormal {
            matrix: j.tr_mul(&j),
            gradient: j.tr_mul(residuals),
        }
    }

    fn solve(&self, normal: &DenseNormal, damping: f64) -> Option<DVector<f64>> {
        let mut damped = normal.matrix.clone();
        for i in 0..damped.nrows() {
            damped[(i, i)] += damping * normal.matrix[(i, i)].max(MIN_DIAGONAL);
        }
        Some(-damped.cholesky()?.solve(&normal.gradient))
    }

    fn step(&self, h: &Matrix3<f64>, delta: &DVector<f64>) -> Matrix3<f64> {
        let stepped = h + Matrix3::from_row_slice(delta.as_slice());
        // The scale is free; keeping it at 1 keeps the steps comparable.
        stepped / stepped.norm()
    }
}

/// Zhang's closed form with zero skew: each homography `[h1 h2 h3]` constrains
/// `B = K⁻ᵀ K⁻¹` by `h1ᵀ B h2 = 0` and `h1ᵀ B h1 = h2ᵀ B h2`; `b = (B11, B22, B13, B23, B33)`
/// is the null vector of the stacked constraints. `[fx, fy, cx, cy]`, px.
fn closed_form_intrinsics(
    homographies: &[Matrix3<f64>],
    width: u32,
    height: u32,
) -> Result<[f64; 4], CalibrationError> {
    // Pixels centred and scaled to about ±1, so that the constraints' terms are comparable.
    let (w, h) = (f64::from(width), f64::from(height));
    let s = 2.0 / (w + h);
    let to_unit = Matrix3::new(s, 0.0, -s * w / 2.0, 0.0, s, -s * h / 2.0, 0.0, 0.0, 1.0);
    let v = |h: &Matrix3<f64>, i: usize, j: usize| {
        let (a, b) = (h.column(i), h.column(j));
        [
            a[0] * b[0],
            a[1] * b[1],
            a[2] * b[0] + a[0] * b[2],
            a[2] * b[1] + a[1] * b[2],
            a[2] * b[2],
        ]
    };
    let mut constraints = DMatrix::zeros(2 * homographies.len(), 5);
    for (k, homography) in homographies.iter().enumerate() {
        let unit = to_unit * homography;
        let unit = unit / unit.norm();
        let (v11, v12, v22) = (v(&unit, 0, 0), v(&unit, 0, 1), v(&unit, 1, 1));
        constraints.row_mut(2 * k).copy_from_slice(&v12);
        for c in 0..5 {
            constraints[(2 * k + 1, c)] = v11[c] - v22[c];
        }
    }
    let b = smallest_singular_vector(constraints, MIN_CONSTRAINT_GAP).ok_or(
        CalibrationError::Degenerate("the board's orientations are too alike"),
    )?;
    let b = if b[0] < 0.0 { -b } else { b };
    let (b11, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4]);
    // B is positive definite up to its scale, `scale` > 0.
    let scale = b33 - b13 * b13 / b11 - b23 * b23 / b22;
    let definite = b11 > 0.0 && b22 > 0.0 && scale > 0.0;
    let (fx, fy) = ((scale / b11).sqrt() / s, (scale / b22).sqrt() / s);
    let (cx, cy) = (-b13 / b11 / s + w / 2.0, -b23 / b22 / s + h / 2.0);
    let inside = (0.0..=w).contains(&cx) && (0.0..=h).contains(&cy);
    if definite && inside && fx.is_finite() && fy.is_finite() {
        Ok([fx, fy, cx, cy])
    } else {
        Err(CalibrationError::Degenerate(
            "the homographies fit no pinhole camera",
        ))
    }
}

/// Zhang's constraints must single out one `b`: the next smallest singular value at least this
/// share of the largest. Views of the board all facing the camera the same way leave several.
const MIN_CONSTRAINT_GAP: f64 = 1e-3;

/// The board's pose from its homography `H ~ K [r1 r2 t]`, the rotation made orthonormal;
/// `None` if `K` does not explain it.
fn pose_from_homography(h: &Matrix3<f64>, lens: &Lens) -> Option<Isometry3<f64>> {
    let k = Matrix3::new(lens[0], 0.0, lens[2], 0.0, lens[1], lens[3], 0.0, 0.0, 1.0);
    let m = k.try_inverse()? * h;
    let norm = m.column(0).norm();
    if norm.is_nan() || norm <= 0.0 {
        return None;
    }
    // The board is in front of the camera: t has positive depth.
    let scale = if m[(2, 2)] < 0.0 { -1.0 } else { 1.0 } / norm;
    let (r1, r2) = (m.column(0) * scale, m.column(1) * scale);
    let approximate = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
    let svd = approximate.try_svd(true, true, f64::EPSILON, 10_000)?;
    let (mut u, v_t) = (svd.u?, svd.v_t?);
    if (u * v_t).determinant() < 0.0 {
        u.column_mut(2).neg_mut();
    }
    let rotation = Rotation3::from_matrix_unchecked(u * v_t);
    let translation = m.column(2) * scale;
    Some(Isometry3::from_parts(
        Translation3::from(translation.into_owned()),
        UnitQuaternion::from_rotation_matrix(&rotation),
    ))
}

/// The lens and every view's pose: what the final fit adjusts.
#[derive(Debug, Clone)]
struct Model {
    lens: Lens,
    poses: Vec<Isometry3<f64>>,
}

/// Reprojection of every view's corners through the lens model, as [`CameraIntrinsics`]
/// projects them; the parameters adjusted are the lens's `free` ones and every pose (a
/// rotation increment on the left, then the translation).
struct Bundle<'a> {
    views: &'a [ViewPoints],
    width: u32,
    height: u32,
    free: &'a [usize],
}

impl Bundle<'_> {
    fn intrinsics(&self, lens: &Lens) -> CameraIntrinsics {
        let [fx, fy, cx, cy, k1, k2, p1, p2, k3] = *lens;
        CameraIntrinsics {
            width: self.width,
            height: self.height,
            fx,
            fy,
            cx,
            cy,
            distortion: Some([k1, k2, p1, p2, k3]),
        }
    }

    fn rows(&self) -> usize {
        2 * self.views.iter().map(|v| v.board.len()).sum::<usize>()
    }

    /// The normal equations with the poses eliminated (the Schur complement): each pose is
    /// coupled to the lens only, so its 6 × 6 block is inverted alone and the lens's system
    /// stays as small as the lens, however many views there are.
    fn reduce(&self, normal: &BundleNormal, damping: f64) -> Option<ReducedNormal> {
        let free = self.free;
        let damped = |i: usize, j: usize, value: f64| {
            if i == j {
                value + damping * value.max(MIN_DIAGONAL)
            } else {
                value
            }
        };
        let mut matrix = DMatrix::from_fn(free.len(), free.len(), |i, j| {
            damped(i, j, normal.lens[(free[i], free[j])])
        });
        let mut gradient = DVector::from_fn(free.len(), |i, _| normal.lens_gradient[free[i]]);
        let mut poses = Vec::with_capacity(normal.poses.len());
        for block in &normal.poses {
            let pose = Matrix6::from_fn(|i, j| damped(i, j, block.normal[(i, j)]));
            let inverse = pose.cholesky()?.inverse();
            let cross =
                OMatrix::<f64, U6, Dyn>::from_fn(free.len(), |i, j| block.cross[(free[j], i)]);
            let weighted = cross.tr_mul(&inverse);
            matrix -= &weighted * &cross;
            gradient -= &weighted * block.gradient;
            poses.push((inverse, cross));
        }
        Some(ReducedNormal {
            matrix,
            gradient,
            poses,
        })
    }

    /// The covariance of the free lens parameters, up to the residuals' variance: the inverse
    /// of the undamped reduced normal matrix.
    fn lens_covariance(&self, normal: &BundleNormal) -> Option<DMatrix<f64>> {
        Some(self.reduce(normal, 0.0)?.matrix.cholesky()?.inverse())
    }
}

/// A dense problem's normal equations: `JᵀJ` and `Jᵀr`.
struct DenseNormal {
    matrix: DMatrix<f64>,
    gradient: DVector<f64>,
}

/// The calibration's normal equations by blocks: the lens's (all nine parameters; the free
/// ones are picked when solving), and for each view its pose's and the pose–lens coupling.
struct BundleNormal {
    lens: SMatrix<f64, 9, 9>,
    lens_gradient: SVector<f64, 9>,
    poses: Vec<PoseBlock>,
}

/// One view's share of [`BundleNormal`].
struct PoseBlock {
    normal: Matrix6<f64>,
    gradient: Vector6<f64>,
    /// `J_lensᵀ J_pose`.
    cross: SMatrix<f64, 9, 6>,
}

/// [`BundleNormal`] with the poses eliminated: the free lens parameters' system, and per view
/// its damped pose block's inverse and its coupling to the free parameters (6 × free).
struct ReducedNormal {
    matrix: DMatrix<f64>,
    gradient: DVector<f64>,
    poses: Vec<(Matrix6<f64>, OMatrix<f64, U6, Dyn>)>,
}

/// Damping is proportional to the normal matrix's diagonal, at least this: a parameter
/// nothing depends on still gets a finite step.
const MIN_DIAGONAL: f64 = 1e-12;

impl LeastSquares for Bundle<'_> {
    type State = Model;
    type Normal = BundleNormal;

    fn residuals(&self, model: &Model) -> Option<DVector<f64>> {
        let camera = self.intrinsics(&model.lens);
        let mut r = DVector::zeros(self.rows());
        let mut k = 0;
        for (view, pose) in self.views.iter().zip(&model.poses) {
            for (board, image) in view.board.iter().zip(&view.image) {
                let pixel = camera.project(&(pose * board))?;
                r[k] = pixel.x - image.x;
                r[k + 1] = pixel.y - image.y;
                k += 2;
            }
        }
        r.iter().all(|v| v.is_finite()).then_some(r)
    }

    fn normal(&self, model: &Model, residuals: &DVector<f64>) -> BundleNormal {
        let mut normal = BundleNormal {
            lens: SMatrix::zeros(),
            lens_gradient: SVector::zeros(),
            poses: Vec::with_capacity(self.views.len()),
        };
        let mut k = 0;
        for (view, pose) in self.views.iter().zip(&model.poses) {
            let mut block = PoseBlock {
                normal: Matrix6::zeros(),
                gradient: Vector6::zeros(),
                cross: SMatrix::zeros(),
            };
            for board in &view.board {
                let (by_lens, by_pose) = projection_jacobian(&model.lens, pose, board);
                let r = Vector2::new(residuals[k], residuals[k + 1]);
                normal.lens += by_lens.tr_mul(&by_lens);
                normal.lens_gradient += by_lens.tr_mul(&r);
                block.normal += by_pose.tr_mul(&by_pose);
                block.gradient += by_pose.tr_mul(&r);
                block.cross += by_lens.tr_mul(&by_pose);
                k += 2;
            }
            normal.poses.push(block);
        }
        normal
    }

    fn solve(&self, normal: &BundleNormal, damping: f64) -> Option<DVector<f64>> {
        let reduced = self.reduce(normal, damping)?;
        let lens_step = -reduced.matrix.cholesky()?.solve(&reduced.gradient);
        let mut delta = DVector::zeros(self.free.len() + 6 * normal.poses.len());
        delta.rows_mut(0, self.free.len()).copy_from(&lens_step);
        for (v, (block, (inverse, cross))) in normal.poses.iter().zip(&reduced.poses).enumerate() {
            let pose_step = -inverse * (block.gradient + cross * &lens_step);
            delta
                .fixed_rows_mut::<6>(self.free.len() + 6 * v)
                .copy_from(&pose_step);
        }
        Some(delta)
    }

    fn step(&self, model: &Model, delta: &DVector<f64>) -> Model {
        let mut lens = model.lens;
        for (c, &parameter) in self.free.iter().enumerate() {
            lens[parameter] += delta[c];
        }
        let base = self.free.len();
        let poses = model
            .poses
            .iter()
            .enumerate()
            .map(|(v, pose)| {
                let d = delta.fixed_rows::<6>(base + 6 * v);
                let turn = UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2]));
                Isometry3::from_parts(
                    Translation3::from(pose.translation.vector + Vector3::new(d[3], d[4], d[5])),
                    turn * pose.rotation,
                )
            })
            .collect();
        Model { lens, poses }
    }
}

/// How the pixel of a board point moves with the lens parameters (`[fx, fy, cx, cy, k1, k2,
/// p1, p2, k3]`) and with the pose (a small rotation ω on the left, then the translation),
/// by the chain rule through [`CameraIntrinsics::distort`]'s plumb-bob formula.
fn projection_jacobian(
    lens: &Lens,
    pose: &Isometry3<f64>,
    board: &Point3<f64>,
) -> (SMatrix<f64, 2, 9>, SMatrix<f64, 2, 6>) {
    let [fx, fy, _, _, k1, k2, p1, p2, k3] = *lens;
    let turned = pose.rotation * board.coords;
    let p = turned + pose.translation.vector;
    let (x, y) = (p.x / p.z, p.y / p.z);
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    // d(radial)/d(r²).
    let slope = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3);
    let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
    let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
    let (r4, r6) = (r2 * r2, r2 * r2 * r2);
    let by_lens = SMatrix::<f64, 2, 9>::from_row_slice(&[
        xd,
        0.0,
        1.0,
        0.0,
        fx * x * r2,
        fx * x * r4,
        fx * 2.0 * x * y,
        fx * (r2 + 2.0 * x * x),
        fx * x * r6,
        0.0,
        yd,
        0.0,
        1.0,
        fy * y * r2,
        fy * y * r4,
        fy * (r2 + 2.0 * y * y),
        fy * 2.0 * x * y,
        fy * y * r6,
    ]);
    // The distorted point against the undistorted one.
    let distortion = Matrix2::new(
        radial + 2.0 * x * x * slope + 2.0 * p1 * y + 6.0 * p2 * x,
        2.0 * x * y * slope + 2.0 * p1 * x + 2.0 * p2 * y,
        2.0 * x * y * slope + 2.0 * p1 * x + 2.0 * p2 * y,
        radial + 2.0 * y * y * slope + 6.0 * p1 * y + 2.0 * p2 * x,
    );
    let perspective = Matrix2x3::new(1.0 / p.z, 0.0, -x / p.z, 0.0, 1.0 / p.z, -y / p.z);
    let by_point = Matrix2::new(fx, 0.0, 0.0, fy) * distortion * perspective;
    let mut by_pose = SMatrix::<f64, 2, 6>::zeros();
    // Turning by ω moves the point by ω × (R X) = −[R X]× ω.
    by_pose
        .fixed_view_mut::<2, 3>(0, 0)
        .copy_from(&(by_point * -turned.cross_matrix()));
    by_pose.fixed_view_mut::<2, 3>(0, 3).copy_from(&by_point);
    (by_lens, by_pose)
}

/// A nonlinear least-squares problem: residuals, the normal equations of their linearisation
/// (in whatever form solves fastest), and how a step changes the state (rotations do not add).
trait LeastSquares {
    type State: Clone;
    type Normal;
    /// The residuals; `None` where the state has none (a point behind the camera).
    fn residuals(&self, state: &Self::State) -> Option<DVector<f64>>;
    /// `JᵀJ` and `Jᵀr` at `state`, whose residuals are `residuals`.
    fn normal(&self, state: &Self::State, residuals: &DVector<f64>) -> Self::Normal;
    /// The step δ solving `(JᵀJ + λ diag(JᵀJ)) δ = −Jᵀr`; `None` if singular.
    fn solve(&self, normal: &Self::Normal, damping: f64) -> Option<DVector<f64>>;
    /// The state after a step.
    fn step(&self, state: &Self::State, delta: &DVector<f64>) -> Self::State;
}

/// Where Levenberg–Marquardt stopped, with the residuals and normal equations there.
struct Minimum<S, N> {
    state: S,
    residuals: DVector<f64>,
    normal: N,
    iterations: u32,
}

/// Converged when a step lowers the sum of squares by less than this share.
const CONVERGED: f64 = 1e-12;

/// Damping beyond this and still no step lowers the cost: a minimum.
const MAX_DAMPING: f64 = 1e10;

/// Levenberg–Marquardt with Marquardt's scaling (the damping proportional to the normal
/// matrix's diagonal, so that parameters of any unit are damped alike). `None` if the start
/// has no residuals.
fn levenberg_marquardt<P: LeastSquares>(
    problem: &P,
    start: P::State,
    max_iterations: u32,
) -> Option<Minimum<P::State, P::Normal>> {
    let mut state = start;
    let mut residuals = problem.residuals(&state)?;
    let mut normal = problem.normal(&state, &residuals);
    let mut cost = residuals.norm_squared();
    let mut damping = 1e-3;
    let mut iterations = 0;
    while iterations < max_iterations && cost > 0.0 {
        iterations += 1;
        let mut accepted = None;
        while accepted.is_none() && damping < MAX_DAMPING {
            let candidate = problem
                .solve(&normal, damping)
                .map(|delta| problem.step(&state, &delta));
            match candidate.and_then(|c| problem.residuals(&c).map(|r| (c, r))) {
                Some((c, r)) if r.norm_squared() < cost => accepted = Some((c, r)),
                _ => damping *= 10.0,
            }
        }
        let Some((next, next_residuals)) = accepted else {
            break;
        };
        let next_cost = next_residuals.norm_squared();
        let converged = cost - next_cost <= CONVERGED * cost;
        normal = problem.normal(&next, &next_residuals);
        state = next;
        residuals = next_residuals;
        cost = next_cost;
        damping = (damping / 10.0).max(1e-12);
        if converged {
            break;
        }
    }
    Some(Minimum {
        state,
        residuals,
        normal,
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::tags::LIBRARY_PIXEL_OFFSET;
    use crate::perception::tags::{TagDetector, TagDetectorConfig};
    use rand::rngs::StdRng;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    use rayon::prelude::*;
    use std::sync::OnceLock;

    fn board() -> AprilGrid {
        "aprilgrid:6x6:0.04:0.012".parse().expect("valid board")
    }

    /// A Pi camera module v1 at 640 × 480 with a typical calibration's distortion.
    fn pi_camera() -> CameraIntrinsics {
        CameraIntrinsics {
            width: 640,
            height: 480,
            fx: 612.0,
            fy: 609.5,
            cx: 322.4,
            cy: 237.1,
            distortion: Some([0.18, -0.4, 0.001, 0.0012, 0.0]),
        }
    }

    /// The board turned by `tilt_deg` about the camera's x and y axes and `roll_deg` about its
    /// axis, its centre `distance_m` ahead and `offset_m` off the axis.
    fn pose(
        tilt_deg: [f64; 2],
        roll_deg: f64,
        distance_m: f64,
        offset_m: [f64; 2],
    ) -> Isometry3<f64> {
        let (min, max) = board().extent_m();
        let centre = Vector3::new((min.x + max.x) / 2.0, (min.y + max.y) / 2.0, 0.0);
        let rotation = UnitQuaternion::from_euler_angles(
            tilt_deg[0].to_radians(),
            tilt_deg[1].to_radians(),
            roll_deg.to_radians(),
        );
        let at = Vector3::new(offset_m[0], offset_m[1], distance_m);
        Isometry3::from_parts(Translation3::from(at - rotation * centre), rotation)
    }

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
    fn the_detector_reports_corners_in_the_boards_order() {
        let board = AprilGrid {
            cols: 3,
            rows: 2,
            tag_size_m: 0.08,
            spacing_m: 0.02,
            first_id: 40,
        };
        let px_per_m = 1000.0;
        let image = board_image(&board, px_per_m).expect("printable");
        assert_eq!(image.dimensions(), (320, 220));
        let mut detector = TagDetector::new(TagDetectorConfig::default()).expect("detector");
        let found = detector.detect(&image).expect("detect");
        assert_eq!(found.len(), 6, "{found:?}");
        for detection in &found {
            let corners = board.corners_m(detection.id).expect("on the board");
            for (corner, [u, v]) in corners.iter().zip(detection.corners_px) {
                // The sheet's margin of one gap is 20 px.
                let (x, y) = ((corner.x + 0.02) * px_per_m, (corner.y + 0.02) * px_per_m);
                assert!((u - x).abs() < 0.3 && (v - y).abs() < 0.3, "{detection:?}");
            }
        }
    }

    #[test]
    fn the_boards_tags_are_row_major_from_the_first_id() {
        let board = board();
        let pitch = 0.052;
        let [_, _, _, top_left] = board.corners_m(7).expect("on the board");
        assert!((top_left - Point3::new(pitch, pitch, 0.0)).norm() < 1e-12);
        assert_eq!(board.corners_m(36), None);
        let later = AprilGrid {
            first_id: 100,
            ..board
        };
        assert_eq!(later.corners_m(99), None);
        assert_eq!(later.corners_m(100), board.corners_m(0));
    }

    #[test]
    fn board_specs_parse_and_print_back() {
        let board: AprilGrid = "aprilgrid:6x5:0.04:0.012:10".parse().expect("valid");
        assert_eq!((board.cols, board.rows, board.first_id), (6, 5, 10));
        assert_eq!(board.to_string().parse::<AprilGrid>(), Ok(board));
        assert_eq!(self::board().first_id, 0);
        for bad in [
            "checkerboard:6x6:0.04:0.012",
            "aprilgrid:6:0.04:0.012",
            "aprilgrid:6x6:0.04",
            "aprilgrid:6x6:big:0.012",
            "aprilgrid:6x6:0.04:0.012:1:2",
            "aprilgrid:-6x6:0.04:0.012",
        ] {
            let e = bad.parse::<AprilGrid>().expect_err(bad);
            assert!(matches!(e, BoardError::Syntax { .. }), "{bad}: {e}");
            assert!(e.to_string().contains("aprilgrid:COLSxROWS"), "{e}");
        }
        for out_of_range in [
            "aprilgrid:0x6:0.04:0.012",
            "aprilgrid:6x6:0.04:0.001",
            "aprilgrid:6x6:0.04:0.012:560",
            "aprilgrid:6x6:nan:0.012",
        ] {
            let e = out_of_range.parse::<AprilGrid>().expect_err(out_of_range);
            assert!(matches!(e, BoardError::Range(_)), "{out_of_range}: {e}");
        }
    }

    #[test]
    fn a_board_image_too_large_is_refused() {
        assert!(matches!(
            board_image(&board(), 1e6),
            Err(BoardError::ImageSize { .. })
        ));
        assert!(board_image(&board(), f64::NAN).is_err());
        assert!(board_image(&board(), -5.0).is_err());
    }

    #[test]
    fn the_projection_jacobian_matches_finite_differences() {
        let camera = pi_camera();
        let [k1, k2, p1, p2, _] = camera.distortion.expect("distorted");
        let lens: Lens = [
            camera.fx, camera.fy, camera.cx, camera.cy, k1, k2, p1, p2, 0.3,
        ];
        let views = [ViewPoints {
            board: vec![Point3::new(0.05, 0.27, 0.0)],
            image: vec![Point2::origin()],
        }];
        let all: Vec<usize> = (0..9).collect();
        let bundle = Bundle {
            views: &views,
            width: 640,
            height: 480,
            free: &all,
        };
        let model = Model {
            lens,
            poses: vec![pose([30.0, -20.0], 10.0, 0.5, [0.1, -0.05])],
        };
        let (by_lens, by_pose) =
            projection_jacobian(&model.lens, &model.poses[0], &views[0].board[0]);
        let column = |c: usize| {
            if c < 9 {
                by_lens.column(c).into_owned()
            } else {
                by_pose.column(c - 9).into_owned()
            }
        };
        for c in 0..15 {
            let h = 1e-7;
            let mut delta = DVector::zeros(15);
            delta[c] = h;
            let ahead = bundle
                .residuals(&bundle.step(&model, &delta))
                .expect("in front");
            delta[c] = -h;
            let behind = bundle
                .residuals(&bundle.step(&model, &delta))
                .expect("in front");
            let numeric = (ahead - behind) / (2.0 * h);
            let numeric = Vector2::new(numeric[0], numeric[1]);
            let analytic = column(c);
            assert!(
                (numeric - analytic).norm() < 1e-5 * (1.0 + numeric.norm()),
                "column {c}: {analytic} against {numeric}"
            );
        }
    }

    #[test]
    fn an_exact_homography_is_recovered() {
        let truth = Matrix3::new(500.0, 20.0, 300.0, -10.0, 480.0, 200.0, 0.1, 0.2, 1.0);
        let board: Vec<Point3<f64>> = (0..20)
            .map(|k| Point3::new(f64::from(k % 5) * 0.05, f64::from(k / 5) * 0.07, 0.0))
            .collect();
        let image: Vec<Point2<f64>> = board
            .iter()
            .map(|p| transfer(&truth, &Point2::new(p.x, p.y)).expect("finite"))
            .collect();
        let h = fit_homography(&board, &image).expect("a homography");
        let (a, b) = (h / h[(2, 2)], truth / truth[(2, 2)]);
        assert!((a - b).norm() < 1e-8 * b.norm(), "{a} against {b}");
        // Points in a line fix no homography.
        let line: Vec<Point3<f64>> = (0..8)
            .map(|k| Point3::new(f64::from(k), 0.0, 0.0))
            .collect();
        let seen: Vec<Point2<f64>> = (0..8).map(|k| Point2::new(f64::from(k), 1.0)).collect();
        assert_eq!(fit_homography(&line, &seen), None);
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
