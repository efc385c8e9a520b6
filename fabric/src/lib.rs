//! `dmv-fabric`: the runtime around the estimator. The in-process team runner and its report
//! (the reference execution), the wire layout, iceoryx2 services, supervisor, agent process loop
//! and launcher.
//!
//! - [`inprocess`], [`report`]: the in-process team (`dmvslam run`) and its report.
//! - [`algorithms`]: the estimator registry (`--algorithm`) and the scoring loop for any
//!   `TeamEstimator`; [`tables`]: `dmvslam table1` / `table2`.
//! - [`recording`]: run logs of the in-process team (`run --record`, `replay`, `report`);
//!   [`replay_settings`]: `replay`'s `[filter]` overrides; [`replay_diff`]: what `replay` found
//!   (bit identity, or the metric differences under overrides).
//! - [`recorder`]: the recorder of `launch --record`, a participant on iceoryx2;
//!   [`record_wire`]: the per-vehicle step record it receives.
//! - [`wire`]: the map buffer on the wire, exact conversion and validation of untrusted buffers;
//!   [`codec`]: every distributed algorithm's message (GM maps, labelled feature maps) in it.
//! - [`plan`]: what every process of a launch agrees on; the run's iceoryx2 configuration.
//! - [`topology`]: time-varying adjacency and consensus weights of a launch.
//! - [`estimator`]: the estimator seam of the agent process (any distributed algorithm of the
//!   registry behind one adapter), the stand-in estimator and its in-process reference loop.
//! - [`services`]: service names and QoS, command and status messages, liveness.
//! - [`agent`]: the vehicle process. [`supervisor`]: the phase driver. [`launch`]: both together.
//! - [`mod@bench`]: `dmvslam bench rounds`, zero-copy rounds against a socket + bincode baseline.
//! - [`preflight`]: stale-run cleanup and the /dev/shm budget. [`launch_report`]: the report of a
//!   launch.

pub mod agent;
pub mod algorithms;
pub mod bench;
pub mod centre;
pub mod codec;
pub mod estimator;
pub mod inbox;
pub mod inprocess;
pub mod launch;
pub mod launch_report;
pub mod memory;
pub mod plan;
pub mod preflight;
pub mod record_wire;
pub mod recorder;
pub mod recording;
pub mod replay_diff;
pub mod replay_settings;
pub mod report;
pub mod scan_wire;
pub mod services;
pub mod supervisor;
pub mod tables;
pub mod topology;
pub mod wire;
