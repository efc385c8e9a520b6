//! Scenario files, the world simulator, dataset loaders and topology scripts.
pub mod datasets;
