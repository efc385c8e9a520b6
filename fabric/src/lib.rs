//! Wire layout, iceoryx2 services, supervisor, agent process loop and launcher of dmvslam.
//!
//! - [`wire`]: the map buffer on the wire, exact conversion and validation of untrusted buffers.
//! - [`plan`]: what every process of a run agrees on; the run's iceoryx2 configuration.
//! - [`topology`]: time-varying adjacency and Metropolis weights.
//! - [`estimator`]: the estimator seam, the stand-in estimator and the in-process reference loop.
//! - [`services`]: service names and QoS, command and status messages, liveness.
//! - [`agent`]: the vehicle process. [`supervisor`]: the phase driver. [`launch`]: both together.
//! - [`bench`]: `dmvslam bench rounds`, zero-copy rounds against a socket + bincode baseline.
//! - [`preflight`]: stale-run cleanup and the /dev/shm budget. [`launch_report`]: the report of a launch.

pub mod agent;
pub mod bench;
pub mod estimator;
pub mod launch;
pub mod launch_report;
pub mod plan;
pub mod preflight;
pub mod services;
pub mod supervisor;
pub mod topology;
pub mod wire;
