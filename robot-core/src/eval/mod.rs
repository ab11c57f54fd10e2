//! Measuring results: summary statistics, trajectory errors against ground truth, the
//! relations metric of the Freiburg SLAM benchmark, and map agreement.

mod map_agreement;
mod relations;
mod stats;
mod trajectory;

pub use map_agreement::{map_agreement, MapAgreement};
pub use relations::{
    parse_relations, relations_error, Relation, RelationsError, RelationsParseError,
};
pub use stats::Summary;
pub use trajectory::{trajectory_error, TrajectoryError};
