//! Monte Carlo localization: the odometry action model, the lidar sensor models and the
//! particle filter; and the pose between its updates (SLAM's carried forward by odometry).

pub mod action_model;
pub mod particle_filter;
pub mod pose_fusion;
pub mod sensor_model;

pub use action_model::{MotionModel, OdometryModel, OdometryModelConfig};
pub use particle_filter::{Particle, ParticleFilter, ParticleFilterConfig};
pub use pose_fusion::{PoseFusion, PoseHistory};
pub use sensor_model::{
    EndpointModel, LikelihoodField, PreparedScan, Ray, SensorModel, SensorModelConfig,
    SensorModelKind,
};
