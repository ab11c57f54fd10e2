//! The SLAM benchmark's relations files (`t1 t2 x y z roll pitch yaw`).
#![no_main]

use libfuzzer_sys::fuzz_target;
use robot_core::eval::parse_relations;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(relations) = parse_relations(text) {
        for r in relations {
            assert!(r.tolerance_us >= 0);
            assert!(r.motion.x.is_finite() && r.motion.y.is_finite() && r.motion.theta.is_finite());
        }
    }
});
