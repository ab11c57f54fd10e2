//! The MBot's autonomy algorithms: geometry, occupancy grids, obstacle distances, planning,
//! mapping, localization and SLAM, motion control, the simulated robot (with the firmware's
//! logic in the loop), and the readers of the logs they are measured on.
//!
//! Pure, deterministic and synchronous: no async runtime, no hardware, no I/O beyond parsing
//! bytes and text, so every algorithm is callable from a unit test.

pub mod camera;
pub mod control;
pub mod eval;
pub mod exploration;
pub mod geometry;
pub mod grid;
pub mod localization;
pub mod logs;
pub mod mapping;
pub mod perception;
pub mod planning;
pub mod robot;
pub mod scan;
pub mod sim;
pub mod slam;
#[cfg(test)]
mod test_support;
