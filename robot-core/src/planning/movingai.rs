//! The Moving AI grid benchmark (Sturtevant 2012): `.map` grids and `.scen` scenarios.

use super::PlannerConfig;
use crate::geometry::Point2;
use crate::grid::{Cell, OccupancyGrid, LOG_ODDS_FREE_MIN, LOG_ODDS_OCCUPIED_MAX};
use crate::robot::RobotGeometry;
use thiserror::Error;

/// A Moving AI file that could not be read.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("line {line}: {message}")]
pub struct MovingAiParseError {
    /// 1-based line number.
    pub line: usize,
    /// What was wrong.
    pub message: String,
}

fn err(line: usize, message: impl Into<String>) -> MovingAiParseError {
    MovingAiParseError {
        line,
        message: message.into(),
    }
}

/// Reads a Moving AI map as an occupancy grid of 1 m cells: passable terrain (`.`, `G`, `S`)
/// free, the rest occupied; the file's top row becomes the highest y.
pub fn parse_map(text: &str) -> Result<OccupancyGrid, MovingAiParseError> {
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim_end()));
    let mut last_line = 0;
    let mut header = |key: &str| -> Result<(usize, &str), MovingAiParseError> {
        let (line, text) = lines
            .next()
            .ok_or_else(|| err(last_line + 1, format!("missing `{key}` line")))?;
        last_line = line;
        let mut fields = text.split_whitespace();
        if fields.next() != Some(key) {
            return Err(err(line, format!("expected `{key}`")));
        }
        Ok((line, fields.next().unwrap_or("")))
    };
    let size = |(line, value): (usize, &str)| {
        value
            .parse::<usize>()
            .map_err(|_| err(line, format!("`{value}` is not a size")))
    };
    header("type")?;
    let height_field = header("height")?;
    let height = size(height_field)?;
    let width = size(header("width")?)?;
    header("map")?;
    let mut grid = OccupancyGrid::new(width, height, 1.0, Point2::default())
        .map_err(|e| err(height_field.0, e.to_string()))?;
    for row in 0..height {
        let (line, text) = lines
            .next()
            .ok_or_else(|| err(row + 5, format!("file ends after {row} of {height} rows")))?;
        if text.len() != width {
            return Err(err(
                line,
                format!("row has {} cells, expected {width}", text.len()),
            ));
        }
        for (x, c) in text.bytes().enumerate() {
            let value = if matches!(c, b'.' | b'G' | b'S') {
                LOG_ODDS_FREE_MIN
            } else {
                LOG_ODDS_OCCUPIED_MAX
            };
            grid.set(Cell::new(x as i64, (height - 1 - row) as i64), value);
        }
    }
    Ok(grid)
}

/// The benchmark's agent: a point, which any free cell holds.
pub fn benchmark_robot() -> RobotGeometry {
    RobotGeometry {
        radius_m: 0.0,
        ..RobotGeometry::default()
    }
}

/// The benchmark's rules for the planner: exact shortest paths for [`benchmark_robot`], no
/// corner cutting.
pub fn benchmark_config() -> PlannerConfig {
    PlannerConfig {
        min_clearance_m: 0.0,
        obstacle_penalty: false,
        allow_corner_cutting: false,
        ..PlannerConfig::default()
    }
}

/// One scenario: a query with its optimal length (8-connected, √2 diagonals, no corner
/// cutting).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scenario {
    /// Difficulty bucket.
    pub bucket: u32,
    /// Start column and row, (0, 0) top-left.
    pub start: (u32, u32),
    /// Goal column and row.
    pub goal: (u32, u32),
    /// The optimal path length, cells.
    pub optimal_length: f64,
}

impl Scenario {
    /// The start as a point of the grid of [`parse_map`] (the centre of its cell).
    pub fn start_point(&self, grid: &OccupancyGrid) -> Point2 {
        to_point(grid, self.start)
    }

    /// The goal as a point of the grid of [`parse_map`].
    pub fn goal_point(&self, grid: &OccupancyGrid) -> Point2 {
        to_point(grid, self.goal)
    }
}

fn to_point(grid: &OccupancyGrid, (x, y): (u32, u32)) -> Point2 {
    grid.cell_center(Cell::new(
        i64::from(x),
        grid.height() as i64 - 1 - i64::from(y),
    ))
}

/// Reads a `.scen` file (version 1) for `grid`: the map size each scenario names must be the
/// grid's, and its cells inside it.
pub fn parse_scenarios(
    text: &str,
    grid: &OccupancyGrid,
) -> Result<Vec<Scenario>, MovingAiParseError> {
    let mut scenarios = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        if line.trim().is_empty() || (line_no == 1 && line.starts_with("version")) {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() != 9 {
            return Err(err(line_no, format!("{} fields, expected 9", fields.len())));
        }
        let int = |k: usize| {
            fields[k]
                .parse::<u32>()
                .map_err(|_| err(line_no, format!("`{}` is not a whole number", fields[k])))
        };
        let optimal_length = fields[8]
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && *v >= 0.0)
            .ok_or_else(|| err(line_no, format!("`{}` is not a length", fields[8])))?;
        let (width, height) = (int(2)?, int(3)?);
        if (width as usize, height as usize) != (grid.width(), grid.height()) {
            return Err(err(
                line_no,
                format!(
                    "scenario is for a {width}×{height} map, this one is {}×{}",
                    grid.width(),
                    grid.height()
                ),
            ));
        }
        let (start, goal) = ((int(4)?, int(5)?), (int(6)?, int(7)?));
        if [start, goal]
            .iter()
            .any(|&(x, y)| x >= width || y >= height)
        {
            return Err(err(line_no, "start or goal outside the map"));
        }
        scenarios.push(Scenario {
            bucket: int(0)?,
            start,
            goal,
            optimal_length,
        });
    }
    Ok(scenarios)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_rows_flip_so_the_top_row_is_highest_y() {
        let grid = parse_map("type octile\nheight 2\nwidth 3\nmap\n.@T\nGS.\n").expect("valid");
        assert_eq!(grid.cells(), &[-127, -127, -127, -127, 127, 127]);
        let scen = Scenario {
            bucket: 0,
            start: (1, 0),
            goal: (0, 1),
            optimal_length: 1.0,
        };
        assert_eq!(scen.start_point(&grid), Point2::new(1.5, 1.5));
        assert_eq!(scen.goal_point(&grid), Point2::new(0.5, 0.5));
    }

    #[test]
    fn malformed_files_name_the_line() {
        let line = |t: &str| parse_map(t).expect_err("malformed").line;
        assert_eq!(line("type octile\nheight x\n"), 2);
        assert_eq!(line("type octile\nheight 2\nwidth 2\nmap\n..\n.\n"), 6);
        assert_eq!(line("type octile\nheight 2\nwidth 2\nmap\n..\n"), 6);
        assert_eq!(line("type octile\n"), 2);
        assert_eq!(line("type octile\nheight 2\nwidth x\n"), 3);
        assert_eq!(line("type octile\nheight 2\nwidth 2\nmapfoo\n"), 4);
        let grid = parse_map("type octile\nheight 4\nwidth 4\nmap\n....\n....\n....\n....\n")
            .expect("valid");
        let scen = |t: &str| parse_scenarios(t, &grid).expect_err("malformed").line;
        assert_eq!(scen("version 1\n0 m 4 4 1 1 2 2 x\n"), 2);
        assert_eq!(scen("version 1\n0 m 4 4 1 1 2 -2 1.4 0\n"), 2);
        assert_eq!(scen("0 m 4 4 1 1 2 -2 1.4\n"), 1);
        assert_eq!(scen("version 1\n0 m 5 4 1 1 2 2 1.4\n"), 2);
        assert_eq!(scen("version 1\n0 m 4 4 1 1 4 2 1.4\n"), 2);
        assert_eq!(
            parse_scenarios("version 1\n0 m 4 4 1 1 2 2 1.41421\n", &grid).map(|s| s.len()),
            Ok(1)
        );
    }
}
