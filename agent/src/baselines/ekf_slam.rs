//! C-EKF-SLAM (Section VII-A): one centralised extended Kalman filter over the stacked state of
//! all vehicles and landmarks, `X = [x¹ … x^N m₁ … m_K]` (poses `[ξ η θ]`, landmark positions),
//! with 2-D assignment for measurement-to-landmark association and the false-landmark rule of
//! [`super::tracks`]. Every vehicle's odometry and scan reach the centre at each step.
//!
//! One step: predict every pose with (54) (`F = ∂g/∂x`, process noise `V M Vᵀ`, applied
//! blockwise so a prediction costs O(n) per vehicle, not O(n³)); then, vehicle by vehicle in id
//! order, associate its scan with the landmarks by gated 2-D assignment on the squared
//! Mahalanobis distance of the innovation under `S = H P Hᵀ + R` (with known association: by
//! label), correct with all associated measurements at once, and add one landmark per
//! measurement that gated with none (`m = g(z, x)`, `P_mm = G_x P_xx G_xᵀ + G_z R G_zᵀ`,
//! `P_mX = G_x P_xX`). Every `removal_period` steps the false landmarks leave the state.

use super::assignment::gated_assignment;
use super::config::{Association, BaselineConfig};
use super::estimator::TeamEstimator;
use super::fastslam::motion_covariance;
use super::landmark_ekf::{innovation, LandmarkEstimate};
use super::tracks::{end_period, ends_period, in_view, Track};
use super::{BaselineError, Scan};
use crate::gaussian::{mahalanobis_sq, symmetrize};
use crate::models::{wrap_angle, Control, Measurement, Pose};
use crate::slam::StepReport;
use crate::team::VehicleStepOutcome;
use nalgebra::{DMatrix, DVector, Matrix2, Matrix2x3, Matrix3, Vector2};
use std::time::Instant;

/// The centralised EKF-SLAM of a team.
#[derive(Clone, Debug)]
pub struct CentralEkfSlam {
    cfg: BaselineConfig,
    vehicles: usize,
    x: DVector<f64>,
    p: DMatrix<f64>,
    /// Landmark k occupies rows `3N + 2k ..+2`; its label and counters (the estimate kept in
    /// step with the state after every step).
    tracks: Vec<Track>,
    steps: usize,
    next_label: u64,
}

/// A gated measurement-landmark pair with its linearisation.
struct Pair {
    j: usize,
    k: usize,
    nu: Vector2<f64>,
    hx: Matrix2x3<f64>,
    hm: Matrix2<f64>,
}

impl CentralEkfSlam {
    /// A team whose vehicles start at the known `initial_poses` (zero covariance), no landmarks.
    #[must_use]
    pub fn new(cfg: BaselineConfig, initial_poses: &[Pose]) -> Self {
        let n = initial_poses.len();
        let x = DVector::from_iterator(3 * n, initial_poses.iter().flat_map(|p| [p.x, p.y, p.theta]));
        Self { cfg, vehicles: n, x, p: DMatrix::zeros(3 * n, 3 * n), tracks: Vec::new(), steps: 0, next_label: 0 }
    }

    #[must_use]
    pub fn config(&self) -> &BaselineConfig {
        &self.cfg
    }

    /// The stacked mean and covariance.
    #[must_use]
    pub fn state(&self) -> (&DVector<f64>, &DMatrix<f64>) {
        (&self.x, &self.p)
    }

    /// Vehicle `v`'s pose.
    #[must_use]
    pub fn pose(&self, v: usize) -> Pose {
        Pose::new(self.x[3 * v], self.x[3 * v + 1], self.x[3 * v + 2])
    }

    /// The landmarks with their labels and marginal covariances.
    #[must_use]
    pub fn map_estimate(&self) -> Vec<LandmarkEstimate> {
        self.tracks.iter().map(|t| t.estimate).collect()
    }

    fn lm(&self, k: usize) -> usize {
        3 * self.vehicles + 2 * k
    }

    fn landmark_mean(&self, k: usize) -> Vector2<f64> {
        let i = self.lm(k);
        Vector2::new(self.x[i], self.x[i + 1])
    }

    /// The prediction of every pose with its odometry (54).
    fn predict(&mut self, controls: &[Control]) {
        for (v, u) in controls.iter().enumerate() {
            let i = 3 * v;
            let pose = self.pose(v);
            let (s, c) = pose.theta.sin_cos();
            let dt = self.cfg.motion.dt;
            let f = Matrix3::new(1.0, 0.0, -dt * s * u.speed, 0.0, 1.0, dt * c * u.speed, 0.0, 0.0, 1.0);
            let q = motion_covariance(&self.cfg, &pose);
            let next = self.cfg.motion.propagate(&pose, u, [0.0, 0.0]);
            self.x[i] = next.x;
            self.x[i + 1] = next.y;
            self.x[i + 2] = next.theta;
            let rows = f * self.p.rows(i, 3);
            self.p.rows_mut(i, 3).copy_from(&rows);
            let cols = self.p.columns(i, 3) * f.transpose();
            self.p.columns_mut(i, 3).copy_from(&cols);
            let mut block = self.p.fixed_view_mut::<3, 3>(i, i);
            block += q;
        }
    }

    /// The innovation covariance `S = H P Hᵀ + R` of one pair, from the 5x5 block it touches.
    fn pair_cov(&self, v: usize, k: usize, hx: &Matrix2x3<f64>, hm: &Matrix2<f64>) -> Matrix2<f64> {
        let (i, l) = (3 * v, self.lm(k));
        let pxx: Matrix3<f64> = self.p.fixed_view::<3, 3>(i, i).into();
        let pxm: nalgebra::Matrix3x2<f64> = self.p.fixed_view::<3, 2>(i, l).into();
        let pmm: Matrix2<f64> = self.p.fixed_view::<2, 2>(l, l).into();
        let cross = hx * pxm * hm.transpose();
        symmetrize(
            &(hx * pxx * hx.transpose()
                + cross
                + cross.transpose()
                + hm * pmm * hm.transpose()
                + self.cfg.sensor.noise_cov()),
        )
    }

    /// Association and correction of vehicle `v`'s scan; returns the measurements to start new
    /// landmarks from (index, label).
    fn correct(&mut self, v: usize, scan: &Scan<'_>) -> Vec<(usize, Option<u64>)> {
        let zs = scan.measurements();
        let pose = self.pose(v);
        let sensor = self.cfg.sensor;
        let reach = (self.cfg.fov.max_range + 5.0 * sensor.sigma_range + 10.0).powi(2);
        let lin = |k: usize, z: &Measurement, m: &Vector2<f64>| -> Option<Pair> {
            Some(Pair {
                j: 0,
                k,
                nu: innovation(z, &sensor.predict(m, &pose)),
                hx: sensor.pose_jacobian(m, &pose)?,
                hm: sensor.jacobian(m, &pose)?,
            })
        };
        let mut assoc: Vec<Pair> = Vec::new();
        let mut fresh = Vec::new();
        match scan.labels() {
            Some(labels) if self.cfg.association == Association::Known => {
                for (j, (z, l)) in zs.iter().zip(labels).enumerate() {
                    match self.tracks.iter().position(|t| t.estimate.label == *l) {
                        Some(k) => {
                            if let Some(p) = lin(k, z, &self.landmark_mean(k)) {
                                assoc.push(Pair { j, ..p });
                            }
                        }
                        None if !fresh.iter().any(|f: &(usize, Option<u64>)| f.1 == Some(*l)) => {
                            fresh.push((j, Some(*l)))
                        }
                        None => {}
                    }
                }
            }
            _ => {
                let gate = self.cfg.association_gate;
                let mut pairs = Vec::new();
                let mut lins: Vec<Pair> = Vec::new();
                let mut gated = vec![false; zs.len()];
                for k in 0..self.tracks.len() {
                    let m = self.landmark_mean(k);
                    if (m - pose.position()).norm_squared() > reach {
                        continue;
                    }
                    for (j, z) in zs.iter().enumerate() {
                        let Some(p) = lin(k, z, &m) else { continue };
                        let s = self.pair_cov(v, k, &p.hx, &p.hm);
                        if let Some(d) = mahalanobis_sq(&p.nu, &s) {
                            if d < gate {
                                gated[j] = true;
                                pairs.push((j, k, d));
                                lins.push(Pair { j, ..p });
                            }
                        }
                    }
                }
                let matched = gated_assignment(zs.len(), self.tracks.len(), gate, &pairs);
                for (j, m) in matched.iter().enumerate() {
                    if let Some(k) = *m {
                        if let Some(pos) = lins.iter().position(|p| p.j == j && p.k == k) {
                            assoc.push(lins.swap_remove(pos));
                        }
                    } else if !gated[j] {
                        fresh.push((j, None));
                    }
                }
                assoc.sort_by_key(|p| p.j);
            }
        }
        self.batch_update(v, &assoc);
        let pose = self.pose(v);
        let sensed = self.cfg.is_frame(zs);
        for k in 0..self.tracks.len() {
            let est = LandmarkEstimate { label: 0, mean: self.landmark_mean(k), cov: Matrix2::identity() };
            let seen = sensed && in_view(&sensor, &self.cfg.fov, &pose, &est);
            // age counts steps, not scans: only the first vehicle's pass ages the landmark
            let mut t = self.tracks[k];
            t.tick(assoc.iter().any(|p| p.k == k), seen);
            t.age = self.tracks[k].age + u32::from(v == 0);
            self.tracks[k] = t;
        }
        fresh
    }

    /// The EKF correction with all pairs of one scan at once: `K = P Hᵀ S⁻¹`, `X += K ν`,
    /// `P −= K (P Hᵀ)ᵀ`, symmetrised. A scan whose S is not positive definite is skipped.
    fn batch_update(&mut self, v: usize, pairs: &[Pair]) {
        if pairs.is_empty() {
            return;
        }
        let n = self.x.len();
        let m = pairs.len();
        let i = 3 * v;
        let mut pht = DMatrix::zeros(n, 2 * m);
        for (a, p) in pairs.iter().enumerate() {
            let l = self.lm(p.k);
            let block = self.p.columns(i, 3) * p.hx.transpose() + self.p.columns(l, 2) * p.hm.transpose();
            pht.columns_mut(2 * a, 2).copy_from(&block);
        }
        let mut s = DMatrix::zeros(2 * m, 2 * m);
        for (a, p) in pairs.iter().enumerate() {
            let l = self.lm(p.k);
            let row = p.hx * pht.rows(i, 3) + p.hm * pht.rows(l, 2);
            s.rows_mut(2 * a, 2).copy_from(&row);
        }
        let r = self.cfg.sensor.noise_cov();
        for a in 0..m {
            let mut block = s.fixed_view_mut::<2, 2>(2 * a, 2 * a);
            block += r;
        }
        let s = (&s + s.transpose()) * 0.5;
        let Some(chol) = s.cholesky() else { return };
        let gain = chol.solve(&pht.transpose()).transpose();
        let nu = DVector::from_iterator(2 * m, pairs.iter().flat_map(|p| [p.nu.x, p.nu.y]));
        self.x += &gain * nu;
        for w in 0..self.vehicles {
            self.x[3 * w + 2] = wrap_angle(self.x[3 * w + 2]);
        }
        self.p -= &gain * pht.transpose();
        self.p = (&self.p + self.p.transpose()) * 0.5;
    }

    /// Adds the landmark that `z` produces from vehicle `v`'s pose (module doc).
    fn augment(&mut self, v: usize, z: &Measurement, label: u64) {
        let sensor = self.cfg.sensor;
        let pose = self.pose(v);
        let a = pose.theta + z.bearing - sensor.bearing_offset;
        let (sa, ca) = a.sin_cos();
        let gx = Matrix2x3::new(1.0, 0.0, -z.range * sa, 0.0, 1.0, z.range * ca);
        let gz = sensor.inverse_jacobian(z, &pose);
        let mean = sensor.inverse(z, &pose);
        let n = self.x.len();
        let i = 3 * v;
        let cross = gx * self.p.rows(i, 3); // 2 x n
        let pxx: Matrix3<f64> = self.p.fixed_view::<3, 3>(i, i).into();
        let pmm = symmetrize(&(gx * pxx * gx.transpose() + gz * sensor.noise_cov() * gz.transpose()));
        let mut x = self.x.clone().resize_vertically(n + 2, 0.0);
        x[n] = mean.x;
        x[n + 1] = mean.y;
        let mut p = std::mem::replace(&mut self.p, DMatrix::zeros(0, 0)).resize(n + 2, n + 2, 0.0);
        p.view_mut((n, 0), (2, n)).copy_from(&cross);
        p.view_mut((0, n), (n, 2)).copy_from(&cross.transpose());
        p.fixed_view_mut::<2, 2>(n, n).copy_from(&pmm);
        self.x = x;
        self.p = p;
        self.tracks.push(Track::born(LandmarkEstimate { label, mean, cov: pmm }));
    }

    /// Drops the landmarks at `removed` (increasing indices) from the state.
    fn remove(&mut self, removed: &[usize]) {
        if removed.is_empty() {
            return;
        }
        let base = 3 * self.vehicles;
        let total = self.tracks.len() + removed.len();
        let keep: Vec<usize> = (0..base)
            .chain(
                (0..total).filter(|k| removed.binary_search(k).is_err()).flat_map(|k| [base + 2 * k, base + 2 * k + 1]),
            )
            .collect();
        self.x = self.x.select_rows(&keep);
        self.p = self.p.select_rows(&keep).select_columns(&keep);
    }

    fn sync_tracks(&mut self) {
        for k in 0..self.tracks.len() {
            let l = self.lm(k);
            self.tracks[k].estimate.mean = Vector2::new(self.x[l], self.x[l + 1]);
            self.tracks[k].estimate.cov = symmetrize(&self.p.fixed_view::<2, 2>(l, l).into());
        }
    }

    /// One step of the centre: predict, then every vehicle's scan in id order, then the
    /// false-landmark check at the end of a period.
    ///
    /// # Errors
    /// [`BaselineError`] for inputs of the wrong length or a known-association scan without
    /// labels.
    pub fn step_all(&mut self, controls: &[Control], scans: &[Scan<'_>]) -> Result<(), BaselineError> {
        let n = self.vehicles;
        for (what, got) in [("controls", controls.len()), ("scans", scans.len())] {
            if got != n {
                return Err(BaselineError::TeamInputs { what, got, vehicles: n });
            }
        }
        if self.cfg.association == Association::Known {
            if let Some(v) = scans.iter().position(|s| s.labels().is_none()) {
                return Err(BaselineError::MissingLabels { vehicle: v });
            }
        }
        self.predict(controls);
        for (v, scan) in scans.iter().enumerate() {
            let fresh = self.correct(v, scan);
            for (j, label) in fresh {
                let label = label.unwrap_or_else(|| {
                    self.next_label += 1;
                    self.next_label - 1
                });
                self.augment(v, &scan.measurements()[j], label);
            }
        }
        self.steps += 1;
        if ends_period(self.steps, self.cfg.removal_period) {
            self.sync_tracks();
            let removed = end_period(&mut self.tracks, self.cfg.max_false_detections, self.cfg.removal_period);
            self.remove(&removed);
        }
        self.sync_tracks();
        Ok(())
    }
}

impl TeamEstimator for CentralEkfSlam {
    fn vehicle_count(&self) -> usize {
        self.vehicles
    }

    /// The centralised step; every vehicle reports the centre's wall time as its local time
    /// (Table I counts C-EKF-SLAM's time as local SLAM) and no fusion or messages.
    fn step(
        &mut self,
        controls: &[Control],
        scans: &[Scan<'_>],
        _edges: &[(usize, usize)],
    ) -> Result<Vec<VehicleStepOutcome>, BaselineError> {
        let start = Instant::now();
        self.step_all(controls, scans)?;
        let seconds = start.elapsed().as_secs_f64();
        Ok((0..self.vehicles)
            .map(|v| VehicleStepOutcome {
                report: StepReport {
                    pose: self.pose(v),
                    ess: 1.0,
                    resampled: false,
                    max_weight: 1.0,
                    components: self.tracks.len(),
                },
                local_seconds: seconds,
                fusion_seconds: 0.0,
                components_sent: 0,
                neighbours: 0,
            })
            .collect())
    }

    fn pose_estimate(&self, vehicle: usize) -> Pose {
        self.pose(vehicle)
    }

    fn landmarks(&self, _vehicle: usize) -> Vec<Vector2<f64>> {
        self.tracks.iter().map(|t| t.estimate.mean).collect()
    }
}

#[cfg(test)]
#[path = "ekf_slam_tests.rs"]
mod tests;
