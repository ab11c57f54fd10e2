//! Mapping: ray traversal and the log-odds occupancy mapper.

pub mod mapper;
pub mod rays;

pub use mapper::{Mapper, MapperConfig};
