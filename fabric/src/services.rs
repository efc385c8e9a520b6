//! The iceoryx2 services of a run and the protocol messages on them. Every pub/sub service is
//! paired with an event service of the same name: senders `send()` then `notify()`, receivers
//! drain `receive()` and otherwise block on the listener (in 0.10 only listeners attach to a
//! WaitSet). Names are `dmv/<run id>/…`; the run's own file prefix isolates runs as well.
//!
//! | service | payload | publishers | subscribers |
//! |---|---|---|---|
//! | `map/<i>` | `[WireComponent]` + `MapHeader` | vehicle i (+1 spare) | its neighbours, the supervisor, the recorder (+1 spare) |
//! | `cmd/<i>` | [`Command`] | the supervisor | vehicle i, the recorder |
//! | `status` | [`Status`] | every vehicle, the recorder | the supervisor |
//! | `rec/<i>` | `[WireComponent]` + `StepRecordHeader` ([`crate::record_wire`]) | vehicle i | the recorder |
//! | `scan/<i>` | `[WireMeasurement]` + `ScanHeader` ([`crate::scan_wire`]) | vehicle i (+1 spare) | the fusion centre (+1 spare) |
//! | `cmd/centre` | [`Command`] | the supervisor | the fusion centre |
//! | `map/centre` | `[WireComponent]` + `MapHeader` | the fusion centre (its final team map) | the supervisor |
//!
//! A centralised algorithm (C-EKF-SLAM(-KA), [`crate::centre`]) adds the fusion centre: its
//! node is [`CENTRE_NODE`], it answers on the status service with agent id
//! [`centre_agent_id`] (`N + 1`), and the `scan/<i>`, `cmd/centre` and `map/centre` services.
//!
//! The recorder (`launch --record`, [`crate::recorder`]) is a participant like the others: it
//! subscribes to every map and command service, answers on the status service with agent id
//! `N` (the team size), and its limits are counted in the numbers below.

use crate::plan::{Plan, MAX_VEHICLES};
use crate::scan_wire::{ScanHeader, ScanReject, WireMeasurement};
use crate::wire::{MapHeader, RejectReason, WireComponent};
use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

/// The iceoryx2 service flavour of all runs: inter-process, single-threaded ports.
pub type Svc = ipc::Service;
pub type MapPublisher = Publisher<Svc, [WireComponent], MapHeader>;
pub type MapSubscriber = Subscriber<Svc, [WireComponent], MapHeader>;
pub type MapSample = iceoryx2::sample::Sample<Svc, [WireComponent], MapHeader>;
pub type MapFactory = publish_subscribe::PortFactory<Svc, [WireComponent], MapHeader>;
pub type CmdFactory = publish_subscribe::PortFactory<Svc, Command, ()>;
pub type StatusFactory = publish_subscribe::PortFactory<Svc, Status, ()>;
pub type EventFactory = event::PortFactory<Svc>;
pub type ScanPublisher = Publisher<Svc, [WireMeasurement], ScanHeader>;
pub type ScanSubscriber = Subscriber<Svc, [WireMeasurement], ScanHeader>;
pub type ScanFactory = publish_subscribe::PortFactory<Svc, [WireMeasurement], ScanHeader>;

/// Version of the command and status layouts.
pub const PROTOCOL_VERSION: u32 = 5;

/// What a command asks for, and which phase a status reports on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Phase {
    /// (status only) the agent has opened its services and waits for commands.
    Ready = 0,
    /// Subscribe to exactly the neighbours named for this time step.
    Topology = 1,
    /// One consensus iteration: publish D̂, read the named neighbours' maps, fuse.
    Round = 2,
    /// The local correction of the time step.
    Correct = 3,
    /// Publish the final map and report.
    Finish = 4,
    /// (command only) the supervisor has what it needs: exit.
    Exit = 5,
}

impl Phase {
    #[must_use]
    pub fn from_u32(v: u32) -> Option<Self> {
        [Self::Ready, Self::Topology, Self::Round, Self::Correct, Self::Finish, Self::Exit]
            .into_iter()
            .find(|p| *p as u32 == v)
    }
}

/// A command from the supervisor to one vehicle.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dmvslam.Command.v2")]
pub struct Command {
    pub version: u32,
    /// A [`Phase`] (not `Ready`).
    pub phase: u32,
    pub run_id: u64,
    pub step: u64,
    pub iteration: u32,
    /// Number of valid entries in `neighbours` and `weights`.
    pub neighbour_count: u32,
    /// The Metropolis self-weight `w_ii`.
    pub own_weight: f64,
    /// Neighbour ids, sorted.
    pub neighbours: [u32; MAX_VEHICLES],
    /// `w_ij` for each neighbour, in the order of `neighbours`.
    pub weights: [f64; MAX_VEHICLES],
    /// The iceoryx2 id of each neighbour's map publisher (as announced in its `Ready`), in the
    /// order of `neighbours`: a map from any other publisher on the service is not the neighbour's.
    pub publishers: [u128; MAX_VEHICLES],
}

impl Command {
    #[must_use]
    pub fn new(phase: Phase, run_id: u64, step: u64, iteration: u32, own_weight: f64, nb: &[(usize, f64)]) -> Self {
        let mut c = Self {
            version: PROTOCOL_VERSION,
            phase: phase as u32,
            run_id,
            step,
            iteration,
            neighbour_count: nb.len().min(MAX_VEHICLES) as u32,
            own_weight,
            neighbours: [0; MAX_VEHICLES],
            weights: [0.0; MAX_VEHICLES],
            publishers: [0; MAX_VEHICLES],
        };
        for (k, &(j, w)) in nb.iter().take(MAX_VEHICLES).enumerate() {
            c.neighbours[k] = j as u32;
            c.weights[k] = w;
        }
        c
    }

    /// Sets the publisher id of each neighbour from `ids` (indexed by vehicle).
    #[must_use]
    pub fn with_publishers(mut self, ids: &[u128]) -> Self {
        for k in 0..(self.neighbour_count as usize).min(MAX_VEHICLES) {
            self.publishers[k] = ids.get(self.neighbours[k] as usize).copied().unwrap_or(0);
        }
        self
    }

    /// The announced map publisher of neighbour `j`, if `j` is named.
    #[must_use]
    pub fn publisher_of(&self, j: u32) -> Option<u128> {
        let n = (self.neighbour_count as usize).min(MAX_VEHICLES);
        self.neighbours[..n].iter().position(|&x| x == j).map(|k| self.publishers[k])
    }

    /// `(neighbour, weight)` pairs; `None` if the count is over the array size.
    #[must_use]
    pub fn neighbour_weights(&self) -> Option<Vec<(u32, f64)>> {
        let n = self.neighbour_count as usize;
        (n <= MAX_VEHICLES).then(|| (0..n).map(|k| (self.neighbours[k], self.weights[k])).collect())
    }
}

/// Status code of a healthy agent.
pub const CODE_OK: u32 = 0;
/// The agent's estimator produced a map it cannot put on the wire.
pub const CODE_ENCODE: u32 = 1;
/// (fusion centre) the scan of vehicle `subject` did not come: the step cannot be taken.
pub const CODE_NO_SCAN: u32 = 3;

/// [`Status::subject`] of a status about its sender itself (the centre's `Ready`, `Finish`).
pub const SUBJECT_SELF: u32 = u32::MAX;

/// A vehicle's answer to a command (also its `Ready` announcement), or the fusion centre's.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dmvslam.Status.v5")]
pub struct Status {
    pub version: u32,
    pub agent: u32,
    /// The vehicle the pose and scores are of: the agent itself, or for the fusion centre's
    /// `Correct` answers each vehicle in turn ([`SUBJECT_SELF`] otherwise).
    pub subject: u32,
    pub run_id: u64,
    pub step: u64,
    /// The [`Phase`] answered.
    pub phase: u32,
    pub iteration: u32,
    /// `CODE_*`.
    pub code: u32,
    /// Neighbour maps that did not arrive (dead or late neighbour) in this round.
    pub missing: u32,
    /// Rejected buffers so far, per [`RejectReason::index`].
    pub rejects: [u64; RejectReason::COUNT],
    pub pose: [f64; 3],
    /// Components of the final map (Finish only; 0 otherwise).
    pub map_len: u64,
    /// [`crate::wire::map_digest`] of the final map (Finish only; 0 otherwise).
    pub digest: u64,
    /// The iceoryx2 id of the agent's map publisher.
    pub publisher: u128,
    /// Components broadcast so far in rounds with at least one neighbour (as the in-process
    /// team counts them).
    pub components_sent: u64,
    /// The step's scores ([`crate::estimator::StepScore`], `Correct` only): 1 when present.
    pub scored: u32,
    /// Landmarks in the vehicle's FoV (truth).
    pub in_view: u32,
    /// Components of the MAP particle's map after the step.
    pub map_components: u64,
    /// 1 when the vehicle resampled in this step.
    pub resampled: u32,
    /// Map messages broadcast in this step (rounds with at least one neighbour).
    pub step_messages: u32,
    /// Position error of the pose estimate against the simulated truth \[m\].
    pub position_error: f64,
    /// OSPA of the extracted landmarks against the truth map \[m\].
    pub ospa: f64,
    /// Wall time of the local step \[ns\] (informative).
    pub local_ns: u64,
    /// Wall time of this step's fusions, all L rounds \[ns\] (informative).
    pub fusion_ns: u64,
    /// Components broadcast in this step (`Correct` only).
    pub step_components_sent: u64,
    /// Peak resident set size of the process, VmHWM \[KiB\] (`Finish` only; 0 if unknown).
    pub vm_hwm_kib: u64,
    /// Resident set size at the time of the status, VmRSS \[KiB\] (`Finish` only).
    pub vm_rss_kib: u64,
    /// The iceoryx2 id of a vehicle's scan publisher (centralised algorithms; 0 otherwise).
    pub scan_publisher: u128,
    /// Scan bytes so far on the wire ([`crate::scan_wire::scan_bytes`]): sent by a vehicle,
    /// accepted by the fusion centre.
    pub scan_bytes: u64,
    /// Scan buffers the fusion centre rejected so far, per [`ScanReject::index`].
    pub scan_rejects: [u64; ScanReject::COUNT],
}

impl Status {
    /// A status of `agent` answering (phase, step, iteration) with `code`; everything else 0.
    #[must_use]
    pub fn answer(plan: &Plan, agent: u32, phase: Phase, step: u64, iteration: u32, code: u32) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            agent,
            subject: SUBJECT_SELF,
            run_id: plan.run_id,
            step,
            phase: phase as u32,
            iteration,
            code,
            missing: 0,
            rejects: [0; RejectReason::COUNT],
            pose: [0.0; 3],
            map_len: 0,
            digest: 0,
            publisher: 0,
            components_sent: 0,
            scored: 0,
            in_view: 0,
            map_components: 0,
            resampled: 0,
            step_messages: 0,
            position_error: 0.0,
            ospa: 0.0,
            local_ns: 0,
            fusion_ns: 0,
            step_components_sent: 0,
            vm_hwm_kib: 0,
            vm_rss_kib: 0,
            scan_publisher: 0,
            scan_bytes: 0,
            scan_rejects: [0; ScanReject::COUNT],
        }
    }
}

/// A failure to create or open a service or port.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// The service name is not valid for iceoryx2.
    #[error("service name {0:?} is invalid")]
    Name(String),
    /// The node could not be created.
    #[error("node {name}: {detail}")]
    Node { name: String, detail: String },
    /// Opening or creating the service failed (e.g. incompatible settings of another version).
    #[error("service {name}: {detail}")]
    Open { name: String, detail: String },
    /// Creating a port (publisher, subscriber, notifier, listener) failed, e.g. limits reached.
    #[error("port on {name}: {detail}")]
    Port { name: String, detail: String },
}

/// Wraps an iceoryx2 port-creation result.
pub fn port<T, E: core::fmt::Debug>(name: &str, r: Result<T, E>) -> Result<T, ServiceError> {
    r.map_err(|e| ServiceError::Port { name: name.to_string(), detail: format!("{e:?}") })
}

pub(crate) fn service_name(plan: &Plan, tail: &str) -> Result<(String, ServiceName), ServiceError> {
    let s = format!("dmv/{:016x}/{tail}", plan.run_id);
    let n = ServiceName::new(&s).map_err(|_| ServiceError::Name(s.clone()))?;
    Ok((s, n))
}

/// Creates the node `name` of a run.
pub fn create_node(name: &str, cfg: &Config) -> Result<Node<Svc>, ServiceError> {
    let err = |detail: String| ServiceError::Node { name: name.to_string(), detail };
    let nn = NodeName::new(name).map_err(|e| err(format!("{e:?}")))?;
    NodeBuilder::new().name(&nn).config(cfg).create::<Svc>().map_err(|e| err(format!("{e:?}")))
}

fn event_service(
    node: &Node<Svc>,
    name: &ServiceName,
    s: &str,
    notifiers: usize,
    listeners: usize,
    nodes: usize,
) -> Result<EventFactory, ServiceError> {
    node.service_builder(name)
        .event()
        .max_notifiers(notifiers)
        .max_listeners(listeners)
        .max_nodes(nodes)
        .open_or_create()
        .map_err(|e| ServiceError::Open { name: format!("{s} (event)"), detail: format!("{e:?}") })
}

/// Map service of vehicle `owner`: one owner plus one spare publisher (diagnostics, and the
/// hostile publisher of the tests); subscribers are the other vehicles, the supervisor, the
/// recorder and one spare (`N + 2`).
pub fn map_service(
    node: &Node<Svc>,
    plan: &Plan,
    owner: usize,
) -> Result<(String, MapFactory, EventFactory), ServiceError> {
    let (s, name) = service_name(plan, &format!("map/{owner}"))?;
    let n = plan.vehicles;
    let ps = node
        .service_builder(&name)
        .publish_subscribe::<[WireComponent]>()
        .user_header::<MapHeader>()
        .max_publishers(MAP_PUBLISHERS)
        .max_subscribers(n + 2)
        .max_nodes(n + 4)
        .subscriber_max_buffer_size(plan.limits.subscriber_buffer)
        .subscriber_max_borrowed_samples(MAP_BORROWED)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| ServiceError::Open { name: s.clone(), detail: format!("{e:?}") })?;
    let ev = event_service(node, &name, &s, MAP_PUBLISHERS, n + 2, n + 4)?;
    Ok((s, ps, ev))
}

/// Publishers per map service.
pub const MAP_PUBLISHERS: usize = 2;
/// Samples a map subscriber holds at once.
pub const MAP_BORROWED: usize = 1;
/// Samples a map publisher loans at once.
pub const MAP_LOANED: usize = 1;

/// Creates the map publisher of a service, sized and grown as documented in [`crate::wire`].
pub fn map_publisher(s: &str, f: &MapFactory, plan: &Plan) -> Result<MapPublisher, ServiceError> {
    port(
        s,
        f.publisher_builder()
            .initial_max_slice_len(plan.limits.initial_slice_len)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(MAP_LOANED)
            .create(),
    )
}

/// Sends `map` under `header` on a map service and wakes its listeners: the one way a map is
/// published (vehicles in every round and at the end, the fusion centre at the end).
///
/// # Errors
/// [`ServiceError`] when the loan, the send or the notification fails.
pub fn send_map(
    name: &str,
    publisher: &MapPublisher,
    notifier: &Notifier<Svc>,
    header: MapHeader,
    components: &[WireComponent],
) -> Result<(), ServiceError> {
    let mut sample = port(name, publisher.loan_slice_uninit(components.len()))?;
    *sample.user_header_mut() = header;
    let sample = sample.write_from_fn(|k| components[k]);
    port(name, sample.send())?;
    port(name, notifier.notify())?;
    Ok(())
}

/// Command service of vehicle `i`.
pub fn cmd_service(
    node: &Node<Svc>,
    plan: &Plan,
    i: usize,
) -> Result<(String, CmdFactory, EventFactory), ServiceError> {
    command_service(node, plan, &format!("cmd/{i}"))
}

fn command_service(
    node: &Node<Svc>,
    plan: &Plan,
    tail: &str,
) -> Result<(String, CmdFactory, EventFactory), ServiceError> {
    let (s, name) = service_name(plan, tail)?;
    let ps = node
        .service_builder(&name)
        .publish_subscribe::<Command>()
        .max_publishers(1)
        .max_subscribers(CMD_SUBSCRIBERS)
        .max_nodes(4)
        .subscriber_max_buffer_size(4)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(false)
        .open_or_create()
        .map_err(|e| ServiceError::Open { name: s.clone(), detail: format!("{e:?}") })?;
    let ev = event_service(node, &name, &s, 1, 1, 4)?;
    Ok((s, ps, ev))
}

/// Subscribers of a command service: the vehicle and the recorder. The recorder drains its
/// command subscriber whenever it wakes (every round), and the supervisor waits for its
/// acknowledgement each round, so at most two commands queue for it (buffer 4).
pub const CMD_SUBSCRIBERS: usize = 2;

/// Buffer of the supervisor's status subscriber: a round's answers of the whole team fit (with
/// a fusion centre, also its `Correct` answers, one per vehicle).
#[must_use]
pub fn status_buffer(plan: &Plan) -> usize {
    3 * plan.vehicles + 4
}

/// The status service of the run.
pub fn status_service(node: &Node<Svc>, plan: &Plan) -> Result<(String, StatusFactory, EventFactory), ServiceError> {
    let (s, name) = service_name(plan, "status")?;
    let n = plan.vehicles;
    let ps = node
        .service_builder(&name)
        .publish_subscribe::<Status>()
        .max_publishers(n + 3)
        .max_subscribers(1)
        .max_nodes(n + 4)
        .subscriber_max_buffer_size(status_buffer(plan))
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(false)
        .open_or_create()
        .map_err(|e| ServiceError::Open { name: s.clone(), detail: format!("{e:?}") })?;
    let ev = event_service(node, &name, &s, n + 3, 1, n + 4)?;
    Ok((s, ps, ev))
}

/// Scan service of vehicle `owner` (centralised algorithms): the vehicle and one spare
/// publisher (the hostile publisher of the tests); the fusion centre and one spare subscriber.
/// One scan per step is in flight, and the centre drains the service every step.
pub fn scan_service(
    node: &Node<Svc>,
    plan: &Plan,
    owner: usize,
) -> Result<(String, ScanFactory, EventFactory), ServiceError> {
    let (s, name) = service_name(plan, &format!("scan/{owner}"))?;
    let ps = node
        .service_builder(&name)
        .publish_subscribe::<[WireMeasurement]>()
        .user_header::<ScanHeader>()
        .max_publishers(2)
        .max_subscribers(2)
        .max_nodes(4)
        .subscriber_max_buffer_size(SCAN_BUFFER)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| ServiceError::Open { name: s.clone(), detail: format!("{e:?}") })?;
    let ev = event_service(node, &name, &s, 2, 2, 4)?;
    Ok((s, ps, ev))
}

/// Samples the centre's scan subscriber buffers: the step's scan and stray ones (a hostile
/// publisher's); safe overflow drops the oldest.
pub const SCAN_BUFFER: usize = 4;

/// Creates a vehicle's scan publisher (room for a few dozen measurements, grown by powers of two).
pub fn scan_publisher(s: &str, f: &ScanFactory) -> Result<ScanPublisher, ServiceError> {
    port(
        s,
        f.publisher_builder()
            .initial_max_slice_len(64)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(1)
            .create(),
    )
}

/// Command service of the fusion centre.
pub fn centre_cmd_service(node: &Node<Svc>, plan: &Plan) -> Result<(String, CmdFactory, EventFactory), ServiceError> {
    command_service(node, plan, "cmd/centre")
}

/// The map service of the fusion centre's final team map (the centre and the supervisor).
pub fn centre_map_service(node: &Node<Svc>, plan: &Plan) -> Result<(String, MapFactory, EventFactory), ServiceError> {
    let (s, name) = service_name(plan, "map/centre")?;
    let ps = node
        .service_builder(&name)
        .publish_subscribe::<[WireComponent]>()
        .user_header::<MapHeader>()
        .max_publishers(MAP_PUBLISHERS)
        .max_subscribers(2)
        .max_nodes(4)
        .subscriber_max_buffer_size(plan.limits.subscriber_buffer)
        .subscriber_max_borrowed_samples(MAP_BORROWED)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| ServiceError::Open { name: s.clone(), detail: format!("{e:?}") })?;
    let ev = event_service(node, &name, &s, MAP_PUBLISHERS, 2, 4)?;
    Ok((s, ps, ev))
}

/// Name of the fusion centre's node (centralised algorithms).
pub const CENTRE_NODE: &str = "centre";

/// The agent id the fusion centre answers with: `N + 1` (N is the recorder's).
#[must_use]
pub fn centre_agent_id(plan: &Plan) -> u32 {
    plan.vehicles as u32 + 1
}

/// A pub/sub sender paired with its notifier.
pub struct Sender<P: core::fmt::Debug + ZeroCopySend + 'static> {
    pub name: String,
    pub publisher: Publisher<Svc, P, ()>,
    pub notifier: Notifier<Svc>,
}

impl<P: core::fmt::Debug + ZeroCopySend + Copy + 'static> Sender<P> {
    /// `send()` then `notify()`.
    pub fn send(&self, v: P) -> Result<(), ServiceError> {
        port(&self.name, self.publisher.send_copy(v))?;
        port(&self.name, self.notifier.notify())?;
        Ok(())
    }
}

/// A pub/sub receiver paired with its listener.
pub struct Receiver<P: core::fmt::Debug + ZeroCopySend + 'static> {
    pub name: String,
    pub subscriber: Subscriber<Svc, P, ()>,
    pub listener: Listener<Svc>,
}

impl<P: core::fmt::Debug + ZeroCopySend + Copy + 'static> Receiver<P> {
    /// The next sample, if any (copied: these are small fixed-size messages).
    pub fn try_next(&self) -> Result<Option<P>, ServiceError> {
        Ok(port(&self.name, self.subscriber.receive())?.map(|s| *s.payload()))
    }

    /// Blocks on the listener for at most `timeout`; true when notified.
    pub fn wait(&self, timeout: std::time::Duration) -> Result<bool, ServiceError> {
        Ok(port(&self.name, self.listener.timed_wait(|_| {}, timeout))? > 0)
    }
}

/// Liveness of the named nodes of a run: `Some(true)` alive, `Some(false)` dead, `None` not found
/// (already cleaned up, or never started).
pub fn node_liveness(cfg: &Config, names: &[String]) -> Result<Vec<Option<bool>>, ServiceError> {
    let mut out = vec![None; names.len()];
    let r = Node::<Svc>::list(cfg, |state| {
        let (alive, details) = match &state {
            NodeState::Alive(v) => (true, v.details().clone()),
            NodeState::Dead(v) => (false, v.details().clone()),
            _ => return CallbackProgression::Continue,
        };
        if let Some(d) = details {
            if let Some(k) = names.iter().position(|n| n == d.name().as_str()) {
                // a live node of the name wins over a dead one (a restarted process)
                out[k] = Some(out[k].unwrap_or(false) || alive);
            }
        }
        CallbackProgression::Continue
    });
    r.map_err(|e| ServiceError::Node { name: "Node::list".into(), detail: format!("{e:?}") })?;
    Ok(out)
}

/// Name of the supervisor node.
pub const SUPERVISOR_NODE: &str = "supervisor";

/// Name of the recorder's node (`launch --record`).
pub const RECORDER_NODE: &str = "recorder";

/// Status code of a recorder that stopped recording (it sends no further answers).
pub const CODE_RECORDER_STOPPED: u32 = 2;

/// Name of the node of vehicle `i`.
#[must_use]
pub fn agent_node_name(i: usize) -> String {
    format!("agent-{i}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_carry_neighbours_and_weights() {
        let c = Command::new(Phase::Round, 7, 3, 1, 0.5, &[(1, 0.25), (4, 0.25)]);
        assert_eq!(Phase::from_u32(c.phase), Some(Phase::Round));
        assert_eq!(c.neighbour_weights(), Some(vec![(1, 0.25), (4, 0.25)]));
        let mut bad = c;
        bad.neighbour_count = MAX_VEHICLES as u32 + 1;
        assert_eq!(bad.neighbour_weights(), None);
        assert_eq!(Phase::from_u32(99), None);
        let c = c.with_publishers(&[10, 11, 12, 13, 14]);
        assert_eq!((c.publisher_of(1), c.publisher_of(4), c.publisher_of(2)), (Some(11), Some(14), None));
        for p in [Phase::Ready, Phase::Topology, Phase::Round, Phase::Correct, Phase::Finish, Phase::Exit] {
            assert_eq!(Phase::from_u32(p as u32), Some(p));
        }
    }

    #[test]
    fn message_type_names_are_explicit() {
        assert_eq!(unsafe { <Command as ZeroCopySend>::type_name() }, "dmvslam.Command.v2");
        assert_eq!(unsafe { <Status as ZeroCopySend>::type_name() }, "dmvslam.Status.v5");
    }
}
