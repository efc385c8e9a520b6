//! The fusion centre of a centralised algorithm (`dmvslam agent --plan FILE --centre`, started by
//! `launch --algorithm c-ekf-slam(-ka)` beside one agent process per vehicle).
//!
//! The vehicles hold their own inputs only ([`crate::estimator::ScanSource`]); in each `Correct`
//! phase every vehicle sends the step's odometry and scan on its `scan/<i>` service
//! ([`crate::scan_wire`]) and the supervisor tells the centre, in its own `Correct` command, which
//! vehicles are alive and which scan publisher each announced. The centre waits (WaitSet on the
//! scan listeners, with the phase deadline) until it has one valid scan of every vehicle, counts
//! and drops every other buffer by reason, then runs the one estimator of the team over the scans
//! in vehicle-id order: the [`CentralEkfSlam`] `run --algorithm` builds
//! ([`crate::algorithms::central_ekf`]), stepped and scored exactly as
//! [`crate::algorithms::score_trial`] does, so the report equals `run`'s bit for bit. It answers
//! with one status per vehicle (its pose and scores; the centre's wall time is every vehicle's
//! local time, as the paper attributes C-EKF-SLAM's time to local SLAM), and at `Finish` sends the
//! team map on `map/centre`, which every vehicle reports as its map, as `run` does.
//!
//! The centre loads the scenario for the simulated truth it scores against and for the initial
//! poses; it never reads a vehicle's inputs from it. A vehicle whose scan does not come (dead, or
//! silent past the deadline) cannot be stepped: the centre answers `CODE_NO_SCAN` naming it and
//! the supervisor stops the run with an error that names the vehicle.

use crate::algorithms::{central_ekf, check_runnable};
use crate::codec::MapCodec;
use crate::estimator::{load_scenario_with, EstimatorError};
use crate::inbox::{self, CommandWait, Wake};
use crate::inprocess::{step_record, truth_sets, Scoring};
use crate::plan::{EstimatorSpec, Plan, PlanError};
use crate::scan_wire::{check_scan, ScanExpectation, ScanMessage, ScanReject};
use crate::services::*;
use crate::wire::{self, EncodeError};
use dmv_agent::baselines::config::Association;
use dmv_agent::baselines::ekf_slam::CentralEkfSlam;
use dmv_agent::baselines::estimator::TeamEstimator;
use dmv_agent::baselines::{BaselineError, Scan};
use dmv_scenarios::SimRun;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use nalgebra::Vector2;
use std::path::Path;
use std::time::{Duration, Instant};

/// Why the fusion centre stopped before the end of the run.
#[derive(Debug, thiserror::Error)]
pub enum CentreError {
    /// The plan file is missing or invalid.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The plan's algorithm is not a centralised one (nothing for a centre to do).
    #[error("the plan runs {0}: a fusion centre serves centralised algorithms only (c-ekf-slam, c-ekf-slam-ka)")]
    NotCentralised(String),
    /// An iceoryx2 service or port failed.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// The supervisor is gone, silent past the command deadline, or a signal arrived.
    #[error("fusion centre, step {step}: {source}")]
    Waiting { step: u64, source: CommandWait },
    /// The estimator could not be built.
    #[error(transparent)]
    Estimator(#[from] EstimatorError),
    /// The estimator rejected the step's scans.
    #[error("fusion centre, step {step}: {source}")]
    Step { step: u64, source: BaselineError },
    /// A step beyond the scenario's.
    #[error("fusion centre: the scenario has no step {0}")]
    NoStep(u64),
}

/// The scan subscription to one vehicle.
struct ScanIn {
    name: String,
    subscriber: ScanSubscriber,
    listener: Listener<Svc>,
}

struct Centre<'a> {
    plan: &'a Plan,
    id: u32,
    node: Node<Svc>,
    cfg: iceoryx2::config::Config,
    cmds: Receiver<Command>,
    status: Sender<Status>,
    scans: Vec<ScanIn>,
    map_name: String,
    map_pub: MapPublisher,
    map_notifier: iceoryx2::port::notifier::Notifier<Svc>,
    team: CentralEkfSlam,
    /// The trial: its truth (never its inputs) and the scoring rules of the scenario.
    sim: SimRun,
    truths: Vec<Vec<usize>>,
    rules: Scoring,
    labelled: bool,
    rejects: [u64; ScanReject::COUNT],
    /// Bytes of the scans accepted so far.
    bytes: u64,
}

/// Entry point of `dmvslam agent --centre`.
///
/// # Errors
/// [`CentreError`] when the plan is not a centralised one, a service fails, the supervisor goes,
/// or the estimator rejects a step.
pub fn run_centre(plan_path: &Path) -> Result<(), CentreError> {
    let plan = Plan::read(plan_path)?;
    let r = {
        let mut c = Centre::open(&plan)?;
        let r = c.run();
        if r.is_err() {
            c.node.try_cleanup_dead_nodes();
        }
        r
    };
    if r.is_err() {
        crate::preflight::remove_run_leftovers(plan.run_id);
    }
    r
}

impl<'a> Centre<'a> {
    fn open(plan: &'a Plan) -> Result<Self, CentreError> {
        let EstimatorSpec::Scenario { scenario, trial, seed, steps, dataset, algorithm } = &plan.estimator else {
            return Err(CentreError::NotCentralised("the stand-in".into()));
        };
        if !algorithm.is_centralised() {
            return Err(CentreError::NotCentralised(algorithm.name().into()));
        }
        let (s, sim) = load_scenario_with(scenario, dataset.as_deref(), Some(*seed), Some(*steps), *trial)?;
        check_runnable(*algorithm, &s, &sim).map_err(EstimatorError::from)?;
        let association = if algorithm.known_association() { Association::Known } else { Association::Unknown };
        let cfg = plan.iceoryx_config();
        let node = create_node(CENTRE_NODE, &cfg)?;
        let (cn, cf, cev) = centre_cmd_service(&node, plan)?;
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
        let mut scans = Vec::with_capacity(plan.vehicles);
        for i in 0..plan.vehicles {
            let (name, f, ev) = scan_service(&node, plan, i)?;
            let subscriber = port(&name, f.subscriber_builder().buffer_size(SCAN_BUFFER).create())?;
            let listener = port(&name, ev.listener_builder().create())?;
            scans.push(ScanIn { name, subscriber, listener });
        }
        let (map_name, mf, mev) = centre_map_service(&node, plan)?;
        let map_pub = map_publisher(&map_name, &mf, plan)?;
        let map_notifier = port(&map_name, mev.notifier_builder().create())?;
        Ok(Self {
            id: centre_agent_id(plan),
            plan,
            node,
            cfg,
            cmds,
            status,
            scans,
            map_name,
            map_pub,
            map_notifier,
            team: central_ekf(&s, association),
            truths: truth_sets(&sim),
            sim,
            rules: Scoring::of(&s),
            labelled: algorithm.known_association(),
            rejects: [0; ScanReject::COUNT],
            bytes: 0,
        })
    }

    fn run(&mut self) -> Result<(), CentreError> {
        self.status.send(self.answer(Phase::Ready, 0, CODE_OK))?;
        let mut step = 0;
        loop {
            let cmd = inbox::next_command(&self.node, &self.cmds, self.plan)
                .map_err(|source| CentreError::Waiting { step, source })?;
            step = cmd.step;
            match Phase::from_u32(cmd.phase) {
                Some(Phase::Correct) => self.correct(&cmd)?,
                Some(Phase::Finish) => self.finish(&cmd)?,
                Some(Phase::Exit) => return Ok(()),
                // no consensus: topology and rounds are not the centre's
                _ => {}
            }
        }
    }

    /// The centre's status with its counters (`subject`: itself).
    fn answer(&self, phase: Phase, step: u64, code: u32) -> Status {
        Status {
            publisher: self.map_pub.id().value(),
            scan_bytes: self.bytes,
            scan_rejects: self.rejects,
            ..Status::answer(self.plan, self.id, phase, step, 0, code)
        }
    }

    /// One step: every vehicle's scan, then the team's step, then one status per vehicle.
    fn correct(&mut self, cmd: &Command) -> Result<(), CentreError> {
        let t = cmd.step;
        let scans = match self.collect(cmd)? {
            Ok(s) => s,
            Err(vehicle) => {
                let s = Status { subject: vehicle, missing: 1, ..self.answer(Phase::Correct, t, CODE_NO_SCAN) };
                self.status.send(s)?;
                return Ok(());
            }
        };
        let fail = |source| CentreError::Step { step: t, source };
        let controls: Vec<_> = scans.iter().map(|m| m.control).collect();
        let zs: Vec<Scan<'_>> = scans.iter().map(ScanMessage::scan).collect::<Result<_, _>>().map_err(fail)?;
        let out = TeamEstimator::step(&mut self.team, &controls, &zs, &[]).map_err(fail)?;
        let st = self.sim.steps.get(t as usize).ok_or(CentreError::NoStep(t))?;
        let truth: Vec<Vector2<f64>> = self
            .truths
            .get(t as usize)
            .map(|ix| ix.iter().map(|&i| self.sim.landmarks[i]).collect())
            .unwrap_or_default();
        // one map for the whole team, the one every vehicle is scored with (as in `run`)
        let landmarks = TeamEstimator::landmarks(&self.team, 0);
        for (i, (o, vs)) in out.iter().zip(&st.vehicles).enumerate() {
            let r = step_record(self.rules, self.plan.consensus_steps, o, &landmarks, vs, &truth);
            self.status.send(Status {
                subject: i as u32,
                pose: [r.estimate.x, r.estimate.y, r.estimate.theta],
                scored: 1,
                in_view: r.in_view as u32,
                map_components: r.map_components as u64,
                resampled: u32::from(r.resampled),
                step_messages: r.messages_sent as u32,
                position_error: r.position_error,
                ospa: r.ospa,
                local_ns: (r.local_seconds * 1e9) as u64,
                fusion_ns: (r.fusion_seconds * 1e9) as u64,
                step_components_sent: r.components_sent as u64,
                ..self.answer(Phase::Correct, t, CODE_OK)
            })?;
        }
        Ok(())
    }

    /// Waits for one valid scan of every vehicle for step `cmd.step`, in vehicle-id order;
    /// `Err(vehicle)` when one is not named in the command (dead), dies, or misses the deadline.
    fn collect(&mut self, cmd: &Command) -> Result<Result<Vec<ScanMessage>, u32>, CentreError> {
        let n = self.plan.vehicles;
        let named: Vec<u32> = cmd.neighbour_weights().unwrap_or_default().iter().map(|x| x.0).collect();
        if let Some(v) = (0..n as u32).find(|v| !named.contains(v)) {
            return Ok(Err(v));
        }
        let mut got: Vec<Option<ScanMessage>> = vec![None; n];
        let deadline = Instant::now() + Duration::from_millis(self.plan.deadlines.phase_ms);
        let waitset = port("waitset", WaitSetBuilder::new().create::<Svc>())?;
        let mut guards = Vec::with_capacity(n);
        for s in &self.scans {
            guards.push(port(&s.name, waitset.attach_notification(&s.listener))?);
        }
        loop {
            let e = ScanExpectation { run_id: self.plan.run_id, step: cmd.step, vehicle: 0, labelled: self.labelled };
            drain(&self.scans, &e, cmd, &mut got, &mut self.rejects, &mut self.bytes)?;
            let Some(first) = got.iter().position(Option::is_none) else { break };
            let now = Instant::now();
            if now >= deadline {
                return Ok(Err(first as u32));
            }
            let slice = self.plan.deadlines.liveness().min(deadline - now);
            let wake = inbox::wait_slice(&waitset, slice)?;
            if wake == Wake::Terminated {
                return Err(CentreError::Waiting { step: cmd.step, source: CommandWait::Terminated });
            }
            if wake == Wake::Quiet {
                inbox::check_supervisor(&self.cfg).map_err(|source| CentreError::Waiting { step: cmd.step, source })?;
                let outstanding: Vec<usize> = (0..n).filter(|&j| got[j].is_none()).collect();
                let names: Vec<String> = outstanding.iter().map(|&j| agent_node_name(j)).collect();
                let live = node_liveness(&self.cfg, &names)?;
                if let Some(k) = live.iter().position(|l| *l != Some(true)) {
                    return Ok(Err(outstanding[k] as u32));
                }
            }
        }
        drop(guards);
        Ok(Ok(got.into_iter().flatten().collect()))
    }

    /// Sends the team map (labelled landmarks, as the FastSLAM baselines send theirs) and reports.
    fn finish(&mut self, cmd: &Command) -> Result<(), CentreError> {
        let sent = self.team.map_estimate().encode().and_then(|m| {
            m.check_capacity(self.plan.limits.max_components)?;
            Ok(m)
        });
        let map: wire::WireMap = match sent {
            Ok(m) => m,
            Err::<_, EncodeError>(_) => {
                self.status.send(self.answer(Phase::Finish, cmd.step, CODE_ENCODE))?;
                return Ok(());
            }
        };
        let format = self.plan.wire_format();
        let header = map.header(format.algorithm, self.plan.run_id, self.id, cmd.step, 0, wire::FLAG_FINAL);
        send_map(&self.map_name, &self.map_pub, &self.map_notifier, header, &map.components)?;
        let memory = crate::memory::own_rss_kib();
        self.status.send(Status {
            map_len: map.components.len() as u64,
            digest: map.digest(),
            vm_hwm_kib: memory.0,
            vm_rss_kib: memory.1,
            ..self.answer(Phase::Finish, cmd.step, CODE_OK)
        })?;
        Ok(())
    }
}

/// Takes every buffer waiting on the scan services: the first valid scan of each vehicle for the
/// step (`e`, any vehicle) is kept in `got`, everything else is counted by reason and dropped;
/// `bytes` adds up the accepted scans.
fn drain(
    scans: &[ScanIn],
    e: &ScanExpectation,
    cmd: &Command,
    got: &mut [Option<ScanMessage>],
    rejects: &mut [u64; ScanReject::COUNT],
    bytes: &mut u64,
) -> Result<(), CentreError> {
    for (j, s) in scans.iter().enumerate() {
        port(&s.name, s.listener.try_wait(|_| {}))?;
        while let Some(sample) = port(&s.name, s.subscriber.receive())? {
            let e = ScanExpectation { vehicle: j as u32, ..*e };
            let (h, zs) = (sample.user_header(), sample.payload());
            match check_scan(h, zs, &e, sample.origin().value(), cmd.publisher_of(j as u32), got[j].is_some()) {
                Ok(()) => {
                    *bytes += crate::scan_wire::scan_bytes(zs.len());
                    got[j] = Some(ScanMessage::of_sample(h, zs));
                }
                Err(r) => rejects[r.index()] += 1,
            }
        }
    }
    Ok(())
}
