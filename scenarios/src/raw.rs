//! The scenario file as written: serde structures that mirror the TOML one to one. Semantic
//! checks and the conversion into [`crate::Scenario`] live in `scenario.rs`.

use serde::de::{self, Deserializer, MapAccess, Visitor};
use serde::Deserialize;
use std::fmt;

/// An angle: a bare number is radians; `{ deg = 90 }` or `{ rad = 1.57 }` name the unit.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub(crate) struct Angle(pub f64);

impl<'de> Deserialize<'de> for Angle {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct AngleVisitor;
        impl<'de> Visitor<'de> for AngleVisitor {
            type Value = Angle;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("an angle: a number in radians, `{ deg = .. }` or `{ rad = .. }`")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Angle, E> {
                Ok(Angle(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Angle, E> {
                Ok(Angle(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Angle, E> {
                Ok(Angle(v as f64))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Angle, A::Error> {
                let Some(unit) = map.next_key::<String>()? else {
                    return Err(de::Error::custom("empty angle table: write `{ deg = .. }` or `{ rad = .. }`"));
                };
                let value: f64 = map.next_value()?;
                let angle = match unit.as_str() {
                    "deg" => value.to_radians(),
                    "rad" => value,
                    other => return Err(de::Error::unknown_field(other, &["deg", "rad"])),
                };
                if let Some(extra) = map.next_key::<String>()? {
                    return Err(de::Error::custom(format!(
                        "angle has a second unit `{extra}`: give one of `deg`, `rad`"
                    )));
                }
                Ok(Angle(angle))
            }
        }
        d.deserialize_any(AngleVisitor)
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawScenario {
    pub name: Option<String>,
    pub seed: u64,
    pub dt: f64,
    /// Required in simulation; from a dataset, at most what it holds (default: all of it).
    pub steps: Option<usize>,
    pub comm_range: f64,
    /// `"metropolis"` (default), `{ laplacian = ε }` or `{ laplacian_per_step = ε }`.
    pub consensus_weights: Option<dmv_agent::WeightRule>,
    /// OSPA cutoff c [m] of the map score (default 20, the paper's Section VII-A).
    pub ospa_cutoff: Option<f64>,
    pub area: RawArea,
    /// `[[x, y], ...]` or `{ count, seed }`: interpreted by hand for precise errors. Required in
    /// simulation; a dataset brings its own.
    pub landmarks: Option<toml::Value>,
    pub odometry: RawOdometry,
    pub sensor: RawSensor,
    pub fov: RawFov,
    #[serde(default)]
    pub vehicles: Vec<RawVehicle>,
    /// Merged over the world-derived defaults, then deserialised into `FilterConfig`.
    pub filter: Option<toml::Table>,
    /// Inputs from a real dataset instead of the simulator (see `dataset_source.rs`).
    pub dataset: Option<RawDataset>,
}

/// The `[dataset]` table.
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub(crate) enum RawDataset {
    /// A UTIAS MRCLAM sub-dataset folder; vehicle `i` is robot (subject) `robots[i]`.
    Mrclam {
        dir: String,
        robots: Vec<u32>,
        /// Steps between map exchanges (default 1: every step).
        exchange_every: Option<usize>,
    },
    /// Victoria Park cut into virtual vehicles.
    VictoriaPark {
        dir: String,
        vehicles: usize,
        inputs_per_vehicle: usize,
        /// Steps between map exchanges.
        exchange_every: usize,
        /// Per-vehicle initial headings [rad]; default: from the GPS track.
        initial_headings: Option<Vec<f64>>,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawArea {
    pub x: [f64; 2],
    pub y: [f64; 2],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawOdometry {
    pub sigma_speed: f64,
    pub sigma_turn: Angle,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawSensor {
    pub sigma_range: f64,
    pub sigma_bearing: Angle,
    #[serde(default)]
    pub bearing_offset: Angle,
    pub detection_probability: f64,
    pub clutter_intensity: f64,
    #[serde(default)]
    pub initial_scan: Option<bool>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawFov {
    pub min_range: f64,
    pub max_range: f64,
    pub min_bearing: Angle,
    pub max_bearing: Angle,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawPose {
    pub x: f64,
    pub y: f64,
    pub theta: Angle,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawVehicle {
    pub id: Option<usize>,
    pub initial_pose: RawPose,
    /// Run-length control segments, repeated `repeat` times.
    pub controls: Option<Vec<RawSegment>>,
    pub repeat: Option<usize>,
    /// Waypoints `[[x, y], ...]` followed at `speed`.
    pub waypoints: Option<Vec<[f64; 2]>>,
    pub speed: Option<f64>,
    pub max_turn_rate: Option<Angle>,
    #[serde(rename = "loop")]
    pub looped: Option<bool>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawSegment {
    pub steps: usize,
    #[serde(default)]
    pub speed: f64,
    /// Angular velocity [rad/s].
    pub turn_rate: Option<Angle>,
    /// Total heading change over the segment; `turn_rate = turn / (steps · dt)`.
    pub turn: Option<Angle>,
}
