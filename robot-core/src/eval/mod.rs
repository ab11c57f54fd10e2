//! Measuring results: summary statistics, trajectory errors against ground truth, the
//! relations metric of the Freiburg SLAM benchmark, map agreement, and where the ground truth's
//! tracked point sits on the robot.

mod map_agreement;
mod relations;
mod stats;
mod trajectory;
mod truth_offset;

pub use map_agreement::{map_agreement, MapAgreement};
pub use relations::{
    parse_relations, relations_error, Relation, RelationsError, RelationsParseError,
};
pub use stats::Summary;
pub use trajectory::{trajectory_error, TrajectoryError};
pub use truth_offset::{fit_truth_offset, TruthOffset};
