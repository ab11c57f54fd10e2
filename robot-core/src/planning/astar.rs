//! A* over the obstacle distance grid: 8-connected, octile heuristic, an obstacle penalty that
//! keeps paths away from walls, and a connected-components check that rejects unreachable goals
//! in constant time.

use super::distance::{DistanceTransform, ObstacleDistanceGrid};
use super::search::{self, CostGrid, Query, Scratch, FORBIDDEN};
use crate::geometry::Point2;
use crate::grid::{Cell, OccupancyGrid, LOG_ODDS_UNKNOWN};
use crate::robot::RobotGeometry;
use mbot_firmware::bounds::{check, OutOfRange};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Parameters of the planner. The robot's own size is its geometry's, given beside them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// How much farther than the robot's radius paths keep from obstacles, m: room for the
    /// errors of the map, the localisation and the follower. Cells whose centre is as close
    /// as the radius and this margin to an obstacle's centre, or closer, are forbidden.
    pub margin_m: f64,
    /// Below this distance the obstacle penalty stops growing (a little above the clearance).
    pub min_clearance_m: f64,
    /// Cells at least this far from obstacles carry no penalty (10 × the MBot's radius).
    pub max_penalty_distance_m: f64,
    /// Add `max_penalty_distance_m / max(distance, min_clearance_m)` to the cost of entering a
    /// cell closer than `max_penalty_distance_m`. Costs count cell steps (1 or √2), so a
    /// penalty of 2 weighs like two cells of travel; off gives plain shortest paths.
    pub obstacle_penalty: bool,
    /// Plan through unknown cells (log-odds 0).
    pub allow_unknown: bool,
    /// Allow a diagonal step past a forbidden cell beside it (the segment between the two cell
    /// centres still keeps the radius: it passes the corner at √4.5 cells from any obstacle
    /// that leaves both ends free).
    pub allow_corner_cutting: bool,
    /// Drop waypoints where the straight segment that replaces them keeps the clearance.
    pub simplify_path: bool,
    /// Give up after this many node expansions.
    pub max_expansions: Option<u64>,
    /// How obstacle distances are computed.
    pub distance_transform: DistanceTransform,
    /// Which search runs.
    pub search: SearchKernel,
}

/// The search algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SearchKernel {
    /// Jump point search where it is exact (no penalty, no corner cutting), else A*.
    #[default]
    Auto,
    /// Always A*.
    AStar,
}

impl Default for PlannerConfig {
    /// The MBot's own size, no margin.
    fn default() -> Self {
        let robot_radius_m = RobotGeometry::default().radius_m;
        Self {
            margin_m: 0.0,
            min_clearance_m: robot_radius_m * 1.05,
            max_penalty_distance_m: robot_radius_m * 10.0,
            obstacle_penalty: true,
            allow_unknown: true,
            allow_corner_cutting: true,
            simplify_path: false,
            max_expansions: None,
            distance_transform: DistanceTransform::Exact,
            search: SearchKernel::Auto,
        }
    }
}

/// A configuration the planner cannot work with.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("planner config: {0}")]
pub struct PlannerConfigError(#[from] OutOfRange);

impl PlannerConfig {
    /// For `robot` (a radius of 0…1 m; 0 is the grid benchmarks' point): a margin 0…1 m, a
    /// minimum clearance from the robot's radius and the margin to 2 m, a penalty distance
    /// 0.01…10 m and, if bounded, 1…10⁹ expansions.
    pub fn validate(&self, robot: &RobotGeometry) -> Result<(), OutOfRange> {
        check("radius_m", robot.radius_m, 0.0, 1.0).map_err(|e| e.within("robot"))?;
        check("margin_m", self.margin_m, 0.0, 1.0)?;
        check(
            "min_clearance_m",
            self.min_clearance_m,
            self.clearance_m(robot),
            2.0,
        )?;
        check(
            "max_penalty_distance_m",
            self.max_penalty_distance_m,
            0.01,
            10.0,
        )?;
        if let Some(n) = self.max_expansions {
            check("max_expansions", n as f64, 1.0, 1e9)?;
        }
        Ok(())
    }

    /// How far from obstacles `robot` keeps with this margin, m.
    pub fn clearance_m(&self, robot: &RobotGeometry) -> f64 {
        robot.radius_m + self.margin_m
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
    /// The search cost: the length in cells plus the obstacle penalties.
    pub cost: f64,
    /// Nodes expanded.
    pub expansions: u64,
}

/// Component label of forbidden cells.
const NO_COMPONENT: u32 = 0;

/// A* planner for one map and one configuration; the distance grid and the connected
/// components are computed once, in [`Planner::new`].
#[derive(Debug, Clone)]
pub struct Planner {
    config: PlannerConfig,
    /// The robot's radius and the margin, m.
    clearance_m: f64,
    grid: OccupancyGrid,
    distances: ObstacleDistanceGrid,
    costs: CostGrid,
    /// Connected components of the traversable cells, by padded index.
    components: Vec<u32>,
    scratch: Scratch,
}

impl Planner {
    /// Prepares planning for `robot` on `grid`.
    pub fn new(
        grid: &OccupancyGrid,
        robot: &RobotGeometry,
        config: PlannerConfig,
    ) -> Result<Self, PlannerConfigError> {
        config.validate(robot)?;
        let clearance_m = config.clearance_m(robot);
        let distances = ObstacleDistanceGrid::new(grid, config.distance_transform);
        let costs = CostGrid::new(
            grid.width(),
            grid.height(),
            grid.cells()
                .iter()
                .zip(distances.distances_m())
                .map(|(&log_odds, &d)| cell_penalty(&config, clearance_m, log_odds, d)),
        );
        let components = label_components(&costs, config.allow_corner_cutting);
        Ok(Self {
            scratch: Scratch::new(costs.len()),
            config,
            clearance_m,
            grid: grid.clone(),
            distances,
            costs,
            components,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// How far from obstacle centres the robot keeps: its radius and the margin, m.
    pub fn clearance_m(&self) -> f64 {
        self.clearance_m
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

    /// The (unpadded) index of the cell containing `p` when the robot may stand there.
    fn traversable_index(&self, p: Point2) -> Option<usize> {
        self.cell_index(p)
            .filter(|&i| self.costs.passable(self.costs.pad(i)))
    }

    fn cell_index(&self, p: Point2) -> Option<usize> {
        p.is_finite()
            .then(|| self.grid.index(self.grid.cell_of(p)))
            .flatten()
    }

    /// The centre of the traversable cell nearest `p`, no farther than `within_m`, from which
    /// `goal` can be reached: the way out for a robot that stands inside the margin.
    pub fn nearest_exit(&self, p: Point2, goal: Point2, within_m: f64) -> Option<Point2> {
        let goal_component = self
            .traversable_index(goal)
            .map(|i| self.components[self.costs.pad(i)])?;
        let centre = self.cell_index(p).map(|i| self.grid.cell_at_index(i))?;
        let reach = (within_m / self.grid.resolution_m()).ceil() as i64;
        let mut best: Option<(f64, Point2)> = None;
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                let cell = crate::grid::Cell::new(centre.x + dx, centre.y + dy);
                let Some(i) = self.grid.index(cell) else {
                    continue;
                };
                let padded = self.costs.pad(i);
                if !self.costs.passable(padded) || self.components[padded] != goal_component {
                    continue;
                }
                let c = self.grid.cell_center(cell);
                let d = c.distance_to(p);
                if d <= within_m && best.is_none_or(|(b, _)| d < b) {
                    best = Some((d, c));
                }
            }
        }
        best.map(|(_, c)| c)
    }

    /// Plans from `start` to `goal` (map frame, metres).
    pub fn plan(&mut self, start: Point2, goal: Point2) -> Result<Path, PlanError> {
        let start_index = self.cell_index(start).ok_or(PlanError::StartOutsideMap)?;
        let goal_index = self.cell_index(goal).ok_or(PlanError::GoalOutsideMap)?;
        let (start_padded, goal_padded) = (self.costs.pad(start_index), self.costs.pad(goal_index));
        if !self.costs.passable(start_padded) {
            return Err(PlanError::StartInCollision);
        }
        if !self.costs.passable(goal_padded) {
            return Err(PlanError::GoalInCollision);
        }
        if self.components[start_padded] != self.components[goal_padded] {
            return Err(PlanError::Unreachable);
        }
        let query = Query {
            start: start_padded,
            goal: goal_padded,
            corner_cutting: self.config.allow_corner_cutting,
            budget: self.config.max_expansions.unwrap_or(u64::MAX),
        };
        // Jump point search is exact only for uniform costs without corner cutting.
        let jps_exact = !self.config.obstacle_penalty && !self.config.allow_corner_cutting;
        let found = if !jps_exact || self.config.search == SearchKernel::AStar {
            search::astar(&self.costs, &mut self.scratch, &query)?
        } else {
            search::jps(&self.costs, &mut self.scratch, &query)?
        };
        let cells: Vec<Cell> = found
            .cells
            .iter()
            .map(|&i| self.grid.cell_at_index(self.costs.unpad(i)))
            .collect();
        let resolution_m = self.grid.resolution_m();
        let grid_length_m = cells
            .windows(2)
            .map(|w| {
                if w[0].x != w[1].x && w[0].y != w[1].y {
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
                    .map(|&c| self.grid.cell_center(c)),
            );
        }
        waypoints.push(goal);
        if self.config.simplify_path {
            waypoints = self.simplify(&waypoints);
        }
        Ok(Path {
            waypoints,
            grid_length_m,
            cost: found.cost,
            expansions: found.expansions,
        })
    }

    /// Greedy string pulling: from each kept waypoint, go straight to the farthest later one
    /// the segment to which keeps the clearance of the grid path it replaces (less a cell), so
    /// the shortcut does not hug the corners the obstacle penalty steered the path around.
    fn simplify(&self, waypoints: &[Point2]) -> Vec<Point2> {
        let resolution_m = self.grid.resolution_m();
        let clearance: Vec<f64> = waypoints
            .iter()
            .map(|&p| self.clearance_at(p).unwrap_or(0.0))
            .collect();
        let mut kept = vec![waypoints[0]];
        let mut anchor = 0;
        let mut candidate = 1;
        // The least clearance of the grid path from the anchor to the candidate's successor.
        let mut least = clearance[0].min(clearance[1]);
        while candidate < waypoints.len() - 1 {
            least = least.min(clearance[candidate + 1]);
            let wanted = (least - resolution_m).max(self.clearance_m);
            if self.segment_clearance_m(waypoints[anchor], waypoints[candidate + 1]) <= wanted {
                kept.push(waypoints[candidate]);
                anchor = candidate;
                least = clearance[candidate].min(clearance[candidate + 1]);
            }
            candidate += 1;
        }
        kept.push(waypoints[waypoints.len() - 1]);
        kept
    }

    /// Whether every point of the segment is farther than the clearance from every obstacle
    /// centre and lies on traversable cells.
    pub fn segment_is_clear(&self, a: Point2, b: Point2) -> bool {
        self.segment_clearance_m(a, b) > self.clearance_m
    }

    /// A lower bound on the distance from the segment to the nearest obstacle centre; 0 if it
    /// crosses a cell the robot may not enter. Samples every quarter cell and bounds the
    /// clearance between samples from the cell distances.
    fn segment_clearance_m(&self, a: Point2, b: Point2) -> f64 {
        let step_m = self.grid.resolution_m() / 4.0;
        let samples = (a.distance_to(b) / step_m).ceil().max(1.0) as usize;
        let mut least = f64::INFINITY;
        for k in 0..=samples {
            let t = k as f64 / samples as f64;
            let p = Point2::new(a.x + t * (b.x - a.x), a.y + t * (b.y - a.y));
            match self.clearance_at(p) {
                Some(c) => least = least.min(c - step_m / 2.0),
                None => return 0.0,
            }
        }
        least
    }

    /// A lower bound on the distance from `p` to the nearest obstacle centre, if `p` is on a
    /// cell the robot may enter.
    fn clearance_at(&self, p: Point2) -> Option<f64> {
        self.traversable_index(p).map(|i| {
            let center = self.grid.cell_center(self.grid.cell_at_index(i));
            self.distances.at_index(i) * self.config.distance_transform.lower_bound_factor()
                - p.distance_to(center)
        })
    }
}

/// Labels the connected components of the passable cells under the planner's moves.
fn label_components(costs: &CostGrid, corner_cutting: bool) -> Vec<u32> {
    // Without corner cutting a diagonal step needs both orthogonal cells, so 4-connectivity
    // gives the same components.
    let offsets = costs.neighbour_offsets();
    let moves = if corner_cutting {
        &offsets[..]
    } else {
        &offsets[..4]
    };
    let mut labels = vec![NO_COMPONENT; costs.len()];
    let mut next_label = NO_COMPONENT;
    let mut stack = Vec::new();
    for seed in 0..labels.len() {
        if labels[seed] != NO_COMPONENT || !costs.passable(seed) {
            continue;
        }
        next_label += 1;
        labels[seed] = next_label;
        stack.push(seed);
        while let Some(i) = stack.pop() {
            for &(_, _, offset) in moves {
                let n = i.wrapping_add_signed(offset);
                if labels[n] == NO_COMPONENT && costs.passable(n) {
                    labels[n] = next_label;
                    stack.push(n);
                }
            }
        }
    }
    labels
}

/// The entry penalty of a cell; forbidden when its true distance may be within the clearance.
fn cell_penalty(config: &PlannerConfig, clearance_m: f64, log_odds: i8, distance_m: f64) -> f32 {
    let safe_distance_m = distance_m * config.distance_transform.lower_bound_factor();
    if safe_distance_m <= clearance_m || (!config.allow_unknown && log_odds == LOG_ODDS_UNKNOWN) {
        FORBIDDEN
    } else if config.obstacle_penalty && distance_m < config.max_penalty_distance_m {
        // Capped below +∞, which means forbidden.
        ((config.max_penalty_distance_m / distance_m.max(config.min_clearance_m)) as f32)
            .min(f32::MAX)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::course_suite::min_clearance_m;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// A grid drawn as text, top row highest y: `#` occupied, `.` free, `?` unknown.
    fn draw(rows: &[&str], resolution_m: f64) -> OccupancyGrid {
        let height = rows.len();
        let width = rows[0].len();
        let mut cells = Vec::with_capacity(width * height);
        for row in rows.iter().rev() {
            cells.extend(row.bytes().map(|c| match c {
                b'#' => 100,
                b'?' => 0,
                _ => -100,
            }));
        }
        OccupancyGrid::from_cells(width, height, resolution_m, Point2::default(), cells)
            .expect("valid drawing")
    }

    /// A robot of this radius.
    fn robot(radius_m: f64) -> RobotGeometry {
        RobotGeometry {
            radius_m,
            ..RobotGeometry::default()
        }
    }

    /// A point robot.
    fn point() -> RobotGeometry {
        robot(0.0)
    }

    fn point_config() -> PlannerConfig {
        PlannerConfig {
            min_clearance_m: 0.0,
            obstacle_penalty: false,
            ..PlannerConfig::default()
        }
    }

    fn at(x: f64, y: f64) -> Point2 {
        Point2::new(x, y)
    }

    #[test]
    fn path_goes_around_a_lethal_block() {
        let grid = draw(
            &[
                "..........",
                "..........",
                "....##....",
                "....##....",
                "....##....",
                "..........",
            ],
            1.0,
        );
        let mut planner = Planner::new(&grid, &point(), point_config()).expect("config");
        let path = planner.plan(at(1.5, 2.5), at(8.5, 2.5)).expect("path");
        for p in &path.waypoints {
            assert!(!crate::grid::is_occupied(
                grid.get(grid.cell_of(*p)).expect("inside")
            ));
        }
        assert_eq!(path.waypoints[0], at(1.5, 2.5));
        assert_eq!(*path.waypoints.last().expect("goal"), at(8.5, 2.5));
        // Around the block: two rows up (or down) diagonally, three cells straight, two back.
        assert!((path.grid_length_m - (3.0 + 4.0 * std::f64::consts::SQRT_2)).abs() < 1e-9);
    }

    #[test]
    fn each_failure_has_its_reason() {
        let grid = draw(&["....#....", "....#....", "....#...."], 1.0);
        let mut planner = Planner::new(&grid, &point(), point_config()).expect("config");
        assert_eq!(
            planner.plan(at(-0.1, 1.0), at(1.0, 1.0)),
            Err(PlanError::StartOutsideMap)
        );
        assert_eq!(
            planner.plan(at(1.0, 1.0), at(9.0, 1.0)),
            Err(PlanError::GoalOutsideMap)
        );
        assert_eq!(
            planner.plan(at(f64::NAN, 1.0), at(1.0, 1.0)),
            Err(PlanError::StartOutsideMap)
        );
        assert_eq!(
            planner.plan(at(1.0, 1.0), at(1.0, f64::INFINITY)),
            Err(PlanError::GoalOutsideMap)
        );
        assert_eq!(
            planner.plan(at(4.5, 1.0), at(1.0, 1.0)),
            Err(PlanError::StartInCollision)
        );
        assert_eq!(
            planner.plan(at(1.0, 1.0), at(4.5, 1.0)),
            Err(PlanError::GoalInCollision)
        );
        assert_eq!(
            planner.plan(at(1.0, 1.0), at(7.0, 1.0)),
            Err(PlanError::Unreachable)
        );
        assert_eq!(PlanError::Unreachable.code(), "unreachable");
    }

    #[test]
    fn the_nearest_exit_from_inside_the_margin_is_the_closest_cell_with_room() {
        // A wall along x = 0 (0.1 m cells).
        let grid = draw(
            &[
                "#..........",
                "#..........",
                "#..........",
                "#..........",
                "#..........",
                "#..........",
                "#..........",
            ],
            0.1,
        );
        let config = PlannerConfig {
            min_clearance_m: 0.2,
            obstacle_penalty: false,
            ..PlannerConfig::default()
        };
        let planner = Planner::new(&grid, &robot(0.2), config).expect("config");
        let (start, goal) = (at(0.15, 0.35), at(0.95, 0.35));
        assert!(!planner.is_traversable(start));
        let exit = planner.nearest_exit(start, goal, 0.3).expect("an exit");
        assert!(planner.is_traversable(exit), "{exit:?}");
        assert!(
            (exit.y - 0.35).abs() < 1e-9,
            "straight out from the wall: {exit:?}"
        );
        assert!(!planner.is_traversable(at(exit.x - 0.1, exit.y)));
        assert_eq!(planner.nearest_exit(start, goal, 0.05), None, "too far");
        assert_eq!(
            planner.nearest_exit(start, at(0.05, 0.35), 0.3),
            None,
            "goal in the wall"
        );
    }

    #[test]
    fn robot_radius_closes_a_gap_narrower_than_the_robot() {
        // A wall at x = 10 with a one-cell gap at y = 5 (0.1 m cells).
        let mut rows = vec!["..........#.........."; 11];
        rows[5] = "....................."; // the gap row, counted from the top
        let grid = draw(&rows, 0.1);
        let start = at(0.25, 0.55);
        let goal = at(1.85, 0.55);
        let mut point = Planner::new(&grid, &point(), point_config()).expect("config");
        assert!(point.plan(start, goal).is_ok());
        let mut round = Planner::new(
            &grid,
            &robot(0.1),
            PlannerConfig {
                min_clearance_m: 0.1,
                ..point_config()
            },
        )
        .expect("config");
        assert_eq!(round.plan(start, goal), Err(PlanError::Unreachable));
    }

    #[test]
    fn unknown_cells_are_traversable_unless_forbidden() {
        let grid = draw(&["...???...", "...???...", "...???..."], 1.0);
        let (start, goal) = (at(0.5, 1.5), at(8.5, 1.5));
        let mut open = Planner::new(&grid, &point(), point_config()).expect("config");
        assert!(open.plan(start, goal).is_ok());
        let mut closed = Planner::new(
            &grid,
            &point(),
            PlannerConfig {
                allow_unknown: false,
                ..point_config()
            },
        )
        .expect("config");
        assert_eq!(closed.plan(start, goal), Err(PlanError::Unreachable));
        assert_eq!(
            closed.plan(start, at(4.5, 1.5)),
            Err(PlanError::GoalInCollision)
        );
    }

    #[test]
    fn corner_cutting_switch_decides_diagonal_squeezes() {
        let grid = draw(&["#.", ".#"], 1.0);
        let (start, goal) = (at(0.5, 0.5), at(1.5, 1.5));
        let mut cutting = Planner::new(&grid, &point(), point_config()).expect("config");
        assert_eq!(
            cutting.plan(start, goal).expect("diagonal").waypoints.len(),
            2
        );
        let mut strict = Planner::new(
            &grid,
            &point(),
            PlannerConfig {
                allow_corner_cutting: false,
                ..point_config()
            },
        )
        .expect("config");
        assert_eq!(strict.plan(start, goal), Err(PlanError::Unreachable));
    }

    #[test]
    fn obstacle_penalty_pulls_the_path_away_from_walls() {
        let rows = ["####################"; 1]
            .into_iter()
            .chain(["#..................#"; 9])
            .chain(["####################"; 1])
            .collect::<Vec<_>>();
        let grid = draw(&rows, 0.1);
        let (start, goal) = (at(0.25, 0.25), at(1.75, 0.25));
        let config = PlannerConfig {
            min_clearance_m: 0.105,
            max_penalty_distance_m: 1.0,
            ..PlannerConfig::default()
        };
        let mbot = robot(0.1);
        let mut plain = Planner::new(
            &grid,
            &mbot,
            PlannerConfig {
                obstacle_penalty: false,
                ..config.clone()
            },
        )
        .expect("config");
        let mut penalised = Planner::new(&grid, &mbot, config).expect("config");
        let middle_clearance = |path: &Path| {
            let middle = path.waypoints[path.waypoints.len() / 2];
            min_clearance_m(&grid, &[middle, middle], 1.0)
        };
        let near = plain.plan(start, goal).expect("plain");
        let far = penalised.plan(start, goal).expect("penalised");
        assert!(far.grid_length_m > near.grid_length_m);
        assert!(
            middle_clearance(&near) < 0.25,
            "{}",
            middle_clearance(&near)
        );
        assert!(middle_clearance(&far) > 0.45, "{}", middle_clearance(&far));
    }

    #[test]
    fn budget_stops_the_search_with_a_reason() {
        let grid = draw(&[".........."; 10], 1.0);
        let mut planner = Planner::new(
            &grid,
            &point(),
            PlannerConfig {
                max_expansions: Some(3),
                obstacle_penalty: true,
                ..point_config()
            },
        )
        .expect("config");
        assert_eq!(
            planner.plan(at(0.5, 0.5), at(9.5, 9.5)),
            Err(PlanError::BudgetExhausted { expansions: 3 })
        );
    }

    #[test]
    fn bad_config_is_rejected() {
        let mbot = RobotGeometry::default();
        for (robot, config) in [
            (robot(-0.1), PlannerConfig::default()),
            (
                mbot.clone(),
                PlannerConfig {
                    min_clearance_m: 0.05,
                    ..PlannerConfig::default()
                },
            ),
            (
                mbot.clone(),
                PlannerConfig {
                    margin_m: 0.1,
                    ..PlannerConfig::default()
                },
            ),
            (
                mbot,
                PlannerConfig {
                    max_penalty_distance_m: f64::NAN,
                    ..PlannerConfig::default()
                },
            ),
        ] {
            assert!(Planner::new(&draw(&["."], 1.0), &robot, config).is_err());
        }
    }

    #[test]
    fn simplified_paths_are_shorter_and_keep_clearance() {
        let mut rng = StdRng::seed_from_u64(5);
        let mut planned = 0;
        for _ in 0..20 {
            let (w, h) = (60, 60);
            let mut cells = vec![-100i8; w * h];
            for _ in 0..12 {
                let (x, y) = (rng.random_range(0..w - 8), rng.random_range(0..h - 8));
                for dy in 0..rng.random_range(1..8) {
                    for dx in 0..rng.random_range(1..8) {
                        cells[(y + dy) * w + x + dx] = 100;
                    }
                }
            }
            let grid =
                OccupancyGrid::from_cells(w, h, 0.05, Point2::default(), cells).expect("grid");
            let config = PlannerConfig {
                simplify_path: true,
                ..PlannerConfig::default()
            };
            let mbot = RobotGeometry::default();
            let mut simple = Planner::new(&grid, &mbot, config).expect("config");
            let mut dense = Planner::new(&grid, &mbot, PlannerConfig::default()).expect("config");
            let (a, b) = (at(0.26, 0.27), at(2.73, 2.71));
            let (Ok(s), Ok(d)) = (simple.plan(a, b), dense.plan(a, b)) else {
                continue;
            };
            planned += 1;
            assert!(
                s.waypoints.len() * 4 < d.waypoints.len(),
                "{} vs {}",
                s.waypoints.len(),
                d.waypoints.len()
            );
            assert_eq!((s.waypoints[0], s.waypoints.last()), (a, Some(&b)));
            for segment in s.waypoints.windows(2) {
                assert!(min_clearance_m(&grid, segment, 1.0) > 0.1);
            }
        }
        assert!(planned >= 10, "only {planned} of 20 random maps had a path");
    }

    #[test]
    fn simplified_paths_round_a_wall_end_as_wide_as_the_grid_path() {
        // A wall from the bottom edge to y = 2 m: the way from its left to its right goes round
        // its end, where the obstacle penalty keeps the grid path well clear.
        let (w, h) = (60, 60);
        let mut cells = vec![-100i8; w * h];
        for y in 0..40 {
            cells[y * w + 30] = 100;
        }
        let grid = OccupancyGrid::from_cells(w, h, 0.05, Point2::default(), cells).expect("grid");
        let (a, b) = (at(0.5, 0.5), at(2.5, 0.5));
        let mbot = RobotGeometry::default();
        let dense = Planner::new(&grid, &mbot, PlannerConfig::default())
            .expect("config")
            .plan(a, b)
            .expect("path");
        let simple = Planner::new(
            &grid,
            &mbot,
            PlannerConfig {
                simplify_path: true,
                ..PlannerConfig::default()
            },
        )
        .expect("config")
        .plan(a, b)
        .expect("path");
        let (dense_m, simple_m) = (
            min_clearance_m(&grid, &dense.waypoints, 1.0),
            min_clearance_m(&grid, &simple.waypoints, 1.0),
        );
        assert!(
            dense_m > 0.2,
            "the grid path passes {dense_m} m from the wall"
        );
        assert!(
            simple_m >= dense_m - 0.05,
            "{simple_m} m against {dense_m} m"
        );
        assert!(
            simple.waypoints.len() * 4 < dense.waypoints.len(),
            "{} of {} waypoints",
            simple.waypoints.len(),
            dense.waypoints.len()
        );
    }

    #[test]
    fn jump_point_search_matches_astar_on_random_grids() {
        let mut rng = StdRng::seed_from_u64(17);
        for _ in 0..40 {
            let (w, h) = (rng.random_range(2..50), rng.random_range(2..50));
            let density = rng.random_range(0.0..0.4);
            let cells = (0..w * h)
                .map(|_| if rng.random_bool(density) { 100 } else { -100 })
                .collect();
            let grid =
                OccupancyGrid::from_cells(w, h, 1.0, Point2::default(), cells).expect("grid");
            let strict = PlannerConfig {
                allow_corner_cutting: false,
                ..point_config()
            };
            let mut jps = Planner::new(&grid, &point(), strict.clone()).expect("config");
            let mut astar = Planner::new(
                &grid,
                &point(),
                PlannerConfig {
                    search: SearchKernel::AStar,
                    ..strict
                },
            )
            .expect("config");
            for _ in 0..20 {
                let a = at(
                    rng.random_range(0.0..w as f64),
                    rng.random_range(0.0..h as f64),
                );
                let b = at(
                    rng.random_range(0.0..w as f64),
                    rng.random_range(0.0..h as f64),
                );
                match (jps.plan(a, b), astar.plan(a, b)) {
                    (Ok(j), Ok(x)) => {
                        assert!((j.grid_length_m - x.grid_length_m).abs() < 1e-9);
                        let inner = &j.waypoints[1..j.waypoints.len() - 1];
                        for pair in inner.windows(2) {
                            assert!(pair[0].distance_to(pair[1]) < 1.5, "JPS path must be dense");
                        }
                    }
                    (j, x) => assert_eq!(j.err(), x.err()),
                }
            }
        }
    }
}
