//! The log-odds occupancy mapper: each beam lowers the cells it passes through and raises the
//! cell it ends in, with the robot pose interpolated per beam across the scan (a moving scan).

use super::rays::bresenham;
use crate::geometry::{Point2, Pose2};
use crate::grid::{OccupancyGrid, LOG_ODDS_FREE_MIN};
use crate::scan::{interpolate, LidarScan, StampedPose};
use serde::{Deserialize, Serialize};

/// Parameters of the mapper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapperConfig {
    /// Log-odds added to the cell a beam ends in.
    pub k_hit: i8,
    /// Log-odds removed from each cell a beam passes through.
    pub k_miss: i8,
    /// Beams longer than this are cut here: a no-return or max-range beam clears free space up
    /// to this distance and marks no hit. Metres.
    pub max_range_m: f32,
    /// Beams shorter than this are ignored (the robot's own body, invalid readings). Metres.
    pub min_range_m: f32,
    /// Clear free space along beams that saw nothing (range 0, beyond range, or non-finite).
    pub clear_no_return: bool,
}

impl Default for MapperConfig {
    fn default() -> Self {
        Self {
            k_hit: 3,
            k_miss: 1,
            max_range_m: 20.0,
            min_range_m: 0.05,
            clear_no_return: true,
        }
    }
}

/// Builds an occupancy grid from scans.
#[derive(Debug, Clone)]
pub struct Mapper {
    config: MapperConfig,
}

impl Mapper {
    /// A mapper with the given parameters.
    pub fn new(config: MapperConfig) -> Self {
        Self { config }
    }

    /// The parameters in use.
    pub fn config(&self) -> &MapperConfig {
        &self.config
    }

    /// Integrates one scan. `from` is the robot pose at the previous scan and `to` the pose at
    /// this one; each beam is cast from the pose interpolated to the beam's own time.
    pub fn update(
        &self,
        grid: &mut OccupancyGrid,
        scan: &LidarScan,
        from: &StampedPose,
        to: &StampedPose,
    ) {
        for beam in &scan.beams {
            let pose = interpolate(from, to, beam.time_us);
            let range = beam.range_m;
            let returned = scan.is_return(beam) && range <= self.config.max_range_m;
            if returned && range < self.config.min_range_m {
                continue;
            }
            if !returned && !self.config.clear_no_return {
                continue;
            }
            let length = if returned {
                range
            } else {
                self.config.max_range_m
            };
            self.cast(
                grid,
                pose,
                f64::from(beam.angle_rad),
                f64::from(length),
                returned,
            );
        }
    }

    /// Lowers the cells from the robot to the end of the ray; raises the end cell on a hit.
    /// The ray is first clipped to the grid, so its cost is bounded by the grid's size and a
    /// ray that leaves the grid marks no hit.
    fn cast(
        &self,
        grid: &mut OccupancyGrid,
        pose: Pose2,
        angle_rad: f64,
        length_m: f64,
        hit: bool,
    ) {
        let direction = pose.theta + angle_rad;
        let start = pose.position();
        let end = Point2::new(
            start.x + length_m * direction.cos(),
            start.y + length_m * direction.sin(),
        );
        let Some((start, end, end_inside)) = clip_to_grid(grid, start, end) else {
            return;
        };
        let (start_cell, end_cell) = (grid.cell_of(start), grid.cell_of(end));
        let (k_hit, k_miss) = (self.config.k_hit, self.config.k_miss);
        for cell in bresenham(start_cell, end_cell) {
            if cell == end_cell {
                break;
            }
            if let Some(i) = grid.index(cell) {
                let v = &mut grid.cells_mut()[i];
                *v = v.saturating_sub(k_miss).max(LOG_ODDS_FREE_MIN);
            }
        }
        if let Some(i) = grid.index(end_cell) {
            let v = &mut grid.cells_mut()[i];
            *v = if hit && end_inside {
                v.saturating_add(k_hit)
            } else {
                v.saturating_sub(k_miss).max(LOG_ODDS_FREE_MIN)
            };
        }
    }
}

/// Clips the segment to the grid's rectangle (Liang–Barsky), a hair inside its far edges so
/// both ends fall in cells of the grid. `None` when nothing of it is inside (or it is not
/// finite); else the clipped ends and whether the end was inside to begin with.
fn clip_to_grid(grid: &OccupancyGrid, a: Point2, b: Point2) -> Option<(Point2, Point2, bool)> {
    if !a.is_finite() || !b.is_finite() {
        return None;
    }
    let inset = grid.resolution_m() * 1e-6;
    let (lo_x, lo_y) = (grid.origin().x, grid.origin().y);
    let hi_x = lo_x + grid.width() as f64 * grid.resolution_m() - inset;
    let hi_y = lo_y + grid.height() as f64 * grid.resolution_m() - inset;
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.x - lo_x),
        (dx, hi_x - a.x),
        (-dy, a.y - lo_y),
        (dy, hi_y - a.y),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    let at = |t: f64| Point2::new(a.x + t * dx, a.y + t * dy);
    Some((at(t0), at(t1), t1 >= 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Cell;
    use crate::scan::Beam;

    fn grid() -> OccupancyGrid {
        OccupancyGrid::new(100, 100, 0.1, Point2::new(-5.0, -5.0)).expect("grid")
    }

    fn still(pose: Pose2) -> (StampedPose, StampedPose) {
        (
            StampedPose { time_us: 0, pose },
            StampedPose {
                time_us: 1000,
                pose,
            },
        )
    }

    fn scan(beams: &[(f32, f32)]) -> LidarScan {
        LidarScan {
            time_us: 1000,
            beams: beams
                .iter()
                .enumerate()
                .map(|(i, &(range_m, angle_rad))| Beam {
                    range_m,
                    angle_rad,
                    time_us: i as i64 * 1000 / beams.len().max(1) as i64,
                })
                .collect(),
            max_range_m: 8.0,
        }
    }

    #[test]
    fn a_beam_frees_its_path_and_marks_its_end() {
        let mut g = grid();
        let mapper = Mapper::new(MapperConfig::default());
        let (a, b) = still(Pose2::new(0.05, 0.05, 0.0));
        mapper.update(&mut g, &scan(&[(1.0, 0.0)]), &a, &b);
        assert_eq!(g.get(g.cell_of(Point2::new(1.05, 0.05))), Some(3));
        for x in 0..10 {
            assert_eq!(g.get(Cell::new(50 + x, 50)), Some(-1), "cell {x}");
        }
        assert_eq!(g.get(Cell::new(50, 51)), Some(0));
    }

    #[test]
    fn repeated_hits_saturate_at_the_clamp() {
        let mut g = grid();
        let mapper = Mapper::new(MapperConfig {
            k_hit: 100,
            k_miss: 100,
            ..MapperConfig::default()
        });
        let (a, b) = still(Pose2::new(0.05, 0.05, 0.0));
        for _ in 0..3 {
            mapper.update(&mut g, &scan(&[(1.0, 0.0)]), &a, &b);
        }
        assert_eq!(g.get(Cell::new(60, 50)), Some(127));
        assert_eq!(g.get(Cell::new(55, 50)), Some(-127));
    }

    #[test]
    fn no_return_beams_clear_to_max_range_without_a_hit() {
        let mut g = grid();
        let mapper = Mapper::new(MapperConfig {
            max_range_m: 2.0,
            ..MapperConfig::default()
        });
        let (a, b) = still(Pose2::new(0.05, 0.05, std::f64::consts::FRAC_PI_2));
        mapper.update(
            &mut g,
            &scan(&[(0.0, 0.0), (9.0, std::f32::consts::PI)]),
            &a,
            &b,
        );
        // Beam 0 points along +y (heading π/2), beam 1 along −y; both clear 2 m, no hit.
        assert_eq!(g.get(Cell::new(50, 69)), Some(-1));
        assert_eq!(g.get(Cell::new(50, 70)), Some(-1));
        assert_eq!(g.get(Cell::new(50, 71)), Some(0));
        assert_eq!(g.get(Cell::new(50, 30)), Some(-1));
        assert!(g.cells().iter().all(|&v| v <= 0));
    }

    #[test]
    fn moving_scan_casts_each_beam_from_its_interpolated_pose() {
        let mut g = grid();
        let mapper = Mapper::new(MapperConfig::default());
        let from = StampedPose {
            time_us: 0,
            pose: Pose2::new(0.05, 0.05, 0.0),
        };
        let to = StampedPose {
            time_us: 1000,
            pose: Pose2::new(0.05, 1.05, 0.0),
        };
        // Two beams straight ahead, at t = 0 and t = 500 µs: ends at y = 0.05 and y = 0.55.
        mapper.update(&mut g, &scan(&[(1.0, 0.0), (1.0, 0.0)]), &from, &to);
        assert_eq!(g.get(g.cell_of(Point2::new(1.05, 0.05))), Some(3));
        assert_eq!(g.get(g.cell_of(Point2::new(1.05, 0.55))), Some(3));
        assert_eq!(g.get(g.cell_of(Point2::new(1.05, 1.05))), Some(0));
    }

    #[test]
    fn absurd_beams_and_poses_cost_nothing_and_change_nothing_outside() {
        let mut g = grid();
        let mapper = Mapper::new(MapperConfig {
            max_range_m: f32::MAX,
            ..MapperConfig::default()
        });
        let beams = [
            (f32::NAN, 0.0),
            (1.0, f32::NAN),
            (1e30, 0.0),
            (f32::INFINITY, 1.0),
        ];
        let (a, b) = still(Pose2::new(0.05, 0.05, 0.0));
        mapper.update(&mut g, &scan(&beams), &a, &b);
        // The 1e30 beam and the no-return NaN one both run along +x: cut at the grid's edge,
        // cleared, no hit.
        assert_eq!(g.get(Cell::new(99, 50)), Some(-2));
        assert!(g.cells().iter().all(|&v| v <= 0));
        let before = g.clone();
        for pose in [
            Pose2::new(1e300, 0.0, 0.0),
            Pose2::new(f64::NAN, 0.0, 0.0),
            Pose2::new(-1e18, 3e18, 1.0),
        ] {
            let (a, b) = still(pose);
            mapper.update(&mut g, &scan(&[(1.0, 0.0), (5.0, 2.0)]), &a, &b);
        }
        assert_eq!(g, before);
    }

    #[test]
    fn a_ray_from_outside_marks_the_cells_it_crosses() {
        let mut g = grid();
        let mapper = Mapper::new(MapperConfig::default());
        let (a, b) = still(Pose2::new(-6.0, 0.05, 0.0));
        mapper.update(&mut g, &scan(&[(2.0, 0.0)]), &a, &b);
        assert_eq!(g.get(Cell::new(0, 50)), Some(-1));
        assert_eq!(g.get(Cell::new(9, 50)), Some(-1));
        assert_eq!(g.get(Cell::new(10, 50)), Some(3));
    }

    #[test]
    fn rays_leaving_the_grid_are_cut_at_its_edge() {
        let mut g = grid();
        let mapper = Mapper::new(MapperConfig::default());
        let (a, b) = still(Pose2::new(4.5, 0.05, 0.0));
        mapper.update(&mut g, &scan(&[(3.0, 0.0)]), &a, &b);
        assert_eq!(g.get(Cell::new(99, 50)), Some(-1));
    }
}
