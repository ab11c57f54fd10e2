//! Moving AI benchmark maps and, against the map that read, its scenario files: the input
//! is the map, a NUL byte, and the scenarios.
#![no_main]

use libfuzzer_sys::fuzz_target;
use robot_core::planning::movingai::{parse_map, parse_scenarios};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let (map, scen) = text.split_once('\0').unwrap_or((text, ""));
    let Ok(grid) = parse_map(map) else {
        return;
    };
    if let Ok(scenarios) = parse_scenarios(scen, &grid) {
        for s in scenarios {
            for p in [s.start_point(&grid), s.goal_point(&grid)] {
                let cell = grid.cell_of(p);
                assert!(grid.contains(cell), "{s:?} lies outside the grid");
            }
        }
    }
});
