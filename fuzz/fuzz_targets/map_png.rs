//! PNG grids (`OccupancyGrid::from_png`, the simulator's drawn worlds). A PNG that reads as a
//! grid writes back as one that reads to the same cells.
#![no_main]

use libfuzzer_sys::fuzz_target;
use robot_core::geometry::Point2;
use robot_core::grid::OccupancyGrid;

fuzz_target!(|data: &[u8]| {
    let origin = Point2::new(-1.0, 2.0);
    let Ok(grid) = OccupancyGrid::from_png(data, 0.05, origin) else {
        return;
    };
    let png = grid.to_png().expect("a grid encodes");
    let again = OccupancyGrid::from_png(&png, 0.05, origin).expect("a written PNG reads back");
    assert_eq!(again, grid);
});
