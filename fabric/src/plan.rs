//! The run plan: everything the supervisor and every agent process of one run agree on. The
//! supervisor writes it as JSON and passes the path to each `dmvslam agent`; the iceoryx2
//! configuration (prefix, limits) is derived from it, so all processes size services alike.

use crate::algorithms::Algorithm;
use crate::topology::TopologySpec;
use crate::wire::{MapKind, WireFormat, STANDIN_ALGORITHM};
use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Duration;

/// Largest team the fixed-size command layout carries.
pub const MAX_VEHICLES: usize = 32;

/// Sizes of the buffers and services.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// The largest map (components) a publisher may send; maps beyond it are refused by the
    /// sender and rejected by the receiver.
    pub max_components: usize,
    /// Components a map publisher has room for at start; it grows by powers of two.
    pub initial_slice_len: usize,
    /// Samples a map subscriber buffers (room for a neighbour's map plus stray samples).
    pub subscriber_buffer: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self { max_components: 4096, initial_slice_len: 256, subscriber_buffer: 4 }
    }
}

/// Deadlines of the protocol, in milliseconds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Deadlines {
    /// All agents must report ready within this after the launch.
    pub startup_ms: u64,
    /// Each phase (topology, one consensus round, correction, finish) closes within this.
    pub phase_ms: u64,
    /// While waiting, peers' liveness (Node::list) is checked whenever no event came for this long.
    pub liveness_ms: u64,
    /// An agent without a command from the supervisor for this long gives up.
    pub command_ms: u64,
}

impl Default for Deadlines {
    fn default() -> Self {
        Self { startup_ms: 30_000, phase_ms: 10_000, liveness_ms: 100, command_ms: 30_000 }
    }
}

impl Deadlines {
    #[must_use]
    pub fn liveness(&self) -> Duration {
        Duration::from_millis(self.liveness_ms.max(1))
    }
}

/// Which estimator each agent runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum EstimatorSpec {
    /// The deterministic stand-in of [`crate::estimator::StandIn`] with this many components.
    StandIn { components: usize },
    /// The vehicles of `algorithm` (a distributed one of [`crate::algorithms`]; DMV-PHD-SLAM's
    /// `dmv_agent::slam::Vehicle` by default) on trial `trial` of a scenario (embedded name or
    /// TOML path), with its seed and number of steps replaced by these.
    /// `dataset` replaces the folder of a dataset scenario (`--dataset DIR`).
    Scenario {
        scenario: String,
        trial: u64,
        seed: u64,
        steps: usize,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        dataset: Option<String>,
        #[serde(default)]
        algorithm: Algorithm,
    },
}

/// One run of a team.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    pub run_id: u64,
    pub vehicles: usize,
    pub steps: usize,
    /// Consensus iterations L per time step.
    pub consensus_steps: usize,
    pub seed: u64,
    pub estimator: EstimatorSpec,
    pub topology: TopologySpec,
    /// How the supervisor turns each step's links into the weights of every consensus
    /// iteration: a scenario's `consensus_weights` already resolved for L
    /// (`WeightRule::per_iteration`, as `plan_of` does; the supervisor applies it as it is to
    /// each of the L iterations); Metropolis by default and for the stand-in.
    #[serde(default)]
    pub weights: dmv_agent::WeightRule,
    pub limits: Limits,
    pub deadlines: Deadlines,
    /// A recorder (`launch --record`, [`crate::recorder`]) takes part: the agents publish a
    /// step record each step and the supervisor waits for the recorder's acknowledgements.
    #[serde(default)]
    pub record: bool,
}

/// A plan that cannot run.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// The team size is outside 2..=MAX_VEHICLES.
    #[error("team of {0} vehicles: supported are 2..={MAX_VEHICLES}")]
    TeamSize(usize),
    /// Limits are inconsistent (e.g. initial slice larger than the maximum).
    #[error("limits: {0}")]
    Limits(String),
    /// The plan file could not be read or written.
    #[error("plan file {path}: {source}")]
    Io { path: String, source: std::io::Error },
    /// The plan file is not a valid plan.
    #[error("plan file {path}: {source}")]
    Parse { path: String, source: serde_json::Error },
    /// The topology is invalid for this team.
    #[error("topology: {0}")]
    Topology(String),
    /// The algorithm cannot run as a team of agent processes, or not with these options.
    #[error("{0}")]
    Algorithm(String),
}

impl Plan {
    /// Checks team size, limits and topology.
    pub fn validate(&self) -> Result<(), PlanError> {
        if !(2..=MAX_VEHICLES).contains(&self.vehicles) {
            return Err(PlanError::TeamSize(self.vehicles));
        }
        let l = &self.limits;
        if l.initial_slice_len == 0 || l.initial_slice_len > l.max_components {
            return Err(PlanError::Limits(format!(
                "initial_slice_len {} must be in 1..=max_components {}",
                l.initial_slice_len, l.max_components
            )));
        }
        let d = &self.deadlines;
        if d.command_ms < d.phase_ms {
            return Err(PlanError::Limits(format!(
                "command deadline {} ms is shorter than the phase deadline {} ms",
                d.command_ms, d.phase_ms
            )));
        }
        if l.subscriber_buffer == 0 {
            return Err(PlanError::Limits("subscriber_buffer must be at least 1".into()));
        }
        if let EstimatorSpec::Scenario { algorithm, .. } = self.estimator {
            if self.record && algorithm != Algorithm::DmvPhdSlam {
                return Err(PlanError::Algorithm(format!(
                    "--record records DMV-PHD-SLAM runs (the run log holds its GM maps, estimates and particle weights); {algorithm} cannot be recorded: drop --record"
                )));
            }
        }
        if self.record {
            if !matches!(self.estimator, EstimatorSpec::Scenario { .. }) {
                return Err(PlanError::Limits("recording needs a scenario (the stand-in has no run-log form)".into()));
            }
            // the recorder's map subscriber holds a round's map and the final one (see recorder)
            if l.subscriber_buffer < 2 {
                return Err(PlanError::Limits("recording needs subscriber_buffer of at least 2".into()));
            }
        }
        if let EstimatorSpec::StandIn { components } = self.estimator {
            if components > l.max_components {
                return Err(PlanError::Limits(format!("stand-in maps of {components} exceed max_components")));
            }
        }
        self.weights.validate(self.vehicles).map_err(|e| PlanError::Topology(format!("consensus weights: {e}")))?;
        self.topology.validate(self.vehicles).map_err(PlanError::Topology)
    }

    /// The algorithm's code and kind of map every map buffer of the run has.
    #[must_use]
    pub fn wire_format(&self) -> WireFormat {
        match &self.estimator {
            EstimatorSpec::StandIn { .. } => WireFormat { algorithm: STANDIN_ALGORITHM, kind: MapKind::Gaussian },
            EstimatorSpec::Scenario { algorithm, .. } => algorithm.wire_format(),
        }
    }

    /// A centralised algorithm (C-EKF-SLAM(-KA)): the vehicles send their scans to a fusion
    /// centre process ([`crate::centre`]), which runs the one estimator of the team.
    #[must_use]
    pub fn is_centralised(&self) -> bool {
        self.algorithm().is_some_and(Algorithm::is_centralised)
    }

    /// The algorithm of a scenario run (`None`: the stand-in).
    #[must_use]
    pub fn algorithm(&self) -> Option<Algorithm> {
        match &self.estimator {
            EstimatorSpec::StandIn { .. } => None,
            EstimatorSpec::Scenario { algorithm, .. } => Some(*algorithm),
        }
    }

    /// File prefix of all iceoryx2 resources of this run (isolates concurrent runs).
    #[must_use]
    pub fn prefix(&self) -> String {
        prefix_for(self.run_id)
    }

    /// The iceoryx2 configuration of this run: its own prefix and limits sized to the team.
    #[must_use]
    pub fn iceoryx_config(&self) -> Config {
        iceoryx_config(self.run_id, self.vehicles)
    }

    pub fn write(&self, path: &Path) -> Result<(), PlanError> {
        let io = |source| PlanError::Io { path: path.display().to_string(), source };
        let text = serde_json::to_string_pretty(self)
            .map_err(|source| PlanError::Parse { path: path.display().to_string(), source })?;
        std::fs::write(path, text).map_err(io)
    }

    pub fn read(path: &Path) -> Result<Self, PlanError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| PlanError::Io { path: path.display().to_string(), source })?;
        let plan: Plan = serde_json::from_str(&text)
            .map_err(|source| PlanError::Parse { path: path.display().to_string(), source })?;
        plan.validate()?;
        Ok(plan)
    }
}

/// Length of every prefix made by [`prefix_for`].
pub const PREFIX_LEN: usize = 20;

/// `dmv` + 16 hex digits of the run id + `_`.
#[must_use]
pub fn prefix_for(run_id: u64) -> String {
    format!("dmv{run_id:016x}_")
}

/// The run id of a prefix made by [`prefix_for`].
#[must_use]
pub fn run_id_of_prefix(name: &str) -> Option<u64> {
    let p = name.get(..PREFIX_LEN)?;
    if !p.starts_with("dmv") || !p.ends_with('_') {
        return None;
    }
    u64::from_str_radix(&p[3..19], 16).ok()
}

/// The iceoryx2 configuration for a run of `vehicles` (see [`Plan::iceoryx_config`]). Every
/// service builder also sets its own limits explicitly; these defaults cover anything else.
#[must_use]
pub fn iceoryx_config(run_id: u64, vehicles: usize) -> Config {
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(prefix_for(run_id).as_bytes()).expect("prefix is a valid file name");
    let ps = &mut cfg.defaults.publish_subscribe;
    // the vehicles, the supervisor, the recorder of `launch --record` and a spare (hostile tests)
    ps.max_nodes = vehicles + 4;
    ps.max_subscribers = vehicles + 2;
    ps.max_publishers = vehicles + 2;
    let ev = &mut cfg.defaults.event;
    ev.max_nodes = vehicles + 4;
    ev.max_listeners = vehicles + 2;
    ev.max_notifiers = vehicles + 2;
    cfg
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn plan() -> Plan {
        Plan {
            run_id: 0xabc,
            vehicles: 4,
            steps: 3,
            consensus_steps: 2,
            seed: 1,
            estimator: EstimatorSpec::StandIn { components: 5 },
            topology: TopologySpec::Ring,
            weights: dmv_agent::WeightRule::Metropolis,
            limits: Limits::default(),
            deadlines: Deadlines::default(),
            record: false,
        }
    }

    #[test]
    fn prefix_round_trips() {
        let p = prefix_for(0xdead_beef_0000_0001);
        assert_eq!(p.len(), PREFIX_LEN);
        assert_eq!(run_id_of_prefix(&format!("{p}1234.node")), Some(0xdead_beef_0000_0001));
        assert_eq!(run_id_of_prefix("iox2_1234"), None);
    }

    #[test]
    fn plans_are_checked() {
        assert!(plan().validate().is_ok());
        assert!(matches!(Plan { vehicles: 1, ..plan() }.validate(), Err(PlanError::TeamSize(1))));
        assert!(matches!(Plan { vehicles: 33, ..plan() }.validate(), Err(PlanError::TeamSize(33))));
        let mut p = plan();
        p.limits.initial_slice_len = p.limits.max_components + 1;
        assert!(matches!(p.validate(), Err(PlanError::Limits(_))));
        // the stand-in has no run-log form; a scenario with a one-sample buffer cannot record
        let e = Plan { record: true, ..plan() }.validate().unwrap_err().to_string();
        assert!(e.contains("recording needs a scenario"), "{e}");
        let scenario = |algorithm| EstimatorSpec::Scenario {
            scenario: "paper-sim".into(),
            trial: 0,
            seed: 1,
            steps: 3,
            dataset: None,
            algorithm,
        };
        let mut p = Plan { record: true, estimator: scenario(Algorithm::DmvPhdSlam), ..plan() };
        assert!(p.validate().is_ok());
        p.limits.subscriber_buffer = 1;
        assert!(p.validate().unwrap_err().to_string().contains("subscriber_buffer of at least 2"));
        // a baseline is not recorded; a centralised algorithm runs with a fusion centre
        let e = Plan { record: true, estimator: scenario(Algorithm::DFastSlamKa), ..plan() }.validate().unwrap_err();
        assert!(e.to_string().contains("D-FastSLAM-KA cannot be recorded"), "{e}");
        assert!(Plan { estimator: scenario(Algorithm::DFastSlamKa), ..plan() }.validate().is_ok());
        let p = Plan { estimator: scenario(Algorithm::CEkfSlam), ..plan() };
        assert!(p.validate().is_ok() && p.is_centralised() && !plan().is_centralised());
        let e = Plan { record: true, estimator: scenario(Algorithm::CEkfSlamKa), ..plan() }.validate().unwrap_err();
        assert!(e.to_string().contains("C-EKF-SLAM-KA cannot be recorded"), "{e}");
        // the wire format follows the algorithm
        assert_eq!(plan().wire_format().algorithm, STANDIN_ALGORITHM);
        let p = Plan { estimator: scenario(Algorithm::DFastSlam), ..plan() };
        assert_eq!(p.wire_format(), Algorithm::DFastSlam.wire_format());
        assert_eq!(p.wire_format().kind, MapKind::Landmarks);
    }

    /// A plan file of before `algorithm` existed reads as DMV-PHD-SLAM.
    #[test]
    fn the_algorithm_defaults_to_dmv_phd_slam() {
        let text = r#"{"scenario": {"scenario": "paper-sim", "trial": 0, "seed": 1, "steps": 3}}"#;
        let spec: EstimatorSpec = serde_json::from_str(text).unwrap();
        assert!(matches!(spec, EstimatorSpec::Scenario { algorithm: Algorithm::DmvPhdSlam, .. }));
        let text = r#"{"scenario": {"scenario": "paper-sim", "trial": 0, "seed": 1, "steps": 3, "algorithm": "d-fastslam-ka"}}"#;
        let spec: EstimatorSpec = serde_json::from_str(text).unwrap();
        assert!(matches!(spec, EstimatorSpec::Scenario { algorithm: Algorithm::DFastSlamKa, .. }));
    }

    #[test]
    fn plan_file_round_trips() {
        let dir = std::env::temp_dir().join(format!("dmv-plan-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("plan.json");
        plan().write(&f).unwrap();
        assert_eq!(Plan::read(&f).unwrap(), plan());
        std::fs::write(&f, "{\"run_id\": 1}").unwrap();
        let e = Plan::read(&f).unwrap_err().to_string();
        assert!(e.contains("plan.json"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
