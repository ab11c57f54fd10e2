//! The `botlab` subcommands.

pub mod astar_test;
pub mod calibrate;
pub mod emulate;
pub mod explore;
pub mod movingai;
pub mod odometry_test;
pub mod pf_bench;
pub mod relations;
mod sim_robot;
pub mod slam;
pub mod square;
pub mod step_response;
pub mod ws_bench;
