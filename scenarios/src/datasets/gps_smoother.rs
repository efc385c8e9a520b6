//! The Victoria Park vehicle's pose over the whole dataset from its odometry and GPS, by an
//! extended Kalman filter and a Rauch-Tung-Striebel smoother. The team uses the smoothed
//! heading at each virtual vehicle's first input as that vehicle's initial heading
//! ([`super::victoria_team`]).
//!
//! # Why
//! GPS gives positions only, and a vehicle's heading error at its start is not observable
//! afterwards: SLAM on a new map keeps the map and the path consistent with each other, but a
//! rotation of both about the start point fits the measurements as well. So an error of 0.03 rad
//! in the initial heading becomes 3 m of error 100 m from the start, for the whole run. The
//! paper sets the initial poses "by combining the result of running an SV-SLAM and the available
//! intermittent GPS data". Our single-vehicle SLAM run drifts in the second half of the dataset
//! (6-15 m from GPS after 1 000 s), so its headings there are poor. The earlier fit of the
//! heading to 20 s of GPS by dead reckoning ([`super::victoria_team::fit_heading`]) has another
//! fault: the odometry turns steadily to one side. Over 60 s windows, dead reckoning fits GPS
//! best with +0.005 rad added to every steering angle, so a 20 s fit tilts the heading to make
//! up for that turn. The smoother uses the GPS before and after each start, and it estimates
//! that steering offset as a state.
//!
//! # Model
//! - State `[x, y, θ, b]`: the laser pose and a steering offset `b`, a slow random walk.
//! - Prediction: the car model (55)-(58) ([`AckermannModel::propagate`]) with steering `α + b`
//!   and the paper's process noise (σ_ξ = σ_η = 0.02 m, σ_θ = 0.001 rad per 25 ms step). The
//!   Jacobian is taken by central differences.
//! - Update: each GPS fix is a position measurement with σ = [`SmootherConfig::sigma_gps`]. It
//!   is applied before the first input stamped after it. A fix whose squared Mahalanobis
//!   distance exceeds [`SmootherConfig::gate`] is skipped: the file's GPS jumps by 1.5-6 m
//!   between fixes less than 1 s apart, 37 times in the four virtual vehicles' 1 300 s.
//! - The backward pass is the RTS smoother.

use super::victoria::{GpsFix, VictoriaPark};
use dmv_agent::ackermann::AckermannModel;
use dmv_agent::models::wrap_angle;
use dmv_agent::Pose;
use nalgebra::{Matrix2, Matrix2x4, Matrix4, Vector2, Vector4};

/// Settings of [`smooth_track`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SmootherConfig {
    /// Standard deviation of a GPS fix per axis \[m\]. The file's fixes scatter by about 1 m
    /// about a smooth track, and now and then jump by 1.5-6 m.
    pub sigma_gps: f64,
    /// Random-walk standard deviation of the steering offset per input \[rad\].
    pub sigma_offset: f64,
    /// Standard deviation of the initial steering offset \[rad\].
    pub sigma_offset0: f64,
    /// Standard deviation of the initial heading \[rad\].
    pub sigma_heading0: f64,
    /// Squared Mahalanobis distance above which a fix is skipped.
    pub gate: f64,
}

impl Default for SmootherConfig {
    /// The values used for the `victoria-park` scenario. σ_gps = 3 m is above the scatter, so
    /// the jumps pull less. The offset may drift by 0.002 rad (1 sd) over 1 000 s.
    fn default() -> Self {
        Self { sigma_gps: 3.0, sigma_offset: 1e-5, sigma_offset0: 0.01, sigma_heading0: 0.7, gate: 25.0 }
    }
}

/// The smoothed state at the time of one input, before it is applied.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SmoothedState {
    /// The laser pose (heading wrapped to (−π, π]).
    pub pose: Pose,
    /// The steering offset b \[rad\].
    pub steering_offset: f64,
    /// Standard deviation of the heading \[rad\].
    pub heading_sd: f64,
}

/// Why the smoother could not run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SmootherError {
    /// There are no control inputs.
    #[error("the dataset has no control inputs")]
    NoInputs,
    /// A prediction covariance could not be inverted in the backward pass.
    #[error("the predicted covariance after input {index} is singular")]
    Singular { index: usize },
    /// The state stopped being finite, e.g. at a steering angle where (56) is singular.
    #[error("the smoothed state is not finite after input {index}")]
    NotFinite { index: usize },
}

/// One step of the car model on the state `[x, y, θ, b]`.
fn predict(car: &AckermannModel, s: &Vector4<f64>, speed: f64, steering: f64) -> Vector4<f64> {
    let p = car.propagate(&Pose::new(s[0], s[1], s[2]), speed, steering + s[3], [0.0; 3]);
    // the heading is kept unwrapped here so that differences stay small
    Vector4::new(p.x, p.y, s[2] + wrap_angle(p.theta - s[2]), s[3])
}

/// Jacobian of [`predict`] by central differences.
fn jacobian(car: &AckermannModel, s: &Vector4<f64>, speed: f64, steering: f64) -> Matrix4<f64> {
    const H: [f64; 4] = [1e-4, 1e-4, 1e-6, 1e-6];
    let mut f = Matrix4::zeros();
    for j in 0..4 {
        let mut hi = *s;
        let mut lo = *s;
        hi[j] += H[j];
        lo[j] -= H[j];
        let col = (predict(car, &hi, speed, steering) - predict(car, &lo, speed, steering)) / (2.0 * H[j]);
        f.set_column(j, &col);
    }
    f
}

/// The state of the vehicle at every input of `vp` (index `i`: at `vp.inputs[i].t`, before
/// input `i` is applied), smoothed over all GPS fixes in `gps`, starting at
/// `start` (the pose at `vp.inputs[0].t`, its position known to σ_gps) with the car model `car`
/// (its noise is the process noise; the steering offset is a state).
pub fn smooth_track(
    vp: &VictoriaPark,
    gps: &[GpsFix],
    car: &AckermannModel,
    start: Pose,
    cfg: &SmootherConfig,
) -> Result<Vec<SmoothedState>, SmootherError> {
    if vp.inputs.is_empty() {
        return Err(SmootherError::NoInputs);
    }
    let r = Matrix2::from_diagonal_element(cfg.sigma_gps.powi(2));
    let h = Matrix2x4::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0);
    let q = Matrix4::from_diagonal(&Vector4::new(
        car.sigma_x.powi(2),
        car.sigma_y.powi(2),
        car.sigma_theta.powi(2),
        cfg.sigma_offset.powi(2),
    ));
    let mut x = Vector4::new(start.x, start.y, start.theta, 0.0);
    let mut p = Matrix4::from_diagonal(&Vector4::new(
        cfg.sigma_gps.powi(2),
        cfg.sigma_gps.powi(2),
        cfg.sigma_heading0.powi(2),
        cfg.sigma_offset0.powi(2),
    ));
    // forward pass: filtered state before input i, its Jacobian, and the prediction after it
    let n = vp.inputs.len();
    let mut filtered = Vec::with_capacity(n);
    let mut next = 0;
    for (i, u) in vp.inputs.iter().enumerate() {
        while next < gps.len() && gps[next].t < u.t {
            let z = Vector2::new(gps[next].x, gps[next].y);
            next += 1;
            let s = h * p * h.transpose() + r;
            let Some(s_inv) = s.try_inverse() else { continue };
            let y = z - h * x;
            if (y.transpose() * s_inv * y)[0] > cfg.gate {
                continue;
            }
            let k = p * h.transpose() * s_inv;
            x += k * y;
            // Joseph form: stays symmetric and positive definite
            let ikh = Matrix4::identity() - k * h;
            p = ikh * p * ikh.transpose() + k * r * k.transpose();
        }
        let f = jacobian(car, &x, u.speed_encoder, u.steering);
        let x_pred = predict(car, &x, u.speed_encoder, u.steering);
        let p_pred = f * p * f.transpose() + q;
        if !x_pred.iter().chain(p_pred.iter()).all(|v| v.is_finite()) {
            return Err(SmootherError::NotFinite { index: i });
        }
        filtered.push((x, p, f, x_pred, p_pred));
        x = x_pred;
        p = p_pred;
    }
    // backward pass (RTS): the state before input i from the one before input i + 1, which is
    // the time point of the prediction after input i
    let mut out = Vec::with_capacity(n);
    let (mut xs, mut ps) = (x, p);
    for (i, (xf, pf, f, x_pred, p_pred)) in filtered.iter().enumerate().rev() {
        let p_pred_inv = p_pred.try_inverse().ok_or(SmootherError::Singular { index: i })?;
        let c = pf * f.transpose() * p_pred_inv;
        let mut dx = xs - x_pred;
        dx[2] = wrap_angle(dx[2]);
        xs = xf + c * dx;
        ps = pf + c * (ps - p_pred) * c.transpose();
        out.push((xs, ps));
    }
    out.reverse();
    out.into_iter()
        .enumerate()
        .map(|(i, (s, p))| {
            if !s.iter().all(|v| v.is_finite()) || p[(2, 2)] < 0.0 {
                return Err(SmootherError::NotFinite { index: i });
            }
            Ok(SmoothedState {
                pose: Pose::new(s[0], s[1], wrap_angle(s[2])),
                steering_offset: s[3],
                heading_sd: p[(2, 2)].sqrt(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::datasets::victoria::ControlInput;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// A 40 Hz drive of `secs` seconds at 4 m/s with slow steering changes, driven with the
    /// steering `true_offset` larger than the inputs say, and GPS fixes at 5 Hz scattered by
    /// `gps_sd` per axis.
    fn drive(secs: f64, true_offset: f64, gps_sd: f64, heading: f64) -> (VictoriaPark, Vec<Pose>) {
        let car = AckermannModel::victoria_park(0.025);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let noise = Normal::new(0.0, gps_sd).unwrap();
        let n = (secs * 40.0) as usize;
        let mut pose = Pose::new(10.0, -5.0, heading);
        let (mut inputs, mut gps, mut truth) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..n {
            let t = i as f64 * 0.025;
            if i % 8 == 0 {
                gps.push(GpsFix {
                    t: t - 1e-3,
                    x: pose.x + noise.sample(&mut rng),
                    y: pose.y + noise.sample(&mut rng),
                });
            }
            let steering = 0.15 * (t / 9.0).sin() + 0.02 * rng.random::<f64>();
            inputs.push(ControlInput { t, speed_encoder: 4.0, steering });
            truth.push(pose);
            pose = car.propagate(&pose, 4.0, steering + true_offset, [0.0; 3]);
        }
        (VictoriaPark { inputs, detections: Vec::new(), scans: Vec::new(), gps }, truth)
    }

    #[test]
    fn exact_gps_on_the_model_path_gives_back_the_path() {
        let (vp, truth) = drive(60.0, 0.0, 0.0, 0.4);
        let car = AckermannModel::victoria_park(0.025);
        let out = smooth_track(&vp, &vp.gps, &car, Pose::new(10.0, -5.0, 0.4), &SmootherConfig::default()).unwrap();
        for i in (0..out.len()).step_by(97) {
            let (s, t) = (&out[i].pose, &truth[i]);
            assert!(s.distance(t) < 0.05, "input {i}: {s:?} against {t:?}");
            assert!(wrap_angle(s.theta - t.theta).abs() < 1e-3, "input {i}: heading {} against {}", s.theta, t.theta);
        }
    }

    #[test]
    fn recovers_the_heading_and_the_steering_offset_from_noisy_gps() {
        // the start heading is 0.3 rad off and the steering reads 0.005 rad low
        let (vp, truth) = drive(240.0, 0.005, 1.0, -2.0);
        let car = AckermannModel::victoria_park(0.025);
        let out = smooth_track(&vp, &vp.gps, &car, Pose::new(10.0, -5.0, -1.7), &SmootherConfig::default()).unwrap();
        for i in [400, 3000, 6000, 9000] {
            let e = wrap_angle(out[i].pose.theta - truth[i].theta);
            // the heading sd the smoother reports is about 0.01 rad here; 3 sd
            assert!(e.abs() < 3.0 * out[i].heading_sd && e.abs() < 0.04, "input {i}: heading off by {e}");
        }
        let b = out[4800].steering_offset;
        assert!((b - 0.005).abs() < 0.0015, "steering offset {b}");
    }

    #[test]
    fn a_gps_jump_is_gated_out() {
        let (mut vp, truth) = drive(60.0, 0.0, 0.0, 0.0);
        // 20 m jump in the middle of the drive
        for g in &mut vp.gps[150..154] {
            g.x += 20.0;
        }
        let car = AckermannModel::victoria_park(0.025);
        let out = smooth_track(&vp, &vp.gps, &car, Pose::new(10.0, -5.0, 0.0), &SmootherConfig::default()).unwrap();
        let i = 1210;
        assert!(out[i].pose.distance(&truth[i]) < 0.1, "{:?} against {:?}", out[i].pose, truth[i]);
    }

    #[test]
    fn no_inputs_is_an_error() {
        let vp = VictoriaPark { inputs: Vec::new(), detections: Vec::new(), scans: Vec::new(), gps: Vec::new() };
        let car = AckermannModel::victoria_park(0.025);
        let e = smooth_track(&vp, &[], &car, Pose::new(0.0, 0.0, 0.0), &SmootherConfig::default());
        assert_eq!(e, Err(SmootherError::NoInputs));
    }

    /// The whole dataset, smoothed as the team does it: the smoothed track stays close to the GPS it was smoothed from, the
    /// steering offset stays near the one that dead reckoning over 60 s windows fits best
    /// (+0.005 rad; the smoother's drifts between +0.003 and +0.008), and the headings at the
    /// window starts are known to better than 0.03 rad (1 sd).
    #[test]
    fn real_victoria_park_track() {
        let Some(dir) = crate::datasets::real_data("victoria_park") else { return };
        let vp = crate::datasets::load_victoria_park(&dir).unwrap();
        let (clean, _) = vp.without_gps_outliers();
        // the track the team takes its headings from
        let out = crate::datasets::victoria_team::smoothed_track(&clean).unwrap();
        assert_eq!(out.len(), clean.inputs.len());
        let mut dist = Vec::new();
        for g in &clean.gps {
            let i = clean.inputs.partition_point(|u| u.t < g.t).min(out.len() - 1);
            dist.push((out[i].pose.x - g.x).hypot(out[i].pose.y - g.y));
        }
        let mean = dist.iter().sum::<f64>() / dist.len() as f64;
        let offsets: Vec<f64> = out.iter().step_by(4000).map(|s| s.steering_offset).collect();
        // the team cuts the file as it is (the cut already refuses starts near the outlier)
        let cut = vp.paper_cut().unwrap();
        let heads: Vec<(f64, f64)> =
            cut.iter().map(|w| (out[w.start_index].pose.theta, out[w.start_index].heading_sd)).collect();
        eprintln!(
            "smoothed track: {mean:.2} m mean from GPS; offsets {offsets:.4?}; window starts {heads:.4?} at {:?}",
            cut.iter().map(|w| w.start_index).collect::<Vec<_>>()
        );
        assert!(mean < 1.5, "{mean}");
        assert!(offsets.iter().all(|b| (0.002..0.008).contains(b)), "{offsets:?}");
        assert!(heads.iter().all(|(_, sd)| *sd < 0.03), "{heads:?}");
    }
}
