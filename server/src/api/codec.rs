//! Binary WebSocket frames: the map as int8 cells (a keyframe, then changed tiles), particles
//! and lidar scans as packed little-endian f32; and the obstacle distance field that `GET
//! /api/map/distance` serves in the keyframe's layout. Layouts are in docs/api.md.

use robot_core::grid::{OccupancyGrid, MAX_SIDE_CELLS};
use robot_core::planning::ObstacleDistanceGrid;

// Tile coordinates travel as u16.
const _: () = assert!(MAX_SIDE_CELLS <= u16::MAX as usize);

/// Frame type bytes.
pub const MAP_KEYFRAME: u8 = 1;
/// A frame of changed map tiles.
pub const MAP_DELTA: u8 = 2;
/// Particles.
pub const PARTICLES: u8 = 3;
/// A lidar scan.
pub const SCAN: u8 = 4;
/// A camera frame (JPEG).
pub const CAMERA: u8 = 5;
/// The obstacle distance field (`GET /api/map/distance`, not a WebSocket frame).
pub const DISTANCE_FIELD: u8 = 6;

/// A camera frame: header, the frame's sequence number (u32), then the JPEG's bytes.
pub fn camera_frame(seq: u64, jpeg: &[u8]) -> Vec<u8> {
    let mut out = header(CAMERA, 4 + jpeg.len());
    out.extend_from_slice(&(seq as u32).to_le_bytes());
    out.extend_from_slice(jpeg);
    out
}

/// Side of the square tiles map deltas are cut into, cells.
pub const TILE: usize = 16;

fn header(kind: u8, capacity: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(capacity + 4);
    out.extend_from_slice(&[kind, 0, 0, 0]);
    out
}

/// The whole map: header (type, epoch, version, width, height, resolution, origin) and cells.
pub fn map_keyframe(epoch: u64, version: u64, grid: &OccupancyGrid) -> Vec<u8> {
    let mut out = grid_header(MAP_KEYFRAME, epoch, version, grid);
    out.extend(grid.cells().iter().map(|&c| c as u8));
    out
}

/// Distances the field's cells tell apart, metres: centimetres in a byte.
const DISTANCE_STEP_M: f64 = 0.01;

/// The distance from every cell of `grid` to its nearest obstacle (robot-core's exact
/// transform, the planner's), in the keyframe's header and one byte per cell: centimetres,
/// rounded, 255 for 2.55 m or more and on a map without obstacles.
pub fn distance_field(epoch: u64, version: u64, grid: &OccupancyGrid) -> Vec<u8> {
    let distances = ObstacleDistanceGrid::exact(grid);
    let mut out = grid_header(DISTANCE_FIELD, epoch, version, grid);
    out.extend(
        distances
            .distances_m()
            .iter()
            // A float-to-int cast saturates: +∞ is 255 too.
            .map(|d| (d / DISTANCE_STEP_M).round() as u8),
    );
    out
}

/// The keyframe's header: type, epoch, version, width, height, resolution, origin.
fn grid_header(kind: u8, epoch: u64, version: u64, grid: &OccupancyGrid) -> Vec<u8> {
    let mut out = header(kind, 28 + grid.cells().len());
    for v in [
        epoch as u32,
        version as u32,
        grid.width() as u32,
        grid.height() as u32,
    ] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in [
        grid.resolution_m() as f32,
        grid.origin().x as f32,
        grid.origin().y as f32,
    ] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// The tiles of `new` that differ from `old` (same size), or `None` when none do.
pub fn map_delta(epoch: u64, version: u64, old: &[i8], new: &OccupancyGrid) -> Option<Vec<u8>> {
    let (w, h) = (new.width(), new.height());
    let cells = new.cells();
    let mut tiles: Vec<(usize, usize, usize, usize)> = Vec::new();
    for ty in (0..h).step_by(TILE) {
        for tx in (0..w).step_by(TILE) {
            let (tw, th) = (TILE.min(w - tx), TILE.min(h - ty));
            let changed = (ty..ty + th).any(|y| {
                let row = y * w + tx;
                old[row..row + tw] != cells[row..row + tw]
            });
            if changed {
                tiles.push((tx, ty, tw, th));
            }
        }
    }
    if tiles.is_empty() {
        return None;
    }
    let bytes: usize = tiles.iter().map(|t| 8 + t.2 * t.3).sum();
    let mut out = header(MAP_DELTA, 12 + bytes);
    for v in [epoch as u32, version as u32, tiles.len() as u32] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for (tx, ty, tw, th) in tiles {
        for v in [tx, ty, tw, th] {
            // Exact: a grid's side is at most MAX_SIDE_CELLS = u16::MAX cells.
            out.extend_from_slice(&(v as u16).to_le_bytes());
        }
        for y in ty..ty + th {
            out.extend(cells[y * w + tx..y * w + tx + tw].iter().map(|&c| c as u8));
        }
    }
    Some(out)
}

/// Particles: count, then x, y, theta, weight per particle.
pub fn particles(particles: &[[f32; 4]]) -> Vec<u8> {
    let mut out = header(PARTICLES, 4 + 16 * particles.len());
    out.extend_from_slice(&(particles.len() as u32).to_le_bytes());
    for p in particles {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// A scan: count, the pose (x, y, theta), then angle and range per beam.
pub fn scan(pose: [f32; 3], beams: &[(f32, f32)]) -> Vec<u8> {
    let mut out = header(SCAN, 16 + 8 * beams.len());
    out.extend_from_slice(&(beams.len() as u32).to_le_bytes());
    for v in pose {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for (a, r) in beams {
        out.extend_from_slice(&a.to_le_bytes());
        out.extend_from_slice(&r.to_le_bytes());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_core::geometry::Point2;
    use robot_core::grid::Cell;

    fn apply_delta(cells: &mut [i8], width: usize, frame: &[u8]) {
        let u32_at = |i: usize| {
            u32::from_le_bytes([frame[i], frame[i + 1], frame[i + 2], frame[i + 3]]) as usize
        };
        let u16_at = |i: usize| u16::from_le_bytes([frame[i], frame[i + 1]]) as usize;
        assert_eq!(frame[0], MAP_DELTA);
        let mut at = 16;
        for _ in 0..u32_at(12) {
            let (x, y, w, h) = (u16_at(at), u16_at(at + 2), u16_at(at + 4), u16_at(at + 6));
            at += 8;
            for row in y..y + h {
                for col in x..x + w {
                    cells[row * width + col] = frame[at] as i8;
                    at += 1;
                }
            }
        }
        assert_eq!(at, frame.len());
    }

    #[test]
    fn a_keyframe_then_deltas_rebuild_the_map_and_only_changed_tiles_travel() {
        let mut grid = OccupancyGrid::new(100, 70, 0.05, Point2::new(-2.5, -1.0)).expect("grid");
        let key = map_keyframe(1, 7, &grid);
        assert_eq!(key.len(), 32 + 7000);
        let mut client = grid.cells().to_vec();
        assert!(map_delta(1, 8, &client, &grid).is_none());
        grid.set(Cell::new(3, 3), 100);
        grid.set(Cell::new(99, 69), -50);
        let delta = map_delta(1, 8, &client, &grid).expect("changes");
        // Two tiles: a full 16×16 one and the 4×6 corner tile.
        assert_eq!(delta.len(), 16 + 8 + 256 + 8 + 4 * 6);
        apply_delta(&mut client, 100, &delta);
        assert_eq!(client, grid.cells());
    }

    #[test]
    fn the_distance_field_has_the_keyframe_header_and_centimetres_to_the_nearest_wall() {
        let mut grid = OccupancyGrid::new(300, 2, 0.05, Point2::new(-1.0, 0.0)).expect("grid");
        grid.set(Cell::new(0, 0), 100);
        let field = distance_field(3, 9, &grid);
        assert_eq!(field.len(), 32 + 600);
        assert_eq!(field[0], DISTANCE_FIELD);
        // The header is the keyframe's but for the type byte.
        assert_eq!(&field[4..32], &map_keyframe(3, 9, &grid)[4..32]);
        let cells = &field[32..];
        assert_eq!((cells[0], cells[1], cells[2]), (0, 5, 10));
        // One cell up and one across: 5·√2 cm, rounded.
        assert_eq!(cells[300 + 1], 7);
        // Beyond 2.55 m, and everywhere on a map without obstacles, the byte saturates.
        assert_eq!(cells[299], 255);
        let empty = OccupancyGrid::new(4, 4, 0.05, Point2::default()).expect("grid");
        assert!(distance_field(0, 0, &empty)[32..].iter().all(|&c| c == 255));
    }

    #[test]
    fn particles_and_scans_are_packed_little_endian() {
        let p = particles(&[[1.0, 2.0, 3.0, 0.5]]);
        assert_eq!(p.len(), 8 + 16);
        assert_eq!(&p[8..12], &1.0f32.to_le_bytes());
        let s = scan([0.0, 1.0, 2.0], &[(0.5, 1.5), (1.0, 0.0)]);
        assert_eq!(s.len(), 8 + 12 + 16);
        assert_eq!(&s[20..24], &0.5f32.to_le_bytes());
    }

    #[test]
    fn a_delta_on_the_widest_grid_addresses_its_last_tile_exactly() {
        let width = MAX_SIDE_CELLS;
        let mut grid = OccupancyGrid::new(width, 1, 0.05, Point2::default()).expect("grid");
        let old = grid.cells().to_vec();
        grid.cells_mut()[width - 1] = 42;
        let frame = map_delta(0, 1, &old, &grid).expect("a changed tile");
        let mut copy = old.clone();
        apply_delta(&mut copy, width, &frame);
        assert_eq!(copy, grid.cells());
    }
}
