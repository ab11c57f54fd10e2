//! How well two occupancy maps agree: the F1 score of their occupied cells, each counted as
//! matched when the other map has an occupied cell within a tolerance, at the best of a few
//! whole-cell shifts (the two maps may be offset by a cell or two of frame error).

use crate::geometry::Point2;
use crate::grid::{is_occupied, OccupancyGrid};
use crate::planning::ObstacleDistanceGrid;
use serde::Serialize;

/// Precision, recall and F1 of the occupied cells of one map against another.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MapAgreement {
    /// Share of the map's occupied cells near an occupied cell of the reference.
    pub precision: f64,
    /// Share of the reference's occupied cells near an occupied cell of the map.
    pub recall: f64,
    /// Harmonic mean of precision and recall.
    pub f1: f64,
    /// The shift of the map that agrees best, metres.
    pub shift_m: (f64, f64),
}

/// Compares `map` with `reference` (any geometry), shifting `map` by up to `max_shift_cells`
/// cells each way; a cell matches when within `tolerance_m` of an occupied cell of the other.
pub fn map_agreement(
    map: &OccupancyGrid,
    reference: &OccupancyGrid,
    tolerance_m: f64,
    max_shift_cells: i64,
) -> Option<MapAgreement> {
    let occupied = |g: &OccupancyGrid| -> Vec<Point2> {
        (0..g.cells().len())
            .filter(|&i| is_occupied(g.cells()[i]))
            .map(|i| g.cell_center(g.cell_at_index(i)))
            .collect()
    };
    let (ours, theirs) = (occupied(map), occupied(reference));
    if ours.is_empty() || theirs.is_empty() {
        return None;
    }
    let (to_ref, to_map) = (
        ObstacleDistanceGrid::exact(reference),
        ObstacleDistanceGrid::exact(map),
    );
    let near = |grid: &OccupancyGrid, distances: &ObstacleDistanceGrid, p: Point2| {
        grid.index(grid.cell_of(p))
            .is_some_and(|i| distances.at_index(i) <= tolerance_m + 1e-9)
    };
    let res = map.resolution_m();
    let mut best: Option<MapAgreement> = None;
    for sy in -max_shift_cells..=max_shift_cells {
        for sx in -max_shift_cells..=max_shift_cells {
            let (dx, dy) = (sx as f64 * res, sy as f64 * res);
            let matched = ours
                .iter()
                .filter(|p| near(reference, &to_ref, Point2::new(p.x + dx, p.y + dy)))
                .count();
            let recalled = theirs
                .iter()
                .filter(|p| near(map, &to_map, Point2::new(p.x - dx, p.y - dy)))
                .count();
            let precision = matched as f64 / ours.len() as f64;
            let recall = recalled as f64 / theirs.len() as f64;
            let f1 = if precision + recall > 0.0 {
                2.0 * precision * recall / (precision + recall)
            } else {
                0.0
            };
            if best.is_none_or(|b| f1 > b.f1) {
                best = Some(MapAgreement {
                    precision,
                    recall,
                    f1,
                    shift_m: (dx, dy),
                });
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Cell;

    fn walls(offset: i64) -> OccupancyGrid {
        let mut g = OccupancyGrid::new(40, 40, 0.05, Point2::default()).expect("grid");
        for i in 5..35 {
            g.set(Cell::new(i + offset, 10), 100);
            g.set(Cell::new(20 + offset, i), 100);
        }
        g
    }

    #[test]
    fn identical_maps_agree_fully_and_shifted_ones_after_alignment() {
        let a = walls(0);
        let same = map_agreement(&a, &a, 0.0, 0).expect("occupied");
        assert_eq!((same.precision, same.recall, same.f1), (1.0, 1.0, 1.0));
        let shifted = walls(2);
        assert!(map_agreement(&shifted, &a, 0.0, 0).expect("occupied").f1 < 0.6);
        let aligned = map_agreement(&shifted, &a, 0.0, 2).expect("occupied");
        assert_eq!(aligned.f1, 1.0);
        assert!((aligned.shift_m.0 + 0.1).abs() < 1e-9);
    }

    #[test]
    fn extra_walls_cost_precision_missing_ones_recall() {
        let a = walls(0);
        let mut more = a.clone();
        for i in 5..35 {
            more.set(Cell::new(i, 30), 100);
        }
        let m = map_agreement(&more, &a, 0.05, 0).expect("occupied");
        assert!(m.precision < 0.8 && m.recall == 1.0);
        let r = map_agreement(&a, &more, 0.05, 0).expect("occupied");
        assert!(r.recall < 0.8 && r.precision == 1.0);
    }
}
