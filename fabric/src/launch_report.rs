//! The run report (`--report FILE`, JSON): what ran, which vehicles failed and when, what was
//! rejected and why, and every vehicle's final pose and map (f64 in JSON round-trips exactly).

use dmv_agent::GmMap;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A vehicle dropped from the team.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fault {
    pub agent: usize,
    /// The time step in which it was dropped.
    pub step: usize,
    /// The phase in which it was dropped (`Topology`, `Round`, `Correct`, `Finish`, `Ready`).
    pub phase: String,
    pub iteration: u32,
    pub cause: String,
}

/// One vehicle's outcome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentReport {
    pub id: usize,
    /// True when it answered every phase to the end.
    pub finished: bool,
    /// Rejected buffers per reason (keys of [`crate::wire::RejectReason::key`]).
    pub rejected: BTreeMap<String, u64>,
    /// Neighbour maps that never arrived in a round (the neighbour died or was late).
    pub missing_maps: u64,
    /// Components broadcast in rounds with at least one neighbour; on the wire each costs
    /// [`crate::wire::COMPONENT_BYTES`] plus one header per message.
    pub components_sent: u64,
    pub pose: Option<[f64; 3]>,
    pub map_digest: Option<u64>,
    pub final_map: Option<GmMap>,
}

/// The report of one run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub run_id: String,
    pub vehicles: usize,
    pub steps: usize,
    pub consensus_steps: usize,
    pub completed_steps: usize,
    pub faults: Vec<Fault>,
    pub rejected_total: BTreeMap<String, u64>,
    pub agents: Vec<AgentReport>,
    /// Wall time of the run (informative only).
    pub elapsed_ms: f64,
    /// iceoryx2 files of this run still present after shutdown (should be empty).
    pub leftover_files: Vec<String>,
}

impl Report {
    /// One line per vehicle and fault, for the terminal.
    #[must_use]
    pub fn summary(&self) -> String {
        let mut s = format!(
            "run {}: {} vehicles, {}/{} steps, L = {}, {:.0} ms\n",
            self.run_id, self.vehicles, self.completed_steps, self.steps, self.consensus_steps, self.elapsed_ms
        );
        for f in &self.faults {
            s += &format!(
                "fault: vehicle {} dropped at step {} ({} {}): {}\n",
                f.agent, f.step, f.phase, f.iteration, f.cause
            );
        }
        let rej: u64 = self.rejected_total.values().sum();
        if rej > 0 {
            let parts: Vec<String> =
                self.rejected_total.iter().filter(|(_, v)| **v > 0).map(|(k, v)| format!("{k} {v}")).collect();
            s += &format!("rejected buffers: {}\n", parts.join(", "));
        }
        for a in &self.agents {
            s += &format!(
                "vehicle {}: {}, map {} components, missing maps {}\n",
                a.id,
                if a.finished { "finished" } else { "dropped" },
                a.final_map.as_ref().map_or(0, |m| m.len()),
                a.missing_maps
            );
        }
        if !self.leftover_files.is_empty() {
            s += &format!("leftover iceoryx2 files: {}\n", self.leftover_files.len());
        }
        s
    }
}
