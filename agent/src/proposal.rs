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
//! - The Victoria Park car (55)-(58) adds its noise `w ∈ R³` to the pose (`B = I₃`), and
//!   [`sample_car`] runs the same EKF on it.

use crate::ackermann::AckermannModel;
use crate::gaussian::{symmetrize, Component};
use crate::models::{wrap_angle, Control, Measurement, Pose, RangeBearingModel, UnicycleModel};
use nalgebra::{Cholesky, Matrix2, Matrix3, Matrix3x2, SMatrix, SVector, Vector2, Vector3};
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

/// A measurement's best association so far, for noise of dimension `N`.
struct Candidate<const N: usize> {
    d2: f64,
    index: usize,
    nu: Vector2<f64>,
    hw: SMatrix<f64, 2, N>,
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
    let b = noise_to_pose(motion, pose);
    condition(cfg, &prior_cov(motion), &b, |w| apply(motion, pose, u, w), sensor, map, zs, NEAR_SHIFT)
}

/// The EKF of [`ProposalKind::Linearized`] on a noise `w ∈ R^N` with prior `N(0, q)` and a pose
/// `pose_at(w)` whose Jacobian in `w` is `b` (exact for both motion models: (54) is linear in
/// its control noise, the car (55) adds its noise to the pose). `None` when `q` is singular.
///
/// The measurements scan a list of nearby components while the pose stays within `near_shift`
/// of the noiseless prediction ([`NEAR_SHIFT`]; `f64::INFINITY` makes the list the whole map,
/// so every measurement scans everything, which the tests compare against).
// the seven inputs of the EKF and the one tuning constant the tests vary
#[allow(clippy::too_many_arguments)]
fn condition<const N: usize>(
    cfg: &ProposalConfig,
    q: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, 3, N>,
    pose_at: impl Fn(&SVector<f64, N>) -> Pose,
    sensor: &RangeBearingModel,
    map: &[Component],
    zs: &[Measurement],
    near_shift: f64,
) -> Option<(SVector<f64, N>, SMatrix<f64, N, N>, usize)> {
    Cholesky::new(*q)?;
    let mut mean = SVector::<f64, N>::zeros();
    let mut cov = *q;
    let r = sensor.noise_cov();
    let mut used = vec![false; map.len()];
    let mut associated = 0;
    if cfg.kind == ProposalKind::Linearized && !zs.is_empty() {
        let range_gate =
            |c: &Component| 10.0 * sensor.sigma_range + 3.0 * c.cov[(0, 0)].sqrt().max(c.cov[(1, 1)].sqrt()) + 5.0;
        // The components that can pass the range pre-gate of some measurement while the pose
        // stays within `near_shift` of the noiseless prediction x0 (triangle inequality, with
        // 1e-6 m for rounding); a measurement met after a larger shift scans the whole map.
        // Same components, same order, so the same association as scanning the whole map.
        let x0 = pose_at(&mean);
        let r_max = zs.iter().map(|z| z.range).fold(0.0, f64::max);
        let r_min = zs.iter().map(|z| z.range).fold(f64::INFINITY, f64::min);
        let near: Vec<usize> = (0..map.len())
            .filter(|&j| {
                let c = &map[j];
                c.weight >= cfg.min_weight
                    && !outside_range_annulus(&c.mean, &x0, (r_min, r_max), range_gate(c) + near_shift + 1e-6)
            })
            .collect();
        for z in zs {
            let x = pose_at(&mean);
            let mut best: Option<Candidate<N>> = None;
            let shift = (x.x - x0.x).hypot(x.y - x0.y);
            // the whole map only in the rare step whose pose moved that far
            let everything: Vec<usize>;
            let scan = if shift <= near_shift {
                &near
            } else {
                everything = (0..map.len()).collect();
                &everything
            };
            for &j in scan {
                let c = &map[j];
                if used[j] || c.weight < cfg.min_weight {
                    continue;
                }
                // cheap pre-gate on range before the 2x2 algebra
                let range_gate = range_gate(c);
                if outside_range_annulus(&c.mean, &x, (z.range, z.range), range_gate) {
                    continue;
                }
                let (Some(hm), Some(hx)) = (sensor.jacobian(&c.mean, &x), sensor.pose_jacobian(&c.mean, &x)) else {
                    continue;
                };
                let zh = sensor.predict(&c.mean, &x);
                let nu = Vector2::new(z.range - zh.range, wrap_angle(z.bearing - zh.bearing));
                if nu.x.abs() > range_gate {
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
                let i_kh = SMatrix::<f64, N, N>::identity() - k * hw;
                // Joseph form; R and the landmark's own spread enter as S − H_w Σ H_wᵀ.
                cov =
                    symmetrize(&(i_kh * cov * i_kh.transpose() + k * (s - hw * cov * hw.transpose()) * k.transpose()));
            }
        }
    }
    Some((mean, cov, associated))
}

/// How far the conditioned pose may move from the noiseless prediction before
/// [`condition`] stops trusting its list of nearby components (metres; the control noise moves
/// a pose by centimetres per step).
const NEAR_SHIFT: f64 = 5.0;

/// Whether landmark `m` is surely outside the annulus `lo − gate ≤ ‖m − x‖ ≤ hi + gate`
/// around the sensor at `x`; with `lo = hi = z`, the range pre-gate `|z − ‖m − x‖| ≤ gate` of
/// [`condition`], on the squared distance, without the `hypot` and `atan2` of a prediction
/// (most of a map is far from any measurement). The annulus is widened by a relative 1e-9
/// against the rounding of `sqrt(d²)` versus `hypot`, so a landmark this rejects would fail
/// the exact pre-gate too, and the results do not change.
#[must_use]
fn outside_range_annulus(m: &Vector2<f64>, x: &Pose, (lo, hi): (f64, f64), gate: f64) -> bool {
    let (dx, dy) = (m.x - x.x, m.y - x.y);
    let d2 = dx * dx + dy * dy;
    let (outer, inner) = ((hi + gate) * (1.0 + 1e-9), (lo - gate) * (1.0 - 1e-9));
    d2 > outer * outer || (inner > 0.0 && d2 < inner * inner)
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

/// `log N(x; m, P)` for an N-D Gaussian, `None` when `P` is not positive definite.
#[must_use]
pub fn log_normal<const N: usize>(x: &SVector<f64, N>, m: &SVector<f64, N>, p: &SMatrix<f64, N, N>) -> Option<f64> {
    let chol = Cholesky::new(*p)?;
    let d = x - m;
    let y = chol.l().solve_lower_triangular(&d)?;
    let log_det = 2.0 * (0..N).fold(0.0, |acc, i| acc + chol.l()[(i, i)].ln());
    Some(-0.5 * y.norm_squared() - 0.5 * log_det - (N as f64 * 0.5) * (2.0 * PI).ln())
}

/// The car (55)-(58) counterpart of [`sample`]: the process noise `w = [w_ξ, w_η, w_θ]` is added
/// to the predicted pose, so `B = I₃` and the EKF of [`ProposalKind::Linearized`] runs on `w`
/// directly, with prior `Q = diag(σ_ξ², σ_η², σ_θ²)`. `eps` are the three standard-normal
/// draws of the step; without an associated measurement (or with `MotionPrior`) the pose is the
/// motion prior's draw `f(x, u) + Q^½ eps`, as before.
// the inputs are the particle's state and the step's data, as for `sample`
#[allow(clippy::too_many_arguments)]
#[must_use]
pub fn sample_car(
    cfg: &ProposalConfig,
    car: &AckermannModel,
    sensor: &RangeBearingModel,
    pose: &Pose,
    u: &Control,
    map: &[Component],
    zs: &[Measurement],
    eps: [f64; 3],
) -> Sampled {
    let at = |w: &Vector3<f64>| car.propagate(pose, u.speed, u.turn_rate, [w.x, w.y, w.z]);
    let scale = Vector3::new(car.sigma_x, car.sigma_y, car.sigma_theta);
    let e = Vector3::new(eps[0], eps[1], eps[2]);
    let prior = || Sampled { pose: at(&e.component_mul(&scale)), log_ratio: 0.0, associated: 0 };
    if cfg.kind == ProposalKind::MotionPrior {
        return prior();
    }
    let q = car.noise_cov();
    let Some((mean, cov, associated)) = condition(cfg, &q, &Matrix3::identity(), at, sensor, map, zs, NEAR_SHIFT)
    else {
        return prior();
    };
    if associated == 0 {
        return prior();
    }
    let Some(chol) = Cholesky::new(cov) else { return prior() };
    let w = mean + chol.l() * e;
    let (Some(lp), Some(lq)) = (log_normal(&w, &Vector3::zeros(), &q), log_normal(&w, &mean, &cov)) else {
        return prior();
    };
    Sampled { pose: at(&w), log_ratio: lp - lq, associated }
}

#[cfg(test)]
#[path = "proposal_tests.rs"]
mod tests;
