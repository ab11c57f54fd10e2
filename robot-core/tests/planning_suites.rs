//! Golden-data tests of the grid and the planner on the real suites in `tests/data`: the
//! course's A* suite and the Moving AI benchmark.

use robot_core::grid::OccupancyGrid;
use robot_core::planning::course_suite::{self, COURSE_ROBOT_RADIUS_M};
use robot_core::planning::{movingai, Planner, PlannerConfig, SearchKernel};
use robot_core::robot::RobotGeometry;

mod common;

fn read(path: &str) -> String {
    String::from_utf8(common::bytes(path)).unwrap_or_else(|e| panic!("{path}: {e}"))
}

const SUITE: [&str; 6] = ["convex", "empty", "filled", "maze", "narrow", "wide"];

/// Every suite map is written back byte for byte, except that `wide.map` has one doubled
/// space on line 152 (edited by hand, not by the course's writer), which the writer
/// normalises; its grid still round-trips exactly.
#[test]
fn suite_maps_round_trip_byte_for_byte() {
    for name in SUITE {
        let text = read(&format!("astar/{name}.map"));
        let grid = OccupancyGrid::from_map_str(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
        let written = grid.to_map_string();
        let expected = if name == "wide" {
            assert_eq!(text.matches("  ").count(), 1);
            text.replace("  ", " ")
        } else {
            text
        };
        assert!(written == expected, "{name}.map does not round-trip");
        assert_eq!(OccupancyGrid::from_map_str(&written), Ok(grid));
    }
}

fn run_suite(config: PlannerConfig) {
    for name in SUITE {
        let grid = OccupancyGrid::from_map_str(&read(&format!("astar/{name}.map"))).expect("map");
        let cases =
            course_suite::parse_poses(&read(&format!("astar/{name}_poses.txt"))).expect("poses");
        let mut planner =
            Planner::new(&grid, &RobotGeometry::default(), config.clone()).expect("config");
        for (i, case) in cases.iter().enumerate() {
            let path = planner.plan(case.start, case.goal);
            let waypoints = path
                .as_ref()
                .map(|p| p.waypoints.clone())
                .unwrap_or_default();
            let verdict = course_suite::judge(&grid, case.goal, &waypoints, COURSE_ROBOT_RADIUS_M);
            assert!(
                verdict.passes(case),
                "{name} case {i}: {verdict:?} for {case:?} ({:?})",
                path.err()
            );
            if let Ok(path) = path {
                let clearance = course_suite::min_clearance_m(&grid, &path.waypoints, 1.0);
                assert!(
                    clearance >= COURSE_ROBOT_RADIUS_M,
                    "{name} case {i}: a segment passes {clearance} m from an obstacle"
                );
                assert_eq!(path.waypoints[0], case.start);
                assert_eq!(path.waypoints.last(), Some(&case.goal));
            }
        }
    }
}

#[test]
fn course_suite_passes_with_segment_clearance() {
    run_suite(PlannerConfig::default());
}

#[test]
fn course_suite_passes_with_simplified_paths() {
    run_suite(PlannerConfig {
        simplify_path: true,
        ..PlannerConfig::default()
    });
}

#[test]
fn course_suite_passes_with_brushfire_distances() {
    run_suite(PlannerConfig {
        distance_transform: robot_core::planning::DistanceTransform::Brushfire,
        ..PlannerConfig::default()
    });
}

#[test]
fn movingai_scenarios_get_their_optimal_length() {
    for name in ["arena", "den312d", "lak303d"] {
        let grid = movingai::parse_map(&read(&format!("movingai/{name}.map"))).expect("map");
        let scenarios =
            movingai::parse_scenarios(&read(&format!("movingai/{name}.map.scen")), &grid)
                .expect("scen");
        let point = movingai::benchmark_robot();
        let mut planner =
            Planner::new(&grid, &point, movingai::benchmark_config()).expect("config");
        for (i, s) in scenarios.iter().enumerate() {
            let path = planner
                .plan(s.start_point(&grid), s.goal_point(&grid))
                .unwrap_or_else(|e| panic!("{name} scenario {i}: {e}"));
            let error = (path.grid_length_m - s.optimal_length).abs() / s.optimal_length.max(1.0);
            assert!(
                error <= 1e-4,
                "{name} scenario {i}: length {} vs optimal {}",
                path.grid_length_m,
                s.optimal_length
            );
        }
    }
}

/// The A* kernel and jump point search find equally long paths.
#[test]
fn jump_point_search_agrees_with_astar_on_den312d() {
    let grid = movingai::parse_map(&read("movingai/den312d.map")).expect("map");
    let scenarios =
        movingai::parse_scenarios(&read("movingai/den312d.map.scen"), &grid).expect("scen");
    let point = movingai::benchmark_robot();
    let mut jps = Planner::new(&grid, &point, movingai::benchmark_config()).expect("config");
    let mut astar = Planner::new(
        &grid,
        &point,
        PlannerConfig {
            search: SearchKernel::AStar,
            ..movingai::benchmark_config()
        },
    )
    .expect("config");
    for s in &scenarios {
        let (a, b) = (s.start_point(&grid), s.goal_point(&grid));
        let (j, x) = (
            jps.plan(a, b).expect("jps"),
            astar.plan(a, b).expect("astar"),
        );
        assert!((j.grid_length_m - x.grid_length_m).abs() < 1e-9);
        assert!(j.expansions <= x.expansions);
    }
}
