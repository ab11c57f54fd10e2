//! Ray traversal over grid cells: Bresenham's line, and the divide-and-step sampling it is
//! compared with (samples every half cell; it can skip a cell or visit one twice).

use crate::grid::Cell;

/// The cells of Bresenham's line from `from` to `to`, both included: an 8-connected line that
/// visits each cell once. The ends must be cells of one grid (callers clip rays first).
pub(crate) fn bresenham(from: Cell, to: Cell) -> Bresenham {
    let (dx, dy) = ((to.x - from.x).abs(), -(to.y - from.y).abs());
    Bresenham {
        at: from,
        to,
        dx,
        dy,
        sx: if from.x < to.x { 1 } else { -1 },
        sy: if from.y < to.y { 1 } else { -1 },
        error: dx + dy,
        done: false,
    }
}

/// Iterator of [`bresenham`].
#[derive(Debug, Clone)]
pub(crate) struct Bresenham {
    at: Cell,
    to: Cell,
    dx: i64,
    dy: i64,
    sx: i64,
    sy: i64,
    error: i64,
    done: bool,
}

impl Iterator for Bresenham {
    type Item = Cell;

    fn next(&mut self) -> Option<Cell> {
        if self.done {
            return None;
        }
        let current = self.at;
        if current == self.to {
            self.done = true;
            return Some(current);
        }
        let e2 = 2 * self.error;
        if e2 >= self.dy {
            self.error += self.dy;
            self.at.x += self.sx;
        }
        if e2 <= self.dx {
            self.error += self.dx;
            self.at.y += self.sy;
        }
        Some(current)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Point2;
    use crate::grid::OccupancyGrid;

    /// The cells hit by samples every `step_cells` cells along the segment `from`→`to` (map frame),
    /// the end point included: what a divide-and-step ray caster visits, repeats and all.
    fn divide_and_step(
        grid: &OccupancyGrid,
        from: Point2,
        to: Point2,
        step_cells: f64,
    ) -> Vec<Cell> {
        let length_cells = from.distance_to(to) / grid.resolution_m();
        let steps = (length_cells / step_cells).ceil().max(1.0) as usize;
        (0..=steps)
            .map(|k| {
                let t = (k as f64 * step_cells / length_cells).min(1.0);
                grid.cell_of(Point2::new(
                    from.x + t * (to.x - from.x),
                    from.y + t * (to.y - from.y),
                ))
            })
            .collect()
    }

    /// How a cell sequence differs from the 8-connected, once-each line of Bresenham.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
    struct TraversalFaults {
        /// Samples that landed in the cell of the sample before.
        repeats: usize,
        /// Cells of Bresenham's line between the same end cells that the sequence never visits.
        skipped: usize,
        /// Consecutive distinct cells that are not 8-neighbours (a hole in the line).
        gaps: usize,
    }

    /// Compares `cells` with Bresenham's line between its first and last cell.
    fn traversal_faults(cells: &[Cell]) -> TraversalFaults {
        let (Some(&first), Some(&last)) = (cells.first(), cells.last()) else {
            return TraversalFaults::default();
        };
        let repeats = cells.windows(2).filter(|w| w[0] == w[1]).count();
        let gaps = cells
            .windows(2)
            .filter(|w| (w[0].x - w[1].x).abs() > 1 || (w[0].y - w[1].y).abs() > 1)
            .count();
        let visited: std::collections::HashSet<Cell> = cells.iter().copied().collect();
        let skipped = bresenham(first, last)
            .filter(|c| !visited.contains(c))
            .count();
        TraversalFaults {
            repeats,
            skipped,
            gaps,
        }
    }
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    #[test]
    fn bresenham_handles_every_octant_and_single_cells() {
        let origin = Cell::new(0, 0);
        assert_eq!(bresenham(origin, origin).collect::<Vec<_>>(), vec![origin]);
        for (x, y) in [
            (5, 2),
            (2, 5),
            (-5, 2),
            (-2, 5),
            (5, -2),
            (2, -5),
            (-5, -2),
            (-2, -5),
            (4, 0),
            (0, -4),
            (3, 3),
        ] {
            let line: Vec<Cell> = bresenham(origin, Cell::new(x, y)).collect();
            assert_eq!(line.first(), Some(&origin));
            assert_eq!(line.last(), Some(&Cell::new(x, y)));
            assert_eq!(line.len() as i64, x.abs().max(y.abs()) + 1, "({x}, {y})");
        }
    }

    /// The seed report's Table V on 10,000 random rays: Bresenham visits a connected line of
    /// cells exactly once each; half-cell divide-and-step repeats many cells and skips some.
    #[test]
    fn bresenham_is_connected_and_once_each_where_divide_and_step_is_not() {
        let grid = OccupancyGrid::new(400, 400, 0.05, Point2::new(-10.0, -10.0)).expect("grid");
        let mut rng = StdRng::seed_from_u64(2024);
        let (mut total, mut line_cells) = (TraversalFaults::default(), 0);
        let rays = 10_000;
        for _ in 0..rays {
            let from = Point2::new(rng.random_range(-9.0..9.0), rng.random_range(-9.0..9.0));
            let angle = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let range = rng.random_range(0.1..8.0);
            let to = Point2::new(from.x + range * angle.cos(), from.y + range * angle.sin());
            let line: Vec<Cell> = bresenham(grid.cell_of(from), grid.cell_of(to)).collect();
            let faults = traversal_faults(&line);
            assert_eq!(
                faults,
                TraversalFaults::default(),
                "Bresenham must be perfect"
            );
            let unique: std::collections::HashSet<_> = line.iter().collect();
            assert_eq!(unique.len(), line.len());
            line_cells += line.len();

            let sampled = divide_and_step(&grid, from, to, 0.5);
            let f = traversal_faults(&sampled);
            total.repeats += f.repeats;
            total.skipped += f.skipped;
            total.gaps += f.gaps;
        }
        // Measured on these seeded rays (Table V): about one repeat per Bresenham cell, 12 % of
        // Bresenham's cells never visited, and no hole of a whole cell between samples.
        let repeat_rate = total.repeats as f64 / line_cells as f64;
        let skip_rate = total.skipped as f64 / line_cells as f64;
        println!(
            "divide-and-step over {rays} rays, {line_cells} Bresenham cells: {} repeats ({repeat_rate:.3}/cell), {} skipped ({skip_rate:.4}/cell), {} gaps",
            total.repeats, total.skipped, total.gaps
        );
        assert!(
            (0.9..1.1).contains(&repeat_rate),
            "repeats per cell: {repeat_rate}"
        );
        assert!(
            (0.08..0.16).contains(&skip_rate),
            "skipped per cell: {skip_rate}"
        );
        assert_eq!(total.gaps, 0);
    }
}
