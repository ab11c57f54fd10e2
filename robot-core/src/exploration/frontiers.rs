//! Frontiers: unknown cells next to known-free ones, clustered 8-connected, each costed by the
//! length of the path the robot would drive to reach it — not the straight line — on the free
//! cells that keep the navigator's clearance from obstacles. Frontiers it cannot reach are left
//! out.

use crate::geometry::Point2;
use crate::grid::{is_free, Cell, OccupancyGrid, NEIGHBOURS_8};
use crate::planning::ObstacleDistanceGrid;
use crate::robot::RobotGeometry;
use mbot_firmware::bounds::{check, OutOfRange};
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Frontier detection settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FrontierConfig {
    /// Cells this close to an obstacle, or closer, cannot be driven through, m: the navigator's
    /// clearance (the robot's radius and its planner's margin). Not read from a file: whoever
    /// pairs the explorer with a navigator sets it, so that both agree on what is reachable.
    #[serde(skip)]
    pub clearance_m: f64,
    /// Clusters shorter than this (cells × resolution) are noise, not frontiers, m.
    pub min_size_m: f64,
    /// How much a metre of frontier is worth against a metre of driving, when choosing.
    pub size_gain: f64,
    /// Which distance the choice weighs.
    pub cost: FrontierCost,
    /// The goal is the reachable cell nearest the frontier over known free cells, up to this
    /// far: a frontier seen at a grazing angle along a wall touches only free cells too close to
    /// the wall to drive on, but can be looked at from a little farther out, m.
    pub goal_reach_m: f64,
}

impl Default for FrontierConfig {
    fn default() -> Self {
        FrontierConfig {
            clearance_m: RobotGeometry::default().radius_m,
            min_size_m: 0.15,
            size_gain: 0.5,
            cost: FrontierCost::PathDistance,
            goal_reach_m: 0.3,
        }
    }
}

/// The distance a frontier's cost counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FrontierCost {
    /// The length of the path the robot would drive to it.
    #[default]
    PathDistance,
    /// The straight line from the robot to its nearest cell, as ROS's explore_lite weighs it:
    /// the baseline.
    StraightLine,
}

/// One frontier the robot can reach.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Frontier {
    /// Mean of its cells' centres.
    pub centroid: Point2,
    /// Cells × resolution, m.
    pub size_m: f64,
    /// Number of unknown cells in it.
    pub cells: usize,
    /// The reachable cell nearest it (within `goal_reach_m`; of equals, the one nearest by
    /// path to the robot): where to drive.
    pub goal: Point2,
    /// Length of the path from the robot to `goal`, m.
    pub path_distance_m: f64,
    /// The distance (path, or straight line for the baseline) minus the size gain: lower is
    /// better.
    pub cost: f64,
}

/// What a detection found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Detection {
    /// Reachable frontiers, cheapest first.
    pub frontiers: Vec<Frontier>,
    /// Clusters big enough but not reachable with the clearance.
    pub unreachable: usize,
    /// Clusters below the minimum size.
    pub too_small: usize,
}

#[derive(Clone, Copy, PartialEq)]
struct Open(f64, usize);

impl Eq for Open {}

impl Ord for Open {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .0
            .total_cmp(&self.0)
            .then_with(|| other.1.cmp(&self.1))
    }
}

impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Path distances (m) from `start` over traversable cells: known free and farther than
/// `clearance_m` from obstacles (the planner's rule). The start itself is always a source, so a
/// robot the map shows a little too close to a wall can still get out.
pub fn path_distances(grid: &OccupancyGrid, start: Point2, clearance_m: f64) -> Vec<f64> {
    let distances = ObstacleDistanceGrid::exact(grid);
    let (w, h) = (grid.width() as i64, grid.height() as i64);
    let res = grid.resolution_m();
    let traversable = |i: usize| is_free(grid.cells()[i]) && distances.at_index(i) > clearance_m;
    let mut dist = vec![f64::INFINITY; grid.cells().len()];
    let Some(s) = grid.index(grid.cell_of(start)) else {
        return dist;
    };
    dist[s] = 0.0;
    let mut open = BinaryHeap::from([Open(0.0, s)]);
    while let Some(Open(d, i)) = open.pop() {
        if d > dist[i] {
            continue;
        }
        let (x, y) = ((i as i64) % w, (i as i64) / w);
        for (dx, dy) in NEIGHBOURS_8 {
            let (nx, ny) = (x + dx, y + dy);
            if nx < 0 || ny < 0 || nx >= w || ny >= h {
                continue;
            }
            let n = (ny * w + nx) as usize;
            if !traversable(n) {
                continue;
            }
            let step = if dx != 0 && dy != 0 {
                std::f64::consts::SQRT_2
            } else {
                1.0
            } * res;
            if d + step < dist[n] {
                dist[n] = d + step;
                open.push(Open(d + step, n));
            }
        }
    }
    dist
}

/// Finds the frontiers of `grid` reachable from `robot`, cheapest first.
pub fn find_frontiers(grid: &OccupancyGrid, robot: Point2, config: &FrontierConfig) -> Detection {
    let dist = path_distances(grid, robot, config.clearance_m);
    let (w, h) = (grid.width() as i64, grid.height() as i64);
    let cells = grid.cells();
    let inside = |x: i64, y: i64| x >= 0 && y >= 0 && x < w && y < h;
    let is_frontier = |x: i64, y: i64| {
        cells[(y * w + x) as usize] == 0
            && NEIGHBOURS_8.iter().any(|(dx, dy)| {
                inside(x + dx, y + dy) && is_free(cells[((y + dy) * w + x + dx) as usize])
            })
    };
    let mut seen = vec![false; cells.len()];
    let mut detection = Detection::default();
    let reach_steps = (config.goal_reach_m / grid.resolution_m()).round().max(1.0) as usize;
    // Cells within reach of the current cluster, marked with the cluster's number.
    let mut reached_by = vec![usize::MAX; cells.len()];
    let mut cluster = Vec::new();
    for start in 0..cells.len() {
        let (sx, sy) = ((start as i64) % w, (start as i64) / w);
        if seen[start] || !is_frontier(sx, sy) {
            continue;
        }
        // Flood the 8-connected cluster of frontier cells.
        seen[start] = true;
        cluster.clear();
        let mut stack = vec![(sx, sy)];
        let (mut cx, mut cy) = (0.0, 0.0);
        while let Some((x, y)) = stack.pop() {
            cluster.push((y * w + x) as usize);
            let c = grid.cell_center(Cell::new(x, y));
            (cx, cy) = (cx + c.x, cy + c.y);
            for (dx, dy) in NEIGHBOURS_8 {
                let (nx, ny) = (x + dx, y + dy);
                if !inside(nx, ny) {
                    continue;
                }
                let n = (ny * w + nx) as usize;
                if !seen[n] && is_frontier(nx, ny) {
                    seen[n] = true;
                    stack.push((nx, ny));
                }
            }
        }
        let count = cluster.len();
        // Breadth-first over known free cells out to the reach: of the nearest layer that holds
        // reachable cells, the one the robot reaches soonest.
        let mut best: Option<(f64, usize)> = None;
        let mut layer: Vec<usize> = cluster.clone();
        for &i in &layer {
            reached_by[i] = start;
        }
        for _ in 0..reach_steps {
            let mut next = Vec::new();
            for &i in &layer {
                let (x, y) = ((i as i64) % w, (i as i64) / w);
                for (dx, dy) in NEIGHBOURS_8 {
                    let (nx, ny) = (x + dx, y + dy);
                    if !inside(nx, ny) {
                        continue;
                    }
                    let n = (ny * w + nx) as usize;
                    if reached_by[n] == start || !is_free(cells[n]) {
                        continue;
                    }
                    reached_by[n] = start;
                    next.push(n);
                    if dist[n].is_finite() && best.is_none_or(|b| dist[n] < b.0) {
                        best = Some((dist[n], n));
                    }
                }
            }
            if best.is_some() {
                break;
            }
            layer = next;
        }
        let size_m = count as f64 * grid.resolution_m();
        if size_m < config.min_size_m {
            detection.too_small += 1;
            continue;
        }
        let Some((path_distance_m, goal)) = best else {
            detection.unreachable += 1;
            continue;
        };
        detection.frontiers.push(Frontier {
            centroid: Point2::new(cx / count as f64, cy / count as f64),
            size_m,
            cells: count,
            goal: grid.cell_center(grid.cell_at_index(goal)),
            path_distance_m,
            cost: match config.cost {
                FrontierCost::PathDistance => path_distance_m,
                FrontierCost::StraightLine => cluster
                    .iter()
                    .map(|&i| robot.distance_to(grid.cell_center(grid.cell_at_index(i))))
                    .fold(f64::INFINITY, f64::min),
            } - config.size_gain * size_m,
        });
    }
    detection
        .frontiers
        .sort_by(|a, b| a.cost.total_cmp(&b.cost));
    detection
}

impl FrontierConfig {
    /// Clearance 0…2 m (a radius and a margin of up to 1 m each), frontier size 0…10 m, size
    /// gain 0…100, goal reach 0…5 m.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("clearance_m", self.clearance_m, 0.0, 2.0)?;
        check("min_size_m", self.min_size_m, 0.0, 10.0)?;
        check("size_gain", self.size_gain, 0.0, 100.0)?;
        check("goal_reach_m", self.goal_reach_m, 0.0, 5.0)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A grid from rows of characters, top row first: `#` occupied, `.` free, `?` unknown.
    pub(crate) fn grid(rows: &[&str], res: f64) -> OccupancyGrid {
        let h = rows.len();
        let w = rows[0].len();
        let mut g = OccupancyGrid::new(w, h, res, Point2::new(0.0, 0.0)).expect("grid");
        for (r, row) in rows.iter().enumerate() {
            for (x, ch) in row.chars().enumerate() {
                let v = match ch {
                    '#' => 100,
                    '.' => -100,
                    _ => 0,
                };
                g.set(Cell::new(x as i64, (h - 1 - r) as i64), v);
            }
        }
        g
    }

    #[test]
    fn frontiers_are_found_clustered_and_sorted_by_path_distance() {
        // Two openings into unknown space: one near the robot, one far.
        let g = grid(
            &[
                "####################",
                "#..................?",
                "#..................?",
                "#..................?",
                "#..................?",
                "#..................#",
                "#..................#",
                "#..................#",
                "#..................#",
                "#????##############",
            ],
            0.1,
        );
        let robot = Point2::new(0.35, 0.35);
        let d = find_frontiers(&g, robot, &FrontierConfig::default());
        assert_eq!(d.frontiers.len(), 2, "{d:?}");
        // The bottom-left opening is nearer than the right one.
        assert!(
            d.frontiers[0].centroid.y < 0.1 && d.frontiers[0].centroid.x < 0.6,
            "{d:?}"
        );
        assert!(d.frontiers[1].centroid.x > 1.8);
        assert!(d.frontiers[0].path_distance_m < d.frontiers[1].path_distance_m);
        assert_eq!(d.frontiers[0].cells, 4);
    }

    #[test]
    fn the_cost_is_the_driven_distance_not_the_straight_line() {
        // The frontier is just behind a wall from the robot: straight-line near, path far.
        let g = grid(
            &[
                "###############",
                "#.............#",
                "#.............#",
                "#.............#",
                "#..#########..#",
                "#..#???????#..#",
                "#..#???????#..#",
                "#..#.......#..#",
                "#..#.......#..#",
                "#..#.......#..#",
                "#..#.......#..#",
                "#.............#",
                "###############",
            ],
            0.1,
        );
        let robot = Point2::new(0.75, 1.05);
        let narrow = FrontierConfig {
            clearance_m: 0.05,
            ..Default::default()
        };
        let d = find_frontiers(&g, robot, &narrow);
        let f = &d.frontiers[0];
        let straight = robot.distance_to(f.goal);
        assert!(
            f.path_distance_m > straight + 0.8,
            "path {} vs straight {straight}",
            f.path_distance_m
        );
        // The baseline weighs the straight line instead.
        let baseline = FrontierConfig {
            cost: FrontierCost::StraightLine,
            ..narrow
        };
        let b = &find_frontiers(&g, robot, &baseline).frontiers[0];
        assert!(b.cost < f.cost - 0.8, "{} vs {}", b.cost, f.cost);
    }

    #[test]
    fn a_frontier_behind_a_gap_narrower_than_the_robot_is_rejected() {
        // The room on the right opens into unknown space, but its door is one 0.1 m cell wide
        // and the robot's radius is 0.1 m.
        let g = grid(
            &[
                "#############",
                "#.....#.....?",
                "#.....#.....?",
                "#...........?",
                "#.....#.....?",
                "#.....#.....?",
                "#############",
            ],
            0.1,
        );
        let d = find_frontiers(&g, Point2::new(0.25, 0.35), &FrontierConfig::default());
        assert!(d.frontiers.is_empty(), "{d:?}");
        assert_eq!(d.unreachable, 1);
        // A thinner robot gets through.
        let thin = FrontierConfig {
            clearance_m: 0.04,
            ..Default::default()
        };
        assert_eq!(
            find_frontiers(&g, Point2::new(0.25, 0.35), &thin)
                .frontiers
                .len(),
            1
        );
    }

    #[test]
    fn a_frontier_along_a_wall_is_looked_at_from_where_the_robot_can_drive() {
        // Unknown cells hug the bottom wall (seen at a grazing angle): every free cell beside
        // them is 0.1 m from the wall, too close for a 0.13 m radius; a row farther out is not.
        let mut rows = vec!["##############################"];
        rows.extend(["#............................#"; 10]);
        rows.push("#............................#");
        rows.push("#.............???????????????#");
        rows.push("##############################");
        let g = grid(&rows, 0.05);
        let wide = FrontierConfig {
            clearance_m: 0.13,
            ..Default::default()
        };
        let robot = Point2::new(0.3, 0.4);
        let d = find_frontiers(&g, robot, &wide);
        assert_eq!(d.frontiers.len(), 1, "{d:?}");
        let goal = d.frontiers[0].goal;
        assert!(
            (0.16..0.3).contains(&goal.y) && goal.x > 0.6,
            "the goal {goal:?} is the nearest drivable cell above the frontier"
        );
        // Only the cells beside it: out of reach.
        let adjacent_only = FrontierConfig {
            goal_reach_m: 0.05,
            ..wide
        };
        assert_eq!(find_frontiers(&g, robot, &adjacent_only).unreachable, 1);
    }

    #[test]
    fn specks_below_the_minimum_size_are_not_frontiers() {
        let g = grid(&["#####", "#...#", "#.?.#", "#...#", "#####"], 0.1);
        let d = find_frontiers(&g, Point2::new(0.15, 0.15), &FrontierConfig::default());
        assert!(d.frontiers.is_empty());
        assert_eq!(d.too_small, 1);
    }

    #[test]
    fn a_fully_known_map_has_no_frontiers() {
        let g = grid(&["#####", "#...#", "#...#", "#####"], 0.1);
        let d = find_frontiers(&g, Point2::new(0.25, 0.15), &FrontierConfig::default());
        assert_eq!(d, Detection::default());
    }
}
