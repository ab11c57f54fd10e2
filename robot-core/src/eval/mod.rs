//! Measuring results: summary statistics, trajectory errors against ground truth, and the
//! relations metric of the Freiburg SLAM benchmark.

mod stats;

pub use stats::Summary;
