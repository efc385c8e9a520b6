//! Vehicle and sensor models of Section VII: the unicycle motion model (54), the range-bearing
//! measurement model (59)-(60) and its inverse, and the field of view (15).

use nalgebra::{Matrix2, Matrix2x3, Vector2};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// A planar vehicle pose `x = [ξ η θ]ᵀ` (Section VII).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl Pose {
    #[must_use]
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    /// Euclidean distance between the positions of two poses.
    #[must_use]
    pub fn distance(&self, other: &Pose) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }

    #[must_use]
    pub fn position(&self) -> Vector2<f64> {
        Vector2::new(self.x, self.y)
    }
}

/// A control input `u = [δ Ω]ᵀ`: speed [m/s] and angular velocity [rad/s].
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct Control {
    pub speed: f64,
    pub turn_rate: f64,
}

impl Control {
    #[must_use]
    pub const fn new(speed: f64, turn_rate: f64) -> Self {
        Self { speed, turn_rate }
    }
}

/// The weighted mean of particle poses (7): `parts` are `(pose, w)` with normalised weights;
/// the heading is the circular mean `atan2(Σ w sin θ, Σ w cos θ)`. Particles of weight 0 are
/// skipped, so that one with a non-finite pose cannot turn the mean into NaN.
#[must_use]
pub fn weighted_mean_pose<'a>(parts: impl IntoIterator<Item = (&'a Pose, f64)>) -> Pose {
    let (mut x, mut y, mut s, mut c) = (0.0, 0.0, 0.0, 0.0);
    for (p, w) in parts {
        if w == 0.0 {
            continue;
        }
        x += w * p.x;
        y += w * p.y;
        s += w * p.theta.sin();
        c += w * p.theta.cos();
    }
    Pose::new(x, y, s.atan2(c))
}

/// Wraps an angle into `[-π, π)` without loops.
#[must_use]
pub fn wrap_angle(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// The unicycle motion model (54): `x_t = x_{t-1} + B(θ_{t-1}) (u_{t-1} + w_t)`, with
/// `w_t ~ N(0, diag(σ_δ², σ_Ω²))`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct UnicycleModel {
    /// Sampling interval T \[s\].
    pub dt: f64,
    /// Speed noise standard deviation σ_δ [m/s].
    pub sigma_speed: f64,
    /// Angular-velocity noise standard deviation σ_Ω [rad/s].
    pub sigma_turn: f64,
}

impl UnicycleModel {
    /// Propagates `pose` with the control `u` perturbed by the noise sample `w = [w_δ, w_Ω]`
    /// (already scaled: pass zeros for the noiseless prediction). The heading is wrapped.
    #[must_use]
    pub fn propagate(&self, pose: &Pose, u: &Control, w: [f64; 2]) -> Pose {
        let v = u.speed + w[0];
        let om = u.turn_rate + w[1];
        Pose {
            x: pose.x + self.dt * pose.theta.cos() * v,
            y: pose.y + self.dt * pose.theta.sin() * v,
            theta: wrap_angle(pose.theta + self.dt * om),
        }
    }
}

/// A range-bearing measurement `z = [r φ]ᵀ` (59), bearing relative to the vehicle heading.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct Measurement {
    pub range: f64,
    pub bearing: f64,
}

impl Measurement {
    #[must_use]
    pub const fn new(range: f64, bearing: f64) -> Self {
        Self { range, bearing }
    }

    #[must_use]
    pub fn as_vector(&self) -> Vector2<f64> {
        Vector2::new(self.range, self.bearing)
    }
}

/// The range-bearing sensor (59)-(60) with noise `R = diag(σ_d², σ_φ²)`. `bearing_offset` is
/// added to the bearing (0 in simulation and MRCLAM; π/2 for Victoria Park, footnote 3).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RangeBearingModel {
    pub sigma_range: f64,
    pub sigma_bearing: f64,
    pub bearing_offset: f64,
}

impl RangeBearingModel {
    /// The measurement noise covariance R.
    #[must_use]
    pub fn noise_cov(&self) -> Matrix2<f64> {
        Matrix2::new(self.sigma_range.powi(2), 0.0, 0.0, self.sigma_bearing.powi(2))
    }

    /// `h(m, x)` of (59), the bearing wrapped into `[-π, π)`.
    #[must_use]
    pub fn predict(&self, landmark: &Vector2<f64>, pose: &Pose) -> Measurement {
        let dx = landmark.x - pose.x;
        let dy = landmark.y - pose.y;
        Measurement { range: dx.hypot(dy), bearing: wrap_angle(dy.atan2(dx) - pose.theta + self.bearing_offset) }
    }

    /// The Jacobian `H = ∂h/∂m` at `landmark`; `None` when the landmark sits on the vehicle.
    #[must_use]
    pub fn jacobian(&self, landmark: &Vector2<f64>, pose: &Pose) -> Option<Matrix2<f64>> {
        let dx = landmark.x - pose.x;
        let dy = landmark.y - pose.y;
        let q = dx * dx + dy * dy;
        if q <= f64::EPSILON {
            return None;
        }
        let r = q.sqrt();
        Some(Matrix2::new(dx / r, dy / r, -dy / q, dx / q))
    }

    /// The Jacobian of `h` with respect to the pose `[ξ η θ]`, used by EKF-type baselines.
    #[must_use]
    pub fn pose_jacobian(&self, landmark: &Vector2<f64>, pose: &Pose) -> Option<Matrix2x3<f64>> {
        let h = self.jacobian(landmark, pose)?;
        Some(Matrix2x3::new(-h[(0, 0)], -h[(0, 1)], 0.0, -h[(1, 0)], -h[(1, 1)], -1.0))
    }

    /// The inverse measurement `m = g(z, x)`: the landmark position that produces `z`.
    #[must_use]
    pub fn inverse(&self, z: &Measurement, pose: &Pose) -> Vector2<f64> {
        let a = pose.theta + z.bearing - self.bearing_offset;
        Vector2::new(pose.x + z.range * a.cos(), pose.y + z.range * a.sin())
    }

    /// `G = ∂g/∂z`, the Jacobian of the inverse measurement; `|det G| = r`.
    #[must_use]
    pub fn inverse_jacobian(&self, z: &Measurement, pose: &Pose) -> Matrix2<f64> {
        let a = pose.theta + z.bearing - self.bearing_offset;
        let (s, c) = a.sin_cos();
        Matrix2::new(c, -z.range * s, s, z.range * c)
    }
}

/// A field of view shaped as a sector of an annulus in measurement space (15): detection
/// probability `p_d` inside, 0 outside. Bearings are relative (after any bearing offset).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FieldOfView {
    pub min_range: f64,
    pub max_range: f64,
    pub min_bearing: f64,
    pub max_bearing: f64,
}

impl FieldOfView {
    #[must_use]
    pub fn contains(&self, z: &Measurement) -> bool {
        z.range >= self.min_range
            && z.range <= self.max_range
            && z.bearing >= self.min_bearing
            && z.bearing <= self.max_bearing
    }

    /// Area of the FoV in measurement space (r, φ): the clutter rate is κ times this.
    #[must_use]
    pub fn measurement_area(&self) -> f64 {
        (self.max_range - self.min_range) * (self.max_bearing - self.min_bearing)
    }

    /// Area of the FoV in map space (m²).
    #[must_use]
    pub fn map_area(&self) -> f64 {
        0.5 * (self.max_range.powi(2) - self.min_range.powi(2)) * (self.max_bearing - self.min_bearing)
    }

    /// A conservative bounding radius of the FoV around the sensor position.
    #[must_use]
    pub fn reach(&self) -> f64 {
        self.max_range
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Weights ¾ and ¼ on (0, 0, 0.1) and (2, 4, −0.1): (0.5, 1, atan(½ tan 0.1)), since
    /// Σ w sin θ = ½ sin 0.1 and Σ w cos θ = cos 0.1; headings either side of ±π average to π
    /// (wrapped), not 0; a zero-weight particle at NaN is ignored.
    #[test]
    fn weighted_mean_pose_by_hand() {
        let a = Pose::new(0.0, 0.0, 0.1);
        let b = Pose::new(2.0, 4.0, -0.1);
        let m = weighted_mean_pose([(&a, 0.75), (&b, 0.25)]);
        assert!((m.x - 0.5).abs() < 1e-12 && (m.y - 1.0).abs() < 1e-12, "{m:?}");
        assert!((m.theta - (0.5 * 0.1f64.tan()).atan()).abs() < 1e-12, "{m:?}");
        let (c, d) = (Pose::new(0.0, 0.0, PI - 0.1), Pose::new(0.0, 0.0, -PI + 0.1));
        let m = weighted_mean_pose([(&c, 0.5), (&d, 0.5)]);
        assert!((wrap_angle(m.theta) + PI).abs() < 1e-12, "{m:?}");
        let nan = Pose::new(f64::NAN, f64::NAN, f64::NAN);
        let m = weighted_mean_pose([(&a, 1.0), (&nan, 0.0)]);
        assert!(m.x == 0.0 && m.y == 0.0 && (m.theta - 0.1).abs() < 1e-15, "{m:?}");
    }

    #[test]
    fn wrap_angle_hand_values() {
        assert!((wrap_angle(3.0 * PI) - (-PI)).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
        assert!((wrap_angle(2.0 * PI + 0.25) - 0.25).abs() < 1e-12);
        assert!(wrap_angle(1e300).is_finite());
    }

    #[test]
    fn unicycle_straight_and_turn() {
        let m = UnicycleModel { dt: 1.0, sigma_speed: 0.0, sigma_turn: 0.0 };
        let p = m.propagate(&Pose::new(1.0, 2.0, 0.0), &Control::new(3.0, 0.5), [0.0, 0.0]);
        assert_eq!(p, Pose::new(4.0, 2.0, 0.5));
        // heading π/2, noise adds to the control
        let p = m.propagate(&Pose::new(0.0, 0.0, PI / 2.0), &Control::new(1.0, 0.0), [1.0, 0.1]);
        assert!((p.x).abs() < 1e-12 && (p.y - 2.0).abs() < 1e-12 && (p.theta - (PI / 2.0 + 0.1)).abs() < 1e-12);
    }

    #[test]
    fn range_bearing_hand_values() {
        let s = RangeBearingModel { sigma_range: 1.0, sigma_bearing: 0.1, bearing_offset: 0.0 };
        let z = s.predict(&Vector2::new(3.0, 4.0), &Pose::new(0.0, 0.0, 0.0));
        assert!((z.range - 5.0).abs() < 1e-12);
        assert!((z.bearing - (4.0f64).atan2(3.0)).abs() < 1e-12);
        // landmark behind a vehicle heading +x: bearing wraps to ±π side, never loops
        let z = s.predict(&Vector2::new(-1.0, -1e-9), &Pose::new(0.0, 0.0, 0.0));
        assert!((z.bearing.abs() - PI).abs() < 1e-6);
        let h = s.jacobian(&Vector2::new(3.0, 4.0), &Pose::new(0.0, 0.0, 0.0)).unwrap();
        assert!((h - Matrix2::new(0.6, 0.8, -4.0 / 25.0, 3.0 / 25.0)).norm() < 1e-12);
        assert!(s.jacobian(&Vector2::new(1.0, 1.0), &Pose::new(1.0, 1.0, 0.0)).is_none());
    }

    proptest! {
        /// inverse(predict(m)) == m, and |det ∂g/∂z| == r (the birth-weight identity), 1e-9 rel.
        #[test]
        fn inverse_round_trip(mx in -500.0..500.0f64, my in -500.0..500.0f64,
                              px in -100.0..100.0f64, py in -100.0..100.0f64,
                              th in -3.0..3.0f64, off in prop::sample::select(vec![0.0, PI / 2.0])) {
            let s = RangeBearingModel { sigma_range: 1.0, sigma_bearing: 0.01, bearing_offset: off };
            let pose = Pose::new(px, py, th);
            let m = Vector2::new(mx, my);
            prop_assume!((m - pose.position()).norm() > 1e-3);
            let z = s.predict(&m, &pose);
            let back = s.inverse(&z, &pose);
            prop_assert!((back - m).norm() < 1e-9 * (1.0 + m.norm()));
            let g = s.inverse_jacobian(&z, &pose);
            prop_assert!((g.determinant().abs() - z.range).abs() < 1e-9 * (1.0 + z.range));
            // H · G = I (chain rule of h ∘ g)
            let h = s.jacobian(&m, &pose).unwrap();
            prop_assert!((h * g - Matrix2::identity()).norm() < 1e-7);
        }
    }

    #[test]
    fn fov_areas() {
        let f = FieldOfView { min_range: 0.0, max_range: 150.0, min_bearing: -PI / 2.0, max_bearing: PI / 2.0 };
        // κ = 0.0075 over this FoV gives the paper's 3.5 clutter points per scan
        assert!((0.0075 * f.measurement_area() - 3.534).abs() < 1e-3);
        assert!((f.map_area() - 0.5 * PI * 150.0 * 150.0).abs() < 1e-6);
        assert!(f.contains(&Measurement::new(10.0, 0.0)));
        assert!(!f.contains(&Measurement::new(151.0, 0.0)));
        assert!(!f.contains(&Measurement::new(10.0, 1.7)));
    }
}
