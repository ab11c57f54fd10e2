//! SLAM on the course's real logs, measured against their ground truth and staff maps, and on
//! the starts of the MIT CSAIL and Intel benchmark logs against their relations.

use robot_core::eval::{
    fit_truth_offset, map_agreement, parse_relations, relations_error, trajectory_error,
};
use robot_core::grid::OccupancyGrid;
use robot_core::logs::{read_log, LcmChannels, RobotLog};
use robot_core::scan::{pose_at, reframe};
use robot_core::slam::{
    estimate_scan_latency, replay, Replay, ScanLatencyConfig, SlamConfig, SlamMode, Start,
};

mod common;

use common::bytes;

fn staff_map(name: &str) -> OccupancyGrid {
    let text = String::from_utf8(bytes(&format!("lcm/{name}.map"))).expect("text");
    OccupancyGrid::from_map_str(&text).expect("map")
}

/// A Sweep log with the staff SLAM's poses.
fn read_sweep_log(name: &str) -> RobotLog {
    let channels = LcmChannels {
        baseline: Some("SLAM_POSE".into()),
        ..LcmChannels::default()
    };
    read_log(&bytes(&format!("lcm/{name}.log")), &channels).expect("log")
}

/// A Sweep log with its truth re-timed on the odometry's clock, or at its constant rate when
/// the robot never moves.
fn sweep_log(name: &str) -> RobotLog {
    let mut log = read_sweep_log(name);
    log.retime_truth();
    log
}

fn run(log: &RobotLog, mode: SlamMode, map: OccupancyGrid) -> Replay {
    let start = log.truth_at_start().expect("truth at the start");
    replay(
        &log.scans,
        &log.odometry,
        Some(&log.truth),
        mode,
        SlamConfig::default(),
        map,
        Start::At(start),
    )
}

fn empty_like(map: &OccupancyGrid) -> OccupancyGrid {
    OccupancyGrid::new(map.width(), map.height(), map.resolution_m(), map.origin()).expect("grid")
}

fn rms(log: &RobotLog, replay: &Replay) -> f64 {
    trajectory_error(&replay.estimates, &log.truth)
        .expect("overlap")
        .rms_pos_m
}

#[test]
fn convex_log_full_slam_and_localization_meet_the_targets() {
    let name = "sweep_convex_10mx10m_5cm";
    let (log, map) = (sweep_log(name), staff_map(name));
    let full = run(&log, SlamMode::Full, empty_like(&map));
    assert!(rms(&log, &full) <= 0.03, "full SLAM {}", rms(&log, &full));
    let localized = run(&log, SlamMode::LocalizationOnly, map);
    assert!(
        rms(&log, &localized) <= 0.02,
        "localization {}",
        rms(&log, &localized)
    );
}

#[test]
fn convex_log_global_localization_finds_the_robot() {
    let name = "sweep_convex_10mx10m_5cm";
    let (log, map) = (sweep_log(name), staff_map(name));
    let mut config = SlamConfig::default();
    config.filter.particles = 5000;
    let global = replay(
        &log.scans,
        &log.odometry,
        Some(&log.truth),
        SlamMode::LocalizationOnly,
        config,
        map,
        Start::Global,
    );
    let error = trajectory_error(&global.estimates[5..], &log.truth).expect("overlap");
    assert!(error.max_pos_m < 0.05, "after the burn-in: {error:?}");
}

/// As logged: the truth's tracked point in the motion-capture room's frame, which is neither
/// where SLAM puts the robot nor the staff map's frame (the targets are checked below, where
/// they apply).
#[test]
fn drive_square_log_tracks_the_truth_and_maps_like_the_staff() {
    let name = "sweep_drive_square_10mx10m_5cm";
    let (log, map) = (sweep_log(name), staff_map(name));
    let odometry_only = run(&log, SlamMode::ActionOnly, empty_like(&map));
    let full = run(&log, SlamMode::Full, empty_like(&map));
    assert!(rms(&log, &full) <= 0.055, "full SLAM {}", rms(&log, &full));
    assert!(rms(&log, &full) < rms(&log, &odometry_only));
    let localized = run(&log, SlamMode::LocalizationOnly, map.clone());
    assert!(
        rms(&log, &localized) <= 0.05,
        "localization {}",
        rms(&log, &localized)
    );
    assert_eq!(localized.map, map, "localization-only leaves the map alone");
    let mapped = run(&log, SlamMode::MappingOnly, empty_like(&map));
    let agreement = map_agreement(&mapped.map, &map, 0.05, 2).expect("occupied cells");
    assert!(agreement.f1 >= 0.85, "mapping-only F1 {agreement:?}");
    let full_agreement = map_agreement(&full.map, &map, 0.05, 2).expect("occupied cells");
    assert!(full_agreement.f1 >= 0.9, "full SLAM F1 {full_agreement:?}");
}

/// The truth re-expressed in the frame of the robot's start, where SLAM then starts at the
/// origin.
fn reframed_at_start(log: &mut RobotLog) {
    let origin = log.truth_at_start().expect("truth at the start");
    reframe(&mut log.truth, origin);
}

/// The staff SLAM started at the origin (its `SLAM_POSE` is zero until the robot moves), so
/// its map is in the frame of the robot's start. The convex log's robot never moves: as
/// logged, localization's heading error is just the truth's start heading (1.3°); in the
/// start frame it vanishes.
#[test]
fn convex_staff_map_is_in_the_frame_of_the_robot_s_start() {
    let name = "sweep_convex_10mx10m_5cm";
    let (mut log, map) = (sweep_log(name), staff_map(name));
    let heading = |log: &RobotLog, replay: &Replay| {
        trajectory_error(&replay.estimates, &log.truth)
            .expect("overlap")
            .rms_theta_rad
    };
    let as_logged = heading(&log, &run(&log, SlamMode::LocalizationOnly, map.clone()));
    assert!(as_logged > 0.015, "{as_logged} rad");
    reframed_at_start(&mut log);
    let localized = run(&log, SlamMode::LocalizationOnly, map);
    assert!(
        heading(&log, &localized) < 0.005,
        "{} rad",
        heading(&log, &localized)
    );
    assert!(rms(&log, &localized) <= 0.02, "{} m", rms(&log, &localized));
}

/// Measured as `botlab slam` measures by default: the odometry on the scans' clock, the truth
/// moved to the robot's centre of rotation (about 2.7 cm from the tracked point, fitted from
/// the truth and the odometry alone; the scans, matched on the map built at the truth's
/// poses, also fit best with y between 1 and 2 cm) and in the frame of the robot's start (the
/// staff map's). There both targets hold, and the staff SLAM's own poses are off by over 1.6×
/// as much.
#[test]
fn drive_square_meets_the_targets_at_the_centre_of_rotation_in_the_staff_map_frame() {
    let name = "sweep_drive_square_10mx10m_5cm";
    let map = staff_map(name);
    let logged = sweep_log(name);
    let as_logged = rms(&logged, &run(&logged, SlamMode::Full, empty_like(&map)));
    let mut log = read_sweep_log(name);
    let latency = estimate_scan_latency(&log.scans, &log.odometry, &ScanLatencyConfig::default())
        .expect("the robot turns");
    log.delay_odometry((latency.latency_s * 1e6).round() as i64);
    log.retime_truth();
    let fit = fit_truth_offset(&log.truth, &log.odometry, 400_000).expect("the robot turns");
    assert!(
        (0.01..=0.025).contains(&fit.offset_m.x) && (0.01..=0.025).contains(&fit.offset_m.y),
        "{fit:?}"
    );
    log.move_truth(fit.offset_m);
    reframed_at_start(&mut log);
    let full = rms(&log, &run(&log, SlamMode::Full, empty_like(&map)));
    let localized = rms(&log, &run(&log, SlamMode::LocalizationOnly, map));
    let staff = trajectory_error(&log.baseline, &log.truth)
        .expect("the log has SLAM_POSE")
        .rms_pos_m;
    assert!(full <= 0.03, "full SLAM {full} m");
    assert!(full < 0.6 * as_logged, "{full} vs {as_logged} m as logged");
    assert!(localized <= 0.02, "localization {localized} m");
    assert!(localized.max(full) < 0.6 * staff, "the staff's {staff} m");
}

#[test]
fn mit_csail_start_beats_odometry_on_the_relations() {
    let log = read_log(&bytes("carmen/mit-csail.clf"), &LcmChannels::default()).expect("log");
    let text = String::from_utf8(bytes("carmen/mit-csail.relations")).expect("text");
    let relations = parse_relations(&text).expect("relations");
    let scans = &log.scans[..1200];
    let t = scans[0].time_span_us().1;
    let start = pose_at(&log.odometry, t).expect("odometry");
    let map = OccupancyGrid::around(log.odometry.iter().map(|p| p.pose.position()), 25.0, 0.05)
        .expect("grid");
    let run = |mode| {
        replay(
            scans,
            &log.odometry,
            None,
            mode,
            SlamConfig::default(),
            map.clone(),
            Start::At(start),
        )
    };
    let (slam, odometry) = (run(SlamMode::Full), run(SlamMode::ActionOnly));
    let error = |r: &Replay| relations_error(&r.estimates, &relations).expect("relations in range");
    let (s, o) = (error(&slam), error(&odometry));
    assert!(s.used > 200);
    assert!(s.translation_m.mean < 0.06, "{:?}", s.translation_m);
    assert!(
        s.translation_m.mean < 0.7 * o.translation_m.mean,
        "{:?} vs {:?}",
        s.translation_m,
        o.translation_m
    );
}

#[test]
fn mit_csail_scans_are_stamped_late_and_intel_scans_are_not() {
    let latency = |name: &str| {
        let log = read_log(&bytes(name), &LcmChannels::default()).expect("log");
        estimate_scan_latency(&log.scans, &log.odometry, &ScanLatencyConfig::default())
            .expect("the robot turns")
    };
    let (mit, intel) = (
        latency("carmen/mit-csail.clf"),
        latency("carmen/intel.log.gz"),
    );
    // MIT's relations themselves agree best with odometry taken 0.1–0.15 s before each scan.
    assert!((0.08..=0.18).contains(&mit.latency_s), "{mit:?}");
    assert!(mit.residual_rad < 0.9 * mit.residual_at_zero_rad, "{mit:?}");
    assert!(intel.latency_s.abs() <= 0.02, "{intel:?}");
}

#[test]
fn intel_start_refined_by_scan_matching_meets_the_target() {
    let log = read_log(&bytes("carmen/intel.log.gz"), &LcmChannels::default()).expect("log");
    let text = String::from_utf8(bytes("carmen/intel.relations")).expect("text");
    let relations = parse_relations(&text).expect("relations");
    let scans = &log.scans[..2500];
    let t = scans[0].time_span_us().1;
    let start = pose_at(&log.odometry, t).expect("odometry");
    let map = OccupancyGrid::around(log.odometry.iter().map(|p| p.pose.position()), 25.0, 0.05)
        .expect("grid");
    let run = |refine_window_m| {
        let config = SlamConfig {
            refine_window_m,
            ..SlamConfig::default()
        };
        let r = replay(
            scans,
            &log.odometry,
            None,
            SlamMode::Full,
            config,
            map.clone(),
            Start::At(start),
        );
        relations_error(&r.estimates, &relations).expect("relations in range")
    };
    let (refined, plain) = (run(Some(0.05)), run(None));
    assert!(refined.used > 350, "{refined:?}");
    assert!(
        refined.translation_m.mean <= 0.07,
        "{:?}",
        refined.translation_m
    );
    assert!(
        refined.translation_m.mean < plain.translation_m.mean,
        "{:?} vs {:?}",
        refined.translation_m,
        plain.translation_m
    );
}
