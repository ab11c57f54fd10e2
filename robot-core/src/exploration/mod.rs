//! Frontier exploration: find where the known map ends, choose where to go next, and the state
//! machine that maps the whole world and comes home.

pub mod explorer;
pub mod frontiers;

pub use explorer::{
    ExplorationState, Explorer, ExplorerCommand, ExplorerConfig, NavFeedback, Transition,
};
pub use frontiers::{
    find_frontiers, path_distances, Detection, Frontier, FrontierConfig, FrontierCost,
};
