//! The log readers on the real logs in `tests/data`: the course's LCM logs (2018 Sweep
//! simulator logs, the 2015 Maebot log) and the SLAM benchmark's CARMEN logs with their
//! relations files.

use robot_core::grid::OccupancyGrid;
use robot_core::logs::carmen::{parse_timestamp_us, timestamp_resolution_us};
use robot_core::logs::lcm::{
    self, channel_counts, EventReader, LcmMessage, MaebotEncodersMsg, MbotEncoderMsg,
    OccupancyGridMsg,
};
use robot_core::logs::{read_carmen, read_lcm, read_log, LcmChannels, LogError, RobotLog};
use robot_core::scan::{pose_at, LidarScan, StampedPose};

mod common;

use common::bytes;

fn count(bytes: &[u8], channel: &str) -> usize {
    let counts = channel_counts(bytes).expect("channels");
    counts
        .iter()
        .find(|c| c.name == channel)
        .map_or(0, |c| c.count)
}

fn assert_sorted(what: &str, times: impl Iterator<Item = i64>) {
    let times: Vec<i64> = times.collect();
    assert!(
        times.windows(2).all(|w| w[0] < w[1]),
        "{what}: times not strictly increasing"
    );
}

/// Ranges are numbers in [0, max]; beams in (−π, π]; beam times ordered within a scan.
fn assert_plausible_scans(scans: &[LidarScan], beams: std::ops::RangeInclusive<usize>) {
    assert_sorted("scans", scans.iter().map(|s| s.time_us));
    for s in scans {
        assert!(beams.contains(&s.beams.len()), "{} beams", s.beams.len());
        for b in &s.beams {
            assert!(
                b.range_m >= 0.0 && b.range_m <= s.max_range_m * 1.05,
                "range {}",
                b.range_m
            );
            let pi = std::f32::consts::PI;
            assert!(b.angle_rad > -pi - 1e-6 && b.angle_rad <= pi + 1e-6);
        }
        assert!(s.beams.windows(2).all(|w| w[0].time_us <= w[1].time_us));
        assert!(s.beams.iter().filter(|b| s.is_return(b)).count() > s.beams.len() / 2);
    }
}

/// Fraction of scan endpoints, placed with `poses`, that land within a cell of an occupied
/// cell of the staff map: near 1 only if the beam angle convention is right.
fn map_agreement(log: &RobotLog, poses: &[StampedPose], map: &OccupancyGrid) -> f64 {
    let (mut hits, mut total) = (0usize, 0usize);
    for scan in &log.scans {
        let Some(pose) = pose_at(poses, scan.time_us) else {
            continue;
        };
        for b in scan
            .beams
            .iter()
            .filter(|b| scan.is_return(b) && b.range_m > 0.05)
        {
            let angle = pose.theta + f64::from(b.angle_rad);
            let r = f64::from(b.range_m);
            let end = robot_core::geometry::Point2::new(
                pose.x + r * angle.cos(),
                pose.y + r * angle.sin(),
            );
            let c = map.cell_of(end);
            if !map.contains(c) {
                continue;
            }
            total += 1;
            let near = (-1..=1).any(|dx| {
                (-1..=1).any(|dy| {
                    let n = robot_core::grid::Cell::new(c.x + dx, c.y + dy);
                    map.get(n).is_some_and(|v| v > 0)
                })
            });
            hits += usize::from(near);
        }
    }
    hits as f64 / total.max(1) as f64
}

fn staff_map(path: &str) -> OccupancyGrid {
    let text = String::from_utf8(bytes(path)).expect("text");
    OccupancyGrid::from_map_str(&text).expect("map")
}

fn check_sweep_log(name: &str, scans: usize, odometry: usize, truth: usize) {
    let raw = bytes(&format!("lcm/{name}.log"));
    let channels = LcmChannels {
        baseline: Some("SLAM_POSE".into()),
        ..LcmChannels::default()
    };
    let log = read_lcm(&raw, &channels).expect("log");
    assert_eq!(log.scans.len(), scans);
    assert_eq!(count(&raw, "LIDAR"), scans);
    // Every ODOMETRY message is in the log twice; the reader keeps one of each.
    assert_eq!(count(&raw, "ODOMETRY"), odometry);
    assert_eq!(log.odometry.len(), odometry / 2);
    let dropped = format!(
        "dropped {} odometry messages repeating the one before (same time and pose)",
        odometry / 2
    );
    assert_eq!(log.warnings, [dropped]);
    assert_eq!(log.truth.len(), truth);
    assert_eq!(count(&raw, "TRUE_POSE"), truth);
    // The staff SLAM's poses, about one per scan.
    assert_eq!(log.baseline.len(), count(&raw, "SLAM_POSE"));
    assert!((scans - 10..=scans).contains(&log.baseline.len()));
    assert_plausible_scans(&log.scans, 207..=210);
    // The Sweep's logged beam times span under a millisecond: when the driver read the beams
    // out, not when they were measured. The reader spreads them over the rotation that ends at
    // the scan's time (~200 ms).
    for s in &log.scans {
        let (first, last) = s.time_span_us();
        assert!(
            last == s.time_us && (100_000..1_000_000).contains(&(last - first)),
            "{}",
            last - first
        );
    }
    let logged = read_lcm(
        &raw,
        &LcmChannels {
            spread_beams_over_rotation: false,
            ..LcmChannels::default()
        },
    )
    .expect("log");
    for s in &logged.scans {
        let (first, last) = s.time_span_us();
        assert!(
            first >= s.time_us && last - first < 1_000,
            "{}",
            last - first
        );
    }
    // Thetas run from just under 2π down to 0 in measurement order; one beam of one scan in
    // the drive-square log is out of order (a glitch in the data).
    let mut out_of_order = 0;
    for event in EventReader::new(&raw) {
        let event = event.expect("event");
        if event.channel != "LIDAR" {
            continue;
        }
        let thetas = lcm::LidarMsg::decode(event.data).expect("lidar").thetas;
        out_of_order += thetas.windows(2).filter(|w| w[1] >= w[0]).count();
        assert!(thetas
            .iter()
            .all(|&t| (-1e-6..std::f32::consts::TAU).contains(&t)));
    }
    assert!(out_of_order <= 1, "{out_of_order}");

    // Thetas are clockwise: the endpoints placed with the true poses fall on the staff map's
    // walls, and fall off them with the opposite convention.
    let map = staff_map(&format!("lcm/{name}.map"));
    let cw = map_agreement(&log, &log.truth, &map);
    let ccw_channels = LcmChannels {
        lidar_clockwise: false,
        ..LcmChannels::default()
    };
    let ccw = map_agreement(
        &read_lcm(&raw, &ccw_channels).expect("log"),
        &log.truth,
        &map,
    );
    assert!(cw > 0.85 && ccw < cw - 0.05, "cw {cw:.3}, ccw {ccw:.3}");

    // The encoders decode with the logged (int16-delta) layout, and the SLAM maps match the
    // staff map's geometry.
    let mut encoders = 0;
    let mut last_map = None;
    for event in EventReader::new(&raw) {
        let event = event.expect("event");
        match event.channel {
            "MBOT_ENCODERS" => {
                MbotEncoderMsg::decode(event.data).expect("encoder");
                encoders += 1;
            }
            "SLAM_MAP" => last_map = Some(OccupancyGridMsg::decode(event.data).expect("map")),
            _ => {}
        }
    }
    assert_eq!(encoders, count(&raw, "MBOT_ENCODERS"));
    let slam = last_map.expect("a SLAM_MAP").to_grid().expect("grid");
    assert_eq!((slam.width(), slam.height()), (map.width(), map.height()));
    assert_eq!(slam.resolution_m() as f32, map.resolution_m() as f32);
    assert_eq!(slam.origin(), map.origin());
}

#[test]
fn sweep_drive_square() {
    check_sweep_log("sweep_drive_square_10mx10m_5cm", 125, 1240, 2428);
}

#[test]
fn sweep_convex() {
    check_sweep_log("sweep_convex_10mx10m_5cm", 133, 1324, 2543);
}

#[test]
fn maebot_convex_2015() {
    let raw = bytes("lcm/maebot_convex_2015.log");
    let channels = LcmChannels {
        lidar: "RPLIDAR_LASER".into(),
        odometry: "SLAM_POSE".into(),
        truth: None,
        baseline: None,
        lidar_clockwise: true,
        max_range_m: 6.0,
        // The RPLIDAR stamps its beams itself.
        spread_beams_over_rotation: false,
    };
    let log = read_lcm(&raw, &channels).expect("log");
    assert_eq!(log.scans.len(), 459);
    assert_eq!(log.odometry.len(), 457);
    assert!(log.truth.is_empty() && log.warnings.is_empty());
    assert_plausible_scans(&log.scans, 280..=320);
    // The RPLIDAR's beam times are real: a scan spans about 150 ms.
    for s in &log.scans {
        let (first, last) = s.time_span_us();
        assert!(
            (100_000..200_000).contains(&(last - first)),
            "{}",
            last - first
        );
    }
    let map = staff_map("lcm/maebot_convex_2015.map");
    let agreement = map_agreement(&log, &log.odometry, &map);
    assert!(agreement > 0.9, "{agreement:.3}");

    let mut ticks = Vec::new();
    for event in EventReader::new(&raw) {
        let event = event.expect("event");
        if event.channel == "MAEBOT_ENCODERS" {
            ticks.push(MaebotEncodersMsg::decode(event.data).expect("encoders"));
        }
    }
    assert_eq!(ticks.len(), 3422);
    assert_sorted("encoders", ticks.iter().map(|t| t.utime));
    let moved = ticks.last().zip(ticks.first()).map(|(l, f)| {
        (
            l.left_ticks_total - f.left_ticks_total,
            l.right_ticks_total - f.right_ticks_total,
        )
    });
    assert!(moved.is_some_and(|(l, r)| l != 0 && r != 0), "{moved:?}");

    // The 2018 defaults name channels this log lacks.
    let err = read_lcm(&raw, &LcmChannels::default()).expect_err("no LIDAR");
    assert!(matches!(err, LogError::MissingChannel { .. }));
    assert_eq!(
        err.to_string(),
        "channel LIDAR not in log; channels: MAEBOT_ENCODERS (3422), MAEBOT_IMU (1376), \
         RPLIDAR_LASER (459), SLAM_POSE (457)"
    );
    let fingerprint = channel_counts(&raw)
        .expect("channels")
        .into_iter()
        .find(|c| c.name == "RPLIDAR_LASER")
        .and_then(|c| c.fingerprint);
    assert_eq!(fingerprint, Some(lcm::types::LIDAR_T.fingerprint()));
}

/// Relations-file timestamps (`t1 t2 …` per line), as text.
fn relation_stamps(path: &str) -> Vec<String> {
    let text = String::from_utf8(bytes(path)).expect("text");
    text.lines()
        .flat_map(|l| l.split_whitespace().take(2).map(str::to_owned))
        .collect()
}

/// How many stamps equal a scan time exactly, and the worst distance to the nearest scan in
/// units of the stamp's own resolution.
fn match_relations(log: &RobotLog, stamps: &[String]) -> (usize, f64) {
    let times: Vec<i64> = log.scans.iter().map(|s| s.time_us).collect();
    let mut exact = 0;
    let mut worst: f64 = 0.0;
    for stamp in stamps {
        let t = parse_timestamp_us(stamp).expect("stamp");
        let i = times.partition_point(|&s| s < t);
        let near = [i.checked_sub(1), Some(i)]
            .into_iter()
            .flatten()
            .filter_map(|j| times.get(j))
            .map(|&s| (s - t).abs())
            .min()
            .expect("scans");
        exact += usize::from(near == 0);
        worst = worst.max(near as f64 / timestamp_resolution_us(stamp) as f64);
    }
    (exact, worst)
}

#[test]
fn mit_csail() {
    let log = read_carmen(&bytes("carmen/mit-csail.clf")).expect("log");
    assert_eq!(log.scans.len(), 1988);
    assert_eq!(log.odometry.len(), 1988);
    assert!(
        log.truth.is_empty() && log.warnings.is_empty(),
        "{:?}",
        log.warnings
    );
    assert!(log
        .scans
        .iter()
        .all(|s| s.beams.len() == 361 && s.max_range_m == 80.0));
    assert_plausible_scans(&log.scans, 361..=361);
    let no_returns = log
        .scans
        .iter()
        .flat_map(|s| &s.beams)
        .filter(|b| b.range_m >= 80.0);
    assert!(no_returns.clone().all(|b| b.range_m == 81.91));
    assert!(no_returns.count() > 10_000);

    // The relations file rounds the log's stamps to 10 µs (and ties either way, as a float
    // printed with %.5f does): each stamp is within half a step of a scan, not always equal.
    let stamps = relation_stamps("carmen/mit-csail.relations");
    assert_eq!(stamps.len(), 2344);
    assert!(stamps.iter().all(|s| timestamp_resolution_us(s) == 10));
    let (exact, worst) = match_relations(&log, &stamps);
    assert!(worst <= 0.5, "worst {worst}");
    assert!(exact < stamps.len(), "{exact}");
}

#[test]
fn intel() {
    let raw = bytes("carmen/intel.log.gz");
    let log = read_log(&raw, &LcmChannels::default()).expect("log");
    assert_eq!(log.scans.len(), 13631);
    assert!(log.truth.is_empty());
    // The last scan comes after the last ODOM line.
    assert_eq!(
        log.warnings,
        ["1 scans without a pose of their own lie outside the ODOM lines' time span"]
    );
    assert_plausible_scans(&log.scans, 180..=180);
    assert!(log.scans.iter().all(|s| s.max_range_m == 80.0));
    let first = &log.scans[0].beams;
    assert!((first[0].angle_rad + std::f32::consts::FRAC_PI_2).abs() < 1e-5);
    assert!((first[179].angle_rad - std::f32::consts::FRAC_PI_2).abs() < 1e-3);

    // ODOM lines and the scans' interpolated poses, one per time.
    let text = String::from_utf8(
        robot_core::logs::decompress_if_gzip(&raw)
            .expect("gzip")
            .into_owned(),
    )
    .expect("text");
    let odom = text.lines().filter(|l| l.starts_with("ODOM ")).count();
    assert_eq!(odom, 26915);
    assert!(log.odometry.len() >= odom && log.odometry.len() <= odom + 13631);
    assert_sorted("odometry", log.odometry.iter().map(|p| p.time_us));
    let posed = log.scans.iter().filter(|s| {
        log.odometry
            .binary_search_by_key(&s.time_us, |p| p.time_us)
            .is_ok()
    });
    assert_eq!(posed.count(), 13630);

    let stamps = relation_stamps("carmen/intel.relations");
    assert_eq!(stamps.len(), 5968);
    assert_eq!(match_relations(&log, &stamps), (stamps.len(), 0.0));
}
