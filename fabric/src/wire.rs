//! The wire layout of a map PHD `D(m) = Σ_k α_k N(m; μ_k, P_k) + Δ` (paper (26), (36)-(37)) as
//! it crosses iceoryx2: a fixed [`MapHeader`] (the iceoryx2 user header) and a slice of
//! [`WireComponent`]s. Everything is `#[repr(C)]`, `ZeroCopySend`, heap-free and f64, so a map
//! arrives bit-exact. Every received buffer is untrusted: [`validate`] checks it before anything
//! is fused, and names the first defect as a [`RejectReason`].
//!
//! Capacity and growth: a map publisher starts with room for
//! [`crate::plan::Limits::initial_slice_len`] components and grows with
//! `AllocationStrategy::PowerOfTwo` up to [`crate::plan::Limits::max_components`]. A publisher
//! may reallocate its data segment at most 255 times (the segment id is a u8); doubling from the
//! initial length reaches any capacity below 2^64 in fewer than 64 steps, so the limit is never hit.

use dmv_agent::{Component, GmMap, Pose};
use iceoryx2::prelude::*;
use nalgebra::{Matrix2, Vector2};

/// Version of the map wire format; bumped with every layout change (also in the type names).
pub const WIRE_VERSION: u32 = 3;

/// Header flag: this is the vehicle's final map, sent once at the end of the run for the report.
pub const FLAG_FINAL: u32 = 1;

/// Header flag: `view_x/view_y/view_theta` hold the sender's pose estimate
/// (`GmMap::viewpoint`, the field of view Remark 4's scoped fusion needs); without it the
/// three fields are zero.
pub const FLAG_VIEWPOINT: u32 = 2;

/// Every flag this version defines; another set bit is a later layout.
const KNOWN_FLAGS: u32 = FLAG_FINAL | FLAG_VIEWPOINT;

/// The label of a component that has none (every component of a Gaussian-mixture map). Never a
/// landmark label: known association numbers its own labels down from `u64::MAX − 1`
/// (`crate::algorithms::association_labels`) and D-FastSLAM from `(id + 1) << 40`.
pub const NO_LABEL: u64 = u64::MAX;

/// [`MapHeader::algorithm`] of the stand-in estimator (the algorithms are 1.., see
/// `crate::algorithms::Algorithm::wire_code`).
pub const STANDIN_ALGORITHM: u32 = 0;

/// What the components of a map buffer are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapKind {
    /// Weighted Gaussian components of a map PHD and its Δ; no labels.
    Gaussian,
    /// Labelled landmark estimates `(l, m, P)` of a feature map: weight 1, no Δ.
    Landmarks,
}

/// What a receiver expects of every map buffer of its run: the algorithm and its kind of map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WireFormat {
    /// [`MapHeader::algorithm`] of every buffer of the run.
    pub algorithm: u32,
    pub kind: MapKind,
}

/// The user header of a map sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("dmvslam.MapHeader.v3")]
pub struct MapHeader {
    /// [`WIRE_VERSION`] of the sender.
    pub version: u32,
    /// Bit set of `FLAG_*`.
    pub flags: u32,
    /// The run this map belongs to (a team's run id).
    pub run_id: u64,
    /// Id of the sending vehicle.
    pub agent: u32,
    /// Consensus iteration ℓ within the time step.
    pub iteration: u32,
    /// Time step t.
    pub step: u64,
    /// Number of components in the slice.
    pub count: u64,
    /// The uniform term Δ of (26) (0 in a feature map).
    pub delta: f64,
    /// The algorithm of the sender ([`WireFormat::algorithm`]).
    pub algorithm: u32,
    /// Zero in this version (a set bit is a later layout: rejected as [`RejectReason::BadVersion`]).
    pub reserved: u32,
    /// The sender's pose estimate `[ξ η θ]` when [`FLAG_VIEWPOINT`] is set (since version 3).
    pub view_x: f64,
    pub view_y: f64,
    pub view_theta: f64,
}

/// One weighted Gaussian component `α N(m; μ, P)` with the symmetric `P` stored once, or one
/// landmark estimate `(l, m, P)` (weight 1, `label` l).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("dmvslam.WireComponent.v2")]
pub struct WireComponent {
    pub weight: f64,
    pub mean_x: f64,
    pub mean_y: f64,
    pub cov_xx: f64,
    pub cov_xy: f64,
    pub cov_yy: f64,
    /// The landmark label, or [`NO_LABEL`].
    pub label: u64,
}

impl Default for WireComponent {
    /// All zero and unlabelled.
    fn default() -> Self {
        Self { weight: 0.0, mean_x: 0.0, mean_y: 0.0, cov_xx: 0.0, cov_xy: 0.0, cov_yy: 0.0, label: NO_LABEL }
    }
}

/// Bytes of one component on the wire.
pub const COMPONENT_BYTES: usize = core::mem::size_of::<WireComponent>();

/// A map that cannot be put on the wire.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// The covariance of a component is not exactly symmetric, so `xx/xy/yy` would lose bits.
    #[error("component {index}: covariance is not exactly symmetric ({xy} vs {yx})")]
    AsymmetricCovariance { index: usize, xy: f64, yx: f64 },
    /// The map has more components than the configured wire capacity.
    #[error("map has {len} components, over the wire capacity of {capacity}")]
    OverCapacity { len: usize, capacity: usize },
    /// A landmark of a feature map has no label (its label is [`NO_LABEL`]).
    #[error("landmark {index} has no label")]
    MissingLabel { index: usize },
}

/// Why a received map buffer was rejected. Counted per reason in the report; never fused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, thiserror::Error)]
pub enum RejectReason {
    /// The header's format version is not [`WIRE_VERSION`].
    #[error("wire format version mismatch")]
    BadVersion,
    /// The header announces more components than the configured capacity.
    #[error("component count over capacity")]
    OverCapacity,
    /// The header's component count differs from the length of the slice.
    #[error("component count does not match the slice")]
    CountMismatch,
    /// The header carries another run's id.
    #[error("wrong run id")]
    WrongRun,
    /// The sender is not among the neighbours the supervisor named for this round.
    #[error("sender is not a neighbour this round")]
    NotNeighbour,
    /// The header names a sender other than the vehicle that owns the service, or the buffer
    /// comes from a publisher other than the one that vehicle announced (a forgery).
    #[error("sender does not own the service")]
    SenderMismatch,
    /// The header's time step or consensus iteration is not the current one.
    #[error("wrong time step or iteration")]
    WrongRound,
    /// A weight, mean, covariance entry or Δ is NaN or infinite.
    #[error("non-finite value")]
    NonFinite,
    /// A component weight or Δ is negative.
    #[error("negative weight")]
    NegativeWeight,
    /// A covariance is not positive definite.
    #[error("covariance not positive definite")]
    BadCovariance,
    /// The header names another algorithm than the run's (or the stand-in's), so the buffer's
    /// components mean something else.
    #[error("map of another algorithm")]
    WrongAlgorithm,
    /// A Gaussian-mixture component carries a label, or a landmark of a feature map has none.
    #[error("label where there is none, or landmark without one")]
    BadLabel,
    /// A landmark of a feature map has a weight other than 1, or the feature map has a Δ.
    #[error("landmark weight other than 1, or a feature map with a Δ")]
    BadLandmark,
    /// A second valid map from the same neighbour in the same round.
    #[error("duplicate map in the round")]
    Duplicate,
}

impl RejectReason {
    /// Every reason, in the order of [`RejectReason::index`].
    pub const ALL: [RejectReason; 14] = [
        Self::BadVersion,
        Self::OverCapacity,
        Self::CountMismatch,
        Self::WrongRun,
        Self::NotNeighbour,
        Self::SenderMismatch,
        Self::WrongRound,
        Self::NonFinite,
        Self::NegativeWeight,
        Self::BadCovariance,
        Self::WrongAlgorithm,
        Self::BadLabel,
        Self::BadLandmark,
        Self::Duplicate,
    ];
    /// Number of reasons (length of a counter array).
    pub const COUNT: usize = Self::ALL.len();

    /// Position in [`RejectReason::ALL`] and in counter arrays.
    #[must_use]
    pub fn index(self) -> usize {
        Self::ALL.iter().position(|r| *r == self).unwrap_or(0)
    }

    /// Stable snake-case key for reports.
    #[must_use]
    pub fn key(self) -> &'static str {
        match self {
            Self::BadVersion => "bad_version",
            Self::OverCapacity => "over_capacity",
            Self::CountMismatch => "count_mismatch",
            Self::WrongRun => "wrong_run",
            Self::NotNeighbour => "not_neighbour",
            Self::SenderMismatch => "sender_mismatch",
            Self::WrongRound => "wrong_round",
            Self::NonFinite => "non_finite",
            Self::NegativeWeight => "negative_weight",
            Self::BadCovariance => "bad_covariance",
            Self::WrongAlgorithm => "wrong_algorithm",
            Self::BadLabel => "bad_label",
            Self::BadLandmark => "bad_landmark",
            Self::Duplicate => "duplicate",
        }
    }
}

/// What the receiver expects of a map in the current round.
#[derive(Debug, Clone, Copy)]
pub struct Expectation<'a> {
    pub run_id: u64,
    pub step: u64,
    pub iteration: u32,
    /// The vehicle that owns the service the sample arrived on.
    pub owner: u32,
    /// The neighbours named for this round.
    pub neighbours: &'a [u32],
    /// The configured wire capacity in components.
    pub capacity: usize,
    /// The run's algorithm and kind of map.
    pub format: WireFormat,
}

/// A map buffer's contents, owned: what an estimator publishes and what a receiver fuses, in
/// the wire form ([`crate::codec::MapCodec`] turns each algorithm's message into it and back).
#[derive(Debug, Clone, PartialEq)]
pub struct WireMap {
    /// Δ of (26); 0 in a feature map.
    pub delta: f64,
    pub components: Vec<WireComponent>,
    /// The sender's pose estimate, if it sent one ([`FLAG_VIEWPOINT`]).
    pub viewpoint: Option<Pose>,
}

impl WireMap {
    /// The buffer's contents as received (the caller has validated them).
    #[must_use]
    pub fn of_sample(h: &MapHeader, comps: &[WireComponent]) -> Self {
        Self { delta: h.delta, components: comps.to_vec(), viewpoint: header_viewpoint(h) }
    }

    /// The header of this map as sent by `agent` of `algorithm` in round (step, iteration).
    #[must_use]
    pub fn header(&self, algorithm: u32, run_id: u64, agent: u32, step: u64, iteration: u32, flags: u32) -> MapHeader {
        let round = Round { run_id, agent, step, iteration, flags };
        map_header(self.components.len(), self.delta, self.viewpoint, algorithm, round)
    }

    /// Number of components (Gaussian components or landmarks).
    #[must_use]
    pub fn len(&self) -> usize {
        self.components.len()
    }

    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.components.is_empty()
    }

    /// [`EncodeError::OverCapacity`] when the map does not fit `capacity` components.
    pub fn check_capacity(&self, capacity: usize) -> Result<(), EncodeError> {
        if self.components.len() > capacity {
            return Err(EncodeError::OverCapacity { len: self.components.len(), capacity });
        }
        Ok(())
    }

    /// FNV-1a digest of the exact bits: Δ, then per component the fields in the order of
    /// [`map_digest`] (so an unlabelled map has the digest of its `GmMap`), then the label when
    /// it has one.
    #[must_use]
    pub fn digest(&self) -> u64 {
        let mut h: u64 = FNV_OFFSET;
        fnv(&mut h, self.delta.to_bits());
        for c in &self.components {
            for v in [c.weight, c.mean_x, c.mean_y, c.cov_xx, c.cov_xy, c.cov_xy, c.cov_yy] {
                fnv(&mut h, v.to_bits());
            }
            if c.label != NO_LABEL {
                fnv(&mut h, c.label);
            }
        }
        h
    }
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

fn fnv(h: &mut u64, v: u64) {
    for b in v.to_le_bytes() {
        *h ^= u64::from(b);
        *h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
}

/// The header of the Gaussian-mixture `map` as sent by `agent` of `algorithm` in round (step,
/// iteration).
#[must_use]
pub fn header_for(
    map: &GmMap,
    algorithm: u32,
    run_id: u64,
    agent: u32,
    step: u64,
    iteration: u32,
    flags: u32,
) -> MapHeader {
    map_header(
        map.components.len(),
        map.delta,
        map.viewpoint,
        algorithm,
        Round { run_id, agent, step, iteration, flags },
    )
}

/// Who sends a map, and in which round.
struct Round {
    run_id: u64,
    agent: u32,
    step: u64,
    iteration: u32,
    flags: u32,
}

/// The header of a map of `count` components with uniform term `delta` and the sender's
/// viewpoint ([`header_for`], [`WireMap::header`]).
fn map_header(count: usize, delta: f64, view: Option<Pose>, algorithm: u32, r: Round) -> MapHeader {
    let Pose { x: view_x, y: view_y, theta: view_theta } = view.unwrap_or_default();
    MapHeader {
        version: WIRE_VERSION,
        flags: if view.is_some() { r.flags | FLAG_VIEWPOINT } else { r.flags & !FLAG_VIEWPOINT },
        run_id: r.run_id,
        agent: r.agent,
        iteration: r.iteration,
        step: r.step,
        count: count as u64,
        delta,
        algorithm,
        reserved: 0,
        view_x,
        view_y,
        view_theta,
    }
}

/// The sender's viewpoint of a (validated) header, if it carries one.
#[must_use]
pub fn header_viewpoint(h: &MapHeader) -> Option<Pose> {
    (h.flags & FLAG_VIEWPOINT != 0).then_some(Pose::new(h.view_x, h.view_y, h.view_theta))
}

/// Checks that `map` can be encoded exactly within `capacity` components.
pub fn check_encodable(map: &GmMap, capacity: usize) -> Result<(), EncodeError> {
    if map.components.len() > capacity {
        return Err(EncodeError::OverCapacity { len: map.components.len(), capacity });
    }
    for (index, c) in map.components.iter().enumerate() {
        check_symmetric(index, &c.cov)?;
    }
    Ok(())
}

/// [`EncodeError::AsymmetricCovariance`] unless `cov` is exactly symmetric (stored once).
pub fn check_symmetric(index: usize, cov: &Matrix2<f64>) -> Result<(), EncodeError> {
    let (xy, yx) = (cov[(0, 1)], cov[(1, 0)]);
    if xy.to_bits() != yx.to_bits() {
        return Err(EncodeError::AsymmetricCovariance { index, xy, yx });
    }
    Ok(())
}

/// The wire form of one Gaussian component, unlabelled (exact; the caller has run
/// [`check_encodable`]).
#[must_use]
pub fn encode_component(c: &Component) -> WireComponent {
    WireComponent {
        weight: c.weight,
        mean_x: c.mean.x,
        mean_y: c.mean.y,
        cov_xx: c.cov[(0, 0)],
        cov_xy: c.cov[(0, 1)],
        cov_yy: c.cov[(1, 1)],
        label: NO_LABEL,
    }
}

/// The Gaussian component of a wire component (exact; the label is dropped).
#[must_use]
pub fn decode_component(w: &WireComponent) -> Component {
    Component {
        weight: w.weight,
        mean: Vector2::new(w.mean_x, w.mean_y),
        cov: Matrix2::new(w.cov_xx, w.cov_xy, w.cov_xy, w.cov_yy),
    }
}

/// The Gaussian-mixture map of a (validated) header and slice.
#[must_use]
pub fn decode_map(header: &MapHeader, comps: &[WireComponent]) -> GmMap {
    GmMap {
        components: comps.iter().map(decode_component).collect(),
        delta: header.delta,
        viewpoint: header_viewpoint(header),
    }
}

/// Structural checks that need no round context: version, algorithm, capacity, count, values,
/// and the labels and weights the kind of map requires.
pub fn validate_contents(
    h: &MapHeader,
    comps: &[WireComponent],
    capacity: usize,
    format: WireFormat,
) -> Result<(), RejectReason> {
    if h.version != WIRE_VERSION || h.reserved != 0 || h.flags & !KNOWN_FLAGS != 0 {
        return Err(RejectReason::BadVersion);
    }
    let view = [h.view_x, h.view_y, h.view_theta];
    if h.flags & FLAG_VIEWPOINT == 0 {
        if view.iter().any(|v| v.to_bits() != 0) {
            return Err(RejectReason::BadVersion);
        }
    } else if !view.iter().all(|v| v.is_finite()) {
        return Err(RejectReason::NonFinite);
    }
    if h.algorithm != format.algorithm {
        return Err(RejectReason::WrongAlgorithm);
    }
    if h.count > capacity as u64 || comps.len() > capacity {
        return Err(RejectReason::OverCapacity);
    }
    if h.count != comps.len() as u64 {
        return Err(RejectReason::CountMismatch);
    }
    if !h.delta.is_finite() {
        return Err(RejectReason::NonFinite);
    }
    if h.delta < 0.0 {
        return Err(RejectReason::NegativeWeight);
    }
    if format.kind == MapKind::Landmarks && h.delta != 0.0 {
        return Err(RejectReason::BadLandmark);
    }
    for c in comps {
        let vals = [c.weight, c.mean_x, c.mean_y, c.cov_xx, c.cov_xy, c.cov_yy];
        if !vals.iter().all(|v| v.is_finite()) {
            return Err(RejectReason::NonFinite);
        }
        if c.weight < 0.0 {
            return Err(RejectReason::NegativeWeight);
        }
        let det = c.cov_xx * c.cov_yy - c.cov_xy * c.cov_xy;
        if !(c.cov_xx > 0.0 && c.cov_yy > 0.0 && det > 0.0 && det.is_finite()) {
            return Err(RejectReason::BadCovariance);
        }
        match format.kind {
            MapKind::Gaussian if c.label != NO_LABEL => return Err(RejectReason::BadLabel),
            MapKind::Landmarks if c.label == NO_LABEL => return Err(RejectReason::BadLabel),
            MapKind::Landmarks if c.weight != 1.0 => return Err(RejectReason::BadLandmark),
            _ => {}
        }
    }
    Ok(())
}

/// Full validation of a received map for the current round. The contents are checked first
/// (so a defect is named the same whenever the buffer is read), then the run id, the sender (a
/// neighbour named for this round and the owner of the service) and the round. The first defect
/// found is returned; `Ok` means the map may be fused.
pub fn validate(h: &MapHeader, comps: &[WireComponent], exp: &Expectation<'_>) -> Result<(), RejectReason> {
    validate_contents(h, comps, exp.capacity, exp.format)?;
    if h.run_id != exp.run_id {
        return Err(RejectReason::WrongRun);
    }
    if !exp.neighbours.contains(&h.agent) {
        return Err(RejectReason::NotNeighbour);
    }
    if h.agent != exp.owner {
        return Err(RejectReason::SenderMismatch);
    }
    if h.step != exp.step || h.iteration != exp.iteration || h.flags & FLAG_FINAL != 0 {
        return Err(RejectReason::WrongRound);
    }
    Ok(())
}

/// FNV-1a digest of the exact bits of a map (Δ, then every component field in order), for
/// comparing maps across processes without shipping them.
#[must_use]
pub fn map_digest(map: &GmMap) -> u64 {
    let mut h: u64 = FNV_OFFSET;
    fnv(&mut h, map.delta.to_bits());
    for c in &map.components {
        for v in [c.weight, c.mean.x, c.mean.y, c.cov[(0, 0)], c.cov[(0, 1)], c.cov[(1, 0)], c.cov[(1, 1)]] {
            fnv(&mut h, v.to_bits());
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map() -> GmMap {
        GmMap {
            components: vec![
                Component::new(0.1 + 0.2, Vector2::new(1.0 / 3.0, -7.25e-300), Matrix2::new(2.0, 0.3, 0.3, 1.0)),
                Component::new(1e-300, Vector2::new(f64::MAX, 0.0), Matrix2::new(1e-5, -1e-6, -1e-6, 4.0)),
            ],
            delta: 85.0 / (900.0 * 900.0),
            viewpoint: None,
        }
    }

    const GM: WireFormat = WireFormat { algorithm: 1, kind: MapKind::Gaussian };

    fn wire(m: &GmMap) -> (MapHeader, Vec<WireComponent>) {
        (header_for(m, GM.algorithm, 7, 2, 3, 1, 0), m.components.iter().map(encode_component).collect())
    }

    fn exp(nb: &[u32]) -> Expectation<'_> {
        Expectation { run_id: 7, step: 3, iteration: 1, owner: 2, neighbours: nb, capacity: 4, format: GM }
    }

    #[test]
    fn layout_is_fixed() {
        // six f64 and the u64 label; the v1 header plus the algorithm and a reserved u32, and
        // since v3 the sender's viewpoint (three f64). The component layout is that of v2.
        assert_eq!(COMPONENT_BYTES, 56);
        assert_eq!(core::mem::size_of::<MapHeader>(), 80);
        assert_eq!(unsafe { <MapHeader as ZeroCopySend>::type_name() }, "dmvslam.MapHeader.v3");
        assert_eq!(unsafe { <WireComponent as ZeroCopySend>::type_name() }, "dmvslam.WireComponent.v2");
        assert_eq!(WIRE_VERSION, 3);
    }

    #[test]
    fn the_viewpoint_travels_in_the_header() {
        let mut m = map();
        let (h, w) = wire(&m);
        assert_eq!((h.flags & FLAG_VIEWPOINT, h.view_x, h.view_y, h.view_theta), (0, 0.0, 0.0, 0.0));
        assert_eq!(decode_map(&h, &w).viewpoint, None);
        m.viewpoint = Some(Pose::new(-0.1 - 0.2, 1e300, -std::f64::consts::PI));
        let (h, w) = wire(&m);
        assert_eq!(h.flags, FLAG_VIEWPOINT);
        assert_eq!(validate(&h, &w, &exp(&[2])), Ok(()));
        let back = decode_map(&h, &w);
        assert_eq!(back, m, "bit-exact, the viewpoint included");
        assert_eq!(WireMap::of_sample(&h, &w).viewpoint, Some(Pose::new(-0.1 - 0.2, 1e300, -std::f64::consts::PI)));
        // the digest is over Δ and the components only
        assert_eq!(map_digest(&back), map_digest(&map()));
        // a final map keeps both flags
        let fin = header_for(&m, GM.algorithm, 7, 2, 3, 1, FLAG_FINAL);
        assert_eq!(fin.flags, FLAG_FINAL | FLAG_VIEWPOINT);
    }

    #[test]
    fn a_bad_viewpoint_is_rejected() {
        let mut m = map();
        m.viewpoint = Some(Pose::new(1.0, 2.0, 0.5));
        let (h, w) = wire(&m);
        let e = exp(&[2]);
        assert_eq!(validate(&MapHeader { view_y: f64::NAN, ..h }, &w, &e), Err(RejectReason::NonFinite));
        assert_eq!(validate(&MapHeader { view_theta: f64::INFINITY, ..h }, &w, &e), Err(RejectReason::NonFinite));
        // view fields without the flag, or a flag this version does not know: a later layout
        assert_eq!(validate(&MapHeader { flags: 0, ..h }, &w, &e), Err(RejectReason::BadVersion));
        assert_eq!(validate(&MapHeader { flags: FLAG_VIEWPOINT | 4, ..h }, &w, &e), Err(RejectReason::BadVersion));
        let (plain, _) = wire(&map());
        assert_eq!(validate(&MapHeader { view_x: -0.0, ..plain }, &w, &e), Err(RejectReason::BadVersion));
    }

    #[test]
    fn round_trip_is_bit_exact() {
        let m = map();
        check_encodable(&m, 4).unwrap();
        let (h, w) = wire(&m);
        let back = decode_map(&h, &w);
        assert_eq!(map_digest(&back), map_digest(&m));
        for (a, b) in back.components.iter().zip(&m.components) {
            for (x, y) in a.cov.iter().zip(b.cov.iter()) {
                assert_eq!(x.to_bits(), y.to_bits());
            }
            assert_eq!(a.weight.to_bits(), b.weight.to_bits());
            assert_eq!(a.mean.x.to_bits(), b.mean.x.to_bits());
            assert_eq!(a.mean.y.to_bits(), b.mean.y.to_bits());
        }
        assert_eq!(back.delta.to_bits(), m.delta.to_bits());
        assert_eq!(validate(&h, &w, &exp(&[0, 2])), Ok(()));
        // unlabelled: the digest of the wire form is that of the map
        assert!(w.iter().all(|c| c.label == NO_LABEL));
        assert_eq!(WireMap::of_sample(&h, &w).digest(), map_digest(&m));
    }

    #[test]
    fn encoding_refuses_lossy_maps() {
        let mut m = map();
        m.components[1].cov[(1, 0)] = -1.0000001e-6;
        assert!(matches!(check_encodable(&m, 4), Err(EncodeError::AsymmetricCovariance { index: 1, .. })));
        assert!(matches!(check_encodable(&map(), 1), Err(EncodeError::OverCapacity { len: 2, capacity: 1 })));
    }

    #[test]
    fn every_defect_is_named() {
        let m = map();
        let nb = [0u32, 2];
        let check = |f: &dyn Fn(&mut MapHeader, &mut Vec<WireComponent>), want: RejectReason| {
            let (mut h, mut w) = wire(&m);
            f(&mut h, &mut w);
            assert_eq!(validate(&h, &w, &exp(&nb)), Err(want), "{want:?}");
        };
        check(&|h, _| h.version = 1, RejectReason::BadVersion);
        check(&|h, _| h.reserved = 1, RejectReason::BadVersion);
        check(&|h, _| h.algorithm = 3, RejectReason::WrongAlgorithm);
        check(&|h, _| h.algorithm = STANDIN_ALGORITHM, RejectReason::WrongAlgorithm);
        check(&|_, w| w[1].label = 7, RejectReason::BadLabel);
        check(&|h, _| h.count = 5, RejectReason::OverCapacity);
        check(
            &|h, w| {
                w.extend([w[0]; 3]);
                h.count = 5
            },
            RejectReason::OverCapacity,
        );
        check(&|h, _| h.count = 1, RejectReason::CountMismatch);
        check(&|h, _| h.run_id = 8, RejectReason::WrongRun);
        check(&|h, _| h.agent = 5, RejectReason::NotNeighbour);
        check(&|h, _| h.agent = 0, RejectReason::SenderMismatch);
        check(&|h, _| h.step = 2, RejectReason::WrongRound);
        check(&|h, _| h.iteration = 0, RejectReason::WrongRound);
        check(&|h, _| h.flags = FLAG_FINAL, RejectReason::WrongRound);
        check(&|_, w| w[0].mean_y = f64::NAN, RejectReason::NonFinite);
        check(&|_, w| w[1].cov_xy = f64::INFINITY, RejectReason::NonFinite);
        check(&|h, _| h.delta = f64::NAN, RejectReason::NonFinite);
        check(&|_, w| w[0].weight = -0.0 - 1e-9, RejectReason::NegativeWeight);
        check(&|h, _| h.delta = -1.0, RejectReason::NegativeWeight);
        check(&|_, w| w[0].cov_xy = 5.0, RejectReason::BadCovariance);
        check(&|_, w| w[0].cov_xx = 0.0, RejectReason::BadCovariance);
        check(
            &|_, w| {
                w[0].cov_xx = -1.0;
                w[0].cov_yy = -1.0;
                w[0].cov_xy = 0.0
            },
            RejectReason::BadCovariance,
        );
    }

    #[test]
    fn reason_keys_are_distinct() {
        let keys: std::collections::BTreeSet<_> = RejectReason::ALL.iter().map(|r| r.key()).collect();
        assert_eq!(keys.len(), RejectReason::COUNT);
        for (i, r) in RejectReason::ALL.iter().enumerate() {
            assert_eq!(r.index(), i);
        }
    }
}
