//! The supervisor: creates the run's services, drives the phases of every time step (topology,
//! L consensus rounds, correction) and closes each with a barrier that has a deadline. Vehicles
//! found dead (Node::list) or silent past the deadline are dropped from the adjacency, and the
//! run goes on with the others; the report names each such vehicle and the step. A centralised
//! algorithm runs with a fusion centre process instead of consensus (`centre_link`).

use crate::algorithms::Algorithm;
use crate::codec::{final_landmarks, MapCodec};
use crate::inprocess::{summarise_scores, truth_sets, TrialScores, VehicleStepRecord};
use crate::launch_report::{AgentReport, Fault, MultiProcess, PhaseTiming, Report, Unscored};
use crate::memory::{own_rss_kib, shm_usage, MemoryReport, ShmUsage};
use crate::plan::Plan;
use crate::services::*;
use crate::topology::{consensus_weights, neighbours, restrict};
use crate::wire::{self, RejectReason, WireMap};
use dmv_agent::Pose;
use dmv_scenarios::{Scenario, SimRun};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

#[path = "supervisor_centre.rs"]
mod centre_link;
use centre_link::CentreLink;

/// Why the supervisor could not run the team.
#[derive(Debug, thiserror::Error)]
pub enum SupervisorError {
    /// An iceoryx2 service or port failed.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// Not every vehicle reported ready before the startup deadline.
    #[error("vehicles {missing:?} did not start within {ms} ms")]
    Startup { missing: Vec<usize>, ms: u64 },
    /// SIGINT or SIGTERM arrived; the agents were told to exit.
    #[error("interrupted")]
    Interrupted,
    /// Fewer than two vehicles are left: there is no team any more.
    #[error("only {alive} vehicle(s) left at step {step}")]
    TeamLost { alive: usize, step: usize },
    /// The fusion centre of a centralised algorithm died, failed or missed a deadline.
    #[error("the fusion centre (`dmvslam agent --centre`) was lost at step {step} ({phase}): {cause}; the centralised estimator cannot go on without it")]
    CentreLost { step: usize, phase: String, cause: String },
    /// A vehicle of a centralised algorithm was dropped: the centre cannot step without its inputs.
    #[error("vehicle {vehicle} dropped at step {step} ({cause}): {algorithm} is centralised, the fusion centre cannot step the team without its inputs")]
    CentralisedVehicleLost { vehicle: usize, step: usize, cause: String, algorithm: String },
    /// The fusion centre got no valid scan of a vehicle in a step (dead or late).
    #[error("the fusion centre got no valid scan of vehicle {vehicle} at step {step}: the centralised estimator cannot step the team without it")]
    CentreNoScan { vehicle: usize, step: usize },
}

/// Progress of a run, for the launcher's display.
#[derive(Debug, Clone)]
pub struct Progress {
    pub step: usize,
    pub steps: usize,
    pub alive: usize,
    /// Links up during the step (after dropping dead agents).
    pub links: usize,
    /// Position error of each vehicle's reported pose against the simulated truth (scenario
    /// runs; `None` for the stand-in or a dead agent).
    pub errors: Vec<Option<f64>>,
}

/// The supervisor of one run; `open` creates every service before the agents start.
pub struct Supervisor {
    plan: Plan,
    cfg: iceoryx2::config::Config,
    node: iceoryx2::node::Node<Svc>,
    cmds: Vec<Sender<Command>>,
    status: Receiver<Status>,
    maps: Vec<(String, MapFactory, MapSubscriber, EventFactory)>,
    alive: Vec<bool>,
    faults: Vec<Fault>,
    last: Vec<Option<Status>>,
    missing: Vec<u64>,
    started: Instant,
    /// The map publisher id each agent announced in its `Ready`.
    publishers: Vec<u128>,
    /// Process ids of the agents when they are children of this process.
    pids: Vec<Option<libc::pid_t>>,
    /// The scenario and its simulated trial (a scenario run): the truth of the report.
    world: Option<(Scenario, SimRun)>,
    /// Scores `[step][vehicle]` from the agents' `Correct` statuses, while the whole team answers.
    rows: Vec<Vec<VehicleStepRecord>>,
    /// Links of each scored step.
    links: Vec<usize>,
    /// False from the first step some vehicle did not score on.
    scoring: bool,
    /// Summed wall time and count of (time steps, rounds, corrections).
    timing: [(Duration, u32); 3],
    /// The run's shared memory sampled after `Finish`.
    shm: ShmUsage,
    recorder: RecorderLink,
    /// The fusion centre of a centralised algorithm.
    centre: Option<CentreLink>,
}

/// The recorder of a recorded run ([`crate::recorder`]): it answers on the status service with
/// agent id N, and each consensus round and each correction waits for its answer (it has copied
/// the round's maps; it has written and flushed the step), so it is never more than one round
/// behind and no buffer holds more than one round of it. A recorder that stops, fails or misses
/// a deadline is detached and the team goes on.
#[derive(Debug, Default)]
struct RecorderLink {
    attached: bool,
    /// Answers that arrived during a barrier.
    answers: Vec<Status>,
    /// Why the recorder was detached.
    detached: Option<String>,
}

impl Supervisor {
    pub fn open(plan: &Plan) -> Result<Self, SupervisorError> {
        let cfg = plan.iceoryx_config();
        let node = create_node(SUPERVISOR_NODE, &cfg)?;
        let mut cmds = Vec::new();
        let mut maps = Vec::new();
        for i in 0..plan.vehicles {
            let (n, f, ev) = cmd_service(&node, plan, i)?;
            cmds.push(Sender {
                publisher: port(&n, f.publisher_builder().create())?,
                notifier: port(&n, ev.notifier_builder().create())?,
                name: n,
            });
            let (mn, mf, mev) = map_service(&node, plan, i)?;
            let sub = port(&mn, mf.subscriber_builder().buffer_size(plan.limits.subscriber_buffer).create())?;
            maps.push((mn, mf, sub, mev));
        }
        let (sn, sf, sev) = status_service(&node, plan)?;
        let status = Receiver {
            subscriber: port(&sn, sf.subscriber_builder().buffer_size(status_buffer(plan)).create())?,
            listener: port(&sn, sev.listener_builder().create())?,
            name: sn,
        };
        let n = plan.vehicles;
        let centre = if plan.is_centralised() { Some(CentreLink::open(&node, plan)?) } else { None };
        let world = match &plan.estimator {
            crate::plan::EstimatorSpec::Scenario { scenario, trial, seed, steps, dataset, .. } => {
                crate::estimator::load_scenario_with(scenario, dataset.as_deref(), Some(*seed), Some(*steps), *trial)
                    .ok()
            }
            _ => None,
        };
        Ok(Self {
            scoring: world.is_some(),
            world,
            rows: Vec::new(),
            links: Vec::new(),
            timing: [(Duration::ZERO, 0); 3],
            shm: ShmUsage::default(),
            plan: plan.clone(),
            cfg,
            node,
            cmds,
            status,
            maps,
            alive: vec![true; n],
            faults: Vec::new(),
            last: vec![None; n],
            missing: vec![0; n],
            started: Instant::now(),
            pids: vec![None; n],
            publishers: vec![0; n],
            recorder: RecorderLink { attached: plan.record, ..RecorderLink::default() },
            centre,
        })
    }

    /// Records that vehicle `i` runs as child process `pid`, so an early exit (before its node
    /// exists, e.g. a failed start) is noticed without waiting for a deadline.
    pub fn set_child_pid(&mut self, i: usize, pid: u32) {
        self.pids[i] = libc::pid_t::try_from(pid).ok();
    }

    /// Has the child process of vehicle `i` exited? (`waitid` with `WNOWAIT`: it stays waitable.)
    fn child_exited(&self, i: usize) -> bool {
        self.pids[i].is_some_and(pid_exited)
    }

    fn alive_ids(&self) -> Vec<usize> {
        (0..self.plan.vehicles).filter(|&i| self.alive[i]).collect()
    }

    fn drop_vehicle(&mut self, i: usize, step: usize, phase: Phase, iteration: u32, cause: &str) {
        if self.alive[i] {
            self.alive[i] = false;
            self.faults.push(Fault { agent: i, step, phase: format!("{phase:?}"), iteration, cause: cause.into() });
        }
    }

    /// Waits until every live vehicle answered (phase, step, iteration), or dropped.
    fn barrier(&mut self, phase: Phase, step: usize, iteration: u32, budget: Duration) -> Result<(), SupervisorError> {
        let deadline = Instant::now() + budget;
        let mut pending: Vec<usize> = self.alive_ids();
        loop {
            while let Some(s) = self.status.try_next()? {
                if self.is_recorder(&s) {
                    self.recorder.answers.push(s);
                    continue;
                }
                if let Some(c) = self.centre.as_mut().filter(|c| c.owns(&s, &self.plan)) {
                    c.answers.push(s);
                    continue;
                }
                let i = s.agent as usize;
                if s.version != PROTOCOL_VERSION || s.run_id != self.plan.run_id || i >= self.plan.vehicles {
                    continue;
                }
                if s.phase == phase as u32 && s.step == step as u64 && s.iteration == iteration {
                    if let Some(k) = pending.iter().position(|&p| p == i) {
                        pending.swap_remove(k);
                        self.missing[i] += u64::from(s.missing);
                        if phase == Phase::Ready {
                            self.publishers[i] = s.publisher;
                            if let Some(c) = &mut self.centre {
                                c.scan_publishers[i] = s.scan_publisher;
                            }
                        }
                        self.last[i] = Some(s);
                        if s.code != CODE_OK {
                            let cause = if s.code == CODE_ENCODE { "map not encodable" } else { "agent failure" };
                            self.drop_vehicle(i, step, phase, iteration, cause);
                        }
                    }
                }
            }
            if pending.is_empty() {
                return Ok(());
            }
            let now = Instant::now();
            if now >= deadline {
                for i in pending {
                    self.drop_vehicle(i, step, phase, iteration, "no answer before the deadline");
                }
                return Ok(());
            }
            let slice = self.plan.deadlines.liveness().min(deadline - now);
            let woke = self.status.wait(slice);
            // iceoryx2 catches SIGINT/SIGTERM (a wait it interrupts fails); `Node::wait(0)`
            // reports them without sleeping
            if self.node.wait(Duration::ZERO).is_err() {
                return Err(SupervisorError::Interrupted);
            }
            let woke = woke?;
            if !woke {
                let names: Vec<String> = pending.iter().map(|&i| agent_node_name(i)).collect();
                let live = node_liveness(&self.cfg, &names)?;
                let mut died = false;
                for (k, l) in live.into_iter().enumerate() {
                    // before Ready a missing node is still starting; afterwards it is gone
                    let gone = if phase == Phase::Ready { l == Some(false) } else { l != Some(true) };
                    if gone || self.child_exited(pending[k]) {
                        self.drop_vehicle(pending[k], step, phase, iteration, "process died");
                        died = true;
                    }
                }
                if died {
                    pending.retain(|&i| self.alive[i]);
                    self.node.try_cleanup_dead_nodes();
                }
            }
        }
    }

    fn command_all(&mut self, phase: Phase, step: usize, iteration: u32) -> Result<(), SupervisorError> {
        let n = self.plan.vehicles;
        let edges = restrict(&self.plan.topology.edges(step, n), &self.alive);
        let w = consensus_weights(self.plan.weights, n, &edges);
        let centralised = self.centre.is_some();
        for i in self.alive_ids() {
            debug_assert_eq!(w[i].1.iter().map(|x| x.0).collect::<Vec<_>>(), neighbours(&edges, i));
            // the vehicles of a centralised algorithm fuse nothing: no neighbours
            let (own, nb) = if centralised { (1.0, &[][..]) } else { (w[i].0, &w[i].1[..]) };
            let c = Command::new(phase, self.plan.run_id, step as u64, iteration, own, nb)
                .with_publishers(&self.publishers);
            self.cmds[i].send(c)?;
        }
        Ok(())
    }

    fn phase(&mut self, phase: Phase, step: usize, iteration: u32) -> Result<(), SupervisorError> {
        self.command_all(phase, step, iteration)?;
        let budget = Duration::from_millis(self.plan.deadlines.phase_ms);
        self.barrier(phase, step, iteration, budget)?;
        if matches!(phase, Phase::Round | Phase::Correct) {
            self.await_recorder(phase, step, iteration)?;
        }
        let alive = self.alive.iter().filter(|a| **a).count();
        if alive < 2 {
            return Err(SupervisorError::TeamLost { alive, step });
        }
        Ok(())
    }

    /// Runs the whole team; `progress` is called after every time step.
    pub fn run(&mut self, progress: &mut dyn FnMut(Progress)) -> Result<Report, SupervisorError> {
        self.started = Instant::now();
        let startup = Duration::from_millis(self.plan.deadlines.startup_ms);
        self.barrier(Phase::Ready, 0, 0, startup)?;
        if !self.faults.is_empty() {
            let missing = self.faults.iter().map(|f| f.agent).collect();
            return Err(SupervisorError::Startup { missing, ms: self.plan.deadlines.startup_ms });
        }
        let centralised = self.centre.is_some();
        if centralised {
            self.centre_phase(Phase::Ready, 0)?;
        }
        let mut completed = 0;
        for t in 0..self.plan.steps {
            let step_start = Instant::now();
            let links;
            if centralised {
                // no consensus: the step is the centre's correction with every vehicle's scan
                links = restrict(&self.plan.topology.edges(t, self.plan.vehicles), &self.alive).len();
                let start = Instant::now();
                self.centre_phase(Phase::Correct, t)?;
                self.add_time(2, start);
            } else {
                self.phase(Phase::Topology, t, 0)?;
                links = restrict(&self.plan.topology.edges(t, self.plan.vehicles), &self.alive).len();
                for l in 0..self.plan.consensus_steps {
                    let start = Instant::now();
                    self.phase(Phase::Round, t, l as u32)?;
                    self.add_time(1, start);
                }
                let start = Instant::now();
                self.phase(Phase::Correct, t, 0)?;
                self.add_time(2, start);
            }
            self.add_time(0, step_start);
            completed = t + 1;
            self.score_step(t, links);
            let links = restrict(&self.plan.topology.edges(t, self.plan.vehicles), &self.alive).len();
            let errors = (0..self.plan.vehicles)
                .map(|i| {
                    let s = self.last[i].filter(|s| self.alive[i] && s.scored == 1 && s.step == t as u64)?;
                    Some(s.position_error)
                })
                .collect();
            progress(Progress {
                step: completed,
                steps: self.plan.steps,
                alive: self.alive_ids().len(),
                links,
                errors,
            });
        }
        let finals = if centralised {
            self.centre_phase(Phase::Finish, self.plan.steps)?;
            self.collect_final_maps()?;
            self.centre_final_maps()?
        } else {
            self.phase(Phase::Finish, self.plan.steps, 0)?;
            self.collect_final_maps()?
        };
        // every segment of the run exists now and the agents are still attached
        self.shm = shm_usage(self.plan.run_id);
        for i in self.alive_ids() {
            let c = Command::new(Phase::Exit, self.plan.run_id, self.plan.steps as u64, 0, 1.0, &[]);
            self.cmds[i].send(c)?;
        }
        if let Some(c) = &self.centre {
            c.exit(self.plan.run_id, self.plan.steps as u64);
        }
        Ok(self.report(completed, finals))
    }

    /// The final maps the vehicles published with `FLAG_FINAL`, checked like any other buffer.
    fn collect_final_maps(&mut self) -> Result<BTreeMap<usize, WireMap>, SupervisorError> {
        let mut out = BTreeMap::new();
        for (i, (name, _, sub, _)) in self.maps.iter().enumerate() {
            while let Some(s) = port(name, sub.receive())? {
                let h = s.user_header();
                if is_final_map(&self.plan, &s, self.publishers[i], i as u32) {
                    out.insert(i, WireMap::of_sample(h, s.payload()));
                }
            }
        }
        Ok(out)
    }

    fn add_time(&mut self, k: usize, since: Instant) {
        self.timing[k].0 += since.elapsed();
        self.timing[k].1 += 1;
    }

    /// Adds the scores of step `t` from the `Correct` statuses, while every vehicle has them.
    fn score_step(&mut self, t: usize, links: usize) {
        let Some((_, sim)) = &self.world else { return };
        let Some(st) = sim.steps.get(t) else { return };
        let row: Option<Vec<VehicleStepRecord>> = (0..self.plan.vehicles)
            .map(|i| {
                let s = self.last[i].filter(|s| {
                    self.alive[i] && s.scored == 1 && s.step == t as u64 && s.phase == Phase::Correct as u32
                })?;
                Some(VehicleStepRecord {
                    estimate: Pose::new(s.pose[0], s.pose[1], s.pose[2]),
                    truth: st.vehicles[i].true_pose,
                    scored: st.vehicles[i].has_truth,
                    position_error: s.position_error,
                    ospa: s.ospa,
                    local_seconds: s.local_ns as f64 * 1e-9,
                    fusion_seconds: s.fusion_ns as f64 * 1e-9,
                    components_sent: s.step_components_sent as usize,
                    messages_sent: s.step_messages as usize,
                    map_components: s.map_components as usize,
                    resampled: s.resampled != 0,
                    in_view: s.in_view as usize,
                })
            })
            .collect();
        match row {
            Some(r) if self.scoring => {
                self.rows.push(r);
                self.links.push(links);
            }
            _ => self.scoring = false,
        }
    }

    /// The run-shaped report of the scored steps (see [`Report::assemble`]).
    fn scores(&self, finals: &BTreeMap<usize, WireMap>) -> Result<(crate::report::Report, usize), Unscored> {
        let Some((s, sim)) = &self.world else {
            let (scenario, seed, steps) = match &self.plan.estimator {
                crate::plan::EstimatorSpec::StandIn { .. } => ("standin".to_string(), self.plan.seed, self.plan.steps),
                crate::plan::EstimatorSpec::Scenario { scenario, seed, steps, .. } => (scenario.clone(), *seed, *steps),
            };
            return Err(Unscored {
                scenario,
                seed,
                consensus_steps: self.plan.consensus_steps,
                consensus_weights: self.plan.weights,
                steps,
            });
        };
        let n = self.plan.vehicles;
        let thr = s.filter.extraction_threshold;
        let kind = self.plan.wire_format().kind;
        let final_maps: Vec<_> = (0..n)
            .map(|i| finals.get(&i).map(|m| final_landmarks(kind, m, thr, s.filter.extraction)).unwrap_or_default())
            .collect();
        let final_poses: Vec<Pose> = (0..n)
            .map(|i| {
                self.last[i].map_or_else(|| s.vehicles[i].initial_pose, |x| Pose::new(x.pose[0], x.pose[1], x.pose[2]))
            })
            .collect();
        let truth_final_poses: Vec<Pose> =
            sim.steps.last().map(|st| st.vehicles.iter().map(|v| v.true_pose).collect()).unwrap_or_default();
        let truth_final_map: Vec<_> =
            truth_sets(sim).last().map(|t| t.iter().map(|&i| sim.landmarks[i]).collect()).unwrap_or_default();
        let scores = TrialScores {
            trial: 0,
            steps: &self.rows,
            links: &self.links,
            final_maps: &final_maps,
            final_poses: &final_poses,
            truth_final_poses: &truth_final_poses,
            truth_final_map: &truth_final_map,
        };
        let mut report = summarise_scores(s, self.plan.consensus_steps, crate::launch_report::MODE, &[scores]);
        // the rule the supervisor applied (the plan's; the stand-in returned unscored above)
        report.consensus_weights = self.plan.weights;
        // named as `run --algorithm` names it (absent for DMV-PHD-SLAM), with its note
        let algorithm = self.plan.algorithm().filter(|a| *a != Algorithm::DmvPhdSlam);
        report.algorithm = algorithm.map(|a| a.name().to_string());
        if let Some(a) = algorithm.filter(|a| a.is_centralised()) {
            report.notes.push(format!("{a} is centralised: one estimator for the team, L does not apply"));
        }
        Ok((report, self.rows.len()))
    }

    fn report(&self, completed: usize, mut finals: BTreeMap<usize, WireMap>) -> Report {
        let scored = self.scores(&finals);
        let agents = (0..self.plan.vehicles)
            .map(|i| {
                let last = self.last[i];
                let rejected = RejectReason::ALL
                    .iter()
                    .map(|r| (r.key().to_string(), last.map_or(0, |s| s.rejects[r.index()])))
                    .collect();
                let map = finals.remove(&i);
                AgentReport {
                    id: i,
                    finished: self.alive[i],
                    rejected,
                    missing_maps: self.missing[i],
                    components_sent: last.map_or(0, |s| s.components_sent),
                    pose: last.filter(|_| self.alive[i]).map(|s| s.pose),
                    map_digest: map.as_ref().map(WireMap::digest),
                    final_map: map.as_ref().map(dmv_agent::GmMap::decode),
                    scan_bytes_sent: self.centre.as_ref().map(|_| last.map_or(0, |s| s.scan_bytes)),
                }
            })
            .collect::<Vec<_>>();
        let peaks: Vec<Option<u64>> = (0..self.plan.vehicles)
            .map(|i| {
                self.last[i]
                    .filter(|s| self.alive[i] && s.phase == Phase::Finish as u32 && s.vm_hwm_kib > 0)
                    .map(|s| s.vm_hwm_kib)
            })
            .collect();
        let mean_ms = |(d, k): (Duration, u32)| if k == 0 { 0.0 } else { d.as_secs_f64() * 1e3 / f64::from(k) };
        let sent: u64 = agents.iter().filter_map(|a| a.scan_bytes_sent).sum();
        let centre = self.centre.as_ref().map(|c| c.report(sent, self.plan.vehicles, completed));
        let mp = MultiProcess {
            centre,
            run_id: format!("{:016x}", self.plan.run_id),
            team_size: self.plan.vehicles,
            completed_steps: completed,
            faults: self.faults.clone(),
            agents,
            elapsed_ms: self.started.elapsed().as_secs_f64() * 1e3,
            timing: PhaseTiming {
                step_ms: mean_ms(self.timing[0]),
                round_ms: mean_ms(self.timing[1]),
                correct_ms: mean_ms(self.timing[2]),
            },
            memory: MemoryReport {
                max_agent_peak_rss_kib: peaks.iter().flatten().copied().max(),
                agent_peak_rss_kib: peaks,
                supervisor_peak_rss_kib: own_rss_kib().0,
                shm: self.shm.clone(),
            },
        };
        Report::assemble(scored, mp)
    }

    fn is_recorder(&self, s: &Status) -> bool {
        self.recorder.attached
            && s.agent as usize == self.plan.vehicles
            && s.version == PROTOCOL_VERSION
            && s.run_id == self.plan.run_id
    }

    fn detach_recorder(&mut self, why: String) {
        self.recorder.attached = false;
        self.recorder.answers.clear();
        self.recorder.detached = Some(why);
    }

    /// Why the recorder was detached before the end, if it was.
    #[must_use]
    pub fn recorder_detached(&self) -> Option<&str> {
        self.recorder.detached.as_deref()
    }

    /// Waits until the recorder answered (phase, step, iteration), stopped, or missed the
    /// deadline (then it is detached). The agents have answered the phase already.
    fn await_recorder(&mut self, phase: Phase, step: usize, iteration: u32) -> Result<(), SupervisorError> {
        let deadline = Instant::now() + Duration::from_millis(self.plan.deadlines.phase_ms);
        while self.recorder.attached {
            let mut done = false;
            for a in std::mem::take(&mut self.recorder.answers) {
                if a.code != CODE_OK {
                    self.detach_recorder(format!("the recorder stopped after {} step(s)", a.step));
                    return Ok(());
                }
                done |= a.phase == phase as u32 && a.step == step as u64 && a.iteration == iteration;
            }
            if done {
                return Ok(());
            }
            // the agents' answers to this phase are in; anything else here is stray
            while let Some(s) = self.status.try_next()? {
                if self.is_recorder(&s) {
                    self.recorder.answers.push(s);
                }
            }
            if !self.recorder.answers.is_empty() {
                continue;
            }
            let now = Instant::now();
            if now >= deadline {
                self.detach_recorder(format!("no answer from the recorder at step {step} before the deadline"));
                return Ok(());
            }
            let woke = self.status.wait(self.plan.deadlines.liveness().min(deadline - now));
            if self.node.wait(Duration::ZERO).is_err() {
                return Err(SupervisorError::Interrupted);
            }
            if !woke? && node_liveness(&self.cfg, &[RECORDER_NODE.to_string()])?[0] != Some(true) {
                self.detach_recorder(format!("the recorder is gone (step {step})"));
            }
        }
        Ok(())
    }

    /// Tells every live agent (and the fusion centre) to exit (best effort, after a failure or
    /// an interrupt).
    pub fn abort(&mut self) {
        for i in self.alive_ids() {
            let c = Command::new(Phase::Exit, self.plan.run_id, 0, 0, 1.0, &[]);
            let _ = self.cmds[i].send(c);
        }
        if let Some(c) = &self.centre {
            c.exit(self.plan.run_id, 0);
        }
    }

    /// Removes what dead nodes of this run left behind.
    pub fn cleanup_dead(&self) {
        self.node.try_cleanup_dead_nodes();
    }
}

/// Has child process `pid` exited? (`waitid` with `WNOWAIT`: it stays waitable.)
fn pid_exited(pid: libc::pid_t) -> bool {
    // SAFETY: waitid on our own child with an out-parameter we own; WNOWAIT reaps nothing.
    unsafe {
        let mut info: libc::siginfo_t = std::mem::zeroed();
        libc::waitid(libc::P_PID, pid as libc::id_t, &mut info, libc::WEXITED | libc::WNOHANG | libc::WNOWAIT) == 0
            && info.si_pid() != 0
    }
}

/// Whether a map sample is the final map of `agent`, sent by the publisher it announced
/// (`publisher`) in this run, with valid contents: the one test of every final map (the
/// vehicles', and the fusion centre's team map).
pub(crate) fn is_final_map(plan: &Plan, s: &MapSample, publisher: u128, agent: u32) -> bool {
    let h = s.user_header();
    h.flags & wire::FLAG_FINAL != 0
        && s.origin().value() == publisher
        && h.agent == agent
        && h.run_id == plan.run_id
        && wire::validate_contents(h, s.payload(), plan.limits.max_components, plan.wire_format()).is_ok()
}
