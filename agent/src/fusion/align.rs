//! Frame alignment of a neighbour's map before fusion (not in the paper; off by default).
//!
//! Each vehicle draws its map in the frame of its own trajectory estimate, so a neighbour's map
//! arrives shifted and turned by the difference of the two vehicles' pose errors. The fusion
//! (39)-(47) treats that difference as landmark error: a matched pair is fused half-way, and the
//! vehicle's particles, reweighted against the fused landmarks in view, move to the neighbour's
//! frame *there*, while the rest of its map stays in its own. On paper-sim at L = 1 this
//! patchwork is what sends vehicles astray: a vehicle that sees two landmarks fused in two
//! different frames can only fit them by turning its heading (traced with the `map_offsets`
//! example).
//!
//! [`estimate`] finds the rigid transform that takes the neighbour's confirmed landmarks onto the
//! vehicle's own, by iterated mutual-nearest-neighbour matching and the closed-form weighted
//! least-squares (Kabsch) solution in 2-D; [`Rigid2::apply`] moves a component. The vehicle then
//! fuses the neighbour's map in its own frame.
//!
//! Measured (seed 1, release, `dmvslam run -L 1`), as an option and not the default:
//!
//! | scenario | trials | default L = 1 | aligned L = 1 | L = 0 |
//! |---|---|---|---|---|
//! | paper-sim, localization \[m\] | 0-29 | 4.45 | 3.85 (−0.61 ± 0.37, paired; 17 of 30 better) | 2.91 |
//! | paper-sim, OSPA \[m\] | 0-29 | 14.26 | 14.32 | 16.15 |
//! | MRCLAM Dataset6, localization \[m\] (`radius = 1.5`, `cluster_radius = 0.3`) | 1 | 0.58 | 1.65 | |
//! | Victoria Park, localization \[m\] (`radius = 3`, `cluster_radius = 1`) | 0-3 | 4.44 | 4.85 | 4.72 |
//!
//! On paper-sim it takes away the vehicles' wrong turns at the patch borders (trial 28's
//! vehicle 3 stays under 2.5 m), but another vehicle of the same trial still drifts off after
//! the meeting, and L = 1 stays worse than L = 0; on MRCLAM, whose maps are a few landmarks
//! metres apart, and on Victoria Park it is worse than fusing the maps as they arrive.

use crate::gaussian::{symmetrize, Component};
use crate::models::Pose;
use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// Parameters of [`estimate`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AlignConfig {
    /// Off by default: the paper fuses the maps as they arrive.
    pub enabled: bool,
    /// Components closer than this \[m\] are pooled into one landmark before matching: the EAP
    /// estimate (9) spreads one landmark over the particles' slightly different copies, each
    /// light on its own.
    pub cluster_radius: f64,
    /// Only pooled landmarks at least this heavy on both sides are matched.
    pub min_weight: f64,
    /// A pair is matched only if its two means are at most this far apart \[m\] (after the
    /// current transform estimate).
    pub radius: f64,
    /// Fewer matched pairs than this give no transform (the identity is used).
    pub min_pairs: usize,
    /// Matching / solving rounds.
    pub iterations: usize,
}

impl Default for AlignConfig {
    fn default() -> Self {
        Self { enabled: false, cluster_radius: 5.0, min_weight: 0.5, radius: 15.0, min_pairs: 3, iterations: 3 }
    }
}

/// The rigid motion `x ↦ R(θ) x + t` of the plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rigid2 {
    pub theta: f64,
    pub t: Vector2<f64>,
}

impl Rigid2 {
    /// The identity.
    pub const IDENTITY: Self = Self { theta: 0.0, t: Vector2::new(0.0, 0.0) };

    fn rotation(&self) -> Matrix2<f64> {
        let (s, c) = self.theta.sin_cos();
        Matrix2::new(c, -s, s, c)
    }

    /// The image of a point.
    #[must_use]
    pub fn point(&self, x: &Vector2<f64>) -> Vector2<f64> {
        self.rotation() * x + self.t
    }

    /// The image of a component: mean `R m + t`, covariance `R P Rᵀ` (symmetrised), same weight.
    #[must_use]
    pub fn apply(&self, c: &Component) -> Component {
        let r = self.rotation();
        Component::new(c.weight, self.point(&c.mean), symmetrize(&(r * c.cov * r.transpose())))
    }

    /// The image of a pose (position moved, heading turned by θ).
    #[must_use]
    pub fn pose(&self, p: &Pose) -> Pose {
        let x = self.point(&Vector2::new(p.x, p.y));
        Pose::new(x.x, x.y, crate::models::wrap_angle(p.theta + self.theta))
    }
}

/// The weighted least-squares rigid transform taking `from[i]` onto `to[i]` (2-D Kabsch):
/// with the weighted centroids `a`, `b` and `H = Σ w (from − a)(to − b)ᵀ`,
/// `θ = atan2(H₀₁ − H₁₀, H₀₀ + H₁₁)` and `t = b − R a`. `None` for no pairs or zero weight.
#[must_use]
pub fn kabsch(from: &[Vector2<f64>], to: &[Vector2<f64>], w: &[f64]) -> Option<Rigid2> {
    let total: f64 = w.iter().sum();
    if from.is_empty() || from.len() != to.len() || from.len() != w.len() || !(total > 0.0) {
        return None;
    }
    let a = from.iter().zip(w).map(|(x, w)| x * *w).sum::<Vector2<f64>>() / total;
    let b = to.iter().zip(w).map(|(x, w)| x * *w).sum::<Vector2<f64>>() / total;
    let h = from.iter().zip(to).zip(w).map(|((p, q), w)| (p - a) * (q - b).transpose() * *w).sum::<Matrix2<f64>>();
    let theta = (h[(0, 1)] - h[(1, 0)]).atan2(h[(0, 0)] + h[(1, 1)]);
    let r = Rigid2 { theta, t: Vector2::zeros() };
    Some(Rigid2 { theta, t: b - r.point(&a) })
}

/// The landmarks of a GM for matching: greedily, the heaviest component not yet pooled takes
/// every other within `cluster_radius` of its mean (ties by index); each pool at least
/// `min_weight` heavy in total gives its weighted mean.
#[must_use]
pub fn landmarks(comps: &[Component], cfg: &AlignConfig) -> Vec<Vector2<f64>> {
    let mut order: Vec<usize> = (0..comps.len()).collect();
    order.sort_by(|&a, &b| comps[b].weight.total_cmp(&comps[a].weight).then(a.cmp(&b)));
    let mut pooled = vec![false; comps.len()];
    let mut out = Vec::new();
    for &seed in &order {
        if pooled[seed] {
            continue;
        }
        let (mut w, mut sum) = (0.0, Vector2::zeros());
        for &i in &order {
            if !pooled[i] && (comps[i].mean - comps[seed].mean).norm() <= cfg.cluster_radius {
                pooled[i] = true;
                w += comps[i].weight;
                sum += comps[i].mean * comps[i].weight;
            }
        }
        if w >= cfg.min_weight && w > 0.0 {
            out.push(sum / w);
        }
    }
    out
}

/// The transform that takes the confirmed components of `other` onto those of `own`, or `None`
/// when fewer than `min_pairs` pairs match. Each round matches mutual nearest neighbours (ties
/// by index, so the result is a function of the two lists) within `radius` after the current
/// estimate, then solves [`kabsch`] with unit weights on the original positions.
#[must_use]
pub fn estimate(own: &[Component], other: &[Component], cfg: &AlignConfig) -> Option<Rigid2> {
    let (mine, theirs) = (landmarks(own, cfg), landmarks(other, cfg));
    if mine.len() < cfg.min_pairs || theirs.len() < cfg.min_pairs {
        return None;
    }
    let nearest = |p: &Vector2<f64>, set: &[Vector2<f64>]| {
        let mut best = (usize::MAX, f64::INFINITY);
        for (i, q) in set.iter().enumerate() {
            let d = (p - q).norm_squared();
            if d < best.1 {
                best = (i, d);
            }
        }
        best
    };
    let mut current = Rigid2::IDENTITY;
    let mut found = None;
    for _ in 0..cfg.iterations.max(1) {
        let moved: Vec<Vector2<f64>> = theirs.iter().map(|p| current.point(p)).collect();
        let (mut from, mut to) = (Vec::new(), Vec::new());
        for (j, p) in moved.iter().enumerate() {
            let (i, d) = nearest(p, &mine);
            if d.sqrt() <= cfg.radius && nearest(&mine[i], &moved).0 == j {
                from.push(theirs[j]);
                to.push(mine[i]);
            }
        }
        if from.len() < cfg.min_pairs {
            break;
        }
        let w = vec![1.0; from.len()];
        let next = kabsch(&from, &to, &w)?;
        found = Some(next);
        if next == current {
            break;
        }
        current = next;
    }
    found
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn comp(x: f64, y: f64, w: f64) -> Component {
        Component::new(w, Vector2::new(x, y), Matrix2::new(0.5, 0.1, 0.1, 0.3))
    }

    /// Hand-worked: a quarter turn about the origin then a shift by (1, 2) takes (1, 0) to
    /// (1, 3) and (0, 1) to (0, 2); the covariance diag(a, b) turns into diag(b, a).
    #[test]
    fn rigid_motion_of_points_and_components_by_hand() {
        let r = Rigid2 { theta: std::f64::consts::FRAC_PI_2, t: Vector2::new(1.0, 2.0) };
        assert!((r.point(&Vector2::new(1.0, 0.0)) - Vector2::new(1.0, 3.0)).norm() < 1e-12);
        assert!((r.point(&Vector2::new(0.0, 1.0)) - Vector2::new(0.0, 2.0)).norm() < 1e-12);
        let c = Component::new(0.7, Vector2::new(1.0, 0.0), Matrix2::new(4.0, 0.0, 0.0, 1.0));
        let m = r.apply(&c);
        assert_eq!(m.weight, 0.7);
        assert!((m.cov - Matrix2::new(1.0, 0.0, 0.0, 4.0)).norm() < 1e-12, "{:?}", m.cov);
        let p = r.pose(&Pose::new(1.0, 0.0, 0.25));
        assert!((p.x - 1.0).abs() < 1e-12 && (p.y - 3.0).abs() < 1e-12);
        assert!((p.theta - (0.25 + std::f64::consts::FRAC_PI_2)).abs() < 1e-12);
    }

    /// Kabsch recovers the transform of noiseless points exactly, and its weights only matter
    /// when the points disagree.
    #[test]
    fn kabsch_recovers_a_known_transform() {
        let truth = Rigid2 { theta: -0.3, t: Vector2::new(4.0, -7.5) };
        let from: Vec<Vector2<f64>> =
            [(0.0, 0.0), (10.0, 1.0), (-3.0, 8.0), (5.0, -6.0)].iter().map(|&(x, y)| Vector2::new(x, y)).collect();
        let to: Vec<Vector2<f64>> = from.iter().map(|p| truth.point(p)).collect();
        for w in [[1.0; 4], [0.2, 3.0, 1.0, 0.5]] {
            let r = kabsch(&from, &to, &w).unwrap();
            assert!((r.theta - truth.theta).abs() < 1e-12 && (r.t - truth.t).norm() < 1e-9, "{r:?}");
        }
        assert_eq!(kabsch(&[], &[], &[]), None);
        assert_eq!(kabsch(&from, &to, &[0.0; 4]), None);
    }

    /// Pooling by hand: three light copies of one landmark make one landmark at their weighted
    /// mean; a lone light component makes none.
    #[test]
    fn light_copies_pool_into_one_landmark() {
        let cfg = AlignConfig::default();
        let comps = [comp(0.0, 0.0, 0.2), comp(2.0, 0.0, 0.3), comp(0.0, 4.0, 0.1), comp(50.0, 0.0, 0.3)];
        let l = landmarks(&comps, &cfg);
        assert_eq!(l.len(), 1);
        // seed (2, 0) takes (0, 0) at 2 m and (0, 4) at 4.47 m: (0.6, 0.4) / 0.6 = (1, 0.667)
        assert!((l[0] - Vector2::new(1.0, 0.4 / 0.6)).norm() < 1e-12, "{l:?}");
    }

    /// A map turned and shifted (by less than the matching radius), with a light clutter
    /// component and an extra landmark on one side only, is aligned back; too few confirmed
    /// landmarks give no transform.
    #[test]
    fn estimate_aligns_a_shifted_copy_and_ignores_light_and_unmatched_components() {
        let own: Vec<Component> = [(0.0, 0.0), (90.0, 10.0), (40.0, 100.0), (-60.0, 50.0), (10.0, -80.0)]
            .iter()
            .map(|&(x, y)| comp(x, y, 1.0))
            .collect();
        let shift = Rigid2 { theta: 0.02, t: Vector2::new(3.0, -4.0) };
        let mut other: Vec<Component> = own.iter().map(|c| shift.apply(c)).collect();
        other.push(comp(200.0, 200.0, 1.0));
        other.push(comp(1.0, 1.0, 0.1));
        let cfg = AlignConfig { enabled: true, ..AlignConfig::default() };
        let back = estimate(&own, &other, &cfg).expect("five pairs");
        for c in &own {
            assert!((back.point(&shift.point(&c.mean)) - c.mean).norm() < 1e-9);
        }
        assert_eq!(estimate(&own[..2], &other, &cfg), None);
        let same = estimate(&own, &own, &cfg).unwrap();
        assert!(same.theta.abs() < 1e-12 && same.t.norm() < 1e-9);
    }

    proptest! {
        /// Identity of the rigid motion: apply then invert gives the component back (1e-9),
        /// and the covariance stays symmetric with the same determinant (1e-9 relative).
        #[test]
        fn rigid_motion_keeps_covariances_valid(theta in -3.0f64..3.0, tx in -50.0f64..50.0, ty in -50.0f64..50.0,
                                                a in 0.1f64..10.0, b in 0.1f64..10.0, c in -0.9f64..0.9) {
            let off = c * (a * b).sqrt();
            let k = Component::new(1.0, Vector2::new(tx * 0.5, ty * 0.3), Matrix2::new(a, off, off, b));
            let r = Rigid2 { theta, t: Vector2::new(tx, ty) };
            let m = r.apply(&k);
            prop_assert_eq!(m.cov[(0, 1)], m.cov[(1, 0)]);
            prop_assert!((m.cov.determinant() - k.cov.determinant()).abs() <= 1e-9 * k.cov.determinant());
            let inv = Rigid2 { theta: -theta, t: -(Rigid2 { theta: -theta, t: Vector2::zeros() }.point(&r.t)) };
            let back = inv.apply(&m);
            prop_assert!((back.mean - k.mean).norm() < 1e-9);
            prop_assert!((back.cov - k.cov).norm() < 1e-9);
        }
    }
}
