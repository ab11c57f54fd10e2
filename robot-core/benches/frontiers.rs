//! Frontier detection on the map exploration works on: the runtime's 10 m × 10 m grid at 5 cm
//! with the built-in maze half known. `cargo bench -p robot-core --bench frontiers`.
//!
//! A detection is two passes: path distances from the robot over the whole map (which change
//! with every move of the robot, so they cannot be limited to where the map changed), and the
//! scan for frontier cells and their clusters (which could be). Both are timed, to say what
//! limiting the scan to the changed region would save.

use robot_core::eval::Summary;
use robot_core::exploration::{find_frontiers, path_distances, FrontierConfig};
use robot_core::geometry::Point2;
use robot_core::grid::OccupancyGrid;
use robot_core::sim::WorldFile;
use std::hint::black_box;
use std::time::Instant;

/// The maze as the runtime's map would hold it with everything beyond x = 1.5 m still unknown.
fn half_known_maze() -> (OccupancyGrid, Point2) {
    let maze = WorldFile::parse(include_str!("../../static/worlds/maze.world")).expect("the maze");
    let truth = maze.world.rasterize(0.05).expect("raster");
    let mut map = OccupancyGrid::new(200, 200, 0.05, Point2::new(-5.0, -5.0)).expect("grid");
    for i in 0..truth.cells().len() {
        let p = truth.cell_center(truth.cell_at_index(i));
        if p.x < 1.5 {
            map.set(map.cell_of(p), truth.cells()[i]);
        }
    }
    (map, maze.start.position())
}

fn time_ms(mut f: impl FnMut()) -> Summary {
    let samples: Vec<f64> = (0..200)
        .map(|_| {
            let started = Instant::now();
            f();
            started.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    Summary::of(&samples).expect("samples")
}

fn main() {
    let (map, robot) = half_known_maze();
    let config = FrontierConfig {
        clearance_m: 0.18,
        ..FrontierConfig::default()
    };
    let found = find_frontiers(&map, robot, &config);
    assert!(
        !found.frontiers.is_empty(),
        "the half-known maze has frontiers"
    );
    let whole = time_ms(|| {
        black_box(find_frontiers(black_box(&map), robot, &config));
    });
    let distances = time_ms(|| {
        black_box(path_distances(black_box(&map), robot, config.clearance_m));
    });
    println!(
        "frontier detection, 200 × 200 map, maze half known ({} frontiers): median {:.2} ms (max {:.2}); of it path distances {:.2} ms, the frontier scan {:.2} ms",
        found.frontiers.len(),
        whole.median,
        whole.max,
        distances.median,
        (whole.median - distances.median).max(0.0)
    );
}
