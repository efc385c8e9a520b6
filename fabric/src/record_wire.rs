//! The step record of one vehicle as it crosses iceoryx2 to the recorder (`launch --record`): a
//! fixed [`StepRecordHeader`] (the iceoryx2 user header) with the step's inputs (odometry and
//! scan), pose estimate and particle-weight summary, wall times and broadcast count, and a slice
//! of [`WireComponent`]s holding the vehicle's map estimate `D̂` after the step (its `MapHeader`
//! is embedded, so the slice is checked by [`wire::validate_contents`] like any map buffer).
//! Everything is `#[repr(C)]`, `ZeroCopySend` and f64, so the values arrive bit-exact.
//!
//! Capacities: a scan holds at most [`MAX_SCAN`] measurements (the paper scenario averages 7.5);
//! the map estimate at most [`crate::plan::Limits::max_components`] components, in a publisher
//! that starts at [`crate::plan::Limits::initial_slice_len`] and grows by powers of two like the
//! map publishers (see [`crate::wire`]). A vehicle whose record does not fit sends a header with
//! [`RECORD_OVER_CAPACITY`] instead, and the recorder stops with an error naming it. A record
//! that fails [`validate`] is rejected and counted, never recorded.
//!
//! Every vehicle also sends one [`RECORD_HELLO`] header when it opens its services, carrying the
//! id of its map publisher: the recorder accepts maps on `map/<i>` only from that publisher.

use crate::plan::Plan;
use crate::services::{port, service_name, EventFactory, ServiceError, Svc};
use crate::wire::{self, MapHeader, RejectReason, WireComponent, WireFormat};
use dmv_agent::slam::StepReport;
use dmv_agent::{Control, GmMap, Measurement, Pose};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe;

/// Version of the step-record layout; bumped with every change (also in the type name).
pub const RECORD_VERSION: u32 = 3;
/// The maps of a record: DMV-PHD-SLAM's (only its runs are recorded, `crate::plan::Plan::validate`).
pub const RECORDED_FORMAT: WireFormat = crate::algorithms::Algorithm::DmvPhdSlam.wire_format();
/// Largest scan a step record carries.
pub const MAX_SCAN: usize = 512;
/// Flag: the vehicle's announcement (no step data), sent once before it reports ready.
pub const RECORD_HELLO: u32 = 1;
/// Flag: the step's scan or map did not fit the record; no step data.
pub const RECORD_OVER_CAPACITY: u32 = 2;
/// Samples a recorder's subscriber buffers: the step's record plus the announcement. The
/// supervisor waits for the recorder to acknowledge each step, so no more are ever in flight.
pub const RECORD_BUFFER: usize = 2;

/// The user header of a step record.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("dmvslam.StepRecordHeader.v3")]
pub struct StepRecordHeader {
    /// [`RECORD_VERSION`] of the sender.
    pub version: u32,
    /// Bit set of `RECORD_*` flags.
    pub flags: u32,
    pub run_id: u64,
    pub agent: u32,
    /// 1 when the particles were resampled in the step, else 0.
    pub resampled: u32,
    /// Time step t.
    pub step: u64,
    /// The iceoryx2 id of the vehicle's map publisher.
    pub map_publisher: u128,
    /// Odometry u_{t-1} (54): speed [m/s], turn rate [rad/s].
    pub control: [f64; 2],
    /// Pose estimate after the step `(x, y, θ)`.
    pub pose: [f64; 3],
    /// Effective sample size before resampling.
    pub ess: f64,
    /// Largest normalised particle weight before resampling.
    pub max_weight: f64,
    /// Wall time of the local step \[ms\].
    pub local_ms: f64,
    /// Wall time of the step's L fusions \[ms\].
    pub fusion_ms: f64,
    /// Components broadcast in the step's rounds that had a neighbour.
    pub components_sent: u64,
    /// Valid entries of `scan`.
    pub scan_len: u64,
    /// The scan Z_t (59): `(range, bearing)`; entries past `scan_len` are zero.
    pub scan: [[f64; 2]; MAX_SCAN],
    /// Header of the map estimate in the slice (count, Δ, sender, step).
    pub map: MapHeader,
}

impl Default for StepRecordHeader {
    /// An empty header (iceoryx2 initialises loaned user headers with it).
    fn default() -> Self {
        empty_header(0, 0, 0, 0, 0)
    }
}

/// Publisher, subscriber and factory types of a record service.
pub type RecordPublisher = Publisher<Svc, [WireComponent], StepRecordHeader>;
pub type RecordSubscriber = Subscriber<Svc, [WireComponent], StepRecordHeader>;
pub type RecordFactory = publish_subscribe::PortFactory<Svc, [WireComponent], StepRecordHeader>;

/// Record service of vehicle `owner`: the vehicle publishes, the recorder subscribes.
pub fn record_service(
    node: &Node<Svc>,
    plan: &Plan,
    owner: usize,
) -> Result<(String, RecordFactory, EventFactory), ServiceError> {
    let (s, name) = service_name(plan, &format!("rec/{owner}"))?;
    let ps = node
        .service_builder(&name)
        .publish_subscribe::<[WireComponent]>()
        .user_header::<StepRecordHeader>()
        .max_publishers(1)
        .max_subscribers(1)
        .max_nodes(3)
        .subscriber_max_buffer_size(RECORD_BUFFER)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| ServiceError::Open { name: s.clone(), detail: format!("{e:?}") })?;
    let ev = node
        .service_builder(&name)
        .event()
        .max_notifiers(1)
        .max_listeners(1)
        .max_nodes(3)
        .open_or_create()
        .map_err(|e| ServiceError::Open { name: format!("{s} (event)"), detail: format!("{e:?}") })?;
    Ok((s, ps, ev))
}

/// The record publisher of a vehicle, sized and grown like its map publisher.
pub fn record_publisher(s: &str, f: &RecordFactory, plan: &Plan) -> Result<RecordPublisher, ServiceError> {
    port(
        s,
        f.publisher_builder()
            .initial_max_slice_len(plan.limits.initial_slice_len)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(1)
            .create(),
    )
}

/// A vehicle's side of its record service: the publisher and its notifier.
pub struct RecordSender {
    name: String,
    publisher: RecordPublisher,
    notifier: iceoryx2::port::notifier::Notifier<Svc>,
    run_id: u64,
    agent: u32,
    capacity: usize,
}

impl RecordSender {
    /// Opens the record service of vehicle `id` and its publisher.
    pub fn open(node: &Node<Svc>, plan: &Plan, id: usize) -> Result<Self, ServiceError> {
        let (name, f, ev) = record_service(node, plan, id)?;
        let publisher = record_publisher(&name, &f, plan)?;
        let notifier = port(&name, ev.notifier_builder().create())?;
        Ok(Self {
            name,
            publisher,
            notifier,
            run_id: plan.run_id,
            agent: id as u32,
            capacity: plan.limits.max_components,
        })
    }

    fn send(&self, h: StepRecordHeader, map: Option<&GmMap>) -> Result<(), ServiceError> {
        let comps = map.map_or(&[][..], |m| m.components.as_slice());
        let mut sample = port(&self.name, self.publisher.loan_slice_uninit(comps.len()))?;
        *sample.user_header_mut() = h;
        let sample = sample.write_from_fn(|k| wire::encode_component(&comps[k]));
        port(&self.name, sample.send())?;
        port(&self.name, self.notifier.notify())?;
        Ok(())
    }

    /// Announces the vehicle and its map publisher (before it reports ready).
    pub fn hello(&self, map_publisher: u128) -> Result<(), ServiceError> {
        self.send(hello_header(self.run_id, self.agent, map_publisher), None)
    }

    /// Sends the record of step `step` (an over-capacity marker when it does not fit).
    pub fn step(&self, step: u64, map_publisher: u128, d: &StepData<'_>) -> Result<(), ServiceError> {
        let h = step_header(self.run_id, self.agent, step, map_publisher, d, self.capacity);
        self.send(h, (h.flags == 0).then_some(d.map))
    }
}

/// What a vehicle puts in its record of step t.
pub struct StepData<'a> {
    pub control: Control,
    pub scan: &'a [Measurement],
    pub report: &'a StepReport,
    pub map: &'a GmMap,
    pub local_ms: f64,
    pub fusion_ms: f64,
    pub components_sent: u64,
}

fn empty_header(run_id: u64, agent: u32, step: u64, flags: u32, map_publisher: u128) -> StepRecordHeader {
    StepRecordHeader {
        version: RECORD_VERSION,
        flags,
        run_id,
        agent,
        resampled: 0,
        step,
        map_publisher,
        control: [0.0; 2],
        pose: [0.0; 3],
        ess: 0.0,
        max_weight: 0.0,
        local_ms: 0.0,
        fusion_ms: 0.0,
        components_sent: 0,
        scan_len: 0,
        scan: [[0.0; 2]; MAX_SCAN],
        map: MapHeader {
            version: wire::WIRE_VERSION,
            run_id,
            agent,
            step,
            algorithm: RECORDED_FORMAT.algorithm,
            ..MapHeader::default()
        },
    }
}

/// The announcement of vehicle `agent` (flag [`RECORD_HELLO`]).
#[must_use]
pub fn hello_header(run_id: u64, agent: u32, map_publisher: u128) -> StepRecordHeader {
    empty_header(run_id, agent, 0, RECORD_HELLO, map_publisher)
}

/// The header of vehicle `agent`'s record of step `step`, or an [`RECORD_OVER_CAPACITY`] header
/// when the scan or the map does not fit (`capacity` components). The slice to send is
/// `d.map.components` when the flag is not set, empty otherwise.
#[must_use]
pub fn step_header(
    run_id: u64,
    agent: u32,
    step: u64,
    map_publisher: u128,
    d: &StepData<'_>,
    capacity: usize,
) -> StepRecordHeader {
    if d.scan.len() > MAX_SCAN || wire::check_encodable(d.map, capacity).is_err() {
        return empty_header(run_id, agent, step, RECORD_OVER_CAPACITY, map_publisher);
    }
    let mut h = empty_header(run_id, agent, step, 0, map_publisher);
    h.resampled = u32::from(d.report.resampled);
    h.control = [d.control.speed, d.control.turn_rate];
    h.pose = [d.report.pose.x, d.report.pose.y, d.report.pose.theta];
    h.ess = d.report.ess;
    h.max_weight = d.report.max_weight;
    h.local_ms = d.local_ms;
    h.fusion_ms = d.fusion_ms;
    h.components_sent = d.components_sent;
    h.scan_len = d.scan.len() as u64;
    for (slot, z) in h.scan.iter_mut().zip(d.scan) {
        *slot = [z.range, z.bearing];
    }
    h.map = wire::header_for(d.map, RECORDED_FORMAT.algorithm, run_id, agent, step, 0, 0);
    h
}

/// Why a received step record was rejected (the recorder counts it and waits for the valid one;
/// a step whose record never arrives stops the recording).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RecordReject {
    /// The header's layout version is not [`RECORD_VERSION`].
    #[error("record format version mismatch")]
    BadVersion,
    /// The header carries another run's id.
    #[error("wrong run id")]
    WrongRun,
    /// The header (or its map header) names a vehicle other than the service's owner.
    #[error("sender does not own the service")]
    SenderMismatch,
    /// The record is not for the step the recorder is assembling (or its map header disagrees).
    #[error("wrong time step")]
    WrongStep,
    /// The header has flags this version does not know.
    #[error("unknown flags")]
    UnknownFlags,
    /// The scan length is over [`MAX_SCAN`], or `resampled` is neither 0 nor 1.
    #[error("scan length over capacity or invalid field")]
    BadField,
    /// A control, pose, weight summary, wall time or measurement is NaN or infinite.
    #[error("non-finite value")]
    NonFinite,
    /// The map estimate in the slice fails the map buffer checks.
    #[error("map estimate: {0}")]
    Map(RejectReason),
}

impl RecordReject {
    /// Stable snake-case key for reports (`map_<reason>` for a bad map estimate).
    #[must_use]
    pub fn key(self) -> String {
        match self {
            Self::BadVersion => "bad_version".into(),
            Self::WrongRun => "wrong_run".into(),
            Self::SenderMismatch => "sender_mismatch".into(),
            Self::WrongStep => "wrong_step".into(),
            Self::UnknownFlags => "unknown_flags".into(),
            Self::BadField => "bad_field".into(),
            Self::NonFinite => "non_finite".into(),
            Self::Map(r) => format!("map_{}", r.key()),
        }
    }
}

/// Checks a record of step `step` from the owner `agent` of the service (not an announcement).
pub fn validate(
    h: &StepRecordHeader,
    comps: &[WireComponent],
    run_id: u64,
    agent: u32,
    step: u64,
    capacity: usize,
) -> Result<(), RecordReject> {
    if h.version != RECORD_VERSION {
        return Err(RecordReject::BadVersion);
    }
    if h.run_id != run_id || h.map.run_id != run_id {
        return Err(RecordReject::WrongRun);
    }
    if h.agent != agent || h.map.agent != agent {
        return Err(RecordReject::SenderMismatch);
    }
    if h.flags & !(RECORD_HELLO | RECORD_OVER_CAPACITY) != 0 {
        return Err(RecordReject::UnknownFlags);
    }
    if h.step != step || h.map.step != step || h.map.iteration != 0 {
        return Err(RecordReject::WrongStep);
    }
    if h.flags != 0 {
        // an announcement or an over-capacity marker carries no step data to check
        return Ok(());
    }
    if h.scan_len > MAX_SCAN as u64 || h.resampled > 1 {
        return Err(RecordReject::BadField);
    }
    let scan = h.scan[..h.scan_len as usize].iter().flatten();
    let scalars = [h.ess, h.max_weight, h.local_ms, h.fusion_ms];
    if !h.control.iter().chain(&h.pose).chain(&scalars).chain(scan).all(|v| v.is_finite()) {
        return Err(RecordReject::NonFinite);
    }
    wire::validate_contents(&h.map, comps, capacity, RECORDED_FORMAT).map_err(RecordReject::Map)
}

/// A vehicle's validated step record, decoded.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleStep {
    pub control: Control,
    pub scan: Vec<Measurement>,
    pub pose: Pose,
    pub ess: f64,
    pub max_weight: f64,
    pub resampled: bool,
    pub map: GmMap,
    pub local_ms: f64,
    pub fusion_ms: f64,
    pub components_sent: u64,
}

/// The step of a header and slice that passed [`validate`] without flags.
#[must_use]
pub fn decode(h: &StepRecordHeader, comps: &[WireComponent]) -> VehicleStep {
    VehicleStep {
        control: Control { speed: h.control[0], turn_rate: h.control[1] },
        scan: h.scan[..h.scan_len as usize].iter().map(|&[range, bearing]| Measurement { range, bearing }).collect(),
        pose: Pose { x: h.pose[0], y: h.pose[1], theta: h.pose[2] },
        ess: h.ess,
        max_weight: h.max_weight,
        resampled: h.resampled == 1,
        map: wire::decode_map(&h.map, comps),
        local_ms: h.local_ms,
        fusion_ms: h.fusion_ms,
        components_sent: h.components_sent,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dmv_agent::Component;
    use nalgebra::{Matrix2, Vector2};

    fn map() -> GmMap {
        let c = Component { weight: 0.75, mean: Vector2::new(1.5, -2.25), cov: Matrix2::new(2.0, 0.5, 0.5, 3.0) };
        GmMap { components: vec![c, Component { weight: 0.125, ..c }], delta: 1e-6, viewpoint: None }
    }

    fn report() -> StepReport {
        StepReport {
            pose: Pose { x: 1.0, y: -2.0, theta: 0.5 },
            ess: 42.5,
            resampled: true,
            max_weight: 0.0625,
            components: 2,
        }
    }

    fn encoded(scan: &[Measurement]) -> (StepRecordHeader, Vec<WireComponent>) {
        let (m, r) = (map(), report());
        let d = StepData {
            control: Control { speed: 2.0, turn_rate: -0.125 },
            scan,
            report: &r,
            map: &m,
            local_ms: 3.5,
            fusion_ms: 0.25,
            components_sent: 7,
        };
        let h = step_header(9, 2, 4, 77, &d, 16);
        (h, m.components.iter().map(wire::encode_component).collect())
    }

    #[test]
    fn a_record_round_trips_bit_exactly() {
        let scan = [Measurement { range: 10.5, bearing: -0.3 }, Measurement { range: 3.0, bearing: 1.0 }];
        let (h, comps) = encoded(&scan);
        assert_eq!(h.flags, 0);
        assert_eq!(validate(&h, &comps, 9, 2, 4, 16), Ok(()));
        let v = decode(&h, &comps);
        assert_eq!(v.scan, scan.to_vec());
        assert_eq!(v.map, map());
        assert_eq!((v.control.speed, v.control.turn_rate), (2.0, -0.125));
        assert_eq!((v.pose, v.ess, v.max_weight, v.resampled), (report().pose, 42.5, 0.0625, true));
        assert_eq!((v.local_ms, v.fusion_ms, v.components_sent), (3.5, 0.25, 7));
        assert_eq!(h.map_publisher, 77);
        assert_eq!(h.scan[2], [0.0, 0.0]);
    }

    #[test]
    fn every_defect_is_named() {
        let (h, comps) = encoded(&[Measurement { range: 1.0, bearing: 0.0 }]);
        let check = |h: &StepRecordHeader, c: &[WireComponent]| validate(h, c, 9, 2, 4, 16);
        let with = |f: &dyn Fn(&mut StepRecordHeader)| {
            let mut x = h;
            f(&mut x);
            x
        };
        assert_eq!(check(&with(&|x| x.version = 1), &comps), Err(RecordReject::BadVersion));
        assert_eq!(check(&with(&|x| x.run_id = 8), &comps), Err(RecordReject::WrongRun));
        assert_eq!(check(&with(&|x| x.map.run_id = 8), &comps), Err(RecordReject::WrongRun));
        assert_eq!(check(&with(&|x| x.agent = 1), &comps), Err(RecordReject::SenderMismatch));
        assert_eq!(check(&with(&|x| x.map.agent = 1), &comps), Err(RecordReject::SenderMismatch));
        assert_eq!(check(&with(&|x| x.flags = 8), &comps), Err(RecordReject::UnknownFlags));
        assert_eq!(check(&with(&|x| x.step = 5), &comps), Err(RecordReject::WrongStep));
        assert_eq!(check(&with(&|x| x.map.step = 5), &comps), Err(RecordReject::WrongStep));
        assert_eq!(check(&with(&|x| x.scan_len = MAX_SCAN as u64 + 1), &comps), Err(RecordReject::BadField));
        assert_eq!(check(&with(&|x| x.resampled = 2), &comps), Err(RecordReject::BadField));
        assert_eq!(check(&with(&|x| x.pose[2] = f64::NAN), &comps), Err(RecordReject::NonFinite));
        assert_eq!(check(&with(&|x| x.scan[0][1] = f64::INFINITY), &comps), Err(RecordReject::NonFinite));
        // a non-finite value past scan_len is not data
        assert_eq!(check(&with(&|x| x.scan[1][0] = f64::NAN), &comps), Ok(()));
        assert_eq!(check(&h, &comps[..1]), Err(RecordReject::Map(RejectReason::CountMismatch)));
        let mut bad = comps.clone();
        bad[1].weight = -1.0;
        assert_eq!(check(&h, &bad), Err(RecordReject::Map(RejectReason::NegativeWeight)));
        assert_eq!(validate(&h, &comps, 9, 2, 4, 1), Err(RecordReject::Map(RejectReason::OverCapacity)));
        // a record's map is DMV-PHD-SLAM's: another algorithm's, or a labelled one, is refused
        let wrong = with(&|x| x.map.algorithm = crate::algorithms::Algorithm::DFastSlamKa.wire_code());
        assert_eq!(check(&wrong, &comps), Err(RecordReject::Map(RejectReason::WrongAlgorithm)));
        let mut labelled = comps.clone();
        labelled[0].label = 3;
        assert_eq!(check(&h, &labelled), Err(RecordReject::Map(RejectReason::BadLabel)));
    }

    #[test]
    fn records_that_do_not_fit_are_marked_and_announcements_carry_the_publisher() {
        let scan = vec![Measurement { range: 1.0, bearing: 0.0 }; MAX_SCAN + 1];
        let (h, _) = encoded(&scan);
        assert_eq!((h.flags, h.scan_len, h.map.count), (RECORD_OVER_CAPACITY, 0, 0));
        assert_eq!(validate(&h, &[], 9, 2, 4, 16), Ok(()));
        let (m, r) = (map(), report());
        let d = StepData {
            control: Control::default(),
            scan: &[],
            report: &r,
            map: &m,
            local_ms: 0.0,
            fusion_ms: 0.0,
            components_sent: 0,
        };
        assert_eq!(step_header(9, 2, 4, 77, &d, 1).flags, RECORD_OVER_CAPACITY);
        let hello = hello_header(9, 3, 1234);
        assert_eq!((hello.flags, hello.map_publisher, hello.step), (RECORD_HELLO, 1234, 0));
        assert_eq!(validate(&hello, &[], 9, 3, 0, 16), Ok(()));
        assert_eq!(unsafe { <StepRecordHeader as ZeroCopySend>::type_name() }, "dmvslam.StepRecordHeader.v3");
    }
}
