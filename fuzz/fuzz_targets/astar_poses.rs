//! The course's A* suite poses files (`N`, then N lines of start, goal and should_exist).
#![no_main]

use libfuzzer_sys::fuzz_target;
use robot_core::planning::course_suite::parse_poses;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(cases) = parse_poses(text) {
        assert!(cases.len() <= text.lines().count());
    }
});
