//! Performance metrics of Section VII: the OSPA distance between the estimated and the
//! ground-truth map RFS \[77\], \[78\], the vehicle position error (the ingredient of the AMSE), and
//! the communication burden in the paper's byte convention.
//!
//! # Why `lsap` for the assignment
//! OSPA needs the optimal assignment of the smaller set into the larger one on the cost matrix
//! `min(d, c)^p`, solved exactly on `f64`, for rectangular matrices. Of the crates.io candidates:
//! - `lsap` is a line-by-line port of scipy's `linear_sum_assignment` (Crouse's shortest
//!   augmenting path, the JV family): rectangular matrices directly, `f64` costs, no epsilon
//!   tolerances in the comparisons, and it returns an error (never loops) on NaN or infinite
//!   costs. One small dependency (`derive_more`). It is a small, finished port of a well-kept
//!   reference rather than an actively developed crate, which is why the tests below check it
//!   against brute force over all permutations.
//! - `pathfinding::kuhn_munkres` needs `Ord` weights (integers, or a float wrapper), documents
//!   endless loops on infinite values, and its current release needs a newer Rust than our MSRV.
//! - `lapjv` takes square `ndarray` matrices only (padding and an `ndarray` dependency) and
//!   compares reduced costs with an epsilon.
//! - `hungarian` takes primitive integers only.
//!
//! Some well-known OSPA implementations assign on `min(d, c)` and then raise the matched
//! distances to the power `p`; for `p > 1` that assignment is not optimal for the OSPA sum and
//! overestimates the distance. Here the assignment is solved on the very matrix that is summed.

use crate::models::Pose;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// The OSPA distance and its two components: with `m = min(|X|, |Y|)`, `n = max(|X|, |Y|)` and
/// the optimal assignment `π`,
/// `localization = c ((1/n) Σ_i (min(d(x_i, y_π(i)), c) / c)^p)^(1/p)`,
/// `cardinality = c ((n − m) / n)^(1/p)`, so `total^p = localization^p + cardinality^p`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OspaBreakdown {
    /// The OSPA distance `d_p^(c)(X, Y)`, in `[0, c]`.
    pub total: f64,
    /// The part due to the positions of the assigned points.
    pub localization: f64,
    /// The part due to the difference in cardinality (each unassigned point costs `c`).
    pub cardinality: f64,
}

impl OspaBreakdown {
    const ZERO: Self = Self { total: 0.0, localization: 0.0, cardinality: 0.0 };
}

/// Why an OSPA distance could not be computed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum OspaError {
    /// The cutoff `c` is not a finite number greater than zero.
    #[error("OSPA cutoff c = {0}: must be finite and > 0")]
    InvalidCutoff(f64),
    /// The order `p` is not a finite number of at least one (below one OSPA is no metric).
    #[error("OSPA order p = {0}: must be finite and >= 1")]
    InvalidOrder(f64),
    /// A point of one of the two sets has a NaN or infinite coordinate.
    #[error("OSPA {set} point #{index} = ({x}, {y}): coordinates must be finite")]
    NonFinitePoint {
        /// Which argument: `"estimate"` or `"truth"`.
        set: &'static str,
        /// Position of the point in that slice.
        index: usize,
        x: f64,
        y: f64,
    },
    /// The assignment solver rejected the cost matrix (not expected for validated inputs, whose
    /// costs all lie in `[0, 1]`).
    #[error("OSPA assignment of a {rows}x{cols} cost matrix failed: {reason}")]
    Assignment { rows: usize, cols: usize, reason: String },
}

/// The OSPA distance of order `p = order` and cutoff `c = cutoff` (Schuhmacher, Vo & Vo 2008,
/// \[77\], \[78\]) between two finite sets of 2-D points: for `|X| = m ≤ n = |Y|`,
/// `d = ((1/n) (min_π Σ_i min(d(x_i, y_π(i)), c)^p + c^p (n − m)))^(1/p)`; 0 when both sets are
/// empty and `c` when exactly one is. Symmetric in its arguments.
///
/// Returns NaN when the input is invalid (see [`ospa_breakdown`], which says why).
#[must_use]
pub fn ospa(estimate: &[Vector2<f64>], truth: &[Vector2<f64>], cutoff: f64, order: f64) -> f64 {
    ospa_breakdown(estimate, truth, cutoff, order).map_or(f64::NAN, |b| b.total)
}

/// The OSPA distance with its localization and cardinality components (see [`OspaBreakdown`]).
///
/// The assignment is solved exactly on the normalised cost matrix `(min(d, c) / c)^p`, which
/// has the same optimal assignments as `min(d, c)^p` and cannot overflow for any finite `c`.
///
/// # Errors
/// [`OspaError`] when `cutoff` is not finite and positive, `order` is not finite and at least
/// one, or a point has a non-finite coordinate.
pub fn ospa_breakdown(
    estimate: &[Vector2<f64>],
    truth: &[Vector2<f64>],
    cutoff: f64,
    order: f64,
) -> Result<OspaBreakdown, OspaError> {
    if !(cutoff.is_finite() && cutoff > 0.0) {
        return Err(OspaError::InvalidCutoff(cutoff));
    }
    if !(order.is_finite() && order >= 1.0) {
        return Err(OspaError::InvalidOrder(order));
    }
    check_finite("estimate", estimate)?;
    check_finite("truth", truth)?;

    let (small, large) = if estimate.len() <= truth.len() { (estimate, truth) } else { (truth, estimate) };
    let (m, n) = (small.len(), large.len());
    if n == 0 {
        return Ok(OspaBreakdown::ZERO);
    }

    let assigned_cost = if m == 0 {
        0.0
    } else {
        let cost: Vec<f64> =
            small.iter().flat_map(|x| large.iter().map(move |y| normalized_cost(x, y, cutoff, order))).collect();
        let (rows, cols) = lsap::solve(m, n, &cost, false).map_err(|e| OspaError::Assignment {
            rows: m,
            cols: n,
            reason: e.to_string(),
        })?;
        // Rows come back in order 0..m: a fixed summation order.
        rows.iter().zip(&cols).map(|(&i, &j)| cost[i * n + j]).sum()
    };
    let n_f = n as f64;
    let unassigned = (n - m) as f64;
    let inv_p = order.recip();
    Ok(OspaBreakdown {
        total: cutoff * ((assigned_cost + unassigned) / n_f).powf(inv_p),
        localization: cutoff * (assigned_cost / n_f).powf(inv_p),
        cardinality: cutoff * (unassigned / n_f).powf(inv_p),
    })
}

/// `(min(d(x, y), c) / c)^p`, in `[0, 1]`. A distance that overflows to +∞ is cut to `c`.
fn normalized_cost(x: &Vector2<f64>, y: &Vector2<f64>, cutoff: f64, order: f64) -> f64 {
    let d = (x.x - y.x).hypot(x.y - y.y);
    (d.min(cutoff) / cutoff).powf(order)
}

fn check_finite(set: &'static str, points: &[Vector2<f64>]) -> Result<(), OspaError> {
    match points.iter().position(|p| !(p.x.is_finite() && p.y.is_finite())) {
        Some(index) => Err(OspaError::NonFinitePoint { set, index, x: points[index].x, y: points[index].y }),
        None => Ok(()),
    }
}

/// The vehicle position error `‖(ξ̂, η̂) − (ξ, η)‖` \[m\]; the heading is not part of it. Its
/// square, averaged over vehicles and Monte Carlo trials, is the AMSE of Section VII.
#[must_use]
pub fn position_error(estimate: &Pose, truth: &Pose) -> f64 {
    estimate.distance(truth)
}

/// Bytes per real number in the paper's communication-burden convention (Section VII: "each real
/// number is represented in 4-byte single-precision floating-point format").
pub const PAPER_BYTES_PER_REAL: usize = 4;

/// Reals per transmitted 2-D Gaussian component: the weight, the 2 entries of the mean and the
/// 3 distinct entries of the symmetric 2x2 covariance.
pub const PAPER_REALS_PER_COMPONENT: usize = 6;

/// The communication burden \[byte\] of sending `components` 2-D Gaussian components in the
/// paper's convention: `components · 6 reals · 4 bytes`. Saturates at `usize::MAX`.
#[must_use]
pub const fn paper_comm_bytes(components: usize) -> usize {
    components.saturating_mul(PAPER_REALS_PER_COMPONENT * PAPER_BYTES_PER_REAL)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pts(raw: &[(f64, f64)]) -> Vec<Vector2<f64>> {
        raw.iter().map(|&(x, y)| Vector2::new(x, y)).collect()
    }

    /// OSPA by brute force over every injective assignment of the smaller set into the larger
    /// one, on the unnormalised cost `min(d, c)^p`: an independent check of the solver.
    fn ospa_brute_force(x: &[Vector2<f64>], y: &[Vector2<f64>], c: f64, p: f64) -> f64 {
        let (small, large) = if x.len() <= y.len() { (x, y) } else { (y, x) };
        let (m, n) = (small.len(), large.len());
        if n == 0 {
            return 0.0;
        }
        fn best(i: usize, small: &[Vector2<f64>], large: &[Vector2<f64>], used: &mut [bool], c: f64, p: f64) -> f64 {
            if i == small.len() {
                return 0.0;
            }
            let mut out = f64::INFINITY;
            for j in 0..large.len() {
                if !used[j] {
                    used[j] = true;
                    let d = (small[i] - large[j]).norm().min(c).powf(p);
                    out = out.min(d + best(i + 1, small, large, used, c, p));
                    used[j] = false;
                }
            }
            out
        }
        let sum = best(0, small, large, &mut vec![false; n], c, p);
        ((sum + c.powf(p) * (n - m) as f64) / n as f64).powf(1.0 / p)
    }

    /// The flawed variant: assign on `min(d, c)` (a linear-cost assignment), then evaluate the
    /// OSPA sum with the power `p` on that assignment.
    fn ospa_assigned_on_cut_distance(x: &[Vector2<f64>], y: &[Vector2<f64>], c: f64, p: f64) -> f64 {
        assert!(!x.is_empty() && x.len() <= y.len());
        let (m, n) = (x.len(), y.len());
        let cut: Vec<f64> = x.iter().flat_map(|a| y.iter().map(move |b| (a - b).norm().min(c))).collect();
        let (rows, cols) = lsap::solve(m, n, &cut, false).unwrap();
        let sum: f64 = rows.iter().zip(&cols).map(|(&i, &j)| cut[i * n + j].powf(p)).sum();
        ((sum + c.powf(p) * (n - m) as f64) / n as f64).powf(1.0 / p)
    }

    #[test]
    fn single_points() {
        let x = pts(&[(0.0, 0.0)]);
        let y = pts(&[(3.0, 4.0)]);
        assert!((ospa(&x, &y, 10.0, 2.0) - 5.0).abs() < 1e-12);
        assert!((ospa(&x, &y, 10.0, 1.0) - 5.0).abs() < 1e-12);
        // Cut at c = 4.
        assert!((ospa(&x, &y, 4.0, 2.0) - 4.0).abs() < 1e-12);
        assert_eq!(ospa(&x, &x, 4.0, 2.0), 0.0);
    }

    #[test]
    fn empty_sets() {
        let y = pts(&[(1.0, 1.0), (2.0, 2.0)]);
        assert_eq!(ospa(&[], &[], 20.0, 2.0), 0.0);
        assert_eq!(ospa_breakdown(&[], &[], 20.0, 2.0).unwrap(), OspaBreakdown::ZERO);
        assert!((ospa(&[], &y, 20.0, 2.0) - 20.0).abs() < 1e-12);
        assert!((ospa(&y, &[], 20.0, 1.0) - 20.0).abs() < 1e-12);
        let b = ospa_breakdown(&[], &y, 20.0, 2.0).unwrap();
        assert_eq!(b.localization, 0.0);
        assert!((b.cardinality - 20.0).abs() < 1e-12);
    }

    #[test]
    fn cardinality_mismatch() {
        // X = {(0,0)}, Y = {(1,0), (0,2)}, c = 3, p = 2: assign to (1,0) at cost 1, one point
        // unassigned at c² = 9: d = sqrt((1 + 9) / 2) = sqrt(5).
        let x = pts(&[(0.0, 0.0)]);
        let y = pts(&[(1.0, 0.0), (0.0, 2.0)]);
        let b = ospa_breakdown(&x, &y, 3.0, 2.0).unwrap();
        assert!((b.total - 5f64.sqrt()).abs() < 1e-12);
        assert!((b.localization - 0.5f64.sqrt()).abs() < 1e-12);
        assert!((b.cardinality - 4.5f64.sqrt()).abs() < 1e-12);
        assert!((b.total.powi(2) - b.localization.powi(2) - b.cardinality.powi(2)).abs() < 1e-12);
        // An exact match plus one extra point: sqrt(c² / 2).
        let y = pts(&[(0.0, 0.0), (10.0, 0.0)]);
        assert!((ospa(&x, &y, 5.0, 2.0) - 5.0 / 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn order_one_two_by_two() {
        // (0,0)->(1,0) costs 1 and (5,0)->(5,2) costs 2 (the crossed pairing costs √29 + 4):
        // d = (1 + 2) / 2 = 1.5.
        let x = pts(&[(0.0, 0.0), (5.0, 0.0)]);
        let y = pts(&[(5.0, 2.0), (1.0, 0.0)]);
        assert!((ospa(&x, &y, 10.0, 1.0) - 1.5).abs() < 1e-12);
    }

    /// x1 = y1 = (0,0), x2 = (6,0), y2 = (−6,0), c = 10, p = 2. The straight pairing costs
    /// min(d, c) = 0 + 10 = 10 against 6 + 6 = 12 for the crossed one, so an assignment on
    /// min(d, c) picks it; on min(d, c)² it costs 0 + 100 = 100 against 36 + 36 = 72. The OSPA
    /// is sqrt(72 / 2) = 6, the flawed variant gives sqrt(100 / 2) ≈ 7.071.
    #[test]
    fn assignment_on_powered_costs_beats_assignment_on_cut_distances() {
        let x = pts(&[(0.0, 0.0), (6.0, 0.0)]);
        let y = pts(&[(0.0, 0.0), (-6.0, 0.0)]);
        let correct = ospa(&x, &y, 10.0, 2.0);
        assert!((correct - 6.0).abs() < 1e-12);
        assert!((ospa_brute_force(&x, &y, 10.0, 2.0) - 6.0).abs() < 1e-12);
        let flawed = ospa_assigned_on_cut_distance(&x, &y, 10.0, 2.0);
        assert!((flawed - 50f64.sqrt()).abs() < 1e-12);
        assert!(flawed > correct + 1.0);
        // For p = 1 both assignments agree.
        assert!((ospa(&x, &y, 10.0, 1.0) - ospa_assigned_on_cut_distance(&x, &y, 10.0, 1.0)).abs() < 1e-12);
    }

    #[test]
    fn far_points_are_cut_without_overflow() {
        let x = pts(&[(1e308, 0.0)]);
        let y = pts(&[(-1e308, 0.0)]);
        assert!((ospa(&x, &y, 20.0, 2.0) - 20.0).abs() < 1e-12);
        assert!((ospa(&x, &y, 1e300, 3.0) - 1e300).abs() < 1e288);
    }

    #[test]
    fn invalid_input_is_an_error_and_nan() {
        let x = pts(&[(0.0, 0.0)]);
        let bad = pts(&[(1.0, 1.0), (f64::NAN, 0.0)]);
        assert!(matches!(
            ospa_breakdown(&x, &bad, 20.0, 2.0),
            Err(OspaError::NonFinitePoint { set: "truth", index: 1, x, y }) if x.is_nan() && y == 0.0
        ));
        let err = ospa_breakdown(&bad, &x, 20.0, 2.0).unwrap_err().to_string();
        assert!(err.contains("estimate point #1"), "{err}");
        assert!(ospa(&x, &bad, 20.0, 2.0).is_nan());
        for c in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(ospa_breakdown(&x, &x, c, 2.0), Err(OspaError::InvalidCutoff(_))));
        }
        for p in [0.5, f64::NAN, f64::INFINITY] {
            assert!(matches!(ospa_breakdown(&x, &x, 20.0, p), Err(OspaError::InvalidOrder(_))));
        }
        assert!(ospa(&x, &x, 20.0, 0.5).is_nan());
    }

    #[test]
    fn position_error_ignores_heading() {
        let a = Pose::new(1.0, 2.0, 0.3);
        let b = Pose::new(4.0, 6.0, -1.0);
        assert!((position_error(&a, &b) - 5.0).abs() < 1e-12);
        assert_eq!(position_error(&a, &Pose::new(1.0, 2.0, 2.0)), 0.0);
    }

    #[test]
    fn paper_comm_bytes_convention() {
        assert_eq!(PAPER_BYTES_PER_REAL * PAPER_REALS_PER_COMPONENT, 24);
        assert_eq!(paper_comm_bytes(0), 0);
        assert_eq!(paper_comm_bytes(1), 24);
        assert_eq!(paper_comm_bytes(85), 2040);
        assert_eq!(paper_comm_bytes(usize::MAX), usize::MAX);
    }

    fn point_set() -> impl Strategy<Value = Vec<Vector2<f64>>> {
        prop::collection::vec((-10.0..10.0f64, -10.0..10.0f64), 0..=6)
            .prop_map(|v| v.into_iter().map(|(x, y)| Vector2::new(x, y)).collect())
    }

    proptest! {
        /// The solver's OSPA equals brute force over all assignments (sets of 0..=6 points,
        /// cutoffs from well inside to beyond the spread, p in [1, 3]), to 1e-9.
        #[test]
        fn equals_brute_force(x in point_set(), y in point_set(), c in 0.5..30.0f64, p in 1.0..3.0f64) {
            let fast = ospa(&x, &y, c, p);
            let slow = ospa_brute_force(&x, &y, c, p);
            prop_assert!((fast - slow).abs() < 1e-9, "solver {fast} vs brute force {slow}");
        }

        /// The family where the two assignments disagree, at random position, orientation, c
        /// and p in [1.2, 3]: x1 = y1 = a, x2 = a + r u, y2 = a − r u with
        /// c/2 < r < c 2^(−1/p). Assigning on min(d, c) pairs x2 with y2 (c < 2r) and gives
        /// c 2^(−1/p); the OSPA pairs across (2 r^p < c^p) and is exactly r. Both checked to
        /// 1e-9, and against brute force.
        #[test]
        fn differs_from_assignment_on_cut_distances(ax in -50.0..50.0f64, ay in -50.0..50.0f64,
                                                    angle in 0.0..std::f64::consts::TAU, c in 1.0..30.0f64,
                                                    p in 1.2..3.0f64, t in 0.05..0.95f64) {
            let r_max = c * 2f64.powf(-1.0 / p);
            let r = 0.5 * c + t * (r_max - 0.5 * c);
            let a = Vector2::new(ax, ay);
            let u = Vector2::new(angle.cos(), angle.sin());
            let x = vec![a, a + u * r];
            let y = vec![a, a - u * r];
            let correct = ospa(&x, &y, c, p);
            prop_assert!((correct - r).abs() < 1e-9 * c, "{correct} vs r = {r}");
            prop_assert!((correct - ospa_brute_force(&x, &y, c, p)).abs() < 1e-9);
            let flawed = ospa_assigned_on_cut_distance(&x, &y, c, p);
            prop_assert!((flawed - r_max).abs() < 1e-9 * c);
            prop_assert!(flawed > correct);
        }

        /// Symmetric (1e-12 relative to c), within [0, c], and total^p = loc^p + card^p (1e-9).
        #[test]
        fn symmetric_bounded_and_decomposed(x in point_set(), y in point_set(), c in 0.5..30.0f64, p in 1.0..3.0f64) {
            let a = ospa_breakdown(&x, &y, c, p).unwrap();
            let b = ospa_breakdown(&y, &x, c, p).unwrap();
            prop_assert!((a.total - b.total).abs() <= 1e-12 * c);
            prop_assert!(a.total >= 0.0 && a.total <= c * (1.0 + 1e-12));
            let parts = a.localization.powf(p) + a.cardinality.powf(p);
            prop_assert!((a.total.powf(p) - parts).abs() <= 1e-9 * c.powf(p));
        }

        /// The metric triangle inequality d(X, Z) ≤ d(X, Y) + d(Y, Z), to 1e-9.
        #[test]
        fn triangle_inequality(x in point_set(), y in point_set(), z in point_set(), c in 0.5..30.0f64, p in 1.0..3.0f64) {
            let xz = ospa(&x, &z, c, p);
            let xy = ospa(&x, &y, c, p);
            let yz = ospa(&y, &z, c, p);
            prop_assert!(xz <= xy + yz + 1e-9, "{xz} > {xy} + {yz}");
        }
    }
}
