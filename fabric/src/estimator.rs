//! The seam between the process fabric and a vehicle's estimator, and the in-process reference
//! loop the multi-process run must reproduce bit for bit.
//!
//! The agent process calls exactly [`AgentEstimator::publish`], [`AgentEstimator::fuse`] and
//! [`AgentEstimator::local_step`] in the order of [`run_reference`]: per time step, L rounds of
//! {every vehicle publishes, every vehicle fuses with its named neighbours sorted by id}, then
//! every vehicle's local step. Maps cross the seam in their wire form ([`WireMap`]).
//!
//! Every distributed algorithm of the registry ([`crate::algorithms`]: DMV-PHD-SLAM,
//! D-FastSLAM(-KA), DMV-PHD-SLAM-V1) plugs in through one adapter, [`DistributedAgent`]: its
//! `DistributedEstimator` built with the constructors and seeds of
//! [`crate::algorithms::build_team`], its message through a [`MapCodec`], its inputs (and the
//! labels of known association) from the same trial, and its per-step scores computed as
//! [`crate::algorithms::score_trial`] computes them. [`StandIn`] is a small deterministic
//! estimator that makes the plumbing testable without a scenario.

use crate::algorithms::{
    association_labels, check_runnable, fastslam_member, v1_grid, v1_member, Algorithm, AlgorithmError,
};
use crate::codec::MapCodec;
use crate::plan::{EstimatorSpec, Plan};
use crate::topology::{consensus_weights, restrict};
use crate::wire::{EncodeError, WireMap};
use dmv_agent::baselines::config::Association;
use dmv_agent::baselines::estimator::DistributedEstimator;
use dmv_agent::baselines::fastslam::FastSlam;
use dmv_agent::baselines::v1::V1Vehicle;
use dmv_agent::baselines::{BaselineError, Scan};
use dmv_agent::slam::{StepReport, Vehicle};
use dmv_agent::{Component, Control, GmMap, Measurement, Pose};
use dmv_scenarios::{Scenario, SimRun};
use nalgebra::{Matrix2, Vector2};

/// What the fabric needs of a vehicle's estimator.
pub trait AgentEstimator {
    /// The message to broadcast this round (for DMV-PHD-SLAM: D̂ without the light components).
    ///
    /// # Errors
    /// [`EncodeError`] when the message has no exact wire form.
    fn publish(&self) -> Result<WireMap, EncodeError>;
    /// The message to broadcast in a round in which no vehicle hears this one (no neighbour in
    /// the round's command): for the distributed estimators the empty map of
    /// `DistributedEstimator::unheard`, as in the in-process team; by default the full message.
    ///
    /// # Errors
    /// As [`AgentEstimator::publish`].
    fn publish_unheard(&self) -> Result<WireMap, EncodeError> {
        self.publish()
    }
    /// The map the final landmarks come from (DMV-PHD-SLAM, V1: the MAP particle's map; the
    /// FastSLAM baselines: the MAP particle's feature map), sent once for the report.
    ///
    /// # Errors
    /// As [`AgentEstimator::publish`].
    fn estimate(&self) -> Result<WireMap, EncodeError>;
    /// One consensus iteration with the neighbours' maps (validated, sorted by vehicle id).
    fn fuse(&mut self, own_weight: f64, neighbours: &[(f64, &WireMap)]);
    /// The local correction of time step `t`; its scores against the simulated truth when the
    /// estimator has one (the stand-in has none).
    ///
    /// # Errors
    /// [`EstimatorError::Step`] when the estimator rejects the step's inputs.
    fn local_step(&mut self, t: usize) -> Result<Option<StepScore>, EstimatorError>;
    /// The pose estimate `(x, y, θ)`.
    fn pose(&self) -> [f64; 3];
    /// The odometry and scan of time step `t`, for a run log (`None`: the estimator has none).
    fn inputs(&self, _t: usize) -> Option<(Control, &[Measurement])> {
        None
    }
    /// The landmark labels of the scan of time step `t` (known association), when it has them.
    fn labels(&self, _t: usize) -> Option<&[u64]> {
        None
    }
    /// What the last local step reported (pose, particle weights), for a run log.
    fn last_report(&self) -> Option<&StepReport> {
        None
    }
}

/// A deterministic stand-in: `k` components per vehicle, consensus is the index-wise convex
/// combination of weights, means and covariances (so SPD stays SPD), the local step scales the
/// weights and shifts the means by amounts that depend on `(id, t)`.
#[derive(Clone, Debug, PartialEq)]
pub struct StandIn {
    id: usize,
    map: GmMap,
    pose: [f64; 3],
}

impl StandIn {
    #[must_use]
    pub fn new(id: usize, components: usize, seed: u64) -> Self {
        let s = (seed % 97) as f64;
        let comps = (0..components)
            .map(|k| {
                let w = 0.5 + 0.1 * ((id * 7 + k * 3) % 5) as f64;
                let mean = Vector2::new(10.0 * k as f64 + id as f64 + 0.01 * s, 2.0 * id as f64 - k as f64);
                let c = 1.0 + 0.1 * id as f64;
                Component::new(w, mean, Matrix2::new(c, 0.1, 0.1, 2.0 + 0.01 * k as f64))
            })
            .collect();
        Self {
            id,
            map: GmMap { components: comps, delta: 1e-4 * (1 + id) as f64, viewpoint: None },
            pose: [id as f64, 0.0, 0.0],
        }
    }
}

impl AgentEstimator for StandIn {
    fn publish(&self) -> Result<WireMap, EncodeError> {
        self.map.encode()
    }

    fn estimate(&self) -> Result<WireMap, EncodeError> {
        self.publish()
    }

    fn fuse(&mut self, own_weight: f64, neighbours: &[(f64, &WireMap)]) {
        let decoded: Vec<(f64, GmMap)> = neighbours.iter().map(|(w, m)| (*w, GmMap::decode(m))).collect();
        let neighbours: Vec<(f64, &GmMap)> = decoded.iter().map(|(w, m)| (*w, m)).collect();
        let mut out = self.map.clone();
        out.delta = own_weight * self.map.delta + neighbours.iter().map(|(w, m)| w * m.delta).sum::<f64>();
        for (k, c) in out.components.iter_mut().enumerate() {
            let own = self.map.components[k];
            let (mut w, mut mean, mut cov) = (own_weight * own.weight, own.mean * own_weight, own.cov * own_weight);
            for (wj, m) in &neighbours {
                let o = m.components.get(k).unwrap_or(&own);
                w += wj * o.weight;
                mean += o.mean * *wj;
                cov += o.cov * *wj;
            }
            let off = cov[(0, 1)];
            *c = Component::new(w, mean, Matrix2::new(cov[(0, 0)], off, off, cov[(1, 1)]));
        }
        self.map = out;
    }

    fn local_step(&mut self, t: usize) -> Result<Option<StepScore>, EstimatorError> {
        let f = 1.0 + 0.01 * ((t + self.id) % 3) as f64;
        let shift = Vector2::new(0.1 * (t % 4) as f64, -0.05 * self.id as f64);
        for c in &mut self.map.components {
            c.weight *= f;
            c.mean += shift;
        }
        self.pose[0] += 1.0;
        self.pose[1] += 0.5 * self.id as f64;
        self.pose[2] = (t as f64 * 0.1).sin();
        Ok(None)
    }

    fn pose(&self) -> [f64; 3] {
        self.pose
    }
}

/// A vehicle's scores at one time step, as `crate::inprocess::run_trial` computes them: the
/// pose of the step's report and the landmarks extracted after the step, against the truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepScore {
    /// Position error of the pose estimate \[m\]; NaN when the step has no truth pose.
    pub position_error: f64,
    /// OSPA of the extracted landmarks against the landmarks seen by the team so far \[m\]; NaN
    /// when the scenario scores no map.
    pub ospa: f64,
    /// Landmarks inside this vehicle's FoV (truth).
    pub in_view: usize,
    /// Components of the MAP particle's map.
    pub map_components: usize,
    pub resampled: bool,
    /// Wall time of the vehicle's step alone (informative, as the in-process team times it).
    pub local_seconds: f64,
}

/// The truth a vehicle process scores itself against (the agents compute the per-step metrics
/// themselves and send them in their `Correct` status, so the supervisor needs no map per step).
struct TruthTrack {
    rules: crate::inprocess::Scoring,
    landmarks: Vec<Vector2<f64>>,
    /// Per step: the vehicle's true pose, whether it has one, its landmarks in view, and the
    /// landmarks the team sees for the first time (so the truth map RFS of
    /// `crate::inprocess::truth_sets` builds up).
    steps: Vec<(Pose, bool, usize, Vec<usize>)>,
    seen: Vec<bool>,
}

impl TruthTrack {
    fn new(s: &Scenario, sim: &SimRun, id: usize) -> Self {
        let truths = crate::inprocess::truth_sets(sim);
        let mut prev: &[usize] = &[];
        let steps = sim
            .steps
            .iter()
            .zip(&truths)
            .map(|(st, now)| {
                let new = now.iter().copied().filter(|i| prev.binary_search(i).is_err()).collect();
                prev = now;
                let v = &st.vehicles[id];
                (v.true_pose, v.has_truth, v.in_view.len(), new)
            })
            .collect();
        let rules = crate::inprocess::Scoring::of(s);
        Self { rules, landmarks: sim.landmarks.clone(), steps, seen: vec![false; sim.landmarks.len()] }
    }

    /// Marks step `t` seen; the truth map after it, in landmark order.
    fn advance(&mut self, t: usize) -> Option<(Pose, bool, usize, Vec<Vector2<f64>>)> {
        let (pose, has_truth, in_view, new) = self.steps.get(t)?;
        for &i in new {
            self.seen[i] = true;
        }
        let map = (0..self.seen.len()).filter(|&i| self.seen[i]).map(|i| self.landmarks[i]).collect();
        Some((*pose, *has_truth, *in_view, map))
    }
}

/// The map a vehicle's estimator sends at the end for the report: the one its landmark
/// estimates (`DistributedEstimator::landmarks`) come from.
pub trait FinalMap: DistributedEstimator {
    fn final_map(&self) -> Self::Message;
}

impl FinalMap for Vehicle {
    /// The MAP particle's map (12).
    fn final_map(&self) -> GmMap {
        self.landmark_map()
    }
}

impl FinalMap for V1Vehicle {
    /// The MAP particle's map of the underlying filter.
    fn final_map(&self) -> GmMap {
        self.vehicle().landmark_map()
    }
}

impl FinalMap for FastSlam {
    /// The MAP particle's feature map, tentative landmarks included (Appendix C).
    fn final_map(&self) -> Vec<dmv_agent::baselines::landmark_ekf::LandmarkEstimate> {
        self.map_estimate()
    }
}

/// One vehicle of a distributed algorithm with its own odometry and scans (and labels, for
/// known association) of a trial: the calls are exactly those of
/// `dmv_agent::baselines::team::DistributedTeam::step` for this vehicle, and the scores those of
/// [`crate::algorithms::score_trial`].
pub struct DistributedAgent<E> {
    est: E,
    /// `(odometry, scan)` of each step.
    inputs: Vec<(Control, Vec<Measurement>)>,
    /// One label per measurement of each step ([`association_labels`]), for known association.
    labels: Option<Vec<Vec<u64>>>,
    truth: TruthTrack,
    /// The report of the last local step.
    last: Option<StepReport>,
}

impl<E> AgentEstimator for DistributedAgent<E>
where
    E: FinalMap,
    E::Message: MapCodec,
{
    fn publish(&self) -> Result<WireMap, EncodeError> {
        self.est.broadcast().encode()
    }

    fn publish_unheard(&self) -> Result<WireMap, EncodeError> {
        self.est.unheard().encode()
    }

    fn estimate(&self) -> Result<WireMap, EncodeError> {
        self.est.final_map().encode()
    }

    fn fuse(&mut self, own_weight: f64, neighbours: &[(f64, &WireMap)]) {
        let decoded: Vec<(f64, E::Message)> = neighbours.iter().map(|(w, m)| (*w, E::Message::decode(m))).collect();
        let neighbours: Vec<(f64, &E::Message)> = decoded.iter().map(|(w, m)| (*w, m)).collect();
        self.est.fuse(own_weight, &neighbours);
    }

    fn local_step(&mut self, t: usize) -> Result<Option<StepScore>, EstimatorError> {
        let Some((u, z)) = self.inputs.get(t) else { return Ok(None) };
        let id = self.est.id();
        let fail = |source| EstimatorError::Step { id, step: t, source };
        let scan = match self.labels.as_ref().and_then(|l| l.get(t)) {
            Some(l) => Scan::labelled(z, l).map_err(fail)?,
            None => Scan::unlabelled(z),
        };
        let start = std::time::Instant::now();
        let report = self.est.local_step(u, &scan).map_err(fail)?;
        let local_seconds = start.elapsed().as_secs_f64();
        let report = self.last.insert(report);
        let Some((truth, has_truth, in_view, truth_map)) = self.truth.advance(t) else { return Ok(None) };
        let (position_error, ospa) = crate::inprocess::score(
            self.truth.rules,
            has_truth,
            &report.pose,
            &truth,
            &self.est.landmarks(),
            &truth_map,
        );
        Ok(Some(StepScore {
            position_error,
            ospa,
            in_view,
            map_components: report.components,
            resampled: report.resampled,
            local_seconds,
        }))
    }

    fn pose(&self) -> [f64; 3] {
        let p = self.est.pose_estimate();
        [p.x, p.y, p.theta]
    }

    fn inputs(&self, t: usize) -> Option<(Control, &[Measurement])> {
        self.inputs.get(t).map(|(u, z)| (*u, z.as_slice()))
    }

    fn last_report(&self) -> Option<&StepReport> {
        self.last.as_ref()
    }
}

/// A vehicle of a centralised algorithm (C-EKF-SLAM(-KA)): only its own odometry, scans (and
/// labels, for known association) of the trial, which its agent process sends to the fusion
/// centre step by step ([`crate::centre`]). It estimates nothing: the centre reports its pose
/// and the team map; it holds its initial pose and sends an empty map.
pub struct ScanSource {
    initial: Pose,
    inputs: Vec<(Control, Vec<Measurement>)>,
    labels: Option<Vec<Vec<u64>>>,
}

impl AgentEstimator for ScanSource {
    fn publish(&self) -> Result<WireMap, EncodeError> {
        Vec::<dmv_agent::baselines::landmark_ekf::LandmarkEstimate>::new().encode()
    }

    fn estimate(&self) -> Result<WireMap, EncodeError> {
        self.publish()
    }

    fn fuse(&mut self, _own_weight: f64, _neighbours: &[(f64, &WireMap)]) {}

    fn local_step(&mut self, _t: usize) -> Result<Option<StepScore>, EstimatorError> {
        Ok(None)
    }

    fn pose(&self) -> [f64; 3] {
        [self.initial.x, self.initial.y, self.initial.theta]
    }

    fn inputs(&self, t: usize) -> Option<(Control, &[Measurement])> {
        self.inputs.get(t).map(|(u, z)| (*u, z.as_slice()))
    }

    fn labels(&self, t: usize) -> Option<&[u64]> {
        self.labels.as_ref()?.get(t).map(Vec::as_slice)
    }
}

/// An estimator that cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum EstimatorError {
    /// The scenario does not load (the message names file, line and field).
    #[error("scenario {name}: {message}")]
    Scenario { name: String, message: String },
    /// The scenario has fewer steps than asked for.
    #[error("scenario {name} has {has} steps, {asked} asked for")]
    Steps { name: String, has: usize, asked: usize },
    /// The vehicle id is not in the scenario.
    #[error("scenario {name} has no vehicle {id}")]
    Vehicle { name: String, id: usize },
    /// The algorithm cannot run on the scenario (labels, vehicle model, V1 grid).
    #[error(transparent)]
    Algorithm(#[from] AlgorithmError),
    /// The estimator rejected the inputs of a step.
    #[error("vehicle {id}, step {step}: {source}")]
    Step { id: usize, step: usize, source: BaselineError },
    /// A map has no exact wire form (the in-process reference encodes as the agents do).
    #[error(transparent)]
    Encode(#[from] EncodeError),
}

/// Loads a scenario with its seed and steps replaced, and simulates trial `trial`.
pub fn load_scenario(
    name: &str,
    seed: Option<u64>,
    steps: Option<usize>,
    trial: u64,
) -> Result<(Scenario, SimRun), EstimatorError> {
    load_scenario_with(name, None, seed, steps, trial)
}

/// [`load_scenario`] with the folder of a dataset scenario replaced by `dataset`; the inputs
/// are the simulation or the dataset's ([`dmv_scenarios::trial_inputs`]).
pub fn load_scenario_with(
    name: &str,
    dataset: Option<&str>,
    seed: Option<u64>,
    steps: Option<usize>,
    trial: u64,
) -> Result<(Scenario, SimRun), EstimatorError> {
    let mut s = dmv_scenarios::load_with(name, dataset.map(std::path::Path::new))
        .map_err(|e| EstimatorError::Scenario { name: name.to_string(), message: e.to_string() })?;
    if let Some(seed) = seed {
        s.seed = seed;
    }
    if let Some(steps) = steps {
        if steps == 0 || steps > s.steps {
            return Err(EstimatorError::Steps { name: name.to_string(), has: s.steps, asked: steps });
        }
        s.steps = steps;
    }
    let sim = dmv_scenarios::trial_inputs(&s, trial);
    Ok((s, sim))
}

/// The estimator of vehicle `id` under `plan`.
///
/// # Errors
/// [`EstimatorError`] when the scenario does not load, has no vehicle `id`, or the algorithm
/// cannot run on it. A centralised algorithm's vehicle is a [`ScanSource`].
pub fn build(plan: &Plan, id: usize) -> Result<Box<dyn AgentEstimator>, EstimatorError> {
    match &plan.estimator {
        EstimatorSpec::StandIn { components } => Ok(Box::new(StandIn::new(id, *components, plan.seed))),
        EstimatorSpec::Scenario { scenario, trial, seed, steps, dataset, algorithm } => {
            let algorithm = *algorithm;
            let (s, sim) = load_scenario_with(scenario, dataset.as_deref(), Some(*seed), Some(*steps), *trial)?;
            if id >= s.vehicles.len() {
                return Err(EstimatorError::Vehicle { name: scenario.clone(), id });
            }
            check_runnable(algorithm, &s, &sim)?;
            let inputs =
                sim.steps.iter().map(|st| (st.vehicles[id].odometry, st.vehicles[id].measurements.clone())).collect();
            let labels = algorithm
                .known_association()
                .then(|| association_labels(&sim).into_iter().map(|mut st| std::mem::take(&mut st[id])).collect());
            let truth = TruthTrack::new(&s, &sim, id);
            fn agent<E>(
                est: E,
                inputs: Vec<(Control, Vec<Measurement>)>,
                labels: Option<Vec<Vec<u64>>>,
                truth: TruthTrack,
            ) -> Box<dyn AgentEstimator>
            where
                E: FinalMap + 'static,
                E::Message: MapCodec,
            {
                Box::new(DistributedAgent { est, inputs, labels, truth, last: None })
            }
            let trial = *trial;
            Ok(match algorithm {
                Algorithm::DmvPhdSlam => {
                    let pose = s.vehicles[id].initial_pose;
                    let v = crate::inprocess::build_vehicle(&s, trial, id, pose, &sim.initial_scans);
                    agent(v, inputs, labels, truth)
                }
                Algorithm::DFastSlam => {
                    agent(fastslam_member(&s, trial, id, Association::Unknown), inputs, labels, truth)
                }
                Algorithm::DFastSlamKa => {
                    agent(fastslam_member(&s, trial, id, Association::Known), inputs, labels, truth)
                }
                Algorithm::DmvPhdSlamV1 => {
                    let grid = std::sync::Arc::new(v1_grid(&s)?);
                    agent(v1_member(&s, trial, id, grid, &sim.initial_scans), inputs, labels, truth)
                }
                // the fusion centre scores the team; the vehicle only sends its inputs
                Algorithm::CEkfSlam | Algorithm::CEkfSlamKa => {
                    Box::new(ScanSource { initial: s.vehicles[id].initial_pose, inputs, labels })
                }
            })
        }
    }
}

/// Final state of one vehicle.
#[derive(Clone, Debug, PartialEq)]
pub struct FinalState {
    /// The final map as a Gaussian mixture (a feature map: weight-1 components, labels dropped).
    pub map: GmMap,
    pub pose: [f64; 3],
}

/// The in-process team: the loop the processes reproduce (no faults).
pub fn run_reference(plan: &Plan) -> Result<Vec<FinalState>, EstimatorError> {
    let n = plan.vehicles;
    let mut est: Vec<Box<dyn AgentEstimator>> = (0..n).map(|i| build(plan, i)).collect::<Result<_, _>>()?;
    let alive = vec![true; n];
    for t in 0..plan.steps {
        let edges = restrict(&plan.topology.edges(t, n), &alive);
        let w = consensus_weights(plan.weights, n, &edges);
        for _ in 0..plan.consensus_steps {
            let maps: Vec<WireMap> = est
                .iter()
                .zip(&w)
                .map(|(e, (_, nb))| if nb.is_empty() { e.publish_unheard() } else { e.publish() })
                .collect::<Result<_, _>>()?;
            for (i, e) in est.iter_mut().enumerate() {
                let nb: Vec<(f64, &WireMap)> = w[i].1.iter().map(|&(j, wij)| (wij, &maps[j])).collect();
                e.fuse(w[i].0, &nb);
            }
        }
        for e in &mut est {
            e.local_step(t)?;
        }
    }
    est.iter().map(|e| Ok(FinalState { map: GmMap::decode(&e.estimate()?), pose: e.pose() })).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::check_encodable;

    fn gm(e: &dyn AgentEstimator) -> GmMap {
        GmMap::decode(&e.publish().unwrap())
    }

    #[test]
    fn fuse_with_self_is_identity_and_covs_stay_valid() {
        let mut a = StandIn::new(1, 4, 3);
        let m = a.publish().unwrap();
        a.fuse(0.5, &[(0.5, &m)]);
        let m = GmMap::decode(&m);
        for (x, y) in gm(&a).components.iter().zip(&m.components) {
            assert!((x.weight - y.weight).abs() < 1e-15);
            assert!((x.mean - y.mean).norm() < 1e-12);
        }
        let b = StandIn::new(2, 4, 3).publish().unwrap();
        a.fuse(0.25, &[(0.75, &b)]);
        for c in &gm(&a).components {
            assert!(dmv_agent::gaussian::is_valid_cov(&c.cov));
        }
        check_encodable(&gm(&a), 4).unwrap();
    }

    #[test]
    fn reference_is_deterministic_and_reaches_consensus() {
        let plan = crate::plan::tests::plan();
        assert_eq!(run_reference(&plan).unwrap(), run_reference(&plan).unwrap());
        // many rounds on a connected graph without local steps drive the weights together
        let mut p = plan.clone();
        p.steps = 1;
        p.consensus_steps = 200;
        let mut est: Vec<StandIn> = (0..4).map(|i| StandIn::new(i, 3, 1)).collect();
        let edges = p.topology.edges(0, 4);
        let w = consensus_weights(dmv_agent::WeightRule::Metropolis, 4, &edges);
        for _ in 0..200 {
            let maps: Vec<WireMap> = est.iter().map(|e| e.publish().unwrap()).collect();
            for (i, e) in est.iter_mut().enumerate() {
                let nb: Vec<(f64, &WireMap)> = w[i].1.iter().map(|&(j, wij)| (wij, &maps[j])).collect();
                e.fuse(w[i].0, &nb);
            }
        }
        let w0 = gm(&est[0]).components[0].weight;
        for e in &est {
            assert!((gm(e).components[0].weight - w0).abs() < 1e-9);
        }
    }
}
