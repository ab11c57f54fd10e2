//! Binary WebSocket frames: the map as int8 cells (a keyframe, then changed tiles), particles
//! and lidar scans as packed little-endian f32. Layouts are in docs/api.md.

use robot_core::grid::{OccupancyGrid, MAX_SIDE_CELLS};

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
    let mut out = header(MAP_KEYFRAME, 28 + grid.cells().len());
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
    out.extend(grid.cells().iter().map(|&c| c as u8));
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
