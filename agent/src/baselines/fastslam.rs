//! D-FastSLAM and D-FastSLAM-KA (Section VII-A, Appendix C): FastSLAM 2.0 (Montemerlo et al.
//! 2003; Thrun, Burgard & Fox, *Probabilistic Robotics*, Table 13.3) on each vehicle, with one
//! EKF per landmark per particle, and consensus on the MAP maps (eq. (81)-(82),
//! [`super::map_fusion`]).
//!
//! One local step, per particle `i` with pose `x^i_{t−1}` and map `{(l_k, μ_k, Σ_k)}`:
//! 1. predict `x̂ = g(x^i_{t−1}, u)` (54) with covariance `R_x = V M Vᵀ`, `V = ∂g/∂u`,
//!    `M = diag(σ_δ², σ_Ω²)`;
//! 2. associate: with unknown association, every measurement `z_j` and landmark `k` give the
//!    innovation `ν = z_j − h(μ_k, x̂)` and `L = H_x R_x H_xᵀ + H_m Σ_k H_mᵀ + R`; pairs with
//!    `νᵀ L⁻¹ ν` inside the gate ([`super::config::NEAREST_NEIGHBOUR_GATE`]) are taken nearest
//!    first, one measurement per landmark and one landmark per measurement (nearest neighbour
//!    with exclusivity); with known association, the landmark with the measurement's label;
//! 3. proposal (the FastSLAM 2.0 step): starting from `N(x̂, R_x)`, an EKF update of the pose
//!    with each associated measurement in scan order, `S = H_x Σ_x H_xᵀ + Q`,
//!    `Q = H_m Σ_k H_mᵀ + R`, `K = Σ_x H_xᵀ S⁻¹`; the pose is drawn from the result;
//! 4. weight: `Π_j N(ν_j; 0, S_j)` with `ν_j` and `S_j` those of the proposal's update in
//!    (3), i.e. the joint likelihood of the associated measurements by the chain rule (exact for
//!    a linear model and distinct landmarks), times `p₀` per new landmark
//!    ([`super::config::BaselineConfig::new_landmark_log_likelihood`]). Thrun et al.'s table
//!    has one measurement per step, where this is their `N(ν; 0, L)`; the product of the
//!    measurements' marginals at `x̂` (as before 2026-12-24) counts the pose error once per
//!    measurement, and so sharpens the weights by about the number of landmarks in view (~4 on
//!    paper-sim; D-FastSLAM-KA without clutter, trial 21, resampled at 30 % of the steps with
//!    the product and 13 % with the chain). Measured on paper-sim (2026-12-24, trials 0-29,
//!    `dmvslam run --algorithm A -L N --trials 30`, the Fig. 5(b) world for the KA variant),
//!    chain against product, both with the best particle's pose: D-FastSLAM-KA L = 1 2.69 m /
//!    OSPA 5.95 m against 3.90 / 7.52 (−1.21 ± 0.27 m, lower in 25 of 30), L = 2 −1.08 ±
//!    0.26 m, L = 0 +0.17 ± 0.35 m;
//!    D-FastSLAM (clutter) L = 0 / 1 / 2 −0.50 ± 0.69, −0.35 ± 0.81, −0.99 ± 0.78 m, no
//!    measurable change;
//! 5. landmark EKF updates from the drawn pose ([`super::landmark_ekf`]), new landmarks from the
//!    measurements that gated with no landmark (with unknown association a measurement that
//!    gated but lost its landmark to a nearer one is dropped: it is likely that landmark
//!    again), detection counters, and every `removal_period` steps the false-landmark rule
//!    ([`super::tracks`]).
//!
//! Then the particles are resampled (low variance) when the ESS falls below the set fraction.
//! The pose estimate ([`FastSlam::pose_estimate`]) is by default the weighted mean over the
//! particles, as DMV-PHD-SLAM's (7); the map, broadcast and scored, is the best particle's.
//! The RNG draws happen in particle order before the parallel part, so a run is a pure function
//! of the seed.

use super::config::{Association, BaselineConfig};
use super::landmark_ekf::{
    initialise_landmark, innovation, log_gaussian_with_inverse, update_landmark, LandmarkEstimate,
};
use super::map_fusion::{fuse_maps, MapMatching};
use super::tracks::{end_period, ends_period, in_view, Track};
use super::{BaselineError, Scan};
use crate::config::EstimateKind;
use crate::gaussian::{mahalanobis_sq, spd_inverse, symmetrize};
use crate::models::{weighted_mean_pose, wrap_angle, Control, Measurement, Pose};
use crate::resample::{resample_if_degenerate, reweight};
use crate::slam::StepReport;
use nalgebra::{Matrix2, Matrix2x3, Matrix3, Matrix3x2, SymmetricEigen, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;

/// A label not yet issued: new landmarks carry it until [`FastSlam::step`] numbers them.
const UNLABELLED: u64 = u64::MAX;

/// One FastSLAM particle: a pose hypothesis and its landmark tracks.
#[derive(Clone, Debug, PartialEq)]
pub struct FastSlamParticle {
    pub pose: Pose,
    pub map: Vec<Track>,
}

/// One vehicle's FastSLAM 2.0 filter.
#[derive(Clone, Debug)]
pub struct FastSlam {
    id: usize,
    cfg: BaselineConfig,
    particles: Vec<FastSlamParticle>,
    log_weights: Vec<f64>,
    best: usize,
    rng: ChaCha8Rng,
    steps: usize,
    next_label: u64,
}

impl FastSlam {
    /// A vehicle whose particles all start at the known `initial_pose` with an empty map.
    #[must_use]
    pub fn new(id: usize, cfg: BaselineConfig, initial_pose: Pose, seed: u64) -> Self {
        let m = cfg.particles.max(1);
        Self {
            id,
            particles: vec![FastSlamParticle { pose: initial_pose, map: Vec::new() }; m],
            log_weights: vec![-(m as f64).ln(); m],
            best: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            steps: 0,
            next_label: 0,
            cfg,
        }
    }

    #[must_use]
    pub fn id(&self) -> usize {
        self.id
    }

    #[must_use]
    pub fn config(&self) -> &BaselineConfig {
        &self.cfg
    }

    #[must_use]
    pub fn particles(&self) -> &[FastSlamParticle] {
        &self.particles
    }

    /// The pose estimate ([`BaselineConfig::estimate`]): the weighted mean over the particles
    /// (7), the heading as the weighted circular mean, or the highest-weight particle's pose
    /// (11). The mean against the best particle on paper-sim, both with the chain weight (module
    /// doc; 2026-12-24, L = 0, trials 0-29): D-FastSLAM-KA without clutter −0.37 ± 0.03 m
    /// (lower in 30 of 30), D-FastSLAM −0.26 ± 0.03 m (29 of 30).
    #[must_use]
    pub fn pose_estimate(&self) -> Pose {
        if self.cfg.estimate == EstimateKind::Map {
            return self.particles[self.best].pose;
        }
        weighted_mean_pose(self.particles.iter().zip(&self.log_weights).map(|(p, lw)| (&p.pose, lw.exp())))
    }

    /// The MAP particle's map (Appendix C, step 2).
    #[must_use]
    pub fn map_estimate(&self) -> Vec<LandmarkEstimate> {
        self.particles[self.best].map.iter().map(|t| t.estimate).collect()
    }

    /// What the vehicle broadcasts: the MAP map without its tentative landmarks (those that
    /// have not passed their first false-landmark check, [`super::tracks`]), each covariance
    /// widened by [`BaselineConfig::frame_variance`] on the diagonal. Sent, a clutter-born
    /// landmark would be taken by the neighbours as confirmed and kept wherever they cannot see
    /// it; on paper-sim with L = 1 that multiplied the maps about tenfold.
    #[must_use]
    pub fn broadcast_map(&self) -> Vec<LandmarkEstimate> {
        let widen = Matrix2::identity() * self.cfg.frame_variance;
        self.particles[self.best]
            .map
            .iter()
            .filter(|t| t.confirmed)
            .map(|t| LandmarkEstimate { cov: t.estimate.cov + widen, ..t.estimate })
            .collect()
    }

    /// The landmark positions of the MAP map.
    #[must_use]
    pub fn landmarks(&self) -> Vec<Vector2<f64>> {
        self.particles[self.best].map.iter().map(|t| t.estimate.mean).collect()
    }

    /// One consensus iteration (Appendix C, step 2): every particle's map fused with the
    /// neighbours' MAP maps, `neighbours` as `(π^rs, map)` sorted by vehicle id.
    ///
    /// With a positive [`BaselineConfig::frame_variance`] (not in the paper) the neighbours'
    /// landmarks arrive widened by it ([`Self::broadcast_map`]): an own landmark takes the mean
    /// of (82), which the widening pulls less far towards the neighbours, and keeps its own
    /// covariance, not (81). A particle's landmark covariance is conditional on its own path;
    /// (81) with a widened neighbour would inflate it at every consensus step the link lasts,
    /// and a wide landmark gates clutter. Imports keep the widened covariance they arrive with,
    /// so that the vehicle's own measurements move them into its frame.
    pub fn fuse(&mut self, own_weight: f64, neighbours: &[(f64, &[LandmarkEstimate])]) {
        if neighbours.is_empty() {
            return;
        }
        let matching = match self.cfg.association {
            Association::Known => MapMatching::ByLabel,
            Association::Unknown => {
                MapMatching::Assignment { radius: self.cfg.fusion_radius, exclusion: self.cfg.import_exclusion_radius }
            }
        };
        let keep_own_cov = self.cfg.frame_variance > 0.0;
        self.particles.par_iter_mut().for_each(|p| {
            let own: Vec<LandmarkEstimate> = p.map.iter().map(|t| t.estimate).collect();
            let fused = fuse_maps(own_weight, &own, neighbours, matching);
            for (t, f) in p.map.iter_mut().zip(fused.own) {
                let cov = if keep_own_cov { t.estimate.cov } else { f.cov };
                t.estimate = LandmarkEstimate { cov, ..f };
            }
            p.map.extend(fused.imported.into_iter().map(Track::imported));
        });
    }

    /// One local step (module doc).
    ///
    /// # Errors
    /// [`BaselineError::MissingLabels`] when the association is known and the scan has no labels.
    pub fn step(&mut self, control: &Control, scan: &Scan<'_>) -> Result<StepReport, BaselineError> {
        let labels = match (self.cfg.association, scan.labels()) {
            (Association::Known, None) => return Err(BaselineError::MissingLabels { vehicle: self.id }),
            (Association::Known, l) => l,
            (Association::Unknown, _) => None,
        };
        let normals: Vec<[f64; 3]> = (0..self.particles.len())
            .map(|_| {
                let a: f64 = self.rng.sample(StandardNormal);
                let b: f64 = self.rng.sample(StandardNormal);
                let c: f64 = self.rng.sample(StandardNormal);
                [a, b, c]
            })
            .collect();
        let cfg = &self.cfg;
        let zs = scan.measurements();
        let log_l: Vec<f64> = self
            .particles
            .par_iter_mut()
            .zip(normals.par_iter())
            .map(|(p, n)| particle_step(cfg, p, control, zs, labels, n))
            .collect();
        // Number the new landmarks (unknown association) in particle order.
        let base = (self.id as u64 + 1) << 40;
        for p in &mut self.particles {
            for t in p.map.iter_mut().filter(|t| t.estimate.label == UNLABELLED) {
                t.estimate.label = base | self.next_label;
                self.next_label += 1;
            }
        }
        self.steps += 1;
        if ends_period(self.steps, self.cfg.removal_period) {
            for p in &mut self.particles {
                end_period(&mut p.map, self.cfg.max_false_detections, self.cfg.removal_period);
            }
        }
        let (weights, best, ess) = reweight(&mut self.log_weights, &log_l);
        self.best = best;
        let max_weight = weights[self.best];
        let pose = self.pose_estimate();
        let components = self.particles[self.best].map.len();
        let resampled = resample_if_degenerate(
            &mut self.particles,
            &mut self.log_weights,
            &mut self.best,
            &weights,
            ess,
            self.cfg.resample_fraction,
            &mut self.rng,
        );
        Ok(StepReport { pose, ess, resampled, max_weight, components })
    }
}

/// The pose covariance of one motion step, `V M Vᵀ` with `V = ∂g/∂u = T [[cos θ, 0], [sin θ, 0], [0, 1]]`.
#[must_use]
pub fn motion_covariance(cfg: &BaselineConfig, pose: &Pose) -> Matrix3<f64> {
    let m = &cfg.motion;
    let (s, c) = pose.theta.sin_cos();
    let v = Matrix3x2::new(c, 0.0, s, 0.0, 0.0, 1.0) * m.dt;
    v * Matrix2::new(m.sigma_speed.powi(2), 0.0, 0.0, m.sigma_turn.powi(2)) * v.transpose()
}

/// One measurement's view of one landmark from a pose: innovation and Jacobians.
struct Linearised {
    nu: Vector2<f64>,
    hx: Matrix2x3<f64>,
    /// `Q = H_m Σ H_mᵀ + R`.
    q: Matrix2<f64>,
}

fn linearise(cfg: &BaselineConfig, track: &Track, pose: &Pose, z: &Measurement) -> Option<Linearised> {
    let s = &cfg.sensor;
    let hm = s.jacobian(&track.estimate.mean, pose)?;
    let hx = s.pose_jacobian(&track.estimate.mean, pose)?;
    let nu = innovation(z, &s.predict(&track.estimate.mean, pose));
    let q = symmetrize(&(hm * track.estimate.cov * hm.transpose() + s.noise_cov()));
    Some(Linearised { nu, hx, q })
}

/// Steps 1-5 of the module doc for one particle; returns the log-likelihood increment.
fn particle_step(
    cfg: &BaselineConfig,
    p: &mut FastSlamParticle,
    control: &Control,
    zs: &[Measurement],
    labels: Option<&[u64]>,
    normals: &[f64; 3],
) -> f64 {
    let predicted = cfg.motion.propagate(&p.pose, control, [0.0, 0.0]);
    let rx = motion_covariance(cfg, &p.pose);
    let gate = cfg.nearest_neighbour_gate;
    let reach = (cfg.fov.max_range + 5.0 * cfg.sensor.sigma_range + 10.0).powi(2);
    // (measurement, track) associations; `gated[j]`: z_j fell inside some landmark's gate.
    let mut assoc: Vec<(usize, usize)> = Vec::new();
    let mut gated = vec![false; zs.len()];
    match labels {
        Some(labels) => {
            for (j, l) in labels.iter().enumerate() {
                if let Some(k) = p.map.iter().position(|t| t.estimate.label == *l) {
                    assoc.push((j, k));
                    gated[j] = true;
                }
            }
        }
        None => {
            let mut cands: Vec<(f64, usize, usize)> = Vec::new();
            for (k, t) in p.map.iter().enumerate() {
                if (t.estimate.mean - predicted.position()).norm_squared() > reach {
                    continue;
                }
                for (j, z) in zs.iter().enumerate() {
                    let Some(lin) = linearise(cfg, t, &predicted, z) else { continue };
                    let l = symmetrize(&(lin.hx * rx * lin.hx.transpose() + lin.q));
                    if let Some(d) = mahalanobis_sq(&lin.nu, &l) {
                        if d < gate {
                            cands.push((d, j, k));
                            gated[j] = true;
                        }
                    }
                }
            }
            cands.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
            let mut z_used = vec![false; zs.len()];
            let mut k_used = vec![false; p.map.len()];
            for (_, j, k) in cands {
                if !z_used[j] && !k_used[k] {
                    z_used[j] = true;
                    k_used[k] = true;
                    assoc.push((j, k));
                }
            }
            assoc.sort_unstable();
        }
    }
    // Proposal (sequential pose EKF) and, from its innovations, the weight (module doc, 3-4).
    let mut log_w = 0.0;
    let mut mu = Vector3::new(predicted.x, predicted.y, predicted.theta);
    let mut sigma = rx;
    for &(j, k) in &assoc {
        let cur = Pose::new(mu.x, mu.y, mu.z);
        let Some(lin) = linearise(cfg, &p.map[k], &cur, &zs[j]) else { continue };
        let s = symmetrize(&(lin.hx * sigma * lin.hx.transpose() + lin.q));
        let Some(si) = spd_inverse(&s) else {
            log_w += f64::NEG_INFINITY;
            continue;
        };
        log_w += log_gaussian_with_inverse(&lin.nu, &s, &si);
        let gain = sigma * lin.hx.transpose() * si;
        mu += gain * lin.nu;
        mu.z = wrap_angle(mu.z);
        let a = Matrix3::identity() - gain * lin.hx;
        sigma = a * sigma;
        sigma = (sigma + sigma.transpose()) * 0.5;
    }
    // Every measurement not explained by a landmark (new, or dropped after losing its landmark)
    // has the likelihood p₀, so all particles account for the whole scan.
    log_w += (zs.len() - assoc.len()) as f64 * cfg.new_landmark_log_likelihood();
    // Draw the pose from N(μ, Σ) (Σ is positive semi-definite: no lateral motion noise).
    let eig = SymmetricEigen::new(sigma);
    let mut x = mu;
    for (k, n) in normals.iter().enumerate() {
        x += eig.eigenvectors.column(k) * (eig.eigenvalues[k].max(0.0).sqrt() * n);
    }
    let pose = Pose::new(x.x, x.y, wrap_angle(x.z));
    p.pose = pose;
    // Landmark updates and counters, then new landmarks.
    let mut detected = vec![false; p.map.len()];
    for &(j, k) in &assoc {
        let t = &mut p.map[k];
        if let Some(u) = update_landmark(&cfg.sensor, &t.estimate.mean, &t.estimate.cov, &pose, &zs[j]) {
            t.estimate.mean = u.mean;
            t.estimate.cov = u.cov;
        }
        detected[k] = true;
    }
    let sensed = cfg.is_frame(zs);
    for (t, d) in p.map.iter_mut().zip(&detected) {
        let seen = sensed && in_view(&cfg.sensor, &cfg.fov, &pose, &t.estimate);
        t.tick(*d, seen);
    }
    for (j, z) in zs.iter().enumerate() {
        if gated[j] {
            continue;
        }
        let (mean, cov) = initialise_landmark(&cfg.sensor, &pose, z);
        let label = labels.map_or(UNLABELLED, |l| l[j]);
        if label != UNLABELLED && p.map.iter().any(|t| t.estimate.label == label) {
            continue; // a label seen twice in one scan starts one landmark
        }
        p.map.push(Track::born(LandmarkEstimate { label, mean, cov }));
    }
    log_w
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::landmark_ekf::log_gaussian;
    use crate::config::FilterConfig;

    fn cfg(association: Association, sigma_turn: f64) -> BaselineConfig {
        let mut c = BaselineConfig::from_filter(&FilterConfig::default(), association);
        c.sensor.sigma_range = 1.0;
        c.sensor.sigma_bearing = 0.1;
        c.motion.sigma_speed = 0.0;
        c.motion.sigma_turn = sigma_turn;
        c
    }

    fn particle(mean: Vector2<f64>, cov: Matrix2<f64>) -> FastSlamParticle {
        let estimate = LandmarkEstimate { label: 5, mean, cov };
        FastSlamParticle { pose: Pose::new(0.0, 0.0, 0.0), map: vec![Track::born(estimate)] }
    }

    /// The particle step's counters: a step with an empty scan is a chance to see a landmark in
    /// view unless empty scans mean "no frame" (`empty_scan_is_no_scan`).
    #[test]
    fn empty_scan_counts_as_a_chance_only_when_it_is_a_frame() {
        for (no_frame, opportunities) in [(false, 2), (true, 1)] {
            let mut c = cfg(Association::Unknown, 0.0);
            c.empty_scan_is_no_scan = no_frame;
            let mut p = particle(Vector2::new(10.0, 0.0), Matrix2::identity());
            particle_step(&c, &mut p, &Control::default(), &[], None, &[0.0; 3]);
            assert_eq!((p.map[0].detections, p.map[0].opportunities, p.map[0].age), (1, opportunities, 2));
        }
    }

    /// Without motion noise the proposal is the prediction, and the particle step is the landmark
    /// EKF of `landmark_ekf` (μ' = (10.5, 0.25), P' = ½ I) with weight ln N(ν; 0, S) =
    /// −ln(0.4π) − 0.3125.
    #[test]
    fn landmark_update_and_weight_by_hand() {
        let c = cfg(Association::Unknown, 0.0);
        let mut p = particle(Vector2::new(10.0, 0.0), Matrix2::identity());
        let zs = [Measurement::new(11.0, 0.05)];
        let lw = particle_step(&c, &mut p, &Control::default(), &zs, None, &[0.3, -1.0, 2.0]);
        assert_eq!(p.pose, Pose::new(0.0, 0.0, 0.0));
        assert_eq!(p.map.len(), 1);
        assert!((p.map[0].estimate.mean - Vector2::new(10.5, 0.25)).norm() < 1e-12);
        assert!((p.map[0].estimate.cov - Matrix2::identity() * 0.5).norm() < 1e-12);
        assert!((lw - (-(0.4 * std::f64::consts::PI).ln() - 0.3125)).abs() < 1e-12, "{lw}");
        assert_eq!((p.map[0].detections, p.map[0].opportunities, p.map[0].age), (2, 2, 2));
    }

    /// The FastSLAM 2.0 proposal: heading variance T² σ_Ω² = 0.01, a known landmark at (10, 0)
    /// seen at bearing 0.05: S = diag(1, 0.02), heading gain −½, so the proposal is
    /// N(θ; −0.025, 0.005) (zero draws give its mean) and the weight is ln N(ν; 0, L) with
    /// L = H_x R_x H_xᵀ + R = diag(1, 0.02): −ln(2π √0.02) − 0.0625.
    #[test]
    fn proposal_uses_the_measurement_by_hand() {
        let c = cfg(Association::Unknown, 0.1);
        let mut p = particle(Vector2::new(10.0, 0.0), Matrix2::zeros());
        let zs = [Measurement::new(10.0, 0.05)];
        let lw = particle_step(&c, &mut p, &Control::default(), &zs, None, &[0.0, 0.0, 0.0]);
        assert!(p.pose.x.abs() < 1e-12 && p.pose.y.abs() < 1e-12, "{:?}", p.pose);
        assert!((p.pose.theta + 0.025).abs() < 1e-12, "{:?}", p.pose);
        let expect = -(2.0 * std::f64::consts::PI * 0.02f64.sqrt()).ln() - 0.0625;
        assert!((lw - expect).abs() < 1e-12, "{lw} vs {expect}");
        // A unit draw along the one uncertain direction moves the heading by √0.005.
        let mut q = particle(Vector2::new(10.0, 0.0), Matrix2::zeros());
        particle_step(&c, &mut q, &Control::default(), &zs, None, &[1.0, 1.0, 1.0]);
        assert!(((q.pose.theta + 0.025).abs() - 0.005f64.sqrt()).abs() < 1e-9, "{:?}", q.pose);
        assert!(q.pose.x.abs() < 1e-9 && q.pose.y.abs() < 1e-9);
    }

    /// Two measurements share the pose error, so the weight is their joint marginal likelihood,
    /// not the product of their marginals. Known landmarks at (10, 0) and (0, 10), heading
    /// variance 0.01, σ_φ² = 0.01, both bearings 0.05 rad off: the bearing is linear in θ, so
    /// the chain of (3) is exact, and the bearing innovations b = (0.05, 0.05) are jointly
    /// N(0, C), C = 0.01·11ᵀ + 0.01·I, bᵀC⁻¹b = 1/6, det C = 3e-4; the ranges agree exactly
    /// (σ_d = 1). Weight: −1/12 − 2 ln 2π − ½ ln 3e-4. (The product of marginals would give
    /// −0.125 − 2 ln 2π − ln 0.02.) The proposal mean is θ = −0.1/3 (precisions 100 + 100 + 100).
    #[test]
    fn weight_is_the_joint_likelihood_of_the_scan_by_hand() {
        let c = cfg(Association::Unknown, 0.1);
        let mut p = particle(Vector2::new(10.0, 0.0), Matrix2::zeros());
        p.map.push(Track::born(LandmarkEstimate { label: 6, mean: Vector2::new(0.0, 10.0), cov: Matrix2::zeros() }));
        let zs = [Measurement::new(10.0, 0.05), Measurement::new(10.0, std::f64::consts::FRAC_PI_2 + 0.05)];
        let lw = particle_step(&c, &mut p, &Control::default(), &zs, None, &[0.0, 0.0, 0.0]);
        let two_pi = 2.0 * std::f64::consts::PI;
        let expect = -1.0 / 12.0 - 2.0 * two_pi.ln() - 0.5 * 3e-4f64.ln();
        assert!((lw - expect).abs() < 1e-9, "{lw} vs {expect}");
        assert!((p.pose.theta + 0.1 / 3.0).abs() < 1e-12, "{:?}", p.pose);
        assert_eq!(p.map.len(), 2);
    }

    /// The pose estimate by hand: particles at (0, 0, 0.1) and (2, 0, −0.1) with weights ¾ and
    /// ¼ give the mean (0.5, 0, atan(½ tan 0.1)) (circular mean: Σ w sin θ = ½ sin 0.1,
    /// Σ w cos θ = cos 0.1), or, as MAP, the first particle's pose.
    #[test]
    fn pose_estimate_is_the_weighted_mean_or_the_best_particle() {
        for (kind, expect) in [
            (EstimateKind::Eap, Pose::new(0.5, 0.0, (0.5 * 0.1f64.tan()).atan())),
            (EstimateKind::Map, Pose::new(0.0, 0.0, 0.1)),
        ] {
            let mut c = cfg(Association::Known, 0.0);
            c.particles = 2;
            c.estimate = kind;
            let mut v = FastSlam::new(0, c, Pose::new(0.0, 0.0, 0.0), 1);
            v.particles[0].pose = Pose::new(0.0, 0.0, 0.1);
            v.particles[1].pose = Pose::new(2.0, 0.0, -0.1);
            v.log_weights = vec![0.75f64.ln(), 0.25f64.ln()];
            v.best = 0;
            let p = v.pose_estimate();
            assert!((p.x - expect.x).abs() < 1e-12 && p.y.abs() < 1e-12, "{kind:?}: {p:?}");
            assert!((p.theta - expect.theta).abs() < 1e-12, "{kind:?}: {p:?}");
        }
    }

    /// Nearest neighbour with exclusivity: of two measurements near one landmark the nearer
    /// updates it, the other (gated) is dropped; a measurement outside every gate starts a
    /// landmark; each unexplained measurement costs ln p₀.
    #[test]
    fn association_nearest_first() {
        let c = cfg(Association::Unknown, 0.0);
        let mut p = particle(Vector2::new(10.0, 0.0), Matrix2::identity());
        let zs = [Measurement::new(12.0, 0.0), Measurement::new(10.2, 0.0), Measurement::new(30.0, 0.5)];
        let lw = particle_step(&c, &mut p, &Control::default(), &zs, None, &[0.0; 3]);
        assert_eq!(p.map.len(), 2);
        // updated with z = 10.2: K_r = ½
        assert!((p.map[0].estimate.mean.x - 10.1).abs() < 1e-9, "{:?}", p.map[0].estimate.mean);
        assert_eq!(p.map[1].estimate.label, UNLABELLED);
        let s = Matrix2::new(2.0, 0.0, 0.0, 0.02);
        let expect = log_gaussian(&Vector2::new(0.2, 0.0), &s).unwrap() + 2.0 * c.new_landmark_log_likelihood();
        assert!((lw - expect).abs() < 1e-12);
    }

    /// Known association: labels decide, whatever the distance; missing labels are an error.
    #[test]
    fn known_association_by_label() {
        let mut v = FastSlam::new(0, cfg(Association::Known, 0.0), Pose::default(), 1);
        let zs = [Measurement::new(20.0, 0.0)];
        assert_eq!(
            v.step(&Control::default(), &Scan::unlabelled(&zs)),
            Err(BaselineError::MissingLabels { vehicle: 0 })
        );
        v.step(&Control::default(), &Scan::labelled(&zs, &[8]).unwrap()).unwrap();
        let far = [Measurement::new(30.0, 0.0), Measurement::new(30.0, 0.0)];
        v.step(&Control::default(), &Scan::labelled(&far, &[8, 9]).unwrap()).unwrap();
        let m = v.map_estimate();
        assert_eq!(m.iter().map(|l| l.label).collect::<Vec<_>>(), vec![8, 9]);
        assert!(m[0].mean.x > 24.0);
    }

    /// Unknown association: new landmarks get vehicle-unique labels in particle order.
    #[test]
    fn labels_are_issued_per_vehicle() {
        let mut c = cfg(Association::Unknown, 0.0);
        c.particles = 3;
        let mut v = FastSlam::new(2, c, Pose::default(), 1);
        let zs = [Measurement::new(20.0, 0.0)];
        v.step(&Control::default(), &Scan::unlabelled(&zs)).unwrap();
        let labels: Vec<u64> = v.particles().iter().map(|p| p.map[0].estimate.label).collect();
        assert_eq!(labels, vec![3 << 40, (3 << 40) | 1, (3 << 40) | 2]);
    }

    /// Consensus with a neighbour's MAP map: every particle fuses (81)-(82) and imports.
    #[test]
    fn fuse_updates_every_particle() {
        let mut c = cfg(Association::Known, 0.0);
        c.particles = 2;
        let mut v = FastSlam::new(0, c, Pose::default(), 1);
        let zs = [Measurement::new(20.0, 0.0)];
        v.step(&Control::default(), &Scan::labelled(&zs, &[8]).unwrap()).unwrap();
        let mine = v.map_estimate()[0];
        let theirs = vec![
            LandmarkEstimate { label: 8, mean: mine.mean + Vector2::new(1.0, 0.0), cov: mine.cov },
            LandmarkEstimate { label: 3, mean: Vector2::new(-50.0, 0.0), cov: Matrix2::identity() },
        ];
        v.fuse(0.5, &[(0.5, &theirs)]);
        for p in v.particles() {
            assert_eq!(p.map.len(), 2);
            assert!((p.map[0].estimate.mean - (mine.mean + Vector2::new(0.5, 0.0))).norm() < 1e-9);
            assert_eq!(p.map[1].estimate, theirs[1]);
            assert_eq!((p.map[1].detections, p.map[1].opportunities), (0, 0));
        }
    }

    /// The frame variance, by hand: own landmark (0, 0) with P = I, sent as 3 I with σ² = 2;
    /// a neighbour's (4, 0) arriving as 3 I. (82) with π = ½: P̄ = [½ I + ⅙ I]⁻¹ = 1.5 I,
    /// m = 1.5 (⅙ (4, 0)) = (1, 0). With σ² > 0 the own covariance stays I, without it (81)
    /// gives 1.5 I; the import keeps the 3 I it came with.
    #[test]
    fn frame_variance_widens_the_broadcast_and_keeps_own_covariances() {
        let i = Matrix2::identity();
        for (variance, fused_cov) in [(2.0, i), (0.0, i * 1.5)] {
            let mut c = cfg(Association::Known, 0.0);
            c.particles = 1;
            c.frame_variance = variance;
            let mut v = FastSlam::new(0, c, Pose::default(), 1);
            let own = LandmarkEstimate { label: 8, mean: Vector2::zeros(), cov: i };
            let tentative = LandmarkEstimate { label: 9, mean: Vector2::new(30.0, 0.0), cov: i };
            v.particles[0].map = vec![Track { confirmed: true, ..Track::born(own) }, Track::born(tentative)];
            assert_eq!(v.broadcast_map(), vec![LandmarkEstimate { cov: i * (1.0 + variance), ..own }]);
            assert_eq!(v.map_estimate(), vec![own, tentative]);
            let theirs = [
                LandmarkEstimate { label: 8, mean: Vector2::new(4.0, 0.0), cov: i * 3.0 },
                LandmarkEstimate { label: 3, mean: Vector2::new(-50.0, 0.0), cov: i * 3.0 },
            ];
            v.fuse(0.5, &[(0.5, &theirs)]);
            let map = v.map_estimate();
            assert!((map[0].mean - Vector2::new(1.0, 0.0)).norm() < 1e-12, "{}", map[0].mean);
            assert!((map[0].cov - fused_cov).norm() < 1e-12, "{}", map[0].cov);
            assert_eq!((map[1], map[2]), (tentative, theirs[1]));
        }
    }
}
