//! The obstacle distance grid: for every cell, the distance in metres from its centre to the
//! centre of the nearest occupied cell (log-odds > 0); 0 on occupied cells, +∞ when the grid
//! has no obstacle at all.

use crate::grid::{is_occupied, OccupancyGrid, NEIGHBOURS_8};
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::f64::consts::SQRT_2;

/// How the distances are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DistanceTransform {
    /// Exact Euclidean distance (Felzenszwalb–Huttenlocher, linear time).
    #[default]
    Exact,
    /// The course's 8-connected brushfire (+1 / +√2 per step); overestimates off the axes
    /// and diagonals by up to 8 %.
    Brushfire,
}

/// Distances from every cell to the nearest obstacle, on the geometry of an [`OccupancyGrid`].
#[derive(Debug, Clone, PartialEq)]
pub struct ObstacleDistanceGrid {
    width: usize,
    height: usize,
    distances_m: Vec<f64>,
}

impl DistanceTransform {
    /// A factor that turns this transform's distances into lower bounds of the true Euclidean
    /// ones: the brushfire overestimates by up to √(4 − 2√2) ≈ 1.082.
    pub fn lower_bound_factor(self) -> f64 {
        match self {
            DistanceTransform::Exact => 1.0,
            DistanceTransform::Brushfire => 1.0 / (4.0 - 2.0 * SQRT_2).sqrt(),
        }
    }
}

impl ObstacleDistanceGrid {
    /// Computes the distances of `grid` with the chosen transform.
    pub fn new(grid: &OccupancyGrid, transform: DistanceTransform) -> Self {
        match transform {
            DistanceTransform::Exact => Self::exact(grid),
            DistanceTransform::Brushfire => Self::brushfire(grid),
        }
    }

    /// Exact Euclidean distances: the squared distance transform of Felzenszwalb and
    /// Huttenlocher, by columns then by rows, in O(cells).
    pub fn exact(grid: &OccupancyGrid) -> Self {
        let (width, height) = (grid.width(), grid.height());
        let mut squared: Vec<f64> = grid
            .cells()
            .iter()
            .map(|&v| if is_occupied(v) { 0.0 } else { f64::INFINITY })
            .collect();
        let longest = width.max(height);
        let mut scratch = LowerEnvelope::with_capacity(longest);
        let mut line = vec![0.0; longest];
        for x in 0..width {
            for y in 0..height {
                line[y] = squared[y * width + x];
            }
            scratch.transform(&mut line[..height]);
            for y in 0..height {
                squared[y * width + x] = line[y];
            }
        }
        for row in squared.chunks_mut(width) {
            scratch.transform(row);
        }
        // sqrt(d²)·resolution is the arithmetic of the course's own clearance check, so a cell
        // is safe here exactly when it is safe there.
        let resolution_m = grid.resolution_m();
        let distances_m = squared.iter().map(|d2| d2.sqrt() * resolution_m).collect();
        Self {
            width,
            height,
            distances_m,
        }
    }

    /// The course's brushfire: Dijkstra from all obstacles over the 8-connected grid.
    pub fn brushfire(grid: &OccupancyGrid) -> Self {
        let (width, height) = (grid.width(), grid.height());
        let mut cells_dist = vec![f64::INFINITY; width * height];
        let mut queue = BinaryHeap::new();
        for (i, &v) in grid.cells().iter().enumerate() {
            if is_occupied(v) {
                cells_dist[i] = 0.0;
                queue.push(Front {
                    distance: 0.0,
                    index: i,
                });
            }
        }
        while let Some(Front { distance, index }) = queue.pop() {
            if distance > cells_dist[index] {
                continue;
            }
            let (x, y) = ((index % width) as i64, (index / width) as i64);
            for (dx, dy) in NEIGHBOURS_8 {
                let step = if dx != 0 && dy != 0 { SQRT_2 } else { 1.0 };
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= width as i64 || ny >= height as i64 {
                    continue;
                }
                let n = ny as usize * width + nx as usize;
                let candidate = distance + step;
                if candidate < cells_dist[n] {
                    cells_dist[n] = candidate;
                    queue.push(Front {
                        distance: candidate,
                        index: n,
                    });
                }
            }
        }
        let resolution_m = grid.resolution_m();
        Self {
            width,
            height,
            distances_m: cells_dist.iter().map(|d| d * resolution_m).collect(),
        }
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Distances in metres, indexed like [`OccupancyGrid::cells`].
    pub fn distances_m(&self) -> &[f64] {
        &self.distances_m
    }

    /// The distance at a cell index, metres.
    pub fn at_index(&self, index: usize) -> f64 {
        self.distances_m[index]
    }
}

#[derive(Debug, PartialEq)]
struct Front {
    distance: f64,
    index: usize,
}

impl Eq for Front {}

impl Ord for Front {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on distance.
        other.distance.total_cmp(&self.distance)
    }
}

impl PartialOrd for Front {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Scratch space of the 1-D squared distance transform (the lower envelope of parabolas).
struct LowerEnvelope {
    vertices: Vec<usize>,
    boundaries: Vec<f64>,
    out: Vec<f64>,
}

impl LowerEnvelope {
    fn with_capacity(n: usize) -> Self {
        Self {
            vertices: vec![0; n],
            boundaries: vec![0.0; n + 1],
            out: vec![0.0; n],
        }
    }

    /// Replaces `f` by `min_q ((p − q)² + f(q))`; +∞ entries are no sources.
    fn transform(&mut self, f: &mut [f64]) {
        let (v, z) = (&mut self.vertices, &mut self.boundaries);
        let mut k: usize = 0;
        let mut any = false;
        for q in 0..f.len() {
            if f[q].is_infinite() {
                continue;
            }
            if !any {
                any = true;
                v[0] = q;
                z[0] = f64::NEG_INFINITY;
                z[1] = f64::INFINITY;
                continue;
            }
            let intersect = |p: usize| {
                let (qf, pf) = (q as f64, p as f64);
                ((f[q] + qf * qf) - (f[p] + pf * pf)) / (2.0 * (qf - pf))
            };
            let mut s = intersect(v[k]);
            while s <= z[k] {
                // Never pops the first parabola: z[0] is −∞.
                k -= 1;
                s = intersect(v[k]);
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f64::INFINITY;
        }
        if !any {
            return;
        }
        let mut j = 0;
        for (p, out) in self.out[..f.len()].iter_mut().enumerate() {
            while z[j + 1] < p as f64 {
                j += 1;
            }
            let d = p as f64 - v[j] as f64;
            *out = d * d + f[v[j]];
        }
        f.copy_from_slice(&self.out[..f.len()]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Point2;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    fn random_grid(rng: &mut StdRng, width: usize, height: usize, density: f64) -> OccupancyGrid {
        let cells = (0..width * height)
            .map(|_| if rng.random_bool(density) { 100 } else { -50 })
            .collect();
        OccupancyGrid::from_cells(width, height, 0.05, Point2::new(-1.0, 2.0), cells)
            .expect("valid grid")
    }

    /// Minimum over obstacles of `metric(dx, dy)` in cells, times the resolution.
    fn brute_force(grid: &OccupancyGrid, metric: impl Fn(f64, f64) -> f64) -> Vec<f64> {
        let obstacles: Vec<_> = (0..grid.cells().len())
            .filter(|&i| is_occupied(grid.cells()[i]))
            .map(|i| grid.cell_at_index(i))
            .collect();
        (0..grid.cells().len())
            .map(|i| {
                let c = grid.cell_at_index(i);
                obstacles
                    .iter()
                    .map(|o| metric((c.x - o.x).abs() as f64, (c.y - o.y).abs() as f64))
                    .fold(f64::INFINITY, f64::min)
                    * grid.resolution_m()
            })
            .collect()
    }

    fn euclidean(dx: f64, dy: f64) -> f64 {
        (dx * dx + dy * dy).sqrt()
    }

    fn octile(dx: f64, dy: f64) -> f64 {
        dx.max(dy) + (std::f64::consts::SQRT_2 - 1.0) * dx.min(dy)
    }

    fn assert_close(a: &[f64], b: &[f64], what: &str) {
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(
                (x.is_infinite() && y.is_infinite()) || (x - y).abs() < 1e-9,
                "{what}: cell {i}: {x} vs {y}"
            );
        }
    }

    #[test]
    fn exact_transform_matches_brute_force_on_random_grids() {
        let mut rng = StdRng::seed_from_u64(7);
        for trial in 0..60 {
            let (w, h) = (rng.random_range(1..40), rng.random_range(1..40));
            let density = [0.0, 0.002, 0.02, 0.1, 0.5, 1.0][trial % 6];
            let grid = random_grid(&mut rng, w, h, density);
            let exact = ObstacleDistanceGrid::exact(&grid);
            assert_close(exact.distances_m(), &brute_force(&grid, euclidean), "exact");
        }
    }

    #[test]
    fn brushfire_matches_octile_brute_force_on_random_grids() {
        let mut rng = StdRng::seed_from_u64(11);
        for trial in 0..60 {
            let (w, h) = (rng.random_range(1..40), rng.random_range(1..40));
            let density = [0.0, 0.002, 0.02, 0.1, 0.5, 1.0][trial % 6];
            let grid = random_grid(&mut rng, w, h, density);
            let fire = ObstacleDistanceGrid::brushfire(&grid);
            assert_close(fire.distances_m(), &brute_force(&grid, octile), "brushfire");
        }
    }

    #[test]
    fn brushfire_bounds_exact_within_chamfer_error() {
        // The 8-connected metric is never shorter than Euclidean and at most
        // √(4 − 2√2) ≈ 1.0824 times longer.
        let bound = (4.0 - 2.0 * std::f64::consts::SQRT_2).sqrt() + 1e-12;
        let mut rng = StdRng::seed_from_u64(3);
        let grid = random_grid(&mut rng, 120, 80, 0.003);
        let exact = ObstacleDistanceGrid::exact(&grid);
        let fire = ObstacleDistanceGrid::brushfire(&grid);
        let mut strictly_longer = 0;
        for (e, b) in exact.distances_m().iter().zip(fire.distances_m()) {
            assert!(b + 1e-12 >= *e && *b <= e * bound, "{b} vs {e}");
            strictly_longer += usize::from(*b > e + 1e-9);
        }
        assert!(
            strictly_longer > 0,
            "the two transforms must differ somewhere"
        );
    }

    #[test]
    fn occupied_cells_are_zero_and_empty_grids_infinite() {
        let mut grid = OccupancyGrid::new(5, 4, 0.1, Point2::default()).expect("valid grid");
        for transform in [DistanceTransform::Exact, DistanceTransform::Brushfire] {
            let d = ObstacleDistanceGrid::new(&grid, transform);
            assert!(d.distances_m().iter().all(|d| d.is_infinite()));
        }
        grid.set(crate::grid::Cell::new(1, 1), 1);
        let d = ObstacleDistanceGrid::exact(&grid);
        assert_eq!(d.at_index(6), 0.0);
        assert!((d.at_index(8) - 0.2).abs() < 1e-12);
        assert!((d.at_index(19) - 0.1 * 13f64.sqrt()).abs() < 1e-12);
    }
}
