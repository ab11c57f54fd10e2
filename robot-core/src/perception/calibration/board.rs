//! The AprilGrid board: where each tag's corners are on it, its `aprilgrid:…` text, the sheet
//! to print and what a camera sees of it.

use image::GrayImage;
use nalgebra::{Isometry3, Point2, Point3, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;
use thiserror::Error;

use crate::camera::{CameraIntrinsics, MAX_SIDE_PX};
use crate::perception::tag36h11;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::calibration::fixtures::board;
    use crate::perception::tags::{TagDetector, TagDetectorConfig};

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
}
