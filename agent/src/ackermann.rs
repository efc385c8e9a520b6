//! The Victoria Park vehicle model (55)-(58): a car-like (Ackermann) vehicle driven by a
//! rear-wheel encoder speed and a steering angle, whose tracked pose is the **laser's**, mounted
//! `a` forward of the rear axle and `b` to the side (Guivant & Nebot's model).
//!
//! # Reading (55)
//! As typeset, (55) reads `x += V·(T cos θ − ψ tan(Ω)/H₂)`, i.e. the second term lacks the factor
//! `T`: `V·ψ·tan(Ω)/H₂` is a velocity [m/s], which cannot be added to a time-scaled position
//! increment `V·T cos θ` \[m\]. The heading row `T·V/H₂·tan Ω` has it. The physically correct model —
//! and the standard Guivant-Nebot one the paper cites — is the Euler step of the laser point's exact
//! velocity on a rigid body turning at `θ̇ = V tan α / L` about the rear axle:
//!
//! ```text
//! x += T·V·cos θ − T·V/L·tan α·(a sin θ + b cos θ)     (ψ of (57))
//! y += T·V·sin θ + T·V/L·tan α·(a cos θ − b sin θ)     (φ of (58))
//! θ += T·V/L·tan α
//! V  = v_e / (1 − tan α · H/L)                          (56)
//! ```
//!
//! with `L = H₂ = 2.83 m` the wheelbase, `H = H₁ = 0.76 m` the encoder's lateral offset from the
//! axle centre, `α` (the paper's Ω) the steering angle and `v_e` (the paper's δ) the encoder speed.
//! This is what is implemented: (55) with the missing `T` restored. The process noise `w` of (55)
//! is added to the increment, `w ~ N(0, diag(σ_ξ², σ_η², σ_θ²))`.

use crate::models::{wrap_angle, Pose};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// The Victoria Park car with the laser as the tracked point, (55)-(58).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AckermannModel {
    /// Sampling interval T \[s\] (the inputs are 40 Hz: 0.025 s).
    pub dt: f64,
    /// H₁: lateral offset of the rear-wheel encoder from the rear-axle centre \[m\].
    pub h1: f64,
    /// H₂ = L: wheelbase \[m\].
    pub h2: f64,
    /// Laser offset forward of the rear axle \[m\].
    pub a: f64,
    /// Laser offset to the left of the vehicle's centre line \[m\].
    pub b: f64,
    /// Process noise standard deviations σ_ξ \[m\], σ_η \[m\], σ_θ \[rad\] (per step).
    pub sigma_x: f64,
    pub sigma_y: f64,
    pub sigma_theta: f64,
}

impl AckermannModel {
    /// The constants and noise levels of Section VII-C: H₁ = 0.76 m, H₂ = 2.83 m, a = 3.78 m,
    /// b = 0.5 m, σ_ξ = σ_η = 0.02 m, σ_θ = 0.001 rad.
    #[must_use]
    pub const fn victoria_park(dt: f64) -> Self {
        Self { dt, h1: 0.76, h2: 2.83, a: 3.78, b: 0.5, sigma_x: 0.02, sigma_y: 0.02, sigma_theta: 0.001 }
    }

    /// The process noise covariance `Q = diag(σ_ξ², σ_η², σ_θ²)` of (55).
    #[must_use]
    pub fn noise_cov(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&nalgebra::Vector3::new(
            self.sigma_x.powi(2),
            self.sigma_y.powi(2),
            self.sigma_theta.powi(2),
        ))
    }

    /// The rear-axle-centre speed (56) from the encoder speed; `None` when `1 − tan α·H₁/H₂` is not
    /// positive (steering beyond `atan(H₂/H₁)` ≈ 75°, where the conversion is singular) or the
    /// result is not finite.
    #[must_use]
    pub fn axle_speed(&self, speed_encoder: f64, steering: f64) -> Option<f64> {
        let denom = 1.0 - steering.tan() * self.h1 / self.h2;
        let v = speed_encoder / denom;
        (denom > 0.0 && v.is_finite()).then_some(v)
    }

    /// Propagates the laser pose one step with encoder speed `speed_encoder` [m/s] and steering
    /// angle `steering` \[rad\], adding the already-scaled noise sample `noise = [w_ξ, w_η, w_θ]`
    /// (zeros for the noiseless prediction). The heading is wrapped. Outside the domain of
    /// [`Self::axle_speed`] the result is not finite (callers validate inputs; this never panics).
    #[must_use]
    pub fn propagate(&self, pose: &Pose, speed_encoder: f64, steering: f64, noise: [f64; 3]) -> Pose {
        let v = self.axle_speed(speed_encoder, steering).unwrap_or(f64::NAN);
        let (s, c) = pose.theta.sin_cos();
        let step = self.dt * v;
        let turn = step * steering.tan() / self.h2;
        let psi = self.a * s + self.b * c; // (57)
        let phi = self.a * c - self.b * s; // (58)
        Pose {
            x: pose.x + step * c - turn * psi + noise[0],
            y: pose.y + step * s + turn * phi + noise[1],
            theta: wrap_angle(pose.theta + turn + noise[2]),
        }
    }

    /// The rear-axle-centre pose under the laser pose `laser` (same heading).
    #[must_use]
    pub fn rear_axle(&self, laser: &Pose) -> Pose {
        let (s, c) = laser.theta.sin_cos();
        Pose::new(laser.x - self.a * c + self.b * s, laser.y - self.a * s - self.b * c, laser.theta)
    }

    /// The laser pose over the rear-axle-centre pose `axle` (inverse of [`Self::rear_axle`]).
    #[must_use]
    pub fn laser(&self, axle: &Pose) -> Pose {
        let (s, c) = axle.theta.sin_cos();
        Pose::new(axle.x + self.a * c - self.b * s, axle.y + self.a * s + self.b * c, axle.theta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::FRAC_PI_2;

    fn close(p: &Pose, q: &Pose, tol: f64) -> bool {
        (p.x - q.x).abs() < tol && (p.y - q.y).abs() < tol && wrap_angle(p.theta - q.theta).abs() < tol
    }

    #[test]
    fn straight_line_moves_by_t_times_v_along_the_heading() {
        let m = AckermannModel::victoria_park(0.025);
        // α = 0: V = v_e = 4 m/s, 0.1 m along θ = π/2, no lateral term.
        let p = m.propagate(&Pose::new(1.0, 2.0, FRAC_PI_2), 4.0, 0.0, [0.0; 3]);
        assert!(close(&p, &Pose::new(1.0, 2.1, FRAC_PI_2), 1e-12), "{p:?}");
    }

    #[test]
    fn one_step_hand_worked() {
        let m = AckermannModel::victoria_park(0.025);
        // tan 0.1 = 0.1003346721; V = 2 / (1 − 0.1003346721·0.76/2.83) = 2.0553822760;
        // T·V = 0.0513845569; turn = T·V·tan α/L = 0.0018217854;
        // x = T·V − turn·b = 0.0504736642; y = turn·a = 0.0068863488.
        assert!((m.axle_speed(2.0, 0.1).unwrap() - 2.055_382_276_0).abs() < 1e-9);
        let p = m.propagate(&Pose::new(0.0, 0.0, 0.0), 2.0, 0.1, [0.0; 3]);
        assert!(close(&p, &Pose::new(0.050_473_664_2, 0.006_886_348_8, 0.001_821_785_4), 1e-10), "{p:?}");
        // Noise is added to the increment.
        let q = m.propagate(&Pose::new(0.0, 0.0, 0.0), 2.0, 0.1, [0.5, -0.25, 0.01]);
        assert!(close(&q, &Pose::new(0.550_473_664_2, -0.243_113_651_2, 0.011_821_785_4), 1e-10), "{q:?}");
    }

    #[test]
    fn constant_steering_drives_the_rear_axle_on_a_circle_of_radius_l_over_tan_alpha() {
        // Small T so the Euler error is negligible; tan α = 0.1 → R = 28.3 m.
        let m = AckermannModel { dt: 1e-4, ..AckermannModel::victoria_park(1e-4) };
        let alpha = 0.1_f64.atan();
        let radius = 28.3;
        let start_axle = Pose::new(0.0, 0.0, 0.0);
        // Centre of the turn: R to the left of the rear axle.
        let centre = (0.0, radius);
        let mut laser = m.laser(&start_axle);
        let mut max_err: f64 = 0.0;
        for _ in 0..50_000 {
            // 50 000 · 1e-4 s at 10 m/s (axle) = 50 m of arc.
            let v_e = 10.0 * (1.0 - 0.1 * m.h1 / m.h2);
            laser = m.propagate(&laser, v_e, alpha, [0.0; 3]);
            let axle = m.rear_axle(&laser);
            max_err = max_err.max(((axle.x - centre.0).hypot(axle.y - centre.1) - radius).abs());
        }
        assert!(max_err < 2e-3, "rear axle off the circle by {max_err} m");
        // Heading turned by arc / R = 50 / 28.3 rad.
        assert!(wrap_angle(laser.theta - 50.0 / radius).abs() < 1e-9, "{}", laser.theta);
        // The laser itself circles the same centre at sqrt(a² + (R − b)²).
        let laser_radius = (m.a.powi(2) + (radius - m.b).powi(2)).sqrt();
        assert!(((laser.x - centre.0).hypot(laser.y - centre.1) - laser_radius).abs() < 2e-3);
    }

    #[test]
    fn singular_steering_is_reported() {
        let m = AckermannModel::victoria_park(0.025);
        assert!(m.axle_speed(1.0, 1.4).is_none(), "tan 1.4 · 0.76/2.83 > 1");
        assert!(!m.propagate(&Pose::default(), 1.0, 1.4, [0.0; 3]).x.is_finite());
    }

    #[test]
    fn noise_cov_is_the_diagonal_of_squares() {
        let q = AckermannModel::victoria_park(0.025).noise_cov();
        assert_eq!(q, Matrix3::from_diagonal(&nalgebra::Vector3::new(4e-4, 4e-4, 1e-6)));
    }

    #[test]
    fn derives_serde() {
        fn serde_bounds<T: Serialize + for<'de> Deserialize<'de>>() {}
        serde_bounds::<AckermannModel>();
    }

    proptest! {
        #[test]
        fn rear_axle_and_laser_are_inverse(x in -1e3..1e3f64, y in -1e3..1e3f64, t in -3.1..3.1f64) {
            let m = AckermannModel::victoria_park(0.025);
            let p = Pose::new(x, y, t);
            prop_assert!(close(&m.laser(&m.rear_axle(&p)), &p, 1e-9));
        }

        #[test]
        fn heading_increment_is_t_v_tan_over_l(v in 0.0..8.0f64, s in -0.6..0.6f64, t in -3.1..3.1f64) {
            let m = AckermannModel::victoria_park(0.025);
            let p = m.propagate(&Pose::new(0.0, 0.0, t), v, s, [0.0; 3]);
            let expected = m.dt * m.axle_speed(v, s).unwrap() * s.tan() / m.h2;
            prop_assert!(wrap_angle(p.theta - t - expected).abs() < 1e-12);
        }
    }
}
