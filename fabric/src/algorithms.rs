//! The algorithm registry: every estimator `dmvslam run --algorithm`, `table1` and `table2` can
//! run, built behind [`TeamEstimator`] from (algorithm, scenario, trial, L), and the scoring loop
//! that runs any of them over a trial's inputs ([`dmv_scenarios::trial_inputs`]) and returns the
//! per-vehicle, per-step records `run` reports ([`VehicleStepRecord`], scored with
//! [`crate::inprocess::score`]).
//!
//! Adding an estimator is one variant of [`Algorithm`] and one arm of [`build_team`].
//!
//! Known association (the KA variants, Appendix C) takes its labels from the trial's inputs
//! ([`dmv_scenarios::VehicleStep::labels`]: simulated landmark ids, MRCLAM barcodes); a
//! measurement without a landmark (clutter, a robot's barcode) gets a label of its own, unique in
//! the trial, so it starts a landmark that the false-landmark rule can remove.

use crate::inprocess::{build_vehicle, step_record, truth_sets, Scoring, TrialScores, VehicleStepRecord};
use crate::wire::{MapKind, WireFormat};
use dmv_agent::baselines::config::{Association, BaselineConfig};
use dmv_agent::baselines::ekf_slam::CentralEkfSlam;
use dmv_agent::baselines::estimator::TeamEstimator;
use dmv_agent::baselines::fastslam::FastSlam;
use dmv_agent::baselines::team::DistributedTeam;
use dmv_agent::baselines::v1::{Grid, GridArea, GridConfig, GridError, V1Vehicle};
use dmv_agent::baselines::{BaselineError, Scan};
use dmv_agent::slam::vehicle_seed;
use dmv_agent::{Pose, VehicleModel};
use dmv_scenarios::{Scenario, SimRun};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// An estimator of the registry.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Algorithm {
    /// DMV-PHD-SLAM (the paper's method, `dmv_agent::slam::Vehicle`).
    DmvPhdSlam,
    /// D-FastSLAM: FastSLAM 2.0 per vehicle, nearest-neighbour association, map fusion (81)-(82).
    #[value(name = "d-fastslam")]
    #[serde(rename = "d-fastslam")]
    DFastSlam,
    /// D-FastSLAM-KA: the same with known association (landmark labels).
    #[value(name = "d-fastslam-ka")]
    #[serde(rename = "d-fastslam-ka")]
    DFastSlamKa,
    /// C-EKF-SLAM: one centralised EKF over all vehicles and landmarks, 2-D assignment.
    CEkfSlam,
    /// C-EKF-SLAM-KA: the same with known association.
    CEkfSlamKa,
    /// DMV-PHD-SLAM-V1: the earlier version, a flat grid PHD of 5 × 5 m bins instead of Δ
    /// (`dmv_agent::baselines::v1`); slow by design (Table I's point).
    #[value(name = "dmv-phd-slam-v1")]
    #[serde(rename = "dmv-phd-slam-v1")]
    DmvPhdSlamV1,
}

impl Algorithm {
    /// Every algorithm, in the order of the paper's tables.
    pub const ALL: [Self; 6] =
        [Self::DmvPhdSlam, Self::DFastSlam, Self::DFastSlamKa, Self::CEkfSlam, Self::CEkfSlamKa, Self::DmvPhdSlamV1];

    /// The paper's name (table headings, reports).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::DmvPhdSlam => "DMV-PHD-SLAM",
            Self::DFastSlam => "D-FastSLAM",
            Self::DFastSlamKa => "D-FastSLAM-KA",
            Self::CEkfSlam => "C-EKF-SLAM",
            Self::CEkfSlamKa => "C-EKF-SLAM-KA",
            Self::DmvPhdSlamV1 => "DMV-PHD-SLAM-V1",
        }
    }

    /// The name on the command line (`--algorithm`).
    #[must_use]
    pub fn cli_name(self) -> String {
        clap::ValueEnum::to_possible_value(&self).map_or_else(String::new, |v| v.get_name().to_string())
    }

    /// One estimator for the whole team (no consensus, L does not apply).
    #[must_use]
    pub const fn is_centralised(self) -> bool {
        matches!(self, Self::CEkfSlam | Self::CEkfSlamKa)
    }

    /// Whether the estimator associates by landmark label.
    #[must_use]
    pub const fn known_association(self) -> bool {
        matches!(self, Self::DFastSlamKa | Self::CEkfSlamKa)
    }

    /// The code of the algorithm in a map buffer's header ([`crate::wire::MapHeader::algorithm`]);
    /// 1.. in the order of [`Algorithm::ALL`] (0 is the stand-in). Part of the wire format:
    /// never renumbered.
    #[must_use]
    pub const fn wire_code(self) -> u32 {
        match self {
            Self::DmvPhdSlam => 1,
            Self::DFastSlam => 2,
            Self::DFastSlamKa => 3,
            Self::CEkfSlam => 4,
            Self::CEkfSlamKa => 5,
            Self::DmvPhdSlamV1 => 6,
        }
    }

    /// Its maps on the wire: Gaussian mixtures (DMV-PHD-SLAM, V1) or labelled feature maps
    /// (the FastSLAM and EKF baselines; a centralised one sends none).
    #[must_use]
    pub const fn wire_format(self) -> WireFormat {
        let kind = match self {
            Self::DmvPhdSlam | Self::DmvPhdSlamV1 => MapKind::Gaussian,
            Self::DFastSlam | Self::DFastSlamKa | Self::CEkfSlam | Self::CEkfSlamKa => MapKind::Landmarks,
        };
        WireFormat { algorithm: self.wire_code(), kind }
    }
}

impl Default for Algorithm {
    /// DMV-PHD-SLAM, the paper's method.
    fn default() -> Self {
        Self::DmvPhdSlam
    }
}

impl std::fmt::Display for Algorithm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why an algorithm cannot run, or stopped.
#[derive(Debug, thiserror::Error)]
pub enum AlgorithmError {
    /// A known-association algorithm on inputs without landmark labels (Victoria Park).
    #[error("{algorithm} needs landmark labels (known association); scenario `{scenario}` has none")]
    NoLabels { algorithm: Algorithm, scenario: String },
    /// A baseline on a scenario whose vehicles are not unicycles (the baselines implement (54) only).
    #[error(
        "{algorithm} implements the unicycle model (54) only; scenario `{scenario}` sets filter.vehicle_model = {model}"
    )]
    VehicleModel { algorithm: Algorithm, scenario: String, model: &'static str },
    /// The scenario's area or Δ gives no valid V1 grid.
    #[error("{algorithm}, scenario `{scenario}`: {source}")]
    Grid { algorithm: Algorithm, scenario: String, source: GridError },
    /// The estimator rejected a step's inputs.
    #[error("{algorithm}, scenario `{scenario}`, trial {trial}, step {step}: {source}")]
    Step { algorithm: Algorithm, scenario: String, trial: u64, step: usize, source: BaselineError },
}

/// Checks that `algorithm` can run on scenario `s` with the inputs `sim`.
///
/// # Errors
/// [`AlgorithmError::VehicleModel`] for a baseline on a car model (Victoria Park),
/// [`AlgorithmError::NoLabels`] for a KA algorithm when no measurement of `sim` has a label,
/// [`AlgorithmError::Grid`] for V1 on a scenario without a valid grid.
pub fn check_runnable(algorithm: Algorithm, s: &Scenario, sim: &SimRun) -> Result<(), AlgorithmError> {
    if algorithm == Algorithm::DmvPhdSlamV1 {
        v1_grid(s)?;
    }
    if algorithm != Algorithm::DmvPhdSlam {
        if let VehicleModel::Ackermann(_) = s.filter.vehicle_model {
            return Err(AlgorithmError::VehicleModel { algorithm, scenario: s.name.clone(), model: "ackermann" });
        }
    }
    if algorithm.known_association() {
        let labelled = sim.steps.iter().flat_map(|st| &st.vehicles).any(|v| v.labels.iter().any(Option::is_some));
        if !labelled {
            return Err(AlgorithmError::NoLabels { algorithm, scenario: s.name.clone() });
        }
    }
    Ok(())
}

/// The team of `algorithm` for trial `trial` of scenario `s` with L = `consensus_steps`: every
/// vehicle's RNG seeded from (scenario seed, trial, vehicle id) ([`vehicle_seed`]), all starting
/// at the scenario's initial poses. DMV-PHD-SLAM vehicles are those of `run`
/// ([`build_vehicle`], with the scan at the initial pose from `initial_scans`); the baselines
/// start with empty maps, V1 with its grid (and, as DMV-PHD-SLAM, the scan at the initial pose).
/// A centralised algorithm ignores L.
///
/// # Errors
/// [`AlgorithmError::Grid`] for V1 on a scenario without a valid grid.
pub fn build_team(
    algorithm: Algorithm,
    s: &Scenario,
    trial: u64,
    consensus_steps: usize,
    initial_scans: &[Vec<dmv_agent::Measurement>],
) -> Result<Box<dyn TeamEstimator>, AlgorithmError> {
    let poses: Vec<Pose> = s.vehicles.iter().map(|v| v.initial_pose).collect();
    let fastslam = |a: Association| -> Box<dyn TeamEstimator> {
        let members = (0..poses.len()).map(|i| fastslam_member(s, trial, i, a)).collect();
        Box::new(DistributedTeam::new(members, consensus_steps).with_weight_rule(s.consensus_weights))
    };
    let ekf = |a: Association| -> Box<dyn TeamEstimator> { Box::new(central_ekf(s, a)) };
    Ok(match algorithm {
        Algorithm::DmvPhdSlam => Box::new(
            DistributedTeam::new(
                poses.iter().enumerate().map(|(i, p)| build_vehicle(s, trial, i, *p, initial_scans)).collect(),
                consensus_steps,
            )
            .with_weight_rule(s.consensus_weights),
        ),
        Algorithm::DFastSlam => fastslam(Association::Unknown),
        Algorithm::DFastSlamKa => fastslam(Association::Known),
        Algorithm::CEkfSlam => ekf(Association::Unknown),
        Algorithm::CEkfSlamKa => ekf(Association::Known),
        Algorithm::DmvPhdSlamV1 => {
            let grid = std::sync::Arc::new(v1_grid(s)?);
            let members =
                (0..poses.len()).map(|i| v1_member(s, trial, i, std::sync::Arc::clone(&grid), initial_scans)).collect();
            Box::new(DistributedTeam::new(members, consensus_steps).with_weight_rule(s.consensus_weights))
        }
    })
}

/// The C-EKF-SLAM team of scenario `s` ([`build_team`]; `launch`'s fusion centre builds its
/// estimator with it): every vehicle at its initial pose, no landmarks.
#[must_use]
pub fn central_ekf(s: &Scenario, association: Association) -> CentralEkfSlam {
    let poses: Vec<Pose> = s.vehicles.iter().map(|v| v.initial_pose).collect();
    CentralEkfSlam::new(BaselineConfig::from_filter(&s.filter, association), &poses)
}

/// Vehicle `i` of a D-FastSLAM team ([`build_team`]; `launch` builds each agent's with it):
/// empty map at the scenario's initial pose, RNG from (scenario seed, trial, i).
#[must_use]
pub fn fastslam_member(s: &Scenario, trial: u64, i: usize, association: Association) -> FastSlam {
    let cfg = BaselineConfig::from_filter(&s.filter, association);
    FastSlam::new(i, cfg, s.vehicles[i].initial_pose, vehicle_seed(s.seed, trial, i as u64))
}

/// Vehicle `i` of a V1 team ([`build_team`], and each agent of `launch`): the grid prior at the
/// scenario's initial pose, then the scan there (`initial_scans[i]`, none when missing).
#[must_use]
pub fn v1_member(
    s: &Scenario,
    trial: u64,
    i: usize,
    grid: std::sync::Arc<Grid>,
    initial_scans: &[Vec<dmv_agent::Measurement>],
) -> V1Vehicle {
    let seed = vehicle_seed(s.seed, trial, i as u64);
    let mut v = V1Vehicle::new(i, &s.filter, grid, s.vehicles[i].initial_pose, seed);
    if let Some(zs) = initial_scans.get(i) {
        v.observe_initial(zs);
    }
    v
}

/// The largest map (components) a vehicle of `algorithm` sends on scenario `s`: the reducer's
/// J_max, and for V1 also the whole grid (its MAP map, the final one, holds every untouched
/// cell). The feature maps of the FastSLAM baselines have no cap of their own.
///
/// # Errors
/// [`AlgorithmError::Grid`] for V1 on a scenario without a valid grid.
pub fn map_capacity(algorithm: Algorithm, s: &Scenario) -> Result<usize, AlgorithmError> {
    let jmax = s.filter.reducer.max_components;
    Ok(match algorithm {
        Algorithm::DmvPhdSlamV1 => jmax.saturating_add(v1_grid(s)?.len()),
        _ => jmax,
    })
}

/// The paper's V1 grid (b = 5 m, β = 1.8) over the scenario's area, at the map's density
/// (landmark count / area) when the scenario lists its landmarks, else at its Δ. The flat
/// grid is every landmark's prior, so it takes the map's density even where a scenario sets
/// DMV-PHD-SLAM's Δ lower (paper-sim: Δ is the density of the landmarks not yet detected).
///
/// # Errors
/// [`AlgorithmError::Grid`] when the scenario's area or Δ gives no valid grid.
pub fn v1_grid(s: &Scenario) -> Result<Grid, AlgorithmError> {
    let a = &s.area;
    let area = GridArea { min_x: a.min_x, max_x: a.max_x, min_y: a.min_y, max_y: a.max_y };
    let mut cfg = GridConfig::of_filter(&s.filter);
    if !s.landmarks.is_empty() && a.area() > 0.0 {
        cfg.density = s.landmarks.len() as f64 / a.area();
    }
    Grid::new(&area, &cfg).map_err(|source| AlgorithmError::Grid {
        algorithm: Algorithm::DmvPhdSlamV1,
        scenario: s.name.clone(),
        source,
    })
}

/// Everything one trial of any algorithm produced, owned ([`TrialScores`] borrows it).
#[derive(Clone, Debug, PartialEq)]
pub struct ScoredTrial {
    pub trial: u64,
    /// `[step][vehicle]`.
    pub steps: Vec<Vec<VehicleStepRecord>>,
    pub links: Vec<usize>,
    pub final_maps: Vec<Vec<Vector2<f64>>>,
    pub final_poses: Vec<Pose>,
    pub truth_final_poses: Vec<Pose>,
    pub truth_final_map: Vec<Vector2<f64>>,
}

impl ScoredTrial {
    /// The scores of this trial, for [`crate::inprocess::summarise_scores`].
    #[must_use]
    pub fn scores(&self) -> TrialScores<'_> {
        TrialScores {
            trial: self.trial,
            steps: &self.steps,
            links: &self.links,
            final_maps: &self.final_maps,
            final_poses: &self.final_poses,
            truth_final_poses: &self.truth_final_poses,
            truth_final_map: &self.truth_final_map,
        }
    }
}

/// The labels of known association for every step and vehicle of `sim`: the landmark index, or
/// for a measurement without one a label of its own counting down from `u64::MAX − 1` in step,
/// vehicle and measurement order (unique in the trial, never a landmark index).
#[must_use]
pub fn association_labels(sim: &SimRun) -> Vec<Vec<Vec<u64>>> {
    let mut own = u64::MAX;
    sim.steps
        .iter()
        .map(|st| {
            st.vehicles
                .iter()
                .map(|v| {
                    v.labels
                        .iter()
                        .map(|l| {
                            l.map_or_else(
                                || {
                                    own -= 1;
                                    own
                                },
                                |j| j as u64,
                            )
                        })
                        .collect()
                })
                .collect()
        })
        .collect()
}

/// What a scoring run needs besides the team and the inputs.
#[derive(Clone, Copy)]
pub struct ScoreOptions<'a> {
    pub algorithm: Algorithm,
    pub scenario: &'a str,
    pub trial: u64,
    pub rules: Scoring,
    /// L, for the messages a vehicle with neighbours broadcasts per step.
    pub consensus_steps: usize,
    /// Called once per completed step (progress reporting).
    pub progress: Option<&'a (dyn Fn() + Sync)>,
}

/// Runs `team` over the inputs `sim` step by step and scores every vehicle at every step with
/// [`crate::inprocess::score`] (the position error of its pose estimate, the OSPA distance of its
/// landmarks to those seen by any vehicle so far), as `run` does. Scans carry labels when the
/// algorithm associates by label.
///
/// # Errors
/// [`AlgorithmError::Step`] when the estimator rejects a step's inputs.
pub fn score_trial(
    team: &mut dyn TeamEstimator,
    sim: &SimRun,
    o: &ScoreOptions<'_>,
) -> Result<ScoredTrial, AlgorithmError> {
    let truths = truth_sets(sim);
    let labels = if o.algorithm.known_association() { association_labels(sim) } else { Vec::new() };
    let mut steps = Vec::with_capacity(sim.steps.len());
    let mut links = Vec::with_capacity(sim.steps.len());
    for (k, (st, truth_idx)) in sim.steps.iter().zip(&truths).enumerate() {
        let fail = |source| AlgorithmError::Step {
            algorithm: o.algorithm,
            scenario: o.scenario.to_string(),
            trial: o.trial,
            step: st.t,
            source,
        };
        let controls: Vec<_> = st.vehicles.iter().map(|v| v.odometry).collect();
        let scans: Vec<Scan<'_>> = match labels.get(k) {
            Some(ls) => st
                .vehicles
                .iter()
                .zip(ls)
                .map(|(v, l)| Scan::labelled(&v.measurements, l))
                .collect::<Result<_, _>>()
                .map_err(fail)?,
            None => st.vehicles.iter().map(|v| Scan::unlabelled(&v.measurements)).collect(),
        };
        let out = team.step(&controls, &scans, &st.edges).map_err(fail)?;
        let truth: Vec<Vector2<f64>> = truth_idx.iter().map(|&i| sim.landmarks[i]).collect();
        let rec: Vec<VehicleStepRecord> = out
            .iter()
            .zip(&st.vehicles)
            .enumerate()
            .map(|(i, (outcome, vs))| step_record(o.rules, o.consensus_steps, outcome, &team.landmarks(i), vs, &truth))
            .collect();
        steps.push(rec);
        links.push(st.edges.len());
        if let Some(p) = o.progress {
            p();
        }
    }
    let n = team.vehicle_count();
    Ok(ScoredTrial {
        trial: o.trial,
        steps,
        links,
        final_maps: (0..n).map(|i| team.landmarks(i)).collect(),
        final_poses: (0..n).map(|i| team.pose_estimate(i)).collect(),
        truth_final_poses: sim
            .steps
            .last()
            .map(|st| st.vehicles.iter().map(|v| v.true_pose).collect())
            .unwrap_or_default(),
        truth_final_map: truths.last().map(|t| t.iter().map(|&i| sim.landmarks[i]).collect()).unwrap_or_default(),
    })
}

/// Trial `trial` of `algorithm` on scenario `s` with the inputs `sim` (from
/// [`dmv_scenarios::trial_inputs`], possibly with a topology script applied): [`check_runnable`],
/// [`build_team`], [`score_trial`].
///
/// # Errors
/// As [`check_runnable`] and [`score_trial`].
pub fn run_algorithm_trial(
    algorithm: Algorithm,
    s: &Scenario,
    sim: &SimRun,
    trial: u64,
    consensus_steps: usize,
    progress: Option<&(dyn Fn() + Sync)>,
) -> Result<ScoredTrial, AlgorithmError> {
    check_runnable(algorithm, s, sim)?;
    let mut team = build_team(algorithm, s, trial, consensus_steps, &sim.initial_scans)?;
    let opts = ScoreOptions { algorithm, scenario: &s.name, trial, rules: Scoring::of(s), consensus_steps, progress };
    score_trial(team.as_mut(), sim, &opts)
}

#[cfg(test)]
#[path = "algorithms_tests.rs"]
mod tests;
