//! Run logs of the in-process team: `dmvslam run --record`, `replay` and `report`.
//!
//! [`record_trial`] runs trial 0 of a scenario and writes every step to a [`LogWriter`]: the
//! inputs, the adjacency and its Metropolis weights, every map published in every consensus
//! round, the estimates, the scores and the truth. [`replay`] rebuilds the team from the
//! recorded scenario text and re-runs it on the recorded inputs and adjacency (not the
//! simulator), building the same records with the same function ([`step_record`]), so a replay
//! under the recorded L can be checked bit for bit with [`dmv_replay::compare_steps`].

use crate::inprocess::{build_team, run_trial_observed, StepView, TrialResult, OSPA};
use dmv_agent::metrics::{ospa, paper_comm_bytes, position_error};
use dmv_agent::team::{Team, TeamInputs, VehicleStepOutcome};
use dmv_agent::{metropolis_weights, Control, GmMap, Measurement, Pose};
use dmv_replay::{
    component_records, Adjacency, AsymmetricCovariance, ConsensusWeights, Estimate, LogSummary, LogWriter, MapMessage,
    Metrics, RecordError, RecordOptions, RunHeader, RunLog, RunMode, StepInputs, StepRecord, Truth, TruthMap,
    VehicleInputs, FORMAT_VERSION,
};
use dmv_scenarios::Scenario;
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
    let w = metropolis_weights(n, r.edges)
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

/// The records of a step of [`run_trial_observed`].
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
        truth: Some(Truth {
            t: v.t,
            poses: v.sim.vehicles.iter().map(|s| s.true_pose).collect(),
            landmarks_in_view: v.sim.vehicles.iter().map(|s| s.in_view.clone()).collect(),
        }),
    })
}

/// Runs trial [`RECORDED_TRIAL`] of `s` and records it to `path`, every step flushed as it ends.
pub fn record_trial(
    s: &Scenario,
    consensus_steps: usize,
    path: &std::path::Path,
    options: RecordOptions,
    progress: Option<fn()>,
) -> Result<(TrialResult, LogSummary), RecordingError> {
    let initial_scans = dmv_scenarios::trial_inputs(s, RECORDED_TRIAL).initial_scans;
    let mut w = LogWriter::create(path, &run_header(s, consensus_steps, &initial_scans), Some(&truth_map(s)), options)?;
    let result = run_trial_observed(
        s,
        RECORDED_TRIAL,
        consensus_steps,
        progress,
        Some(|v: &StepView<'_>| -> Result<(), RecordingError> {
            w.write_step(&view_record(v)?)?;
            Ok(())
        }),
    )?;
    Ok((result, w.finish()?))
}

/// Rebuilds the scenario of a log from its header: the recorded text with the recorded seed
/// and number of steps. `file` names the log in errors.
pub fn scenario_of(log: &RunLog, file: &str) -> Result<Scenario, RecordingError> {
    let bad = |detail: String| RecordingError::Unreplayable { file: file.to_string(), detail };
    let h = log.header.as_ref().ok_or_else(|| bad("no /header record".into()))?;
    // both modes replay: a launch is bit-identical to the in-process team on the same inputs
    // and adjacency (tests/e2e/vehicle.rs), so its log is re-run by the in-process team too
    let origin = format!("{file}:/header.scenario_text");
    let mut s = dmv_scenarios::parse(&h.scenario_text, &origin)
        .map_err(|source| RecordingError::Scenario { origin, source: Box::new(source) })?;
    if s.vehicles.len() != h.vehicles {
        return Err(bad(format!("header says {} vehicles, its scenario has {}", h.vehicles, s.vehicles.len())));
    }
    s.seed = h.seed;
    s.steps = usize::try_from(h.steps).map_err(|_| bad(format!("steps = {} is too large", h.steps)))?;
    Ok(s)
}

/// Re-runs the team of a log on its recorded inputs and adjacency with L = `consensus_steps`,
/// scoring against the recorded truth, and returns the replayed steps (one per recorded step).
pub fn replay(log: &RunLog, file: &str, consensus_steps: usize) -> Result<Vec<StepRecord>, RecordingError> {
    let bad = |detail: String| RecordingError::Unreplayable { file: file.to_string(), detail };
    let s = scenario_of(log, file)?;
    let n = s.vehicles.len();
    let truth_map = log.truth_map.as_ref().ok_or_else(|| bad("no /truth_map record".into()))?;
    let landmarks = truth_map.positions();
    let header = log.header.as_ref().ok_or_else(|| bad("no /header record".into()))?;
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
        if truth.poses.len() != n || truth.landmarks_in_view.len() != n {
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
        let edges = &rec.adjacency.edges;
        let mut published: Vec<Vec<GmMap>> = Vec::new();
        let outcomes = team.step_observed(&TeamInputs { controls: &controls, scans: &scans, edges }, |_, maps| {
            published.push(maps.to_vec());
        });
        let truth_set: Vec<Vector2<f64>> = (0..landmarks.len()).filter(|&i| seen[i]).map(|i| landmarks[i]).collect();
        let scores: Vec<(f64, f64)> = outcomes
            .iter()
            .zip(team.vehicles())
            .zip(&truth.poses)
            .map(|((o, veh), p): ((&VehicleStepOutcome, _), &Pose)| {
                (
                    position_error(&o.report.pose, p),
                    ospa(&veh.landmarks(), &truth_set, s.ospa_cutoff, f64::from(OSPA.order)),
                )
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

/// The means of the recorded metrics of `steps`.
#[must_use]
pub fn metric_means(steps: &[StepRecord]) -> MetricMeans {
    let all = || steps.iter().flat_map(|s| &s.metrics);
    MetricMeans {
        steps: steps.len(),
        localization_error_m: mean(all().map(|m| m.position_error)),
        localization_rmse_m: mean(all().map(|m| m.position_error.powi(2))).sqrt(),
        ospa_m: mean(all().map(|m| m.ospa)),
        local_ms: mean(all().map(|m| m.local_ms)),
        fusion_ms: mean(all().map(|m| m.fusion_ms)),
        bytes_sent: mean(all().map(|m| m.bytes_sent as f64)),
        links: mean(steps.iter().map(|s| s.adjacency.edges.len() as f64)),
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
    }
    out.push_str("(per recursion, per vehicle; means of the recorded metrics)\n");
    let rows = [
        ("Local SLAM computing time [ms]", format!("{:.3}", m.local_ms)),
        ("Map fusion computing time [ms]", format!("{:.3}", m.fusion_ms)),
        ("Vehicle localization error [m]", format!("{:.2}", m.localization_error_m)),
        ("Vehicle localization RMSE [m]", format!("{:.2}", m.localization_rmse_m)),
        ("OSPA [m]", format!("{:.2}", m.ospa_m)),
        ("Communication burden [Byte] (paper)", format!("{:.1}", m.bytes_sent)),
        ("Links per step", format!("{:.2}", m.links)),
    ];
    for (name, v) in rows {
        out.push_str(&format!("{name:<38} {v:>12}\n"));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use dmv_replay::{compare_steps, read_log, LogCompression};

    fn small_scenario() -> Scenario {
        let mut s = dmv_scenarios::load("paper-sim").unwrap();
        s.steps = 6;
        s
    }

    fn recorded(name: &str, l: usize) -> (std::path::PathBuf, TrialResult) {
        let path = std::env::temp_dir().join(format!("dmv-recording-{}-{name}.mcap", std::process::id()));
        let opts = RecordOptions { compression: LogCompression::None, fsync: false };
        let (result, summary) = record_trial(&small_scenario(), l, &path, opts, None).unwrap();
        assert_eq!(summary.steps, 6);
        (path, result)
    }

    #[test]
    fn recording_does_not_change_the_run_and_replays_bit_identically() {
        let (path, result) = recorded("identity", 2);
        let plain = crate::inprocess::run_trial(&small_scenario(), RECORDED_TRIAL, 2, None);
        assert_eq!(result.final_poses, plain.final_poses);
        assert_eq!(result.final_maps, plain.final_maps);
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

    #[test]
    fn a_changed_recorded_map_is_named_by_step_vehicle_round_and_field() {
        let (path, _) = recorded("tamper", 1);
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
