//! `dmv-scenarios`: scenario files (TOML), the world simulator, and topology scripts for
//! distributed multi-vehicle PHD-SLAM (Section VII-A of the paper).
//!
//! - [`scenario`]: the scenario format, [`load`] / [`parse`], and the embedded `paper-sim`.
//! - [`sim`]: [`simulate`] ground truth, noisy odometry, detections and clutter, and the
//!   distance-based communication graph; [`stats`] summarises a run.
//! - [`generator`]: `team-<N>`, N vehicles laid out in the world of paper-sim.
//! - [`datasets`]: loaders for UTIAS MRCLAM and Victoria Park, and the teams built from them.
//! - [`dataset_source`]: dataset scenarios (`[dataset]`) and [`trial_inputs`], the inputs of
//!   a trial whether simulated or from a dataset.
//! - [`topology`]: scripted adjacency (windows, events, partitions, drops).

pub mod controls;
pub mod dataset_source;
pub mod datasets;
mod filter_table;
pub mod generator;
mod raw;
pub mod scenario;
#[cfg(test)]
mod scenario_tests;
pub mod sim;
#[cfg(test)]
mod sim_tests;
mod spans;
pub mod topology;
#[cfg(test)]
mod topology_tests;

pub use dataset_source::{data_root, trial_inputs, DatasetSource, RecordedDataset};
pub use scenario::{
    embedded_names, load, load_with, parse, parse_recorded, parse_with, Area, Scenario, ScenarioError, VehicleSpec,
    WorldModel, MRCLAM_TOML, PAPER_SIM_TOML, SHARED_LOOP_TOML, VICTORIA_PARK_TOML,
};
pub use sim::{simulate, stats, SimRun, SimStats, SimStep, VehicleStep};
pub use topology::{Topology, TopologyError};
#[cfg(test)]
mod dataset_source_tests;
