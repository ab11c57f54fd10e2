//! Hand-made worlds and exact synthetic scans shared by the unit tests.

use crate::geometry::{Point2, Pose2};
use crate::grid::{is_occupied, Cell, OccupancyGrid};
use crate::scan::{Beam, LidarScan, StampedPose};

/// A free room of `width` × `height` cells at 5 cm with walls along its border, its corner at
/// `origin`.
pub(crate) fn walled_room(width: usize, height: usize, origin: Point2) -> OccupancyGrid {
    let mut g = OccupancyGrid::new(width, height, 0.05, origin).expect("valid room");
    g.cells_mut().fill(-50);
    let (w, h) = (width as i64, height as i64);
    for x in 0..w {
        g.set(Cell::new(x, 0), 100);
        g.set(Cell::new(x, h - 1), 100);
    }
    for y in 0..h {
        g.set(Cell::new(0, y), 100);
        g.set(Cell::new(w - 1, y), 100);
    }
    g
}

/// Marks the cells of `[x0, x1) × [y0, y1)` occupied.
pub(crate) fn fill_block(g: &mut OccupancyGrid, x0: i64, x1: i64, y0: i64, y1: i64) {
    for x in x0..x1 {
        for y in y0..y1 {
            g.set(Cell::new(x, y), 100);
        }
    }
}

/// A full turn of `beams` exact ranges from `pose`, by marching 5 mm steps to the first
/// occupied cell (or 8 m), every beam stamped `time_us`.
pub(crate) fn synthetic_scan(
    grid: &OccupancyGrid,
    pose: Pose2,
    beams: usize,
    time_us: i64,
) -> LidarScan {
    let beams = (0..beams)
        .map(|i| {
            let angle = i as f64 * std::f64::consts::TAU / beams as f64;
            let a = pose.theta + angle;
            let mut r = 0.0;
            while r < 8.0 {
                let p = Point2::new(pose.x + r * a.cos(), pose.y + r * a.sin());
                if grid.get(grid.cell_of(p)).is_none_or(is_occupied) {
                    break;
                }
                r += 0.005;
            }
            Beam {
                range_m: r as f32,
                angle_rad: angle as f32,
                time_us,
            }
        })
        .collect();
    LidarScan {
        time_us,
        beams,
        max_range_m: 10.0,
    }
}

/// A pose at `time_us` on the x axis, heading `theta`.
pub(crate) fn stamped(time_us: i64, x: f64, theta: f64) -> StampedPose {
    stamped_at(time_us, x, 0.0, theta)
}

/// A pose at `time_us`.
pub(crate) fn stamped_at(time_us: i64, x: f64, y: f64, theta: f64) -> StampedPose {
    StampedPose {
        time_us,
        pose: Pose2::new(x, y, theta),
    }
}
