//! Run logs of the in-process team: `dmvslam run --record`, `replay` and `report`.
//!
//! [`record_trial`] runs trial 0 of a scenario and writes every step to a [`LogWriter`]: the
//! inputs, the adjacency and its consensus weights, every map published in every consensus
//! round, the estimates, the scores and the truth. [`replay`] rebuilds the team from the
//! recorded scenario text and re-runs it on the recorded inputs and adjacency (not the
//! simulator, nor the dataset folder of a dataset run), building the same records with the same
//! function ([`step_record`]), so a replay under the recorded settings can be checked bit for
//! bit with [`dmv_replay::compare_steps`]. Under other settings ([`ReplaySettings`]: another
//! L, a topology script on top of the recorded adjacency, `[filter]` overrides) it is the same
//! inputs under the new setting, compared by [`crate::replay_diff`].
//!
//! Scores follow the scenario's rules ([`crate::inprocess::Scoring`], [`crate::inprocess::score`]),
//! as in `run`: a step without a truth pose (MRCLAM Dataset1, Victoria Park between GPS fixes)
//! has no position error, a scenario without landmark truth (Victoria Park) no OSPA; both are
//! NaN, `null` in the log.

use crate::inprocess::{build_team, run_trial_scripted, score, Scoring, StepView, TrialResult};
use crate::replay_settings::{apply_filter_overrides, FilterOverride, OverrideError};
use dmv_agent::metrics::paper_comm_bytes;
use dmv_agent::team::{Team, TeamInputs, VehicleStepOutcome};
use dmv_agent::{Control, GmMap, Measurement};
use dmv_replay::{
    component_records, Adjacency, AsymmetricCovariance, ConsensusWeights, DatasetInfo, Estimate, LogSummary, LogWriter,
    MapMessage, Metrics, RecordError, RecordOptions, RunHeader, RunLog, RunMode, StepInputs, StepRecord, Truth,
    TruthMap, VehicleInputs, FORMAT_VERSION,
};
use dmv_scenarios::{RecordedDataset, Scenario, Topology};
use nalgebra::Vector2;

/// The trial a run log records (`--record` runs one trial).
pub const RECORDED_TRIAL: u64 = 0;

/// Errors of recording or replaying a run log.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The log could not be written.
    #[error(transparent)]
    Write(#[from] RecordError),
    /// An estimate holds a covariance the log cannot store exactly.
    #[error("step {t}, vehicle {vehicle}: {source}")]
    Asymmetric { t: u64, vehicle: usize, source: AsymmetricCovariance },
    /// The recorded scenario text does not parse.
    #[error("{origin}: the recorded scenario: {source}")]
    Scenario { origin: String, source: Box<dmv_scenarios::ScenarioError> },
    /// The log is readable but cannot be replayed (no header, wrong mode, inconsistent steps).
    #[error("{file}: {detail}")]
    Unreplayable { file: String, detail: String },
    /// A replay override (`--set`, `--filter`) is malformed or names a bad `[filter]` value.
    #[error(transparent)]
    Override(#[from] OverrideError),
    /// The topology script of a replay does not fit the log.
    #[error("{origin}: {source}")]
    Topology { origin: String, source: dmv_scenarios::TopologyError },
    /// The replay's consensus weight rule (`--weights`) does not fit the log's team.
    #[error("{file}: the replay's consensus weights (--weights): {reason}")]
    Weights { file: String, reason: String },
}

/// The header of a log of `s` run in process with L = `consensus_steps`, whose vehicles first
/// scanned `initial_scans` at their initial poses.
#[must_use]
pub fn run_header(s: &Scenario, consensus_steps: usize, initial_scans: &[Vec<Measurement>]) -> RunHeader {
    RunHeader {
        format_version: FORMAT_VERSION,
        scenario_name: s.name.clone(),
        scenario_text: s.source.clone(),
        seed: s.seed,
        consensus_steps,
        topology_text: None,
        mode: RunMode::InProcess,
        run_id: None,
        dmvslam_version: env!("CARGO_PKG_VERSION").to_string(),
        vehicles: s.vehicles.len(),
        steps: s.steps as u64,
        dt: s.dt,
        initial_scans: initial_scans.to_vec(),
        initial_poses: s.vehicles.iter().map(|v| v.initial_pose).collect(),
        dataset: s.dataset.as_ref().map(|d| DatasetInfo {
            kind: d.kind.clone(),
            dir: d.dir.display().to_string(),
            scores_pose: d.scores_pose,
            notes: d.team.notes.clone(),
        }),
    }
}

/// The true landmarks of `s`.
#[must_use]
pub fn truth_map(s: &Scenario) -> TruthMap {
    TruthMap { landmarks: s.landmarks.iter().map(|p| dmv_replay::Point { x: p.x, y: p.y }).collect() }
}

/// What one step of the team produced, the input of [`step_record`].
pub struct StepResult<'a> {
    pub t: u64,
    pub controls: &'a [Control],
    pub scans: &'a [Vec<Measurement>],
    pub edges: &'a [(usize, usize)],
    /// `[round][vehicle]`.
    pub published: &'a [Vec<GmMap>],
    pub outcomes: &'a [VehicleStepOutcome],
    pub team: &'a Team,
    /// `(position error, OSPA)` by vehicle.
    pub scores: &'a [(f64, f64)],
    pub truth: Option<Truth>,
}

/// The records of one step. Both `run --record` and `replay` build them here.
pub fn step_record(r: &StepResult<'_>) -> Result<StepRecord, RecordingError> {
    let t = r.t;
    let n = r.team.vehicles().len();
    let w = r
        .team
        .weight_rule()
        .weights(n, r.edges)
        .map_err(|e| RecordingError::Unreplayable { file: "adjacency".into(), detail: format!("step {t}: {e}") })?;
    let asym = |vehicle| move |source| RecordingError::Asymmetric { t, vehicle, source };
    let mut maps = Vec::with_capacity(r.published.len() * n);
    for (round, published) in r.published.iter().enumerate() {
        for (v, m) in published.iter().enumerate() {
            maps.push(MapMessage::from_map(t, round as u32, v, m).map_err(asym(v))?);
        }
    }
    let mut estimates = Vec::with_capacity(n);
    for (v, (o, veh)) in r.outcomes.iter().zip(r.team.vehicles()).enumerate() {
        let map = veh.landmark_map();
        estimates.push(Estimate {
            t,
            vehicle: v,
            pose: o.report.pose,
            ess: o.report.ess,
            max_weight: o.report.max_weight,
            resampled: o.report.resampled,
            delta: map.delta,
            components: component_records(&map.components).map_err(asym(v))?,
        });
    }
    let metrics = r
        .outcomes
        .iter()
        .zip(r.scores)
        .enumerate()
        .map(|(v, (o, &(err, d)))| Metrics {
            t,
            vehicle: v,
            position_error: err,
            ospa: d,
            local_ms: 1e3 * o.local_seconds,
            fusion_ms: 1e3 * o.fusion_seconds,
            bytes_sent: paper_comm_bytes(o.components_sent) as u64,
        })
        .collect();
    Ok(StepRecord {
        t,
        inputs: StepInputs {
            t,
            vehicles: (0..n)
                .map(|i| VehicleInputs { id: i, control: r.controls[i], measurements: r.scans[i].clone() })
                .collect(),
        },
        adjacency: Adjacency {
            t,
            edges: r.edges.to_vec(),
            weights: (0..n)
                .map(|i| ConsensusWeights { id: i, own: w.own[i], neighbours: w.neighbours[i].clone() })
                .collect(),
        },
        maps,
        estimates,
        metrics,
        truth: r.truth.clone(),
    })
}

/// The records of a step of [`run_trial_observed`](crate::inprocess::run_trial_observed).
pub fn view_record(v: &StepView<'_>) -> Result<StepRecord, RecordingError> {
    let scores: Vec<(f64, f64)> = v.records.iter().map(|r| (r.position_error, r.ospa)).collect();
    step_record(&StepResult {
        t: v.t,
        controls: v.controls,
        scans: v.scans,
        edges: v.edges,
        published: v.published,
        outcomes: v.outcomes,
        team: v.team,
        scores: &scores,
        truth: Some(truth_of(v.t, v.sim)),
    })
}

/// The `/truth` record of step `t` of a trial's inputs (simulated or from a dataset).
#[must_use]
pub fn truth_of(t: u64, sim: &dmv_scenarios::SimStep) -> Truth {
    Truth {
        t,
        poses: sim.vehicles.iter().map(|s| s.true_pose).collect(),
        has_pose: sim.vehicles.iter().map(|s| s.has_truth).collect(),
        landmarks_in_view: sim.vehicles.iter().map(|s| s.in_view.clone()).collect(),
    }
}

/// Runs trial [`RECORDED_TRIAL`] of `s` and records it to `path`, every step flushed as it ends.
pub fn record_trial(
    s: &Scenario,
    consensus_steps: usize,
    path: &std::path::Path,
    options: RecordOptions,
    progress: Option<fn()>,
) -> Result<(TrialResult, LogSummary), RecordingError> {
    record_trial_scripted(s, consensus_steps, None, path, options, progress)
}

/// [`record_trial`] with a topology script applied on top of the distance rule (as
/// `run --topology` applies it): `(script, its text)`, the text kept in the header.
pub fn record_trial_scripted(
    s: &Scenario,
    consensus_steps: usize,
    topology: Option<(&Topology, &str)>,
    path: &std::path::Path,
    options: RecordOptions,
    progress: Option<fn()>,
) -> Result<(TrialResult, LogSummary), RecordingError> {
    let initial_scans = dmv_scenarios::trial_inputs(s, RECORDED_TRIAL).initial_scans;
    let mut header = run_header(s, consensus_steps, &initial_scans);
    header.topology_text = topology.map(|(_, text)| text.to_string());
    let mut w = LogWriter::create(path, &header, Some(&truth_map(s)), options)?;
    let result = run_trial_scripted(
        s,
        RECORDED_TRIAL,
        consensus_steps,
        topology.map(|(t, _)| t),
        progress,
        Some(|v: &StepView<'_>| -> Result<(), RecordingError> {
            w.write_step(&view_record(v)?)?;
            Ok(())
        }),
    )?;
    Ok((result, w.finish()?))
}

/// What a replay changes of the recorded run; the default changes nothing (a bit-identity
/// check).
#[derive(Clone, Debug, Default)]
pub struct ReplaySettings {
    /// Consensus iterations L (the recorded L when `None`).
    pub consensus_steps: Option<usize>,
    /// A topology script applied on top of the recorded adjacency (which is the distance rule's
    /// when the run had no script), as `run --topology` applies one on top of the distance rule.
    pub topology: Option<Topology>,
    /// `[filter]` overrides, applied in order over the recorded scenario's `[filter]` table.
    pub filter: Vec<FilterOverride>,
    /// The consensus weight rule, in place of the recorded scenario's `consensus_weights`.
    pub consensus_weights: Option<dmv_agent::WeightRule>,
}

impl ReplaySettings {
    /// Whether the replay runs the recorded setting (so it must be bit-identical).
    #[must_use]
    pub fn is_recorded_setting(&self, log: &RunLog) -> bool {
        let recorded_l = log.header.as_ref().map(|h| h.consensus_steps);
        self.topology.is_none()
            && self.filter.is_empty()
            && self.consensus_steps.is_none_or(|l| Some(l) == recorded_l)
            && self.consensus_weights.is_none_or(|w| {
                // the rules as the iterations apply them: `laplacian=ε` and `laplacian_per_step=ε`
                // are the same setting at L = 1
                let l = recorded_l.unwrap_or(1);
                Some(w.per_iteration(l)) == recorded_weight_rule(log).map(|r| r.per_iteration(l))
            })
    }
}

/// The consensus weight rule of the log's recorded scenario (`None` when its text does not
/// parse: the replay then reports why).
#[must_use]
pub fn recorded_weight_rule(log: &RunLog) -> Option<dmv_agent::WeightRule> {
    scenario_of(log, "log").ok().map(|s| s.consensus_weights)
}

/// Rebuilds the scenario of a log from its header: the recorded text with the recorded seed
/// and number of steps; a dataset scenario from the recorded initial poses and truth, without
/// reading its folder. `file` names the log in errors.
pub fn scenario_of(log: &RunLog, file: &str) -> Result<Scenario, RecordingError> {
    scenario_with(log, file, &[])
}

/// [`scenario_of`] with `[filter]` overrides applied to the recorded scenario text.
pub fn scenario_with(log: &RunLog, file: &str, filter: &[FilterOverride]) -> Result<Scenario, RecordingError> {
    let bad = |detail: String| RecordingError::Unreplayable { file: file.to_string(), detail };
    let h = log.header.as_ref().ok_or_else(|| bad("no /header record".into()))?;
    // both modes replay: a launch is bit-identical to the in-process team on the same inputs
    // and adjacency (tests/e2e/vehicle.rs), so its log is re-run by the in-process team too
    let mut origin = format!("{file}:/header.scenario_text");
    let text = if filter.is_empty() {
        h.scenario_text.clone()
    } else {
        origin.push_str(" with the replay overrides");
        apply_filter_overrides(&h.scenario_text, &origin, filter)?
    };
    let mut s = match &h.dataset {
        None => dmv_scenarios::parse(&text, &origin),
        Some(d) => {
            if h.initial_poses.len() != h.vehicles {
                return Err(bad(format!(
                    "/header.initial_poses holds {} poses for {} vehicles",
                    h.initial_poses.len(),
                    h.vehicles
                )));
            }
            let truth = log.truth_map.as_ref().ok_or_else(|| bad("no /truth_map record".into()))?;
            let recorded = RecordedDataset {
                dir: d.dir.clone().into(),
                initial_poses: h.initial_poses.clone(),
                landmarks: truth.positions(),
                steps: usize::try_from(h.steps).map_err(|_| bad(format!("steps = {} is too large", h.steps)))?,
                scores_pose: d.scores_pose,
                notes: d.notes.clone(),
            };
            dmv_scenarios::parse_recorded(&text, &origin, &recorded)
        }
    }
    .map_err(|source| match crate::replay_settings::blame(filter, &source) {
        Some(e) => RecordingError::Override(e),
        None => RecordingError::Scenario { origin: origin.clone(), source: Box::new(source) },
    })?;
    if s.vehicles.len() != h.vehicles {
        return Err(bad(format!("header says {} vehicles, its scenario has {}", h.vehicles, s.vehicles.len())));
    }
    s.name = h.scenario_name.clone();
    s.seed = h.seed;
    s.steps = usize::try_from(h.steps).map_err(|_| bad(format!("steps = {} is too large", h.steps)))?;
    Ok(s)
}

/// Re-runs the team of a log on its recorded inputs and adjacency with L = `consensus_steps`,
/// scoring against the recorded truth, and returns the replayed steps (one per recorded step).
pub fn replay(log: &RunLog, file: &str, consensus_steps: usize) -> Result<Vec<StepRecord>, RecordingError> {
    replay_with(log, file, &ReplaySettings { consensus_steps: Some(consensus_steps), ..ReplaySettings::default() })
}

/// [`replay`] under `settings`: the recorded inputs, the recorded adjacency passed through the
/// settings' topology script (when given), the recorded scenario with the settings' `[filter]`
/// overrides, scored by the scenario's rules against the recorded truth.
pub fn replay_with(log: &RunLog, file: &str, settings: &ReplaySettings) -> Result<Vec<StepRecord>, RecordingError> {
    let bad = |detail: String| RecordingError::Unreplayable { file: file.to_string(), detail };
    let mut s = scenario_with(log, file, &settings.filter)?;
    let n = s.vehicles.len();
    if let Some(rule) = settings.consensus_weights {
        rule.validate(n).map_err(|reason| RecordingError::Weights { file: file.to_string(), reason })?;
        s.consensus_weights = rule;
    }
    let truth_map = log.truth_map.as_ref().ok_or_else(|| bad("no /truth_map record".into()))?;
    let landmarks = truth_map.positions();
    let header = log.header.as_ref().ok_or_else(|| bad("no /header record".into()))?;
    let consensus_steps = settings.consensus_steps.unwrap_or(header.consensus_steps);
    if let Some(t) = &settings.topology {
        t.check_vehicles(n)
            .map_err(|source| RecordingError::Topology { origin: "the replay's topology script".into(), source })?;
    }
    let rules = Scoring::of(&s);
    let mut team = build_team(&s, RECORDED_TRIAL, consensus_steps, &header.initial_scans);
    let mut seen = vec![false; landmarks.len()];
    let mut out = Vec::with_capacity(log.steps.len());
    for rec in &log.steps {
        let t = rec.t;
        let inputs = &rec.inputs.vehicles;
        if inputs.len() != n || inputs.iter().enumerate().any(|(i, v)| v.id != i) {
            return Err(bad(format!("step {t}: /inputs must hold vehicles 0..{n} in order")));
        }
        let truth = rec.truth.as_ref().ok_or_else(|| bad(format!("step {t}: no /truth record to score against")))?;
        if truth.poses.len() != n
            || truth.landmarks_in_view.len() != n
            || (!truth.has_pose.is_empty() && truth.has_pose.len() != n)
        {
            return Err(bad(format!("step {t}: /truth must hold {n} vehicles")));
        }
        for &i in truth.landmarks_in_view.iter().flatten() {
            *seen.get_mut(i).ok_or_else(|| bad(format!("step {t}: /truth names landmark {i}, not in /truth_map")))? =
                true;
        }
        if let Some(&(a, b)) = rec.adjacency.edges.iter().find(|&&(a, b)| a >= b || b >= n) {
            return Err(bad(format!("step {t}: /adjacency edge ({a}, {b}) is not a link of vehicles 0..{n}")));
        }
        let controls: Vec<Control> = inputs.iter().map(|v| v.control).collect();
        let scans: Vec<Vec<Measurement>> = inputs.iter().map(|v| v.measurements.clone()).collect();
        let scripted;
        let edges: &[(usize, usize)] = match &settings.topology {
            Some(topo) => {
                let step = usize::try_from(t).map_err(|_| bad(format!("step {t} is too large")))?;
                scripted = topo.edges(step, &rec.adjacency.edges, n);
                &scripted
            }
            None => &rec.adjacency.edges,
        };
        let mut published: Vec<Vec<GmMap>> = Vec::new();
        let outcomes = team.step_observed(&TeamInputs { controls: &controls, scans: &scans, edges }, |_, maps| {
            published.push(maps.to_vec());
        });
        let truth_set: Vec<Vector2<f64>> = (0..landmarks.len()).filter(|&i| seen[i]).map(|i| landmarks[i]).collect();
        let scores: Vec<(f64, f64)> = outcomes
            .iter()
            .zip(team.vehicles())
            .enumerate()
            .map(|(i, (o, veh)): (usize, (&VehicleStepOutcome, _))| {
                score(rules, truth.has_pose(i), &o.report.pose, &truth.poses[i], &veh.landmarks(), &truth_set)
            })
            .collect();
        out.push(step_record(&StepResult {
            t,
            controls: &controls,
            scans: &scans,
            edges,
            published: &published,
            outcomes: &outcomes,
            team: &team,
            scores: &scores,
            truth: Some(truth.clone()),
        })?);
    }
    Ok(out)
}

/// Means over vehicles and steps of the metrics of a log.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct MetricMeans {
    pub steps: usize,
    pub localization_error_m: f64,
    pub localization_rmse_m: f64,
    pub ospa_m: f64,
    pub local_ms: f64,
    pub fusion_ms: f64,
    /// Paper convention (24 bytes per component).
    pub bytes_sent: f64,
    pub links: f64,
}

fn mean(it: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = it.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        0.0
    } else {
        s / n as f64
    }
}

/// The mean of the scored values (NaN: not scored); NaN when nothing was scored.
fn mean_scored(it: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = it.filter(|x| !x.is_nan()).fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

fn means_of<'a>(steps: &'a [StepRecord], all: impl Fn() -> Box<dyn Iterator<Item = &'a Metrics> + 'a>) -> MetricMeans {
    MetricMeans {
        steps: steps.len(),
        localization_error_m: mean_scored(all().map(|m| m.position_error)),
        localization_rmse_m: mean_scored(all().map(|m| m.position_error.powi(2))).sqrt(),
        ospa_m: mean_scored(all().map(|m| m.ospa)),
        local_ms: mean(all().map(|m| m.local_ms)),
        fusion_ms: mean(all().map(|m| m.fusion_ms)),
        bytes_sent: mean(all().map(|m| m.bytes_sent as f64)),
        links: mean(steps.iter().map(|s| s.adjacency.edges.len() as f64)),
    }
}

/// The means of the recorded metrics of `steps` (scores over the scored vehicle-steps only:
/// NaN when none was scored).
#[must_use]
pub fn metric_means(steps: &[StepRecord]) -> MetricMeans {
    means_of(steps, || Box::new(steps.iter().flat_map(|s| &s.metrics)))
}

/// [`metric_means`] of vehicle `v` alone (`links` is the team's).
#[must_use]
pub fn vehicle_means(steps: &[StepRecord], v: usize) -> MetricMeans {
    means_of(steps, || Box::new(steps.iter().flat_map(|s| &s.metrics).filter(move |m| m.vehicle == v)))
}

/// A score for a table: "not scored" for NaN.
fn shown(v: f64) -> String {
    if v.is_nan() {
        "not scored".to_string()
    } else {
        format!("{v:.2}")
    }
}

/// The summary table of a log (`dmvslam report`).
#[must_use]
pub fn summary_table(header: Option<&RunHeader>, m: &MetricMeans) -> String {
    let mut out = String::new();
    if let Some(h) = header {
        out.push_str(&format!(
            "DMV-PHD-SLAM log, scenario {}, {:?}, L = {}, seed {}, {} vehicles, {} of {} steps, dmvslam {}\n",
            h.scenario_name, h.mode, h.consensus_steps, h.seed, h.vehicles, m.steps, h.steps, h.dmvslam_version
        ));
        if let Some(d) = &h.dataset {
            out.push_str(&format!("dataset {} from {}\n", d.kind, d.dir));
            for n in &d.notes {
                out.push_str(&format!("  {n}\n"));
            }
        }
    }
    out.push_str("(per recursion, per vehicle; means of the recorded metrics)\n");
    let rows = [
        ("Local SLAM computing time [ms]", format!("{:.3}", m.local_ms)),
        ("Map fusion computing time [ms]", format!("{:.3}", m.fusion_ms)),
        ("Vehicle localization error [m]", shown(m.localization_error_m)),
        ("Vehicle localization RMSE [m]", shown(m.localization_rmse_m)),
        ("OSPA [m]", shown(m.ospa_m)),
        ("Communication burden [Byte] (paper)", format!("{:.1}", m.bytes_sent)),
        ("Links per step", format!("{:.2}", m.links)),
    ];
    for (name, v) in rows {
        out.push_str(&format!("{name:<38} {v:>12}\n"));
    }
    out
}

/// How the log says the run ended: its `/run_end` record (complete, or early and why, and the
/// buffers the recorder rejected), or that it has none (the writer was killed).
#[must_use]
pub fn run_end_text(log: &RunLog) -> String {
    let Some(end) = &log.end else {
        return format!(
            "run end: not recorded (the log was cut after {} complete step(s): the writer did not finish)\n",
            log.steps.len()
        );
    };
    let mut out = match (&end.reason, end.complete) {
        (_, true) => format!("run end: complete, {} step(s)\n", end.steps),
        (Some(r), false) => format!("run end: ended early after {} step(s): {r}\n", end.steps),
        (None, false) => format!("run end: ended early after {} step(s)\n", end.steps),
    };
    if !end.rejected.is_empty() {
        let list: Vec<String> = end.rejected.iter().map(|(k, n)| format!("{k} {n}")).collect();
        out.push_str(&format!("rejected by the recorder: {}\n", list.join(", ")));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay_settings::FilterOverride;
    use dmv_replay::{compare_steps, read_log, LogCompression};

    fn small_scenario() -> Scenario {
        let mut s = dmv_scenarios::load("paper-sim").unwrap();
        s.steps = 6;
        s
    }

    fn recorded(name: &str, l: usize) -> (std::path::PathBuf, TrialResult) {
        recorded_from(&small_scenario(), name, l)
    }

    fn recorded_from(s: &Scenario, name: &str, l: usize) -> (std::path::PathBuf, TrialResult) {
        let path = std::env::temp_dir().join(format!("dmv-recording-{}-{name}.mcap", std::process::id()));
        let opts = RecordOptions { compression: LogCompression::None, fsync: false };
        let (result, summary) = record_trial(s, l, &path, opts, None).unwrap();
        assert_eq!(summary.steps, 6);
        (path, result)
    }

    #[test]
    fn recording_does_not_change_the_run_and_replays_bit_identically() {
        let (path, result) = recorded("identity", 2);
        let plain = crate::inprocess::run_trial(&small_scenario(), RECORDED_TRIAL, 2, None);
        assert_eq!(result.scored.final_poses, plain.scored.final_poses);
        assert_eq!(result.scored.final_maps, plain.scored.final_maps);
        let log = read_log(&path).unwrap();
        assert_eq!(log.steps.len(), 6);
        // L = 2 rounds of 4 vehicles.
        assert_eq!(log.steps[0].maps.len(), 8);
        let replayed = replay(&log, "log", 2).unwrap();
        for (a, b) in log.steps.iter().zip(&replayed) {
            assert_eq!(compare_steps(a, b), None);
        }
        let _ = std::fs::remove_file(&path);
    }

    /// A scenario's `consensus_weights` reach the fusion, the record and the replay: with the
    /// Laplacian rule every recorded neighbour weight is ε and the own weight 1 − ε d, the maps
    /// differ from Metropolis weights' (π^rs = 1/4 on the complete graph of 4), and the replay,
    /// which reads the rule from the recorded scenario text, is bit-identical.
    #[test]
    fn the_scenarios_weight_rule_is_used_recorded_and_replayed() {
        let with_rule = |rule: &str, origin: &str| {
            let text = dmv_scenarios::PAPER_SIM_TOML.replacen("comm_range = 300.0", "comm_range = 1e5", 1).replacen(
                "consensus_weights = { laplacian_per_step = 0.0625 }",
                &format!("consensus_weights = {rule}"),
                1,
            );
            let mut s = dmv_scenarios::parse(&text, origin).unwrap();
            s.steps = 6;
            s
        };
        let laplacian = with_rule("{ laplacian = 0.1 }", "laplacian.toml");
        assert_eq!(laplacian.consensus_weights, dmv_agent::WeightRule::Laplacian(0.1));
        let metropolis = with_rule("\"metropolis\"", "metropolis.toml");
        assert_eq!(metropolis.consensus_weights, dmv_agent::WeightRule::Metropolis);
        let (path, result) = recorded_from(&laplacian, "laplacian", 1);
        let (other, base) = recorded_from(&metropolis, "metropolis", 1);
        assert_ne!(result.scored.final_maps, base.scored.final_maps);
        let log = read_log(&path).unwrap();
        for st in &log.steps {
            assert_eq!((st.adjacency.edges.len(), st.adjacency.weights.len()), (6, 4), "step {}", st.t);
            for w in &st.adjacency.weights {
                assert!(w.neighbours.len() == 3 && w.neighbours.iter().all(|&(_, x)| x == 0.1), "{w:?}");
                assert!((w.own - 0.7).abs() < 1e-15, "{w:?}");
            }
        }
        let replayed = replay(&log, "log", 1).unwrap();
        for (a, b) in log.steps.iter().zip(&replayed) {
            assert_eq!(compare_steps(a, b), None);
        }
        // replayed under the other rule (`replay --weights metropolis`), the Laplacian log gives
        // the Metropolis recording bit for bit: same inputs, same seeds, only the rule differs
        let metropolis_log = read_log(&other).unwrap();
        let under = |w| ReplaySettings { consensus_weights: Some(w), ..ReplaySettings::default() };
        assert!(!under(dmv_agent::WeightRule::Metropolis).is_recorded_setting(&log));
        assert!(under(dmv_agent::WeightRule::Laplacian(0.1)).is_recorded_setting(&log), "the recorded rule");
        let swapped = replay_with(&log, "log", &under(dmv_agent::WeightRule::Metropolis)).unwrap();
        for (a, b) in metropolis_log.steps.iter().zip(&swapped) {
            assert_eq!(compare_steps(a, b), None);
        }
        // ε too large for 4 vehicles: refused, naming the flag
        let e = replay_with(&log, "log", &under(dmv_agent::WeightRule::Laplacian(0.5))).unwrap_err().to_string();
        assert!(e.contains("--weights") && e.contains("1 / 3"), "{e}");
        // ε per step at L = 2: each iteration's recorded weights are ε / 2, and the replay,
        // which resolves the recorded rule with the recorded L, is bit-identical
        let per_step = with_rule("{ laplacian_per_step = 0.2 }", "per-step.toml");
        let (per_step_path, _) = recorded_from(&per_step, "per-step", 2);
        let per_step_log = read_log(&per_step_path).unwrap();
        for st in &per_step_log.steps {
            for w in &st.adjacency.weights {
                assert!(w.neighbours.len() == 3 && w.neighbours.iter().all(|&(_, x)| x == 0.1), "{w:?}");
                assert!((w.own - 0.7).abs() < 1e-15, "{w:?}");
            }
        }
        for (a, b) in per_step_log.steps.iter().zip(&replay(&per_step_log, "log", 2).unwrap()) {
            assert_eq!(compare_steps(a, b), None);
        }
        assert!(under(dmv_agent::WeightRule::Laplacian(0.1)).is_recorded_setting(&per_step_log), "0.2 / L");
        assert!(!under(dmv_agent::WeightRule::Laplacian(0.2)).is_recorded_setting(&per_step_log));
        let _ = std::fs::remove_file(&path);
        let _ = std::fs::remove_file(&other);
        let _ = std::fs::remove_file(&per_step_path);
    }

    #[test]
    fn a_changed_recorded_map_is_named_by_step_vehicle_round_and_field() {
        // every vehicle linked to every other: paper-sim has no link in its first steps, and a
        // vehicle nobody hears publishes an empty map
        let linked = Scenario { comm_range: 1e5, ..small_scenario() };
        let (path, _) = recorded_from(&linked, "tamper", 1);
        let mut log = read_log(&path).unwrap();
        let replayed = replay(&log, "log", 1).unwrap();
        let msg = log.steps[3].maps.iter_mut().find(|m| !m.components.is_empty()).unwrap();
        let vehicle = msg.vehicle;
        msg.components[0].mx = f64::from_bits(msg.components[0].mx.to_bits() ^ 1);
        let first = log.steps.iter().zip(&replayed).find_map(|(a, b)| compare_steps(a, b)).unwrap();
        assert_eq!((first.t, first.stream, first.vehicle, first.round), (3, "/maps", Some(vehicle), Some(0)));
        assert_eq!(first.field, "components[0].mx");
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn overrides_replay_the_same_inputs_under_the_new_setting() {
        let (path, _) = recorded("overrides", 1);
        let log = read_log(&path).unwrap();
        let recorded_setting = ReplaySettings::default();
        assert!(recorded_setting.is_recorded_setting(&log));
        assert!(ReplaySettings { consensus_steps: Some(1), ..ReplaySettings::default() }.is_recorded_setting(&log));
        // fewer particles: other estimates on the same inputs and adjacency
        let filter = vec![FilterOverride::parse_set("particles=3").unwrap()];
        let settings = ReplaySettings { filter, ..ReplaySettings::default() };
        assert!(!settings.is_recorded_setting(&log));
        let replayed = replay_with(&log, "log", &settings).unwrap();
        assert_eq!(replayed.len(), 6);
        for (a, b) in log.steps.iter().zip(&replayed) {
            assert_eq!((&a.inputs, &a.adjacency), (&b.inputs, &b.adjacency));
        }
        assert_ne!(replayed[5].estimates, log.steps[5].estimates);
        // a script that cuts every link on top of the recorded adjacency: no fusion
        let script = "vehicles = 4\n[[window]]\nfrom = 0\nto = 100\nmode = \"replace\"\nedges = []\n";
        let topology = Some(Topology::parse(script, "cut.toml").unwrap());
        let replayed = replay_with(&log, "log", &ReplaySettings { topology, ..ReplaySettings::default() }).unwrap();
        assert!(replayed.iter().all(|s| s.adjacency.edges.is_empty()));
        assert!(replayed.iter().flat_map(|s| &s.metrics).all(|m| m.bytes_sent == 0));
        // the script must fit the team
        let five = "vehicles = 5\n[[window]]\nfrom = 0\nto = 100\nmode = \"replace\"\nedges = []\n";
        let topology = Some(Topology::parse(five, "five.toml").unwrap());
        let e = replay_with(&log, "log", &ReplaySettings { topology, ..ReplaySettings::default() }).unwrap_err();
        assert!(e.to_string().contains("topology"), "{e}");
        // a refused value names the override and the key
        let filter = vec![FilterOverride::parse_set("particles=0").unwrap()];
        let e = replay_with(&log, "log", &ReplaySettings { filter, ..ReplaySettings::default() }).unwrap_err();
        assert!(e.to_string().starts_with("--set particles=0: field `filter.particles`"), "{e}");
        let _ = std::fs::remove_file(&path);
    }

    /// The extraction rule only scores: replayed under `--set extraction=per-component`, a log
    /// has the same estimates, maps and position errors bit for bit, and the same OSPA wherever
    /// every component weighs under 1.5 (rounding then gives one landmark per component too;
    /// what the rule does to heavier ones is `dmv_agent::gm`'s and `crate::codec`'s tests).
    #[test]
    fn the_extraction_rule_changes_the_ospa_only() {
        let linked = Scenario { comm_range: 1e5, ..small_scenario() };
        let (path, _) = recorded_from(&linked, "extraction", 1);
        let log = read_log(&path).unwrap();
        let filter = vec![FilterOverride::parse_set("extraction=per-component").unwrap()];
        let settings = ReplaySettings { filter, ..ReplaySettings::default() };
        assert!(!settings.is_recorded_setting(&log));
        let replayed = replay_with(&log, "log", &settings).unwrap();
        let mut compared = 0;
        for (a, b) in log.steps.iter().zip(&replayed) {
            assert_eq!((&a.estimates, &a.maps), (&b.estimates, &b.maps), "step {}", a.t);
            for ((m, n), e) in a.metrics.iter().zip(&b.metrics).zip(&a.estimates) {
                assert_eq!(m.position_error.to_bits(), n.position_error.to_bits(), "step {}", a.t);
                if e.components.iter().all(|c| c.w < 1.5) {
                    assert_eq!(m.ospa.to_bits(), n.ospa.to_bits(), "step {} vehicle {}", a.t, e.vehicle);
                    compared += 1;
                }
            }
        }
        assert!(compared > 0);
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn unscored_steps_are_left_out_of_the_means() {
        let (path, _) = recorded("means", 1);
        let mut log = read_log(&path).unwrap();
        let all = metric_means(&log.steps);
        for s in &mut log.steps {
            s.metrics[0].position_error = f64::NAN;
            for m in &mut s.metrics {
                m.ospa = f64::NAN;
            }
        }
        let m = metric_means(&log.steps);
        assert!(m.ospa_m.is_nan());
        let others: Vec<f64> = log.steps.iter().flat_map(|s| &s.metrics[1..]).map(|m| m.position_error).collect();
        assert_eq!(m.localization_error_m, others.iter().sum::<f64>() / others.len() as f64);
        assert_eq!(m.bytes_sent, all.bytes_sent);
        assert!(vehicle_means(&log.steps, 0).localization_error_m.is_nan());
        let table = summary_table(log.header.as_ref(), &m);
        assert!(table.contains("not scored"), "{table}");
        assert!(run_end_text(&log).contains("run end: complete, 6 step(s)"), "{}", run_end_text(&log));
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn another_l_replays_the_same_inputs() {
        let (path, _) = recorded("other-l", 1);
        let log = read_log(&path).unwrap();
        let replayed = replay(&log, "log", 0).unwrap();
        assert_eq!(replayed.len(), 6);
        assert!(replayed.iter().all(|s| s.maps.is_empty()));
        assert_eq!(replayed[5].inputs, log.steps[5].inputs);
        let m = metric_means(&replayed);
        assert!(m.localization_error_m.is_finite() && m.ospa_m >= 0.0);
        let _ = std::fs::remove_file(&path);
    }
}
