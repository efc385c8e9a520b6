//! `dmv-agent`: the estimator of one vehicle in distributed multi-vehicle PHD-SLAM
//! (the paper in `../shared/paper/dmv-phd-slam.md`). Pure math: no IPC, no wall clock in the
//! estimates, seeded RNGs, fixed reduction orders.

// `!(x > 0.0)`-style tests are deliberate throughout the crate: unlike `x <= 0.0` they also
// reject NaN, which is what input validation and the factorisation guards need.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::nonminimal_bool)]

pub mod ackermann;
pub mod baselines;
mod component_key;
pub mod config;
pub mod consensus;
pub mod fusion;
pub mod gaussian;
pub mod gm;
pub mod metrics;
pub mod models;
pub mod proposal;
pub mod reducer;
pub mod resample;
pub mod sight;
pub mod slam;
pub mod team;
pub mod update;

pub use config::{EstimateKind, FilterConfig, LikelihoodKind, VehicleModel};
pub use consensus::{laplacian_weights, metropolis_weights, ConsensusWeights, TopologyError, WeightRule};
pub use fusion::{fuse_pair, FusionConfig, Neighbourhood};
pub use gaussian::Component;
pub use gm::{Extraction, GmMap, ReducerConfig};
pub use metrics::{ospa, ospa_breakdown, OspaBreakdown, OspaError};
pub use models::{Control, FieldOfView, Measurement, Pose, RangeBearingModel, UnicycleModel};
