//! How much of a world a map has found: the share of the free space the robot can reach from
//! its start that the map knows as free. Only a simulator, which knows the world, can say.

use super::World;
use crate::geometry::Point2;
use crate::grid::{is_free, is_occupied, Cell, GridError, OccupancyGrid};
use std::collections::VecDeque;

/// The free cells of a world reachable from a start, for measuring coverage.
#[derive(Debug, Clone, PartialEq)]
pub struct ReachableArea {
    /// Centres of the reachable cells farther than a cell from any wall (so wall thickness in
    /// a map does not count against it).
    centres: Vec<Point2>,
    resolution_m: f64,
}

impl ReachableArea {
    /// The free space of `world` reachable from `start` (4-connected), on `resolution_m` cells.
    pub fn new(world: &World, start: Point2, resolution_m: f64) -> Result<Self, GridError> {
        let truth = world.rasterize(resolution_m)?;
        let (w, h) = (truth.width() as i64, truth.height() as i64);
        let occupied = |x: i64, y: i64| truth.get(Cell::new(x, y)).is_some_and(is_occupied);
        let near_wall =
            |x: i64, y: i64| (-1..=1).any(|dy| (-1..=1).any(|dx| occupied(x + dx, y + dy)));
        let mut seen = vec![false; truth.cells().len()];
        let mut queue = VecDeque::from([truth.cell_of(start)]);
        let mut centres = Vec::new();
        while let Some(c) = queue.pop_front() {
            let Some(i) = truth.index(c) else { continue };
            if seen[i] || occupied(c.x, c.y) {
                continue;
            }
            seen[i] = true;
            if !near_wall(c.x, c.y) {
                centres.push(truth.cell_center(c));
            }
            for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                let n = Cell::new(c.x + dx, c.y + dy);
                if n.x >= 0 && n.y >= 0 && n.x < w && n.y < h {
                    queue.push_back(n);
                }
            }
        }
        Ok(ReachableArea {
            centres,
            resolution_m: truth.resolution_m(),
        })
    }

    /// The reachable area, m².
    pub fn area_m2(&self) -> f64 {
        self.centres.len() as f64 * self.resolution_m * self.resolution_m
    }

    /// The share of the reachable area that `map` knows as free, 0…1 (0 if there is none).
    pub fn coverage(&self, map: &OccupancyGrid) -> f64 {
        if self.centres.is_empty() {
            return 0.0;
        }
        let known = self
            .centres
            .iter()
            .filter(|&&p| map.get(map.cell_of(p)).is_some_and(is_free))
            .count();
        known as f64 / self.centres.len() as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::WorldFile;

    #[test]
    fn coverage_counts_the_known_share_of_the_reachable_free_space() {
        let w = WorldFile::parse(
            "start 1 1 0\nwall 0 0 2 0\nwall 2 0 2 2\nwall 2 2 0 2\nwall 0 2 0 0\n",
        )
        .expect("world");
        let area = ReachableArea::new(&w.world, w.start.position(), 0.05).expect("area");
        // 2 × 2 m less a cell or so along each wall.
        assert!((3.0..4.0).contains(&area.area_m2()), "{}", area.area_m2());
        let mut map = w.world.rasterize(0.05).expect("raster");
        assert!((area.coverage(&map) - 1.0).abs() < 1e-12);
        // Forget the left half: about half covered.
        let width = map.width();
        for (i, c) in map.cells_mut().iter_mut().enumerate() {
            if i % width < width / 2 {
                *c = 0;
            }
        }
        let half = area.coverage(&map);
        assert!((0.4..0.6).contains(&half), "{half}");
    }

    #[test]
    fn space_the_robot_cannot_reach_does_not_count() {
        // A closed box beside the room: walls all round it.
        let w = WorldFile::parse(
            "start 0.5 0.5 0\nwall 0 0 1 0\nwall 1 0 1 1\nwall 1 1 0 1\nwall 0 1 0 0\n\
             wall 2 0 3 0\nwall 3 0 3 1\nwall 3 1 2 1\nwall 2 1 2 0\n",
        )
        .expect("world");
        let area = ReachableArea::new(&w.world, w.start.position(), 0.05).expect("area");
        assert!(area.area_m2() < 1.0, "{}", area.area_m2());
    }
}
