//! SLAM on the course's real logs, measured against their ground truth and staff maps, and on
//! the starts of the MIT CSAIL and Intel benchmark logs against their relations.

use robot_core::eval::{map_agreement, parse_relations, relations_error, trajectory_error};
use robot_core::grid::OccupancyGrid;
use robot_core::logs::{read_log, LcmChannels};
use robot_core::slam::prepare::{ScanLatencyChoice, TruthFrame, TruthOffsetChoice, TruthTiming};
use robot_core::slam::{
    estimate_scan_latency, prepare, Preparation, PreparedLog, Replay, ScanLatencyConfig,
    SlamConfig, SlamMode, Start,
};

mod common;

use common::bytes;

fn staff_map(name: &str) -> OccupancyGrid {
    let text = String::from_utf8(bytes(&format!("lcm/{name}.map"))).expect("text");
    OccupancyGrid::from_map_str(&text).expect("map")
}

/// The clocks, the truth's place and its frame as logged; the truth re-timed on the odometry's
/// clock, or at its constant rate when the robot never moves.
const AS_LOGGED: Preparation = Preparation {
    scan_latency: ScanLatencyChoice::Seconds(0.0),
    truth_timing: TruthTiming::Odometry,
    truth_offset: TruthOffsetChoice::None,
    truth_frame: TruthFrame::Logged,
};

/// A Sweep log with the staff SLAM's poses, prepared as `how` says (as `botlab slam` does).
fn sweep_log(name: &str, how: &Preparation) -> PreparedLog {
    let channels = LcmChannels {
        baseline: Some("SLAM_POSE".into()),
        ..LcmChannels::default()
    };
    let log = read_log(&bytes(&format!("lcm/{name}.log")), &channels).expect("log");
    prepare(log, how).expect("a log SLAM can replay")
}

/// The first `scans` of a CARMEN benchmark log, on its own clocks, starting at the odometry.
fn benchmark_start(name: &str, scans: usize) -> PreparedLog {
    let log = read_log(&bytes(name), &LcmChannels::default()).expect("log");
    let how = Preparation {
        truth_timing: TruthTiming::Stamps,
        ..AS_LOGGED
    };
    let mut prepared = prepare(log, &how).expect("a log SLAM can replay");
    prepared.log.scans.truncate(scans);
    prepared
}

/// An empty grid over the whole log's odometry and 25 m around it.
fn benchmark_map(log: &PreparedLog) -> OccupancyGrid {
    let odometry = log.log.odometry.iter().map(|p| p.pose.position());
    OccupancyGrid::around(odometry, 25.0, 0.05).expect("grid")
}

fn run(log: &PreparedLog, mode: SlamMode, map: OccupancyGrid) -> Replay {
    log.replay(mode, SlamConfig::default(), map, log.start())
}

fn empty_like(map: &OccupancyGrid) -> OccupancyGrid {
    OccupancyGrid::new(map.width(), map.height(), map.resolution_m(), map.origin()).expect("grid")
}

fn rms(log: &PreparedLog, replay: &Replay) -> f64 {
    trajectory_error(&replay.estimates, &log.log.truth)
        .expect("overlap")
        .rms_pos_m
}

#[test]
fn convex_log_full_slam_and_localization_meet_the_targets() {
    let name = "sweep_convex_10mx10m_5cm";
    let (log, map) = (sweep_log(name, &AS_LOGGED), staff_map(name));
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
    let (log, map) = (sweep_log(name, &AS_LOGGED), staff_map(name));
    let mut config = SlamConfig::default();
    config.filter.particles = 5000;
    let global = log.replay(SlamMode::LocalizationOnly, config, map, Start::Global);
    let error = trajectory_error(&global.estimates[5..], &log.log.truth).expect("overlap");
    assert!(error.max_pos_m < 0.05, "after the burn-in: {error:?}");
}

/// As logged: the truth's tracked point in the motion-capture room's frame, which is neither
/// where SLAM puts the robot nor the staff map's frame (the targets are checked below, where
/// they apply).
#[test]
fn drive_square_log_tracks_the_truth_and_maps_like_the_staff() {
    let name = "sweep_drive_square_10mx10m_5cm";
    let (log, map) = (sweep_log(name, &AS_LOGGED), staff_map(name));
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

/// The staff SLAM started at the origin (its `SLAM_POSE` is zero until the robot moves), so
/// its map is in the frame of the robot's start. The convex log's robot never moves: as
/// logged, localization's heading error is just the truth's start heading (1.3°); in the
/// start frame it vanishes.
#[test]
fn convex_staff_map_is_in_the_frame_of_the_robot_s_start() {
    let name = "sweep_convex_10mx10m_5cm";
    let map = staff_map(name);
    let heading = |log: &PreparedLog, replay: &Replay| {
        trajectory_error(&replay.estimates, &log.log.truth)
            .expect("overlap")
            .rms_theta_rad
    };
    let logged = sweep_log(name, &AS_LOGGED);
    let as_logged = heading(
        &logged,
        &run(&logged, SlamMode::LocalizationOnly, map.clone()),
    );
    assert!(as_logged > 0.015, "{as_logged} rad");
    let at_start = Preparation {
        truth_frame: TruthFrame::Start,
        ..AS_LOGGED
    };
    let log = sweep_log(name, &at_start);
    let localized = run(&log, SlamMode::LocalizationOnly, map);
    assert!(
        heading(&log, &localized) < 0.005,
        "{} rad",
        heading(&log, &localized)
    );
    assert!(rms(&log, &localized) <= 0.02, "{} m", rms(&log, &localized));
}

/// Measured as `botlab slam` measures by default (its preparation is the one tested here): the odometry on the scans' clock, the truth
/// moved to the robot's centre of rotation (about 2.7 cm from the tracked point, fitted from
/// the truth and the odometry alone; the scans, matched on the map built at the truth's
/// poses, also fit best with y between 1 and 2 cm) and in the frame of the robot's start (the
/// staff map's). There both targets hold, and the staff SLAM's own poses are off by over 1.6×
/// as much.
#[test]
fn drive_square_meets_the_targets_at_the_centre_of_rotation_in_the_staff_map_frame() {
    let name = "sweep_drive_square_10mx10m_5cm";
    let map = staff_map(name);
    let logged = sweep_log(name, &AS_LOGGED);
    let as_logged = rms(&logged, &run(&logged, SlamMode::Full, empty_like(&map)));
    let log = sweep_log(name, &Preparation::default());
    assert!(log.scan_latency_s > 0.0, "the scans' latency is estimated");
    let offset = log
        .truth_offset_m
        .expect("the robot turns: the offset is fitted");
    assert!(
        (0.01..=0.025).contains(&offset.x) && (0.01..=0.025).contains(&offset.y),
        "{offset:?}"
    );
    let full = rms(&log, &run(&log, SlamMode::Full, empty_like(&map)));
    let localized = rms(&log, &run(&log, SlamMode::LocalizationOnly, map));
    let staff = trajectory_error(&log.log.baseline, &log.log.truth)
        .expect("the log has SLAM_POSE")
        .rms_pos_m;
    assert!(full <= 0.03, "full SLAM {full} m");
    assert!(full < 0.6 * as_logged, "{full} vs {as_logged} m as logged");
    assert!(localized <= 0.02, "localization {localized} m");
    assert!(localized.max(full) < 0.6 * staff, "the staff's {staff} m");
}

#[test]
fn mit_csail_start_beats_odometry_on_the_relations() {
    let log = benchmark_start("carmen/mit-csail.clf", 1200);
    let text = String::from_utf8(bytes("carmen/mit-csail.relations")).expect("text");
    let relations = parse_relations(&text).expect("relations");
    let map = benchmark_map(&log);
    let (slam, odometry) = (
        run(&log, SlamMode::Full, map.clone()),
        run(&log, SlamMode::ActionOnly, map),
    );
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
    let log = benchmark_start("carmen/intel.log.gz", 2500);
    let text = String::from_utf8(bytes("carmen/intel.relations")).expect("text");
    let relations = parse_relations(&text).expect("relations");
    let map = benchmark_map(&log);
    let run = |refine_window_m| {
        let config = SlamConfig {
            refine_window_m,
            ..SlamConfig::default()
        };
        let r = log.replay(SlamMode::Full, config, map.clone(), log.start());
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
