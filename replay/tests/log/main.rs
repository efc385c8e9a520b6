//! The run-log format's integration tests, in one binary (one link instead of six).

/// A synthetic run log built by hand, shared by the modules below.
mod common;

/// Sound MCAP holding bad run-log records: each reported by kind, topic and step.
mod bad_records;
/// A writer killed at any byte: complete steps recovered, damage reported.
mod kill_safety;
/// The log is standard MCAP: the `mcap` crate's own readers agree.
mod mcap_compat;
/// Every chart renders, with axis ranges that hold the data.
mod plots;
/// Write, read back, bit for bit; what the log cannot hold is refused.
mod roundtrip;
/// `/run_end` and scores that are not there.
mod run_end;
