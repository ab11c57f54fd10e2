//! The simulator's `.world` files, and the queries the simulator asks of a world that read.
#![no_main]

use libfuzzer_sys::fuzz_target;
use robot_core::geometry::Point2;
use robot_core::sim::{World, WorldFile};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(file) = WorldFile::parse(text) else {
        return;
    };
    let World::Walls(walls) = &file.world else {
        panic!("a world file is walls");
    };
    assert!(!walls.is_empty());
    assert!(file.start.x.is_finite() && file.start.y.is_finite() && file.start.theta.is_finite());
    let (lo, hi) = file.world.bounds();
    assert!(lo.x <= hi.x && lo.y <= hi.y);
    let at = Point2::new(file.start.x, file.start.y);
    for k in 0..8 {
        if let Some(d) = file.world.ray_distance(at, f64::from(k) * 0.8, 12.0) {
            assert!((0.0..=12.0).contains(&d), "ray distance {d}");
        }
    }
    let _ = file.world.disc_collides(at, 0.1);
});
