//! Moving AI benchmark: botlab's planner against the `pathfinding` crate's generic A* on the
//! same queries, in the same run. `cargo bench -p robot-core --bench movingai`.

use robot_core::eval::Summary;
use robot_core::grid::{is_occupied, Cell, OccupancyGrid, NEIGHBOURS_8};
use robot_core::planning::movingai::{self, Scenario};
use robot_core::planning::Planner;
use std::time::Instant;

const REPEATS: usize = 5;
/// Fixed-point scale of the integer costs `pathfinding` needs (costs must be `Ord`).
const SCALE: f64 = 1e6;

struct Row {
    times_us: Summary,
    mismatches: usize,
}

fn summarise(times_us: &[f64], mismatches: usize) -> Row {
    Row {
        times_us: Summary::of(times_us).expect("every map has scenarios"),
        mismatches,
    }
}

fn mismatch(length: f64, s: &Scenario) -> bool {
    (length - s.optimal_length).abs() / s.optimal_length.max(1.0) > 1e-4
}

fn botlab(grid: &OccupancyGrid, scenarios: &[Scenario]) -> Row {
    let mut planner = Planner::new(
        grid,
        &movingai::benchmark_robot(),
        movingai::benchmark_config(),
    )
    .expect("valid config");
    let (mut times, mut mismatches) = (Vec::new(), 0);
    for _ in 0..REPEATS {
        for s in scenarios {
            let (a, b) = (s.start_point(grid), s.goal_point(grid));
            let started = Instant::now();
            let path = planner.plan(a, b);
            times.push(started.elapsed().as_secs_f64() * 1e6);
            mismatches += usize::from(path.map_or(true, |p| mismatch(p.grid_length_m, s)));
        }
    }
    summarise(&times, mismatches / REPEATS)
}

fn pathfinding_astar(grid: &OccupancyGrid, scenarios: &[Scenario]) -> Row {
    let free = |x: i64, y: i64| grid.get(Cell::new(x, y)).is_some_and(|v| !is_occupied(v));
    let straight = SCALE as u64;
    let diagonal = (std::f64::consts::SQRT_2 * SCALE).round() as u64;
    let (mut times, mut mismatches) = (Vec::new(), 0);
    for _ in 0..REPEATS {
        for s in scenarios {
            let (a, b) = (
                grid.cell_of(s.start_point(grid)),
                grid.cell_of(s.goal_point(grid)),
            );
            let started = Instant::now();
            let result = pathfinding::directed::astar::astar(
                &(a.x, a.y),
                |&(x, y)| {
                    let mut next = Vec::with_capacity(8);
                    for (dx, dy) in NEIGHBOURS_8 {
                        let (nx, ny) = (x + dx, y + dy);
                        let diagonal_ok =
                            dx == 0 || dy == 0 || (free(x + dx, y) && free(x, y + dy));
                        if free(nx, ny) && diagonal_ok {
                            next.push((
                                (nx, ny),
                                if dx == 0 || dy == 0 {
                                    straight
                                } else {
                                    diagonal
                                },
                            ));
                        }
                    }
                    next
                },
                |&(x, y)| {
                    let (dx, dy) = ((x - b.x).unsigned_abs(), (y - b.y).unsigned_abs());
                    dx.max(dy) * straight + dx.min(dy) * (diagonal - straight)
                },
                |&n| n == (b.x, b.y),
            );
            times.push(started.elapsed().as_secs_f64() * 1e6);
            mismatches += usize::from(result.is_none_or(|(_, c)| mismatch(c as f64 / SCALE, s)));
        }
    }
    summarise(&times, mismatches / REPEATS)
}

fn main() {
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/movingai");
    println!("Moving AI, {REPEATS} passes over every scenario, µs per query");
    println!(
        "{:<9} {:>9} {:<22} {:>9} {:>9} {:>9} {:>10}",
        "map", "scenarios", "planner", "mean", "median", "max", "mismatches"
    );
    for name in ["arena", "den312d", "lak303d"] {
        let read = |file: String| std::fs::read_to_string(data.join(&file)).expect("bundled data");
        let grid = movingai::parse_map(&read(format!("{name}.map"))).expect("valid map");
        let scenarios = movingai::parse_scenarios(&read(format!("{name}.map.scen")), &grid)
            .expect("valid scen");
        for (planner, row) in [
            ("botlab (JPS)", botlab(&grid, &scenarios)),
            ("pathfinding::astar", pathfinding_astar(&grid, &scenarios)),
        ] {
            println!(
                "{name:<9} {:>9} {planner:<22} {:>9.1} {:>9.1} {:>9.1} {:>10}",
                scenarios.len(),
                row.times_us.mean,
                row.times_us.median,
                row.times_us.max,
                row.mismatches
            );
        }
    }
}
