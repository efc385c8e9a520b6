//! The supervisor's side of a centralised algorithm ([`crate::centre`]): one fusion centre
//! process beside the vehicles. Each time step is one `Correct` phase: the vehicles send their
//! scans and answer; the centre, commanded with the live vehicles and the scan publisher each
//! announced, answers once per vehicle with its pose and scores, which take the place of the
//! vehicle's own (it has none). `Finish` brings the team map, every vehicle's map in the report.
//!
//! Faults: the centre has every vehicle's inputs or it cannot step, so a vehicle dropped (dead,
//! silent, failed) stops the run with [`SupervisorError::CentralisedVehicleLost`] naming it; a
//! centre that dies, fails or misses a deadline stops it with [`SupervisorError::CentreLost`].

use super::{pid_exited, Supervisor, SupervisorError};
use crate::launch_report::CentreReport;
use crate::plan::Plan;
use crate::scan_wire::ScanReject;
use crate::services::*;
use crate::wire::WireMap;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// The fusion centre as the supervisor sees it.
pub(super) struct CentreLink {
    id: u32,
    cmd: Sender<Command>,
    map_name: String,
    map_sub: MapSubscriber,
    pid: Option<libc::pid_t>,
    /// The centre's map publisher, from its `Ready`.
    publisher: u128,
    /// Each vehicle's scan publisher, from its `Ready`.
    pub(super) scan_publishers: Vec<u128>,
    /// Answers that arrived during the vehicles' barrier.
    pub(super) answers: Vec<Status>,
    /// The centre's last status about itself (counters, memory at `Finish`).
    last: Option<Status>,
    /// Each vehicle's pose as the centre last reported it (the vehicles have none of their own).
    poses: Vec<Option<[f64; 3]>>,
    finished: bool,
}

impl CentreLink {
    pub(super) fn open(node: &iceoryx2::node::Node<Svc>, plan: &Plan) -> Result<Self, ServiceError> {
        let (n, f, ev) = centre_cmd_service(node, plan)?;
        let cmd = Sender {
            publisher: port(&n, f.publisher_builder().create())?,
            notifier: port(&n, ev.notifier_builder().create())?,
            name: n,
        };
        let (map_name, mf, _) = centre_map_service(node, plan)?;
        let map_sub = port(&map_name, mf.subscriber_builder().buffer_size(plan.limits.subscriber_buffer).create())?;
        Ok(Self {
            id: centre_agent_id(plan),
            cmd,
            map_name,
            map_sub,
            pid: None,
            publisher: 0,
            scan_publishers: vec![0; plan.vehicles],
            answers: Vec::new(),
            last: None,
            poses: vec![None; plan.vehicles],
            finished: false,
        })
    }

    /// Is `s` the centre's (of this run, in this protocol)?
    pub(super) fn owns(&self, s: &Status, plan: &Plan) -> bool {
        s.agent == self.id && s.version == PROTOCOL_VERSION && s.run_id == plan.run_id
    }

    pub(super) fn set_pid(&mut self, pid: u32) {
        self.pid = libc::pid_t::try_from(pid).ok();
    }

    /// Tells the centre to exit (best effort).
    pub(super) fn exit(&self, run_id: u64, step: u64) {
        let _ = self.cmd.send(Command::new(Phase::Exit, run_id, step, 0, 1.0, &[]));
    }

    /// What the report says of the centre; `sent` is the scan bytes the vehicles sent.
    pub(super) fn report(&self, sent: u64, vehicles: usize, steps: usize) -> CentreReport {
        let last = self.last;
        CentreReport {
            finished: self.finished,
            rejected: ScanReject::ALL
                .iter()
                .map(|r| (r.key().to_string(), last.map_or(0, |s| s.scan_rejects[r.index()])))
                .collect(),
            scan_bytes_received: last.map_or(0, |s| s.scan_bytes),
            scan_bytes_sent: sent,
            scan_bytes_per_vehicle_step: if vehicles * steps == 0 {
                0.0
            } else {
                sent as f64 / (vehicles * steps) as f64
            },
            peak_rss_kib: last.filter(|s| s.vm_hwm_kib > 0).map(|s| s.vm_hwm_kib),
        }
    }
}

impl Supervisor {
    fn centre(&mut self) -> &mut CentreLink {
        self.centre.as_mut().expect("a centralised run has a centre link")
    }

    /// Records that the fusion centre runs as child process `pid`.
    pub fn set_centre_pid(&mut self, pid: u32) {
        if let Some(c) = &mut self.centre {
            c.set_pid(pid);
        }
    }

    /// One phase of a centralised run (`Ready` after the vehicles' barrier; `Correct`, `Finish`):
    /// the vehicles and the centre are commanded at once, the vehicles' barrier closes first.
    pub(super) fn centre_phase(&mut self, phase: Phase, step: usize) -> Result<(), SupervisorError> {
        if phase != Phase::Ready {
            self.command_all(phase, step, 0)?;
            let live: Vec<(usize, f64)> = self.alive_ids().into_iter().map(|i| (i, 0.0)).collect();
            let run_id = self.plan.run_id;
            let c = self.centre();
            let cmd = Command::new(phase, run_id, step as u64, 0, 1.0, &live).with_publishers(&c.scan_publishers);
            c.cmd.send(cmd)?;
            self.barrier(phase, step, 0, Duration::from_millis(self.plan.deadlines.phase_ms))?;
        }
        if let Some(f) = self.faults.first() {
            let algorithm = self.plan.algorithm().map_or_else(String::new, |a| a.name().to_string());
            return Err(SupervisorError::CentralisedVehicleLost {
                vehicle: f.agent,
                step: f.step,
                cause: f.cause.clone(),
                algorithm,
            });
        }
        let answers = self.await_centre(phase, step)?;
        match phase {
            Phase::Ready => self.centre().publisher = answers[0].publisher,
            Phase::Finish => self.centre().finished = true,
            _ => {}
        }
        if phase == Phase::Finish {
            // the vehicles' `Finish` answers carry their memory, the centre has their poses
            for i in 0..self.plan.vehicles {
                if let (Some(s), Some(p)) = (self.last[i].as_mut(), self.centre.as_ref().and_then(|c| c.poses[i])) {
                    s.pose = p;
                }
            }
        }
        if phase == Phase::Correct {
            // the centre's pose and scores of each vehicle take the place of the vehicle's
            for a in answers {
                let i = a.subject as usize;
                let Some(v) = self.last.get(i).copied().flatten() else { continue };
                self.centre().poses[i] = Some(a.pose);
                self.last[i] = Some(Status {
                    pose: a.pose,
                    scored: a.scored,
                    in_view: a.in_view,
                    map_components: a.map_components,
                    resampled: a.resampled,
                    step_messages: a.step_messages,
                    position_error: a.position_error,
                    ospa: a.ospa,
                    local_ns: a.local_ns,
                    fusion_ns: a.fusion_ns,
                    step_components_sent: a.step_components_sent,
                    ..v
                });
            }
        }
        Ok(())
    }

    /// Waits for the centre's answers to (phase, step): one per vehicle for `Correct`, one
    /// otherwise.
    fn await_centre(&mut self, phase: Phase, step: usize) -> Result<Vec<Status>, SupervisorError> {
        let n = self.plan.vehicles;
        let want = if phase == Phase::Correct { n } else { 1 };
        let ms = if phase == Phase::Ready { self.plan.deadlines.startup_ms } else { self.plan.deadlines.phase_ms };
        let deadline = Instant::now() + Duration::from_millis(ms);
        let lost = |cause: &str| SupervisorError::CentreLost { step, phase: format!("{phase:?}"), cause: cause.into() };
        let mut got = Vec::with_capacity(want);
        loop {
            for a in std::mem::take(&mut self.centre().answers) {
                if a.phase != phase as u32 || a.step != step as u64 {
                    continue;
                }
                if a.subject == SUBJECT_SELF || a.code != CODE_OK {
                    self.centre().last = Some(a);
                }
                match a.code {
                    CODE_OK => got.push(a),
                    CODE_NO_SCAN => return Err(SupervisorError::CentreNoScan { vehicle: a.subject as usize, step }),
                    CODE_ENCODE => return Err(lost("its team map has no wire form")),
                    _ => return Err(lost("it reported a failure")),
                }
            }
            if got.len() >= want {
                return Ok(got);
            }
            while let Some(s) = self.status.try_next()? {
                // the vehicles have answered this phase; anything else of theirs is stray
                if self.centre.as_ref().is_some_and(|c| c.owns(&s, &self.plan)) {
                    self.centre().answers.push(s);
                }
            }
            if !self.centre().answers.is_empty() {
                continue;
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(lost("no answer before the deadline"));
            }
            let woke = self.status.wait(self.plan.deadlines.liveness().min(deadline - now));
            if self.node.wait(Duration::ZERO).is_err() {
                return Err(SupervisorError::Interrupted);
            }
            if !woke? {
                let live = node_liveness(&self.cfg, &[CENTRE_NODE.to_string()])?[0];
                // before Ready a missing node is still starting; afterwards it is gone
                let gone = if phase == Phase::Ready { live == Some(false) } else { live != Some(true) };
                if gone || self.centre().pid.is_some_and(pid_exited) {
                    self.node.try_cleanup_dead_nodes();
                    return Err(lost("process died"));
                }
            }
        }
    }

    /// The team map the centre sent with `FLAG_FINAL`, checked like any other buffer, as every
    /// vehicle's final map.
    pub(super) fn centre_final_maps(&mut self) -> Result<BTreeMap<usize, WireMap>, SupervisorError> {
        let c = self.centre.as_ref().expect("a centralised run has a centre link");
        let mut team = None;
        while let Some(s) = port(&c.map_name, c.map_sub.receive())? {
            if super::is_final_map(&self.plan, &s, c.publisher, c.id) {
                team = Some(WireMap::of_sample(s.user_header(), s.payload()));
            }
        }
        let alive = self.alive_ids();
        Ok(team.map(|m| alive.into_iter().map(|i| (i, m.clone())).collect()).unwrap_or_default())
    }
}
