//! The relations metric of the Freiburg SLAM benchmark (Kümmerle et al. 2009): for each
//! ground-truth relative motion between two timestamps, the error of the estimated relative
//! motion, as absolute translational (m) and rotational (deg) error.

use crate::eval::Summary;
use crate::geometry::{wrap_angle, Pose2};
use crate::logs::carmen::{parse_timestamp_us, timestamp_resolution_us};
use crate::scan::StampedPose;
use thiserror::Error;

/// One ground-truth relation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relation {
    /// First timestamp, µs.
    pub t1_us: i64,
    /// Second timestamp, µs.
    pub t2_us: i64,
    /// How far the stamps may be from the scans' (half their last decimal), µs.
    pub tolerance_us: i64,
    /// The true motion from the pose at t1 to the pose at t2, in the frame of the first.
    pub motion: Pose2,
}

/// A relations file that could not be read.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("line {line}: {message}")]
pub struct RelationsParseError {
    /// 1-based line number.
    pub line: usize,
    /// What was wrong.
    pub message: String,
}

/// Reads lines `t1 t2 x y z roll pitch yaw` (only x, y and yaw are used).
pub fn parse_relations(text: &str) -> Result<Vec<Relation>, RelationsParseError> {
    let mut relations = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let err = |message: String| RelationsParseError {
            line: i + 1,
            message,
        };
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.is_empty() || fields[0].starts_with('#') {
            continue;
        }
        if fields.len() != 8 {
            return Err(err(format!(
                "{} fields, expected `t1 t2 x y z roll pitch yaw`",
                fields.len()
            )));
        }
        let stamp = |k: usize| parse_timestamp_us(fields[k]).map_err(|e| err(e.to_string()));
        let number = |k: usize| {
            fields[k]
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| err(format!("`{}` is not a finite number", fields[k])))
        };
        let tolerance_us =
            timestamp_resolution_us(fields[0]).max(timestamp_resolution_us(fields[1])) / 2;
        relations.push(Relation {
            t1_us: stamp(0)?,
            t2_us: stamp(1)?,
            tolerance_us,
            motion: Pose2::new(number(2)?, number(3)?, number(7)?),
        });
    }
    Ok(relations)
}

/// The metric over the relations whose two stamps both match an estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelationsError {
    /// Relations evaluated.
    pub used: usize,
    /// Relations whose stamps matched no estimate.
    pub unmatched: usize,
    /// Absolute translational error, metres.
    pub translation_m: Summary,
    /// Absolute rotational error, degrees.
    pub rotation_deg: Summary,
}

/// Evaluates `estimates` (time-sorted) on `relations`; `None` when no relation matched.
pub fn relations_error(
    estimates: &[StampedPose],
    relations: &[Relation],
) -> Option<RelationsError> {
    let find = |t: i64, tolerance: i64| {
        let i = estimates.partition_point(|e| e.time_us < t.saturating_sub(tolerance));
        estimates
            .get(i)
            .filter(|e| e.time_us.abs_diff(t) <= tolerance.unsigned_abs())
            .map(|e| e.pose)
    };
    let (mut translation, mut rotation, mut unmatched) = (Vec::new(), Vec::new(), 0);
    for r in relations {
        let (Some(a), Some(b)) = (find(r.t1_us, r.tolerance_us), find(r.t2_us, r.tolerance_us))
        else {
            unmatched += 1;
            continue;
        };
        let error = r.motion.between(a.between(b));
        translation.push(error.x.hypot(error.y));
        rotation.push(wrap_angle(error.theta).abs().to_degrees());
    }
    Some(RelationsError {
        used: translation.len(),
        unmatched,
        translation_m: Summary::of(&translation)?,
        rotation_deg: Summary::of(&rotation)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relations_parse_with_exact_stamps() {
        let r = parse_relations(
            "976052905.167303 976052911.885496 -0.056990 -0.128430 0 0 0 -1.682210\n",
        )
        .expect("valid");
        assert_eq!(r[0].t1_us, 976_052_905_167_303);
        assert_eq!(r[0].tolerance_us, 0);
        assert!((r[0].motion.theta + 1.68221).abs() < 1e-12);
        let mit =
            parse_relations("1134864645.90321 1134864646.32420 0.31293 0.02935 0 0 0 0.24198")
                .expect("valid");
        assert_eq!(mit[0].tolerance_us, 5);
        assert_eq!(parse_relations("1 2 3\n").map_err(|e| e.line), Err(1));
        assert_eq!(
            parse_relations("\n1 x 0 0 0 0 0 0\n").map_err(|e| e.line),
            Err(2)
        );
    }

    #[test]
    fn perfect_estimates_have_zero_error_and_a_rotated_one_does_not() {
        let poses = [
            Pose2::new(0.0, 0.0, 0.0),
            Pose2::new(1.0, 0.0, 0.5),
            Pose2::new(1.5, 1.0, 1.0),
        ];
        let estimates: Vec<StampedPose> = poses
            .iter()
            .enumerate()
            .map(|(i, &pose)| StampedPose {
                time_us: i as i64 * 1000,
                pose,
            })
            .collect();
        let relations: Vec<Relation> = (0..2)
            .map(|i| Relation {
                t1_us: i * 1000,
                t2_us: (i + 1) * 1000,
                tolerance_us: 0,
                motion: poses[i as usize].between(poses[i as usize + 1]),
            })
            .chain([Relation {
                t1_us: 5,
                t2_us: 1000,
                tolerance_us: 0,
                motion: Pose2::default(),
            }])
            .collect();
        let e = relations_error(&estimates, &relations).expect("matched");
        assert_eq!((e.used, e.unmatched), (2, 1));
        assert!(e.translation_m.max < 1e-12 && e.rotation_deg.max < 1e-9);
        let mut bent = estimates.clone();
        bent[2].pose = Pose2::new(1.5, 1.1, 1.0);
        let e = relations_error(&bent, &relations).expect("matched");
        assert!((e.translation_m.max - 0.1).abs() < 1e-9);
    }
}
