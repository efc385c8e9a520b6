//! The importance distribution that samples each particle's new pose (Algorithm 1, step 2: "via a
//! suitable importance sampling distribution").
//!
//! - [`ProposalKind::MotionPrior`]: the motion model (54) itself; the importance weight is the
//!   multi-object likelihood ζ alone (6).
//! - [`ProposalKind::Linearized`]: the motion prior conditioned on the scan by an EKF in the
//!   control-noise space, as FastSLAM 2.0 does for landmark maps. The motion model (54) is
//!   linear in the noise, `x_t = x̄_t + B w_t` with `x̄_t` the noiseless prediction and
//!   `B = T [[cos θ, 0], [sin θ, 0], [0, 1]]`, so the proposal is a Gaussian
//!   `q(w) = N(w; μ, Σ)` on `w ∈ R²`. Each measurement is associated with the nearest confirmed
//!   component of the particle's map (weight ≥ [`ProposalConfig::min_weight`], squared
//!   Mahalanobis distance ≤ [`ProposalConfig::gate`], each component used once) and folded in by
//!   an EKF update with `S = H_w Σ H_wᵀ + H_m P_j H_mᵀ + R`, relinearised at the running mean.
//!   The importance weight gains `log N(w; 0, Q) − log N(w; μ, Σ)`, so the target posterior is
//!   unchanged: only the sampling is sharper. With ~4 landmarks per scan at σ_φ = 0.5° the
//!   heading posterior is several times narrower than the prior's σ_Ω T = 0.02 rad, so motion-
//!   prior sampling leaves few particles near the peak and the trajectory drifts.

use crate::gaussian::{symmetrize, Component};
use crate::models::{wrap_angle, Control, Measurement, Pose, RangeBearingModel, UnicycleModel};
use nalgebra::{Cholesky, Matrix2, Matrix3x2, Vector2};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Which importance distribution samples the poses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProposalKind {
    /// The motion model (54).
    MotionPrior,
    /// The motion model conditioned on the scan by an EKF on the control noise.
    Linearized,
}

/// Parameters of the [`ProposalKind::Linearized`] proposal.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProposalConfig {
    pub kind: ProposalKind,
    /// Components lighter than this are not used to condition the proposal (they may be
    /// clutter remnants or fresh births).
    pub min_weight: f64,
    /// Gate on the squared Mahalanobis distance of a measurement to a component (χ²₂).
    pub gate: f64,
}

impl Default for ProposalConfig {
    fn default() -> Self {
        Self { kind: ProposalKind::Linearized, min_weight: 0.5, gate: 9.21 }
    }
}

/// A sampled pose and `log p(w) − log q(w)`, the correction of the importance weight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sampled {
    pub pose: Pose,
    pub log_ratio: f64,
    /// Measurements that conditioned the proposal.
    pub associated: usize,
}

/// The prior covariance `Q = diag(σ_δ², σ_Ω²)` of the control noise (54).
fn prior_cov(motion: &UnicycleModel) -> Matrix2<f64> {
    Matrix2::new(motion.sigma_speed.powi(2), 0.0, 0.0, motion.sigma_turn.powi(2))
}

/// The noise-to-pose matrix `B` of (54): `x_t = x̄_t + B w`.
#[must_use]
pub fn noise_to_pose(motion: &UnicycleModel, pose: &Pose) -> Matrix3x2<f64> {
    let (s, c) = pose.theta.sin_cos();
    Matrix3x2::new(motion.dt * c, 0.0, motion.dt * s, 0.0, 0.0, motion.dt)
}

/// A measurement's best association so far.
struct Candidate {
    d2: f64,
    index: usize,
    nu: Vector2<f64>,
    hw: Matrix2<f64>,
    s: Matrix2<f64>,
    s_inv: Matrix2<f64>,
}

/// The proposal `N(μ, Σ)` on the control noise of one particle, or `None` when the prior `Q` is
/// singular (a noiseless motion model: nothing to sample).
#[must_use]
pub fn noise_posterior(
    cfg: &ProposalConfig,
    motion: &UnicycleModel,
    sensor: &RangeBearingModel,
    pose: &Pose,
    u: &Control,
    map: &[Component],
    zs: &[Measurement],
) -> Option<(Vector2<f64>, Matrix2<f64>, usize)> {
    let q = prior_cov(motion);
    Cholesky::new(q)?;
    let mut mean = Vector2::zeros();
    let mut cov = q;
    let b = noise_to_pose(motion, pose);
    let r = sensor.noise_cov();
    let mut used = vec![false; map.len()];
    let mut associated = 0;
    if cfg.kind == ProposalKind::Linearized {
        for z in zs {
            let x = apply(motion, pose, u, &mean);
            let mut best: Option<Candidate> = None;
            for (j, c) in map.iter().enumerate() {
                if used[j] || c.weight < cfg.min_weight {
                    continue;
                }
                let (Some(hm), Some(hx)) = (sensor.jacobian(&c.mean, &x), sensor.pose_jacobian(&c.mean, &x)) else {
                    continue;
                };
                let zh = sensor.predict(&c.mean, &x);
                let nu = Vector2::new(z.range - zh.range, wrap_angle(z.bearing - zh.bearing));
                // cheap pre-gate on range before the 2x2 algebra
                if nu.x.abs() > 10.0 * sensor.sigma_range + 3.0 * c.cov[(0, 0)].sqrt().max(c.cov[(1, 1)].sqrt()) + 5.0 {
                    continue;
                }
                let hw = hx * b;
                let s = symmetrize(&(hw * cov * hw.transpose() + hm * c.cov * hm.transpose() + r));
                let Some(s_inv) = crate::gaussian::spd_inverse(&s) else { continue };
                let d2 = (nu.transpose() * s_inv * nu)[(0, 0)];
                if d2 <= cfg.gate && best.as_ref().is_none_or(|b| d2 < b.d2) {
                    best = Some(Candidate { d2, index: j, nu, hw, s, s_inv });
                }
            }
            if let Some(Candidate { index, nu, hw, s, s_inv, .. }) = best {
                used[index] = true;
                associated += 1;
                let k = cov * hw.transpose() * s_inv;
                mean += k * nu;
                let i_kh = Matrix2::identity() - k * hw;
                // Joseph form; R and the landmark's own spread enter as S − H_w Σ H_wᵀ.
                cov =
                    symmetrize(&(i_kh * cov * i_kh.transpose() + k * (s - hw * cov * hw.transpose()) * k.transpose()));
            }
        }
    }
    Some((mean, cov, associated))
}

/// The pose for noise `w`: `x̄_t + B w` with the heading wrapped, i.e. (54) driven by `u + w`.
#[must_use]
pub fn apply(motion: &UnicycleModel, pose: &Pose, u: &Control, w: &Vector2<f64>) -> Pose {
    motion.propagate(pose, u, [w.x, w.y])
}

/// Samples one particle's new pose from the proposal, using the standard-normal pair `eps`
/// (drawn by the caller in a fixed order, so the result does not depend on threading).
// the eight inputs are the particle's state and the step's data; a bundle would only rename them
#[allow(clippy::too_many_arguments)]
#[must_use]
pub fn sample(
    cfg: &ProposalConfig,
    motion: &UnicycleModel,
    sensor: &RangeBearingModel,
    pose: &Pose,
    u: &Control,
    map: &[Component],
    zs: &[Measurement],
    eps: [f64; 2],
) -> Sampled {
    let prior = || Sampled {
        pose: motion.propagate(pose, u, [eps[0] * motion.sigma_speed, eps[1] * motion.sigma_turn]),
        log_ratio: 0.0,
        associated: 0,
    };
    if cfg.kind == ProposalKind::MotionPrior {
        return prior();
    }
    let Some((mean, cov, associated)) = noise_posterior(cfg, motion, sensor, pose, u, map, zs) else {
        return prior();
    };
    if associated == 0 {
        return prior();
    }
    let Some(chol) = Cholesky::new(cov) else { return prior() };
    let e = Vector2::new(eps[0], eps[1]);
    let w = mean + chol.l() * e;
    let q = prior_cov(motion);
    let (Some(lp), Some(lq)) = (log_normal(&w, &Vector2::zeros(), &q), log_normal(&w, &mean, &cov)) else {
        return prior();
    };
    Sampled { pose: apply(motion, pose, u, &w), log_ratio: lp - lq, associated }
}

/// `log N(x; m, P)` for a 2-D Gaussian, `None` when `P` is not positive definite.
#[must_use]
pub fn log_normal(x: &Vector2<f64>, m: &Vector2<f64>, p: &Matrix2<f64>) -> Option<f64> {
    let chol = Cholesky::new(*p)?;
    let d = x - m;
    let y = chol.l().solve_lower_triangular(&d)?;
    let log_det = 2.0 * (chol.l()[(0, 0)].ln() + chol.l()[(1, 1)].ln());
    Some(-0.5 * y.norm_squared() - 0.5 * log_det - (2.0 * PI).ln())
}

#[cfg(test)]
#[path = "proposal_tests.rs"]
mod tests;
