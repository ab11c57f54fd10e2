//! The course's A* test suite: its `*_poses.txt` cases and the judgement of its `astar_test`.

use crate::geometry::Point2;
use crate::grid::{is_occupied, Cell, OccupancyGrid};
use thiserror::Error;

/// The robot radius the course's `astar_test` judges paths with, metres.
pub const COURSE_ROBOT_RADIUS_M: f64 = 0.1;

/// One planning query of the suite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SuiteCase {
    /// Where the robot starts, map frame.
    pub start: Point2,
    /// Where it should go.
    pub goal: Point2,
    /// Whether a valid path exists.
    pub should_exist: bool,
}

/// A poses file that could not be read.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("line {line}: {message}")]
pub struct PosesParseError {
    /// 1-based line number.
    pub line: usize,
    /// What was wrong.
    pub message: String,
}

/// Reads a `*_poses.txt`: a count N, then N lines `start_x start_y goal_x goal_y should_exist`.
pub fn parse_poses(text: &str) -> Result<Vec<SuiteCase>, PosesParseError> {
    let err = |line: usize, message: String| PosesParseError { line, message };
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty());
    let (line, count) = lines.next().ok_or(err(1, "empty file".into()))?;
    let count: usize = count
        .parse()
        .map_err(|_| err(line, format!("`{count}` is not a case count")))?;
    let mut cases = Vec::with_capacity(count.min(1 << 16));
    for (line, text) in lines.by_ref().take(count) {
        let fields: Vec<&str> = text.split_whitespace().collect();
        if fields.len() != 5 {
            return Err(err(
                line,
                format!(
                    "{} fields, expected `start_x start_y goal_x goal_y should_exist`",
                    fields.len()
                ),
            ));
        }
        let mut numbers = [0.0; 4];
        for (value, field) in numbers.iter_mut().zip(&fields) {
            *value = field
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| err(line, format!("`{field}` is not a finite number")))?;
        }
        let should_exist = match fields[4] {
            "0" => false,
            "1" => true,
            other => return Err(err(line, format!("should_exist is `{other}`, not 0 or 1"))),
        };
        cases.push(SuiteCase {
            start: Point2::new(numbers[0], numbers[1]),
            goal: Point2::new(numbers[2], numbers[3]),
            should_exist,
        });
    }
    if cases.len() != count {
        return Err(err(
            text.lines().count().max(1),
            format!(
                "file ends after {} of the {count} cases announced on line 1",
                cases.len()
            ),
        ));
    }
    if let Some((line, _)) = lines.next() {
        return Err(err(line, format!("more than the {count} cases announced")));
    }
    Ok(cases)
}

/// What `astar_test` concludes about one returned path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Verdict {
    /// More than one pose, the last in the goal's cell.
    pub found: bool,
    /// No waypoint within the robot radius of an occupied cell.
    pub valid: bool,
}

impl Verdict {
    /// Whether the case passes: "found and valid" equals `should_exist`.
    pub fn passes(&self, case: &SuiteCase) -> bool {
        (self.found && self.valid) == case.should_exist
    }
}

/// Judges a path (empty when the planner returned none) as the course's `astar_test` does.
pub fn judge(grid: &OccupancyGrid, goal: Point2, path: &[Point2], robot_radius_m: f64) -> Verdict {
    let finite = path.iter().all(|p| p.is_finite());
    let found = finite
        && path.len() > 1
        && path.last().map(|&p| grid.cell_of(p)) == Some(grid.cell_of(goal));
    let valid = path.len() > 1
        && path
            .iter()
            .all(|&p| is_safe_cell(grid, grid.cell_of(p), robot_radius_m));
    Verdict { found, valid }
}

/// The course's `is_safe_cell`: no occupied cell within the radius (cells outside the grid
/// read as unknown).
pub fn is_safe_cell(grid: &OccupancyGrid, cell: Cell, robot_radius_m: f64) -> bool {
    let reach = (robot_radius_m / grid.resolution_m()).ceil() as i64;
    for dy in -reach..=reach {
        for dx in -reach..=reach {
            if ((dx * dx + dy * dy) as f64).sqrt() * grid.resolution_m() > robot_radius_m {
                continue;
            }
            if grid
                .get(Cell::new(
                    cell.x.saturating_add(dx),
                    cell.y.saturating_add(dy),
                ))
                .is_some_and(is_occupied)
            {
                return false;
            }
        }
    }
    true
}

/// The smallest distance from any point of the polyline to the centre of an occupied cell,
/// capped at `reach_m` (an exact, brute-force reference for the planner's own check).
pub fn min_clearance_m(grid: &OccupancyGrid, path: &[Point2], reach_m: f64) -> f64 {
    let resolution_m = grid.resolution_m();
    let margin = (reach_m / resolution_m).ceil() as i64 + 1;
    let mut clearance = reach_m;
    // The box around each segment, clamped to the grid (nothing outside it is occupied).
    let clamp = |v: i64, size: usize| v.clamp(0, size as i64 - 1);
    for segment in path.windows(2) {
        let (a, b) = (segment[0], segment[1]);
        let (ca, cb) = (grid.cell_of(a), grid.cell_of(b));
        let (w, h) = (grid.width(), grid.height());
        let (x0, x1) = (
            clamp(ca.x.min(cb.x).saturating_sub(margin), w),
            clamp(ca.x.max(cb.x).saturating_add(margin), w),
        );
        let (y0, y1) = (
            clamp(ca.y.min(cb.y).saturating_sub(margin), h),
            clamp(ca.y.max(cb.y).saturating_add(margin), h),
        );
        for y in y0..=y1 {
            for x in x0..=x1 {
                let cell = Cell::new(x, y);
                if grid.get(cell).is_some_and(is_occupied) {
                    clearance = clearance.min(point_segment_distance(grid.cell_center(cell), a, b));
                }
            }
        }
    }
    clearance
}

fn point_segment_distance(p: Point2, a: Point2, b: Point2) -> f64 {
    let (abx, aby) = (b.x - a.x, b.y - a.y);
    let length2 = abx * abx + aby * aby;
    let t = if length2 > 0.0 {
        (((p.x - a.x) * abx + (p.y - a.y) * aby) / length2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    p.distance_to(Point2::new(a.x + t * abx, a.y + t * aby))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_file_parses_with_or_without_final_newline() {
        let cases = parse_poses("2\n0 0 0 1 1\n-0.5 2 3 -4 0").expect("valid");
        assert_eq!(cases.len(), 2);
        assert_eq!(cases[1].start, Point2::new(-0.5, 2.0));
        assert!(cases[0].should_exist && !cases[1].should_exist);
    }

    #[test]
    fn malformed_poses_name_the_line() {
        let line = |t: &str| parse_poses(t).expect_err("malformed").line;
        assert_eq!(line(""), 1);
        assert_eq!(line("x\n"), 1);
        assert_eq!(line("2\n0 0 0 1 1\n0 0 1\n"), 3);
        assert_eq!(line("1\n0 0 nan 1 1\n"), 2);
        assert_eq!(line("1\n0 0 0 1 2\n"), 2);
        assert_eq!(line("3\n0 0 0 1 1\n"), 2);
        assert_eq!(line("1\n0 0 0 1 1\n0 0 0 1 1\n"), 3);
    }

    #[test]
    fn clearance_is_measured_to_the_nearest_point_of_each_segment() {
        let mut grid = OccupancyGrid::new(20, 20, 0.05, Point2::default()).expect("grid");
        grid.set(Cell::new(10, 10), 100);
        let centre = grid.cell_center(Cell::new(10, 10));
        let path = [Point2::new(0.1, 0.7), Point2::new(0.9, 0.7)];
        let expected = 0.7 - centre.y;
        assert!((min_clearance_m(&grid, &path, 1.0) - expected).abs() < 1e-12);
        assert_eq!(min_clearance_m(&grid, &path, 0.1), 0.1);
    }

    #[test]
    fn judge_rejects_waypoints_near_obstacles_and_misplaced_ends() {
        let mut grid = OccupancyGrid::new(20, 20, 0.05, Point2::default()).expect("grid");
        grid.set(Cell::new(10, 10), 100);
        let goal = Point2::new(0.9, 0.1);
        let far = [Point2::new(0.1, 0.1), Point2::new(0.9, 0.1)];
        assert_eq!(
            judge(&grid, goal, &far, 0.1),
            Verdict {
                found: true,
                valid: true
            }
        );
        // (0.625, 0.525) is cell (12, 10): two cells from the obstacle, within 0.1 m.
        let near = [Point2::new(0.1, 0.1), Point2::new(0.625, 0.525), goal];
        assert!(!judge(&grid, goal, &near, 0.1).valid);
        let nan = [Point2::new(f64::NAN, 0.1), Point2::new(f64::NAN, f64::NAN)];
        assert!(!judge(&grid, Point2::new(0.01, 0.01), &nan, 0.1).found);
        let far = [Point2::new(-1e6, 0.1), Point2::new(1e6, 0.1)];
        // A segment across the whole plane, 0.425 m below the obstacle's centre.
        assert!((min_clearance_m(&grid, &far, 1.0) - 0.425).abs() < 1e-9);
        let short = [Point2::new(0.9, 0.1)];
        assert!(!judge(&grid, goal, &short, 0.1).found);
        let wrong_end = [Point2::new(0.1, 0.1), Point2::new(0.8, 0.1)];
        assert!(!judge(&grid, goal, &wrong_end, 0.1).found);
    }
}
