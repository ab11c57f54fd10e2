//! The `botlab` subcommands.

pub mod astar_test;
pub mod movingai;
pub mod pf_bench;
pub mod relations;
pub mod slam;
