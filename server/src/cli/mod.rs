//! The `botlab` subcommands.

pub mod astar_test;
pub mod movingai;
