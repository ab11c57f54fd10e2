//! Planning: the obstacle distance grid, A*, and readers for the benchmark suites it is
//! judged on (the course's A* suite, Moving AI scenarios).

pub mod astar;
pub mod course_suite;
pub mod distance;
pub mod movingai;
mod search;

pub use astar::{Path, PlanError, Planner, PlannerConfig, PlannerConfigError, SearchKernel};
pub use distance::{DistanceTransform, ObstacleDistanceGrid};
