//! The occupancy grid: i8 log-odds cells over a rectangle of the map frame.
//!
//! Cell values mean one thing, here: > 0 occupied, < 0 free, 0 unknown (the course's convention).
//! Cell (x, y) covers `[origin + x·res, origin + (x+1)·res) × [origin_y + y·res, …)`; row 0 is the
//! lowest y.

mod map_format;
mod png_format;

pub use map_format::{format_c_double, MapParseError, MapParseErrorKind};
pub use png_format::{PngError, PngReadError};

use crate::geometry::Point2;
use thiserror::Error;

/// The log-odds of a cell nothing is known about.
pub const LOG_ODDS_UNKNOWN: i8 = 0;
/// The most certain free value.
pub const LOG_ODDS_FREE_MIN: i8 = -127;
/// The most certain occupied value.
pub const LOG_ODDS_OCCUPIED_MAX: i8 = 127;

/// Whether a log-odds value counts as an obstacle.
pub const fn is_occupied(log_odds: i8) -> bool {
    log_odds > 0
}

/// Whether a log-odds value counts as known free space.
pub const fn is_free(log_odds: i8) -> bool {
    log_odds < 0
}

/// The largest grid accepted, in cells: 64 Mi cells (a 200 m square at 2.5 cm, 64 MB of
/// log-odds). It stops a bad header from allocating without bound; planning on a grid this
/// large needs about 33 bytes a cell.
pub const MAX_CELLS: usize = 1 << 26;

/// The most cells a side may have: 3.2 km at 5 cm. Map streams address cells with 16-bit
/// coordinates (docs/api.md), so a longer side could not be sent.
pub const MAX_SIDE_CELLS: usize = u16::MAX as usize;

/// The finest cell accepted, m: a centimetre lidar needs no finer, and finer cells make every
/// algorithm whose reach is set in metres (the likelihood field's kernel, the obstacle margin,
/// rays) cost the square of it.
pub const MIN_RESOLUTION_M: f64 = 0.005;
/// The coarsest cell accepted, m (Moving AI's grids are read at one cell a metre).
pub const MAX_RESOLUTION_M: f64 = 1.0;

/// The 8 neighbour offsets of a cell, the 4 straight ones first.
pub const NEIGHBOURS_8: [(i64, i64); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (-1, 1),
    (1, -1),
    (-1, -1),
];

/// Integer cell coordinates; may lie outside a grid (then lookups return `None`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Cell {
    /// Column, along +x.
    pub x: i64,
    /// Row, along +y.
    pub y: i64,
}

impl Cell {
    /// A cell from its column and row.
    pub const fn new(x: i64, y: i64) -> Self {
        Self { x, y }
    }
}

/// Why a grid could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GridError {
    /// Width or height is zero or longer than [`MAX_SIDE_CELLS`], or the grid is larger than
    /// [`MAX_CELLS`].
    #[error("grid size {width}×{height} is outside 1…{MAX_SIDE_CELLS} cells a side and {MAX_CELLS} cells in all")]
    BadSize {
        /// Columns asked for.
        width: u64,
        /// Rows asked for.
        height: u64,
    },
    /// The cell size is not within [`MIN_RESOLUTION_M`]…[`MAX_RESOLUTION_M`].
    #[error("resolution {0} m is outside {MIN_RESOLUTION_M}…{MAX_RESOLUTION_M} m per cell")]
    BadResolution(f64),
    /// The origin is not finite.
    #[error("origin ({0}, {1}) is not finite")]
    BadOrigin(f64, f64),
    /// The number of cells given does not match width × height.
    #[error("{found} cells given for a {width}×{height} grid")]
    CellCount {
        /// Columns.
        width: usize,
        /// Rows.
        height: usize,
        /// Cells given.
        found: usize,
    },
}

/// An occupancy grid of i8 log-odds.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGrid {
    width: usize,
    height: usize,
    resolution_m: f64,
    origin: Point2,
    cells: Vec<i8>,
}

impl OccupancyGrid {
    /// A grid of unknown cells.
    pub fn new(
        width: usize,
        height: usize,
        resolution_m: f64,
        origin: Point2,
    ) -> Result<Self, GridError> {
        Self::check_geometry(width as u64, height as u64, resolution_m, origin)?;
        Ok(Self {
            width,
            height,
            resolution_m,
            origin,
            cells: vec![LOG_ODDS_UNKNOWN; width * height],
        })
    }

    /// An unknown grid covering `points` with `margin_m` around them.
    pub fn around(
        points: impl IntoIterator<Item = Point2>,
        margin_m: f64,
        resolution_m: f64,
    ) -> Result<Self, GridError> {
        let (mut lo, mut hi) = (
            Point2::new(f64::MAX, f64::MAX),
            Point2::new(f64::MIN, f64::MIN),
        );
        for p in points {
            lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        if lo.x > hi.x {
            (lo, hi) = (Point2::default(), Point2::default());
        }
        let cells =
            |extent: f64| ((extent + 2.0 * margin_m) / resolution_m).ceil().max(1.0) as usize;
        Self::new(
            cells(hi.x - lo.x),
            cells(hi.y - lo.y),
            resolution_m,
            Point2::new(lo.x - margin_m, lo.y - margin_m),
        )
    }

    /// A grid from its cells, row-major with row 0 the lowest y.
    pub fn from_cells(
        width: usize,
        height: usize,
        resolution_m: f64,
        origin: Point2,
        cells: Vec<i8>,
    ) -> Result<Self, GridError> {
        Self::check_geometry(width as u64, height as u64, resolution_m, origin)?;
        if cells.len() != width * height {
            return Err(GridError::CellCount {
                width,
                height,
                found: cells.len(),
            });
        }
        Ok(Self {
            width,
            height,
            resolution_m,
            origin,
            cells,
        })
    }

    fn check_geometry(
        width: u64,
        height: u64,
        resolution_m: f64,
        origin: Point2,
    ) -> Result<(), GridError> {
        let cells = width.checked_mul(height);
        let side_ok = |n: u64| (1..=MAX_SIDE_CELLS as u64).contains(&n);
        if !side_ok(width) || !side_ok(height) || cells.is_none_or(|n| n > MAX_CELLS as u64) {
            return Err(GridError::BadSize { width, height });
        }
        if !(MIN_RESOLUTION_M..=MAX_RESOLUTION_M).contains(&resolution_m) {
            return Err(GridError::BadResolution(resolution_m));
        }
        if !origin.is_finite() {
            return Err(GridError::BadOrigin(origin.x, origin.y));
        }
        Ok(())
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Cell side, metres.
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }

    /// The map-frame position of the corner of cell (0, 0).
    pub fn origin(&self) -> Point2 {
        self.origin
    }

    /// All cells, row-major, row 0 the lowest y.
    pub fn cells(&self) -> &[i8] {
        &self.cells
    }

    /// All cells, mutable, in the order of [`Self::cells`].
    pub fn cells_mut(&mut self) -> &mut [i8] {
        &mut self.cells
    }

    /// The cell containing a map-frame point: floor((p − origin) / resolution). It may lie
    /// outside the grid.
    pub fn cell_of(&self, p: Point2) -> Cell {
        // Saturating casts keep ±∞ from wrapping around; NaN (which would cast to 0, a cell
        // inside the grid) goes to the far corner instead.
        let index = |v: f64| {
            if v.is_nan() {
                i64::MIN
            } else {
                v.floor() as i64
            }
        };
        Cell::new(
            index((p.x - self.origin.x) / self.resolution_m),
            index((p.y - self.origin.y) / self.resolution_m),
        )
    }

    /// The map-frame centre of a cell.
    pub fn cell_center(&self, cell: Cell) -> Point2 {
        Point2::new(
            self.origin.x + (cell.x as f64 + 0.5) * self.resolution_m,
            self.origin.y + (cell.y as f64 + 0.5) * self.resolution_m,
        )
    }

    /// Whether a cell lies inside the grid.
    pub fn contains(&self, cell: Cell) -> bool {
        (0..self.width as i64).contains(&cell.x) && (0..self.height as i64).contains(&cell.y)
    }

    /// The index of a cell in [`Self::cells`], or `None` outside the grid.
    pub fn index(&self, cell: Cell) -> Option<usize> {
        self.contains(cell)
            .then(|| cell.y as usize * self.width + cell.x as usize)
    }

    /// The cell at an index of [`Self::cells`].
    pub fn cell_at_index(&self, index: usize) -> Cell {
        Cell::new((index % self.width) as i64, (index / self.width) as i64)
    }

    /// The log-odds of a cell, or `None` outside the grid.
    pub fn get(&self, cell: Cell) -> Option<i8> {
        self.index(cell).map(|i| self.cells[i])
    }

    /// Sets a cell; returns false (and changes nothing) outside the grid.
    pub fn set(&mut self, cell: Cell, log_odds: i8) -> bool {
        match self.index(cell) {
            Some(i) => {
                self.cells[i] = log_odds;
                true
            }
            None => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> OccupancyGrid {
        OccupancyGrid::new(4, 3, 0.5, Point2::new(-1.0, -0.5)).expect("valid grid")
    }

    #[test]
    fn cell_of_floors_relative_to_origin() {
        let g = grid();
        assert_eq!(g.cell_of(Point2::new(-1.0, -0.5)), Cell::new(0, 0));
        assert_eq!(g.cell_of(Point2::new(-0.51, 0.49)), Cell::new(0, 1));
        assert_eq!(g.cell_of(Point2::new(-1.01, -0.5)), Cell::new(-1, 0));
        assert_eq!(g.cell_of(Point2::new(0.99, 0.99)), Cell::new(3, 2));
        assert_eq!(g.cell_of(Point2::new(1.0, 1.0)), Cell::new(4, 3));
    }

    #[test]
    fn cell_center_maps_back_to_its_cell() {
        let g = grid();
        for y in 0..3 {
            for x in 0..4 {
                let c = Cell::new(x, y);
                assert_eq!(g.cell_of(g.cell_center(c)), c);
            }
        }
    }

    #[test]
    fn lookups_outside_the_grid_return_none() {
        let mut g = grid();
        assert_eq!(g.get(Cell::new(4, 0)), None);
        assert_eq!(g.get(Cell::new(0, -1)), None);
        assert!(!g.set(Cell::new(-1, 2), 5));
        assert!(g.set(Cell::new(3, 2), 5));
        assert_eq!(g.get(Cell::new(3, 2)), Some(5));
        assert_eq!(g.index(Cell::new(3, 2)), Some(11));
        assert_eq!(g.cell_at_index(11), Cell::new(3, 2));
    }

    #[test]
    fn non_finite_points_map_outside_or_to_a_saturated_cell() {
        let g = grid();
        assert!(!g.contains(g.cell_of(Point2::new(f64::INFINITY, 0.0))));
        assert!(!g.contains(g.cell_of(Point2::new(f64::NEG_INFINITY, 0.0))));
        assert!(!g.contains(g.cell_of(Point2::new(f64::NAN, 0.0))));
        assert!(!g.contains(g.cell_of(Point2::new(0.0, f64::NAN))));
    }

    #[test]
    fn around_covers_the_points_with_the_margin() {
        let g = OccupancyGrid::around([Point2::new(1.0, -2.0), Point2::new(3.0, 0.5)], 1.0, 0.5)
            .expect("grid");
        assert_eq!(
            (g.width(), g.height(), g.origin()),
            (8, 9, Point2::new(0.0, -3.0))
        );
        assert!(g.contains(g.cell_of(Point2::new(3.9, 1.4))));
        assert_eq!(
            OccupancyGrid::around([], 1.0, 0.5).map(|g| g.width()),
            Ok(4)
        );
    }

    #[test]
    fn bad_geometry_is_rejected() {
        let o = Point2::default();
        assert!(matches!(
            OccupancyGrid::new(0, 3, 0.1, o),
            Err(GridError::BadSize { .. })
        ));
        assert!(matches!(
            OccupancyGrid::new(1 << 14, 1 << 13, 0.1, o),
            Err(GridError::BadSize { .. })
        ));
        assert!(matches!(
            OccupancyGrid::new(MAX_SIDE_CELLS + 1, 1, 0.1, o),
            Err(GridError::BadSize { .. })
        ));
        assert!(OccupancyGrid::new(MAX_SIDE_CELLS, 1, 0.1, o).is_ok());
        assert!(matches!(
            OccupancyGrid::new(3, 3, 0.0, o),
            Err(GridError::BadResolution(_))
        ));
        assert!(matches!(
            OccupancyGrid::new(3, 3, f64::NAN, o),
            Err(GridError::BadResolution(_))
        ));
        for too_fine_or_coarse in [1e-5, 0.0049, 1.01, f64::INFINITY] {
            assert!(matches!(
                OccupancyGrid::new(3, 3, too_fine_or_coarse, o),
                Err(GridError::BadResolution(_))
            ));
        }
        assert!(OccupancyGrid::new(3, 3, MIN_RESOLUTION_M, o).is_ok());
        assert!(OccupancyGrid::new(3, 3, MAX_RESOLUTION_M, o).is_ok());
        assert!(matches!(
            OccupancyGrid::new(3, 3, 0.1, Point2::new(f64::NAN, 0.0)),
            Err(GridError::BadOrigin(..))
        ));
        assert!(matches!(
            OccupancyGrid::from_cells(2, 2, 0.1, o, vec![0; 3]),
            Err(GridError::CellCount { .. })
        ));
    }
}
