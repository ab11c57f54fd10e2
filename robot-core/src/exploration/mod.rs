//! Frontier exploration: find where the known map ends, choose where to go next, and the state
//! machine that maps the whole world and comes home.

pub mod frontiers;

pub use frontiers::{find_frontiers, Detection, Frontier, FrontierConfig};
