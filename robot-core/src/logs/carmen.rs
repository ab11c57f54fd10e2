//! CARMEN text logs (the SLAM benchmark's Intel and MIT CSAIL data sets).
//!
//! One message a line, fields separated by white space; `#` starts a comment line. Read are
//! `FLASER`, `RAWLASER1`, `ROBOTLASER1` and `ODOM`; other messages (`PARAM`, `SYNC`, …) are
//! skipped. Times are the `ipc_timestamp` field, parsed as an exact decimal so they equal the
//! benchmark's relations files to the microsecond.

use super::RobotLog;
use crate::geometry::Pose2;
use crate::scan::{pose_at, Beam, LidarScan, StampedPose};
use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::str::SplitWhitespace;
use thiserror::Error;

/// Max range of `FLASER` scans, which do not state one. The SICK scanners' no-return
/// reading is 81.91 m (as in the MIT CSAIL log), so 80 m marks those as no return.
pub const FLASER_MAX_RANGE_M: f32 = 80.0;

/// A timestamp that is not a decimal number of seconds with at most 6 decimals.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("timestamp {token:?}: {reason}")]
pub struct TimestampError {
    /// The text.
    pub token: String,
    /// What is wrong with it.
    pub reason: &'static str,
}

/// Seconds with up to 6 decimals (`976052905.167303`, `1134864645.90321`) to µs, exactly:
/// a float multiply would be off by one µs for some stamps.
pub fn parse_timestamp_us(text: &str) -> Result<i64, TimestampError> {
    let err = |reason| TimestampError {
        token: text.to_owned(),
        reason,
    };
    let (negative, unsigned) = match text.strip_prefix('-') {
        Some(rest) => (true, rest),
        None => (false, text),
    };
    let (whole, fraction) = unsigned.split_once('.').unwrap_or((unsigned, ""));
    if whole.is_empty() || !whole.bytes().all(|b| b.is_ascii_digit()) {
        return Err(err("expected digits before the decimal point"));
    }
    if !fraction.bytes().all(|b| b.is_ascii_digit()) {
        return Err(err("expected digits after the decimal point"));
    }
    if fraction.len() > 6 {
        return Err(err("more than 6 decimals (finer than a microsecond)"));
    }
    let overflow = || err("out of range");
    let seconds: i64 = whole.parse().map_err(|_| overflow())?;
    let digits: i64 = if fraction.is_empty() {
        0
    } else {
        fraction.parse().map_err(|_| overflow())?
    };
    let scale = 10i64.pow(6 - fraction.len() as u32);
    let us = seconds
        .checked_mul(1_000_000)
        .and_then(|s| s.checked_add(digits * scale))
        .ok_or_else(overflow)?;
    Ok(if negative { -us } else { us })
}

/// The step of a timestamp's last decimal, µs (10 for `1134864645.90321`): the MIT CSAIL
/// relations file rounds the log's stamps to 10 µs, so it matches a scan only to within half
/// of this.
pub fn timestamp_resolution_us(text: &str) -> i64 {
    let decimals = text.split_once('.').map_or(0, |(_, f)| f.len().min(6));
    10i64.pow(6 - decimals as u32)
}

/// Why a line could not be read.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CarmenErrorKind {
    /// The text is not UTF-8 (CARMEN logs are ASCII).
    #[error("not UTF-8 text")]
    NotUtf8,
    /// The line ends before a field.
    #[error("{message}: missing field {field}")]
    MissingField {
        /// The message type.
        message: &'static str,
        /// The first missing field.
        field: &'static str,
    },
    /// A field is not a number.
    #[error("{message}: field {field} is not a number: {token:?}")]
    BadNumber {
        /// The message type.
        message: &'static str,
        /// The field.
        field: &'static str,
        /// Its text.
        token: String,
    },
    /// A count field is not a whole number in range.
    #[error("{message}: field {field} is not a valid count: {token:?}")]
    BadCount {
        /// The message type.
        message: &'static str,
        /// The field.
        field: &'static str,
        /// Its text.
        token: String,
    },
    /// A timestamp field is not an exact decimal.
    #[error("{message}: {source}")]
    Timestamp {
        /// The message type.
        message: &'static str,
        /// The problem.
        source: TimestampError,
    },
    /// Fields follow the last one the message has.
    #[error("{message}: {extra} fields after logger_timestamp")]
    ExtraFields {
        /// The message type.
        message: &'static str,
        /// How many.
        extra: usize,
    },
}

/// A line that could not be read.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("line {line}: {kind}")]
pub struct CarmenError {
    /// 1-based line number.
    pub line: usize,
    /// What is wrong.
    pub kind: CarmenErrorKind,
}

/// The laser message a [`LaserRecord`] came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LaserFormat {
    /// `FLASER`: front laser, 180° with the poses.
    Flaser,
    /// `RAWLASER1`: the scan with its geometry, no pose.
    RawLaser1,
    /// `ROBOTLASER1`: the scan with its geometry, laser and robot poses.
    RobotLaser1,
}

/// A laser scan line.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserRecord {
    /// Which message it was.
    pub format: LaserFormat,
    /// Angle of the first beam in the laser frame, radians CCW.
    pub start_angle_rad: f64,
    /// Angle between beams, radians.
    pub angular_resolution_rad: f64,
    /// Readings at or above this are no return, metres.
    pub max_range_m: f32,
    /// Ranges, metres.
    pub ranges: Vec<f32>,
    /// Remission values (often none).
    pub remissions: Vec<f32>,
    /// The (corrected) laser pose (`FLASER` x y theta, `ROBOTLASER1` laser_*).
    pub laser_pose: Option<Pose2>,
    /// The odometry pose of the robot (`FLASER` odom_*, `ROBOTLASER1` robot_*).
    pub odometry_pose: Option<Pose2>,
    /// ipc_timestamp, µs.
    pub time_us: i64,
}

impl LaserRecord {
    /// The scan: beam i at `start + i·resolution`, all beams at the record's time (CARMEN
    /// has no per-beam times); the laser is taken to sit at the robot's origin.
    pub fn to_scan(&self) -> LidarScan {
        let beams = self
            .ranges
            .iter()
            .enumerate()
            .map(|(i, &range_m)| Beam {
                range_m,
                angle_rad: (self.start_angle_rad + i as f64 * self.angular_resolution_rad) as f32,
                time_us: self.time_us,
            })
            .collect();
        LidarScan {
            time_us: self.time_us,
            beams,
            max_range_m: self.max_range_m,
        }
    }
}

/// An `ODOM` line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdomRecord {
    /// Odometry pose.
    pub pose: Pose2,
    /// Translational velocity, m/s.
    pub tv: f64,
    /// Rotational velocity, rad/s.
    pub rv: f64,
    /// Acceleration, m/s².
    pub accel: f64,
    /// ipc_timestamp, µs.
    pub time_us: i64,
}

/// A line that was read.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// A laser message.
    Laser(LaserRecord),
    /// An `ODOM` message.
    Odom(OdomRecord),
}

/// The fields of one line, read in order with the message's field names for errors.
struct Fields<'a> {
    tokens: SplitWhitespace<'a>,
    message: &'static str,
}

impl<'a> Fields<'a> {
    fn token(&mut self, field: &'static str) -> Result<&'a str, CarmenErrorKind> {
        self.tokens.next().ok_or(CarmenErrorKind::MissingField {
            message: self.message,
            field,
        })
    }

    fn f64(&mut self, field: &'static str) -> Result<f64, CarmenErrorKind> {
        let token = self.token(field)?;
        token.parse().map_err(|_| CarmenErrorKind::BadNumber {
            message: self.message,
            field,
            token: token.to_owned(),
        })
    }

    fn f32(&mut self, field: &'static str) -> Result<f32, CarmenErrorKind> {
        Ok(self.f64(field)? as f32)
    }

    fn pose(&mut self, fields: [&'static str; 3]) -> Result<Pose2, CarmenErrorKind> {
        Ok(Pose2::new(
            self.f64(fields[0])?,
            self.f64(fields[1])?,
            self.f64(fields[2])?,
        ))
    }

    fn count(&mut self, field: &'static str) -> Result<usize, CarmenErrorKind> {
        let token = self.token(field)?;
        token.parse().map_err(|_| CarmenErrorKind::BadCount {
            message: self.message,
            field,
            token: token.to_owned(),
        })
    }

    fn values(&mut self, n: usize, field: &'static str) -> Result<Vec<f32>, CarmenErrorKind> {
        (0..n).map(|_| self.f32(field)).collect()
    }

    /// `ipc_timestamp hostname logger_timestamp`, the end of every message.
    fn trailer(mut self) -> Result<i64, CarmenErrorKind> {
        let token = self.token("ipc_timestamp")?;
        let time_us = parse_timestamp_us(token).map_err(|source| CarmenErrorKind::Timestamp {
            message: self.message,
            source,
        })?;
        self.token("hostname")?;
        self.f64("logger_timestamp")?;
        let extra = self.tokens.count();
        if extra > 0 {
            return Err(CarmenErrorKind::ExtraFields {
                message: self.message,
                extra,
            });
        }
        Ok(time_us)
    }
}

/// Reads one line; `Ok(None)` for comments, blank lines and messages not read.
pub fn parse_line(line: &str) -> Result<Option<Record>, CarmenErrorKind> {
    let mut tokens = line.split_whitespace();
    let Some(kind) = tokens.next() else {
        return Ok(None);
    };
    let message = match kind {
        "FLASER" => "FLASER",
        "RAWLASER1" => "RAWLASER1",
        "ROBOTLASER1" => "ROBOTLASER1",
        "ODOM" => "ODOM",
        _ => return Ok(None),
    };
    let mut f = Fields { tokens, message };
    let record = match message {
        "ODOM" => {
            let pose = f.pose(["x", "y", "theta"])?;
            let (tv, rv, accel) = (f.f64("tv")?, f.f64("rv")?, f.f64("accel")?);
            Record::Odom(OdomRecord {
                pose,
                tv,
                rv,
                accel,
                time_us: f.trailer()?,
            })
        }
        "FLASER" => {
            let n = f.count("num_readings")?;
            let ranges = f.values(n, "range")?;
            let laser_pose = f.pose(["x", "y", "theta"])?;
            let odometry_pose = f.pose(["odom_x", "odom_y", "odom_theta"])?;
            Record::Laser(LaserRecord {
                format: LaserFormat::Flaser,
                start_angle_rad: -PI / 2.0,
                angular_resolution_rad: PI / (n.max(2) - 1) as f64,
                max_range_m: FLASER_MAX_RANGE_M,
                ranges,
                remissions: Vec::new(),
                laser_pose: Some(laser_pose),
                odometry_pose: Some(odometry_pose),
                time_us: f.trailer()?,
            })
        }
        _ => {
            let robot = message == "ROBOTLASER1";
            f.token("laser_type")?;
            let start_angle_rad = f.f64("start_angle")?;
            f.f64("fov")?;
            let angular_resolution_rad = f.f64("angular_resolution")?;
            let max_range_m = f.f32("maximum_range")?;
            f.f64("accuracy")?;
            f.token("remission_mode")?;
            let n = f.count("num_readings")?;
            let ranges = f.values(n, "range")?;
            let n_remissions = f.count("num_remissions")?;
            let remissions = f.values(n_remissions, "remission")?;
            let (mut laser_pose, mut odometry_pose) = (None, None);
            if robot {
                laser_pose = Some(f.pose(["laser_x", "laser_y", "laser_theta"])?);
                odometry_pose = Some(f.pose(["robot_x", "robot_y", "robot_theta"])?);
                for field in ["tv", "rv", "forward_safety_dist", "side_safety_dist"] {
                    f.f64(field)?;
                }
                f.f64("turn_axis")?;
            }
            Record::Laser(LaserRecord {
                format: if robot {
                    LaserFormat::RobotLaser1
                } else {
                    LaserFormat::RawLaser1
                },
                start_angle_rad,
                angular_resolution_rad,
                max_range_m,
                ranges,
                remissions,
                laser_pose,
                odometry_pose,
                time_us: f.trailer()?,
            })
        }
    };
    Ok(Some(record))
}

/// Reads a whole log's records, in file order; errors carry the line number.
pub fn parse(text: &str) -> Result<Vec<Record>, CarmenError> {
    let mut records = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim_start().starts_with('#') {
            continue;
        }
        if let Some(r) = parse_line(line).map_err(|kind| CarmenError { line: i + 1, kind })? {
            records.push(r);
        }
    }
    Ok(records)
}

/// The text of a log as UTF-8; the error names the line of the first bad byte.
pub fn text(bytes: &[u8]) -> Result<&str, CarmenError> {
    std::str::from_utf8(bytes).map_err(|e| {
        let before = bytes.get(..e.valid_up_to()).unwrap_or_default();
        CarmenError {
            line: 1 + before.iter().filter(|&&b| b == b'\n').count(),
            kind: CarmenErrorKind::NotUtf8,
        }
    })
}

/// Message types skipped, with counts (for a warning).
fn skipped_messages(text: &str) -> BTreeMap<&str, usize> {
    let mut skipped = BTreeMap::new();
    for line in text.lines() {
        let Some(kind) = line.split_whitespace().next() else {
            continue;
        };
        let read = ["FLASER", "RAWLASER1", "ROBOTLASER1", "ODOM"].contains(&kind);
        if !read && !kind.starts_with('#') {
            *skipped.entry(kind).or_insert(0) += 1;
        }
    }
    skipped
}

/// A [`RobotLog`] from a log's text: the scans; as odometry the `ODOM` poses and the scans'
/// own odometry poses (for `RAWLASER1`, interpolated from `ODOM` at the scan's time), sorted
/// by time with one pose per time; no ground truth.
pub fn robot_log(text: &str) -> Result<RobotLog, CarmenError> {
    let records = parse(text)?;
    let mut log = RobotLog::default();
    let mut odom: Vec<StampedPose> = records
        .iter()
        .filter_map(|r| match r {
            Record::Odom(o) => Some(StampedPose {
                time_us: o.time_us,
                pose: o.pose,
            }),
            Record::Laser(_) => None,
        })
        .collect();
    if odom.windows(2).any(|w| w[1].time_us < w[0].time_us) {
        log.warnings
            .push("ODOM lines are not in time order; sorted".into());
        odom.sort_by_key(|p| p.time_us);
    }
    let mut unposed = 0;
    let mut odometry = odom.clone();
    for r in &records {
        let Record::Laser(laser) = r else { continue };
        let pose = laser
            .odometry_pose
            .or_else(|| pose_at(&odom, laser.time_us));
        match pose {
            Some(pose) => odometry.push(StampedPose {
                time_us: laser.time_us,
                pose,
            }),
            None => unposed += 1,
        }
        log.scans.push(laser.to_scan());
    }
    if unposed > 0 {
        log.warnings.push(format!(
            "{unposed} scans without a pose of their own lie outside the ODOM lines' time span"
        ));
    }
    if log.scans.windows(2).any(|w| w[1].time_us < w[0].time_us) {
        log.warnings
            .push("scans are not in time order; sorted".into());
        log.scans.sort_by_key(|s| s.time_us);
    }
    odometry.sort_by_key(|p| p.time_us);
    odometry.dedup_by_key(|p| p.time_us);
    log.odometry = odometry;
    for (kind, count) in skipped_messages(text) {
        log.warnings.push(format!("skipped {count} {kind} lines"));
    }
    Ok(log)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_parse_exactly() {
        let cases = [
            ("976052905.167303", 976_052_905_167_303),
            ("1134864645.90321", 1_134_864_645_903_210),
            ("1134864629.895182", 1_134_864_629_895_182),
            ("0.000001", 1),
            ("12", 12_000_000),
            ("12.", 12_000_000),
            ("-1.5", -1_500_000),
        ];
        for (text, us) in cases {
            assert_eq!(parse_timestamp_us(text), Ok(us), "{text}");
        }
        // Multiplying the float truncates this one to 261326.
        assert_eq!(parse_timestamp_us("0.261327"), Ok(261_327));
        assert_ne!((0.261_327f64 * 1e6) as i64, 261_327);
        for bad in [
            "",
            ".5",
            "1.2.3",
            "1.1234567",
            "1e9",
            "abc",
            "99999999999999999.0",
        ] {
            assert!(parse_timestamp_us(bad).is_err(), "{bad}");
        }
        assert_eq!(timestamp_resolution_us("1134864645.90321"), 10);
        assert_eq!(timestamp_resolution_us("976052905.167303"), 1);
        assert_eq!(timestamp_resolution_us("5"), 1_000_000);
    }

    const FLASER: &str = "FLASER 3 1.0 2.0 81.91 10 20 0.5 11 21 0.6 100.25 host 0.1";

    #[test]
    fn reads_flaser() {
        let Ok(Some(Record::Laser(r))) = parse_line(FLASER) else {
            panic!("not read")
        };
        assert_eq!(r.format, LaserFormat::Flaser);
        assert_eq!(r.ranges, [1.0, 2.0, 81.91]);
        assert_eq!(r.time_us, 100_250_000);
        assert_eq!(r.laser_pose, Some(Pose2::new(10.0, 20.0, 0.5)));
        assert_eq!(r.odometry_pose, Some(Pose2::new(11.0, 21.0, 0.6)));
        let scan = r.to_scan();
        let angles: Vec<f32> = scan.beams.iter().map(|b| b.angle_rad).collect();
        assert_eq!(angles, [-PI as f32 / 2.0, 0.0, PI as f32 / 2.0]);
        assert!(scan.is_return(&scan.beams[1]));
        assert!(!scan.is_return(&scan.beams[2]), "81.91 is a no-return");
    }

    #[test]
    fn reads_rawlaser1_robotlaser1_and_odom() {
        let raw = "RAWLASER1 0 -1.5 3.0 1.5 80 0.01 0 3 1 2 3 2 7 8 5.000001 h 5";
        let Ok(Some(Record::Laser(r))) = parse_line(raw) else {
            panic!("not read")
        };
        assert_eq!(r.format, LaserFormat::RawLaser1);
        assert_eq!((r.start_angle_rad, r.angular_resolution_rad), (-1.5, 1.5));
        assert_eq!(
            (r.ranges.len(), r.remissions.as_slice()),
            (3, &[7.0, 8.0][..])
        );
        assert_eq!((r.time_us, r.odometry_pose), (5_000_001, None));
        let angles: Vec<f32> = r.to_scan().beams.iter().map(|b| b.angle_rad).collect();
        assert_eq!(angles, [-1.5, 0.0, 1.5]);

        let robot = "ROBOTLASER1 0 -1.5 3.0 1.5 80 0.01 0 2 1 2 0 \
                     1 2 0.1 3 4 0.2 0.5 0.1 0.3 0.2 0 7.5 h 7.5";
        let Ok(Some(Record::Laser(r))) = parse_line(robot) else {
            panic!("not read")
        };
        assert_eq!(r.format, LaserFormat::RobotLaser1);
        assert_eq!(r.laser_pose, Some(Pose2::new(1.0, 2.0, 0.1)));
        assert_eq!(r.odometry_pose, Some(Pose2::new(3.0, 4.0, 0.2)));

        let odom = "ODOM 1 2 0.5 0.3 0.1 0 976052857.337284 fromBag 976052857.337284";
        let Ok(Some(Record::Odom(o))) = parse_line(odom) else {
            panic!("not read")
        };
        assert_eq!(
            (o.pose, o.tv, o.time_us),
            (Pose2::new(1.0, 2.0, 0.5), 0.3, 976_052_857_337_284)
        );
        assert_eq!(parse_line("PARAM robot_width 0.5 h 1"), Ok(None));
        assert_eq!(parse_line("   "), Ok(None));
    }

    #[test]
    fn malformed_lines_are_errors_with_line_numbers() {
        let text = format!("# comment\n{FLASER}\nODOM 1 2 x 0 0 0 1.0 h 1.0\n");
        let err = parse(&text).expect_err("bad theta");
        assert_eq!(err.line, 3);
        assert!(matches!(
            err.kind,
            CarmenErrorKind::BadNumber { field: "theta", .. }
        ));
        assert!(err.to_string().starts_with("line 3: ODOM"), "{err}");

        let cases = [
            ("FLASER 4 1 2 3", "range"),
            ("FLASER 3 1 2 3 0 0 0 0 0 0", "ipc_timestamp"),
            ("ODOM 1 2 3 0 0 0 1.0", "hostname"),
            ("RAWLASER1 0 -1.5 3.0 1.5 80 0.01 0 2 1 2", "num_remissions"),
        ];
        for (line, field) in cases {
            let err = parse(line).expect_err(line);
            assert_eq!(err.line, 1);
            assert!(
                matches!(err.kind, CarmenErrorKind::MissingField { field: f, .. } if f == field),
                "{line}: {err}"
            );
        }
        let err = parse("ODOM 1 2 3 0 0 0 1.0 h 1.0 extra").expect_err("extra");
        assert!(matches!(
            err.kind,
            CarmenErrorKind::ExtraFields { extra: 1, .. }
        ));
        let err = parse("FLASER -3 1").expect_err("count");
        assert!(matches!(err.kind, CarmenErrorKind::BadCount { .. }));
        let err = parse("ODOM 1 2 3 0 0 0 1.0000001 h 1.0").expect_err("stamp");
        assert!(matches!(err.kind, CarmenErrorKind::Timestamp { .. }));
        let err = super::text(b"ODOM\n\xff\n").expect_err("utf-8");
        assert_eq!((err.line, err.kind), (2, CarmenErrorKind::NotUtf8));
    }

    #[test]
    fn rawlaser_poses_are_interpolated_from_odom() {
        let text = "ODOM 0 0 0 0 0 0 1.0 h 1\n\
                    RAWLASER1 0 -1.5 3.0 1.5 80 0.01 0 1 1 0 1.5 h 1.5\n\
                    ODOM 2 0 0 0 0 0 2.0 h 2\n\
                    RAWLASER1 0 -1.5 3.0 1.5 80 0.01 0 1 1 0 3.0 h 3\n\
                    PARAM a b h 1\n";
        let log = robot_log(text).expect("log");
        assert_eq!(log.scans.len(), 2);
        let times: Vec<i64> = log.odometry.iter().map(|p| p.time_us).collect();
        assert_eq!(times, [1_000_000, 1_500_000, 2_000_000]);
        assert_eq!(log.odometry[1].pose.x, 1.0);
        assert!(log.truth.is_empty());
        assert_eq!(log.warnings.len(), 2, "{:?}", log.warnings);
        assert!(log.warnings.iter().any(|w| w.contains("1 scans")));
        assert!(log.warnings.iter().any(|w| w == "skipped 1 PARAM lines"));
    }
}
