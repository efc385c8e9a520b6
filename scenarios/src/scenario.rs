//! Scenario files (TOML): the world (area, landmarks, noise, sensor), the vehicles and their
//! plans, the communication range, and each vehicle's filter configuration.
//!
//! # Format
//! ```toml
//! name = "example"            # optional, defaults to the file stem
//! seed = 1                    # simulation seed (mixed with the trial number, see sim.rs)
//! dt = 1.0                    # sampling interval T [s]
//! steps = 600                 # number of simulated steps
//! comm_range = 300.0          # T_d [m]: link (a, b) iff distance < T_d
//! consensus_weights = { laplacian = 0.0625 }  # optional: π^rs = ε (Π = I − εΛ, Remark 1);
//!                             # default "metropolis" (π^rs = 1 / (1 + max(d_r, d_s))); or
//!                             # { laplacian_per_step = ε }: ε / L in each of L iterations
//! area = { x = [0.0, 900.0], y = [0.0, 900.0] }
//! landmarks = { count = 85, seed = 7 }      # or landmarks = [[x, y], ...]
//! odometry = { sigma_speed = 0.025, sigma_turn = 0.02 }          # σ_δ [m/s], σ_Ω [rad/s]
//! # σ_d [m], σ_φ, P_D, κ; optional bearing_offset (default 0) and initial_scan (default true:
//! # every vehicle scans once at its known initial pose before moving)
//! sensor = { sigma_range = 1.0, sigma_bearing = { deg = 0.5 }, detection_probability = 0.98, clutter_intensity = 0.0075 }
//! fov = { min_range = 0.0, max_range = 150.0, min_bearing = { deg = -90 }, max_bearing = { deg = 90 } }
//!
//! [[vehicles]]
//! id = 0                                   # optional; must equal the 0-based position
//! initial_pose = { x = 50.0, y = 50.0, theta = { deg = 90 } }
//! controls = [ { steps = 100, speed = 4.0 },                     # turn_rate defaults to 0
//!              { steps = 16, speed = 4.0, turn = { deg = 90 } } ] # or turn_rate [rad/s]
//! repeat = 6                               # optional: the list is repeated (default 1)
//!
//! [[vehicles]]
//! initial_pose = { x = 850.0, y = 50.0, theta = 3.14159 }
//! waypoints = [[450.0, 450.0], [850.0, 850.0]]
//! speed = 4.0                              # required with waypoints
//! max_turn_rate = 0.1                      # optional, rad/s (default 0.1)
//! loop = true                              # optional (default false: stop at the last)
//!
//! [filter]                                 # optional: a dmv_agent::FilterConfig
//! particles = 100
//! ```
//! Angles (`theta`, `sigma_turn`, `sigma_bearing`, `bearing_offset`, FoV bearings, `turn`,
//! `turn_rate`, `max_turn_rate`) are radians when bare numbers, or `{ deg = .. }` /
//! `{ rad = .. }`. The `[filter]` table is plain `FilterConfig` (radians only).
//!
//! A control list longer than `steps` is truncated; a shorter one is an error. Waypoint
//! plans are converted by [`crate::controls::follow_waypoints`].
//!
//! # The filter's defaults come from the world
//! Keys missing from `[filter]` are filled in this order: first `FilterConfig::default()`
//! (the paper-sim parameters), then overwritten by the world of this file — `motion` =
//! `{ dt, odometry.sigma_speed, odometry.sigma_turn }`, `sensor` = the sensor's sigmas and
//! bearing offset, `fov` = the world FoV, `detection_probability` and `clutter_intensity` =
//! the sensor's, and `delta` = landmark count / area (when there are landmarks) — and then by
//! whatever `[filter]` spells out, key by key (so `[filter.sensor] sigma_range = 2.0`
//! changes only that). A filter thus matches the simulated world unless the file says
//! otherwise. `filter.motion.dt`, if given, must equal `dt`.

use crate::controls::{expand_segments, follow_waypoints, Pursuit, Segment};
use crate::raw::{RawScenario, RawVehicle};
use crate::spans::{join, SpanIndex};
use dmv_agent::config::ConfigError;
use dmv_agent::{Control, FieldOfView, FilterConfig, Pose, RangeBearingModel, UnicycleModel};
use nalgebra::Vector2;
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The text of the embedded paper-sim scenario (Section VII-A).
pub const PAPER_SIM_TOML: &str = include_str!("../data/paper-sim.toml");

/// The text of the embedded MRCLAM scenario (Section VII-B).
pub const MRCLAM_TOML: &str = include_str!("../data/mrclam.toml");
/// The text of the embedded Victoria Park scenario (Section VII-C).
pub const VICTORIA_PARK_TOML: &str = include_str!("../data/victoria-park.toml");
/// The text of the embedded shared-loop scenario: paper-sim's world with the four robots on one
/// shared loop (not in the paper; its file says why).
pub const SHARED_LOOP_TOML: &str = include_str!("../data/shared-loop.toml");

const EMBEDDED: &[(&str, &str)] = &[
    ("paper-sim", PAPER_SIM_TOML),
    ("mrclam", MRCLAM_TOML),
    ("victoria-park", VICTORIA_PARK_TOML),
    ("shared-loop", SHARED_LOOP_TOML),
];

/// OSPA cutoff c \[m\] when a scenario names none (Section VII-A).
pub const DEFAULT_OSPA_CUTOFF: f64 = 20.0;

/// Longest run a scenario may ask for (controls are expanded up front).
pub const MAX_STEPS: usize = 10_000_000;

/// Bound on the mean clutter count per scan, κ · FoV area in (r, φ).
pub const MAX_CLUTTER_PER_SCAN: f64 = 10_000.0;

/// Names accepted by [`load`] without a file, in the order of the embedded table.
#[must_use]
pub fn embedded_names() -> Vec<&'static str> {
    EMBEDDED.iter().map(|(name, _)| *name).collect()
}

/// The axis-aligned rectangle the world lives in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Area {
    pub min_x: f64,
    pub max_x: f64,
    pub min_y: f64,
    pub max_y: f64,
}

impl Area {
    /// Whether `p` lies inside (boundary included).
    #[must_use]
    pub fn contains(&self, p: &Vector2<f64>) -> bool {
        p.x >= self.min_x && p.x <= self.max_x && p.y >= self.min_y && p.y <= self.max_y
    }

    /// Area in m².
    #[must_use]
    pub fn area(&self) -> f64 {
        (self.max_x - self.min_x) * (self.max_y - self.min_y)
    }
}

/// The truth side of the simulation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldModel {
    /// Motion model (54); `sigma_speed`, `sigma_turn` are the odometry noise σ_δ, σ_Ω.
    pub motion: UnicycleModel,
    /// Range-bearing sensor (59) with noise σ_d, σ_φ.
    pub sensor: RangeBearingModel,
    /// Field of view (15).
    pub fov: FieldOfView,
    /// P_D inside the FoV.
    pub detection_probability: f64,
    /// Clutter intensity κ in measurement space (r, φ).
    pub clutter_intensity: f64,
    /// Each vehicle scans once at its known initial pose, before the first motion (see
    /// `dmv_agent::slam::Vehicle::observe_initial`).
    pub initial_scan: bool,
}

/// One vehicle: its start and one control per step.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleSpec {
    pub id: usize,
    pub initial_pose: Pose,
    /// One per step (`steps` of them), expanded from segments or waypoints.
    pub controls: Vec<Control>,
}

/// A loaded, validated scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    pub name: String,
    /// The full text it was parsed from (recorded in run logs).
    pub source: String,
    /// `embedded:<name>` or the file path.
    pub origin: String,
    pub seed: u64,
    pub dt: f64,
    pub steps: usize,
    pub area: Area,
    pub landmarks: Vec<Vector2<f64>>,
    pub vehicles: Vec<VehicleSpec>,
    pub world: WorldModel,
    /// T_d (m).
    pub comm_range: f64,
    /// How the consensus weights π^rs follow from each step's links (`consensus_weights`,
    /// Metropolis by default); valid for the team's size.
    pub consensus_weights: dmv_agent::WeightRule,
    /// OSPA cutoff c \[m\] for the map score (`ospa_cutoff`, default 20 as in Section VII-A).
    pub ospa_cutoff: f64,
    pub filter: FilterConfig,
    /// The dataset the inputs come from (`[dataset]`), or `None` for the simulator; see
    /// [`crate::trial_inputs`].
    pub dataset: Option<std::sync::Arc<crate::dataset_source::DatasetSource>>,
}

/// Why a scenario could not be loaded. Every variant but `Io` names origin, line and field.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The name is not embedded and no readable file has that path.
    #[error("{path}: cannot read scenario file: {source} (embedded scenarios: {embedded})")]
    Io {
        path: String,
        embedded: String,
        #[source]
        source: std::io::Error,
    },
    /// The text is not valid TOML.
    #[error("{origin}:{line}:{column}: TOML syntax error{}: {message}", near.as_ref().map(|k| format!(" near `{k}`")).unwrap_or_default())]
    Syntax { origin: String, line: usize, column: usize, near: Option<String>, message: String },
    /// A key of the wrong type, an unknown key or a missing one.
    #[error("{origin}:{line}:{column}: field `{field}`: {message}")]
    Field { origin: String, line: usize, column: usize, field: String, message: String },
    /// A value that parses but is out of range or inconsistent with the rest.
    #[error("{origin}:{line}:{column}: field `{field}`: {reason}")]
    Invalid { origin: String, line: usize, column: usize, field: String, reason: String },
    /// The filter configuration failed `FilterConfig::validate`.
    #[error("{origin}:{line}:{column}: field `{field}`: {source}")]
    Filter {
        origin: String,
        line: usize,
        column: usize,
        field: String,
        #[source]
        source: ConfigError,
    },
}

impl ScenarioError {
    /// The 1-based line the error points at, when it has one.
    #[must_use]
    pub fn line(&self) -> Option<usize> {
        match self {
            Self::Io { .. } => None,
            Self::Syntax { line, .. }
            | Self::Field { line, .. }
            | Self::Invalid { line, .. }
            | Self::Filter { line, .. } => Some(*line),
        }
    }

    /// The field (key path) the error is about, when known.
    #[must_use]
    pub fn field(&self) -> Option<&str> {
        match self {
            Self::Io { .. } => None,
            Self::Syntax { near, .. } => near.as_deref(),
            Self::Field { field, .. } | Self::Invalid { field, .. } | Self::Filter { field, .. } => Some(field),
        }
    }
}

/// Loads an embedded scenario by name, a generated team `team-<N>` ([`crate::generator`]), or
/// else a file by path.
pub fn load(name_or_path: &str) -> Result<Scenario, ScenarioError> {
    load_with(name_or_path, None)
}

/// [`load`], with the folder of a dataset scenario replaced by `dataset` (`--dataset DIR`).
pub fn load_with(name_or_path: &str, dataset: Option<&std::path::Path>) -> Result<Scenario, ScenarioError> {
    if let Some(n) = crate::generator::team_size_of(name_or_path) {
        if !std::path::Path::new(name_or_path).exists() {
            return crate::generator::team(n);
        }
    }
    if let Some((name, text)) = EMBEDDED.iter().find(|(n, _)| *n == name_or_path) {
        return parse_with(text, &format!("embedded:{name}"), dataset);
    }
    let text = std::fs::read_to_string(name_or_path).map_err(|source| ScenarioError::Io {
        path: name_or_path.to_owned(),
        embedded: embedded_names().join(", "),
        source,
    })?;
    parse_with(&text, name_or_path, dataset)
}

/// Parses and validates scenario text; `origin` names it in errors.
pub fn parse(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
    parse_with(text, origin, None)
}

/// [`parse`], with the folder of a dataset scenario replaced by `dataset`. A dataset scenario
/// reads its dataset here.
pub fn parse_with(text: &str, origin: &str, dataset: Option<&std::path::Path>) -> Result<Scenario, ScenarioError> {
    parse_inputs(text, origin, Inputs::Folder(dataset))
}

/// [`parse`] for a replay: a dataset scenario takes its vehicles and truth from what the run
/// log recorded (`recorded`) instead of reading the dataset folder, which may have moved or
/// been another one (`--dataset DIR`). Its [`VehicleSpec::controls`] are empty and its
/// dataset holds no steps: the recorded inputs drive the replay. A simulated scenario parses
/// as with [`parse`].
pub fn parse_recorded(
    text: &str,
    origin: &str,
    recorded: &crate::dataset_source::RecordedDataset,
) -> Result<Scenario, ScenarioError> {
    parse_inputs(text, origin, Inputs::Recorded(recorded))
}

/// The one parser behind [`parse_with`] and [`parse_recorded`]: syntax with line and column,
/// fields by span, then the scenario with a dataset's inputs from `inputs`.
fn parse_inputs(text: &str, origin: &str, inputs: Inputs<'_>) -> Result<Scenario, ScenarioError> {
    let index = SpanIndex::parse(text).map_err(|e| ScenarioError::Syntax {
        origin: origin.to_owned(),
        line: e.at.line,
        column: e.at.column,
        near: e.near,
        message: e.message,
    })?;
    let ctx = Ctx { origin, index: &index };
    let raw: RawScenario = toml::from_str(text).map_err(|e| ctx.serde_error(e.span(), e.message()))?;
    build(&ctx, text, raw, inputs)
}

/// Where a dataset scenario's data comes from.
#[derive(Clone, Copy)]
enum Inputs<'a> {
    /// Its folder (replaced by `--dataset DIR` when given).
    Folder(Option<&'a std::path::Path>),
    /// A run log.
    Recorded(&'a crate::dataset_source::RecordedDataset),
}

/// Error construction with positions.
pub(crate) struct Ctx<'a> {
    pub origin: &'a str,
    pub index: &'a SpanIndex,
}

impl Ctx<'_> {
    pub fn invalid(&self, field: &str, reason: impl Into<String>) -> ScenarioError {
        let at = self.index.locate(field);
        ScenarioError::Invalid {
            origin: self.origin.to_owned(),
            line: at.line,
            column: at.column,
            field: field.to_owned(),
            reason: reason.into(),
        }
    }

    /// A serde error: the field is the innermost key around the span, plus the key a
    /// "missing field `x`" message names.
    pub fn serde_error(&self, span: Option<std::ops::Range<usize>>, message: &str) -> ScenarioError {
        let (at, field) = self.index.serde_location(span, message);
        ScenarioError::Field {
            origin: self.origin.to_owned(),
            line: at.line,
            column: at.column,
            field,
            message: message.trim().to_owned(),
        }
    }
}

fn build(ctx: &Ctx, text: &str, raw: RawScenario, inputs: Inputs<'_>) -> Result<Scenario, ScenarioError> {
    let finite = |v: f64| v.is_finite();
    if !(raw.dt.is_finite() && raw.dt > 0.0) {
        return Err(ctx.invalid("dt", format!("must be positive and finite, got {}", raw.dt)));
    }
    if let Some(steps) = raw.steps {
        if steps == 0 || steps > MAX_STEPS {
            return Err(ctx.invalid("steps", format!("must be in 1..={MAX_STEPS}, got {steps}")));
        }
    }
    if raw.comm_range.is_nan() || raw.comm_range < 0.0 {
        return Err(ctx.invalid("comm_range", format!("must be non-negative, got {}", raw.comm_range)));
    }
    let [min_x, max_x] = raw.area.x;
    let [min_y, max_y] = raw.area.y;
    if !(finite(min_x) && finite(max_x) && min_x < max_x) {
        return Err(ctx.invalid("area.x", format!("must be [min, max] with min < max, got [{min_x}, {max_x}]")));
    }
    if !(finite(min_y) && finite(max_y) && min_y < max_y) {
        return Err(ctx.invalid("area.y", format!("must be [min, max] with min < max, got [{min_y}, {max_y}]")));
    }
    let area = Area { min_x, max_x, min_y, max_y };
    let ospa_cutoff = raw.ospa_cutoff.unwrap_or(DEFAULT_OSPA_CUTOFF);
    if !(ospa_cutoff.is_finite() && ospa_cutoff > 0.0) {
        return Err(ctx.invalid("ospa_cutoff", format!("must be positive and finite, got {ospa_cutoff}")));
    }
    let world = world(ctx, &raw)?;
    let (steps, landmarks, vehicles, dataset) = match &raw.dataset {
        None => {
            let steps = raw.steps.ok_or_else(|| ctx.invalid("steps", "missing: a simulated scenario needs `steps`"))?;
            let spec = raw
                .landmarks
                .as_ref()
                .ok_or_else(|| ctx.invalid("landmarks", "missing: a simulated scenario needs `landmarks`"))?;
            let landmarks = landmarks(ctx, spec, &area)?;
            if raw.vehicles.is_empty() {
                return Err(ctx.invalid("vehicles", "at least one [[vehicles]] entry is required"));
            }
            let vehicles = raw
                .vehicles
                .iter()
                .enumerate()
                .map(|(i, v)| vehicle(ctx, i, v, &area, raw.dt, steps))
                .collect::<Result<Vec<_>, _>>()?;
            (steps, landmarks, vehicles, None)
        }
        Some(d) => {
            if !raw.vehicles.is_empty() {
                return Err(ctx.invalid("vehicles", "a dataset scenario takes its vehicles from the dataset"));
            }
            if raw.landmarks.is_some() {
                return Err(ctx.invalid("landmarks", "a dataset scenario takes its landmark truth from the dataset"));
            }
            let (src, steps) = match inputs {
                Inputs::Folder(dir) => {
                    let src =
                        crate::dataset_source::load_dataset(ctx, d, raw.dt, raw.comm_range, raw.steps, &world, dir)?;
                    let steps = src.team.run.steps.len();
                    (src, steps)
                }
                Inputs::Recorded(r) => (crate::dataset_source::recorded_dataset(d, r), r.steps),
            };
            let run = &src.team.run;
            let vehicles = run
                .initial_poses
                .iter()
                .enumerate()
                .map(|(i, p)| VehicleSpec {
                    id: i,
                    initial_pose: *p,
                    controls: run.steps.iter().map(|st| st.vehicles[i].odometry).collect(),
                })
                .collect();
            (steps, run.landmarks.clone(), vehicles, Some(std::sync::Arc::new(src)))
        }
    };
    let consensus_weights = raw.consensus_weights.unwrap_or_default();
    consensus_weights.validate(vehicles.len()).map_err(|e| ctx.invalid("consensus_weights", e))?;
    let filter = crate::filter_table::filter_config(ctx, raw.filter.as_ref(), &raw, &world, landmarks.len(), &area)?;
    let name = raw.name.clone().unwrap_or_else(|| {
        let stem = ctx.origin.rsplit(['/', '\\']).next().unwrap_or(ctx.origin);
        stem.strip_suffix(".toml").unwrap_or(stem).trim_start_matches("embedded:").to_owned()
    });
    Ok(Scenario {
        name,
        source: text.to_owned(),
        origin: ctx.origin.to_owned(),
        seed: raw.seed,
        dt: raw.dt,
        steps,
        area,
        landmarks,
        vehicles,
        world,
        comm_range: raw.comm_range,
        consensus_weights,
        ospa_cutoff,
        filter,
        dataset,
    })
}

/// Uniform in [0, 1) from the top 53 bits: explicit so the landmark layout depends only on
/// the ChaCha8 stream, not on a distribution implementation.
pub(crate) fn unit_f64(rng: &mut impl RngCore) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

fn landmarks(ctx: &Ctx, v: &toml::Value, area: &Area) -> Result<Vec<Vector2<f64>>, ScenarioError> {
    let num = |v: &toml::Value| v.as_float().or_else(|| v.as_integer().map(|i| i as f64));
    match v {
        toml::Value::Array(items) => items
            .iter()
            .enumerate()
            .map(|(i, item)| {
                let path = format!("landmarks[{i}]");
                let xy =
                    item.as_array().filter(|a| a.len() == 2).and_then(|a| Some(Vector2::new(num(&a[0])?, num(&a[1])?)));
                let p = xy.ok_or_else(|| ctx.invalid(&path, "expected a pair of numbers [x, y]"))?;
                if !area.contains(&p) {
                    return Err(ctx.invalid(&path, format!("landmark ({}, {}) is outside the area", p.x, p.y)));
                }
                Ok(p)
            })
            .collect(),
        toml::Value::Table(t) => {
            if let Some(k) = t.keys().find(|k| *k != "count" && *k != "seed") {
                return Err(ctx.invalid(&join("landmarks", k), "unknown key: random landmarks take `count` and `seed`"));
            }
            let int = |k: &str| -> Result<u64, ScenarioError> {
                let path = join("landmarks", k);
                let val =
                    t.get(k).ok_or_else(|| ctx.invalid(&path, "missing: random landmarks need `count` and `seed`"))?;
                val.as_integer()
                    .and_then(|i| u64::try_from(i).ok())
                    .ok_or_else(|| ctx.invalid(&path, "must be a non-negative integer"))
            };
            let count = int("count")?;
            let seed = int("seed")?;
            if count > 1_000_000 {
                return Err(ctx.invalid("landmarks.count", "at most 1000000 landmarks"));
            }
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            Ok((0..count)
                .map(|_| {
                    let x = area.min_x + (area.max_x - area.min_x) * unit_f64(&mut rng);
                    let y = area.min_y + (area.max_y - area.min_y) * unit_f64(&mut rng);
                    Vector2::new(x, y)
                })
                .collect())
        }
        _ => Err(ctx.invalid("landmarks", "expected a list [[x, y], ...] or a table { count, seed }")),
    }
}

fn world(ctx: &Ctx, raw: &RawScenario) -> Result<WorldModel, ScenarioError> {
    let nonneg = |path: &str, v: f64| {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(ctx.invalid(path, format!("must be non-negative and finite, got {v}")))
        }
    };
    let o = &raw.odometry;
    let s = &raw.sensor;
    let f = &raw.fov;
    let motion = UnicycleModel {
        dt: raw.dt,
        sigma_speed: nonneg("odometry.sigma_speed", o.sigma_speed)?,
        sigma_turn: nonneg("odometry.sigma_turn", o.sigma_turn.0)?,
    };
    if !s.bearing_offset.0.is_finite() {
        return Err(ctx.invalid("sensor.bearing_offset", "must be finite"));
    }
    let sensor = RangeBearingModel {
        sigma_range: nonneg("sensor.sigma_range", s.sigma_range)?,
        sigma_bearing: nonneg("sensor.sigma_bearing", s.sigma_bearing.0)?,
        bearing_offset: s.bearing_offset.0,
    };
    if !(s.detection_probability >= 0.0 && s.detection_probability <= 1.0) {
        return Err(
            ctx.invalid("sensor.detection_probability", format!("must be in [0, 1], got {}", s.detection_probability))
        );
    }
    nonneg("sensor.clutter_intensity", s.clutter_intensity)?;
    nonneg("fov.min_range", f.min_range)?;
    let clutter_mean = s.clutter_intensity * (f.max_range - f.min_range) * (f.max_bearing.0 - f.min_bearing.0);
    if clutter_mean > MAX_CLUTTER_PER_SCAN {
        return Err(ctx.invalid(
            "sensor.clutter_intensity",
            format!("gives {clutter_mean:.0} clutter points per scan; at most {MAX_CLUTTER_PER_SCAN} are simulated"),
        ));
    }
    if !(f.max_range.is_finite() && f.max_range > f.min_range) {
        return Err(ctx.invalid(
            "fov.max_range",
            format!("must be finite and exceed fov.min_range = {}, got {}", f.min_range, f.max_range),
        ));
    }
    let pi = std::f64::consts::PI;
    for (path, b) in [("fov.min_bearing", f.min_bearing.0), ("fov.max_bearing", f.max_bearing.0)] {
        if !(b >= -pi && b <= pi) {
            return Err(ctx.invalid(path, format!("must lie in [-π, π], got {b}")));
        }
    }
    if f.max_bearing.0 <= f.min_bearing.0 {
        return Err(ctx.invalid(
            "fov.min_bearing",
            format!("must be below fov.max_bearing = {}, got {}", f.max_bearing.0, f.min_bearing.0),
        ));
    }
    let fov = FieldOfView {
        min_range: f.min_range,
        max_range: f.max_range,
        min_bearing: f.min_bearing.0,
        max_bearing: f.max_bearing.0,
    };
    Ok(WorldModel {
        motion,
        sensor,
        fov,
        detection_probability: s.detection_probability,
        clutter_intensity: s.clutter_intensity,
        initial_scan: s.initial_scan.unwrap_or(true),
    })
}

fn vehicle(
    ctx: &Ctx,
    i: usize,
    v: &RawVehicle,
    area: &Area,
    dt: f64,
    steps: usize,
) -> Result<VehicleSpec, ScenarioError> {
    let base = format!("vehicles[{i}]");
    let at = |k: &str| join(&base, k);
    if let Some(id) = v.id {
        if id != i {
            return Err(
                ctx.invalid(&at("id"), format!("vehicle ids are their 0-based position: expected {i}, got {id}"))
            );
        }
    }
    let p = &v.initial_pose;
    let initial_pose = Pose::new(p.x, p.y, dmv_agent::models::wrap_angle(p.theta.0));
    if !(p.theta.0.is_finite()) {
        return Err(ctx.invalid(&at("initial_pose.theta"), "must be finite"));
    }
    if !area.contains(&initial_pose.position()) {
        return Err(ctx.invalid(&at("initial_pose"), format!("({}, {}) is outside the area", p.x, p.y)));
    }
    let controls = match (&v.controls, &v.waypoints) {
        (Some(_), Some(_)) => {
            return Err(ctx.invalid(&at("waypoints"), "give either `controls` or `waypoints`, not both"))
        }
        (None, None) => return Err(ctx.invalid(&base, "needs `controls` or `waypoints`")),
        (Some(segs), None) => {
            for k in ["speed", "max_turn_rate", "loop"] {
                let given = match k {
                    "speed" => v.speed.is_some(),
                    "max_turn_rate" => v.max_turn_rate.is_some(),
                    _ => v.looped.is_some(),
                };
                if given {
                    return Err(ctx.invalid(&at(k), "only used with `waypoints`"));
                }
            }
            segments(ctx, &at("controls"), segs, v.repeat.unwrap_or(1), dt, steps)?
        }
        (None, Some(points)) => {
            if v.repeat.is_some() {
                return Err(ctx.invalid(&at("repeat"), "only used with `controls` (waypoints take `loop`)"));
            }
            if points.is_empty() {
                return Err(ctx.invalid(&at("waypoints"), "needs at least one waypoint"));
            }
            let pts: Vec<Vector2<f64>> = points.iter().map(|w| Vector2::new(w[0], w[1])).collect();
            if let Some(k) = pts.iter().position(|w| !area.contains(w)) {
                return Err(ctx.invalid(
                    &format!("{base}.waypoints[{k}]"),
                    format!("({}, {}) is outside the area", pts[k].x, pts[k].y),
                ));
            }
            let speed = v.speed.ok_or_else(|| ctx.invalid(&at("waypoints"), "waypoints need a `speed`"))?;
            if !(speed.is_finite() && speed > 0.0) {
                return Err(ctx.invalid(&at("speed"), format!("must be positive and finite, got {speed}")));
            }
            let max_turn_rate = v.max_turn_rate.map_or(0.1, |a| a.0);
            if !(max_turn_rate.is_finite() && max_turn_rate > 0.0) {
                return Err(
                    ctx.invalid(&at("max_turn_rate"), format!("must be positive and finite, got {max_turn_rate}"))
                );
            }
            let pursuit = Pursuit { speed, max_turn_rate, looped: v.looped.unwrap_or(false) };
            follow_waypoints(initial_pose, &pts, &pursuit, dt, steps)
        }
    };
    Ok(VehicleSpec { id: i, initial_pose, controls })
}

fn segments(
    ctx: &Ctx,
    path: &str,
    raw: &[crate::raw::RawSegment],
    repeat: usize,
    dt: f64,
    steps: usize,
) -> Result<Vec<Control>, ScenarioError> {
    let mut segs = Vec::with_capacity(raw.len());
    for (k, s) in raw.iter().enumerate() {
        let sp = format!("{path}[{k}]");
        if s.steps == 0 {
            return Err(ctx.invalid(&join(&sp, "steps"), "must be at least 1"));
        }
        if !s.speed.is_finite() {
            return Err(ctx.invalid(&join(&sp, "speed"), "must be finite"));
        }
        let turn_rate = match (s.turn_rate, s.turn) {
            (Some(_), Some(_)) => return Err(ctx.invalid(&join(&sp, "turn"), "give `turn` or `turn_rate`, not both")),
            (Some(r), None) => r.0,
            (None, Some(t)) => t.0 / (s.steps as f64 * dt),
            (None, None) => 0.0,
        };
        if !turn_rate.is_finite() {
            return Err(ctx.invalid(&join(&sp, "turn_rate"), "must be finite"));
        }
        segs.push(Segment { steps: s.steps, control: Control::new(s.speed, turn_rate) });
    }
    if repeat == 0 {
        return Err(ctx.invalid(&path.replace(".controls", ".repeat"), "must be at least 1"));
    }
    let total: usize = segs.iter().map(|s| s.steps).sum::<usize>().saturating_mul(repeat);
    expand_segments(&segs, repeat, steps).ok_or_else(|| {
        ctx.invalid(path, format!("the control segments cover {total} steps (with repeat = {repeat}) but the scenario has steps = {steps}"))
    })
}
