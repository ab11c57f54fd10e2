//! CARMEN logs (the SLAM benchmark's text format) and their exact timestamps.
#![no_main]

use libfuzzer_sys::fuzz_target;
use robot_core::logs::carmen::{parse_timestamp_us, robot_log, text};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = text(data) else {
        return;
    };
    for token in text.split_whitespace() {
        if let Ok(us) = parse_timestamp_us(token) {
            let sign = if us < 0 { "-" } else { "" };
            let (s, frac) = (us.unsigned_abs() / 1_000_000, us.unsigned_abs() % 1_000_000);
            let printed = format!("{sign}{s}.{frac:06}");
            assert_eq!(parse_timestamp_us(&printed), Ok(us), "{token} → {printed}");
        }
    }
    if let Ok(log) = robot_log(text) {
        assert!(log.scans.windows(2).all(|w| w[0].time_us <= w[1].time_us));
        assert!(log.odometry.windows(2).all(|w| w[0].time_us < w[1].time_us));
    }
});
