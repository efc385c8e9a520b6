//! The records of a run log: plain serde structs with readable field names, one JSON message
//! per record, one MCAP channel per stream (see [`crate::writer`] for the channel list).
//!
//! # f64 values round-trip bit-exactly
//! Every `f64` is written by `serde_json` (shortest round-trip formatting, ryu) and read back
//! with `serde_json`'s `float_roundtrip` parser, so `x.to_bits()` survives the log for every
//! finite `x`, including `-0.0`, subnormals and `±f64::MAX` (property-tested in `tests/`).
//! JSON has no NaN or infinity (`serde_json` would silently write `null`), so the writer
//! rejects a record holding one with [`crate::writer::RecordError::NonFinite`], naming the
//! field: a non-finite estimate is a bug to be caught where it is produced, not logged.
//!
//! Time `t` is the step index (0-based); seconds are `t · dt` with `dt` from [`RunHeader`].

use dmv_agent::{Component, Control, GmMap, Measurement, Pose};
use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// Version of the record layout below; bumped on any incompatible change. Version 3 added
/// `null` scores (a step with no truth to score against: datasets), the per-vehicle
/// `has_pose` of `/truth`, the header's `initial_poses` and `dataset`, and `/run_end`.
pub const FORMAT_VERSION: u32 = 3;
/// The oldest format version the reader still reads (every version-2 log is a version-3 log
/// without the additions).
pub const OLDEST_READABLE_VERSION: u32 = 2;

/// How the run was executed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunMode {
    /// `dmvslam run`: the in-process team (the reference execution).
    InProcess,
    /// `dmvslam launch`: one process per vehicle over iceoryx2.
    MultiProcess,
}

/// Written once, first, on `/header`: everything needed to re-run the estimators.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunHeader {
    /// [`FORMAT_VERSION`] of the writer.
    pub format_version: u32,
    pub scenario_name: String,
    /// The full scenario TOML, verbatim.
    pub scenario_text: String,
    pub seed: u64,
    /// Consensus iterations L per step.
    pub consensus_steps: usize,
    /// The topology script, verbatim, when the run used one.
    pub topology_text: Option<String>,
    pub mode: RunMode,
    /// The run id of a `launch` (16 hex digits); `null` for the in-process team. Absent in
    /// logs written before it existed, which read as `None`.
    #[serde(default)]
    pub run_id: Option<String>,
    pub dmvslam_version: String,
    /// Number of vehicles N; vehicle ids are `0..N`.
    pub vehicles: usize,
    /// Number of steps the run was configured for (a killed run logs fewer).
    pub steps: u64,
    /// Sampling interval T \[s\]; the MCAP log time of step `t` is `t · round(dt · 10⁹)` ns.
    pub dt: f64,
    /// Each vehicle's scan at its initial pose, before step 0 (empty when the scenario has
    /// none); added in format version 2.
    pub initial_scans: Vec<Vec<Measurement>>,
    /// Each vehicle's initial pose (added in version 3; empty in older logs). A replay of a
    /// dataset run starts the vehicles here instead of reading the dataset again.
    #[serde(default)]
    pub initial_poses: Vec<Pose>,
    /// The dataset the inputs came from, `null` for a simulation (added in version 3).
    #[serde(default)]
    pub dataset: Option<DatasetInfo>,
}

/// Where a dataset run's inputs came from and how it is scored. The inputs themselves are on
/// `/inputs` and the truth on `/truth` and `/truth_map`, so a replay never reads the folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetInfo {
    /// `mrclam` or `victoria-park`.
    pub kind: String,
    /// The folder the run read (after `--dataset DIR`).
    pub dir: String,
    /// Whether some step has a truth pose (localization is scored).
    pub scores_pose: bool,
    /// What the run's report said about the data and its scoring.
    pub notes: Vec<String>,
}

/// The inputs of one vehicle in one step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VehicleInputs {
    pub id: usize,
    /// Odometry u_{t-1} (54).
    pub control: Control,
    /// The scan Z_t (59), clutter included.
    pub measurements: Vec<Measurement>,
}

/// `/inputs`: what every vehicle received in step `t`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepInputs {
    pub t: u64,
    pub vehicles: Vec<VehicleInputs>,
}

/// The consensus weights one vehicle used in step `t`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConsensusWeights {
    pub id: usize,
    /// Weight of its own map, `ω^{r,r}`.
    pub own: f64,
    /// `(neighbour id, ω^{r,s})`, sorted by id.
    pub neighbours: Vec<(usize, f64)>,
}

/// `/adjacency`: the links that were up in step `t` and the weights derived from them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Adjacency {
    pub t: u64,
    /// Undirected links `(a, b)` with `a < b`.
    pub edges: Vec<(usize, usize)>,
    pub weights: Vec<ConsensusWeights>,
}

/// A Gaussian component `w N(m; (mx, my), [[pxx, pxy], [pxy, pyy]])` (13). The covariance is
/// symmetric by construction in the estimator, so one off-diagonal entry is stored; conversion
/// from a [`Component`] refuses a covariance that is not exactly symmetric.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ComponentRecord {
    pub w: f64,
    pub mx: f64,
    pub my: f64,
    pub pxx: f64,
    pub pxy: f64,
    pub pyy: f64,
}

/// A component whose covariance has `P[0,1] != P[1,0]` (bitwise), which one `pxy` cannot hold.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("covariance is not exactly symmetric: P[0,1] = {p01:e}, P[1,0] = {p10:e}")]
pub struct AsymmetricCovariance {
    pub p01: f64,
    pub p10: f64,
}

impl ComponentRecord {
    /// The record of `c`; fails unless `c.cov` is exactly symmetric (bit for bit).
    pub fn from_component(c: &Component) -> Result<Self, AsymmetricCovariance> {
        let (p01, p10) = (c.cov[(0, 1)], c.cov[(1, 0)]);
        if p01.to_bits() != p10.to_bits() {
            return Err(AsymmetricCovariance { p01, p10 });
        }
        Ok(Self { w: c.weight, mx: c.mean.x, my: c.mean.y, pxx: c.cov[(0, 0)], pxy: p01, pyy: c.cov[(1, 1)] })
    }

    #[must_use]
    pub fn to_component(&self) -> Component {
        Component {
            weight: self.w,
            mean: Vector2::new(self.mx, self.my),
            cov: Matrix2::new(self.pxx, self.pxy, self.pxy, self.pyy),
        }
    }
}

/// Records of every component of `comps`, in order.
pub fn component_records(comps: &[Component]) -> Result<Vec<ComponentRecord>, AsymmetricCovariance> {
    comps.iter().map(ComponentRecord::from_component).collect()
}

/// `/maps`: one map buffer published by `vehicle` in consensus round `round` of step `t`.
///
/// Round `ℓ ∈ 0..L` is the map the vehicle published at the start of consensus iteration `ℓ`
/// (its prior for `ℓ = 0`, the result of iteration `ℓ − 1` after that), whether or not it had a
/// neighbour to receive it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapMessage {
    pub t: u64,
    pub round: u32,
    pub vehicle: usize,
    /// The uniform term Δ of `D(m) = G(m) + Δ` (26).
    pub delta: f64,
    pub components: Vec<ComponentRecord>,
    /// The publisher's pose estimate sent with the map (`GmMap::viewpoint`), `null` if none;
    /// absent in logs written before it was recorded.
    #[serde(default)]
    pub viewpoint: Option<Pose>,
}

impl MapMessage {
    /// The message for `map`; fails on a covariance that is not exactly symmetric.
    pub fn from_map(t: u64, round: u32, vehicle: usize, map: &GmMap) -> Result<Self, AsymmetricCovariance> {
        Ok(Self {
            t,
            round,
            vehicle,
            delta: map.delta,
            components: component_records(&map.components)?,
            viewpoint: map.viewpoint,
        })
    }

    #[must_use]
    pub fn to_map(&self) -> GmMap {
        GmMap {
            components: self.components.iter().map(ComponentRecord::to_component).collect(),
            delta: self.delta,
            viewpoint: self.viewpoint,
        }
    }
}

/// `/estimates`: the estimate of `vehicle` after step `t`: the pose (10)/(7) and the map its
/// landmarks are extracted from (the MAP particle's, (12); the broadcast `D̂` is on `/maps`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    pub t: u64,
    pub vehicle: usize,
    pub pose: Pose,
    /// Effective sample size of the particle weights before resampling.
    pub ess: f64,
    /// Largest normalised particle weight.
    pub max_weight: f64,
    pub resampled: bool,
    /// Δ of the estimated map PHD.
    pub delta: f64,
    pub components: Vec<ComponentRecord>,
}

impl Estimate {
    /// The estimated map PHD `Σ w N(·) + Δ` of this record.
    #[must_use]
    pub fn to_map(&self) -> GmMap {
        GmMap {
            components: self.components.iter().map(ComponentRecord::to_component).collect(),
            delta: self.delta,
            viewpoint: None,
        }
    }
}

/// `/metrics`: performance of `vehicle` in step `t`. The `*_ms` fields are wall-clock and are
/// never compared by replay; everything else is deterministic.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub t: u64,
    pub vehicle: usize,
    /// `‖p̂ − p‖` \[m\]; NaN (`null` in the log) when the step has no truth pose (datasets).
    #[serde(with = "nan_as_null")]
    pub position_error: f64,
    /// OSPA map distance (c, p of the scenario) \[m\]; NaN (`null`) when the scenario has no
    /// landmark truth (Victoria Park).
    #[serde(with = "nan_as_null")]
    pub ospa: f64,
    /// Wall time of the local step (Algorithm 1) \[ms\].
    pub local_ms: f64,
    /// Wall time of the L fusion iterations \[ms\].
    pub fusion_ms: f64,
    /// Bytes broadcast in this step in the paper's convention (6 reals × 4 bytes per component).
    pub bytes_sent: u64,
}

/// `/truth`: ground truth of step `t` (absent in datasets without it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    pub t: u64,
    /// True pose of each vehicle, indexed by vehicle id (where `has_pose` is false, the last
    /// known one, not scored).
    pub poses: Vec<Pose>,
    /// Whether `poses[i]` is a truth pose at this step: always in simulation; in a dataset only
    /// where it has ground truth (MRCLAM Dataset1: never; Victoria Park: at GPS fixes). Empty in
    /// logs before version 3, meaning every pose.
    #[serde(default)]
    pub has_pose: Vec<bool>,
    /// Indices into [`TruthMap::landmarks`] inside each vehicle's field of view, by vehicle id.
    pub landmarks_in_view: Vec<Vec<usize>>,
}

impl Truth {
    /// Whether vehicle `i`'s pose is a truth pose at this step.
    #[must_use]
    pub fn has_pose(&self, i: usize) -> bool {
        self.has_pose.get(i).copied().unwrap_or(self.has_pose.is_empty())
    }
}

/// `/run_end`: the last record of a finished log, after the last step: whether the run
/// recorded every configured step, and if not why it ended early; and the buffers the recorder
/// rejected (`launch --record`: invalid or forged maps and step records, by reason). A log
/// without it was cut (the writer was killed) or is older than version 3.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunEnd {
    /// Steps recorded (complete steps in the log).
    pub steps: u64,
    /// Whether every configured step was recorded.
    pub complete: bool,
    /// Why the recording ended early (`null` when complete).
    pub reason: Option<String>,
    /// Rejected buffers by reason (`map.<reason>`, `record.<reason>`), only reasons seen.
    pub rejected: std::collections::BTreeMap<String, u64>,
}

/// Serde of a score that may be NaN ("not scored"): NaN is written as `null` (JSON has no NaN)
/// and `null` reads back as NaN; every other value as a number, bit-exactly.
pub mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_nan() {
            s.serialize_none()
        } else {
            s.serialize_some(v)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

/// A point in the plane \[m\].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
}

/// `/truth_map`: the true landmarks, written once after the header when known.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthMap {
    pub landmarks: Vec<Point>,
}

impl TruthMap {
    /// The landmark positions as vectors (for OSPA against an estimate).
    #[must_use]
    pub fn positions(&self) -> Vec<Vector2<f64>> {
        self.landmarks.iter().map(|p| Vector2::new(p.x, p.y)).collect()
    }
}

/// `/step_end`: the end-of-step marker, written by [`crate::writer::LogWriter::end_step`] with
/// the number of records of each stream in the step. A step is *complete* when its marker has
/// been read and the counts match; a reader keeps only complete steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct StepEnd {
    pub t: u64,
    pub inputs: u32,
    pub adjacency: u32,
    pub maps: u32,
    pub estimates: u32,
    pub metrics: u32,
    pub truth: u32,
}

/// Everything logged in one step.
#[derive(Clone, Debug, PartialEq)]
pub struct StepRecord {
    pub t: u64,
    pub inputs: StepInputs,
    pub adjacency: Adjacency,
    /// In publication order (round, then vehicle, as written).
    pub maps: Vec<MapMessage>,
    pub estimates: Vec<Estimate>,
    pub metrics: Vec<Metrics>,
    pub truth: Option<Truth>,
}

/// A run log as read back: the header (absent only when the file is damaged before it), the
/// true map if any, and every complete step in order.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct RunLog {
    pub header: Option<RunHeader>,
    pub truth_map: Option<TruthMap>,
    pub steps: Vec<StepRecord>,
    /// The `/run_end` record, when the writer finished the log (version 3).
    pub end: Option<RunEnd>,
}

impl RunLog {
    /// Index of the last complete step, if any.
    #[must_use]
    pub fn last_step(&self) -> Option<u64> {
        self.steps.last().map(|s| s.t)
    }

    /// Sampling interval from the header, 1 s when there is no header.
    #[must_use]
    pub fn dt(&self) -> f64 {
        self.header.as_ref().map_or(1.0, |h| h.dt)
    }
}

/// Finds the first non-finite `f64` of a record, by field path (e.g. `components[3].pxy`).
pub trait CheckFinite {
    /// `Some((field path, value))` for the first NaN or infinity, in field order.
    fn first_non_finite(&self) -> Option<(String, f64)>;
}

fn check(path: &str, v: f64) -> Option<(String, f64)> {
    (!v.is_finite()).then(|| (path.to_string(), v))
}

fn check_pose(path: &str, p: &Pose) -> Option<(String, f64)> {
    check(&format!("{path}.x"), p.x)
        .or_else(|| check(&format!("{path}.y"), p.y))
        .or_else(|| check(&format!("{path}.theta"), p.theta))
}

fn check_components(path: &str, comps: &[ComponentRecord]) -> Option<(String, f64)> {
    comps.iter().enumerate().find_map(|(i, c)| {
        [("w", c.w), ("mx", c.mx), ("my", c.my), ("pxx", c.pxx), ("pxy", c.pxy), ("pyy", c.pyy)]
            .into_iter()
            .find_map(|(f, v)| check(&format!("{path}[{i}].{f}"), v))
    })
}

impl CheckFinite for RunEnd {
    fn first_non_finite(&self) -> Option<(String, f64)> {
        None
    }
}

impl CheckFinite for RunHeader {
    fn first_non_finite(&self) -> Option<(String, f64)> {
        check("dt", self.dt)
            .or_else(|| {
                self.initial_poses.iter().enumerate().find_map(|(i, p)| check_pose(&format!("initial_poses[{i}]"), p))
            })
            .or_else(|| {
                self.initial_scans.iter().enumerate().find_map(|(i, zs)| {
                    zs.iter().enumerate().find_map(|(j, z)| {
                        check(&format!("initial_scans[{i}][{j}].range"), z.range)
                            .or_else(|| check(&format!("initial_scans[{i}][{j}].bearing"), z.bearing))
                    })
                })
            })
    }
}

impl CheckFinite for StepInputs {
    fn first_non_finite(&self) -> Option<(String, f64)> {
        self.vehicles.iter().enumerate().find_map(|(i, v)| {
            check(&format!("vehicles[{i}].control.speed"), v.control.speed)
                .or_else(|| check(&format!("vehicles[{i}].control.turn_rate"), v.control.turn_rate))
                .or_else(|| {
                    v.measurements.iter().enumerate().find_map(|(j, z)| {
                        check(&format!("vehicles[{i}].measurements[{j}].range"), z.range)
                            .or_else(|| check(&format!("vehicles[{i}].measurements[{j}].bearing"), z.bearing))
                    })
                })
        })
    }
}

impl CheckFinite for Adjacency {
    fn first_non_finite(&self) -> Option<(String, f64)> {
        self.weights.iter().enumerate().find_map(|(i, w)| {
            check(&format!("weights[{i}].own"), w.own).or_else(|| {
                w.neighbours
                    .iter()
                    .enumerate()
                    .find_map(|(j, (_, v))| check(&format!("weights[{i}].neighbours[{j}][1]"), *v))
            })
        })
    }
}

impl CheckFinite for MapMessage {
    fn first_non_finite(&self) -> Option<(String, f64)> {
        check("delta", self.delta).or_else(|| check_components("components", &self.components))
    }
}

impl CheckFinite for Estimate {
    fn first_non_finite(&self) -> Option<(String, f64)> {
        check_pose("pose", &self.pose)
            .or_else(|| check("ess", self.ess))
            .or_else(|| check("max_weight", self.max_weight))
            .or_else(|| check("delta", self.delta))
            .or_else(|| check_components("components", &self.components))
    }
}

/// Like [`check`] for a score, where NaN means "not scored" (written as `null`).
fn check_score(path: &str, v: f64) -> Option<(String, f64)> {
    v.is_infinite().then(|| (path.to_string(), v))
}

impl CheckFinite for Metrics {
    fn first_non_finite(&self) -> Option<(String, f64)> {
        check_score("position_error", self.position_error)
            .or_else(|| check_score("ospa", self.ospa))
            .or_else(|| check("local_ms", self.local_ms))
            .or_else(|| check("fusion_ms", self.fusion_ms))
    }
}

impl CheckFinite for Truth {
    fn first_non_finite(&self) -> Option<(String, f64)> {
        self.poses.iter().enumerate().find_map(|(i, p)| check_pose(&format!("poses[{i}]"), p))
    }
}

impl CheckFinite for TruthMap {
    fn first_non_finite(&self) -> Option<(String, f64)> {
        self.landmarks.iter().enumerate().find_map(|(i, p)| {
            check(&format!("landmarks[{i}].x"), p.x).or_else(|| check(&format!("landmarks[{i}].y"), p.y))
        })
    }
}

impl CheckFinite for StepEnd {
    fn first_non_finite(&self) -> Option<(String, f64)> {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn component_record_round_trips_and_refuses_asymmetry() {
        let c = Component { weight: 0.7, mean: Vector2::new(1.5, -2.0), cov: Matrix2::new(2.0, 0.25, 0.25, 3.0) };
        let r = ComponentRecord::from_component(&c).unwrap();
        assert_eq!(r, ComponentRecord { w: 0.7, mx: 1.5, my: -2.0, pxx: 2.0, pxy: 0.25, pyy: 3.0 });
        assert_eq!(r.to_component(), c);
        let bad = Component { cov: Matrix2::new(2.0, 0.25, 0.250_000_000_000_000_06, 3.0), ..c };
        assert!(ComponentRecord::from_component(&bad).is_err());
        // -0.0 and 0.0 differ in bits: refused, since the log must be bit-exact.
        let signed = Component { cov: Matrix2::new(2.0, 0.0, -0.0, 3.0), ..c };
        assert!(ComponentRecord::from_component(&signed).is_err());
    }

    #[test]
    fn maps_convert_both_ways() {
        let c = Component { weight: 0.25, mean: Vector2::new(3.0, 4.0), cov: Matrix2::new(1.0, -0.5, -0.5, 2.0) };
        let map = GmMap { components: vec![c, c], delta: 1e-7, viewpoint: None };
        let m = MapMessage::from_map(2, 1, 3, &map).unwrap();
        assert_eq!((m.t, m.round, m.vehicle, m.components.len()), (2, 1, 3, 2));
        assert_eq!(m.to_map(), map);
        let e = Estimate {
            t: 2,
            vehicle: 3,
            pose: Pose::default(),
            ess: 1.0,
            max_weight: 1.0,
            resampled: false,
            delta: map.delta,
            components: component_records(&map.components).unwrap(),
        };
        assert_eq!(e.to_map(), map);
        let tm = TruthMap { landmarks: vec![Point { x: 1.0, y: -2.0 }] };
        assert_eq!(tm.positions(), vec![Vector2::new(1.0, -2.0)]);
    }

    #[test]
    fn non_finite_fields_are_named() {
        let mut m = MapMessage { t: 3, round: 0, vehicle: 1, delta: 1e-6, components: vec![], viewpoint: None };
        assert_eq!(m.first_non_finite(), None);
        m.components = vec![ComponentRecord { w: 1.0, mx: 0.0, my: 0.0, pxx: 1.0, pxy: f64::NAN, pyy: 1.0 }; 2];
        let (field, v) = m.first_non_finite().unwrap();
        assert_eq!(field, "components[0].pxy");
        assert!(v.is_nan());
        let e = Estimate {
            t: 0,
            vehicle: 0,
            pose: Pose::new(0.0, f64::INFINITY, 0.0),
            ess: 1.0,
            max_weight: 1.0,
            resampled: false,
            delta: 0.0,
            components: vec![],
        };
        assert_eq!(e.first_non_finite(), Some(("pose.y".to_string(), f64::INFINITY)));
        let inputs = StepInputs {
            t: 0,
            vehicles: vec![VehicleInputs {
                id: 0,
                control: Control::new(1.0, 0.0),
                measurements: vec![Measurement::new(1.0, 0.0), Measurement::new(2.0, f64::NEG_INFINITY)],
            }],
        };
        assert_eq!(inputs.first_non_finite().unwrap().0, "vehicles[0].measurements[1].bearing");
    }
}
