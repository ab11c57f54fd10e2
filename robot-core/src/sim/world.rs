//! The simulated world: wall segments or an occupancy grid, with the two queries the simulator
//! needs — how far a lidar ray travels, and whether the robot's disc touches an obstacle — and
//! the warehouse's crates and cones, which the camera sees.
//!
//! The `.world` text format, one item a line, metres and radians, `#` starts a comment:
//!
//! - `start x y theta` — the robot's start pose, exactly once.
//! - `wall x0 y0 x1 y1` — a wall from one end to the other; at least one.
//! - `crate x y heading_rad size_m tag_size_m id_a id_b red|green` — a cube crate of edge
//!   `size_m` standing on the floor, centred at (x, y) and turned by the heading. Tag `id_a`
//!   (tag36h11) is centred on its front face (the crate's +x), tag `id_b` on its left face
//!   (+y); `tag_size_m` is the black square's edge, the white border around it making the
//!   printed tag 10/8 of that. A small cone of the colour stands on its top. The crate's four
//!   sides are walls too, for the lidar and for collisions.
//! - `cone x y blue|yellow|red|green` — a drop-off cone standing on the floor.
//!
//! At most [`MAX_CRATES`] crates and [`MAX_CONES`] cones; tag IDs are unique in a file.

use std::collections::HashSet;

use crate::geometry::{distance_to_segment, Point2, Pose2};
use crate::grid::{is_occupied, Cell, OccupancyGrid};
use crate::perception::{tag36h11, ConeColour};
use mbot_firmware::bounds::check;
use thiserror::Error;

/// The most crates a world file may hold: the warehouse has 3.
pub const MAX_CRATES: usize = 64;

/// The most cones a world file may hold besides the crates' own.
pub const MAX_CONES: usize = 64;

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

/// A warehouse crate: a cube with a tag on two faces and a cone on top.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrateSpec {
    /// The centre of its footprint, map frame, m.
    pub centre: Point2,
    /// Where its front face (+x of the crate) looks, from the map's +x, rad.
    pub heading_rad: f64,
    /// Its edge, m.
    pub size_m: f64,
    /// The tags' black square edge, m (the printed tag with its white border is 10/8 of it).
    pub tag_size_m: f64,
    /// The tag on the front face (+x), then the one on the left face (+y).
    pub tag_ids: [u32; 2],
    /// The cone on its top: red or green.
    pub cone: ConeColour,
}

impl CrateSpec {
    /// The cone on a crate as the simulator draws it: 6 cm tall.
    pub const CONE_HEIGHT_M: f64 = 0.06;
    /// Its base radius, m.
    pub const CONE_BASE_RADIUS_M: f64 = 0.025;

    /// Its four sides in the map frame, counter-clockwise from the front face.
    pub fn sides(&self) -> [Segment; 4] {
        let h = self.size_m / 2.0;
        let (s, c) = self.heading_rad.sin_cos();
        let corner = |x: f64, y: f64| {
            Point2::new(self.centre.x + c * x - s * y, self.centre.y + s * x + c * y)
        };
        let corners = [corner(h, -h), corner(h, h), corner(-h, h), corner(-h, -h)];
        [0, 1, 2, 3].map(|i| Segment {
            a: corners[i],
            b: corners[(i + 1) % 4],
        })
    }
}

/// A drop-off cone on the floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConeSpec {
    /// The centre of its base, map frame, m.
    pub position: Point2,
    /// Its colour.
    pub colour: ConeColour,
}

impl ConeSpec {
    /// A drop-off cone as the simulator draws it: 15 cm tall.
    pub const HEIGHT_M: f64 = 0.15;
    /// Its base radius, m.
    pub const BASE_RADIUS_M: f64 = 0.08;
}

/// A world file: walls plus where the robot starts, and the warehouse's crates and cones.
#[derive(Debug, Clone)]
pub struct WorldFile {
    /// The world; the crates' sides are among its walls.
    pub world: World,
    /// The robot's start pose.
    pub start: Pose2,
    /// The crates, in file order.
    pub crates: Vec<CrateSpec>,
    /// The drop-off cones, in file order.
    pub cones: Vec<ConeSpec>,
}

/// Why a world file could not be read.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum WorldError {
    /// A line is not one of the format's items with valid values.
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
    /// Parses the `.world` text format (see the module's documentation).
    pub fn parse(text: &str) -> Result<Self, WorldError> {
        let mut walls = Vec::new();
        let mut start = None;
        let mut crates: Vec<CrateSpec> = Vec::new();
        let mut cones = Vec::new();
        let mut tag_ids = HashSet::new();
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
            let words: Vec<&str> = words.collect();
            match keyword {
                "crate" => {
                    if crates.len() == MAX_CRATES {
                        return Err(err(format!("more than {MAX_CRATES} crates")));
                    }
                    let spec = parse_crate(&words).map_err(err)?;
                    for id in spec.tag_ids {
                        if !tag_ids.insert(id) {
                            return Err(err(format!("tag id {id} is already used")));
                        }
                    }
                    crates.push(spec);
                    continue;
                }
                "cone" => {
                    if cones.len() == MAX_CONES {
                        return Err(err(format!("more than {MAX_CONES} cones")));
                    }
                    cones.push(parse_cone(&words).map_err(err)?);
                    continue;
                }
                _ => {}
            }
            let numbers = words
                .iter()
                .map(|w| number(w))
                .collect::<Result<Vec<_>, _>>()
                .map_err(err)?;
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
        walls.extend(crates.iter().flat_map(CrateSpec::sides));
        Ok(WorldFile {
            world: World::Walls(walls),
            start,
            crates,
            cones,
        })
    }
}

/// A finite number, or what is wrong with the word.
fn number(word: &str) -> Result<f64, String> {
    word.parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| format!("'{word}' is not a finite number"))
}

/// `x y heading_rad size_m tag_size_m id_a id_b red|green`.
fn parse_crate(words: &[&str]) -> Result<CrateSpec, String> {
    let &[x, y, heading, size, tag, id_a, id_b, colour] = words else {
        return Err("wrong number of values for 'crate'".into());
    };
    let size_m = number(size)?;
    let tag_size_m = number(tag)?;
    // The printed tag, 10/8 of the black square, must fit on the face.
    let tag_max_m = size_m * (tag36h11::BORDER_CELLS as f64 / tag36h11::TOTAL_CELLS as f64);
    check("size_m", size_m, 0.05, 1.0)
        .and_then(|()| check("tag_size_m", tag_size_m, 0.01, tag_max_m))
        .map_err(|e| e.to_string())?;
    let id = |word: &str| {
        word.parse::<u32>()
            .ok()
            .filter(|&id| id < tag36h11::CODE_COUNT)
            .ok_or_else(|| {
                let last = tag36h11::CODE_COUNT - 1;
                format!("'{word}' is not a tag36h11 id (0…{last})")
            })
    };
    let tag_ids = [id(id_a)?, id(id_b)?];
    if tag_ids[0] == tag_ids[1] {
        return Err(format!("tag id {} is on both faces", tag_ids[0]));
    }
    let cone = match cone_colour(colour) {
        Some(c @ (ConeColour::Red | ConeColour::Green)) => c,
        _ => {
            return Err(format!(
                "'{colour}' is not a crate's cone colour (red or green)"
            ))
        }
    };
    Ok(CrateSpec {
        centre: Point2::new(number(x)?, number(y)?),
        heading_rad: number(heading)?,
        size_m,
        tag_size_m,
        tag_ids,
        cone,
    })
}

/// `x y blue|yellow|red|green`.
fn parse_cone(words: &[&str]) -> Result<ConeSpec, String> {
    let &[x, y, colour] = words else {
        return Err("wrong number of values for 'cone'".into());
    };
    let colour = cone_colour(colour)
        .ok_or_else(|| format!("'{colour}' is not a cone colour (blue, yellow, red or green)"))?;
    Ok(ConeSpec {
        position: Point2::new(number(x)?, number(y)?),
        colour,
    })
}

fn cone_colour(word: &str) -> Option<ConeColour> {
    match word {
        "red" => Some(ConeColour::Red),
        "green" => Some(ConeColour::Green),
        "blue" => Some(ConeColour::Blue),
        "yellow" => Some(ConeColour::Yellow),
        _ => None,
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

    const WAREHOUSE: &str = include_str!("../../../static/worlds/warehouse.world");

    #[test]
    fn a_crate_line_gives_the_crate_and_its_sides_as_walls() {
        let text =
            format!("{SQUARE}crate 1 1 1.5707963267948966 0.2 0.1 3 4 red\ncone 0.5 0.5 blue\n");
        let w = WorldFile::parse(&text).expect("valid");
        let spec = w.crates[0];
        assert_eq!((spec.tag_ids, spec.cone), ([3, 4], ConeColour::Red));
        assert_eq!((spec.size_m, spec.tag_size_m), (0.2, 0.1));
        assert_eq!(w.cones[0].colour, ConeColour::Blue);
        let World::Walls(walls) = &w.world else {
            panic!("walls")
        };
        assert_eq!(walls.len(), 8);
        assert_eq!(walls[4..], spec.sides());
        // Turned by 90°, the front face (+x of the crate) looks along the map's +y.
        let front = spec.sides()[0];
        assert!((front.a.y - 1.1).abs() < 1e-12 && (front.b.y - 1.1).abs() < 1e-12);
        // The lidar and the robot's disc meet the crate.
        let ahead = w.world.ray_distance(Point2::new(0.5, 1.0), 0.0, 12.0);
        assert!((ahead.unwrap_or(0.0) - 0.4).abs() < 1e-9, "{ahead:?}");
        assert!(w.world.disc_collides(Point2::new(1.15, 1.0), 0.1));
    }

    #[test]
    fn a_world_without_crates_has_exactly_its_walls() {
        let w = WorldFile::parse(SQUARE).expect("valid");
        assert!(w.crates.is_empty() && w.cones.is_empty());
        let World::Walls(walls) = &w.world else {
            panic!("walls")
        };
        assert_eq!(walls.len(), 4);
        assert_eq!(
            walls[0],
            Segment {
                a: Point2::new(0.0, 0.0),
                b: Point2::new(2.0, 0.0)
            }
        );
    }

    #[test]
    fn bad_crate_and_cone_lines_name_the_line() {
        for (line, expected) in [
            ("crate 1 1 0 0.2 0.1 3 4", "wrong number"),
            ("crate 1 1 0 0.2 0.1 3 4 blue", "red or green"),
            ("crate 1 1 0 2 0.1 3 4 red", "size_m"),
            ("crate 1 1 0 0.2 0.17 3 4 red", "tag_size_m"),
            ("crate 1 1 0 0.2 0.1 3 587 red", "tag36h11 id"),
            ("crate 1 1 0 0.2 0.1 3 -1 red", "tag36h11 id"),
            ("crate 1 1 0 0.2 0.1 3 3 red", "both faces"),
            ("crate 1 nan 0 0.2 0.1 3 4 red", "finite"),
            ("cone 1 1 purple", "cone colour"),
            ("cone 1 1", "wrong number"),
        ] {
            let text = format!("{SQUARE}{line}\n");
            match WorldFile::parse(&text) {
                Err(WorldError::Syntax { line: 7, message }) => {
                    assert!(message.contains(expected), "{line}: {message}")
                }
                other => panic!("{line}: {other:?}"),
            }
        }
    }

    #[test]
    fn tag_ids_are_unique_across_the_file_and_crates_and_cones_are_bounded() {
        let text = format!("{SQUARE}crate 1 1 0 0.2 0.1 3 4 red\ncrate 1.5 1 0 0.2 0.1 5 3 red\n");
        match WorldFile::parse(&text) {
            Err(WorldError::Syntax { line: 8, message }) => {
                assert!(message.contains("tag id 3"), "{message}")
            }
            other => panic!("{other:?}"),
        }
        let mut many = SQUARE.to_string();
        for k in 0..=MAX_CRATES {
            many += &format!("crate 1 1 0 0.2 0.1 {} {} green\n", 2 * k, 2 * k + 1);
        }
        assert!(matches!(
            WorldFile::parse(&many),
            Err(WorldError::Syntax { line, .. }) if line == 6 + MAX_CRATES + 1
        ));
        let cones = SQUARE.to_string() + &"cone 1 1 yellow\n".repeat(MAX_CONES + 1);
        assert!(matches!(
            WorldFile::parse(&cones),
            Err(WorldError::Syntax { line, .. }) if line == 6 + MAX_CONES + 1
        ));
    }

    #[test]
    fn the_built_in_warehouse_has_three_crates_two_drop_offs_and_room_to_start() {
        let w = WorldFile::parse(WAREHOUSE).expect("the warehouse parses");
        assert_eq!(w.crates.len(), 3);
        let drop_offs: Vec<_> = w.cones.iter().map(|c| c.colour).collect();
        assert_eq!(drop_offs, [ConeColour::Blue, ConeColour::Yellow]);
        assert!(w
            .crates
            .iter()
            .all(|c| matches!(c.cone, ConeColour::Red | ConeColour::Green)));
        let (lo, hi) = w.world.bounds();
        assert!((hi.x - lo.x - 3.0).abs() < 1e-9 && (hi.y - lo.y - 2.5).abs() < 1e-9);
        assert!(!w.world.disc_collides(w.start.position(), 0.15));
        // Room around each crate to work, and around each drop-off to bring one.
        let World::Walls(walls) = &w.world else {
            panic!("walls")
        };
        for c in &w.crates {
            let own = c.sides();
            let others = walls.iter().filter(|s| !own.contains(s));
            let clear = others
                .map(|s| s.distance_to(c.centre))
                .fold(f64::MAX, f64::min);
            assert!(clear > c.size_m / 2f64.sqrt() + 0.3, "{c:?}: {clear}");
        }
        for cone in &w.cones {
            assert!(!w.world.disc_collides(cone.position, 0.25), "{cone:?}");
        }
    }
}
