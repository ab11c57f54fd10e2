//! Mapping: the log-odds occupancy mapper and its ray traversal (Bresenham; divide-and-step
//! kept for the comparison test).

pub mod mapper;
mod rays;

pub use mapper::{Mapper, MapperConfig};
