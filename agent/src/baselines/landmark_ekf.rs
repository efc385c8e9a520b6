//! The per-landmark extended Kalman filter of FastSLAM (Montemerlo et al. 2003) on the
//! range-bearing model (59): innovation, Joseph-form correction, initialisation from the
//! inverse measurement, and the innovation likelihood.

use crate::gaussian::{spd_inverse, symmetrize};
use crate::models::{wrap_angle, Measurement, Pose, RangeBearingModel};
use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// One landmark estimate `(l, m, P)` of a feature map (Appendix C): a label, the mean position
/// and its covariance.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LandmarkEstimate {
    pub label: u64,
    pub mean: Vector2<f64>,
    pub cov: Matrix2<f64>,
}

/// The innovation `z − ẑ` with the bearing difference wrapped into `[-π, π)`.
#[must_use]
pub fn innovation(z: &Measurement, predicted: &Measurement) -> Vector2<f64> {
    Vector2::new(z.range - predicted.range, wrap_angle(z.bearing - predicted.bearing))
}

/// `ln N(ν; 0, S)` for a 2-D innovation; `None` unless S is positive definite.
#[must_use]
pub fn log_gaussian(nu: &Vector2<f64>, s: &Matrix2<f64>) -> Option<f64> {
    Some(log_gaussian_with_inverse(nu, s, &spd_inverse(s)?))
}

/// [`log_gaussian`] when the caller already holds `S⁻¹ = si` (e.g. for a Kalman gain).
#[must_use]
pub fn log_gaussian_with_inverse(nu: &Vector2<f64>, s: &Matrix2<f64>, si: &Matrix2<f64>) -> f64 {
    let q = (nu.transpose() * si * nu)[(0, 0)];
    -0.5 * q - (2.0 * PI).ln() - 0.5 * s.determinant().ln()
}

/// The result of one landmark correction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LandmarkUpdate {
    pub mean: Vector2<f64>,
    pub cov: Matrix2<f64>,
    /// `ν = z − h(m, x)` before the correction.
    pub innovation: Vector2<f64>,
    /// `S = H P Hᵀ + R`.
    pub innovation_cov: Matrix2<f64>,
}

/// The EKF correction of one landmark `N(m; μ, P)` with measurement `z` taken from `pose`:
/// `H = ∂h/∂m`, `S = H P Hᵀ + R`, `K = P Hᵀ S⁻¹`, `μ' = μ + K ν`, and the Joseph form
/// `P' = (I − K H) P (I − K H)ᵀ + K R Kᵀ` (symmetric and positive definite by construction).
/// `None` when the landmark sits on the vehicle or S is not positive definite.
#[must_use]
pub fn update_landmark(
    sensor: &RangeBearingModel,
    mean: &Vector2<f64>,
    cov: &Matrix2<f64>,
    pose: &Pose,
    z: &Measurement,
) -> Option<LandmarkUpdate> {
    let h = sensor.jacobian(mean, pose)?;
    let r = sensor.noise_cov();
    let s = symmetrize(&(h * cov * h.transpose() + r));
    let si = spd_inverse(&s)?;
    let k = cov * h.transpose() * si;
    let nu = innovation(z, &sensor.predict(mean, pose));
    let a = Matrix2::identity() - k * h;
    let new_cov = symmetrize(&(a * cov * a.transpose() + k * r * k.transpose()));
    Some(LandmarkUpdate { mean: mean + k * nu, cov: new_cov, innovation: nu, innovation_cov: s })
}

/// A new landmark from measurement `z` taken at `pose`: the mean `g(z, x)` and the covariance
/// `G R Gᵀ` with `G = ∂g/∂z` (the pose is taken as known, as in FastSLAM).
#[must_use]
pub fn initialise_landmark(sensor: &RangeBearingModel, pose: &Pose, z: &Measurement) -> (Vector2<f64>, Matrix2<f64>) {
    let g = sensor.inverse_jacobian(z, pose);
    (sensor.inverse(z, pose), symmetrize(&(g * sensor.noise_cov() * g.transpose())))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gaussian::is_valid_cov;
    use std::f64::consts::FRAC_PI_2;

    fn sensor() -> RangeBearingModel {
        RangeBearingModel { sigma_range: 1.0, sigma_bearing: 0.1, bearing_offset: 0.0 }
    }

    /// Landmark N((10, 0), I) seen from the origin (heading 0) as z = (11, 0.05) with
    /// R = diag(1, 0.01): H = diag(1, 0.1), S = diag(2, 0.02), K = diag(0.5, 5),
    /// μ' = (10.5, 0.25), P' = diag(0.5, 0.5) (the Joseph form gives the same:
    /// diag(0.25, 0.25) + diag(0.25, 0.25)), ln N(ν; 0, S) = −ln(0.4π) − 0.3125.
    #[test]
    fn one_landmark_update_by_hand() {
        let u = update_landmark(
            &sensor(),
            &Vector2::new(10.0, 0.0),
            &Matrix2::identity(),
            &Pose::new(0.0, 0.0, 0.0),
            &Measurement::new(11.0, 0.05),
        )
        .unwrap();
        assert!((u.mean - Vector2::new(10.5, 0.25)).norm() < 1e-12, "{}", u.mean);
        assert!((u.cov - Matrix2::identity() * 0.5).norm() < 1e-12, "{}", u.cov);
        assert!((u.innovation - Vector2::new(1.0, 0.05)).norm() < 1e-12);
        assert!((u.innovation_cov - Matrix2::new(2.0, 0.0, 0.0, 0.02)).norm() < 1e-12);
        let ll = log_gaussian(&u.innovation, &u.innovation_cov).unwrap();
        assert!((ll - (-(0.4 * PI).ln() - 0.3125)).abs() < 1e-12, "{ll}");
        assert!(is_valid_cov(&u.cov));
    }

    /// Bearing innovations wrap: a landmark just behind at +π seen at −π gives ν_φ ≈ 0.
    #[test]
    fn innovation_wraps_the_bearing() {
        let nu = innovation(&Measurement::new(5.0, -PI + 0.01), &Measurement::new(5.0, PI - 0.01));
        assert!((nu.y - 0.02).abs() < 1e-12, "{nu}");
    }

    /// z = (5, 0) from (1, 2) heading π/2: m = (1, 7), G = [[0, −5], [1, 0]], so
    /// G R Gᵀ = diag(r² σ_φ², σ_d²) = diag(0.25, 1): cross-range along x, range along y.
    #[test]
    fn initialisation_by_hand() {
        let (m, p) = initialise_landmark(&sensor(), &Pose::new(1.0, 2.0, FRAC_PI_2), &Measurement::new(5.0, 0.0));
        assert!((m - Vector2::new(1.0, 7.0)).norm() < 1e-12);
        assert!((p - Matrix2::new(0.25, 0.0, 0.0, 1.0)).norm() < 1e-12, "{p}");
        assert!(is_valid_cov(&p));
    }

    /// A landmark on the vehicle has no Jacobian: no update, no panic.
    #[test]
    fn degenerate_geometry_is_none() {
        let s = sensor();
        let p = Pose::new(3.0, 4.0, 0.0);
        assert!(update_landmark(&s, &Vector2::new(3.0, 4.0), &Matrix2::identity(), &p, &Measurement::new(1.0, 0.0))
            .is_none());
        assert!(log_gaussian(&Vector2::zeros(), &Matrix2::zeros()).is_none());
    }
}
