//! Perception: what the camera sees. Tags (tag36h11) and their poses, cones by colour, the
//! camera's calibration, and the landmarks — crates and drop-off cones — that repeated
//! sightings place in the map.

pub mod calibration;
pub mod cones;
pub mod image_input;
pub mod landmarks;
pub mod pipeline;
pub mod tag36h11;
pub mod tag_pose;
pub mod tags;

use serde::{Deserialize, Serialize};

/// The warehouse's cone colours: red or green on a crate, blue or yellow at a drop-off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ConeColour {
    /// On a crate that goes to the yellow drop-off.
    Red,
    /// On a crate that goes to the blue drop-off.
    Green,
    /// A drop-off.
    Blue,
    /// A drop-off.
    Yellow,
}
