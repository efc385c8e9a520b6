//! A flat prior represented by Gaussian components (DMV-PHD-SLAM-V1's grid,
//! [`crate::baselines::v1`]), and what the fusion (39)-(47) does with such components.
//!
//! Each grid component stands for the flat density of its cell, not for a landmark: the sum of
//! the grid is nearly constant, `ρ`, while any one component is a bump of width `√(β b²/12)`.
//! The product (47) of a landmark with the one grid component it is paired with moves the
//! landmark towards that bin's centre (by `d P/(P + P_grid)` for an offset `d`: up to ~0.3 m per
//! fusion with paper-sim's 5 m bins and a landmark of 0.3 m², again at every step the link
//! persists) and scales its weight by how far off-centre it happens to lie. Fused against the
//! density the grid stands for, the geometric mean (35) of a component `w N(m; μ, P)` with the
//! constant `ℓ` is `[w N]^π ℓ^(1−π)`, which is (40) with Δ = ℓ: the powered component, unmoved,
//! scaled by `ℓ^(1−π)`. That is what a landmark left unmatched gives here when it is gated with
//! a flat component of the other map ([`FlatSides`]). Flat components are never multiplied: they
//! are Remark 4 copies (identical cells: neither vehicle has looked) or unmatched. An unmatched
//! cell meets the other map where it holds no component (the other vehicle has looked there;
//! its landmarks come across by the rule above), whose density is its Δ or, for V1 (Δ = 0), the
//! floor its pruning leaves, `T_P / b²` ([`FlatPrior::floor`]): two flat densities, whose
//! geometric mean is again a flat cell ([`FlatPrior::fused_cell`]). With a floor of 0 the cell
//! is dropped, as plain (40)-(41) with Δ = 0 drop it.
//!
//! A first version paired landmarks with flat cells in the one-to-one selection of (47), so a
//! cell served one landmark and a cell taken by a Remark 4 copy served none (the landmark then
//! met V1's Δ = 0 and was dropped). Measured (paper-sim, `dmvslam run --algorithm
//! dmv-phd-slam-v1 -L 1 --trials 4`): V1's localization error was 27.19 m (42.5, 30.7, 33.9,
//! 1.7 m by trial) with Gaussian products, 15.13 m (6.4, 45.0, 2.6, 6.6) with that first
//! version, and is 5.22 m (8.4, 4.4, 2.0, 6.1) with flat partners outside the selection, against
//! 1.85 m at L = 0; [`crate::baselines::v1`] has the rest.

use super::GatedPair;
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
    /// The density \[m⁻²\] of a map where it holds no component, taken as the Δ of (40)-(41)
    /// when the map's own Δ is lower ([`Self::fusion_delta`]): V1's `T_P / b²`, the densest
    /// cell the pruning can have removed. 0 keeps V1's Δ = 0.
    pub floor: f64,
}

impl FlatPrior {
    /// The flat density that `c` stands for, if it is a flat component.
    #[must_use]
    pub fn level(&self, c: &Component) -> Option<f64> {
        (c.cov == self.cov).then(|| c.weight / self.cell_area)
    }

    /// The Δ of (40)-(41) for a map whose Δ is `delta`: at least [`Self::floor`].
    #[must_use]
    pub fn fusion_delta(&self, delta: f64) -> f64 {
        delta.max(self.floor)
    }

    /// (40)-(41) for a flat component `c` of level ℓ that meets nothing but the other map's
    /// density `delta` (at least [`Self::floor`], [`Self::fusion_delta`]): both sides are flat
    /// there, so the geometric mean (35) of the affine forms is exact, `(ℓ + Δ)^π Δ^(1−π) − Δ`
    /// with `π = exponent`, computed as `Δ · expm1(π · ln1p(ℓ/Δ))`. The result is a flat
    /// component again: same mean and covariance, weight `level · b²`. For ℓ ≫ Δ it is
    /// `ℓ^π Δ^(1−π)`, (40) taken point by point, for ℓ ≪ Δ it is `π ℓ` (the linear limit of
    /// [`super::unmatched`]), so a cell fused again and again against the floor decays to 0 and
    /// is pruned. Δ = 0 gives 0: the cell is removed. `None` if `c` is not flat.
    #[must_use]
    pub fn fused_cell(&self, c: &Component, exponent: f64, delta: f64) -> Option<Component> {
        let level = self.level(c)?;
        let fused = if delta > 0.0 { delta * (exponent * (level / delta).ln_1p()).exp_m1() } else { 0.0 };
        Some(Component { weight: fused * self.cell_area, ..*c })
    }

    /// `ℓ^exponent` for each component of level ℓ ([`Self::level`]), `None` for the others: the
    /// factor a landmark fused against that component takes, (40)-(41) with Δ = ℓ.
    #[must_use]
    pub(super) fn scales(&self, comps: &[Component], exponent: f64) -> Vec<Option<f64>> {
        comps.iter().map(|c| self.level(c).map(|l| l.powf(exponent))).collect()
    }
}

/// The flat components of the two maps of one pairwise fusion, and the flat partner each
/// landmark takes its level from. Flat components take no part in the products (47) (they are
/// blocked from the pair selection) and are consumed by nothing but Remark 4: a landmark that
/// ends unmatched takes as its Δ the level of the nearest flat component of the other map it is
/// gated with (by (45), first in (k, n) order on ties), copied or not, since the other map's
/// density there is that level whether or not the cell also meets a cell of this map.
#[derive(Clone, Debug)]
pub(super) struct FlatSides<'a> {
    /// Remark 4 copies and flat components of the own map: not selectable for (47).
    pub(super) own_blocked: Vec<bool>,
    /// The same for the other map.
    pub(super) other_blocked: Vec<bool>,
    own_level: Vec<Option<f64>>,
    other_scale: &'a [Option<f64>],
    own_partner: Vec<Option<usize>>,
    other_partner: Vec<Option<usize>>,
}

impl<'a> FlatSides<'a> {
    /// `other_scale` is `ℓ^(1−π)` for each flat other component (`None` for the others), `pairs`
    /// every gated pair in (k, n) order, `own_copied` / `other_copied` the Remark 4 copies.
    #[must_use]
    pub(super) fn new(
        flat: &FlatPrior,
        own: &[Component],
        other_scale: &'a [Option<f64>],
        pairs: &[GatedPair],
        own_copied: &[bool],
        other_copied: &[bool],
    ) -> Self {
        let own_level: Vec<Option<f64>> = own.iter().map(|c| flat.level(c)).collect();
        let own_blocked = own_level.iter().zip(own_copied).map(|(l, &c)| c || l.is_some()).collect();
        let other_blocked = other_scale.iter().zip(other_copied).map(|(s, &c)| c || s.is_some()).collect();
        let mut own_partner: Vec<Option<(usize, f64)>> = vec![None; own.len()];
        let mut other_partner: Vec<Option<(usize, f64)>> = vec![None; other_scale.len()];
        let closer = |best: &Option<(usize, f64)>, t: f64| best.is_none_or(|(_, b)| t < b);
        for p in pairs {
            match (own_level[p.k].is_some(), other_scale[p.n].is_some()) {
                (false, true) if closer(&own_partner[p.k], p.t) => own_partner[p.k] = Some((p.n, p.t)),
                (true, false) if closer(&other_partner[p.n], p.t) => other_partner[p.n] = Some((p.k, p.t)),
                _ => {}
            }
        }
        Self {
            own_blocked,
            other_blocked,
            own_level,
            other_scale,
            own_partner: own_partner.into_iter().map(|p| p.map(|(n, _)| n)).collect(),
            other_partner: other_partner.into_iter().map(|p| p.map(|(k, _)| k)).collect(),
        }
    }

    /// For own landmark `k` with a flat partner n: `ℓ_n^(1−π)`, the factor of (40) with Δ = ℓ_n.
    #[must_use]
    pub(super) fn own_scale(&self, k: usize) -> Option<f64> {
        self.own_partner[k].and_then(|n| self.other_scale[n])
    }

    /// For other landmark `n` with a flat partner k: `ℓ_k` (the caller raises it to π, (41)).
    #[must_use]
    pub(super) fn other_level(&self, n: usize) -> Option<f64> {
        self.other_partner[n].and_then(|k| self.own_level[k])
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
        FlatPrior { cov: grid_cov(), cell_area: 25.0, floor: 0.0 }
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
    /// `fuse_pair` and `fuse_pair_reference` with the flat prior: every case is checked on both.
    fn with_flat_prior(own: &GmMap, pi: f64, other: &GmMap) -> [GmMap; 2] {
        with(flat(), own, pi, other)
    }
    /// [`with_flat_prior`] for the flat prior `f`.
    fn with(f: FlatPrior, own: &GmMap, pi: f64, other: &GmMap) -> [GmMap; 2] {
        let c = cfg(Some(f));
        [fuse_pair(own, pi, other, &c), fuse_pair_reference(own, pi, other, &c)]
    }
    /// The components the fusion kept with a positive weight (those at weight 0, (40)-(41) with
    /// Δ = 0, are left to the reducer's pruning).
    fn positive(m: &GmMap) -> Vec<Component> {
        m.components.iter().filter(|c| c.weight > 0.0).copied().collect()
    }
    /// The fused map keeps exactly one component of positive weight: the landmark at (0, 0), not
    /// moved, of weight `w` and covariance `cov` (both to 1e-12).
    fn assert_one_unmoved_landmark(f: &GmMap, w: f64, cov: Matrix2<f64>) {
        let kept = positive(f);
        assert_eq!(kept.len(), 1, "{kept:?}");
        let c = kept[0];
        assert!((c.weight - w).abs() < 1e-12, "{} vs {w}", c.weight);
        assert_eq!(c.mean, Vector2::new(0.0, 0.0));
        assert!((c.cov - cov).abs().max() < 1e-12, "{}", c.cov);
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

    /// The floor `T_P / b²` = 1e-5 / 25 = 4e-7 m⁻² of the configuration above.
    const FLOOR: f64 = 4e-7;
    fn floored() -> FlatPrior {
        FlatPrior { floor: FLOOR, ..flat() }
    }

    /// A cell at ρ = 1e-4 meets the floor Δ = 4e-7: `(ρ + Δ)^π Δ^(1−π) − Δ`, times b² = 25.
    /// Hand-worked: π = ½ gives `Δ (√(1 + ρ/Δ) − 1) b²` = 4e-7 · (√251 − 1) · 25 = 1.484298e-4;
    /// π = 0.9375 (paper-sim's ε rule) 1.767027e-3, 0.707 of the cell. The cell keeps its mean
    /// and covariance (it is still flat); Δ = 0 removes it; a landmark is not a cell.
    #[test]
    fn a_cell_against_the_floor_is_the_geometric_mean_of_two_flat_densities() {
        let f = floored();
        let c = cell(7.5, 2.5);
        for (pi, w) in
            [(0.5, 1.484_297_951_775_486e-4), (0.9375, 1.767_027_357_615_049e-3), (0.3, 4.246_891_897_356_06e-5)]
        {
            let fused = f.fused_cell(&c, pi, FLOOR).unwrap();
            assert!((fused.weight - w).abs() < 1e-15, "π = {pi}: {}", fused.weight);
            assert_eq!((fused.mean, fused.cov), (c.mean, c.cov));
            assert!(f.level(&fused).is_some());
        }
        assert_eq!(f.fused_cell(&c, 0.5, 0.0).unwrap().weight, 0.0);
        assert_eq!(f.fused_cell(&landmark(0.0, 0.0), 0.5, FLOOR), None);
        assert_eq!(f.fusion_delta(0.0), FLOOR);
        assert_eq!(f.fusion_delta(1e-3), 1e-3);
    }

    /// Fused again and again against the floor, a cell's level falls at every fusion, and by π
    /// per fusion once it is well below Δ (the linear limit `π ℓ` for ℓ ≪ Δ, to 1e-3 relative
    /// at ℓ = 1e-3 Δ), so it drops below T_P and is pruned: a cell at ρ = 1e-4 after 3
    /// fusions with π = ½ (1.484e-4, 2.980e-5, 9.951e-6) and after 33 with π = 0.9375.
    #[test]
    fn a_cell_fused_against_the_floor_again_and_again_decays_to_zero() {
        let f = floored();
        let tiny = Component { weight: 1e-3 * FLOOR * 25.0, ..cell(2.5, 2.5) };
        let once = f.fused_cell(&tiny, 0.5, FLOOR).unwrap();
        assert!((once.weight / tiny.weight - 0.5).abs() < 1e-3 * 0.5, "{}", once.weight / tiny.weight);
        for (pi, expected) in [(0.5, 3), (0.9375, 33)] {
            let mut c = cell(2.5, 2.5);
            let mut fusions = 0;
            while c.weight >= 1e-5 {
                let next = f.fused_cell(&c, pi, FLOOR).unwrap();
                assert!(next.weight < c.weight);
                c = next;
                fusions += 1;
            }
            assert_eq!(fusions, expected, "π = {pi}");
        }
    }

    /// Through the fusion: a lone cell of either map where the other holds nothing is the cell
    /// against the floor, (40) with the own exponent π for an own cell and (41) with 1 − π for
    /// the neighbour's; a landmark there takes the floor as its Δ, (40) `[N]^π Δ^(1−π)`:
    /// `(2π)^½ / ½ · 4e-7^½` = 3.170700e-3 for w = 1, P = I, π = ½.
    #[test]
    fn lone_components_meet_the_floor_in_the_fusion() {
        let (lone, empty) = (gm(vec![cell(2.5, 2.5)]), gm(vec![]));
        for pi in [0.3, 0.5] {
            let own = with(floored(), &lone, pi, &empty);
            let other = with(floored(), &empty, pi, &lone);
            for (fused, exponent) in [(own, pi), (other, 1.0 - pi)] {
                let expected = floored().fused_cell(&cell(2.5, 2.5), exponent, FLOOR).unwrap();
                for f in fused {
                    assert_eq!(f.components, vec![expected]);
                }
            }
        }
        let w = (2.0 * PI).sqrt() / 0.5 * FLOOR.sqrt();
        for m in with(floored(), &gm(vec![landmark(0.0, 0.0)]), 0.5, &empty) {
            assert_one_unmoved_landmark(&m, w, Matrix2::identity() * 2.0);
        }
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
        for f in with_flat_prior(&own, 0.5, &other) {
            assert_one_unmoved_landmark(&f, w, Matrix2::identity() * 2.0);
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
        for f in with_flat_prior(&own, 0.3, &other) {
            assert_one_unmoved_landmark(&f, w, Matrix2::identity() / 0.7);
        }
    }

    /// Identical cells are Remark 4 copies; neighbouring cells that gate each other (5 m apart:
    /// T = 25 / (2 · 3.75 + 2 · 3.75) = 1.67) are never multiplied and end unmatched, at weight 0;
    /// a landmark matched with a landmark is still the product.
    #[test]
    fn cells_copy_or_drop_and_landmarks_still_multiply() {
        let own = gm(vec![cell(2.5, 2.5), cell(7.5, 2.5), landmark(50.0, 50.0)]);
        let other = gm(vec![cell(2.5, 2.5), cell(12.5, 2.5), landmark(50.5, 50.0)]);
        for f in with_flat_prior(&own, 0.5, &other) {
            let kept = positive(&f);
            assert_eq!(kept.len(), 2, "{:?}", f.components);
            assert_eq!(kept[0], cell(2.5, 2.5));
            let product = own.components[2].power(0.5).product(&other.components[2].power(0.5)).unwrap();
            assert_eq!(kept[1], product);
            assert_eq!(f.components.len(), 4, "the two lone cells are there at weight 0 (Δ = 0), for the reducer");
        }
    }

    /// A cell that is a Remark 4 copy still gives its level: both maps hold the untouched cell at
    /// (2.5, 2.5), the neighbour also a landmark at (3, 3) (gated with it: T = 0.5 / 9.5). The
    /// cell is copied, and the landmark comes across as `[N]^½ · ρ^½` = 0.050133 at its own mean.
    /// (Paired one to one with cells, it found its only cell taken by the copy and met Δ = 0.)
    #[test]
    fn a_cell_copied_by_remark4_still_gives_its_level() {
        let own = gm(vec![cell(2.5, 2.5)]);
        let other = gm(vec![cell(2.5, 2.5), landmark(3.0, 3.0)]);
        let w = (2.0 * PI).sqrt() / 0.5 * RHO.sqrt();
        for f in with_flat_prior(&own, 0.5, &other) {
            let kept = positive(&f);
            assert_eq!(kept.len(), 2, "{kept:?}");
            assert_eq!(kept[0], cell(2.5, 2.5));
            assert_eq!(kept[1].mean, Vector2::new(3.0, 3.0));
            assert!((kept[1].weight - w).abs() < 1e-12, "{}", kept[1].weight);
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
