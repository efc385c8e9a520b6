//! A flat prior represented by Gaussian components (DMV-PHD-SLAM-V1's grid,
//! [`crate::baselines::v1`]), and what the fusion (47) does with a pair of which one side is such
//! a component.
//!
//! Each grid component stands for the flat density of its cell, not for a landmark: the sum of
//! the grid is nearly constant, `ρ`, while any one component is a bump of width `√(β b²/12)`.
//! The product (47) of a landmark with the one grid component it is paired with moves the
//! landmark towards that bin's centre (by `d P/(P + P_grid)` for an offset `d`: up to ~0.3 m per
//! fusion with paper-sim's 5 m bins and a landmark of 0.3 m², again at every step the link
//! persists) and scales its weight by how far off-centre it happens to lie. Fused against the
//! density the grid stands for, the geometric mean (35) of a component `w N(m; μ, P)` with the
//! constant `ℓ` is `[w N]^π ℓ^(1−π)`, which is (40) with Δ = ℓ: the powered component, unmoved,
//! scaled by `ℓ^(1−π)`. That is what a pair with a flat partner gives here; the flat partner
//! is consumed, since where one vehicle holds a landmark (not its flat prior) it has looked, and
//! its Δ there is 0 (V1 has no Δ). Two flat components that are gated but not in consensus
//! (Remark 4 copies identical ones) lie in cells each vehicle has looked at and the other not,
//! so each meets the other side's 0 there and both are dropped.
//!
//! Measured (paper-sim, `dmvslam run --algorithm dmv-phd-slam-v1 -L 1 --trials 4`): V1's
//! localization error was 27.19 m (42.5, 30.7, 33.9, 1.7 m by trial) before this rule and is
//! 15.13 m (6.4, 45.0, 2.6, 6.6) with it, against 1.85 m at L = 0; [`crate::baselines::v1`] has
//! the rest (the grid's width matters more).

use crate::gaussian::Component;
use nalgebra::Matrix2;

/// How to tell a flat-prior component from a landmark, and which density it stands for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlatPrior {
    /// The covariance every flat component has, bit for bit. The correction (16) keeps the
    /// covariance of a component that was in view but missed (it only scales the weight), and
    /// changes that of a detected one, so this identifies the untouched and the missed cells.
    pub cov: Matrix2<f64>,
    /// The area of the cell one component stands for \[m²\]: a flat component of weight `w`
    /// stands for the density `w / cell_area`.
    pub cell_area: f64,
}

impl FlatPrior {
    /// The flat density that `c` stands for, if it is a flat component.
    #[must_use]
    pub fn level(&self, c: &Component) -> Option<f64> {
        (c.cov == self.cov).then(|| c.weight / self.cell_area)
    }
}

/// The fused form of a gated pair selected for (47), when either side is flat; `None` when
/// neither is (then it is the product of the two powered Gaussians). `own` and `own_pow` are
/// the own component and its power π; `other_scale` is `ℓ^(1−π)` for a flat other component
/// of level ℓ ([`FlatPrior::level`] raised to the other's exponent), `other_pow` the other
/// component raised to `1 − π`. `Some(None)`: both flat, nothing is kept.
#[must_use]
pub(super) fn flat_pair(
    flat: Option<&FlatPrior>,
    pi: f64,
    own: &Component,
    own_pow: &Component,
    other_scale: Option<f64>,
    other_pow: &Component,
) -> Option<Option<Component>> {
    let own_level = flat.and_then(|f| f.level(own));
    match (own_level, other_scale) {
        (None, None) => None,
        (None, Some(s)) => Some(Some(Component { weight: own_pow.weight * s, ..*own_pow })),
        (Some(level), None) => Some(Some(Component { weight: other_pow.weight * level.powf(pi), ..*other_pow })),
        (Some(_), Some(_)) => Some(None),
    }
}

#[cfg(test)]
mod tests {
    use super::super::{fuse_pair, fuse_pair_reference, FusionConfig, OwnUnmatched, Pairing};
    use super::*;
    use crate::gm::{GmMap, ReducerConfig};
    use nalgebra::Vector2;
    use std::f64::consts::PI;

    /// ρ = 1e-4 m⁻² on 5 m cells: weight ρ b² = 0.0025, covariance β b²/12 I with β = 1.8.
    const RHO: f64 = 1e-4;
    fn grid_cov() -> Matrix2<f64> {
        Matrix2::identity() * (1.8 * 25.0 / 12.0)
    }
    fn flat() -> FlatPrior {
        FlatPrior { cov: grid_cov(), cell_area: 25.0 }
    }
    fn cfg(flat: Option<FlatPrior>) -> FusionConfig {
        FusionConfig {
            gate: 5.0,
            consensus_epsilon: 1e-9,
            reducer: ReducerConfig { prune_threshold: 1e-5, merge_threshold: 2.5, max_components: 10_000 },
            pairing: Pairing::OneToOne,
            own_unmatched: OwnUnmatched::Scaled,
            keep_min_weight: 0.0,
            scope: None,
            import_min_weight: None,
            flat,
        }
    }
    fn cell(x: f64, y: f64) -> Component {
        Component::new(RHO * 25.0, Vector2::new(x, y), grid_cov())
    }
    fn landmark(x: f64, y: f64) -> Component {
        Component::new(1.0, Vector2::new(x, y), Matrix2::identity())
    }
    fn gm(comps: Vec<Component>) -> GmMap {
        GmMap { components: comps, delta: 0.0, viewpoint: None }
    }

    #[test]
    fn level_is_the_weight_per_cell_area_of_flat_components_only() {
        let f = flat();
        assert_eq!(f.level(&cell(2.5, 2.5)), Some(1e-4));
        // a missed cell keeps its covariance: (1 − P_D) of the level
        let missed = Component { weight: 0.0025 * 0.02, ..cell(2.5, 2.5) };
        assert!((f.level(&missed).unwrap() - 2e-6).abs() < 1e-18);
        assert_eq!(f.level(&landmark(2.5, 2.5)), None);
        let nearly = Component { cov: grid_cov() * (1.0 + 1e-15), ..cell(2.5, 2.5) };
        assert_eq!(f.level(&nearly), None);
    }

    /// A landmark w = 1 at (0, 0), P = I, against a neighbour that holds only its flat prior
    /// there, π = ½. Hand-worked: `∫ N(m; 0, I)^½ dm = (2π)^½ / ½ = 5.0133`, so (40) with
    /// Δ = ρ gives weight `5.0133 · 1e-4^½ = 0.050133`, the mean stays at (0, 0) and the
    /// covariance is P/π = 2 I. The Gaussian product with the cell at (2, 1) would have moved
    /// the mean by `(2, 1) · 2/(2 + 7.5) = (0.42, 0.21)`.
    #[test]
    fn a_landmark_against_a_flat_cell_keeps_its_mean_and_takes_the_level() {
        let own = gm(vec![landmark(0.0, 0.0)]);
        let other = gm(vec![cell(2.0, 1.0)]);
        let w = (2.0 * PI).sqrt() / 0.5 * RHO.sqrt();
        for f in [
            fuse_pair(&own, 0.5, &other, &cfg(Some(flat()))),
            fuse_pair_reference(&own, 0.5, &other, &cfg(Some(flat()))),
        ] {
            assert_eq!(f.components.len(), 1);
            let c = f.components[0];
            assert!((c.weight - w).abs() < 1e-12, "{}", c.weight);
            assert_eq!(c.mean, Vector2::new(0.0, 0.0));
            assert!((c.cov - Matrix2::identity() * 2.0).abs().max() < 1e-12);
        }
        // without the flat rule: the product, pulled towards the cell's centre
        let g = fuse_pair(&own, 0.5, &other, &cfg(None));
        assert_eq!(g.components.len(), 1);
        let m = g.components[0].mean;
        assert!((m - Vector2::new(2.0, 1.0) * (2.0 / 9.5)).norm() < 1e-12, "{m}");
    }

    /// The mirror case: the own map holds the flat cell, the neighbour the landmark; π = 0.3, so
    /// the landmark is raised to 0.7: `∫ N^0.7 = (2π)^0.3 / 0.7 = 2.5071`, weight
    /// `2.5071 · (1e-4)^0.3 = 0.15819`, covariance I/0.7.
    #[test]
    fn a_neighbour_landmark_against_an_own_flat_cell_takes_the_own_level() {
        let own = gm(vec![cell(2.0, 1.0)]);
        let other = gm(vec![landmark(0.0, 0.0)]);
        let w = (2.0 * PI).powf(0.3) / 0.7 * RHO.powf(0.3);
        for f in [
            fuse_pair(&own, 0.3, &other, &cfg(Some(flat()))),
            fuse_pair_reference(&own, 0.3, &other, &cfg(Some(flat()))),
        ] {
            assert_eq!(f.components.len(), 1);
            let c = f.components[0];
            assert!((c.weight - w).abs() < 1e-12, "{} vs {w}", c.weight);
            assert_eq!(c.mean, Vector2::new(0.0, 0.0));
            assert!((c.cov - Matrix2::identity() / 0.7).abs().max() < 1e-12);
        }
    }

    /// Identical cells are Remark 4 copies; neighbouring cells that gate each other (5 m apart:
    /// T = 25 / (2 · 3.75 + 2 · 3.75) = 1.67) are both dropped; a landmark matched with a
    /// landmark is still the product.
    #[test]
    fn cells_copy_or_drop_and_landmarks_still_multiply() {
        let own = gm(vec![cell(2.5, 2.5), cell(7.5, 2.5), landmark(50.0, 50.0)]);
        let other = gm(vec![cell(2.5, 2.5), cell(12.5, 2.5), landmark(50.5, 50.0)]);
        for f in [
            fuse_pair(&own, 0.5, &other, &cfg(Some(flat()))),
            fuse_pair_reference(&own, 0.5, &other, &cfg(Some(flat()))),
        ] {
            assert_eq!(f.components.len(), 2, "{:?}", f.components);
            assert_eq!(f.components[0], cell(2.5, 2.5));
            let product = own.components[2].power(0.5).product(&other.components[2].power(0.5)).unwrap();
            assert_eq!(f.components[1], product);
        }
    }

    /// With no flat prior configured, components with the grid's covariance are ordinary ones.
    #[test]
    fn without_a_flat_prior_the_fusion_is_unchanged() {
        let own = gm(vec![landmark(0.0, 0.0), cell(7.5, 2.5)]);
        let other = gm(vec![cell(2.0, 1.0), cell(12.5, 2.5)]);
        let a = fuse_pair(&own, 0.5, &other, &cfg(None));
        let b = fuse_pair_reference(&own, 0.5, &other, &cfg(None));
        assert_eq!(a, b);
        let product =
            |k: usize, n: usize| own.components[k].power(0.5).product(&other.components[n].power(0.5)).unwrap();
        assert_eq!(a.components, vec![product(0, 0), product(1, 1)]);
    }
}
