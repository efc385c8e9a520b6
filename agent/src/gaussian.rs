//! Weighted 2-D Gaussian components `α N(m; μ, P)` of a GM-PHD map, and the closed-form
//! operations the fusion step needs: power (Remark 2), product of two Gaussians (47) and the
//! Mahalanobis gate (45).

use nalgebra::{Matrix2, SMatrix, Vector2};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// One weighted Gaussian component `α N(m; μ, P)` of a map PHD (13).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Component {
    pub weight: f64,
    pub mean: Vector2<f64>,
    pub cov: Matrix2<f64>,
}

/// Makes a square matrix exactly symmetric by averaging each pair of off-diagonal entries
/// (the diagonal is kept as it is).
#[must_use]
pub fn symmetrize<const N: usize>(p: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    SMatrix::from_fn(|i, j| if i == j { p[(i, i)] } else { 0.5 * (p[(i, j)] + p[(j, i)]) })
}

/// Inverse of a symmetric 2x2 matrix; `None` unless it is positive definite.
#[must_use]
pub fn spd_inverse(p: &Matrix2<f64>) -> Option<Matrix2<f64>> {
    let det = p[(0, 0)] * p[(1, 1)] - p[(0, 1)] * p[(1, 0)];
    if !(det > 0.0 && p[(0, 0)] > 0.0 && det.is_finite()) {
        return None;
    }
    Some(Matrix2::new(p[(1, 1)], -p[(0, 1)], -p[(1, 0)], p[(0, 0)]) / det)
}

/// Is `p` a finite, symmetric, positive-definite covariance?
#[must_use]
pub fn is_valid_cov(p: &Matrix2<f64>) -> bool {
    p.iter().all(|v| v.is_finite())
        && p[(0, 1)] == p[(1, 0)]
        && p[(0, 0)] > 0.0
        && p[(0, 0)] * p[(1, 1)] - p[(0, 1)] * p[(1, 0)] > 0.0
}

/// Squared Mahalanobis distance `dᵀ S⁻¹ d` for a symmetric positive-definite `S`.
#[must_use]
pub fn mahalanobis_sq(d: &Vector2<f64>, s: &Matrix2<f64>) -> Option<f64> {
    spd_inverse(s).map(|si| (d.transpose() * si * d)[(0, 0)])
}

/// The 2-D Gaussian density `N(x; μ, P)`; 0 when `P` is not positive definite.
#[must_use]
pub fn gaussian_pdf(x: &Vector2<f64>, mean: &Vector2<f64>, cov: &Matrix2<f64>) -> f64 {
    let det = cov.determinant();
    match mahalanobis_sq(&(x - mean), cov) {
        Some(q) => (-0.5 * q).exp() / (2.0 * PI * det.sqrt()),
        None => 0.0,
    }
}

/// `κ(π, P) = det(2πP/π)^½ / det(2πP)^(π/2)`, the mass of `N(·; μ, P)^π` (Remark 2, \[46\]).
/// In two dimensions this equals `det(2πP)^((1-π)/2) / π`.
#[must_use]
pub fn power_normalizer(pi: f64, cov: &Matrix2<f64>) -> f64 {
    let det2pi = (2.0 * PI).powi(2) * cov.determinant();
    (det2pi / (pi * pi)).sqrt() / det2pi.powf(0.5 * pi)
}

impl Component {
    #[must_use]
    pub fn new(weight: f64, mean: Vector2<f64>, cov: Matrix2<f64>) -> Self {
        Self { weight, mean, cov }
    }

    /// The density of this component (weight included) at `x`.
    #[must_use]
    pub fn eval(&self, x: &Vector2<f64>) -> f64 {
        self.weight * gaussian_pdf(x, &self.mean, &self.cov)
    }

    /// `[α N(μ, P)]^π ≈ α^π κ(π, P) N(μ, P/π)` (Remark 2; exact for a single Gaussian).
    #[must_use]
    pub fn power(&self, pi: f64) -> Component {
        Component {
            weight: self.weight.powf(pi) * power_normalizer(pi, &self.cov),
            mean: self.mean,
            cov: self.cov / pi,
        }
    }

    /// Squared Mahalanobis distance (45) between the means under `P_a + P_b`.
    #[must_use]
    pub fn gate_distance(&self, other: &Component) -> f64 {
        mahalanobis_sq(&(self.mean - other.mean), &(self.cov + other.cov)).unwrap_or(f64::INFINITY)
    }

    /// The product of two weighted Gaussians (47):
    /// `α N(m; a, A) · β N(m; b, B) = α β N(a; b, A + B) · N(m; c, C)` with
    /// `C = A (A + B)⁻¹ B` and `c = a + A (A + B)⁻¹ (b − a)`. `None` if `A + B` is singular.
    #[must_use]
    pub fn product(&self, other: &Component) -> Option<Component> {
        let s = self.cov + other.cov;
        let si = spd_inverse(&s)?;
        let d = other.mean - self.mean;
        let k = self.cov * si;
        let q = (d.transpose() * si * d)[(0, 0)];
        let scale = (-0.5 * q).exp() / (2.0 * PI * s.determinant().sqrt());
        Some(Component {
            weight: self.weight * other.weight * scale,
            mean: self.mean + k * d,
            cov: symmetrize(&(k * other.cov)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn cov(a: f64, b: f64, c: f64) -> Matrix2<f64> {
        Matrix2::new(a, b, b, c)
    }

    #[test]
    fn power_normalizer_hand_value() {
        // P = I, π = 1/2: det(2π I / ½)^½ / det(2π I)^¼ = (4π)/(2π)^½ = 2 √(2π)
        let k = power_normalizer(0.5, &Matrix2::identity());
        assert!((k - 2.0 * (2.0 * PI).sqrt()).abs() < 1e-12);
        // π = 1 is the identity
        assert!((power_normalizer(1.0, &cov(2.0, 0.3, 1.0)) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn power_is_exact_for_one_gaussian() {
        // ∫ [α N(x; μ, P)]^π dx = α^π κ(π, P): check the weight numerically on a grid.
        let c = Component::new(2.0, Vector2::new(1.0, -1.0), cov(1.5, 0.4, 0.8));
        let p = c.power(0.3);
        let mut mass = 0.0;
        let h = 0.05;
        for i in -400..400 {
            for j in -400..400 {
                let x = Vector2::new(1.0 + i as f64 * h, -1.0 + j as f64 * h);
                mass += c.eval(&x).powf(0.3) * h * h;
            }
        }
        assert!((mass - p.weight).abs() < 1e-3 * p.weight, "{mass} vs {}", p.weight);
        assert_eq!(p.cov, c.cov / 0.3);
    }

    #[test]
    fn product_hand_value() {
        // N(x; 0, I) N(x; 2e1, I) = N(0; 2e1, 2I) N(x; e1, I/2)
        let a = Component::new(1.0, Vector2::new(0.0, 0.0), Matrix2::identity());
        let b = Component::new(3.0, Vector2::new(2.0, 0.0), Matrix2::identity());
        let p = a.product(&b).unwrap();
        let expect_w = 3.0 * (-1.0f64).exp() / (4.0 * PI);
        assert!((p.weight - expect_w).abs() < 1e-14);
        assert!((p.mean - Vector2::new(1.0, 0.0)).norm() < 1e-14);
        assert!((p.cov - Matrix2::identity() * 0.5).norm() < 1e-14);
    }

    #[test]
    fn gate_hand_value() {
        let a = Component::new(1.0, Vector2::new(0.0, 0.0), Matrix2::identity());
        let b = Component::new(1.0, Vector2::new(2.0, 0.0), Matrix2::identity() * 3.0);
        assert!((a.gate_distance(&b) - 1.0).abs() < 1e-14);
    }

    proptest! {
        /// The powers with π and 1 − π of the same component multiply back to it (fuse(a, a) = a),
        /// to 1e-9 relative.
        #[test]
        fn power_product_identity(w in 0.01..5.0f64, mx in -50.0..50.0f64, my in -50.0..50.0f64,
                                  a in 0.1..10.0f64, c in 0.1..10.0f64, rho in -0.9..0.9f64,
                                  pi in 0.05..0.95f64) {
            let b = rho * (a * c).sqrt();
            let comp = Component::new(w, Vector2::new(mx, my), cov(a, b, c));
            let f = comp.power(pi).product(&comp.power(1.0 - pi)).unwrap();
            prop_assert!((f.weight - w).abs() < 1e-9 * w);
            prop_assert!((f.mean - comp.mean).norm() < 1e-9 * (1.0 + comp.mean.norm()));
            prop_assert!((f.cov - comp.cov).norm() < 1e-9 * comp.cov.norm());
        }

        /// The product density equals the pointwise product of the two densities (1e-9 rel).
        #[test]
        fn product_matches_pointwise(ax in -5.0..5.0f64, bx in -5.0..5.0f64, x in -5.0..5.0f64,
                                     y in -5.0..5.0f64, s1 in 0.2..4.0f64, s2 in 0.2..4.0f64) {
            let a = Component::new(1.3, Vector2::new(ax, 0.5), cov(s1, 0.1, 1.0));
            let b = Component::new(0.7, Vector2::new(bx, -0.5), cov(1.0, -0.2, s2));
            let p = a.product(&b).unwrap();
            let pt = Vector2::new(x, y);
            let lhs = a.eval(&pt) * b.eval(&pt);
            prop_assert!((p.eval(&pt) - lhs).abs() <= 1e-9 * lhs.max(1e-300));
            prop_assert!(is_valid_cov(&p.cov));
        }
    }
}
