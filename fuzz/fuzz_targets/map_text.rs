//! The course's `.map` text format. A map that reads writes back as text that reads again to
//! the same cells, and writing that is a fixed point (the header's numbers are printed as C++
//! prints a double, six significant digits, so only the second write must equal the first).
#![no_main]

use libfuzzer_sys::fuzz_target;
use robot_core::grid::OccupancyGrid;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(grid) = OccupancyGrid::from_map_str(text) else {
        return;
    };
    let written = grid.to_map_string();
    let again = OccupancyGrid::from_map_str(&written)
        .unwrap_or_else(|e| panic!("a written map does not read back: {e}\n{written}"));
    assert_eq!(
        (again.width(), again.height()),
        (grid.width(), grid.height())
    );
    assert_eq!(again.cells(), grid.cells());
    assert_eq!(again.to_map_string(), written);
});
