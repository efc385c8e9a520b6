//! The recorder of `dmvslam launch --record FILE.mcap`: a participant of the run on iceoryx2
//! that writes the same MCAP run log as `run --record` ([`crate::recording`]), with the header
//! saying `multi-process` and the run id, so `dmvslam replay` and `dmvslam report` read it
//! unchanged.
//!
//! # Where it runs, and why
//! A thread of the launch process with its own iceoryx2 node (`recorder`). It subscribes like
//! any other participant (nothing is handed over in memory), but it lives and dies with the
//! launcher: a SIGKILL of `launch` cannot leave a recorder process behind, its dead node is
//! cleaned up like the supervisor's, and on two cores there is no extra process to schedule.
//!
//! # What it subscribes to
//! - `map/<i>` of every vehicle: every map published in every consensus round (accepted only
//!   from the map publisher the vehicle announced; the final maps are ignored);
//! - `cmd/<i>`: the supervisor's commands, whose neighbour weights are the step's adjacency and
//!   consensus weights (the topology command; every round command must repeat them);
//! - `rec/<i>` ([`crate::record_wire`]): each vehicle's inputs, pose estimate, particle-weight
//!   summary, map estimate, wall times and broadcast count after its correction.
//!
//! Ground truth comes from the scenario's inputs, which the recorder builds itself (the
//! simulation, or the dataset's truth: `dmv_scenarios::trial_inputs`), and the metrics are
//! scored by the scenario's rules with `inprocess::score`, as `run` scores them (a dataset step
//! without a truth pose has no position error, a dataset without landmark truth no OSPA).
//!
//! # Hostile or broken buffers
//! A map or step record that fails validation ([`wire::validate_contents`],
//! [`record_wire::validate`]), comes from another publisher than the one the vehicle announced,
//! or is for another run, step or round, is rejected and counted by reason (`map.<reason>`,
//! `record.<reason>`); it is never recorded and does not stop the recorder. The counts are in
//! the log's `/run_end` record and in the recorder's [`LogSummary`].
//!
//! # How the log ends
//! The log is finished with a `/run_end` record: complete, or ended early with the reason (a
//! vehicle died, a map never came, the supervisor is gone), after every complete step.
//!
//! # Pace
//! The recorder answers on the status service as agent N. The supervisor waits for its answer
//! after every round (it has copied the round's maps out of shared memory) and after every
//! correction (it has written and flushed the step), so it is never behind by more than one
//! round, one map per subscriber is in flight at most, and a step the launcher reports done is
//! on disk. It blocks on a WaitSet over its listeners with deadlines, never polls. When it
//! cannot go on (a vehicle dropped or died, a record is rejected, the disk fails) it finishes the
//! log with the steps it has, says why, and the supervisor detaches it; the team goes on.

use crate::estimator::{load_scenario_with, EstimatorError};
use crate::inbox::{self, Wake};
use crate::inprocess::{score, Scoring};
use crate::plan::{EstimatorSpec, Plan};
use crate::record_wire::{self, RecordSubscriber, VehicleStep, RECORD_BUFFER, RECORD_HELLO, RECORD_OVER_CAPACITY};
use crate::recording::{run_header, truth_map, truth_of, RECORDED_TRIAL};
use crate::services::*;
use crate::wire::{self, FLAG_FINAL};
use dmv_agent::metrics::paper_comm_bytes;
use dmv_agent::GmMap;
use dmv_replay::{
    component_records, Adjacency, ConsensusWeights, Estimate, LogSummary, LogWriter, MapMessage, Metrics, RecordError,
    RecordOptions, RunEnd, RunMode, StepInputs, StepRecord, VehicleInputs,
};
use dmv_scenarios::{Scenario, SimRun};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use nalgebra::Vector2;
use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Where and how a launch is recorded.
#[derive(Clone, Debug)]
pub struct RecordTarget {
    pub path: PathBuf,
    pub options: RecordOptions,
    /// The topology script of the run, verbatim, for the header.
    pub topology_text: Option<String>,
}

/// Why the recorder could not start or did not record the whole run.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// The plan does not run trial 0 of a scenario, which is what a run log holds.
    #[error("recording needs trial {RECORDED_TRIAL} of a scenario")]
    NotAScenario,
    /// The plan's scenario does not load.
    #[error(transparent)]
    Scenario(#[from] EstimatorError),
    /// The log could not be created or written.
    #[error(transparent)]
    Write(#[from] RecordError),
    /// An iceoryx2 service or port of the recorder failed.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// Recording stopped before the end of the run; the log holds every step before.
    #[error("{path}: recording stopped after {steps} complete step(s): {reason}")]
    Stopped { path: String, steps: u64, reason: String },
    /// The recorder thread could not be started, or it panicked.
    #[error("recorder thread: {0}")]
    Thread(String),
}

/// The running recorder.
pub struct Recorder {
    handle: std::thread::JoinHandle<Result<LogSummary, RecorderError>>,
}

impl Recorder {
    /// Starts the recorder thread and blocks until its log is created and its ports exist (so
    /// it sees the agents' first samples): call it after the supervisor opened the services and
    /// before any agent starts.
    pub fn start(plan: &Plan, target: RecordTarget) -> Result<Self, RecorderError> {
        let plan = plan.clone();
        let (tx, rx) = std::sync::mpsc::sync_channel::<Result<(), RecorderError>>(1);
        let handle = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                let (ctx, writer, ports) = match setup(&plan, &target) {
                    Ok(x) => x,
                    Err(e) => {
                        let _ = tx.send(Err(e));
                        return Err(RecorderError::Thread("setup failed".into()));
                    }
                };
                let _ = tx.send(Ok(()));
                ctx.run(writer, ports)
            })
            .map_err(|e| RecorderError::Thread(e.to_string()))?;
        match rx.recv() {
            Ok(Ok(())) => Ok(Self { handle }),
            Ok(Err(e)) => {
                let _ = handle.join();
                Err(e)
            }
            Err(_) => Err(Self { handle }.finish().err().unwrap_or(RecorderError::Thread("no setup result".into()))),
        }
    }

    /// Waits for the recorder to end (after the last step, or when it stops) and returns what
    /// it wrote.
    pub fn finish(self) -> Result<LogSummary, RecorderError> {
        self.handle.join().map_err(|_| RecorderError::Thread("panicked".into()))?
    }
}

/// What the recorder knows of the run.
struct Context {
    plan: Plan,
    path: String,
    scenario: Scenario,
    sim: SimRun,
    /// Buffers rejected so far, by reason.
    rejected: RefCell<BTreeMap<String, u64>>,
}

struct VehiclePorts {
    map_name: String,
    maps: Subscriber<Svc, [wire::WireComponent], wire::MapHeader>,
    map_listener: Listener<Svc>,
    rec_name: String,
    records: RecordSubscriber,
    rec_listener: Listener<Svc>,
}

struct Ports {
    cfg: iceoryx2::config::Config,
    vehicles: Vec<VehiclePorts>,
    /// Dropped first when the recorder ends, so the supervisor's commands never queue for it.
    cmds: Vec<(String, Subscriber<Svc, Command, ()>)>,
    status: Sender<Status>,
    /// The recorder's node, dropped after its ports.
    _node: Node<Svc>,
}

fn setup(plan: &Plan, target: &RecordTarget) -> Result<(Context, LogWriter, Ports), RecorderError> {
    let EstimatorSpec::Scenario { scenario, trial, seed, steps, dataset, .. } = &plan.estimator else {
        return Err(RecorderError::NotAScenario);
    };
    if *trial != RECORDED_TRIAL {
        return Err(RecorderError::NotAScenario);
    }
    let (s, sim) = load_scenario_with(scenario, dataset.as_deref(), Some(*seed), Some(*steps), *trial)?;
    // the scans at the initial poses come from the simulation, like the truth (the agents take
    // theirs from it too, see `inprocess::build_vehicle`)
    let mut header = run_header(&s, plan.consensus_steps, &sim.initial_scans);
    header.mode = RunMode::MultiProcess;
    header.run_id = Some(format!("{:016x}", plan.run_id));
    header.topology_text = target.topology_text.clone();
    let writer = LogWriter::create(&target.path, &header, Some(&truth_map(&s)), target.options)?;
    let cfg = plan.iceoryx_config();
    let node = create_node(RECORDER_NODE, &cfg)?;
    let mut vehicles = Vec::with_capacity(plan.vehicles);
    let mut cmds = Vec::with_capacity(plan.vehicles);
    for i in 0..plan.vehicles {
        let (map_name, mf, mev) = map_service(&node, plan, i)?;
        let (rec_name, rf, rev) = record_wire::record_service(&node, plan, i)?;
        let (cmd_name, cf, _) = cmd_service(&node, plan, i)?;
        cmds.push((cmd_name.clone(), port(&cmd_name, cf.subscriber_builder().buffer_size(4).create())?));
        vehicles.push(VehiclePorts {
            maps: port(&map_name, mf.subscriber_builder().buffer_size(plan.limits.subscriber_buffer).create())?,
            map_listener: port(&map_name, mev.listener_builder().create())?,
            map_name,
            records: port(&rec_name, rf.subscriber_builder().buffer_size(RECORD_BUFFER).create())?,
            rec_listener: port(&rec_name, rev.listener_builder().create())?,
            rec_name,
        });
    }
    let (sn, sf, sev) = status_service(&node, plan)?;
    // an answer the supervisor has no room for is dropped (it then detaches the recorder on
    // its deadline) rather than blocking the recorder
    let status = Sender {
        publisher: port(&sn, sf.publisher_builder().backpressure_strategy(BackpressureStrategy::DiscardData).create())?,
        notifier: port(&sn, sev.notifier_builder().create())?,
        name: sn,
    };
    let ctx = Context {
        plan: plan.clone(),
        path: target.path.display().to_string(),
        scenario: s,
        sim,
        rejected: RefCell::new(BTreeMap::new()),
    };
    Ok((ctx, writer, Ports { cfg, vehicles, cmds, status, _node: node }))
}

/// A vehicle's consensus weights: `(w_ii, [(j, w_ij)])`, neighbours sorted by id.
pub(crate) type Weights = (f64, Vec<(usize, f64)>);

/// Everything the recorder has of the step being assembled.
#[derive(Debug)]
pub(crate) struct StepParts {
    pub t: u64,
    /// `(w_ii, [(j, w_ij)])` of each vehicle, from its topology command.
    pub weights: Vec<Option<Weights>>,
    /// `[round][vehicle]`.
    pub maps: Vec<Vec<Option<GmMap>>>,
    pub records: Vec<Option<VehicleStep>>,
}

impl StepParts {
    fn new(t: u64, vehicles: usize, rounds: usize) -> Self {
        Self {
            t,
            weights: vec![None; vehicles],
            maps: vec![vec![None; vehicles]; rounds],
            records: vec![None; vehicles],
        }
    }

    fn round_complete(&self, round: usize) -> bool {
        self.maps[round].iter().all(Option::is_some) && self.weights.iter().all(Option::is_some)
    }

    fn complete(&self) -> bool {
        (0..self.maps.len()).all(|r| self.round_complete(r)) && self.records.iter().all(Option::is_some)
    }
}

/// The records of a complete step, as `run --record` writes them ([`crate::recording::step_record`]):
/// metrics scored against the simulated truth with the same functions and the same truth set
/// (every landmark some vehicle has seen so far, `seen`).
pub(crate) fn assemble(
    parts: &StepParts,
    s: &Scenario,
    sim: &dmv_scenarios::SimStep,
    seen: &[bool],
) -> Result<StepRecord, String> {
    let t = parts.t;
    let n = parts.records.len();
    let mut weights = Vec::with_capacity(n);
    let mut edges = Vec::new();
    for (i, w) in parts.weights.iter().enumerate() {
        let (own, nb) = w.clone().ok_or_else(|| format!("step {t}: no weights for vehicle {i}"))?;
        for &(j, _) in &nb {
            let back = parts.weights.get(j).and_then(Option::as_ref).is_some_and(|(_, o)| o.iter().any(|x| x.0 == i));
            if !back {
                return Err(format!("step {t}: vehicle {i} names {j} as a neighbour, but not vice versa"));
            }
            if i < j {
                edges.push((i, j));
            }
        }
        weights.push(ConsensusWeights { id: i, own, neighbours: nb });
    }
    let asym = |v: usize| move |e| format!("step {t}, vehicle {v}: {e}");
    let mut maps = Vec::with_capacity(parts.maps.len() * n);
    for (round, published) in parts.maps.iter().enumerate() {
        for (v, m) in published.iter().enumerate() {
            let m = m.as_ref().ok_or_else(|| format!("step {t}: no round {round} map of vehicle {v}"))?;
            maps.push(MapMessage::from_map(t, round as u32, v, m).map_err(asym(v))?);
        }
    }
    let truth_set: Vec<Vector2<f64>> =
        seen.iter().zip(&s.landmarks).filter(|(k, _)| **k).map(|(_, p)| Vector2::new(p.x, p.y)).collect();
    let rules = Scoring::of(s);
    let mut inputs = Vec::with_capacity(n);
    let mut estimates = Vec::with_capacity(n);
    let mut metrics = Vec::with_capacity(n);
    for (v, r) in parts.records.iter().enumerate() {
        let r = r.as_ref().ok_or_else(|| format!("step {t}: no record of vehicle {v}"))?;
        let truth = sim.vehicles.get(v).ok_or_else(|| format!("step {t}: the scenario has no vehicle {v}"))?;
        inputs.push(VehicleInputs { id: v, control: r.control, measurements: r.scan.clone() });
        estimates.push(Estimate {
            t,
            vehicle: v,
            pose: r.pose,
            ess: r.ess,
            max_weight: r.max_weight,
            resampled: r.resampled,
            delta: r.map.delta,
            components: component_records(&r.map.components).map_err(asym(v))?,
        });
        let landmarks = r.map.extract(s.filter.extraction_threshold, s.filter.extraction);
        let sent = usize::try_from(r.components_sent).map_err(|_| format!("step {t}: broadcast count overflows"))?;
        let (position_error, ospa) = score(rules, truth.has_truth, &r.pose, &truth.true_pose, &landmarks, &truth_set);
        metrics.push(Metrics {
            t,
            vehicle: v,
            position_error,
            ospa,
            local_ms: r.local_ms,
            fusion_ms: r.fusion_ms,
            bytes_sent: paper_comm_bytes(sent) as u64,
        });
    }
    Ok(StepRecord {
        t,
        inputs: StepInputs { t, vehicles: inputs },
        adjacency: Adjacency { t, edges, weights },
        maps,
        estimates,
        metrics,
        truth: Some(truth_of(t, sim)),
    })
}

/// Why the recorder stops early.
enum Stop {
    /// Recording cannot go on (the reason is told to the user).
    Reason(String),
    /// The log could not be written.
    Write(RecordError),
    /// A port failed.
    Service(ServiceError),
}

impl From<ServiceError> for Stop {
    fn from(e: ServiceError) -> Self {
        Self::Service(e)
    }
}

impl Context {
    fn run(&self, writer: LogWriter, mut ports: Ports) -> Result<LogSummary, RecorderError> {
        let mut writer = Some(writer);
        let result = self.record(&mut writer, &ports);
        // no command may queue for a recorder that no longer reads them
        ports.cmds.clear();
        let stop = match result {
            Ok(summary) => return Ok(summary),
            Err(stop) => stop,
        };
        let reason = match &stop {
            Stop::Reason(r) => r.clone(),
            Stop::Write(e) => format!("the log could not be written: {e}"),
            Stop::Service(e) => e.to_string(),
        };
        let finished = writer.take().map(|w| {
            let end = RunEnd {
                steps: w.steps_written(),
                complete: false,
                reason: Some(reason.clone()),
                rejected: self.rejected.borrow().clone(),
            };
            w.finish_with(&end)
        });
        let done = match &finished {
            Some(Ok(s)) => s.steps,
            Some(Err(_)) => 0,
            None => self.plan.steps as u64,
        };
        let _ = ports.status.send(self.answer(Phase::Correct, done, 0, CODE_RECORDER_STOPPED));
        if let Stop::Write(e) = stop {
            return Err(e.into());
        }
        if let Some(Err(e)) = finished {
            return Err(e.into());
        }
        Err(RecorderError::Stopped { path: self.path.clone(), steps: done, reason })
    }

    /// Counts a rejected buffer.
    fn reject(&self, key: String) {
        *self.rejected.borrow_mut().entry(key).or_default() += 1;
    }

    fn answer(&self, phase: Phase, step: u64, iteration: u32, code: u32) -> Status {
        Status::answer(&self.plan, self.plan.vehicles as u32, phase, step, iteration, code)
    }

    /// Records every step; the writer is finished (taken) after the last one.
    fn record(&self, writer: &mut Option<LogWriter>, ports: &Ports) -> Result<LogSummary, Stop> {
        let n = self.plan.vehicles;
        let rounds = self.plan.consensus_steps;
        let waitset = port("waitset", WaitSetBuilder::new().create::<Svc>())?;
        let mut guards = Vec::with_capacity(2 * n);
        for v in &ports.vehicles {
            guards.push(port(&v.map_name, waitset.attach_notification(&v.map_listener))?);
            guards.push(port(&v.rec_name, waitset.attach_notification(&v.rec_listener))?);
        }
        let mut publishers: Vec<Option<u128>> = vec![None; n];
        let mut seen = vec![false; self.scenario.landmarks.len()];
        let patience = Duration::from_millis(2 * self.plan.deadlines.phase_ms);
        for (t, sim) in self.sim.steps.iter().enumerate().take(self.plan.steps) {
            let mut parts = StepParts::new(t as u64, n, rounds);
            let mut acked = 0;
            // the first step also waits for the team to start
            let startup = if t == 0 { Duration::from_millis(self.plan.deadlines.startup_ms) } else { Duration::ZERO };
            let mut deadline = Instant::now() + startup + patience;
            loop {
                self.drain(ports, &mut parts, &mut publishers)?;
                while acked < rounds && parts.round_complete(acked) {
                    ports.status.send(self.answer(Phase::Round, t as u64, acked as u32, CODE_OK))?;
                    acked += 1;
                    deadline = Instant::now() + patience;
                }
                if parts.complete() {
                    break;
                }
                let now = Instant::now();
                if now >= deadline {
                    return Err(Stop::Reason(format!("step {t}: {}", self.missing(&parts))));
                }
                let wake = inbox::wait_slice(&waitset, self.plan.deadlines.liveness().min(deadline - now))?;
                if wake == Wake::Terminated {
                    return Err(Stop::Reason("interrupted".into()));
                }
                if wake == Wake::Quiet {
                    self.check_liveness(ports, &publishers, t)?;
                }
            }
            for v in &sim.vehicles {
                for &k in &v.in_view {
                    if let Some(x) = seen.get_mut(k) {
                        *x = true;
                    }
                }
            }
            let rec = assemble(&parts, &self.scenario, sim, &seen).map_err(Stop::Reason)?;
            let w = writer.as_mut().ok_or_else(|| Stop::Reason("the log is closed".into()))?;
            w.write_step(&rec).map_err(Stop::Write)?;
            if t + 1 == self.plan.steps {
                drop(guards);
                let end = |w: &LogWriter| RunEnd {
                    steps: w.steps_written(),
                    complete: true,
                    reason: None,
                    rejected: self.rejected.borrow().clone(),
                };
                let summary = writer
                    .take()
                    .map(|w| {
                        let e = end(&w);
                        w.finish_with(&e)
                    })
                    .transpose()
                    .map_err(Stop::Write)?;
                let summary = summary.ok_or_else(|| Stop::Reason("the log is closed".into()))?;
                ports.status.send(self.answer(Phase::Correct, t as u64, 0, CODE_OK))?;
                return Ok(summary);
            }
            ports.status.send(self.answer(Phase::Correct, t as u64, 0, CODE_OK))?;
        }
        Err(Stop::Reason("the run has no steps".into()))
    }

    /// What step `parts` still waits for.
    fn missing(&self, parts: &StepParts) -> String {
        let ids = |f: &dyn Fn(usize) -> bool| (0..parts.records.len()).filter(|&i| f(i)).collect::<Vec<_>>();
        for (r, maps) in parts.maps.iter().enumerate() {
            let m = ids(&|i| maps[i].is_none());
            if !m.is_empty() {
                return format!("no round {r} map from vehicle(s) {m:?} (dropped?)");
            }
        }
        format!("no step record from vehicle(s) {:?} (dropped?)", ids(&|i| parts.records[i].is_none()))
    }

    fn check_liveness(&self, ports: &Ports, publishers: &[Option<u128>], t: usize) -> Result<(), Stop> {
        let mut names: Vec<String> = (0..self.plan.vehicles).map(agent_node_name).collect();
        names.push(SUPERVISOR_NODE.to_string());
        let live = node_liveness(&ports.cfg, &names)?;
        if live[self.plan.vehicles] != Some(true) {
            return Err(Stop::Reason(format!("the supervisor is gone (step {t})")));
        }
        for (i, l) in live.iter().take(self.plan.vehicles).enumerate() {
            // before its announcement a vehicle may still be starting
            let gone = if publishers[i].is_some() { *l != Some(true) } else { *l == Some(false) };
            if gone {
                return Err(Stop::Reason(format!("vehicle {i} died (step {t})")));
            }
        }
        Ok(())
    }

    /// Takes in everything that arrived: commands, maps and step records.
    fn drain(&self, ports: &Ports, parts: &mut StepParts, publishers: &mut [Option<u128>]) -> Result<(), Stop> {
        let t = parts.t;
        let (run_id, cap) = (self.plan.run_id, self.plan.limits.max_components);
        let stop = |s: String| Err(Stop::Reason(s));
        // samples first: the commands that led to a sample were sent before it, so they are
        // in when the commands are drained next
        for (i, v) in ports.vehicles.iter().enumerate() {
            port(&v.rec_name, v.rec_listener.try_wait(|_| {}))?;
            while let Some(s) = port(&v.rec_name, v.records.receive())? {
                let h = s.user_header();
                if h.flags & RECORD_HELLO != 0 {
                    match record_wire::validate(h, s.payload(), run_id, i as u32, 0, cap) {
                        Ok(()) => publishers[i] = Some(h.map_publisher),
                        Err(r) => self.reject(format!("record.{}", r.key())),
                    }
                    continue;
                }
                if let Err(r) = record_wire::validate(h, s.payload(), run_id, i as u32, t, cap) {
                    // never recorded; the vehicle's valid record is still awaited
                    self.reject(format!("record.{}", r.key()));
                    continue;
                }
                if h.flags & RECORD_OVER_CAPACITY != 0 {
                    return stop(format!(
                        "step {t}: vehicle {i}'s step does not fit a record (scan over {} measurements or map over {cap} components)",
                        record_wire::MAX_SCAN
                    ));
                }
                parts.records[i] = Some(record_wire::decode(h, s.payload()));
            }
            port(&v.map_name, v.map_listener.try_wait(|_| {}))?;
            while let Some(s) = port(&v.map_name, v.maps.receive())? {
                let h = s.user_header();
                let round = h.iteration as usize;
                let genuine = Some(s.origin().value()) == publishers[i];
                // the checks of `wire::validate`, in its order: contents, run, sender, round;
                // the vehicle's own final map is expected and not the round's
                let verdict = if let Err(r) = wire::validate_contents(h, s.payload(), cap, record_wire::RECORDED_FORMAT)
                {
                    Err(r)
                } else if h.run_id != run_id {
                    Err(wire::RejectReason::WrongRun)
                } else if !genuine || h.agent as usize != i {
                    Err(wire::RejectReason::SenderMismatch)
                } else if h.flags & FLAG_FINAL != 0 {
                    continue;
                } else if h.step != t || round >= parts.maps.len() {
                    Err(wire::RejectReason::WrongRound)
                } else if parts.maps[round][i].is_some() {
                    Err(wire::RejectReason::Duplicate)
                } else {
                    Ok(())
                };
                match verdict {
                    Ok(()) => parts.maps[round][i] = Some(wire::decode_map(h, s.payload())),
                    Err(r) => self.reject(format!("map.{}", r.key())),
                }
            }
        }
        for (i, (name, sub)) in ports.cmds.iter().enumerate() {
            while let Some(c) = port(name, sub.receive())? {
                let c = *c.payload();
                if c.version != PROTOCOL_VERSION || c.run_id != run_id {
                    continue;
                }
                let phase = Phase::from_u32(c.phase);
                if c.step > t && matches!(phase, Some(Phase::Topology | Phase::Round | Phase::Correct)) {
                    return stop(format!("the supervisor went on to step {} without the recorder", c.step));
                }
                let nw = c.neighbour_weights().map(|v| v.into_iter().map(|(j, w)| (j as usize, w)).collect());
                let (Some(nb), true) = (nw, c.step == t) else { continue };
                let w = Some((c.own_weight, nb));
                match phase {
                    Some(Phase::Topology) => parts.weights[i] = w,
                    Some(Phase::Round) if !same_weights(&parts.weights[i], &w) => {
                        return stop(format!("step {t}: vehicle {i}'s neighbours changed within the step (dropped?)"));
                    }
                    _ => {}
                }
            }
        }
        Ok(())
    }
}

fn same_weights(a: &Option<Weights>, b: &Option<Weights>) -> bool {
    match (a, b) {
        (Some((x, u)), Some((y, v))) => {
            x.to_bits() == y.to_bits()
                && u.len() == v.len()
                && u.iter().zip(v).all(|(p, q)| p.0 == q.0 && p.1.to_bits() == q.1.to_bits())
        }
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inprocess::{run_trial_observed, StepView};
    use crate::recording::view_record;
    use dmv_replay::compare_steps;

    fn scenario() -> Scenario {
        let mut s = dmv_scenarios::load("paper-sim").unwrap();
        s.steps = 4;
        s.comm_range = 1e6; // every vehicle linked from the first step: maps are fused
        s
    }

    /// The parts the recorder would receive for a step of the in-process team.
    fn parts_of(v: &StepView<'_>) -> StepParts {
        let n = v.team.vehicles().len();
        let w = v.team.weight_rule().weights(n, v.edges).unwrap();
        let mut p = StepParts::new(v.t, n, v.published.len());
        for i in 0..n {
            p.weights[i] = Some((w.own[i], w.neighbours[i].clone()));
            for (r, maps) in v.published.iter().enumerate() {
                p.maps[r][i] = Some(maps[i].clone());
            }
            let o = &v.outcomes[i];
            p.records[i] = Some(VehicleStep {
                control: v.controls[i],
                scan: v.scans[i].clone(),
                pose: o.report.pose,
                ess: o.report.ess,
                max_weight: o.report.max_weight,
                resampled: o.report.resampled,
                map: v.team.vehicles()[i].landmark_map(),
                local_ms: 1e3 * o.local_seconds,
                fusion_ms: 1e3 * o.fusion_seconds,
                components_sent: o.components_sent as u64,
            });
        }
        p
    }

    #[test]
    fn assembled_steps_equal_the_in_process_records() {
        let s = scenario();
        let sim = dmv_scenarios::simulate(&s, RECORDED_TRIAL);
        let mut seen = vec![false; s.landmarks.len()];
        let mut checked = 0;
        run_trial_observed(
            &s,
            RECORDED_TRIAL,
            2,
            None,
            Some(|v: &StepView<'_>| -> Result<(), String> {
                for veh in &v.sim.vehicles {
                    for &k in &veh.in_view {
                        seen[k] = true;
                    }
                }
                let parts = parts_of(v);
                let ours = assemble(&parts, &s, &sim.steps[v.t as usize], &seen)?;
                let theirs = view_record(v).map_err(|e| e.to_string())?;
                assert!(!ours.adjacency.edges.is_empty());
                assert_eq!(ours.adjacency, theirs.adjacency);
                assert_eq!(compare_steps(&theirs, &ours), None);
                // wall times are carried as measured
                assert_eq!(ours.metrics[1].local_ms, theirs.metrics[1].local_ms);
                checked += 1;
                Ok(())
            }),
        )
        .unwrap();
        assert_eq!(checked, 4);
    }

    #[test]
    fn hand_worked_metrics_and_inconsistent_parts() {
        let s = scenario();
        let sim = dmv_scenarios::simulate(&s, RECORDED_TRIAL);
        let st = &sim.steps[0];
        let n = s.vehicles.len();
        let mut p = StepParts::new(0, n, 1);
        for i in 0..n {
            p.weights[i] = Some((1.0, vec![]));
            p.maps[0][i] = Some(GmMap { components: vec![], delta: 1e-6, viewpoint: None });
            let truth = st.vehicles[i].true_pose;
            p.records[i] = Some(VehicleStep {
                control: st.vehicles[i].odometry,
                scan: vec![],
                pose: dmv_agent::Pose { x: truth.x + 3.0, y: truth.y - 4.0, theta: truth.theta },
                ess: 10.0,
                max_weight: 0.5,
                resampled: false,
                map: GmMap { components: vec![], delta: 1e-6, viewpoint: None },
                local_ms: 1.0,
                fusion_ms: 2.0,
                components_sent: 5,
            });
        }
        // a 0-1 link with Metropolis weights 1/2
        p.weights[0] = Some((0.5, vec![(1, 0.5)]));
        p.weights[1] = Some((0.5, vec![(0, 0.5)]));
        let seen = vec![true; s.landmarks.len()];
        let r = assemble(&p, &s, st, &seen).unwrap();
        assert_eq!(r.adjacency.edges, vec![(0, 1)]);
        assert_eq!(r.metrics[2].position_error, 5.0); // the 3-4-5 triangle
        assert_eq!(r.metrics[2].bytes_sent, 5 * 24); // six reals of 4 bytes per component
                                                     // an empty estimate against every landmark: the OSPA cutoff c
        assert_eq!(r.metrics[0].ospa, crate::inprocess::OSPA.cutoff_m);
        assert_eq!(r.truth.as_ref().unwrap().poses[3], st.vehicles[3].true_pose);
        p.weights[1] = Some((1.0, vec![]));
        assert!(assemble(&p, &s, st, &seen).unwrap_err().contains("vehicle 0 names 1 as a neighbour"));
        p.weights[1] = Some((0.5, vec![(0, 0.5)]));
        p.maps[0][3] = None;
        assert!(assemble(&p, &s, st, &seen).unwrap_err().contains("no round 0 map of vehicle 3"));
        assert!(!p.complete() && !p.round_complete(0));
    }

    #[test]
    fn weights_compare_by_bits() {
        let a = Some((0.5, vec![(1, 0.5)]));
        assert!(same_weights(&a, &a.clone()));
        assert!(!same_weights(&a, &Some((0.5, vec![(2, 0.5)]))));
        assert!(!same_weights(&Some((0.0, vec![])), &Some((-0.0, vec![]))));
        assert!(!same_weights(&None, &a));
    }
}
