//! Parameters of the baseline estimators (Section VII-A). The models, field of view, particle
//! count and resampling rule come from the DMV-PHD-SLAM [`FilterConfig`] of the same scenario,
//! so that every algorithm is run on the same world model.

use crate::config::{validate_particle_filter, ConfigError, EstimateKind, FilterConfig};
use crate::models::{FieldOfView, Measurement, RangeBearingModel, UnicycleModel};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The 0.99 quantile of the χ² distribution with 2 degrees of freedom, `−2 ln 0.01`: the default
/// gate on squared Mahalanobis distances of 2-D innovations for C-EKF-SLAM's 2-D assignment
/// (FastSLAM's is [`NEAREST_NEIGHBOUR_GATE`]).
pub const CHI2_2DOF_99: f64 = 9.210_340_371_976_184;

/// The default gate of FastSLAM's nearest-neighbour association, on the squared Mahalanobis
/// distance of a measurement's innovation (a choice: the paper gives none). Wider than
/// [`CHI2_2DOF_99`]: a FastSLAM landmark's covariance is conditional on its particle's path and
/// leaves out the drift of the vehicle's frame since the landmark was last seen, so we expect
/// (not measured directly) a landmark seen again after a loop to fall outside the 99 % gate more
/// often than 1 in 100, and to be started anew.
///
/// Measured on paper-sim (D-FastSLAM, 2026-12-25, `dmvslam run --algorithm d-fastslam -L N
/// --trials T` from a scratch build with the gate as a parameter; localization m, paired
/// against 9.21): with clutter, trials 0-99, 20 gave 7.47 m at L = 0 against 8.64 (−1.16 ±
/// 0.42 m, lower in 63 of 100), 7.14 m at L = 1 against 8.95 (−1.80 ± 0.42 m, 69 of 100) and
/// 7.58 m at L = 2 against 8.91 (−1.32 ± 0.48 m, 69 of 100); over trials 0-29, 25 gave 7.78
/// and 50 11.91 at L = 0, against 8.02 for 9.21 and 6.15 for 20 (our guess at why wide is
/// worse: it also lowers `p₀`, [`BaselineConfig::new_landmark_log_likelihood`], which favours
/// the particles that explain clutter by landmarks). Without clutter (trials 0-29) 20 gave
/// 4.47 / 3.55 m at L = 0 / 1 against 6.22 / 6.25.
pub const NEAREST_NEIGHBOUR_GATE: f64 = 20.0;

/// The default gate radius of inter-vehicle landmark association \[m\]: a choice (the paper gives
/// none), a few times the range noise σ_d = 1 m and a quarter of the OSPA cutoff c = 20 m, so
/// that landmarks closer than this are taken as one. A wider gate, to let consensus act on
/// frames further apart, did not help: 10 m on paper-sim (D-FastSLAM, L = 1, trials 0-29,
/// 2026-12-24, a throwaway build) gave 9.39 m / OSPA 14.22 m against 8.52 / 14.16 (paired
/// +0.88 ± 0.56 m, lower in 10 of 30).
pub const FUSION_RADIUS: f64 = 5.0;

/// The default import exclusion radius of map fusion \[m\]: four fusion radii. A neighbour's
/// landmark that the assignment leaves unmatched but that lies this close to one the vehicle
/// holds is taken for that landmark seen from the neighbour's drifted frame, not imported
/// ([`crate::baselines::map_fusion`]). A choice for paper-sim's scale (85 landmarks in
/// 900 m × 900 m, ~100 m apart; vehicle frames metres apart at L = 0).
pub const IMPORT_EXCLUSION_RADIUS: f64 = 20.0;

/// How measurements are associated with landmarks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Association {
    /// Unknown association: nearest neighbour (FastSLAM) or 2-D assignment (EKF-SLAM) under the
    /// Mahalanobis gate; landmarks across vehicles by 2-D assignment.
    Unknown,
    /// Known association (the "KA" setting, Appendix C): each measurement carries the label of
    /// the landmark that produced it; landmarks across vehicles are matched by label.
    Known,
}

/// Everything a baseline estimator needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BaselineConfig {
    /// Particles per vehicle (FastSLAM).
    pub particles: usize,
    /// Motion model (54).
    pub motion: UnicycleModel,
    /// Range-bearing sensor (59).
    pub sensor: RangeBearingModel,
    /// Field of view (15).
    pub fov: FieldOfView,
    /// Resample when the effective sample size falls below this fraction of the particles.
    pub resample_fraction: f64,
    /// Measurement-to-landmark association.
    pub association: Association,
    /// Gate on the squared Mahalanobis distance of a measurement's innovation, for C-EKF-SLAM's
    /// 2-D assignment (its innovation covariance holds the joint pose-landmark covariance).
    pub association_gate: f64,
    /// Gate on the squared Mahalanobis distance of a measurement's innovation, for FastSLAM's
    /// nearest-neighbour association; it also sets `p₀`
    /// ([`Self::new_landmark_log_likelihood`]). Why wider: [`NEAREST_NEIGHBOUR_GATE`].
    pub nearest_neighbour_gate: f64,
    /// Gate radius \[m\] on the distance between two vehicles' landmark estimates, for the 2-D
    /// assignment of map fusion (why not a Mahalanobis gate: [`crate::baselines::map_fusion`]).
    pub fusion_radius: f64,
    /// Radius \[m\] within which an unmatched landmark of a neighbour is not imported because
    /// the vehicle already holds one (0: every unmatched landmark is imported; Appendix C's
    /// union). Only with unknown association.
    pub import_exclusion_radius: f64,
    /// Variance \[m²\] per axis added to the covariance of every landmark the vehicle
    /// broadcasts, for the error of its frame relative to its neighbours'
    /// ([`FilterConfig::broadcast_frame_variance`], 0: none). When it is positive, fusion moves
    /// an own landmark's mean by (82) but keeps its covariance ([`crate::baselines::fastslam`]).
    pub frame_variance: f64,
    /// Length of the false-landmark check period in steps (5 s in the paper).
    pub removal_period: usize,
    /// A landmark detected no more than this many times during a period is false (2 in the
    /// paper), provided it was inside the field of view more often than that (see
    /// [`crate::baselines::tracks`]).
    pub max_false_detections: u32,
    /// The filter's [`FilterConfig::empty_scan_is_no_scan`]: in datasets an empty scan means "no
    /// frame", and a step without a frame is no opportunity to detect a landmark in view. Without
    /// it, MRCLAM's 50 Hz steps (a camera frame every ~0.23 s) would give a landmark in view ~250
    /// opportunities per 5 s period against a handful of frames, and the false-landmark rule
    /// would delete true landmarks at almost every period end.
    pub empty_scan_is_no_scan: bool,
    /// How FastSLAM's pose estimate is taken from its particles: the filter's
    /// [`FilterConfig::estimate`], so that every algorithm of a scenario takes its pose estimate
    /// the same way (the weighted mean (7) by default, or the highest-weight particle (11)).
    /// FastSLAM's map, broadcast and scored, stays the highest-weight particle's (Appendix C).
    pub estimate: EstimateKind,
}

impl BaselineConfig {
    /// The baseline parameters for a scenario's filter configuration: its models, FoV, particle
    /// count and resampling fraction, the χ²(2) 99 % gate for C-EKF-SLAM and
    /// [`NEAREST_NEIGHBOUR_GATE`] for FastSLAM, and a 5 s removal period.
    #[must_use]
    pub fn from_filter(cfg: &FilterConfig, association: Association) -> Self {
        let period = (5.0 / cfg.motion.dt).round().max(1.0) as usize;
        Self {
            particles: cfg.particles,
            motion: cfg.motion,
            sensor: cfg.sensor,
            fov: cfg.fov,
            resample_fraction: cfg.resample_fraction,
            association,
            association_gate: CHI2_2DOF_99,
            nearest_neighbour_gate: NEAREST_NEIGHBOUR_GATE,
            fusion_radius: FUSION_RADIUS,
            import_exclusion_radius: IMPORT_EXCLUSION_RADIUS,
            frame_variance: cfg.broadcast_frame_variance,
            removal_period: period,
            max_false_detections: 2,
            empty_scan_is_no_scan: cfg.empty_scan_is_no_scan,
            estimate: cfg.estimate,
        }
    }

    /// Whether the scan `zs` was a chance to detect the landmarks in view: always, unless it is
    /// empty and empty scans mean "no frame" ([`Self::empty_scan_is_no_scan`]).
    #[must_use]
    pub fn is_frame(&self, zs: &[Measurement]) -> bool {
        !(zs.is_empty() && self.empty_scan_is_no_scan)
    }

    /// The likelihood `ln p₀` that FastSLAM gives a measurement that starts a new landmark
    /// (Montemerlo et al. 2003; Thrun et al., Table 13.3, `p₀`): the density of a 2-D Gaussian
    /// innovation with covariance R at the edge of the nearest-neighbour gate
    /// ([`Self::nearest_neighbour_gate`]), `exp(−gate / 2) / (2π σ_d σ_φ)`. A particle that
    /// explains a measurement by a known landmark inside the gate scores above one that calls
    /// it new when its innovation covariance is R; a wider one (an uncertain landmark or pose,
    /// `det S > det R`) lowers the density, so a match near the gate's edge can score below
    /// `p₀`.
    #[must_use]
    pub fn new_landmark_log_likelihood(&self) -> f64 {
        -0.5 * self.nearest_neighbour_gate - (2.0 * PI * self.sensor.sigma_range * self.sensor.sigma_bearing).ln()
    }

    /// Checks every field's range, naming the first bad one.
    ///
    /// # Errors
    /// [`ConfigError`] for the first field out of range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field, value: f64, reason| Err(ConfigError { field, value: value.to_string(), reason });
        let pos = |x: f64| x.is_finite() && x > 0.0;
        validate_particle_filter(self.particles, &self.motion, &self.sensor, self.resample_fraction)?;
        if !pos(self.association_gate) {
            return bad("association_gate", self.association_gate, "must be positive");
        }
        if !pos(self.nearest_neighbour_gate) {
            return bad("nearest_neighbour_gate", self.nearest_neighbour_gate, "must be positive");
        }
        if !pos(self.fusion_radius) {
            return bad("fusion_radius", self.fusion_radius, "must be positive");
        }
        let non_negative = |x: f64| x.is_finite() && x >= 0.0;
        if !non_negative(self.import_exclusion_radius) {
            return bad("import_exclusion_radius", self.import_exclusion_radius, "must be finite and non-negative");
        }
        if !non_negative(self.frame_variance) {
            return bad("frame_variance", self.frame_variance, "must be finite and non-negative");
        }
        if self.removal_period == 0 {
            return bad("removal_period", 0.0, "must be at least 1 step");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_filter_takes_the_world_and_paper_rules() {
        let f = FilterConfig::default();
        let c = BaselineConfig::from_filter(&f, Association::Unknown);
        assert_eq!(c.particles, 100);
        assert_eq!(c.removal_period, 5);
        assert_eq!(c.max_false_detections, 2);
        assert_eq!(c.sensor, f.sensor);
        assert_eq!(c.estimate, EstimateKind::Eap);
        let map = FilterConfig { estimate: EstimateKind::Map, ..f.clone() };
        assert_eq!(BaselineConfig::from_filter(&map, Association::Known).estimate, EstimateKind::Map);
        assert!(c.validate().is_ok());
        // χ²(2) quantile: P(χ² > g) = exp(−g/2) = 0.01
        assert!(((-0.5 * CHI2_2DOF_99).exp() - 0.01).abs() < 1e-15);
        let e = BaselineConfig { removal_period: 0, ..c.clone() }.validate().unwrap_err();
        assert_eq!(e.field, "removal_period");
        assert_eq!((c.import_exclusion_radius, c.frame_variance), (IMPORT_EXCLUSION_RADIUS, 0.0));
        let widened = FilterConfig { broadcast_frame_variance: 4.0, ..f.clone() };
        assert_eq!(BaselineConfig::from_filter(&widened, Association::Unknown).frame_variance, 4.0);
        for bad_value in [-1.0, f64::NAN, f64::INFINITY] {
            let e = BaselineConfig { import_exclusion_radius: bad_value, ..c.clone() }.validate().unwrap_err();
            assert_eq!(e.field, "import_exclusion_radius");
            let e = BaselineConfig { frame_variance: bad_value, ..c.clone() }.validate().unwrap_err();
            assert_eq!(e.field, "frame_variance");
        }
        assert!(BaselineConfig { import_exclusion_radius: 0.0, ..c.clone() }.validate().is_ok());
        assert_eq!((c.association_gate, c.nearest_neighbour_gate), (CHI2_2DOF_99, NEAREST_NEIGHBOUR_GATE));
        let e = BaselineConfig { association_gate: 0.0, ..c.clone() }.validate().unwrap_err();
        assert_eq!(e.field, "association_gate");
        let e = BaselineConfig { nearest_neighbour_gate: f64::NAN, ..c.clone() }.validate().unwrap_err();
        assert_eq!(e.field, "nearest_neighbour_gate");
    }

    #[test]
    fn shared_fields_are_checked_as_the_filter_checks_them() {
        let f = FilterConfig::default();
        let c = BaselineConfig::from_filter(&f, Association::Unknown);
        let mut bad_motion = c.motion;
        bad_motion.dt = 0.0;
        let mut bad_sensor = c.sensor;
        bad_sensor.sigma_bearing = f64::NAN;
        let cases: [(BaselineConfig, FilterConfig, &str); 4] = [
            (BaselineConfig { particles: 0, ..c.clone() }, FilterConfig { particles: 0, ..f.clone() }, "particles"),
            (
                BaselineConfig { motion: bad_motion, ..c.clone() },
                FilterConfig { motion: bad_motion, ..f.clone() },
                "motion.dt",
            ),
            (
                BaselineConfig { sensor: bad_sensor, ..c.clone() },
                FilterConfig { sensor: bad_sensor, ..f.clone() },
                "sensor.sigma_*",
            ),
            (
                BaselineConfig { resample_fraction: 1.5, ..c.clone() },
                FilterConfig { resample_fraction: 1.5, ..f.clone() },
                "resample_fraction",
            ),
        ];
        for (b, filter, field) in cases {
            assert_eq!(b.validate().unwrap_err().field, field);
            assert_eq!(filter.validate().unwrap_err(), b.validate().unwrap_err());
        }
    }

    #[test]
    fn new_landmark_likelihood_is_the_gate_edge_density() {
        let mut c = BaselineConfig::from_filter(&FilterConfig::default(), Association::Known);
        c.sensor.sigma_range = 2.0;
        c.sensor.sigma_bearing = 0.5;
        c.nearest_neighbour_gate = 4.0;
        // exp(−2) / (2π · 2 · 0.5) = exp(−2) / (2π)
        assert!((c.new_landmark_log_likelihood() - (-2.0 - (2.0 * PI).ln())).abs() < 1e-14);
    }
}
