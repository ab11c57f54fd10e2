//! Measuring results: summary statistics, trajectory errors against ground truth, and the
//! relations metric of the Freiburg SLAM benchmark.

mod relations;
mod stats;
mod trajectory;

pub use relations::{
    parse_relations, relations_error, Relation, RelationsError, RelationsParseError,
};
pub use stats::Summary;
pub use trajectory::{trajectory_error, TrajectoryError};
