//! The GM-PHD correction of one particle's map with the Δ-based adaptive birth (48)-(50), and
//! the multi-object likelihood ζ that reweights the particle in (6).
//!
//! For a predicted map `G + Δ` and a pose hypothesis `x`, the corrected map is
//! - a) missed detections `(1 − P_D,j) w_j N(μ_j, P_j)`,
//! - b) EKF-updated components `P_D,j w_j q_j(z) / L(z) · N(μ_j + K_j ν_j, P_j⁺)` for every gated
//!   pair (z, j), with the Joseph form for `P_j⁺` and `q_j(z) = N(z; h(μ_j), S_j)`,
//! - c) one birth per measurement `P_D Δ r_z / L(z) · N(g(z, x), G R Gᵀ)`: `∫ g(z|m) dm = |det ∂m/∂z|
//!   = r` for range-bearing, so the Δ term contributes `P_D Δ r_z` to every denominator,
//!
//! with `L(z) = κ(z) + P_D Δ r_z + Σ_j P_D,j w_j q_j(z)`. Term d), `(1 − P_D) Δ`, is the implicit
//! uniform part and is not stored (51).

use crate::config::{FilterConfig, LikelihoodKind};
use crate::gaussian::{symmetrize, Component};
use crate::models::{wrap_angle, Measurement, Pose};
use crate::sight::{Sight, View};
use nalgebra::{Cholesky, Matrix2, Vector2};
use std::f64::consts::PI;

/// The linearised measurement prediction of one component that is inside the field of view.
#[derive(Clone, Copy, Debug)]
struct Predicted {
    /// Index into the predicted map.
    index: usize,
    z_hat: Vector2<f64>,
    s_inv: Matrix2<f64>,
    /// `1 / (2π √det S)`, the peak of `q_j`.
    norm: f64,
    gain: nalgebra::Matrix2<f64>,
    cov_post: Matrix2<f64>,
}

/// The outcome of correcting one particle.
#[derive(Clone, Debug, PartialEq)]
pub struct Correction {
    /// The corrected GM part `G_{t|t}` (50), not yet pruned or merged.
    pub map: Vec<Component>,
    /// `log ζ(Z_t | Z_{1:t−1}, x_{0:t})` up to a constant shared by all particles.
    pub log_likelihood: f64,
    /// Indices (into the predicted map) of the components that were unchanged because they
    /// were outside the field of view; they come first in `map`, in index order.
    pub untouched: usize,
}

/// Builds the birth component of (48) c) for measurement `z` seen from `pose`: mean `g(z, x)`,
/// covariance `G R Gᵀ`, and the unnormalised weight `P_D Δ r_z` (divide by `L(z)`).
#[must_use]
pub fn birth_component(cfg: &FilterConfig, z: &Measurement, pose: &Pose) -> Component {
    let g = cfg.sensor.inverse_jacobian(z, pose);
    let cov = symmetrize(&(g * cfg.sensor.noise_cov() * g.transpose()));
    Component { weight: cfg.detection_probability * cfg.delta * z.range, mean: cfg.sensor.inverse(z, pose), cov }
}

/// Linearises every component whose predicted measurement falls in the field of view.
///
/// "In the field of view" is [`View::sees`], which is `fov.contains(sensor.predict(m))` bit for
/// bit (tested in [`crate::sight`]) but decides the points off to the side of the sector
/// without `atan2` and `hypot` (measured: 1-4 % of the local step on paper-sim).
fn predict_measurements(cfg: &FilterConfig, map: &[Component], pose: &Pose) -> (Vec<Predicted>, Vec<bool>) {
    let r = cfg.sensor.noise_cov();
    let view = View::new(Sight { sensor: cfg.sensor, fov: cfg.fov }, *pose);
    let mut out = Vec::new();
    let mut in_view = vec![false; map.len()];
    for (index, c) in map.iter().enumerate() {
        if !view.sees(&c.mean) {
            continue;
        }
        let zh = cfg.sensor.predict(&c.mean, pose);
        let Some(h) = cfg.sensor.jacobian(&c.mean, pose) else { continue };
        let s = symmetrize(&(h * c.cov * h.transpose() + r));
        let Some(chol) = Cholesky::new(s) else { continue };
        let s_inv = chol.inverse();
        let l = chol.l();
        let sqrt_det = l[(0, 0)] * l[(1, 1)];
        let gain = c.cov * h.transpose() * s_inv;
        let ikh = Matrix2::identity() - gain * h;
        let cov_post = symmetrize(&(ikh * c.cov * ikh.transpose() + gain * r * gain.transpose()));
        in_view[index] = true;
        out.push(Predicted { index, z_hat: zh.as_vector(), s_inv, norm: 1.0 / (2.0 * PI * sqrt_det), gain, cov_post });
    }
    (out, in_view)
}

/// Corrects the predicted map `G_{t|t−1}` of one particle at pose `pose` with the scan `zs`
/// (48)-(50) and computes the particle's multi-object likelihood.
#[must_use]
pub fn correct(cfg: &FilterConfig, map: &[Component], pose: &Pose, zs: &[Measurement]) -> Correction {
    let pd = cfg.detection_probability;
    let (pred, in_view) = predict_measurements(cfg, map, pose);
    // Sized once for everything pushed below (untouched, missed detections, at most one
    // detection per predicted component and one birth per measurement): growing it copied the
    // whole map again, per particle.
    let mut out: Vec<Component> = Vec::with_capacity(map.len() + zs.len() * (pred.len() + 1));
    out.extend(map.iter().zip(&in_view).filter(|(_, v)| !**v).map(|(c, _)| *c));
    let untouched = out.len();
    let predicted_mass: f64 = pred.iter().map(|p| pd * map[p.index].weight).sum();
    // Missed detections, a).
    out.extend(pred.iter().map(|p| {
        let c = map[p.index];
        Component { weight: (1.0 - pd) * c.weight, ..c }
    }));
    let mut log_sum_l = 0.0;
    let mut q = vec![0.0; pred.len()];
    let mut nus = vec![Vector2::zeros(); pred.len()];
    for z in zs {
        let zv = z.as_vector();
        let birth = birth_component(cfg, z, pose);
        let mut denom = cfg.clutter_intensity + birth.weight;
        for (k, p) in pred.iter().enumerate() {
            let mut nu = zv - p.z_hat;
            nu.y = wrap_angle(nu.y);
            let m2 = (nu.transpose() * p.s_inv * nu)[(0, 0)];
            q[k] = if m2 <= cfg.measurement_gate { p.norm * (-0.5 * m2).exp() } else { 0.0 };
            nus[k] = nu;
            denom += pd * map[p.index].weight * q[k];
        }
        log_sum_l += denom.ln();
        // Detections, b).
        for (k, p) in pred.iter().enumerate() {
            if q[k] > 0.0 {
                let c = &map[p.index];
                out.push(Component {
                    weight: pd * c.weight * q[k] / denom,
                    mean: c.mean + p.gain * nus[k],
                    cov: p.cov_post,
                });
            }
        }
        // Birth from the Δ term, c).
        out.push(Component { weight: birth.weight / denom, ..birth });
    }
    let log_likelihood = match cfg.likelihood {
        LikelihoodKind::SingleCluster => log_sum_l - predicted_mass,
        LikelihoodKind::EmptyMap => empty_map_log_likelihood(map, &out),
        LikelihoodKind::SingleFeature => single_feature_log_likelihood(cfg, map, &out, pose, zs),
    };
    Correction { map: out, log_likelihood, untouched }
}

/// Mullane et al. 2011, eq. (26), the empty-map strategy, up to particle-independent factors:
/// `ζ ∝ Π_z κ(z) · exp(∫v_{t|t} − ∫v_{t|t−1})`, with the GM masses before and after the update.
fn empty_map_log_likelihood(predicted: &[Component], corrected: &[Component]) -> f64 {
    let before: f64 = predicted.iter().map(|c| c.weight).sum();
    let after: f64 = corrected.iter().map(|c| c.weight).sum();
    after - before
}

/// Mullane et al. 2011, eq. (27), the single-feature strategy at the heaviest corrected
/// component m̄, divided by the particle-independent `Π_z κ(z)`:
/// `ζ ∝ [(1 − P_D(m̄)) + P_D(m̄) Σ_z g(z|m̄)/κ(z)] · v_{t|t−1}(m̄)/v_{t|t}(m̄) · exp(∫v_{t|t} − ∫v_{t|t−1})`.
fn single_feature_log_likelihood(
    cfg: &FilterConfig,
    predicted: &[Component],
    corrected: &[Component],
    pose: &Pose,
    zs: &[Measurement],
) -> f64 {
    let mass = empty_map_log_likelihood(predicted, corrected);
    let Some(best) = corrected.iter().max_by(|a, b| a.weight.total_cmp(&b.weight)) else {
        return mass;
    };
    let m = best.mean;
    let zh = cfg.sensor.predict(&m, pose);
    let pd = if cfg.fov.contains(&zh) { cfg.detection_probability } else { 0.0 };
    let r = cfg.sensor.noise_cov();
    let g_sum: f64 = zs
        .iter()
        .map(|z| {
            let mut nu = z.as_vector() - zh.as_vector();
            nu.y = wrap_angle(nu.y);
            crate::gaussian::gaussian_pdf(&nu, &Vector2::zeros(), &r) / cfg.clutter_intensity
        })
        .sum();
    let v_pred: f64 = cfg.delta + predicted.iter().map(|c| c.eval(&m)).sum::<f64>();
    let v_post: f64 = (1.0 - pd) * cfg.delta + corrected.iter().map(|c| c.eval(&m)).sum::<f64>();
    ((1.0 - pd) + pd * g_sum).ln() + v_pred.ln() - v_post.ln() + mass
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::RangeBearingModel;

    fn cfg() -> FilterConfig {
        FilterConfig::default()
    }

    #[test]
    fn birth_weight_and_shape_hand_values() {
        let c = cfg();
        let z = Measurement::new(50.0, 0.0);
        let pose = Pose::new(10.0, 20.0, 0.0);
        let b = birth_component(&c, &z, &pose);
        // weight P_D Δ r, at the inverse-measurement point, covariance diag(σ_d², (r σ_φ)²)
        assert!((b.weight - 0.98 * c.delta * 50.0).abs() < 1e-15);
        assert!((b.mean - Vector2::new(60.0, 20.0)).norm() < 1e-12);
        let sp = 50.0 * c.sensor.sigma_bearing;
        assert!((b.cov - Matrix2::new(1.0, 0.0, 0.0, sp * sp)).norm() < 1e-12);
        // one measurement and an empty map: the birth weight is P_D Δ r / (κ + P_D Δ r)
        let out = correct(&c, &[], &pose, &[z]);
        assert_eq!(out.map.len(), 1);
        let pdr = 0.98 * c.delta * 50.0;
        assert!((out.map[0].weight - pdr / (c.clutter_intensity + pdr)).abs() < 1e-15);
        assert!((out.log_likelihood - (c.clutter_intensity + pdr).ln()).abs() < 1e-12);
    }

    /// A single component with no clutter, no birth and P_D = 1 updates exactly like an EKF.
    #[test]
    fn single_component_update_equals_the_kalman_update() {
        let mut c = cfg();
        c.detection_probability = 1.0;
        c.clutter_intensity = 1e-300;
        c.delta = 1e-300;
        c.sensor = RangeBearingModel { sigma_range: 0.5, sigma_bearing: 0.02, bearing_offset: 0.0 };
        let pose = Pose::new(0.0, 0.0, 0.3);
        let prior = Component::new(1.0, Vector2::new(30.0, 12.0), Matrix2::new(4.0, 1.0, 1.0, 3.0));
        let z = Measurement::new(33.0, 0.1);
        let out = correct(&c, &[prior], &pose, &[z]);
        // missed-detection copy has weight 0, the detection weight is ~1, births ~0
        let upd = out.map.iter().max_by(|a, b| a.weight.total_cmp(&b.weight)).unwrap();
        assert!((upd.weight - 1.0).abs() < 1e-12);
        // Textbook EKF (standard, not Joseph, form for contrast)
        let h = c.sensor.jacobian(&prior.mean, &pose).unwrap();
        let r = c.sensor.noise_cov();
        let s = h * prior.cov * h.transpose() + r;
        let k = prior.cov * h.transpose() * s.try_inverse().unwrap();
        let zh = c.sensor.predict(&prior.mean, &pose);
        let nu = Vector2::new(z.range - zh.range, wrap_angle(z.bearing - zh.bearing));
        let mean = prior.mean + k * nu;
        let cov = (Matrix2::identity() - k * h) * prior.cov;
        assert!((upd.mean - mean).norm() < 1e-9);
        assert!((upd.cov - cov).norm() < 1e-9);
    }

    #[test]
    fn components_outside_the_fov_are_unchanged() {
        let c = cfg();
        let pose = Pose::new(0.0, 0.0, 0.0);
        let behind = Component::new(0.9, Vector2::new(-20.0, 0.0), Matrix2::identity());
        let far = Component::new(0.8, Vector2::new(400.0, 0.0), Matrix2::identity());
        let out = correct(&c, &[behind, far], &pose, &[Measurement::new(20.0, 0.0)]);
        assert_eq!(out.untouched, 2);
        assert_eq!(out.map[0], behind);
        assert_eq!(out.map[1], far);
    }

    #[test]
    fn missed_detection_and_likelihood_hand_values() {
        let c = cfg();
        let pose = Pose::new(0.0, 0.0, 0.0);
        let comp = Component::new(0.6, Vector2::new(40.0, 0.0), Matrix2::identity());
        // no measurements: weight (1 − P_D) w; log ζ = −P_D w
        let out = correct(&c, &[comp], &pose, &[]);
        assert_eq!(out.map.len(), 1);
        assert!((out.map[0].weight - 0.02 * 0.6).abs() < 1e-15);
        assert!((out.log_likelihood + 0.98 * 0.6).abs() < 1e-15);
        // one measurement exactly at the prediction:
        // q = N(0; 0, S), L = κ + P_D Δ r + P_D w q, weights sum with the birth to P_D w q/L + P_D Δ r/L
        let z = Measurement::new(40.0, 0.0);
        let out = correct(&c, &[comp], &pose, &[z]);
        let h = c.sensor.jacobian(&comp.mean, &pose).unwrap();
        let s = h * comp.cov * h.transpose() + c.sensor.noise_cov();
        let q = 1.0 / (2.0 * PI * s.determinant().sqrt());
        let l = c.clutter_intensity + 0.98 * c.delta * 40.0 + 0.98 * 0.6 * q;
        let det_w = out.map[1].weight;
        assert!((det_w - 0.98 * 0.6 * q / l).abs() < 1e-12);
        assert!((out.log_likelihood - (l.ln() - 0.98 * 0.6)).abs() < 1e-12);
        // the three outputs: missed, detected, born
        assert_eq!(out.map.len(), 3);
        assert!((out.map[2].weight - 0.98 * c.delta * 40.0 / l).abs() < 1e-15);
    }

    #[test]
    fn gating_removes_far_pairs_and_bearing_wraps() {
        let c = cfg();
        let pose = Pose::new(0.0, 0.0, 0.0);
        let comp = Component::new(1.0, Vector2::new(40.0, 0.0), Matrix2::identity());
        let out = correct(&c, &[comp], &pose, &[Measurement::new(80.0, 0.0)]);
        assert_eq!(out.map.len(), 2, "missed + birth only");
        // a landmark straight behind a vehicle heading π: the predicted bearing is near 0 and the
        // innovation of a measurement at bearing 2π − ε wraps to −ε
        let pose = Pose::new(0.0, 0.0, PI);
        let comp = Component::new(1.0, Vector2::new(-40.0, 0.0), Matrix2::identity());
        let out = correct(&c, &[comp], &pose, &[Measurement::new(40.0, -1e-4)]);
        assert_eq!(out.map.len(), 3);
        assert!(out.map[1].weight > 0.9);
    }

    #[test]
    fn alternative_likelihoods_prefer_the_right_pose() {
        for kind in [LikelihoodKind::SingleCluster, LikelihoodKind::EmptyMap, LikelihoodKind::SingleFeature] {
            let c = FilterConfig { likelihood: kind, ..cfg() };
            let lm = Component::new(1.0, Vector2::new(50.0, 10.0), Matrix2::identity() * 0.5);
            let truth = Pose::new(0.0, 0.0, 0.0);
            let z = c.sensor.predict(&lm.mean, &truth);
            let good = correct(&c, &[lm], &truth, &[z]).log_likelihood;
            let bad = correct(&c, &[lm], &Pose::new(0.0, 3.0, 0.0), &[z]).log_likelihood;
            assert!(good > bad, "{kind:?}: {good} <= {bad}");
        }
    }
}
