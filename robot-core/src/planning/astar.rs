//! A* over the obstacle distance grid: 8-connected, octile heuristic, an obstacle penalty that
//! keeps paths away from walls, and a connected-components check that rejects unreachable goals
//! in constant time.

use super::distance::{DistanceTransform, ObstacleDistanceGrid, NEIGHBOURS_8};
use crate::geometry::Point2;
use crate::grid::{OccupancyGrid, LOG_ODDS_UNKNOWN};
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;
use std::collections::BinaryHeap;
use thiserror::Error;

/// Parameters of the planner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// Cells whose centre is this close to an obstacle's centre, or closer, are forbidden.
    pub robot_radius_m: f64,
    /// Below this distance the obstacle penalty stops growing (a little above the radius).
    pub min_clearance_m: f64,
    /// Cells at least this far from obstacles carry no penalty (10 × the radius).
    pub max_penalty_distance_m: f64,
    /// Add `max_penalty_distance_m / distance` to the cost of entering a cell closer than
    /// `max_penalty_distance_m`; off gives plain shortest paths.
    pub obstacle_penalty: bool,
    /// Plan through unknown cells (log-odds 0).
    pub allow_unknown: bool,
    /// Allow a diagonal step past a forbidden cell beside it.
    pub allow_corner_cutting: bool,
    /// Drop waypoints where the straight segment that replaces them keeps the clearance.
    pub simplify_path: bool,
    /// Give up after this many node expansions.
    pub max_expansions: Option<u64>,
    /// How obstacle distances are computed.
    pub distance_transform: DistanceTransform,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        let robot_radius_m = 0.1;
        Self {
            robot_radius_m,
            min_clearance_m: robot_radius_m * 1.05,
            max_penalty_distance_m: robot_radius_m * 10.0,
            obstacle_penalty: true,
            allow_unknown: true,
            allow_corner_cutting: true,
            simplify_path: false,
            max_expansions: None,
            distance_transform: DistanceTransform::Exact,
        }
    }
}

/// A configuration the planner cannot work with.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("planner config: {0}")]
pub struct PlannerConfigError(&'static str);

impl PlannerConfig {
    fn validate(&self) -> Result<(), PlannerConfigError> {
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        if !non_negative(self.robot_radius_m) {
            return Err(PlannerConfigError(
                "robot_radius_m must be a finite number ≥ 0",
            ));
        }
        if !non_negative(self.min_clearance_m) || self.min_clearance_m < self.robot_radius_m {
            return Err(PlannerConfigError(
                "min_clearance_m must be finite and ≥ robot_radius_m",
            ));
        }
        if !non_negative(self.max_penalty_distance_m) || self.max_penalty_distance_m <= 0.0 {
            return Err(PlannerConfigError(
                "max_penalty_distance_m must be a finite number > 0",
            ));
        }
        Ok(())
    }
}

/// Why no path was returned. Stable codes for the API: [`PlanError::code`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum PlanError {
    /// The start is not a finite point inside the map.
    #[error("the start is outside the map")]
    StartOutsideMap,
    /// The goal is not a finite point inside the map.
    #[error("the goal is outside the map")]
    GoalOutsideMap,
    /// The start cell is too close to an obstacle (or unknown when that is forbidden).
    #[error("the start is in collision")]
    StartInCollision,
    /// The goal cell is too close to an obstacle (or unknown when that is forbidden).
    #[error("the goal is in collision")]
    GoalInCollision,
    /// No collision-free path joins start and goal.
    #[error("the goal is unreachable from the start")]
    Unreachable,
    /// The expansion budget ran out.
    #[error("planning gave up after {expansions} expansions")]
    BudgetExhausted {
        /// Nodes expanded.
        expansions: u64,
    },
}

impl PlanError {
    /// A stable machine-readable code.
    pub fn code(&self) -> &'static str {
        match self {
            PlanError::StartOutsideMap => "start_outside_map",
            PlanError::GoalOutsideMap => "goal_outside_map",
            PlanError::StartInCollision => "start_in_collision",
            PlanError::GoalInCollision => "goal_in_collision",
            PlanError::Unreachable => "unreachable",
            PlanError::BudgetExhausted { .. } => "budget_exhausted",
        }
    }
}

/// A planned path.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    /// Map-frame waypoints: the start, then cell centres, then the goal.
    pub waypoints: Vec<Point2>,
    /// Length of the grid path through the cell centres, metres (before simplification).
    pub grid_length_m: f64,
    /// The search cost (length plus penalties).
    pub cost: f64,
    /// Nodes expanded.
    pub expansions: u64,
}

/// Marks a forbidden cell in [`Planner::penalty`].
const FORBIDDEN: f32 = f32::INFINITY;
/// Component label of forbidden cells.
const NO_COMPONENT: u32 = 0;

/// A* planner for one map and one configuration; the distance grid and the connected
/// components are computed once, in [`Planner::new`].
#[derive(Debug, Clone)]
pub struct Planner {
    config: PlannerConfig,
    grid: OccupancyGrid,
    distances: ObstacleDistanceGrid,
    /// The cost of entering each cell beyond its step length, or [`FORBIDDEN`].
    penalty: Vec<f32>,
    components: Vec<u32>,
    search: SearchScratch,
}

impl Planner {
    /// Prepares planning on `grid`.
    pub fn new(grid: &OccupancyGrid, config: PlannerConfig) -> Result<Self, PlannerConfigError> {
        config.validate()?;
        let distances = ObstacleDistanceGrid::new(grid, config.distance_transform);
        let penalty = grid
            .cells()
            .iter()
            .zip(distances.distances_m())
            .map(|(&log_odds, &d)| cell_penalty(&config, log_odds, d))
            .collect();
        let mut planner = Self {
            components: Vec::new(),
            search: SearchScratch::new(grid.cells().len()),
            config,
            grid: grid.clone(),
            distances,
            penalty,
        };
        planner.components = planner.label_components();
        Ok(planner)
    }

    /// The configuration in use.
    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// The grid planned on.
    pub fn grid(&self) -> &OccupancyGrid {
        &self.grid
    }

    /// The obstacle distances planned with.
    pub fn distances(&self) -> &ObstacleDistanceGrid {
        &self.distances
    }

    /// Whether the robot may stand in the cell containing `p`.
    pub fn is_traversable(&self, p: Point2) -> bool {
        self.traversable_index(p).is_some()
    }

    fn traversable_index(&self, p: Point2) -> Option<usize> {
        if !p.is_finite() {
            return None;
        }
        self.grid
            .index(self.grid.cell_of(p))
            .filter(|&i| self.penalty[i] != FORBIDDEN)
    }

    /// Plans from `start` to `goal` (map frame, metres).
    pub fn plan(&mut self, start: Point2, goal: Point2) -> Result<Path, PlanError> {
        let cell_index = |p: Point2| {
            p.is_finite()
                .then(|| self.grid.index(self.grid.cell_of(p)))
                .flatten()
        };
        let start_index = cell_index(start).ok_or(PlanError::StartOutsideMap)?;
        let goal_index = cell_index(goal).ok_or(PlanError::GoalOutsideMap)?;
        if self.penalty[start_index] == FORBIDDEN {
            return Err(PlanError::StartInCollision);
        }
        if self.penalty[goal_index] == FORBIDDEN {
            return Err(PlanError::GoalInCollision);
        }
        if self.components[start_index] != self.components[goal_index] {
            return Err(PlanError::Unreachable);
        }
        let (cells, cost, expansions) = self.search(start_index, goal_index)?;

        let resolution_m = self.grid.resolution_m();
        let grid_length_m = cells
            .windows(2)
            .map(|w| {
                let (a, b) = (self.grid.cell_at_index(w[0]), self.grid.cell_at_index(w[1]));
                if a.x != b.x && a.y != b.y {
                    std::f64::consts::SQRT_2 * resolution_m
                } else {
                    resolution_m
                }
            })
            .sum();
        let mut waypoints = Vec::with_capacity(cells.len() + 1);
        waypoints.push(start);
        if cells.len() > 2 {
            waypoints.extend(
                cells[1..cells.len() - 1]
                    .iter()
                    .map(|&i| self.grid.cell_center(self.grid.cell_at_index(i))),
            );
        }
        waypoints.push(goal);
        if self.config.simplify_path {
            waypoints = self.simplify(&waypoints);
        }
        Ok(Path {
            waypoints,
            grid_length_m,
            cost,
            expansions,
        })
    }

    /// The A* search proper: cell indices from start to goal, the cost, and the expansions.
    fn search(&mut self, start: usize, goal: usize) -> Result<(Vec<usize>, f64, u64), PlanError> {
        let width = self.grid.width();
        let height = self.grid.height() as i64;
        let resolution_m = self.grid.resolution_m();
        let goal_cell = self.grid.cell_at_index(goal);
        let heuristic = |index: usize| {
            let (x, y) = ((index % width) as i64, (index / width) as i64);
            let (dx, dy) = ((x - goal_cell.x).abs() as f64, (y - goal_cell.y).abs() as f64);
            resolution_m * (dx.max(dy) + (std::f64::consts::SQRT_2 - 1.0) * dx.min(dy))
        };
        let corner_cutting = self.config.allow_corner_cutting;
        let budget = self.config.max_expansions.unwrap_or(u64::MAX);
        let penalty = &self.penalty;
        let search = &mut self.search;
        search.begin();
        search.relax(start, 0.0, u32::MAX);
        search.heap.push(Open {
            f: heuristic(start),
            g: 0.0,
            index: start as u32,
        });
        let mut expansions = 0;
        while let Some(Open { g, index, .. }) = search.heap.pop() {
            let index = index as usize;
            if g > search.g(index) {
                continue;
            }
            if index == goal {
                return Ok((search.trace(goal), g, expansions));
            }
            if expansions >= budget {
                return Err(PlanError::BudgetExhausted { expansions });
            }
            expansions += 1;
            let (x, y) = ((index % width) as i64, (index / width) as i64);
            let passable = |nx: i64, ny: i64| {
                nx >= 0
                    && ny >= 0
                    && nx < width as i64
                    && ny < height
                    && penalty[ny as usize * width + nx as usize] != FORBIDDEN
            };
            for (dx, dy, step) in NEIGHBOURS_8 {
                let (nx, ny) = (x + dx, y + dy);
                if !passable(nx, ny) {
                    continue;
                }
                if dx != 0 && dy != 0 && !corner_cutting && !(passable(x + dx, y) && passable(x, y + dy))
                {
                    continue;
                }
                let n = ny as usize * width + nx as usize;
                let candidate = g + step * resolution_m + f64::from(penalty[n]);
                if candidate < search.g(n) {
                    search.relax(n, candidate, index as u32);
                    search.heap.push(Open {
                        f: candidate + heuristic(n),
                        g: candidate,
                        index: n as u32,
                    });
                }
            }
        }
        // The components said the goal is reachable, so this is only reached if they lied.
        Err(PlanError::Unreachable)
    }

    /// Labels the connected components of the traversable cells under the planner's moves.
    fn label_components(&self) -> Vec<u32> {
        let (width, height) = (self.grid.width(), self.grid.height() as i64);
        let passable = |x: i64, y: i64| {
            x >= 0
                && y >= 0
                && x < width as i64
                && y < height
                && self.penalty[y as usize * width + x as usize] != FORBIDDEN
        };
        // Without corner cutting a diagonal step needs both orthogonal cells, so 4-connectivity
        // gives the same components.
        let moves: &[(i64, i64, f64)] = if self.config.allow_corner_cutting {
            &NEIGHBOURS_8
        } else {
            &NEIGHBOURS_8[..4]
        };
        let mut labels = vec![NO_COMPONENT; self.penalty.len()];
        let mut next_label = NO_COMPONENT;
        let mut stack = Vec::new();
        for seed in 0..labels.len() {
            if labels[seed] != NO_COMPONENT || self.penalty[seed] == FORBIDDEN {
                continue;
            }
            next_label += 1;
            labels[seed] = next_label;
            stack.push(seed);
            while let Some(i) = stack.pop() {
                let (x, y) = ((i % width) as i64, (i / width) as i64);
                for &(dx, dy, _) in moves {
                    let (nx, ny) = (x + dx, y + dy);
                    if passable(nx, ny) {
                        let n = ny as usize * width + nx as usize;
                        if labels[n] == NO_COMPONENT {
                            labels[n] = next_label;
                            stack.push(n);
                        }
                    }
                }
            }
        }
        labels
    }

    /// Greedy string pulling: from each kept waypoint, go straight to the farthest later one
    /// the segment to which is clear.
    fn simplify(&self, waypoints: &[Point2]) -> Vec<Point2> {
        let mut kept = vec![waypoints[0]];
        let mut anchor = 0;
        let mut candidate = 1;
        while candidate < waypoints.len() - 1 {
            if self.segment_is_clear(waypoints[anchor], waypoints[candidate + 1]) {
                candidate += 1;
            } else {
                kept.push(waypoints[candidate]);
                anchor = candidate;
                candidate += 1;
            }
        }
        kept.push(waypoints[waypoints.len() - 1]);
        kept
    }

    /// Whether every point of the segment is farther than the robot radius from every
    /// obstacle centre and lies on traversable cells. Conservative: samples every quarter cell
    /// and bounds the clearance between samples from the cell distances.
    pub fn segment_is_clear(&self, a: Point2, b: Point2) -> bool {
        let resolution_m = self.grid.resolution_m();
        let step_m = resolution_m / 4.0;
        let samples = (a.distance_to(b) / step_m).ceil().max(1.0) as usize;
        (0..=samples).all(|k| {
            let t = k as f64 / samples as f64;
            let p = Point2::new(a.x + t * (b.x - a.x), a.y + t * (b.y - a.y));
            self.traversable_index(p).is_some_and(|i| {
                let center = self.grid.cell_center(self.grid.cell_at_index(i));
                let clearance_m = self.distances.at_index(i) - p.distance_to(center) - step_m / 2.0;
                clearance_m > self.config.robot_radius_m
            })
        })
    }
}

fn cell_penalty(config: &PlannerConfig, log_odds: i8, distance_m: f64) -> f32 {
    if distance_m <= config.robot_radius_m || (!config.allow_unknown && log_odds == LOG_ODDS_UNKNOWN)
    {
        FORBIDDEN
    } else if config.obstacle_penalty && distance_m < config.max_penalty_distance_m {
        (config.max_penalty_distance_m / distance_m.max(config.min_clearance_m)) as f32
    } else {
        0.0
    }
}

/// Per-search arrays, reused across queries: a generation stamp says which entries are current,
/// so nothing is cleared between queries.
#[derive(Debug, Clone)]
struct SearchScratch {
    g: Vec<f64>,
    parent: Vec<u32>,
    stamp: Vec<u32>,
    generation: u32,
    heap: BinaryHeap<Open>,
}

impl SearchScratch {
    fn new(cells: usize) -> Self {
        Self {
            g: vec![f64::INFINITY; cells],
            parent: vec![u32::MAX; cells],
            stamp: vec![0; cells],
            generation: 0,
            heap: BinaryHeap::new(),
        }
    }

    fn begin(&mut self) {
        self.heap.clear();
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            self.stamp.fill(0);
            self.generation = 1;
        }
    }

    fn g(&self, index: usize) -> f64 {
        if self.stamp[index] == self.generation {
            self.g[index]
        } else {
            f64::INFINITY
        }
    }

    fn relax(&mut self, index: usize, g: f64, parent: u32) {
        self.stamp[index] = self.generation;
        self.g[index] = g;
        self.parent[index] = parent;
    }

    fn trace(&self, goal: usize) -> Vec<usize> {
        let mut cells = vec![goal];
        let mut at = goal;
        while self.parent[at] != u32::MAX {
            at = self.parent[at] as usize;
            cells.push(at);
        }
        cells.reverse();
        cells
    }
}

/// An open-list entry: lowest f first, and among equal f the deepest (highest g), which keeps
/// A* from fanning out over plateaus of equal cost.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Open {
    f: f64,
    g: f64,
    index: u32,
}

impl Eq for Open {}

impl Ord for Open {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .f
            .total_cmp(&self.f)
            .then_with(|| self.g.total_cmp(&other.g))
    }
}

impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
