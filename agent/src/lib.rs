//! `dmv-agent`: the estimator of one vehicle in distributed multi-vehicle PHD-SLAM
//! (the paper in `../shared/paper/dmv-phd-slam.md`). Pure math: no IPC, no wall clock in the
//! estimates, seeded RNGs, fixed reduction orders.

pub mod config;
pub mod consensus;
pub mod fusion;
pub mod gaussian;
pub mod gm;
pub mod models;

pub use config::{EstimateKind, FilterConfig, LikelihoodKind};
pub use consensus::{metropolis_weights, ConsensusWeights, TopologyError};
pub use fusion::{fuse_pair, FusionConfig, Neighbourhood};
pub use gaussian::Component;
pub use gm::{GmMap, ReducerConfig};
pub use models::{Control, FieldOfView, Measurement, Pose, RangeBearingModel, UnicycleModel};
