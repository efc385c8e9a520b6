//! The in-process team: every vehicle in one process, one synchronous loop per time step that
//! runs Algorithm 2 for every vehicle with L consensus iterations, rayon across vehicles.
//!
//! This is the reference execution that the multi-process runtime must match bit for bit. The
//! order of operations is fixed: in iteration ℓ every vehicle first publishes its estimate of
//! iteration ℓ − 1, then fuses with exactly its current neighbours' published maps, sorted by
//! vehicle id, with consensus weights from the current adjacency (the team's
//! [`WeightRule`](crate::consensus::WeightRule), Metropolis by default); after the L
//! iterations every vehicle takes its local step. Nothing depends on thread scheduling.

use crate::baselines::team::DistributedTeam;
use crate::baselines::Scan;
use crate::gm::GmMap;
use crate::models::{Control, Measurement};
use crate::slam::{StepReport, Vehicle};

/// The inputs of one time step for the whole team.
#[derive(Clone, Copy, Debug)]
pub struct TeamInputs<'a> {
    /// Odometry of each vehicle, indexed by vehicle.
    pub controls: &'a [Control],
    /// Scan of each vehicle, indexed by vehicle.
    pub scans: &'a [Vec<Measurement>],
    /// Undirected links `(a, b)` with `a < b` that are up during this step.
    pub edges: &'a [(usize, usize)],
}

/// What one vehicle did in one time step.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleStepOutcome {
    pub report: StepReport,
    /// Wall time of the local step (Algorithm 1) \[s\]. Measured, never used in the math.
    pub local_seconds: f64,
    /// Wall time of the L consensus iterations \[s\]: computing the broadcast estimate `D̂`
    /// (Algorithm 2, steps 2 and 9) and fusing the neighbours' maps into the particles (30).
    pub fusion_seconds: f64,
    /// Components broadcast over all iterations of this step (0 when the vehicle had no
    /// neighbour: nothing is sent).
    pub components_sent: usize,
    /// Number of neighbours during this step.
    pub neighbours: usize,
}

/// A team of vehicles run in one process: [`DistributedTeam`] of DMV-PHD-SLAM vehicles, whose
/// loop every algorithm shares, with the scenario runner's infallible interface.
#[derive(Clone, Debug)]
pub struct Team {
    inner: DistributedTeam<Vehicle>,
}

impl Team {
    /// `vehicles[i].id()` must equal `i`.
    #[must_use]
    pub fn new(vehicles: Vec<Vehicle>, consensus_steps: usize) -> Self {
        Self { inner: DistributedTeam::new(vehicles, consensus_steps) }
    }

    /// The same team with consensus weights by `rule` ([`DistributedTeam::with_weight_rule`]).
    #[must_use]
    pub fn with_weight_rule(self, rule: crate::consensus::WeightRule) -> Self {
        Self { inner: self.inner.with_weight_rule(rule) }
    }

    #[must_use]
    pub fn weight_rule(&self) -> crate::consensus::WeightRule {
        self.inner.weight_rule()
    }

    #[must_use]
    pub fn vehicles(&self) -> &[Vehicle] {
        self.inner.members()
    }

    #[must_use]
    pub fn consensus_steps(&self) -> usize {
        self.inner.consensus_steps()
    }

    /// Vehicle `i`'s scan at its known initial pose ([`Vehicle::observe_initial`]).
    pub fn observe_initial(&mut self, i: usize, zs: &[Measurement]) {
        self.inner.member_mut(i).observe_initial(zs);
    }

    /// Runs one time step: L consensus iterations, then the local steps.
    ///
    /// # Panics
    /// If the inputs do not have one entry per vehicle or an edge names a missing vehicle
    /// (the caller validates scenario data first).
    pub fn step(&mut self, inputs: &TeamInputs<'_>) -> Vec<VehicleStepOutcome> {
        self.step_observed(inputs, |_, _| {})
    }

    /// [`step`](Self::step), calling `on_round(ℓ, published)` in every consensus iteration ℓ
    /// with the maps the vehicles published (indexed by vehicle) before they fuse them. The
    /// observer only reads: the math and its order are those of `step`, bit for bit.
    ///
    /// # Panics
    /// As [`step`](Self::step).
    pub fn step_observed(
        &mut self,
        inputs: &TeamInputs<'_>,
        on_round: impl FnMut(usize, &[GmMap]),
    ) -> Vec<VehicleStepOutcome> {
        let scans: Vec<Scan<'_>> = inputs.scans.iter().map(|z| Scan::unlabelled(z)).collect();
        match self.inner.step_observed(inputs.controls, &scans, inputs.edges, on_round) {
            Ok(outcomes) => outcomes,
            Err(e) => panic!("team step with invalid inputs: {e}"),
        }
    }
}
