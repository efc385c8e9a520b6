//! The in-process team: every vehicle in one process, one synchronous loop per time step that
//! runs Algorithm 2 for every vehicle with L consensus iterations, rayon across vehicles.
//!
//! This is the reference execution that the multi-process runtime must match bit for bit. The
//! order of operations is fixed: in iteration ℓ every vehicle first publishes its estimate of
//! iteration ℓ − 1, then fuses with exactly its current neighbours' published maps, sorted by
//! vehicle id, with Metropolis weights from the current adjacency; after the L iterations every
//! vehicle takes its local step. Nothing depends on thread scheduling.

use crate::consensus::metropolis_weights;
use crate::gm::GmMap;
use crate::models::{Control, Measurement};
use crate::slam::{StepReport, Vehicle};
use rayon::prelude::*;
use std::time::Instant;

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
    /// Wall time of the local step (Algorithm 1) [s]. Measured, never used in the math.
    pub local_seconds: f64,
    /// Wall time of the L fusion iterations [s].
    pub fusion_seconds: f64,
    /// Components broadcast over all iterations of this step (0 when the vehicle had no
    /// neighbour: nothing is sent).
    pub components_sent: usize,
    /// Number of neighbours during this step.
    pub neighbours: usize,
}

/// A team of vehicles run in one process.
#[derive(Clone, Debug)]
pub struct Team {
    vehicles: Vec<Vehicle>,
    consensus_steps: usize,
}

impl Team {
    /// `vehicles[i].id()` must equal `i`.
    #[must_use]
    pub fn new(vehicles: Vec<Vehicle>, consensus_steps: usize) -> Self {
        debug_assert!(vehicles.iter().enumerate().all(|(i, v)| v.id() == i));
        Self { vehicles, consensus_steps }
    }

    #[must_use]
    pub fn vehicles(&self) -> &[Vehicle] {
        &self.vehicles
    }

    #[must_use]
    pub fn consensus_steps(&self) -> usize {
        self.consensus_steps
    }

    /// Vehicle `i`'s scan at its known initial pose ([`Vehicle::observe_initial`]).
    pub fn observe_initial(&mut self, i: usize, zs: &[crate::models::Measurement]) {
        self.vehicles[i].observe_initial(zs);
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
        mut on_round: impl FnMut(usize, &[GmMap]),
    ) -> Vec<VehicleStepOutcome> {
        let n = self.vehicles.len();
        assert_eq!(inputs.controls.len(), n, "one control per vehicle");
        assert_eq!(inputs.scans.len(), n, "one scan per vehicle");
        let weights = metropolis_weights(n, inputs.edges).expect("edges name existing vehicles");
        let mut fusion_seconds = vec![0.0; n];
        let mut sent = vec![0usize; n];
        for round in 0..self.consensus_steps {
            let published: Vec<GmMap> = self.vehicles.par_iter().map(Vehicle::broadcast_map).collect();
            on_round(round, &published);
            let times: Vec<f64> = self
                .vehicles
                .par_iter_mut()
                .enumerate()
                .map(|(r, v)| {
                    let nbs: Vec<(f64, &GmMap)> =
                        weights.neighbours[r].iter().map(|&(s, w)| (w, &published[s])).collect();
                    let start = Instant::now();
                    v.fuse(weights.own[r], &nbs);
                    start.elapsed().as_secs_f64()
                })
                .collect();
            for r in 0..n {
                fusion_seconds[r] += times[r];
                if !weights.neighbours[r].is_empty() {
                    sent[r] += published[r].len();
                }
            }
        }
        self.vehicles
            .par_iter_mut()
            .enumerate()
            .map(|(r, v)| {
                let start = Instant::now();
                let report = v.step(&inputs.controls[r], &inputs.scans[r]);
                VehicleStepOutcome {
                    report,
                    local_seconds: start.elapsed().as_secs_f64(),
                    fusion_seconds: fusion_seconds[r],
                    components_sent: sent[r],
                    neighbours: weights.neighbours[r].len(),
                }
            })
            .collect()
    }
}
