//! A recorded log made ready for replay and scoring, the one way `botlab slam` and `botlab
//! relations` do it and the tests of SLAM on real logs check it: the odometry put on the scans'
//! clock, the ground truth re-timed, moved onto the robot's centre of rotation and put in the
//! frame SLAM starts in. What happened on the way is returned as [`Note`]s for the caller to
//! say in its own words.

use super::latency::{estimate_scan_latency, ScanLatency, ScanLatencyConfig, ScanLatencyError};
use super::{replay, Replay, SlamConfig, SlamMode, Start};
use crate::eval::{fit_truth_offset, TruthOffset};
use crate::geometry::{Point2, Pose2};
use crate::grid::OccupancyGrid;
use crate::logs::{RobotLog, TruthTimingError};
use crate::scan::{pose_at, reframe};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A given scan latency beyond this is taken for a mistake, seconds.
pub const MAX_SCAN_LATENCY_S: f64 = 2.0;
/// The largest offset of the truth's tracked point from the centre of rotation, metres.
pub const MAX_TRUTH_OFFSET_M: f64 = 1.0;
/// How far from 1 the odometry's scale may be fitted for a fitted offset to be believed.
const MAX_ODOMETRY_SCALE_ERROR: f64 = 0.1;
/// The truth's steps the offset is fitted over, µs.
const TRUTH_OFFSET_STEP_US: i64 = 400_000;

/// How long after they were measured the scans are stamped, relative to the odometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ScanLatencyChoice {
    /// Estimated from the log: the odometry's turns against the scans' (`auto`).
    Auto,
    /// Given, seconds.
    Seconds(f64),
}

impl std::str::FromStr for ScanLatencyChoice {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        if text == "auto" {
            return Ok(Self::Auto);
        }
        match text.parse::<f64>() {
            Ok(s) if s.is_finite() && s.abs() <= MAX_SCAN_LATENCY_S => Ok(Self::Seconds(s)),
            _ => Err(format!(
                "expected \"auto\" or seconds within ±{MAX_SCAN_LATENCY_S}, got {text:?}"
            )),
        }
    }
}

/// Where the ground truth's tracked point sits on the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TruthOffsetChoice {
    /// At the centre of rotation: the truth as logged (`none`).
    None,
    /// Fitted from the truth's and the odometry's turns (`auto`).
    Auto,
    /// The centre of rotation at this point of the truth's frame (`X,Y`, metres).
    At(Point2),
}

impl std::str::FromStr for TruthOffsetChoice {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        match text {
            "none" => return Ok(Self::None),
            "auto" => return Ok(Self::Auto),
            _ => {}
        }
        let parts: Vec<Option<f64>> = text
            .split(',')
            .map(|p| {
                p.trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.abs() <= MAX_TRUTH_OFFSET_M)
            })
            .collect();
        match parts[..] {
            [Some(x), Some(y)] => Ok(Self::At(Point2::new(x, y))),
            _ => Err(format!(
                "expected \"none\", \"auto\" or X,Y in metres within ±{MAX_TRUTH_OFFSET_M}, got {text:?}"
            )),
        }
    }
}

/// How the ground truth's stamps are taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TruthTiming {
    /// Each run of the truth's motion timed by the same run of the odometry (falls back to
    /// the constant rate when the runs do not pair up).
    #[default]
    Odometry,
    /// Spread evenly between the first and the last stamp.
    ConstantRate,
    /// As logged.
    Stamps,
}

/// The frame the poses are measured in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TruthFrame {
    /// The truth's own frame: SLAM starts at the truth's pose, the baseline is moved there.
    Logged,
    /// The frame of the robot's start, where SLAM and the baseline start at the origin: the
    /// truth re-expressed to start there (the frame of a map the log's own SLAM built).
    #[default]
    Start,
}

impl TruthFrame {
    /// The frame's name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            TruthFrame::Logged => "logged",
            TruthFrame::Start => "start",
        }
    }
}

/// How a log is prepared. The default is `botlab slam`'s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Preparation {
    /// The scans' latency behind the odometry.
    pub scan_latency: ScanLatencyChoice,
    /// How the truth's stamps are taken.
    pub truth_timing: TruthTiming,
    /// Where the truth's tracked point sits on the robot.
    pub truth_offset: TruthOffsetChoice,
    /// The frame the poses are measured in.
    pub truth_frame: TruthFrame,
}

impl Default for Preparation {
    fn default() -> Self {
        Self {
            scan_latency: ScanLatencyChoice::Auto,
            truth_timing: TruthTiming::Odometry,
            truth_offset: TruthOffsetChoice::Auto,
            truth_frame: TruthFrame::Start,
        }
    }
}

/// Something worth telling about how a log was prepared.
#[derive(Debug, Clone, PartialEq)]
pub enum Note {
    /// The reader's own warning about the log.
    Log(String),
    /// The scans' latency was estimated, and the odometry delayed by it.
    LatencyEstimated(ScanLatency),
    /// No latency could be estimated: taken as 0.
    LatencyNotEstimated(ScanLatencyError),
    /// The truth's runs did not pair up with the odometry's: re-timed at its constant rate.
    TruthNotPaired(TruthTimingError),
    /// The truth was re-timed; its stamps moved by up to this much, µs.
    TruthRetimed {
        /// On the odometry's clock (`false`: at its constant rate).
        by_odometry: bool,
        /// The largest change of a stamp, µs.
        moved_us: i64,
    },
    /// Too few turns to fit the truth's offset: the truth is used as logged.
    OffsetNotFitted,
    /// A fit too far out, or one that needs the odometry too far off scale, is one of a truth
    /// whose timing does not match the odometry's: the truth is used as logged.
    OffsetImplausible(TruthOffset),
    /// The truth was moved onto the fitted centre of rotation.
    OffsetFitted(TruthOffset),
}

/// Why a log cannot be replayed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum PrepareError {
    /// The log has no lidar scans.
    #[error("no lidar scans")]
    NoScans,
    /// The log has no odometry.
    #[error("no odometry")]
    NoOdometry,
    /// No scan lies within the odometry's time span, so SLAM would process none.
    #[error("no scan lies within the odometry's time span")]
    NoScanInOdometry,
    /// The truth begins too late to say where SLAM starts.
    #[error(
        "the truth does not cover the first scan SLAM processes (--truth none replays without it)"
    )]
    TruthMissesStart,
}

/// A log ready for replay.
#[derive(Debug, Clone)]
pub struct PreparedLog {
    /// The log, its odometry delayed and its truth re-timed, moved and re-framed.
    pub log: RobotLog,
    /// Where SLAM starts: the origin in the start frame, the truth's pose in the logged one,
    /// the odometry's pose at the first scan without truth.
    pub start_pose: Pose2,
    /// The latency the odometry was delayed by, seconds.
    pub scan_latency_s: f64,
    /// The offset the truth was moved by (`None`: as logged).
    pub truth_offset_m: Option<Point2>,
    /// What happened on the way, in order.
    pub notes: Vec<Note>,
}

impl PreparedLog {
    /// Starts at [`Self::start_pose`].
    pub fn start(&self) -> Start {
        Start::At(self.start_pose)
    }

    /// [`replay`] over every scan of the log, with its truth when it has one.
    pub fn replay(
        &self,
        mode: SlamMode,
        config: SlamConfig,
        map: OccupancyGrid,
        start: Start,
    ) -> Replay {
        let log = &self.log;
        let truth = (!log.truth.is_empty()).then_some(log.truth.as_slice());
        replay(&log.scans, &log.odometry, truth, mode, config, map, start)
    }
}

/// Prepares `log` as `how` says: the odometry delayed by the scans' latency; the truth
/// re-timed (on the odometry's clock, which is now the scans'), moved onto the robot's centre
/// of rotation, and put in the chosen frame, the baseline with it.
pub fn prepare(mut log: RobotLog, how: &Preparation) -> Result<PreparedLog, PrepareError> {
    let mut notes: Vec<Note> = log.warnings.iter().cloned().map(Note::Log).collect();
    if log.scans.is_empty() {
        return Err(PrepareError::NoScans);
    }
    if log.odometry.is_empty() {
        return Err(PrepareError::NoOdometry);
    }
    let scan_latency_s = match how.scan_latency {
        ScanLatencyChoice::Seconds(s) => s,
        ScanLatencyChoice::Auto => {
            match estimate_scan_latency(&log.scans, &log.odometry, &ScanLatencyConfig::default()) {
                Ok(e) => {
                    notes.push(Note::LatencyEstimated(e));
                    e.latency_s
                }
                Err(e) => {
                    notes.push(Note::LatencyNotEstimated(e));
                    0.0
                }
            }
        }
    };
    log.delay_odometry((scan_latency_s * 1e6).round() as i64);
    if log.truth.len() > 1 {
        let retimed = match how.truth_timing {
            TruthTiming::Stamps => None,
            TruthTiming::Odometry => Some(match log.retime_truth() {
                (moved_us, None) => (true, moved_us),
                (moved_us, Some(e)) => {
                    notes.push(Note::TruthNotPaired(e));
                    (false, moved_us)
                }
            }),
            TruthTiming::ConstantRate => Some((false, log.retime_truth_at_constant_rate())),
        };
        if let Some((by_odometry, moved_us)) = retimed {
            notes.push(Note::TruthRetimed {
                by_odometry,
                moved_us,
            });
        }
    }
    let truth_offset_m = move_truth(&mut log, how.truth_offset, &mut notes);
    let start_pose = frame_poses(&mut log, how.truth_frame)?;
    Ok(PreparedLog {
        log,
        start_pose,
        scan_latency_s,
        truth_offset_m,
        notes,
    })
}

/// Moves the truth onto the robot's centre of rotation as `offset` says; returns the offset
/// applied (`None`: the truth as logged).
fn move_truth(
    log: &mut RobotLog,
    offset: TruthOffsetChoice,
    notes: &mut Vec<Note>,
) -> Option<Point2> {
    let offset_m = match offset {
        TruthOffsetChoice::None => return None,
        TruthOffsetChoice::At(p) => p,
        // Without truth there is nothing to move, and the report says so.
        TruthOffsetChoice::Auto if log.truth.is_empty() => return None,
        TruthOffsetChoice::Auto => {
            let Some(fit) = fit_truth_offset(&log.truth, &log.odometry, TRUTH_OFFSET_STEP_US)
            else {
                notes.push(Note::OffsetNotFitted);
                return None;
            };
            if fit.offset_m.x.abs().max(fit.offset_m.y.abs()) > MAX_TRUTH_OFFSET_M
                || (fit.odometry_scale - 1.0).abs() > MAX_ODOMETRY_SCALE_ERROR
            {
                notes.push(Note::OffsetImplausible(fit));
                return None;
            }
            notes.push(Note::OffsetFitted(fit));
            fit.offset_m
        }
    };
    log.move_truth(offset_m);
    Some(offset_m)
}

/// Where the robot starts without truth: the odometry at the first scan it covers.
fn odometry_start(log: &RobotLog) -> Result<Pose2, PrepareError> {
    log.first_scan_time_us()
        .and_then(|t| pose_at(&log.odometry, t))
        .ok_or(PrepareError::NoScanInOdometry)
}

/// Puts the truth and the baseline in `frame` and returns where SLAM starts. The baseline is
/// taken to start at the origin, as the staff SLAM's `SLAM_POSE` does.
fn frame_poses(log: &mut RobotLog, frame: TruthFrame) -> Result<Pose2, PrepareError> {
    if log.truth.is_empty() {
        return odometry_start(log);
    }
    let origin = log.truth_at_start().ok_or(PrepareError::TruthMissesStart)?;
    match frame {
        TruthFrame::Start => {
            reframe(&mut log.truth, origin);
            Ok(Pose2::default())
        }
        TruthFrame::Logged => {
            reframe(&mut log.baseline, origin.inverse());
            Ok(origin)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scan::{Beam, LidarScan, StampedPose};

    /// A robot at rest at `at` in the truth's frame, with odometry and a baseline at the
    /// origin, and one scan at 100 ms.
    fn resting_log(at: Pose2, truth_from_us: i64) -> RobotLog {
        let stamped = |time_us, pose| StampedPose { time_us, pose };
        RobotLog {
            scans: vec![LidarScan {
                time_us: 100_000,
                beams: vec![Beam {
                    range_m: 1.0,
                    angle_rad: 0.0,
                    time_us: 100_000,
                }],
                max_range_m: 10.0,
            }],
            odometry: vec![
                stamped(0, Pose2::default()),
                stamped(200_000, Pose2::default()),
            ],
            truth: vec![
                stamped(truth_from_us, at),
                stamped(truth_from_us + 200_000, at),
            ],
            baseline: vec![stamped(100_000, Pose2::default())],
            warnings: Vec::new(),
        }
    }

    /// Stamps and place as logged: only the frame changes.
    fn frame_only(truth_frame: TruthFrame) -> Preparation {
        Preparation {
            scan_latency: ScanLatencyChoice::Seconds(0.0),
            truth_timing: TruthTiming::Stamps,
            truth_offset: TruthOffsetChoice::None,
            truth_frame,
        }
    }

    #[test]
    fn the_start_frame_moves_the_truth_to_the_origin_and_the_logged_one_the_baseline_to_it() {
        let at = Pose2::new(1.0, 2.0, 0.5);
        let prepared =
            prepare(resting_log(at, 0), &frame_only(TruthFrame::Start)).expect("prepared");
        assert_eq!(prepared.start_pose, Pose2::default());
        let p = prepared.log.truth[0].pose;
        assert!(p.x.abs() + p.y.abs() + p.theta.abs() < 1e-12, "{p:?}");
        assert_eq!(prepared.log.baseline[0].pose, Pose2::default());

        let prepared =
            prepare(resting_log(at, 0), &frame_only(TruthFrame::Logged)).expect("prepared");
        assert_eq!(prepared.start_pose, at);
        assert_eq!(prepared.log.truth[0].pose, at);
        let b = prepared.log.baseline[0].pose;
        assert!(
            (b.x - 1.0).abs() + (b.y - 2.0).abs() + (b.theta - 0.5).abs() < 1e-12,
            "{b:?}"
        );
    }

    #[test]
    fn a_truth_that_begins_long_after_the_start_gives_no_frame() {
        let late = resting_log(Pose2::new(1.0, 2.0, 0.5), 1_500_000);
        let err = prepare(late, &frame_only(TruthFrame::Start)).expect_err("no truth then");
        assert_eq!(err, PrepareError::TruthMissesStart);
        assert!(err.to_string().contains("--truth none"), "{err}");
        let mut without = resting_log(Pose2::new(1.0, 2.0, 0.5), 0);
        without.truth.clear();
        let prepared = prepare(without, &frame_only(TruthFrame::Start)).expect("prepared");
        assert_eq!(prepared.start_pose, Pose2::default());
    }

    #[test]
    fn a_given_latency_delays_the_odometry_and_a_given_offset_moves_the_truth() {
        let how = Preparation {
            scan_latency: ScanLatencyChoice::Seconds(0.05),
            truth_offset: TruthOffsetChoice::At(Point2::new(0.02, 0.0)),
            truth_frame: TruthFrame::Logged,
            ..Preparation::default()
        };
        let prepared = prepare(resting_log(Pose2::default(), 0), &how).expect("prepared");
        assert_eq!(prepared.scan_latency_s, 0.05);
        assert_eq!(prepared.log.odometry[0].time_us, 50_000);
        assert_eq!(prepared.truth_offset_m, Some(Point2::new(0.02, 0.0)));
        assert!((prepared.log.truth[0].pose.x - 0.02).abs() < 1e-12);
        assert!(prepared
            .notes
            .iter()
            .any(|n| matches!(n, Note::TruthRetimed { .. })));
    }

    #[test]
    fn a_log_without_scans_or_odometry_is_refused() {
        let mut log = resting_log(Pose2::default(), 0);
        log.scans.clear();
        assert_eq!(
            prepare(log, &Preparation::default()).err(),
            Some(PrepareError::NoScans)
        );
        let mut log = resting_log(Pose2::default(), 0);
        log.odometry.clear();
        assert_eq!(
            prepare(log, &Preparation::default()).err(),
            Some(PrepareError::NoOdometry)
        );
    }

    #[test]
    fn truth_offset_is_none_auto_or_a_point() {
        assert_eq!("none".parse(), Ok(TruthOffsetChoice::None));
        assert_eq!("auto".parse(), Ok(TruthOffsetChoice::Auto));
        assert_eq!(
            "0.02,-0.01".parse(),
            Ok(TruthOffsetChoice::At(Point2::new(0.02, -0.01)))
        );
        for bad in ["", "0.02", "1,2,3", "x,0", "5,0", "NaN,0"] {
            assert!(bad.parse::<TruthOffsetChoice>().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn scan_latency_is_auto_or_bounded_seconds() {
        assert_eq!("auto".parse(), Ok(ScanLatencyChoice::Auto));
        assert_eq!("0.135".parse(), Ok(ScanLatencyChoice::Seconds(0.135)));
        assert_eq!("-0.05".parse(), Ok(ScanLatencyChoice::Seconds(-0.05)));
        for bad in ["", "fast", "NaN", "inf", "2.5", "-3"] {
            assert!(bad.parse::<ScanLatencyChoice>().is_err(), "{bad:?}");
        }
    }
}
