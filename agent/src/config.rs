//! Parameters of one vehicle's DMV-PHD-SLAM filter (Sections V-VII). Defaults are the paper's
//! simulated experiment (Section VII-A).

use crate::ackermann::AckermannModel;
use crate::gm::ReducerConfig;
use crate::models::{FieldOfView, RangeBearingModel, UnicycleModel};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Which multi-object likelihood ζ reweights the particles in (6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LikelihoodKind {
    /// Poisson (single-cluster) form, `exp(−Σ_j P_D,j w_j) Π_z (κ + P_D Δ r_z + Σ_j P_D,j w_j q_j(z))`.
    SingleCluster,
    /// Mullane et al., empty-map strategy (their eq. 26).
    EmptyMap,
    /// Mullane et al., single-feature strategy (their eq. 27): the heaviest updated component.
    SingleFeature,
}

/// How the unconditional map PHD `D̂` and the pose are estimated from the particles (7)-(12).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EstimateKind {
    /// The highest-weight particle (10)-(12).
    Map,
    /// The weighted mean over particles (7), (9).
    Eap,
}

/// The motion model (1) a vehicle's particles are sampled from.
///
/// With [`VehicleModel::Ackermann`] the [`crate::Control`] of a step carries the rear-wheel
/// encoder speed in `speed` (δ of (56)) and the steering angle in `turn_rate` (Ω of (55)), as
/// the paper writes `u = [δ Ω]ᵀ` for both models.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum VehicleModel {
    /// The unicycle (54) with the control noise of `FilterConfig::motion`.
    #[default]
    Unicycle,
    /// The car of (55)-(58) with its additive process noise.
    Ackermann(AckermannModel),
}

/// The shape of DMV-PHD-SLAM-V1's flat grid prior ([`crate::baselines::v1::Grid`]): the paper's
/// 5 × 5 m bins and β = 1.8 by default (Section VII-A). DMV-PHD-SLAM does not read it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct V1GridShape {
    /// Bin side b \[m\].
    pub bin: f64,
    /// β: each grid component's covariance is `β b²/12 · I` (our reading of \[47, eq. (40)\]).
    pub beta: f64,
}

impl Default for V1GridShape {
    fn default() -> Self {
        Self { bin: crate::baselines::v1::PAPER_BIN, beta: crate::baselines::v1::PAPER_BETA }
    }
}

/// Everything one vehicle's filter needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// Number of particles M_r.
    pub particles: usize,
    /// Motion model (54) with control noise; the model the particles move with unless
    /// `vehicle_model` names another one.
    pub motion: UnicycleModel,
    /// The importance distribution of the poses (Algorithm 1, step 2).
    pub proposal: crate::proposal::ProposalConfig,
    /// Which motion model the particles are sampled from: the unicycle (54) of `motion`
    /// (simulation, MRCLAM) or the Victoria Park car (55)-(58).
    pub vehicle_model: VehicleModel,
    /// Range-bearing sensor (59)-(60).
    pub sensor: RangeBearingModel,
    /// Field of view (15).
    pub fov: FieldOfView,
    /// Detection probability P_D inside the field of view.
    pub detection_probability: f64,
    /// Clutter intensity κ in measurement space (r, φ).
    pub clutter_intensity: f64,
    /// The uniform term Δ of (26): expected landmarks per m² of map space.
    pub delta: f64,
    /// Gate on the squared Mahalanobis distance in measurement space for the PHD update: pairs
    /// beyond it contribute `q_j(z) = 0`.
    pub measurement_gate: f64,
    /// Pruning and merging after each correction and between pairwise fusions.
    pub reducer: ReducerConfig,
    /// Components of the broadcast estimate `D̂` lighter than this are not sent. The paper's
    /// T_P = 1e-5 keeps clutter remnants that consensus then shares and, being matched on both
    /// sides, preserves forever (fuse(a, a) = a); unsent, they decay as unmatched (40).
    pub broadcast_threshold: f64,
    /// Variance [m², per axis] added to the covariance of every component of the broadcast
    /// estimate `D̂`: the error of the sender's frame (its pose against the common frame),
    /// which its particle cloud does not hold. A particle's map is conditioned on that
    /// particle's trajectory, and the EAP mixture (9) spreads only as far as the particles do,
    /// so the maps a vehicle sends are as tight as its own measurements made them, metres off
    /// the neighbour's frame after a drift; fused by (38)-(47) at face value, they pull the
    /// neighbour's landmarks (and then its poses) by more than its particles can follow. Not in
    /// the paper (0 sends `D̂` as it is; see `scenarios/data/paper-sim.toml` for what it gives).
    pub broadcast_frame_variance: f64,
    /// Frame alignment of each neighbour's map onto the own one before fusing it
    /// ([`crate::fusion::align`]; not in the paper, off by default).
    pub fusion_align: crate::fusion::AlignConfig,
    /// Import of the neighbours' confirmed landmarks outside the collective field of view that
    /// the vehicle does not hold ([`crate::fusion::ImportConfig`]; not in the paper, on by
    /// default; only with `fusion_scope = "collective-fov"`).
    pub fusion_import: crate::fusion::ImportConfig,
    /// Fusion gate T_ω of (45), on the powered components.
    pub fusion_gate: f64,
    /// What fusion does to own components the neighbour does not match: see
    /// [`crate::fusion::OwnUnmatched`].
    pub fusion_own_unmatched: crate::fusion::OwnUnmatched,
    /// With `fusion_own_unmatched = "kept"`, the lightest own component that is kept; lighter
    /// ones follow (40).
    pub fusion_keep_min_weight: f64,
    /// Which gated pairs are multiplied in (47): see [`crate::fusion::Pairing`].
    pub fusion_pairing: crate::fusion::Pairing,
    /// Which part of the map a pairwise fusion touches: the whole map or, per Remark 4, the
    /// collective field of view of the two vehicles: see [`crate::fusion::FusionScope`].
    pub fusion_scope: crate::fusion::FusionScope,
    /// The flat prior whose components the fusion treats as the density they stand for
    /// ([`crate::fusion::FlatPrior`]): set by DMV-PHD-SLAM-V1 from its grid, never read from a
    /// scenario file.
    #[serde(skip)]
    pub fusion_flat_prior: Option<crate::fusion::FlatPrior>,
    /// Remark 4: matched pairs with a distance (45) at or below this are copied, not fused.
    pub consensus_epsilon: f64,
    /// Remark 3: every particle takes the fused estimate.
    pub remark3: bool,
    /// The multi-object likelihood of (6).
    pub likelihood: LikelihoodKind,
    /// MAP or EAP estimates (7)-(12): of the pose, and of the map unless
    /// `broadcast_estimate` names another.
    pub estimate: EstimateKind,
    /// The estimate `D̂` of the map a vehicle broadcasts (Algorithm 2, steps 2 and 9) and, with
    /// Remark 3, fuses: the MAP particle's map (12) or the EAP mixture (9); unset, the one
    /// `estimate` names. Algorithm 1 (step 6) allows either. The MAP map costs a copy where
    /// the mixture sums and reduces every distinct particle map (a third of the fusion's
    /// time on paper-sim), and it is one trajectory's map, as consistent as the particle's
    /// own (see `scenarios/data/paper-sim.toml` for what it gives).
    pub broadcast_estimate: Option<EstimateKind>,
    /// Datasets log no frame without detections (MRCLAM's camera, Victoria Park's tree
    /// detector), and their filter steps are finer than the sensor's frames, so an empty scan
    /// there means "no frame": with this set, a step with an empty scan only predicts (no
    /// missed-detection update). Off in simulation, where an empty scan is a real scan.
    pub empty_scan_is_no_scan: bool,
    /// Resample when the effective sample size falls below this fraction of M.
    pub resample_fraction: f64,
    /// Components with weight above this are extracted as landmarks. Not Vo & Ma's 0.5: after
    /// one consensus step a landmark that only one vehicle holds keeps the mass
    /// `w^π Δ^(1−π) κ(π, P)` (about 0.03 for Δ = 85/900², π = ½, P = 0.3 I; 0.005 for
    /// paper-sim's Δ = 3.8e-6, from which the matched fusions of the next steps raise it), so a
    /// 0.5 threshold would report a landmark learnt through fusion only late or never; 0.02 sits
    /// above the clutter remnants (a birth of weight ~0.5 missed once keeps 0.5 (1 − P_D) = 0.01).
    pub extraction_threshold: f64,
    /// How many landmarks each extracted component stands for: `round(w)` (Vo & Ma, the
    /// default) or one ([`crate::gm::Extraction`]).
    pub extraction: crate::gm::Extraction,
    /// The shape of DMV-PHD-SLAM-V1's grid prior (`[filter.v1_grid]`; V1 only).
    pub v1_grid: V1GridShape,
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            particles: 100,
            motion: UnicycleModel { dt: 1.0, sigma_speed: 0.025, sigma_turn: 0.02 },
            proposal: crate::proposal::ProposalConfig::default(),
            vehicle_model: VehicleModel::Unicycle,
            sensor: RangeBearingModel { sigma_range: 1.0, sigma_bearing: 0.5 * PI / 180.0, bearing_offset: 0.0 },
            fov: FieldOfView { min_range: 0.0, max_range: 150.0, min_bearing: -PI / 2.0, max_bearing: PI / 2.0 },
            detection_probability: 0.98,
            clutter_intensity: 0.0075,
            delta: 85.0 / (900.0 * 900.0),
            measurement_gate: 25.0,
            reducer: ReducerConfig { prune_threshold: 1e-5, merge_threshold: 2.5, max_components: 2000 },
            broadcast_threshold: 1e-3,
            broadcast_frame_variance: 0.0,
            fusion_align: crate::fusion::AlignConfig::default(),
            fusion_import: crate::fusion::ImportConfig::default(),
            fusion_gate: 5.0,
            fusion_pairing: crate::fusion::Pairing::OneToOne,
            fusion_scope: crate::fusion::FusionScope::CollectiveFov,
            fusion_flat_prior: None,
            fusion_own_unmatched: crate::fusion::OwnUnmatched::Scaled,
            fusion_keep_min_weight: 0.0,
            consensus_epsilon: 1e-9,
            remark3: false,
            likelihood: LikelihoodKind::SingleCluster,
            estimate: EstimateKind::Eap,
            broadcast_estimate: None,
            empty_scan_is_no_scan: false,
            resample_fraction: 0.5,
            extraction_threshold: 0.02,
            extraction: crate::gm::Extraction::Rounded,
            v1_grid: V1GridShape::default(),
        }
    }
}

/// A configuration field that is out of its valid range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("filter field `{field}` = {value}: {reason}")]
pub struct ConfigError {
    pub field: &'static str,
    pub value: String,
    pub reason: &'static str,
}

/// The checks every particle-filter configuration shares (the PHD-SLAM filter and the
/// baselines): particle count, the motion model (54), the sensor (59) and the resampling
/// fraction. Names the first bad field.
pub(crate) fn validate_particle_filter(
    particles: usize,
    motion: &UnicycleModel,
    sensor: &RangeBearingModel,
    resample_fraction: f64,
) -> Result<(), ConfigError> {
    let bad = |field, value: f64, reason| Err(ConfigError { field, value: value.to_string(), reason });
    let pos = |x: f64| x.is_finite() && x > 0.0;
    if particles == 0 {
        return bad("particles", 0.0, "must be at least 1");
    }
    if !pos(motion.dt) {
        return bad("motion.dt", motion.dt, "must be positive");
    }
    if !(motion.sigma_speed >= 0.0 && motion.sigma_turn >= 0.0) {
        return bad("motion.sigma_*", motion.sigma_speed.min(motion.sigma_turn), "must be non-negative");
    }
    if !pos(sensor.sigma_range) || !pos(sensor.sigma_bearing) {
        return bad("sensor.sigma_*", sensor.sigma_range.min(sensor.sigma_bearing), "must be positive");
    }
    if !(0.0..=1.0).contains(&resample_fraction) {
        return bad("resample_fraction", resample_fraction, "must be in [0, 1]");
    }
    Ok(())
}

impl FilterConfig {
    /// Checks every field's range, naming the first bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field, value: f64, reason| Err(ConfigError { field, value: value.to_string(), reason });
        let pos = |x: f64| x.is_finite() && x > 0.0;
        validate_particle_filter(self.particles, &self.motion, &self.sensor, self.resample_fraction)?;
        if let VehicleModel::Ackermann(a) = &self.vehicle_model {
            if a.dt != self.motion.dt {
                return bad("vehicle_model.dt", a.dt, "must equal motion.dt");
            }
            for (field, v) in [("vehicle_model.h1", a.h1), ("vehicle_model.a", a.a), ("vehicle_model.b", a.b)] {
                if !v.is_finite() {
                    return bad(field, v, "must be finite");
                }
            }
            if !pos(a.h2) {
                return bad("vehicle_model.h2", a.h2, "must be positive");
            }
            for (field, v) in [
                ("vehicle_model.sigma_x", a.sigma_x),
                ("vehicle_model.sigma_y", a.sigma_y),
                ("vehicle_model.sigma_theta", a.sigma_theta),
            ] {
                if !(v >= 0.0 && v.is_finite()) {
                    return bad(field, v, "must be non-negative");
                }
            }
        }
        if !(self.fov.max_range > self.fov.min_range && self.fov.min_range >= 0.0) {
            return bad("fov.max_range", self.fov.max_range, "must exceed fov.min_range >= 0");
        }
        if self.fov.max_bearing.is_nan()
            || self.fov.min_bearing.is_nan()
            || self.fov.max_bearing <= self.fov.min_bearing
        {
            return bad("fov.max_bearing", self.fov.max_bearing, "must exceed fov.min_bearing");
        }
        if !(self.detection_probability > 0.0 && self.detection_probability <= 1.0) {
            return bad("detection_probability", self.detection_probability, "must be in (0, 1]");
        }
        if !pos(self.clutter_intensity) {
            return bad("clutter_intensity", self.clutter_intensity, "must be positive");
        }
        if !pos(self.delta) {
            return bad("delta", self.delta, "must be positive");
        }
        if !pos(self.measurement_gate) {
            return bad("measurement_gate", self.measurement_gate, "must be positive");
        }
        if self.reducer.prune_threshold.is_nan() || self.reducer.prune_threshold < 0.0 {
            return bad("reducer.prune_threshold", self.reducer.prune_threshold, "must be non-negative");
        }
        if self.reducer.merge_threshold.is_nan() || self.reducer.merge_threshold < 0.0 {
            return bad("reducer.merge_threshold", self.reducer.merge_threshold, "must be non-negative");
        }
        if self.reducer.max_components == 0 {
            return bad("reducer.max_components", 0.0, "must be at least 1");
        }
        if !(self.broadcast_threshold >= 0.0) {
            return bad("broadcast_threshold", self.broadcast_threshold, "must be non-negative");
        }
        if !(self.broadcast_frame_variance >= 0.0 && self.broadcast_frame_variance.is_finite()) {
            return bad("broadcast_frame_variance", self.broadcast_frame_variance, "must be finite and non-negative");
        }
        if !(self.fusion_keep_min_weight >= 0.0) {
            return bad("fusion_keep_min_weight", self.fusion_keep_min_weight, "must be non-negative");
        }
        if !(self.fusion_import.min_weight >= 0.0) {
            return bad("fusion_import.min_weight", self.fusion_import.min_weight, "must be non-negative");
        }
        if !pos(self.fusion_gate) {
            return bad("fusion_gate", self.fusion_gate, "must be positive");
        }
        if self.consensus_epsilon.is_nan() || self.consensus_epsilon < 0.0 {
            return bad("consensus_epsilon", self.consensus_epsilon, "must be non-negative");
        }
        if self.extraction_threshold.is_nan() || self.extraction_threshold < 0.0 {
            return bad("extraction_threshold", self.extraction_threshold, "must be non-negative");
        }
        if !pos(self.v1_grid.bin) {
            return bad("v1_grid.bin", self.v1_grid.bin, "must be positive and finite");
        }
        if !pos(self.v1_grid.beta) {
            return bad("v1_grid.beta", self.v1_grid.beta, "must be positive and finite");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_paper_sim_and_valid() {
        let c = FilterConfig::default();
        assert!(c.validate().is_ok());
        assert_eq!(c.particles, 100);
        assert_eq!(c.fusion_gate, 5.0);
        assert_eq!(c.reducer.merge_threshold, 2.5);
    }

    #[test]
    fn ackermann_model_round_trips_through_toml_and_is_validated() {
        let c = FilterConfig {
            vehicle_model: VehicleModel::Ackermann(AckermannModel::victoria_park(1.0)),
            ..Default::default()
        };
        assert!(c.validate().is_ok());
        let text = toml::to_string(&c).unwrap();
        assert!(text.contains("kind = \"ackermann\""), "{text}");
        let back: FilterConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, c);
        let mut bad = c.clone();
        bad.vehicle_model = VehicleModel::Ackermann(AckermannModel::victoria_park(0.025));
        assert_eq!(bad.validate().unwrap_err().field, "vehicle_model.dt");
        let default: FilterConfig = toml::from_str("").unwrap();
        assert_eq!(default.vehicle_model, VehicleModel::Unicycle);
    }

    #[test]
    fn validation_names_the_field() {
        let c = FilterConfig { detection_probability: 1.5, ..Default::default() };
        let e = c.validate().unwrap_err();
        assert_eq!(e.field, "detection_probability");
        assert!(e.to_string().contains("1.5"));
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let c = FilterConfig { broadcast_frame_variance: bad, ..Default::default() };
            assert_eq!(c.validate().unwrap_err().field, "broadcast_frame_variance", "{bad}");
        }
        let c: FilterConfig = toml::from_str("broadcast_estimate = \"map\"").unwrap();
        assert_eq!((c.broadcast_estimate, FilterConfig::default().broadcast_estimate), (Some(EstimateKind::Map), None));
        let e = toml::from_str::<FilterConfig>("broadcast_estimate = \"mean\"").unwrap_err();
        assert!(e.to_string().contains("unknown variant `mean`, expected `map` or `eap`"), "{e}");
        let c: FilterConfig = toml::from_str("broadcast_frame_variance = 4.0").unwrap();
        assert_eq!((c.broadcast_frame_variance, FilterConfig::default().broadcast_frame_variance), (4.0, 0.0));
        let mut c = FilterConfig::default();
        c.fusion_import.min_weight = f64::NAN;
        assert_eq!(c.validate().unwrap_err().field, "fusion_import.min_weight");
    }

    /// `[filter.fusion_import]` is on by default and read key by key from TOML.
    #[test]
    fn fusion_import_table_reads_from_toml() {
        let c = FilterConfig::default();
        assert!(c.fusion_import.enabled);
        assert_eq!(c.fusion_import.min_weight, 0.9);
        let off: FilterConfig = toml::from_str("[fusion_import]\nenabled = false").unwrap();
        assert_eq!(off.fusion_import, crate::fusion::ImportConfig { enabled: false, min_weight: 0.9 });
        let e = toml::from_str::<FilterConfig>("[fusion_import]\nmin_wieght = 0.5").unwrap_err();
        assert!(e.to_string().contains("min_wieght"), "{e}");
    }

    /// `[filter.v1_grid]`: the paper's 5 m and 1.8 by default, either key alone, both checked;
    /// the fusion's flat prior is never read from TOML (V1 sets it from its grid).
    #[test]
    fn v1_grid_table_reads_from_toml_and_is_validated() {
        let d = FilterConfig::default();
        assert_eq!((d.v1_grid.bin, d.v1_grid.beta), (5.0, 1.8));
        assert_eq!(d.fusion_flat_prior, None);
        let c: FilterConfig = toml::from_str("[v1_grid]\nbeta = 7.2").unwrap();
        assert_eq!(c.v1_grid, V1GridShape { bin: 5.0, beta: 7.2 });
        assert!(c.validate().is_ok());
        for (field, bad) in [("v1_grid.bin", 0.0), ("v1_grid.beta", -1.0), ("v1_grid.beta", f64::INFINITY)] {
            let mut c = FilterConfig::default();
            if field == "v1_grid.bin" {
                c.v1_grid.bin = bad;
            } else {
                c.v1_grid.beta = bad;
            }
            assert_eq!(c.validate().unwrap_err().field, field, "{bad}");
        }
        assert!(toml::from_str::<FilterConfig>("[v1_grid]\nbata = 2.0").unwrap_err().to_string().contains("bata"));
        assert!(toml::from_str::<FilterConfig>("fusion_flat_prior = 1.0").is_err());
    }
}
