//! The MBot's autonomy algorithms: geometry, occupancy grids, obstacle distances and planning.
//!
//! Pure, deterministic and synchronous: no async runtime, no hardware, no I/O beyond parsing
//! bytes and text, so every algorithm is callable from a unit test.

pub mod geometry;
pub mod grid;
pub mod planning;
