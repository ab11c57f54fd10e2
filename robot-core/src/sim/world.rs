//! The simulated world: wall segments or an occupancy grid, with the two queries the simulator
//! needs — how far a lidar ray travels, and whether the robot's disc touches an obstacle.

use crate::geometry::{distance_to_segment, Point2, Pose2};
use crate::grid::{is_occupied, Cell, OccupancyGrid};
use thiserror::Error;

/// A wall: a line segment in the map frame, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// One end.
    pub a: Point2,
    /// The other end.
    pub b: Point2,
}

impl Segment {
    /// Distance from `p` to the nearest point of the segment.
    pub fn distance_to(&self, p: Point2) -> f64 {
        distance_to_segment(p, self.a, self.b)
    }

    /// Distance along the ray from `o` in unit direction `(cx, sy)` to the segment, if it hits.
    fn ray_hit(&self, o: Point2, c: f64, s: f64) -> Option<f64> {
        let (ex, ey) = (self.b.x - self.a.x, self.b.y - self.a.y);
        let denom = c * ey - s * ex;
        if denom.abs() < 1e-12 {
            return None;
        }
        let (wx, wy) = (self.a.x - o.x, self.a.y - o.y);
        let t = (wx * ey - wy * ex) / denom;
        let u = (wx * s - wy * c) / denom;
        (t >= 0.0 && (0.0..=1.0).contains(&u)).then_some(t)
    }
}

/// What the robot drives in.
#[derive(Debug, Clone)]
pub enum World {
    /// Walls as segments (the built-in worlds).
    Walls(Vec<Segment>),
    /// Occupied cells of a grid are solid.
    Grid(OccupancyGrid),
}

/// A world file: walls plus where the robot starts.
#[derive(Debug, Clone)]
pub struct WorldFile {
    /// The world.
    pub world: World,
    /// The robot's start pose.
    pub start: Pose2,
}

/// Why a world file could not be read.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum WorldError {
    /// A line is not `wall x0 y0 x1 y1` or `start x y theta` with finite numbers.
    #[error("line {line}: {message}")]
    Syntax {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The file has no walls, or no start line.
    #[error("{0}")]
    Incomplete(&'static str),
}

impl WorldFile {
    /// Parses the `.world` text format: `#` comments, `start x y theta` once, and one
    /// `wall x0 y0 x1 y1` per wall, metres and radians.
    pub fn parse(text: &str) -> Result<Self, WorldError> {
        let mut walls = Vec::new();
        let mut start = None;
        for (i, raw) in text.lines().enumerate() {
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let err = |message: String| WorldError::Syntax {
                line: i + 1,
                message,
            };
            let mut words = line.split_whitespace();
            let keyword = words.next().unwrap_or("");
            let numbers = words
                .map(|w| {
                    w.parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| err(format!("'{w}' is not a finite number")))
                })
                .collect::<Result<Vec<_>, _>>()?;
            match (keyword, numbers.as_slice()) {
                ("wall", &[x0, y0, x1, y1]) => walls.push(Segment {
                    a: Point2::new(x0, y0),
                    b: Point2::new(x1, y1),
                }),
                ("start", &[x, y, theta]) if start.is_none() => {
                    start = Some(Pose2::new(x, y, theta))
                }
                ("start", &[_, _, _]) => return Err(err("a second start line".into())),
                ("wall" | "start", _) => {
                    return Err(err(format!("wrong number of values for '{keyword}'")))
                }
                _ => return Err(err(format!("unknown keyword '{keyword}'"))),
            }
        }
        if walls.is_empty() {
            return Err(WorldError::Incomplete("the world has no walls"));
        }
        let start = start.ok_or(WorldError::Incomplete("the world has no start line"))?;
        Ok(WorldFile {
            world: World::Walls(walls),
            start,
        })
    }
}

impl World {
    /// Distance from `origin` along `angle_rad` to the first obstacle, if one is within `max_m`.
    pub fn ray_distance(&self, origin: Point2, angle_rad: f64, max_m: f64) -> Option<f64> {
        let (s, c) = angle_rad.sin_cos();
        match self {
            World::Walls(walls) => walls
                .iter()
                .filter_map(|w| w.ray_hit(origin, c, s))
                .filter(|t| *t <= max_m)
                .min_by(f64::total_cmp),
            World::Grid(grid) => grid_ray(grid, origin, c, s, max_m),
        }
    }

    /// Whether a disc of `radius_m` at `p` overlaps an obstacle.
    pub fn disc_collides(&self, p: Point2, radius_m: f64) -> bool {
        match self {
            World::Walls(walls) => walls.iter().any(|w| w.distance_to(p) < radius_m),
            World::Grid(grid) => {
                let res = grid.resolution_m();
                let c = grid.cell_of(p);
                let r = (radius_m / res).ceil() as i64 + 1;
                (-r..=r).any(|dy| {
                    (-r..=r).any(|dx| {
                        let cell = Cell::new(c.x + dx, c.y + dy);
                        grid.get(cell).is_some_and(is_occupied) && {
                            // Nearest point of the cell's square to p.
                            let o = grid.origin();
                            let (x0, y0) = (o.x + cell.x as f64 * res, o.y + cell.y as f64 * res);
                            let nx = p.x.clamp(x0, x0 + res);
                            let ny = p.y.clamp(y0, y0 + res);
                            p.distance_to(Point2::new(nx, ny)) < radius_m
                        }
                    })
                })
            }
        }
    }

    /// The world as a grid of `resolution_m` cells: walls occupied, everything else free. The
    /// ground truth that maps and coverage are measured against.
    pub fn rasterize(&self, resolution_m: f64) -> Result<OccupancyGrid, crate::grid::GridError> {
        if let World::Grid(grid) = self {
            return Ok(grid.clone());
        }
        let (lo, hi) = self.bounds();
        let margin = 2.0 * resolution_m;
        let mut grid = OccupancyGrid::around([lo, hi], margin, resolution_m)?;
        grid.cells_mut().fill(-100);
        if let World::Walls(walls) = self {
            for w in walls {
                let len = w.a.distance_to(w.b);
                let n = (len / (resolution_m / 4.0)).ceil().max(1.0) as usize;
                for k in 0..=n {
                    let t = k as f64 / n as f64;
                    let p = Point2::new(w.a.x + t * (w.b.x - w.a.x), w.a.y + t * (w.b.y - w.a.y));
                    grid.set(grid.cell_of(p), 100);
                }
            }
        }
        Ok(grid)
    }

    /// The world's bounding box: (min, max) corners.
    pub fn bounds(&self) -> (Point2, Point2) {
        match self {
            World::Walls(walls) => {
                let mut lo = Point2::new(f64::INFINITY, f64::INFINITY);
                let mut hi = Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
                for p in walls.iter().flat_map(|w| [w.a, w.b]) {
                    lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
                    hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
                }
                (lo, hi)
            }
            World::Grid(grid) => {
                let o = grid.origin();
                let res = grid.resolution_m();
                (
                    o,
                    Point2::new(
                        o.x + grid.width() as f64 * res,
                        o.y + grid.height() as f64 * res,
                    ),
                )
            }
        }
    }
}

/// Amanatides–Woo traversal from `o` until an occupied cell or `max_m`.
fn grid_ray(grid: &OccupancyGrid, o: Point2, c: f64, s: f64, max_m: f64) -> Option<f64> {
    let res = grid.resolution_m();
    let origin = grid.origin();
    let (fx, fy) = ((o.x - origin.x) / res, (o.y - origin.y) / res);
    let mut cell = grid.cell_of(o);
    let step_x: i64 = if c > 0.0 { 1 } else { -1 };
    let step_y: i64 = if s > 0.0 { 1 } else { -1 };
    let t_delta_x = if c != 0.0 {
        res / c.abs()
    } else {
        f64::INFINITY
    };
    let t_delta_y = if s != 0.0 {
        res / s.abs()
    } else {
        f64::INFINITY
    };
    let next_x = if c > 0.0 {
        fx.floor() + 1.0 - fx
    } else {
        fx - fx.floor()
    };
    let next_y = if s > 0.0 {
        fy.floor() + 1.0 - fy
    } else {
        fy - fy.floor()
    };
    let mut t_max_x = if c != 0.0 {
        next_x * t_delta_x
    } else {
        f64::INFINITY
    };
    let mut t_max_y = if s != 0.0 {
        next_y * t_delta_y
    } else {
        f64::INFINITY
    };
    let mut t = 0.0;
    while t <= max_m {
        match grid.get(cell) {
            Some(v) if is_occupied(v) => return Some(t),
            Some(_) => {}
            // Left the grid: nothing more to hit.
            None if t > 0.0 => return None,
            None => {}
        }
        if t_max_x < t_max_y {
            t = t_max_x;
            t_max_x += t_delta_x;
            cell.x += step_x;
        } else {
            t = t_max_y;
            t_max_y += t_delta_y;
            cell.y += step_y;
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    const SQUARE: &str =
        "# a 2 m box\nstart 1 1 0\nwall 0 0 2 0\nwall 2 0 2 2\nwall 2 2 0 2\nwall 0 2 0 0\n";

    #[test]
    fn rays_inside_a_box_hit_its_walls_at_the_right_distance() {
        let w = WorldFile::parse(SQUARE).expect("valid");
        assert_eq!(w.start, Pose2::new(1.0, 1.0, 0.0));
        let d = |a: f64| w.world.ray_distance(Point2::new(0.5, 1.0), a, 12.0);
        assert!((d(0.0).unwrap_or(0.0) - 1.5).abs() < 1e-9);
        assert!((d(std::f64::consts::PI).unwrap_or(0.0) - 0.5).abs() < 1e-9);
        let diag = d(std::f64::consts::FRAC_PI_4).unwrap_or(0.0);
        assert!((diag - 2f64.sqrt()).abs() < 1e-9, "{diag}");
        assert_eq!(w.world.ray_distance(Point2::new(0.5, 1.0), 0.0, 1.0), None);
    }

    #[test]
    fn grid_rays_agree_with_wall_rays_to_a_cell() {
        let mut grid = OccupancyGrid::new(40, 40, 0.05, Point2::new(0.0, 0.0)).expect("grid");
        for i in 0..40 {
            for cell in [
                Cell::new(i, 0),
                Cell::new(i, 39),
                Cell::new(0, i),
                Cell::new(39, i),
            ] {
                grid.set(cell, 100);
            }
        }
        let walls = WorldFile::parse(SQUARE).expect("valid").world;
        let g = World::Grid(grid);
        for k in 0..64 {
            let a = k as f64 * std::f64::consts::TAU / 64.0;
            let o = Point2::new(0.7, 1.1);
            let dw = walls.ray_distance(o, a, 12.0).unwrap_or(0.0);
            let dg = g.ray_distance(o, a, 12.0).unwrap_or(0.0);
            // The grid's walls are one cell thick, inside the box: the grid ray stops at the
            // first border cell, no later than the wall.
            let (x, y) = (o.x + dg * a.cos(), o.y + dg * a.sin());
            let in_border = |v: f64| v <= 0.05 + 1e-9 || v >= 1.95 - 1e-9;
            assert!(
                dg <= dw + 1e-9 && (in_border(x) || in_border(y)),
                "{a}: {dw} {dg}"
            );
        }
    }

    #[test]
    fn the_disc_collides_only_when_it_reaches_a_wall() {
        let w = WorldFile::parse(SQUARE).expect("valid").world;
        assert!(!w.disc_collides(Point2::new(1.0, 1.0), 0.1));
        assert!(w.disc_collides(Point2::new(0.05, 1.0), 0.1));
        assert!(!w.disc_collides(Point2::new(0.11, 1.0), 0.1));
    }

    #[test]
    fn malformed_world_files_name_the_line() {
        for (text, line) in [
            ("start 0 0 0\nwall 0 0 1\n", 2),
            ("start 0 0 0\nwall 0 0 1 nan\n", 2),
            ("door 1 2 3 4\n", 1),
            ("start 0 0 0\nstart 1 1 1\n", 2),
        ] {
            match WorldFile::parse(text) {
                Err(WorldError::Syntax { line: l, .. }) => assert_eq!(l, line, "{text}"),
                other => panic!("{text}: {other:?}"),
            }
        }
        assert!(matches!(
            WorldFile::parse("start 0 0 0"),
            Err(WorldError::Incomplete(_))
        ));
        assert!(matches!(
            WorldFile::parse("wall 0 0 1 1"),
            Err(WorldError::Incomplete(_))
        ));
    }
}
