//! `dmvslam run`: the in-process team on a simulated scenario, over one or more trials (rayon
//! across trials; within a trial the team uses rayon across vehicles and particles), scored
//! per vehicle and step, summarised in a [`Report`].

use crate::algorithms::ScoredTrial;
use crate::report::{OspaParams, Report, Series, Summary, TrialSummary, Truth, VehicleReport, SCHEMA};
use dmv_agent::metrics::{ospa, paper_comm_bytes, position_error};
use dmv_agent::slam::{vehicle_seed, Vehicle};
use dmv_agent::team::{Team, TeamInputs, VehicleStepOutcome};
use dmv_agent::{Control, GmMap, Measurement, Pose};
use dmv_scenarios::{trial_inputs, Scenario, SimRun, SimStep, Topology, VehicleStep};
use nalgebra::Vector2;
use rayon::prelude::*;

/// OSPA cutoff c \[m\] and order p used for map scores (Section VII-A); a scenario may set its
/// own cutoff (`ospa_cutoff`, see [`ospa_params`]).
pub const OSPA: OspaParams = OspaParams { cutoff_m: 20.0, order: 2 };

/// The OSPA parameters of scenario `s`: its cutoff, order 2.
#[must_use]
pub fn ospa_params(s: &Scenario) -> OspaParams {
    OspaParams { cutoff_m: s.ospa_cutoff, order: OSPA.order }
}

/// Bytes of one component in our wire layout ([`crate::wire::WireComponent`], six f64 and a label: 56).
pub const WIRE_BYTES_PER_COMPONENT: usize = std::mem::size_of::<crate::wire::WireComponent>();
/// Bytes of the map-buffer header in our wire layout ([`crate::wire::MapHeader`]).
pub const WIRE_HEADER_BYTES: usize = std::mem::size_of::<crate::wire::MapHeader>();

/// What to run.
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub scenario: Scenario,
    pub consensus_steps: usize,
    /// The trials to run (trial k uses seed streams (seed, k)).
    pub trials: std::ops::Range<u64>,
    /// Called once per completed step of any trial (progress reporting).
    pub progress: Option<fn()>,
}

/// One vehicle's per-step record.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleStepRecord {
    pub estimate: Pose,
    pub truth: Pose,
    /// Whether the truth pose exists at this step (datasets: not everywhere); when not,
    /// `position_error` is NaN and left out of every mean.
    pub scored: bool,
    pub position_error: f64,
    /// NaN when the scenario has no landmark truth (Victoria Park).
    pub ospa: f64,
    pub local_seconds: f64,
    pub fusion_seconds: f64,
    pub components_sent: usize,
    /// Map messages broadcast during the step (L when the vehicle had a neighbour, else 0).
    pub messages_sent: usize,
    pub map_components: usize,
    pub resampled: bool,
    pub in_view: usize,
}

/// Everything one trial produced.
#[derive(Clone, Debug)]
pub struct TrialResult {
    /// The scores, as every algorithm's trial has them.
    pub scored: ScoredTrial,
    /// The team at the end of the trial.
    pub team: Team,
}

/// Builds the team of a scenario for one trial: each vehicle's RNG seeded from
/// (scenario seed, trial, vehicle id), its map started from its scan at the initial pose
/// (`initial_scans[i]`, none when missing; [`Vehicle::observe_initial`]).
#[must_use]
pub fn build_team(s: &Scenario, trial: u64, consensus_steps: usize, initial_scans: &[Vec<Measurement>]) -> Team {
    let vehicles =
        s.vehicles.iter().enumerate().map(|(i, v)| build_vehicle(s, trial, i, v.initial_pose, initial_scans));
    Team::new(vehicles.collect(), consensus_steps).with_weight_rule(s.consensus_weights)
}

/// Vehicle `i` of [`build_team`] (the multi-process agents build theirs with it too).
#[must_use]
pub fn build_vehicle(s: &Scenario, trial: u64, i: usize, pose: Pose, initial_scans: &[Vec<Measurement>]) -> Vehicle {
    let mut v = Vehicle::new(i, s.filter.clone(), pose, vehicle_seed(s.seed, trial, i as u64));
    if let Some(zs) = initial_scans.get(i) {
        v.observe_initial(zs);
    }
    v
}

/// The ground-truth map RFS at each step: every landmark that has been in the FoV of some
/// vehicle up to then (Section VII), as sorted landmark indices.
#[must_use]
pub fn truth_sets(run: &SimRun) -> Vec<Vec<usize>> {
    let mut seen = vec![false; run.landmarks.len()];
    run.steps
        .iter()
        .map(|st| {
            for v in &st.vehicles {
                for &i in &v.in_view {
                    seen[i] = true;
                }
            }
            (0..seen.len()).filter(|&i| seen[i]).collect()
        })
        .collect()
}

/// Runs one trial of a scenario with the in-process team.
#[must_use]
pub fn run_trial(s: &Scenario, trial: u64, consensus_steps: usize, progress: Option<fn()>) -> TrialResult {
    let no_observer: Option<NoObserver> = None;
    match run_trial_observed(s, trial, consensus_steps, progress, no_observer) {
        Ok(r) => r,
        Err(never) => match never {},
    }
}

/// What a scenario scores: the OSPA cutoff, and whether there is a truth map (a dataset
/// scenario may have none; a simulation always has one).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scoring {
    pub ospa_cutoff_m: f64,
    pub scores_map: bool,
}

impl Scoring {
    /// The scoring rules of scenario `s`.
    #[must_use]
    pub fn of(s: &Scenario) -> Self {
        Self { ospa_cutoff_m: s.ospa_cutoff, scores_map: s.dataset.as_ref().is_none_or(|d| d.scores_map) }
    }
}

/// The scores of one vehicle at one step: the position error of its pose estimate (NaN when
/// the step has no truth pose, `has_truth` false) and the OSPA distance of its extracted
/// landmarks to the truth map RFS (NaN when the scenario scores no map). Both runners score
/// with this function (`launch` in each agent process, see `crate::estimator`).
#[must_use]
pub fn score(
    rules: Scoring,
    has_truth: bool,
    estimate: &Pose,
    truth: &Pose,
    landmarks: &[Vector2<f64>],
    truth_map: &[Vector2<f64>],
) -> (f64, f64) {
    let err = if has_truth { position_error(estimate, truth) } else { f64::NAN };
    let d = if rules.scores_map {
        ospa(landmarks, truth_map, rules.ospa_cutoff_m, f64::from(OSPA.order))
    } else {
        f64::NAN
    };
    (err, d)
}

/// The record of one vehicle at one step: its outcome scored with [`score`] against the truth
/// pose of `vs` and the truth map `truth_map`; `landmarks` are the vehicle's estimates after the
/// step. A vehicle with neighbours broadcast L = `consensus_steps` messages. Every runner in
/// process builds its records with it (`run`, `crate::algorithms::score_trial`).
#[must_use]
pub fn step_record(
    rules: Scoring,
    consensus_steps: usize,
    o: &VehicleStepOutcome,
    landmarks: &[Vector2<f64>],
    vs: &VehicleStep,
    truth_map: &[Vector2<f64>],
) -> VehicleStepRecord {
    let (position_error, ospa) = score(rules, vs.has_truth, &o.report.pose, &vs.true_pose, landmarks, truth_map);
    VehicleStepRecord {
        estimate: o.report.pose,
        truth: vs.true_pose,
        scored: vs.has_truth,
        position_error,
        ospa,
        local_seconds: o.local_seconds,
        fusion_seconds: o.fusion_seconds,
        components_sent: o.components_sent,
        messages_sent: if o.neighbours > 0 { consensus_steps } else { 0 },
        map_components: o.report.components,
        resampled: o.report.resampled,
        in_view: vs.in_view.len(),
    }
}

/// The type of "no observer" for [`run_trial_observed`].
type NoObserver = fn(&StepView<'_>) -> Result<(), std::convert::Infallible>;

/// One finished step of [`run_trial_observed`], everything a run log records of it.
pub struct StepView<'a> {
    pub t: u64,
    pub controls: &'a [Control],
    pub scans: &'a [Vec<Measurement>],
    pub edges: &'a [(usize, usize)],
    /// The maps every vehicle published in every consensus round: `[round][vehicle]`.
    pub published: &'a [Vec<GmMap>],
    pub outcomes: &'a [VehicleStepOutcome],
    /// The team after the step.
    pub team: &'a Team,
    /// The scores of the step, by vehicle.
    pub records: &'a [VehicleStepRecord],
    /// The simulator's step (truth).
    pub sim: &'a SimStep,
}

/// [`run_trial`], calling `on_step` after every step (when given; the published maps are only
/// collected then). The estimates are the same bit for bit: the observer only reads. An error
/// of the observer stops the trial.
pub fn run_trial_observed<E>(
    s: &Scenario,
    trial: u64,
    consensus_steps: usize,
    progress: Option<fn()>,
    on_step: Option<impl FnMut(&StepView<'_>) -> Result<(), E>>,
) -> Result<TrialResult, E> {
    run_trial_scripted(s, trial, consensus_steps, None, progress, on_step)
}

/// Runs one trial with a topology script applied on top of the distance rule (the adjacency of
/// `launch --topology`): [`run_trial`] with `topology`.
#[must_use]
pub fn run_trial_with_topology(
    s: &Scenario,
    trial: u64,
    consensus_steps: usize,
    topology: Option<&Topology>,
    progress: Option<fn()>,
) -> TrialResult {
    let no_observer: Option<NoObserver> = None;
    match run_trial_scripted(s, trial, consensus_steps, topology, progress, no_observer) {
        Ok(r) => r,
        Err(never) => match never {},
    }
}

/// The inputs of trial `trial` ([`trial_inputs`]) with the adjacency of each step passed
/// through `topology` (when given) on top of the distance rule.
#[must_use]
pub fn scripted_inputs(s: &Scenario, trial: u64, topology: Option<&Topology>) -> SimRun {
    let mut sim = trial_inputs(s, trial);
    if let Some(t) = topology {
        let n = s.vehicles.len();
        for st in &mut sim.steps {
            st.edges = t.edges(st.t, &st.edges, n);
        }
    }
    sim
}

/// [`run_trial_observed`] with the adjacency of each step passed through `topology` (when given).
pub fn run_trial_scripted<E>(
    s: &Scenario,
    trial: u64,
    consensus_steps: usize,
    topology: Option<&Topology>,
    progress: Option<fn()>,
    mut on_step: Option<impl FnMut(&StepView<'_>) -> Result<(), E>>,
) -> Result<TrialResult, E> {
    let sim = scripted_inputs(s, trial, topology);
    let rules = Scoring::of(s);
    let truths = truth_sets(&sim);
    let mut team = build_team(s, trial, consensus_steps, &sim.initial_scans);
    let mut steps = Vec::with_capacity(sim.steps.len());
    let mut links = Vec::with_capacity(sim.steps.len());
    for (st, truth_idx) in sim.steps.iter().zip(&truths) {
        let controls: Vec<_> = st.vehicles.iter().map(|v| v.odometry).collect();
        let scans: Vec<_> = st.vehicles.iter().map(|v| v.measurements.clone()).collect();
        let inputs = TeamInputs { controls: &controls, scans: &scans, edges: &st.edges };
        let mut published: Vec<Vec<GmMap>> = Vec::new();
        let out = if on_step.is_some() {
            team.step_observed(&inputs, |_, maps| published.push(maps.to_vec()))
        } else {
            team.step(&inputs)
        };
        let truth: Vec<Vector2<f64>> = truth_idx.iter().map(|&i| sim.landmarks[i]).collect();
        let rec: Vec<VehicleStepRecord> = out
            .iter()
            .zip(team.vehicles())
            .zip(&st.vehicles)
            .map(|((o, veh), vs)| step_record(rules, consensus_steps, o, &veh.landmarks(), vs, &truth))
            .collect();
        if let Some(f) = on_step.as_mut() {
            f(&StepView {
                t: st.t as u64,
                controls: &controls,
                scans: &scans,
                edges: &st.edges,
                published: &published,
                outcomes: &out,
                team: &team,
                records: &rec,
                sim: st,
            })?;
        }
        steps.push(rec);
        links.push(st.edges.len());
        if let Some(p) = progress {
            p();
        }
    }
    let last = sim.steps.last();
    let scored = ScoredTrial {
        trial,
        final_maps: team.vehicles().iter().map(Vehicle::landmarks).collect(),
        final_poses: team.vehicles().iter().map(Vehicle::pose_estimate).collect(),
        truth_final_poses: last.map(|st| st.vehicles.iter().map(|v| v.true_pose).collect()).unwrap_or_default(),
        truth_final_map: truths.last().map(|t| t.iter().map(|&i| sim.landmarks[i]).collect()).unwrap_or_default(),
        steps,
        links,
    };
    Ok(TrialResult { scored, team })
}

/// Runs all trials (in parallel) and summarises them. Each trial's team is dropped as the
/// trial ends and only its scores are kept, so the peak memory is that of the trials running
/// at once (one per rayon thread), not of all of them.
#[must_use]
pub fn run(opts: &RunOptions) -> (Report, Vec<ScoredTrial>) {
    run_with_topology(opts, None)
}

/// [`run`] with a topology script applied on top of the distance rule in every trial.
#[must_use]
pub fn run_with_topology(opts: &RunOptions, topology: Option<&Topology>) -> (Report, Vec<ScoredTrial>) {
    let trials: Vec<ScoredTrial> = opts
        .trials
        .clone()
        .into_par_iter()
        .map(|t| run_trial_with_topology(&opts.scenario, t, opts.consensus_steps, topology, opts.progress).scored)
        .collect();
    let scores: Vec<TrialScores<'_>> = trials.iter().map(ScoredTrial::scores).collect();
    (summarise_scores(&opts.scenario, opts.consensus_steps, "in-process", &scores), trials)
}

fn mean(it: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = it.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        0.0
    } else {
        s / n as f64
    }
}

/// The mean of the scored values (NaN marks "not scored": no truth at that step); NaN when
/// nothing was scored.
fn mean_scored(it: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = it.filter(|x| !x.is_nan()).fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

fn xy(v: &Vector2<f64>) -> [f64; 2] {
    [v.x, v.y]
}

fn pose3(p: &Pose) -> [f64; 3] {
    [p.x, p.y, p.theta]
}

/// What a report is built from, per trial: borrowed from a [`TrialResult`] (`run`) or assembled
/// from the agents' status messages (`launch`, `crate::launch_report`).
#[derive(Clone, Copy, Debug)]
pub struct TrialScores<'a> {
    pub trial: u64,
    /// `[step][vehicle]`.
    pub steps: &'a [Vec<VehicleStepRecord>],
    pub links: &'a [usize],
    pub final_maps: &'a [Vec<Vector2<f64>>],
    pub final_poses: &'a [Pose],
    pub truth_final_poses: &'a [Pose],
    pub truth_final_map: &'a [Vector2<f64>],
}

/// What the report says about a dataset scenario's scoring (nothing for a simulation).
fn dataset_notes(s: &Scenario, trials: &[TrialScores<'_>]) -> Vec<String> {
    let Some(d) = &s.dataset else { return Vec::new() };
    let mut notes = vec![format!("dataset {} from {}", d.kind, d.dir.display())];
    notes.extend(d.team.notes.iter().cloned());
    let records = trials.iter().flat_map(|t| t.steps.iter().flatten());
    let (scored, total) = records.fold((0usize, 0usize), |(s, n), r| (s + usize::from(r.scored), n + 1));
    if d.scores_pose {
        notes.push(format!("localization scored at {scored} of {total} vehicle-steps (those with truth)"));
    }
    notes
}

/// Builds the report of a set of trials.
#[must_use]
pub fn summarise(s: &Scenario, consensus_steps: usize, mode: &str, trials: &[TrialResult]) -> Report {
    let scores: Vec<TrialScores<'_>> = trials.iter().map(|t| t.scored.scores()).collect();
    summarise_scores(s, consensus_steps, mode, &scores)
}

/// Builds the report of a set of trials from their scores (`run` and `launch` alike).
#[must_use]
pub fn summarise_scores(s: &Scenario, consensus_steps: usize, mode: &str, trials: &[TrialScores<'_>]) -> Report {
    let all = || trials.iter().flat_map(|t| t.steps.iter().flatten());
    let wire = |r: &VehicleStepRecord| {
        (WIRE_HEADER_BYTES * r.messages_sent + WIRE_BYTES_PER_COMPONENT * r.components_sent) as f64
    };
    let summary = Summary {
        localization_error_m: mean_scored(all().map(|r| r.position_error)),
        localization_rmse_m: mean_scored(all().map(|r| r.position_error.powi(2))).sqrt(),
        ospa_m: mean_scored(all().map(|r| r.ospa)),
        local_slam_ms_per_step: 1e3 * mean(all().map(|r| r.local_seconds)),
        fusion_ms_per_step: 1e3 * mean(all().map(|r| r.fusion_seconds)),
        comm_bytes_per_step: mean(all().map(wire)),
        comm_bytes_per_step_paper: mean(all().map(|r| paper_comm_bytes(r.components_sent) as f64)),
        landmarks_in_view_per_step: mean(all().map(|r| r.in_view as f64)),
        links_per_step: mean(trials.iter().flat_map(|t| t.links.iter().map(|&l| l as f64))),
        map_components: mean(all().map(|r| r.map_components as f64)),
        resample_rate: mean(all().map(|r| f64::from(u8::from(r.resampled)))),
    };
    let first = trials.first();
    let n_vehicles = s.vehicles.len();
    let vehicles = (0..n_vehicles)
        .map(|i| {
            let of = || trials.iter().flat_map(|t| t.steps.iter().map(move |st| &st[i]));
            VehicleReport {
                id: i,
                localization_error_m: mean_scored(of().map(|r| r.position_error)),
                ospa_m: mean_scored(of().map(|r| r.ospa)),
                final_ospa_m: first.and_then(|t| t.steps.last()).map_or(0.0, |st| st[i].ospa),
                final_map: first
                    .and_then(|t| t.final_maps.get(i))
                    .map(|m| m.iter().map(xy).collect())
                    .unwrap_or_default(),
                final_pose: first.and_then(|t| t.final_poses.get(i)).map_or([0.0; 3], pose3),
                true_final_pose: first.and_then(|t| t.truth_final_poses.get(i)).map_or([0.0; 3], pose3),
                died_at_step: None,
            }
        })
        .collect();
    let series = first.map_or_else(Series::default, |t| Series {
        links: t.links.to_vec(),
        landmarks_in_view: t.steps.iter().map(|st| st.iter().map(|r| r.in_view).collect()).collect(),
        localization_error_m: t.steps.iter().map(|st| st.iter().map(|r| r.position_error).collect()).collect(),
        ospa_m: t.steps.iter().map(|st| st.iter().map(|r| r.ospa).collect()).collect(),
    });
    Report {
        schema: SCHEMA.to_string(),
        scenario: s.name.clone(),
        mode: mode.to_string(),
        seed: s.seed,
        consensus_steps,
        trials: trials.len(),
        first_trial: first.map_or(0, |t| t.trial),
        steps: s.steps,
        summary,
        ospa: ospa_params(s),
        vehicles,
        truth: Truth { final_map: first.map(|t| t.truth_final_map.iter().map(xy).collect()).unwrap_or_default() },
        per_trial: trials
            .iter()
            .map(|t| TrialSummary {
                trial: t.trial,
                localization_error_m: mean_scored(t.steps.iter().flatten().map(|r| r.position_error)),
                ospa_m: mean_scored(t.steps.iter().flatten().map(|r| r.ospa)),
            })
            .collect(),
        series,
        notes: dataset_notes(s, trials),
        consensus_weights: s.consensus_weights.per_iteration(consensus_steps),
        algorithm: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn score_is_nan_exactly_where_a_dataset_has_no_truth() {
        let est = Pose::new(3.0, 4.0, 0.0);
        let truth = Pose::new(0.0, 0.0, 1.0);
        let map = [Vector2::new(0.0, 0.0)];
        let none: [Vector2<f64>; 0] = [];
        let both = Scoring { ospa_cutoff_m: 5.0, scores_map: true };
        // 3-4-5 triangle; one estimated landmark against an empty truth map costs the cutoff
        assert_eq!(score(both, true, &est, &truth, &map, &none), (5.0, 5.0));
        let (e, d) = score(both, false, &est, &truth, &map, &map);
        assert!(e.is_nan());
        assert_eq!(d, 0.0);
        let pose_only = Scoring { ospa_cutoff_m: 5.0, scores_map: false };
        let (e, d) = score(pose_only, true, &est, &truth, &map, &map);
        assert_eq!(e, 5.0);
        assert!(d.is_nan());
    }

    #[test]
    fn the_scoring_rules_of_a_simulation_score_the_map() {
        let s = dmv_scenarios::load("paper-sim").unwrap();
        assert_eq!(Scoring::of(&s), Scoring { ospa_cutoff_m: s.ospa_cutoff, scores_map: true });
    }
}
