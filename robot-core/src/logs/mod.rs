//! Readers of robot logs: LCM event logs of the course's robots and CARMEN logs of the SLAM
//! benchmark.

pub mod carmen;
pub mod lcm;
mod truth_timing;

pub use truth_timing::TruthTimingError;

use crate::geometry::{wrap_angle, Point2, Pose2};
use crate::scan::{pose_at, Beam, LidarScan, StampedPose};
use lcm::{ChannelCount, EventReader, LcmError, LcmMessage, LidarMsg, PoseXytMsg};
use std::borrow::Cow;
use std::io::Read;
use thiserror::Error;

/// What a log holds, whatever its format.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RobotLog {
    /// Lidar scans, sorted by time.
    pub scans: Vec<LidarScan>,
    /// Dead-reckoning poses, sorted by time.
    pub odometry: Vec<StampedPose>,
    /// Ground-truth poses (simulator logs), sorted by time; empty when the log has none.
    pub truth: Vec<StampedPose>,
    /// Poses another estimator recorded (the staff SLAM's `SLAM_POSE`), sorted by time, to
    /// score beside ours; empty when the log has none.
    pub baseline: Vec<StampedPose>,
    /// Things worth knowing that did not stop the reading (a truncated last event, …).
    pub warnings: Vec<String>,
}

/// Why a log could not be read.
#[derive(Debug, Error)]
pub enum LogError {
    /// The bytes start like gzip but do not decompress.
    #[error("corrupt gzip data: {0}")]
    Gzip(#[source] std::io::Error),
    /// The LCM event stream is corrupt.
    #[error(transparent)]
    Lcm(#[from] LcmError),
    /// A message on a channel read could not be decoded.
    #[error("event {number} at byte {offset} on channel {channel}: {source}")]
    Message {
        /// The channel.
        channel: String,
        /// The event's number.
        number: i64,
        /// The event's byte offset.
        offset: usize,
        /// What is wrong with the message.
        source: LcmError,
    },
    /// A channel asked for has no events.
    #[error("channel {channel} not in log; channels: {}", list_channels(.available))]
    MissingChannel {
        /// The channel asked for.
        channel: String,
        /// The channels the log has.
        available: Vec<ChannelCount>,
    },
    /// A CARMEN line could not be read.
    #[error(transparent)]
    Carmen(#[from] carmen::CarmenError),
}

fn list_channels(channels: &[ChannelCount]) -> String {
    if channels.is_empty() {
        return "none".into();
    }
    let names: Vec<String> = channels
        .iter()
        .map(|c| format!("{} ({})", c.name, c.count))
        .collect();
    names.join(", ")
}

/// The bytes, decompressed when they start with the gzip magic `1f 8b` (all members of a
/// multi-member file); borrowed otherwise.
pub fn decompress_if_gzip(bytes: &[u8]) -> Result<Cow<'_, [u8]>, LogError> {
    if !bytes.starts_with(&[0x1f, 0x8b]) {
        return Ok(Cow::Borrowed(bytes));
    }
    let mut out = Vec::new();
    flate2::read::MultiGzDecoder::new(bytes)
        .read_to_end(&mut out)
        .map_err(LogError::Gzip)?;
    Ok(Cow::Owned(out))
}

/// Which LCM channels hold what, and how to read the lidar.
#[derive(Debug, Clone, PartialEq)]
pub struct LcmChannels {
    /// `lidar_t` (or `rplidar_laser_t`) scans.
    pub lidar: String,
    /// Dead-reckoning poses, `pose_xyt_t` layout (2018 `odometry_t`).
    pub odometry: String,
    /// Ground-truth poses, `pose_xyt_t`; a log without them only warns.
    pub truth: Option<String>,
    /// Another estimator's poses, `pose_xyt_t`; a log without them, or with ones that do not
    /// decode, only warns.
    pub baseline: Option<String>,
    /// The lidar's thetas grow clockwise (the Sweep and the RPLIDAR do): beam angle = −theta.
    pub lidar_clockwise: bool,
    /// Range at and beyond which a reading is no return, metres (`lidar_t` has no such field).
    pub max_range_m: f32,
    /// Replace the logged beam times by times spread evenly over the rotation that ends at the
    /// scan's `utime`: the Sweep logs stamp beams at readout (a whole scan within 1 ms) though
    /// a rotation takes 200 ms; against ground truth the spread times fit the map best.
    pub spread_beams_over_rotation: bool,
}

impl Default for LcmChannels {
    /// The 2018 course logs: Scanse Sweep on `LIDAR` (thetas clockwise, checked against the
    /// staff maps; 40 m is the Sweep's rated range), `ODOMETRY`, simulator truth `TRUE_POSE`,
    /// no baseline.
    fn default() -> Self {
        Self {
            lidar: "LIDAR".into(),
            odometry: "ODOMETRY".into(),
            truth: Some("TRUE_POSE".into()),
            baseline: None,
            lidar_clockwise: true,
            max_range_m: 40.0,
            spread_beams_over_rotation: true,
        }
    }
}

fn decode<T: LcmMessage>(event: &lcm::Event<'_>) -> Result<T, LogError> {
    T::decode(event.data).map_err(|source| LogError::Message {
        channel: event.channel.to_owned(),
        number: event.number,
        offset: event.offset,
        source,
    })
}

fn stamped(msg: &PoseXytMsg) -> StampedPose {
    StampedPose {
        time_us: msg.utime,
        pose: Pose2::new(f64::from(msg.x), f64::from(msg.y), f64::from(msg.theta)),
    }
}

/// The scan of a lidar message: beam i has range `ranges[i]`, time `times[i]` and angle
/// `thetas[i]` (negated when clockwise, wrapped into (−π, π]); the scan's time is `utime`.
pub fn lidar_scan(msg: &LidarMsg, clockwise: bool, max_range_m: f32) -> LidarScan {
    let sign = if clockwise { -1.0 } else { 1.0 };
    let beams = msg
        .ranges
        .iter()
        .zip(&msg.thetas)
        .zip(&msg.times)
        .map(|((&range_m, &theta), &time_us)| Beam {
            range_m,
            angle_rad: wrap_angle(sign * f64::from(theta)) as f32,
            time_us,
        })
        .collect();
    LidarScan {
        time_us: msg.utime,
        beams,
        max_range_m,
    }
}

/// Reads an LCM log: scans from `channels.lidar`, odometry, truth and baseline poses; each
/// sorted by message time (`utime`), poses repeated exactly dropped (with a warning). A lidar
/// or odometry channel with no events is an error listing the channels the log has.
pub fn read_lcm(bytes: &[u8], channels: &LcmChannels) -> Result<RobotLog, LogError> {
    let mut log = RobotLog::default();
    let mut counts: Vec<ChannelCount> = Vec::new();
    let mut reader = EventReader::new(bytes);
    // The baseline is only compared with: one that does not decode is dropped, not fatal.
    let mut baseline_error: Option<LogError> = None;
    for event in reader.by_ref() {
        let event = event?;
        lcm::tally(&mut counts, &event);
        let channel = event.channel;
        if channel == channels.lidar {
            let msg: LidarMsg = decode(&event)?;
            log.scans.push(lidar_scan(
                &msg,
                channels.lidar_clockwise,
                channels.max_range_m,
            ));
        } else if channel == channels.odometry {
            log.odometry.push(stamped(&decode(&event)?));
        } else if Some(channel) == channels.truth.as_deref() {
            log.truth.push(stamped(&decode(&event)?));
        } else if Some(channel) == channels.baseline.as_deref() && baseline_error.is_none() {
            match decode::<PoseXytMsg>(&event) {
                Ok(msg) => log.baseline.push(stamped(&msg)),
                Err(e) => baseline_error = Some(e),
            }
        }
    }
    if let Some(offset) = reader.truncated_tail() {
        log.warnings.push(format!(
            "last event (at byte {offset} of {}) is truncated; skipped",
            bytes.len()
        ));
    }
    for (name, found) in [
        (&channels.lidar, !log.scans.is_empty()),
        (&channels.odometry, !log.odometry.is_empty()),
    ] {
        if !found {
            return Err(LogError::MissingChannel {
                channel: name.clone(),
                available: counts,
            });
        }
    }
    // A baseline that did not decode is reported below, not as missing.
    for (what, channel, missing) in [
        ("truth", &channels.truth, log.truth.is_empty()),
        (
            "baseline",
            &channels.baseline,
            log.baseline.is_empty() && baseline_error.is_none(),
        ),
    ] {
        if let Some(channel) = channel.as_ref().filter(|_| missing) {
            log.warnings.push(format!(
                "no {what}: channel {channel} not in log; channels: {}",
                list_channels(&counts)
            ));
        }
    }
    if let Some(e) = baseline_error {
        log.warnings.push(format!("no baseline: {e}"));
        log.baseline.clear();
    }
    if log.scans.windows(2).any(|w| w[1].time_us < w[0].time_us) {
        log.warnings.push("scans not in time order; sorted".into());
    }
    log.scans.sort_by_key(|s| s.time_us);
    if channels.spread_beams_over_rotation {
        spread_beams(&mut log.scans);
    }
    for (what, poses) in [
        ("odometry", &mut log.odometry),
        ("truth", &mut log.truth),
        ("baseline", &mut log.baseline),
    ] {
        if poses.windows(2).any(|w| w[1].time_us < w[0].time_us) {
            log.warnings
                .push(format!("{what} not in time order; sorted"));
        }
        poses.sort_by_key(|p| p.time_us);
        let before = poses.len();
        // The 2018 simulator logs publish every odometry message twice.
        poses.dedup();
        let dropped = before - poses.len();
        if dropped > 0 {
            log.warnings.push(format!(
                "dropped {dropped} {what} messages repeating the one before (same time and pose)"
            ));
        }
    }
    Ok(log)
}

/// Rotations shorter or longer than these are taken for gaps in the log, not rotations, µs.
const ROTATION_US: std::ops::RangeInclusive<i64> = 20_000..=1_000_000;

/// Gives each scan's beams times spread evenly over the rotation ending at the scan's time
/// (the interval since the scan before; the first scan takes the interval after it).
fn spread_beams(scans: &mut [LidarScan]) {
    let times: Vec<i64> = scans.iter().map(|s| s.time_us).collect();
    for (i, scan) in scans.iter_mut().enumerate() {
        let interval = match (i.checked_sub(1).map(|j| times[j]), times.get(i + 1)) {
            (Some(before), _) => scan.time_us.saturating_sub(before),
            (None, Some(&after)) => after.saturating_sub(scan.time_us),
            (None, None) => 0,
        };
        if !ROTATION_US.contains(&interval) {
            continue;
        }
        let n = scan.beams.len() as i64;
        for (k, beam) in scan.beams.iter_mut().enumerate() {
            let offset = interval - interval * (k as i64 + 1) / n;
            beam.time_us = scan.time_us.saturating_sub(offset);
        }
    }
}

/// Reads a CARMEN log (ASCII text).
pub fn read_carmen(bytes: &[u8]) -> Result<RobotLog, LogError> {
    Ok(carmen::robot_log(carmen::text(bytes)?)?)
}

/// Reads a log of either format, gzipped or not: LCM when it starts with the LCM sync word,
/// CARMEN text otherwise.
pub fn read_log(bytes: &[u8], lcm_channels: &LcmChannels) -> Result<RobotLog, LogError> {
    let bytes = decompress_if_gzip(bytes)?;
    let mut log = if bytes.starts_with(&lcm::SYNC.to_be_bytes()) {
        read_lcm(&bytes, lcm_channels)?
    } else {
        read_carmen(&bytes)?
    };
    log.drop_unusable_poses();
    Ok(log)
}

/// How long after SLAM's start the truth may begin and still give its start pose, µs.
const TRUTH_START_GAP_US: i64 = 1_000_000;

/// Poses farther out than this are taken for corrupt data, metres.
const MAX_COORDINATE_M: f64 = 1e6;

impl RobotLog {
    /// Puts the odometry on the scans' clock when the scans are stamped `latency_us` after
    /// they were measured (see [`crate::slam::estimate_scan_latency`]): every odometry stamp
    /// moves later by it, so the odometry at a scan's stamp is the pose it was measured from.
    pub fn delay_odometry(&mut self, latency_us: i64) {
        for p in &mut self.odometry {
            p.time_us = p.time_us.saturating_add(latency_us);
        }
    }

    /// Moves every ground-truth pose by `offset_m` in its own frame (onto the robot's centre
    /// of rotation, see [`crate::eval::fit_truth_offset`]).
    pub fn move_truth(&mut self, offset_m: Point2) {
        let offset = Pose2::new(offset_m.x, offset_m.y, 0.0);
        for p in &mut self.truth {
            p.pose = p.pose.compose(offset);
        }
    }

    /// The time of the first scan the odometry covers: the first one SLAM processes.
    pub fn first_scan_time_us(&self) -> Option<i64> {
        self.scans
            .iter()
            .map(|s| s.time_span_us().1)
            .find(|&t| pose_at(&self.odometry, t).is_some())
    }

    /// The ground truth where SLAM starts (at [`Self::first_scan_time_us`]), or its first pose
    /// when it begins at most `TRUTH_START_GAP_US` later, the robot still at rest there.
    pub fn truth_at_start(&self) -> Option<Pose2> {
        let t = self.first_scan_time_us()?;
        pose_at(&self.truth, t).or_else(|| {
            self.truth
                .first()
                .filter(|p| (0..=TRUTH_START_GAP_US).contains(&(p.time_us - t)))
                .map(|p| p.pose)
        })
    }

    /// Drops odometry, truth and baseline poses that are not finite or lie absurdly far out
    /// (corrupt data), with a warning: one such pose would otherwise poison every estimate
    /// after it.
    pub fn drop_unusable_poses(&mut self) {
        let usable = |p: &StampedPose| {
            let q = p.pose;
            q.x.is_finite()
                && q.y.is_finite()
                && q.theta.is_finite()
                && q.x.abs().max(q.y.abs()) <= MAX_COORDINATE_M
        };
        for (what, poses) in [
            ("odometry", &mut self.odometry),
            ("truth", &mut self.truth),
            ("baseline", &mut self.baseline),
        ] {
            let before = poses.len();
            poses.retain(usable);
            if poses.len() < before {
                self.warnings.push(format!(
                    "dropped {} {what} poses that are not finite or lie beyond {MAX_COORDINATE_M} m",
                    before - poses.len()
                ));
            }
        }
    }
}

#[cfg(test)]
mod retiming_tests {
    use super::*;

    #[test]
    fn delayed_odometry_pairs_a_late_stamp_with_the_earlier_pose() {
        let mut log = RobotLog::default();
        for k in 0..3 {
            log.odometry.push(StampedPose {
                time_us: k * 100_000,
                pose: Pose2::new(k as f64, 0.0, 0.0),
            });
        }
        log.delay_odometry(50_000);
        let at = |t| crate::scan::pose_at(&log.odometry, t).map(|p| p.x);
        assert_eq!(at(150_000), Some(1.0));
        assert_eq!(at(100_000), Some(0.5));
        assert_eq!(at(0), None);
    }

    #[test]
    fn moved_truth_moves_in_each_pose_s_own_frame() {
        let mut log = RobotLog::default();
        log.truth.push(StampedPose {
            time_us: 0,
            pose: Pose2::new(1.0, 1.0, std::f64::consts::FRAC_PI_2),
        });
        log.move_truth(Point2::new(0.1, 0.0));
        let p = log.truth[0].pose;
        assert!(
            (p.x - 1.0).abs() < 1e-12 && (p.y - 1.1).abs() < 1e-12,
            "{p:?}"
        );
    }

    #[test]
    fn corrupt_poses_are_dropped_with_a_warning() {
        let mut log = RobotLog::default();
        for (x, theta) in [
            (0.0, 0.0),
            (f64::NAN, 0.0),
            (1e300, 0.0),
            (1.0, f64::INFINITY),
            (2.0, 0.5),
        ] {
            log.odometry.push(StampedPose {
                time_us: 0,
                pose: Pose2 { x, y: 0.0, theta },
            });
        }
        log.drop_unusable_poses();
        assert_eq!(log.odometry.len(), 2);
        assert_eq!(log.warnings.len(), 1);
    }

    fn scan(time_us: i64, beams: usize) -> LidarScan {
        LidarScan {
            time_us,
            beams: vec![
                Beam {
                    range_m: 1.0,
                    angle_rad: 0.0,
                    time_us,
                };
                beams
            ],
            max_range_m: 10.0,
        }
    }

    #[test]
    fn beams_spread_over_the_rotation_ending_at_the_scan() {
        let mut scans = vec![scan(1_000_000, 4), scan(1_200_000, 4), scan(5_000_000, 2)];
        spread_beams(&mut scans);
        let times = |s: &LidarScan| s.beams.iter().map(|b| b.time_us).collect::<Vec<_>>();
        assert_eq!(times(&scans[0]), [850_000, 900_000, 950_000, 1_000_000]);
        assert_eq!(
            times(&scans[1]),
            [1_050_000, 1_100_000, 1_150_000, 1_200_000]
        );
        // A 3.8 s gap is no rotation: the logged times stay.
        assert_eq!(times(&scans[2]), [5_000_000, 5_000_000]);
    }
}

#[cfg(test)]
mod tests {
    use super::lcm::tests::{event, lidar_data, pose_data};
    use super::*;
    use std::io::Write;

    fn small_log() -> Vec<u8> {
        let mut log = event(0, 1, "ODOMETRY", &pose_data(20, 1.0, 0.0, 0.0));
        log.extend(event(1, 2, "ODOMETRY", &pose_data(10, 0.0, 0.0, 0.0)));
        log.extend(event(
            2,
            3,
            "LIDAR",
            &lidar_data(15, &[(1.0, 0.5, 15), (2.0, 4.0, 16)]),
        ));
        log.extend(event(3, 4, "TRUE_POSE", &pose_data(12, 0.0, 1.0, 0.0)));
        log
    }

    #[test]
    fn reads_an_lcm_log() {
        let log = read_lcm(&small_log(), &LcmChannels::default()).expect("log");
        assert_eq!(log.scans.len(), 1);
        let beams = &log.scans[0].beams;
        assert_eq!((beams[0].angle_rad, beams[0].time_us), (-0.5, 15));
        // −4 wrapped into (−π, π].
        assert!((f64::from(beams[1].angle_rad) - (std::f64::consts::TAU - 4.0)).abs() < 1e-6);
        assert_eq!(log.scans[0].max_range_m, 40.0);
        let times: Vec<i64> = log.odometry.iter().map(|p| p.time_us).collect();
        assert_eq!(times, [10, 20]);
        assert_eq!(log.truth.len(), 1);
        assert_eq!(log.warnings, ["odometry not in time order; sorted"]);

        let ccw = LcmChannels {
            lidar_clockwise: false,
            ..LcmChannels::default()
        };
        let log = read_lcm(&small_log(), &ccw).expect("log");
        assert_eq!(log.scans[0].beams[0].angle_rad, 0.5);
    }

    #[test]
    fn a_missing_channel_lists_the_ones_present() {
        let channels = LcmChannels {
            lidar: "SCAN".into(),
            ..LcmChannels::default()
        };
        let err = read_lcm(&small_log(), &channels).expect_err("no SCAN");
        assert_eq!(
            err.to_string(),
            "channel SCAN not in log; channels: ODOMETRY (2), LIDAR (1), TRUE_POSE (1)"
        );
        let channels = LcmChannels {
            truth: Some("GROUND_TRUTH".into()),
            ..LcmChannels::default()
        };
        let log = read_lcm(&small_log(), &channels).expect("truth is optional");
        assert!(log.warnings.iter().any(|w| w.contains("GROUND_TRUTH")));
    }

    #[test]
    fn a_baseline_that_does_not_decode_is_dropped_with_a_warning() {
        let channels = LcmChannels {
            baseline: Some("SLAM_POSE".into()),
            ..LcmChannels::default()
        };
        let mut bytes = small_log();
        bytes.extend(event(4, 5, "SLAM_POSE", &pose_data(13, 0.0, 0.0, 0.0)));
        let log = read_lcm(&bytes, &channels).expect("log");
        assert_eq!(log.baseline.len(), 1);
        bytes.extend(event(5, 6, "SLAM_POSE", &lidar_data(14, &[(1.0, 0.5, 14)])));
        let warned = |log: &RobotLog, start: &str| {
            let found = log.warnings.iter().any(|w| w.starts_with(start));
            assert!(found, "{start:?} not in {:?}", log.warnings);
        };
        let log = read_lcm(&bytes, &channels).expect("a bad baseline is not fatal");
        assert!(log.baseline.is_empty());
        warned(&log, "no baseline: event 5 ");
        let log = read_lcm(&small_log(), &channels).expect("log");
        warned(&log, "no baseline: channel SLAM_POSE not in log");
    }

    #[test]
    fn the_truth_at_the_start_is_taken_where_slam_starts_or_just_after() {
        let mut log = read_lcm(&small_log(), &LcmChannels::default()).expect("log");
        // The first scan ends at 16 µs, inside the odometry; the only truth pose is at 12 µs.
        assert_eq!(log.first_scan_time_us(), Some(16));
        assert_eq!(log.truth_at_start(), None);
        log.truth[0].time_us = 500_000;
        assert_eq!(log.truth_at_start(), Some(Pose2::new(0.0, 1.0, 0.0)));
        log.truth[0].time_us = 2_000_000;
        assert_eq!(
            log.truth_at_start(),
            None,
            "the robot may have moved by then"
        );
    }

    #[test]
    fn a_bad_message_names_its_event() {
        let mut log = small_log();
        log.extend(event(4, 5, "LIDAR", &pose_data(1, 0.0, 0.0, 0.0)));
        let err = read_lcm(&log, &LcmChannels::default()).expect_err("wrong type");
        assert!(matches!(
            &err,
            LogError::Message { channel, number: 4, source: LcmError::Fingerprint { .. }, .. }
                if channel == "LIDAR"
        ));
    }

    #[test]
    fn a_truncated_tail_is_a_warning() {
        let mut log = small_log();
        let whole = log.len();
        log.extend_from_slice(&event(4, 5, "LIDAR", &[1, 2, 3])[..30]);
        let read = read_lcm(&log, &LcmChannels::default()).expect("log");
        assert_eq!(read.scans.len(), 1);
        assert!(
            read.warnings
                .iter()
                .any(|w| w.contains(&format!("byte {whole}"))),
            "{:?}",
            read.warnings
        );
    }

    #[test]
    fn read_log_sniffs_the_format_through_gzip() {
        let carmen = b"ODOM 0 0 0 0 0 0 1.0 h 1\nFLASER 2 1 2 0 0 0 0 0 0 1.0 h 1\n";
        for plain in [small_log(), carmen.to_vec()] {
            let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
            gz.write_all(&plain).expect("in memory");
            let gz = gz.finish().expect("in memory");
            assert!(matches!(decompress_if_gzip(&plain), Ok(Cow::Borrowed(_))));
            assert_eq!(decompress_if_gzip(&gz).expect("gzip").as_ref(), plain);
            let a = read_log(&plain, &LcmChannels::default()).expect("plain");
            let b = read_log(&gz, &LcmChannels::default()).expect("gzip");
            assert_eq!(a, b);
            assert_eq!(a.scans.len(), 1);
        }
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        gz.write_all(carmen).expect("in memory");
        let mut gz = gz.finish().expect("in memory");
        gz.truncate(gz.len() - 6);
        assert!(matches!(decompress_if_gzip(&gz), Err(LogError::Gzip(_))));
    }
}
