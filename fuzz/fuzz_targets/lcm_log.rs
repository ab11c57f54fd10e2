//! Robot logs as `botlab slam` reads them (`read_log`: gzip, then LCM or CARMEN), the event
//! reader and the channel counts, on arbitrary bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use robot_core::logs::lcm::{channel_counts, EventReader};
use robot_core::logs::{read_log, LcmChannels};

fuzz_target!(|data: &[u8]| {
    let mut reader = EventReader::new(data);
    let mut events = 0;
    for event in reader.by_ref() {
        let Ok(event) = event else { break };
        assert!(event.offset < data.len());
        events += 1;
    }
    if let Some(tail) = reader.truncated_tail() {
        assert!(tail < data.len());
    }
    if let Ok(counts) = channel_counts(data) {
        assert_eq!(counts.iter().map(|c| c.count).sum::<usize>(), events);
    }
    let channels = LcmChannels {
        baseline: Some("SLAM_POSE".into()),
        ..LcmChannels::default()
    };
    if let Ok(log) = read_log(data, &channels) {
        assert!(log.scans.windows(2).all(|w| w[0].time_us <= w[1].time_us));
        assert!(log
            .odometry
            .windows(2)
            .all(|w| w[0].time_us <= w[1].time_us));
        assert!(log
            .odometry
            .iter()
            .all(|p| p.pose.x.is_finite() && p.pose.theta.is_finite()));
    }
});
