//! Each LCM message type the log reader decodes (first byte picks the type), then the rest as
//! its data; an occupancy grid message is also turned into a grid.
#![no_main]

use libfuzzer_sys::fuzz_target;
use robot_core::logs::lcm::{
    LcmMessage, LidarMsg, MaebotEncodersMsg, MbotEncoderMsg, OccupancyGridMsg, Odometry2015Msg,
    PoseXytMsg,
};
use robot_core::logs::lidar_scan;

fuzz_target!(|data: &[u8]| {
    let Some((&kind, data)) = data.split_first() else {
        return;
    };
    match kind % 6 {
        0 => {
            if let Ok(msg) = LidarMsg::decode(data) {
                let n = msg.ranges.len();
                assert!(msg.thetas.len() == n && msg.times.len() == n);
                assert_eq!(data.len(), 8 + 8 + 4 + n * 20);
                let scan = lidar_scan(&msg, true, 40.0);
                assert_eq!(scan.beams.len(), n);
            }
        }
        1 => {
            let _ = PoseXytMsg::decode(data);
        }
        2 => {
            let _ = Odometry2015Msg::decode(data);
        }
        3 => {
            let _ = MbotEncoderMsg::decode(data);
        }
        4 => {
            let _ = MaebotEncodersMsg::decode(data);
        }
        _ => {
            if let Ok(msg) = OccupancyGridMsg::decode(data) {
                if let Ok(grid) = msg.to_grid() {
                    assert_eq!(grid.cells(), &msg.cells[..]);
                }
            }
        }
    }
});
