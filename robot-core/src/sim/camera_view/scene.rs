//! What is in the camera's world and where a ray meets it: the walls (of a grid world, its
//! occupied cells' free-facing sides), the crates with their tags, the cones and the floor's
//! texture; every solid is intersected in closed form.

use nalgebra::{IsometryMatrix3, Point3, Rotation3, Translation3, Vector3};

use super::{CameraViewError, FACE_SHIFT, MAX_WALL_FACES, ON_TAG, WHITE_CELL};
use crate::grid::{is_occupied, Cell, OccupancyGrid};
use crate::perception::{tag36h11, ConeColour};
use crate::sim::world::{ConeSpec, CrateSpec, Segment, World, WorldFile};

/// Walls are culled in pieces about this long, m, at most this many a wall.
const WALL_PIECE_M: f64 = 0.5;
const MAX_WALL_PIECES: f64 = 16.0;

/// Albedos, linear 0…1 RGB. The walls are darker than the floor, which the lights above
/// reach more directly, in every orientation.
pub(super) const FLOOR: [f64; 3] = [0.60, 0.60, 0.58];
const WALL: [f64; 3] = [0.64, 0.62, 0.58];
const CARDBOARD: [f64; 3] = [0.62, 0.49, 0.35];
const TAG_BLACK: f64 = 20.0 / 255.0;
const TAG_WHITE: f64 = 230.0 / 255.0;
/// Whatever lies beyond the walls' tops: a dim room, not lit by the scene's lights.
pub(super) const BACKGROUND: [f64; 3] = [0.50, 0.52, 0.55];

/// The floor's texture: two octaves of value noise, ±5 % at most, in a table of texels
/// that repeats every 5.12 m (both grains divide it, so the repeat has no seam).
const FLOOR_GRAIN_M: [f64; 2] = [0.02, 0.16];
const FLOOR_TEXTURE: f64 = 0.05;
const FLOOR_TEXEL_M: f64 = 0.01;
const FLOOR_TEXELS: usize = 512;
/// The floor's coordinates are shifted by this many periods (5 km) to be positive.
const FLOOR_SHIFT_PERIODS: usize = 1024;

/// Hits nearer than this along a ray are its start, not a surface, m.
const EPSILON_M: f64 = 1e-9;

/// A crate's body: its frame (the floor at its centre, x to its front face) and its tags.
#[derive(Debug, Clone)]
pub(super) struct CrateBody {
    map_to_crate: IsometryMatrix3<f64>,
    crate_to_map: Rotation3<f64>,
    half_m: f64,
    /// The printed tag's side, white border included.
    printed_m: f64,
    /// Front face (+x), left face (+y); none for an ID the family does not have.
    tags: [Option<[[bool; tag36h11::TOTAL_CELLS]; tag36h11::TOTAL_CELLS]>; 2],
}

/// A cone standing upright: apex, height and how fast it widens (base radius over height).
#[derive(Debug, Clone, Copy)]
pub(super) struct ConeBody {
    apex: Point3<f64>,
    height_m: f64,
    slope: f64,
    albedo: [f64; 3],
}

/// One solid of the scene, in the map frame.
#[derive(Debug, Clone)]
pub(super) enum Shape {
    /// A vertical rectangle over a segment, from the floor to the wall height, seen from both
    /// sides.
    Wall {
        a: [f64; 2],
        b: [f64; 2],
    },
    Crate(Box<CrateBody>),
    Cone(ConeBody),
}

impl Shape {
    /// Where along `ray` from `origin` it is hit, if nearer than `nearest`.
    pub(super) fn hit(
        &self,
        origin: &Point3<f64>,
        ray: &Vector3<f64>,
        nearest: f64,
        wall_height_m: f64,
    ) -> Option<f64> {
        let t = match self {
            Shape::Wall { a, b } => {
                let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
                let denom = ray.x * ey - ray.y * ex;
                if denom.abs() < 1e-12 {
                    return None;
                }
                let (wx, wy) = (a[0] - origin.x, a[1] - origin.y);
                let t = (wx * ey - wy * ex) / denom;
                let along = (wx * ray.y - wy * ray.x) / denom;
                let z = origin.z + t * ray.z;
                ((0.0..=1.0).contains(&along) && (0.0..=wall_height_m).contains(&z)).then_some(t)?
            }
            Shape::Crate(body) => {
                let o = body.map_to_crate * origin;
                let d = body.map_to_crate.rotation * ray;
                let h = body.half_m;
                let mut enter = f64::NEG_INFINITY;
                let mut exit = f64::INFINITY;
                for (o, d, lo, hi) in [
                    (o.x, d.x, -h, h),
                    (o.y, d.y, -h, h),
                    (o.z, d.z, 0.0, 2.0 * h),
                ] {
                    let (t0, t1) = ((lo - o) / d, (hi - o) / d);
                    enter = enter.max(t0.min(t1));
                    exit = exit.min(t0.max(t1));
                }
                (enter <= exit).then_some(enter)?
            }
            Shape::Cone(cone) => cone.hit(origin, ray)?,
        };
        (t > EPSILON_M && t < nearest).then_some(t)
    }

    /// The albedo and outward normal at `point` on the surface, and which part of the solid
    /// it is (the face, and whether on a tag) for the pixel's key.
    pub(super) fn surface(
        &self,
        point: &Point3<f64>,
        ray: &Vector3<f64>,
    ) -> ([f64; 3], Vector3<f64>, u32) {
        match self {
            Shape::Wall { a, b } => {
                let n = Vector3::new(a[1] - b[1], b[0] - a[0], 0.0).normalize();
                let n = if n.dot(ray) > 0.0 { -n } else { n };
                (WALL, n, 0)
            }
            Shape::Crate(body) => body.surface(point),
            Shape::Cone(cone) => {
                let radial = Vector3::new(point.x - cone.apex.x, point.y - cone.apex.y, 0.0);
                let n = match radial.try_normalize(1e-12) {
                    Some(r) => Vector3::new(r.x, r.y, cone.slope).normalize(),
                    None => Vector3::z(),
                };
                (cone.albedo, n, 0)
            }
        }
    }

    /// A sphere around the solid: centre (map frame) and radius.
    pub(super) fn bounding_sphere(&self, wall_height_m: f64) -> (Point3<f64>, f64) {
        match self {
            Shape::Wall { a, b } => {
                let centre = Point3::new(
                    (a[0] + b[0]) / 2.0,
                    (a[1] + b[1]) / 2.0,
                    wall_height_m / 2.0,
                );
                let half_length = (b[0] - a[0]).hypot(b[1] - a[1]) / 2.0;
                (centre, half_length.hypot(wall_height_m / 2.0))
            }
            Shape::Crate(body) => {
                let centre = body.map_to_crate.inverse() * Point3::new(0.0, 0.0, body.half_m);
                (centre, body.half_m * 3f64.sqrt())
            }
            Shape::Cone(cone) => {
                let centre = cone.apex - Vector3::z() * (cone.height_m / 2.0);
                let radius = (cone.slope * cone.height_m).hypot(cone.height_m / 2.0);
                (centre, radius)
            }
        }
    }
}

impl CrateBody {
    fn new(spec: &CrateSpec) -> Self {
        let crate_to_map = IsometryMatrix3::from_parts(
            Translation3::new(spec.centre.x, spec.centre.y, 0.0),
            Rotation3::from_axis_angle(&Vector3::z_axis(), spec.heading_rad),
        );
        CrateBody {
            map_to_crate: crate_to_map.inverse(),
            crate_to_map: crate_to_map.rotation,
            half_m: spec.size_m / 2.0,
            printed_m: spec.tag_size_m * tag36h11::TOTAL_CELLS as f64
                / tag36h11::BORDER_CELLS as f64,
            tags: spec.tag_ids.map(tag36h11::cells),
        }
    }

    /// Cardboard, or a tag's cell on the front and left faces.
    fn surface(&self, point: &Point3<f64>) -> ([f64; 3], Vector3<f64>, u32) {
        let p = self.map_to_crate * point;
        let h = self.half_m;
        let (x, y, z) = (p.x / h, p.y / h, (p.z - h) / h);
        // The face is the coordinate nearest its bound; faces are numbered for the key.
        let (normal, face) = if x.abs() >= y.abs() && x.abs() >= z.abs() {
            (Vector3::x() * x.signum(), if x > 0.0 { 0 } else { 2 })
        } else if y.abs() >= z.abs() {
            (Vector3::y() * y.signum(), if y > 0.0 { 1 } else { 3 })
        } else {
            (Vector3::z() * z.signum(), if z > 0.0 { 4 } else { 5 })
        };
        // Seen from outside, the front face's rightward is the crate's +y, the left face's
        // its −x.
        let across = match face {
            0 => Some((p.y, &self.tags[0])),
            1 => Some((-p.x, &self.tags[1])),
            _ => None,
        };
        let normal = self.crate_to_map * normal;
        let key = (face as u32) << FACE_SHIFT;
        if let Some((across, Some(cells))) = across {
            let n = tag36h11::TOTAL_CELLS as f64;
            let col = ((across / self.printed_m + 0.5) * n).floor();
            let row = ((0.5 - (p.z - h) / self.printed_m) * n).floor();
            if (0.0..n).contains(&col) && (0.0..n).contains(&row) {
                let (level, cell) = if cells[row as usize][col as usize] {
                    (TAG_WHITE, WHITE_CELL)
                } else {
                    (TAG_BLACK, 0)
                };
                return ([level; 3], normal, key | ON_TAG | cell);
            }
        }
        (CARDBOARD, normal, key)
    }
}

impl ConeBody {
    fn new(
        base_centre: Point3<f64>,
        height_m: f64,
        base_radius_m: f64,
        colour: ConeColour,
    ) -> Self {
        ConeBody {
            apex: base_centre + Vector3::z() * height_m,
            height_m,
            slope: base_radius_m / height_m,
            albedo: cone_albedo(colour),
        }
    }

    /// The nearest hit on the cone's side (its base stands on something and is never seen).
    fn hit(&self, origin: &Point3<f64>, ray: &Vector3<f64>) -> Option<f64> {
        let q = origin - self.apex;
        let k2 = self.slope * self.slope;
        let a = ray.x * ray.x + ray.y * ray.y - k2 * ray.z * ray.z;
        let b = 2.0 * (q.x * ray.x + q.y * ray.y - k2 * q.z * ray.z);
        let c = q.x * q.x + q.y * q.y - k2 * q.z * q.z;
        let on_side = |t: f64| {
            let z = q.z + t * ray.z;
            (t > EPSILON_M && (-self.height_m..=0.0).contains(&z)).then_some(t)
        };
        if a.abs() < 1e-12 {
            return on_side(-c / b);
        }
        let discriminant = b * b - 4.0 * a * c;
        if discriminant < 0.0 {
            return None;
        }
        let root = discriminant.sqrt();
        let (t0, t1) = ((-b - root) / (2.0 * a), (-b + root) / (2.0 * a));
        let (near, far) = (t0.min(t1), t0.max(t1));
        on_side(near).or_else(|| on_side(far))
    }
}

/// The paint of the course's cones, linear RGB.
fn cone_albedo(colour: ConeColour) -> [f64; 3] {
    match colour {
        ConeColour::Red => [0.80, 0.10, 0.08],
        ConeColour::Green => [0.12, 0.60, 0.22],
        ConeColour::Blue => [0.10, 0.25, 0.75],
        ConeColour::Yellow => [0.92, 0.78, 0.10],
    }
}

/// The world's solids: walls (without the crates' sides, which the crates draw), crates and
/// cones.
pub(super) fn scene(world: &WorldFile) -> Result<(Vec<Shape>, Vec<u32>), CameraViewError> {
    let crate_sides: Vec<Segment> = world.crates.iter().flat_map(CrateSpec::sides).collect();
    let walls = match &world.world {
        World::Walls(segments) => segments
            .iter()
            .filter(|s| !crate_sides.contains(s))
            .copied()
            .collect(),
        World::Grid(grid) => grid_faces(grid),
    };
    if walls.len() > MAX_WALL_FACES {
        return Err(CameraViewError::TooManyWalls(walls.len()));
    }
    let (mut shapes, mut solids) = (Vec::new(), Vec::new());
    for (solid, wall) in walls.iter().enumerate() {
        // Pieces of a long wall have small bounding spheres: the tiles looking at the floor
        // before it need not test it.
        let length = wall.a.distance_to(wall.b);
        let pieces = (length / WALL_PIECE_M).ceil().clamp(1.0, MAX_WALL_PIECES);
        let at = |k: f64| {
            let t = k / pieces;
            [
                wall.a.x + t * (wall.b.x - wall.a.x),
                wall.a.y + t * (wall.b.y - wall.a.y),
            ]
        };
        for k in 0..pieces as u32 {
            let k = f64::from(k);
            shapes.push(Shape::Wall {
                a: at(k),
                b: at(k + 1.0),
            });
            solids.push(solid as u32);
        }
    }
    for spec in &world.crates {
        shapes.push(Shape::Crate(Box::new(CrateBody::new(spec))));
        let top = Point3::new(spec.centre.x, spec.centre.y, spec.size_m);
        shapes.push(Shape::Cone(ConeBody::new(
            top,
            CrateSpec::CONE_HEIGHT_M,
            CrateSpec::CONE_BASE_RADIUS_M,
            spec.cone,
        )));
    }
    for cone in &world.cones {
        let base = Point3::new(cone.position.x, cone.position.y, 0.0);
        shapes.push(Shape::Cone(ConeBody::new(
            base,
            ConeSpec::HEIGHT_M,
            ConeSpec::BASE_RADIUS_M,
            cone.colour,
        )));
    }
    // Crates and cones are solids of their own, numbered after the walls.
    let pieces = solids.len();
    solids.extend((pieces..shapes.len()).map(|k| (walls.len() + k - pieces) as u32));
    Ok((shapes, solids))
}

/// The sides of a grid's occupied cells that face free (or unknown) cells, runs along a row
/// or column merged into one segment.
fn grid_faces(grid: &OccupancyGrid) -> Vec<Segment> {
    let (w, h) = (grid.width() as i64, grid.height() as i64);
    let res = grid.resolution_m();
    let o = grid.origin();
    let solid = |x: i64, y: i64| grid.get(Cell::new(x, y)).is_some_and(is_occupied);
    let corner =
        |x: i64, y: i64| crate::geometry::Point2::new(o.x + x as f64 * res, o.y + y as f64 * res);
    let mut faces = Vec::new();
    // Faces across rows (below and above each cell), then across columns.
    for (outer, inner, transposed) in [(h, w, false), (w, h, true)] {
        for line in 0..outer {
            for side in [-1, 1] {
                let mut run: Option<i64> = None;
                for k in 0..=inner {
                    let (x, y, nx, ny) = if transposed {
                        (line, k, line + side, k)
                    } else {
                        (k, line, k, line + side)
                    };
                    let face = k < inner && solid(x, y) && !solid(nx, ny);
                    match (face, run) {
                        (true, None) => run = Some(k),
                        (false, Some(start)) => {
                            let edge = line + i64::from(side > 0);
                            let (a, b) = if transposed {
                                (corner(edge, start), corner(edge, k))
                            } else {
                                (corner(start, edge), corner(k, edge))
                            };
                            faces.push(Segment { a, b });
                            run = None;
                        }
                        _ => {}
                    }
                }
            }
        }
    }
    faces
}

/// The floor's texture, `FLOOR_TEXELS` square, relative to its albedo.
#[derive(Debug)]
pub(super) struct FloorTexture {
    texels: Vec<f32>,
}

impl FloorTexture {
    /// Value noise, −FLOOR_TEXTURE…FLOOR_TEXTURE, the same at the same place in every frame,
    /// like a real floor.
    pub(super) fn new() -> Self {
        let period_m = FLOOR_TEXEL_M * FLOOR_TEXELS as f64;
        let octave = |x: f64, y: f64, grain_m: f64, seed: u64| {
            let cells = (period_m / grain_m).round() as i64;
            let (gx, gy) = (x / grain_m, y / grain_m);
            let (ix, iy) = (gx.floor(), gy.floor());
            let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
            let (fx, fy) = (smooth(gx - ix), smooth(gy - iy));
            let (ix, iy) = (ix as i64, iy as i64);
            let at = |dx: i64, dy: i64| lattice((ix + dx) % cells, (iy + dy) % cells, seed);
            let top = at(0, 0) * (1.0 - fx) + at(1, 0) * fx;
            let bottom = at(0, 1) * (1.0 - fx) + at(1, 1) * fx;
            top * (1.0 - fy) + bottom * fy
        };
        let mut table = Vec::with_capacity(FLOOR_TEXELS * FLOOR_TEXELS);
        for j in 0..FLOOR_TEXELS {
            for i in 0..FLOOR_TEXELS {
                let (x, y) = (i as f64 * FLOOR_TEXEL_M, j as f64 * FLOOR_TEXEL_M);
                let fine = octave(x, y, FLOOR_GRAIN_M[0], 1);
                let coarse = octave(x, y, FLOOR_GRAIN_M[1], 2);
                table.push((FLOOR_TEXTURE * (0.6 * fine + 0.4 * coarse)) as f32);
            }
        }
        FloorTexture { texels: table }
    }

    /// The texture at `(x, y)`, interpolated between texels.
    pub(super) fn at(&self, x: f64, y: f64) -> f64 {
        // Shifted by whole periods to be positive, a truncation is the floor (`floor` is a
        // library call here); the table repeats, so a mask wraps (its side is a power of two).
        let shift = (FLOOR_TEXELS * FLOOR_SHIFT_PERIODS) as f64;
        let (gx, gy) = (x / FLOOR_TEXEL_M + shift, y / FLOOR_TEXEL_M + shift);
        let (ix, iy) = (gx as usize, gy as usize);
        let (fx, fy) = (gx - ix as f64, gy - iy as f64);
        let (i, j) = (ix & (FLOOR_TEXELS - 1), iy & (FLOOR_TEXELS - 1));
        let (i1, j1) = ((i + 1) & (FLOOR_TEXELS - 1), (j + 1) & (FLOOR_TEXELS - 1));
        let at = |i: usize, j: usize| f64::from(self.texels[j * FLOOR_TEXELS + i]);
        let top = at(i, j) * (1.0 - fx) + at(i1, j) * fx;
        let bottom = at(i, j1) * (1.0 - fx) + at(i1, j1) * fx;
        top * (1.0 - fy) + bottom * fy
    }
}

/// A fixed pseudo-random value −1…1 at a lattice point (SplitMix64's finaliser).
fn lattice(x: i64, y: i64, seed: u64) -> f64 {
    let mut z = (x as u64)
        .wrapping_mul(0x9e37_79b9_7f4a_7c15)
        .wrapping_add((y as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f))
        .wrapping_add(seed);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::CameraMount;
    use crate::geometry::Pose2;
    use crate::sim::camera_view::fixtures::{crossing, pi_camera, view};
    use rand::rngs::StdRng;
    use rand::SeedableRng;

    #[test]
    fn a_grid_world_shows_its_occupied_cells_as_walls() {
        // The same room as a grid of 5 cm cells, its east wall's inner face at x = 4.
        let mut grid =
            OccupancyGrid::new(102, 82, 0.05, crate::geometry::Point2::new(-1.05, -2.05))
                .expect("grid");
        for x in 0..102 {
            for y in 0..82 {
                let v = if x == 0 || y == 0 || x == 101 || y == 81 {
                    100
                } else {
                    -50
                };
                grid.set(Cell::new(x, y), v);
            }
        }
        let world = WorldFile {
            world: World::Grid(grid),
            start: Pose2::default(),
            crates: Vec::new(),
            cones: Vec::new(),
        };
        let pose = Pose2::new(4.0 - 1.0 - CameraMount::default().position_m[0], 0.0, 0.0);
        let view = view(&world, pi_camera());
        let image = view.render(pose, &mut StdRng::seed_from_u64(8));
        let foot = pi_camera()
            .project(&(view.camera_to_map(pose).inverse() * Point3::new(4.0, 0.0, 0.0)))
            .expect("in front");
        let (u, v0) = (foot.x.round() as u32, foot.y.round() as u32);
        let v = crossing(&image, u, v0 - 12..v0 + 12);
        assert!((v - foot.y).abs() < 0.5, "{v} against {}", foot.y);
        // Merged along rows and columns: each side of the room's border is a few faces.
        assert!(
            grid_faces(match &world.world {
                World::Grid(g) => g,
                World::Walls(_) => unreachable!(),
            })
            .len()
                <= 8
        );
    }
}
