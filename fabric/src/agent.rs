//! The process of one vehicle (`dmvslam agent --plan FILE --id I`): opens its services,
//! announces itself, then follows the supervisor's commands. Every wait blocks on an iceoryx2
//! listener or WaitSet with a deadline; whenever nothing arrives for `liveness_ms` it checks
//! (Node::list) that the supervisor, and in a round the neighbours still awaited, are alive.
//!
//! The estimator calls are exactly those of [`crate::estimator::run_reference`], in its order:
//! Round ⇒ `publish` (`publish_unheard` with no neighbour), then `fuse(w_ii, neighbours sorted
//! by id)`; Correct ⇒ `local_step(t)`; Finish ⇒ `estimate` (sent to the supervisor for the
//! report).
//!
//! With a centralised algorithm (C-EKF-SLAM(-KA)) the vehicle has no estimator of its own
//! ([`crate::estimator::ScanSource`]): Correct ⇒ it sends the step's odometry and scan to the
//! fusion centre ([`crate::centre`]) on its `scan/<i>` service, and the centre estimates.

use crate::codec::MapCodec;
use crate::estimator::{build, AgentEstimator};
use crate::inbox::{self, CommandWait, Wake};
use crate::plan::{Plan, PlanError};
use crate::record_wire::{RecordSender, StepData};
use crate::scan_wire::{ScanMessage, ScanReject};
use crate::services::*;
use crate::wire::{self, Expectation, RejectReason, WireFormat, WireMap};
use dmv_agent::GmMap;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

/// Why an agent process stopped before the end of the run.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    /// The plan file is missing or invalid.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The vehicle id is not in the team.
    #[error("vehicle id {id} is not in the team of {vehicles}")]
    BadId { id: usize, vehicles: usize },
    /// An iceoryx2 service or port failed.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// The supervisor node is dead or gone.
    #[error("the supervisor is gone (vehicle {id}, last step {step})")]
    SupervisorGone { id: usize, step: u64 },
    /// No command came within the command deadline.
    #[error("no command from the supervisor within {ms} ms (vehicle {id})")]
    CommandTimeout { id: usize, ms: u64 },
    /// The estimator has no inputs or step report to record (the plan records a stand-in).
    #[error("vehicle {id}: the estimator has nothing to record for step {step}")]
    NothingToRecord { id: usize, step: u64 },
    /// The estimator produced a map that cannot be sent.
    #[error("vehicle {id}: {source}")]
    Encode { id: usize, source: wire::EncodeError },
    /// The estimator could not be built.
    #[error(transparent)]
    Estimator(#[from] crate::estimator::EstimatorError),
    /// A termination signal arrived.
    #[error("terminated by a signal")]
    Terminated,
    /// A vehicle of a centralised algorithm has no inputs for a step it was told to send.
    #[error("vehicle {id}: no inputs for step {step}")]
    NoInputs { id: usize, step: u64 },
}

impl AgentError {
    fn waiting(id: usize, step: u64, e: CommandWait) -> Self {
        match e {
            CommandWait::SupervisorGone => Self::SupervisorGone { id, step },
            CommandWait::Timeout { ms } => Self::CommandTimeout { id, ms },
            CommandWait::Terminated => Self::Terminated,
            CommandWait::Service(e) => Self::Service(e),
        }
    }
}

/// A vehicle's scan publisher (centralised algorithms), with the bytes it sent so far.
struct ScanOut {
    name: String,
    publisher: ScanPublisher,
    notifier: iceoryx2::port::notifier::Notifier<Svc>,
    bytes: u64,
}

/// The subscription to one neighbour's map.
struct Link {
    name: String,
    subscriber: MapSubscriber,
    listener: Listener<Svc>,
}

struct Agent<'a> {
    id: usize,
    plan: &'a Plan,
    node: Node<Svc>,
    cfg: iceoryx2::config::Config,
    map_name: String,
    map_pub: MapPublisher,
    map_notifier: iceoryx2::port::notifier::Notifier<Svc>,
    cmds: Receiver<Command>,
    status: Sender<Status>,
    links: BTreeMap<usize, Link>,
    /// The links of this time step's neighbours.
    active: Vec<usize>,
    /// Map services of the neighbours met so far.
    services: BTreeMap<usize, (String, MapFactory, EventFactory)>,
    est: Box<dyn AgentEstimator>,
    /// The algorithm and kind of map of every buffer of the run.
    format: WireFormat,
    rejects: [u64; RejectReason::COUNT],
    step: u64,
    components_sent: u64,
    /// The record service when the run is recorded (`launch --record`).
    record: Option<RecordSender>,
    /// The scan service to the fusion centre (centralised algorithms).
    scan: Option<ScanOut>,
    /// This time step's counters and scores, reported with `Correct`.
    this_step: StepCounters,
}

/// What an agent measured of the current time step.
#[derive(Clone, Copy, Debug, Default)]
struct StepCounters {
    components_sent: u64,
    messages: u32,
    fusion: Duration,
    score: Option<crate::estimator::StepScore>,
}

/// Entry point of `dmvslam agent`.
pub fn run_agent(plan_path: &Path, id: usize) -> Result<(), AgentError> {
    let plan = Plan::read(plan_path)?;
    if id >= plan.vehicles {
        return Err(AgentError::BadId { id, vehicles: plan.vehicles });
    }
    let r = {
        let mut agent = Agent::open(&plan, id)?;
        let r = agent.run();
        if r.is_err() {
            // remove what a dead supervisor (or peer) left behind before we go
            agent.node.try_cleanup_dead_nodes();
        }
        r
    };
    if r.is_err() {
        // without a supervisor the last process out removes the run's management segment
        crate::preflight::remove_run_leftovers(plan.run_id);
    }
    r
}

impl<'a> Agent<'a> {
    fn open(plan: &'a Plan, id: usize) -> Result<Self, AgentError> {
        let cfg = plan.iceoryx_config();
        let node = create_node(&agent_node_name(id), &cfg)?;
        let (map_name, mf, mev) = map_service(&node, plan, id)?;
        let map_pub = map_publisher(&map_name, &mf, plan)?;
        let map_notifier = port(&map_name, mev.notifier_builder().create())?;
        let (cn, cf, cev) = cmd_service(&node, plan, id)?;
        let cmds = Receiver {
            subscriber: port(&cn, cf.subscriber_builder().create())?,
            listener: port(&cn, cev.listener_builder().create())?,
            name: cn,
        };
        let (sn, sf, sev) = status_service(&node, plan)?;
        let status = Sender {
            publisher: port(&sn, sf.publisher_builder().create())?,
            notifier: port(&sn, sev.notifier_builder().create())?,
            name: sn,
        };
        let record = if plan.record { Some(RecordSender::open(&node, plan, id)?) } else { None };
        let scan = if plan.is_centralised() {
            let (name, f, ev) = scan_service(&node, plan, id)?;
            let publisher = scan_publisher(&name, &f)?;
            let notifier = port(&name, ev.notifier_builder().create())?;
            Some(ScanOut { name, publisher, notifier, bytes: 0 })
        } else {
            None
        };
        Ok(Self {
            scan,
            id,
            plan,
            node,
            cfg,
            map_name,
            map_pub,
            map_notifier,
            cmds,
            status,
            links: BTreeMap::new(),
            services: BTreeMap::new(),
            active: Vec::new(),
            est: build(plan, id)?,
            format: plan.wire_format(),
            rejects: [0; RejectReason::COUNT],
            step: 0,
            components_sent: 0,
            this_step: StepCounters::default(),
            record,
        })
    }

    fn run(&mut self) -> Result<(), AgentError> {
        if let Some(r) = &self.record {
            r.hello(self.map_pub.id().value())?;
        }
        self.report(Phase::Ready, 0, 0, CODE_OK, 0, None)?;
        loop {
            let cmd = self.next_command()?;
            self.step = cmd.step;
            let Some(phase) = Phase::from_u32(cmd.phase) else {
                continue;
            };
            match phase {
                Phase::Ready => {}
                Phase::Topology => {
                    self.this_step = StepCounters::default();
                    self.relink(&cmd)?;
                    self.report(Phase::Topology, cmd.step, 0, CODE_OK, 0, None)?;
                }
                Phase::Round => {
                    let missing = match self.round(&cmd) {
                        Ok(m) => m,
                        Err(AgentError::Encode { .. }) => {
                            self.report(Phase::Round, cmd.step, cmd.iteration, CODE_ENCODE, 0, None)?;
                            continue;
                        }
                        Err(e) => return Err(e),
                    };
                    self.report(Phase::Round, cmd.step, cmd.iteration, CODE_OK, missing, None)?;
                }
                Phase::Correct if self.scan.is_some() => {
                    self.send_scan(cmd.step)?;
                    self.report(Phase::Correct, cmd.step, 0, CODE_OK, 0, None)?;
                }
                Phase::Correct => {
                    let start = Instant::now();
                    self.this_step.score = self.est.local_step(cmd.step as usize)?;
                    let local_seconds = start.elapsed().as_secs_f64();
                    self.send_record(cmd.step, local_seconds)?;
                    self.report(Phase::Correct, cmd.step, 0, CODE_OK, 0, None)?;
                }
                Phase::Finish => {
                    let map = self.est.estimate().map_err(|source| AgentError::Encode { id: self.id, source });
                    let sent = map.and_then(|m| self.publish(&m, cmd.step, 0, wire::FLAG_FINAL).map(|()| m));
                    let (code, map) = match sent {
                        Ok(m) => (CODE_OK, Some(m)),
                        Err(AgentError::Encode { .. }) => (CODE_ENCODE, None),
                        Err(e) => return Err(e),
                    };
                    self.report(Phase::Finish, cmd.step, 0, code, 0, map.as_ref())?;
                }
                Phase::Exit => return Ok(()),
            }
        }
    }

    /// Waits for the next valid command, checking the supervisor's liveness when idle.
    fn next_command(&mut self) -> Result<Command, AgentError> {
        inbox::next_command(&self.node, &self.cmds, self.plan).map_err(|e| AgentError::waiting(self.id, self.step, e))
    }

    fn check_supervisor(&self) -> Result<(), AgentError> {
        inbox::check_supervisor(&self.cfg).map_err(|e| AgentError::waiting(self.id, self.step, e))
    }

    /// Sends the odometry and scan (and labels) of step `step` to the fusion centre.
    fn send_scan(&mut self, step: u64) -> Result<(), AgentError> {
        let no_inputs = AgentError::NoInputs { id: self.id, step };
        let (control, zs) = self.est.inputs(step as usize).ok_or(no_inputs)?;
        let msg = ScanMessage {
            control,
            measurements: zs.to_vec(),
            labels: self.est.labels(step as usize).map(<[u64]>::to_vec),
        };
        let Some(out) = self.scan.as_mut() else { return Ok(()) };
        let n = &out.name;
        let mut sample = port(n, out.publisher.loan_slice_uninit(msg.measurements.len()))?;
        *sample.user_header_mut() = msg.header(self.plan.run_id, self.id as u32, step);
        let sample = sample.write_from_fn(|k| msg.wire(k));
        port(n, sample.send())?;
        port(n, out.notifier.notify())?;
        out.bytes += msg.wire_bytes();
        Ok(())
    }

    /// Makes exactly the neighbours named in a topology command the active links. Links are
    /// kept once made (creating a subscriber costs the publisher a new connection): a link that
    /// comes back is drained first. What it buffered while dormant is from past rounds; only
    /// what a well-formed map from the announced publisher cannot be is counted as rejected.
    fn relink(&mut self, cmd: &Command) -> Result<(), AgentError> {
        let want: Vec<usize> = cmd
            .neighbour_weights()
            .unwrap_or_default()
            .iter()
            .map(|&(j, _)| j as usize)
            .filter(|&j| j < self.plan.vehicles && j != self.id)
            .collect();
        for &j in &want {
            if let Some(l) = self.links.get(&j) {
                if !self.active.contains(&j) {
                    port(&l.name, l.listener.try_wait(|_| {}))?;
                    while let Some(s) = port(&l.name, l.subscriber.receive())? {
                        let verdict = if cmd.publisher_of(j as u32) != Some(s.origin().value()) {
                            Err(RejectReason::SenderMismatch)
                        } else {
                            let cap = self.plan.limits.max_components;
                            wire::validate_contents(s.user_header(), s.payload(), cap, self.format)
                        };
                        if let Err(r) = verdict {
                            self.rejects[r.index()] += 1;
                        }
                    }
                }
                continue;
            }
            // opening a service costs far more than a port: keep every service once opened
            if !self.services.contains_key(&j) {
                self.services.insert(j, map_service(&self.node, self.plan, j)?);
            }
            let (name, f, ev) = &self.services[&j];
            let subscriber =
                port(name, f.subscriber_builder().buffer_size(self.plan.limits.subscriber_buffer).create())?;
            let listener = port(name, ev.listener_builder().create())?;
            self.links.insert(j, Link { name: name.clone(), subscriber, listener });
        }
        self.active = want;
        Ok(())
    }

    fn publish(&mut self, map: &WireMap, step: u64, iteration: u32, flags: u32) -> Result<(), AgentError> {
        map.check_capacity(self.plan.limits.max_components)
            .map_err(|source| AgentError::Encode { id: self.id, source })?;
        let header = map.header(self.format.algorithm, self.plan.run_id, self.id as u32, step, iteration, flags);
        send_map(&self.map_name, &self.map_pub, &self.map_notifier, header, &map.components)?;
        Ok(())
    }

    /// One consensus round; returns the number of neighbour maps that did not arrive.
    fn round(&mut self, cmd: &Command) -> Result<u32, AgentError> {
        // Computing the broadcast estimate (Algorithm 2, steps 2 and 9) counts as fusion time,
        // as in the in-process team; a vehicle nobody hears this round publishes the empty
        // `unheard` map, as there.
        let nw = cmd.neighbour_weights().unwrap_or_default();
        let start = Instant::now();
        let map = if nw.is_empty() { self.est.publish_unheard() } else { self.est.publish() }
            .map_err(|source| AgentError::Encode { id: self.id, source })?;
        self.this_step.fusion += start.elapsed();
        self.publish(&map, cmd.step, cmd.iteration, 0)?;
        if !nw.is_empty() {
            self.components_sent += map.components.len() as u64;
            self.this_step.components_sent += map.components.len() as u64;
            self.this_step.messages += 1;
        }
        let nb_ids: Vec<u32> = nw.iter().map(|x| x.0).collect();
        let mut got: BTreeMap<u32, WireMap> = BTreeMap::new();
        let mut given_up: Vec<u32> = nw.iter().map(|x| x.0).filter(|j| !self.active.contains(&(*j as usize))).collect();
        let deadline = Instant::now() + Duration::from_millis(self.plan.deadlines.phase_ms);
        let waitset = port("waitset", WaitSetBuilder::new().create::<Svc>())?;
        let mut guards = Vec::with_capacity(self.active.len());
        for l in self.links.iter().filter(|(j, _)| self.active.contains(j)).map(|(_, l)| l) {
            guards.push(port(&l.name, waitset.attach_notification(&l.listener))?);
        }
        loop {
            for (&j, l) in self.links.iter().filter(|(j, _)| self.active.contains(j)) {
                port(&l.name, l.listener.try_wait(|_| {}))?;
                while let Some(s) = port(&l.name, l.subscriber.receive())? {
                    let exp = Expectation {
                        run_id: self.plan.run_id,
                        step: cmd.step,
                        iteration: cmd.iteration,
                        owner: j as u32,
                        neighbours: &nb_ids,
                        capacity: self.plan.limits.max_components,
                        format: self.format,
                    };
                    // a buffer that passes every check but comes from a publisher other than
                    // the one the neighbour announced is a forgery on its service
                    let verdict = wire::validate(s.user_header(), s.payload(), &exp).and_then(|()| {
                        if cmd.publisher_of(j as u32) != Some(s.origin().value()) {
                            return Err(RejectReason::SenderMismatch);
                        }
                        if got.contains_key(&(j as u32)) {
                            Err(RejectReason::Duplicate)
                        } else {
                            Ok(())
                        }
                    });
                    match verdict {
                        Ok(()) => {
                            got.insert(j as u32, WireMap::of_sample(s.user_header(), s.payload()));
                        }
                        Err(r) => self.rejects[r.index()] += 1,
                    }
                }
            }
            let outstanding: Vec<u32> =
                nb_ids.iter().copied().filter(|j| !got.contains_key(j) && !given_up.contains(j)).collect();
            if outstanding.is_empty() {
                break;
            }
            let now = Instant::now();
            if now >= deadline {
                given_up.extend(outstanding);
                break;
            }
            let slice = self.plan.deadlines.liveness().min(deadline - now);
            let wake = inbox::wait_slice(&waitset, slice)?;
            if wake == Wake::Terminated {
                return Err(AgentError::Terminated);
            }
            if wake == Wake::Quiet {
                self.check_supervisor()?;
                let names: Vec<String> = outstanding.iter().map(|&j| agent_node_name(j as usize)).collect();
                for (k, live) in node_liveness(&self.cfg, &names)?.into_iter().enumerate() {
                    if live != Some(true) {
                        given_up.push(outstanding[k]);
                    }
                }
            }
        }
        drop(guards);
        // A missing neighbour's weight stays with the vehicle, so the weights still sum to one.
        let mut own = cmd.own_weight;
        let mut fused: Vec<(f64, &WireMap)> = Vec::with_capacity(nw.len());
        for &(j, w) in &nw {
            match got.get(&j) {
                Some(m) => fused.push((w, m)),
                None => own += w,
            }
        }
        let start = Instant::now();
        self.est.fuse(own, &fused);
        self.this_step.fusion += start.elapsed();
        Ok((nw.len() - fused.len()) as u32)
    }

    /// The step record for the recorder (when the run is recorded), sent before the vehicle
    /// reports the correction done: the map estimate `D̂`, inputs, pose and weight summary.
    fn send_record(&mut self, step: u64, local_seconds: f64) -> Result<(), AgentError> {
        let Some(r) = &self.record else { return Ok(()) };
        let missing = AgentError::NothingToRecord { id: self.id, step };
        let (control, scan) = self.est.inputs(step as usize).ok_or(missing)?;
        let report = self.est.last_report().ok_or(AgentError::NothingToRecord { id: self.id, step })?;
        // only DMV-PHD-SLAM runs are recorded (`Plan::validate`): its maps are Gaussian mixtures
        let map = GmMap::decode(&self.est.estimate().map_err(|source| AgentError::Encode { id: self.id, source })?);
        let d = StepData {
            control,
            scan,
            report,
            map: &map,
            local_ms: 1e3 * local_seconds,
            fusion_ms: 1e3 * self.this_step.fusion.as_secs_f64(),
            components_sent: self.this_step.components_sent,
        };
        r.step(step, self.map_pub.id().value(), &d)?;
        Ok(())
    }

    /// Answers a command; `map` (length and digest) only with the final one, since a map
    /// estimate costs a reduction for some estimators. `Correct` carries the step's counters and
    /// scores, `Finish` the process's memory.
    fn report(
        &self,
        phase: Phase,
        step: u64,
        iteration: u32,
        code: u32,
        missing: u32,
        map: Option<&WireMap>,
    ) -> Result<(), AgentError> {
        let correct = phase == Phase::Correct;
        let score = self.this_step.score.filter(|_| correct);
        let memory = if phase == Phase::Finish { crate::memory::own_rss_kib() } else { (0, 0) };
        self.status.send(Status {
            version: PROTOCOL_VERSION,
            agent: self.id as u32,
            subject: self.id as u32,
            run_id: self.plan.run_id,
            step,
            phase: phase as u32,
            iteration,
            code,
            missing,
            rejects: self.rejects,
            pose: self.est.pose(),
            map_len: map.map_or(0, |m| m.components.len() as u64),
            digest: map.map_or(0, WireMap::digest),
            publisher: self.map_pub.id().value(),
            components_sent: self.components_sent,
            scored: u32::from(correct && score.is_some()),
            in_view: score.map_or(0, |s| s.in_view as u32),
            map_components: score.map_or(0, |s| s.map_components as u64),
            resampled: score.map_or(0, |s| u32::from(s.resampled)),
            step_messages: if correct { self.this_step.messages } else { 0 },
            position_error: score.map_or(0.0, |s| s.position_error),
            ospa: score.map_or(0.0, |s| s.ospa),
            local_ns: score.map_or(0, |s| (s.local_seconds * 1e9) as u64),
            fusion_ns: if correct { self.this_step.fusion.as_nanos() as u64 } else { 0 },
            step_components_sent: if correct { self.this_step.components_sent } else { 0 },
            vm_hwm_kib: memory.0,
            vm_rss_kib: memory.1,
            scan_publisher: self.scan.as_ref().map_or(0, |s| s.publisher.id().value()),
            scan_bytes: self.scan.as_ref().map_or(0, |s| s.bytes),
            scan_rejects: [0; ScanReject::COUNT],
        })?;
        Ok(())
    }
}
