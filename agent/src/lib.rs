//! `dmv-agent`: the estimator of one vehicle in distributed multi-vehicle PHD-SLAM
//! (the paper in `../shared/paper/dmv-phd-slam.md`). Pure math: no IPC, no wall clock in the
//! estimates, seeded RNGs, fixed reduction orders.

pub mod ackermann;
pub mod config;
pub mod gaussian;
pub mod gm;
pub mod metrics;
pub mod models;
pub mod resample;
// pub mod slam; (needs fusion)
// pub mod team;
pub mod update;

pub use config::{EstimateKind, FilterConfig, LikelihoodKind};
pub use gaussian::Component;
pub use gm::{GmMap, ReducerConfig};
pub use metrics::{ospa, ospa_breakdown, OspaBreakdown, OspaError};
pub use models::{Control, FieldOfView, Measurement, Pose, RangeBearingModel, UnicycleModel};
