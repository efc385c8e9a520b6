//! Tests of the pairwise fusion and the neighbourhood chain: hand-worked values and identities.

use super::*;
use crate::gaussian::is_valid_cov;
use nalgebra::{Matrix2, Vector2};
use proptest::prelude::*;
use std::f64::consts::PI;

const REDUCER: ReducerConfig = ReducerConfig { prune_threshold: 1e-5, merge_threshold: 2.5, max_components: 10_000 };
const CFG: FusionConfig = FusionConfig {
    gate: 5.0,
    consensus_epsilon: 1e-9,
    reducer: REDUCER,
    pairing: Pairing::AllGated,
    own_unmatched: OwnUnmatched::Scaled,
    keep_min_weight: 0.0,
    scope: None,
    import_min_weight: None,
    flat: None,
};
/// Remark 4 off, to exercise the products themselves.
const NO_R4: FusionConfig = FusionConfig { consensus_epsilon: -1.0, ..CFG };

fn comp(w: f64, x: f64, y: f64, cov: Matrix2<f64>) -> Component {
    Component::new(w, Vector2::new(x, y), cov)
}

fn map(delta: f64, comps: Vec<Component>) -> GmMap {
    GmMap { components: comps, delta, viewpoint: None }
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs())
}

/// Component-wise comparison: weights and covariances to `rel` relative, means to `rel`
/// relative to `1 + |μ|`.
fn assert_maps_close(a: &GmMap, b: &GmMap, rel: f64) {
    assert_eq!(a.len(), b.len(), "{a:?} vs {b:?}");
    assert_eq!(a.delta, b.delta);
    for (x, y) in a.components.iter().zip(&b.components) {
        assert!(close(x.weight, y.weight, rel), "weight {} vs {}", x.weight, y.weight);
        assert!((x.mean - y.mean).norm() <= rel * (1.0 + y.mean.norm()), "{x:?} vs {y:?}");
        assert!((x.cov - y.cov).norm() <= rel * y.cov.norm(), "{x:?} vs {y:?}");
    }
}

#[test]
fn one_matched_pair_hand_value() {
    // own 2 N(0, I), other 3 N(e1, I), π = ½. Powered: each N(·, 2I), and the product of
    // the square roots is √6 × the Bhattacharyya coefficient of N(0, I), N(e1, I):
    // √6 exp(−|d|²/8) = √6 e^{−1/8}, at the midpoint, with cov (½I⁻¹ + ½I⁻¹)⁻¹ = I.
    // Gate: T = |d|²/(2 + 2) = ¼ ≤ 5.
    let own = map(1e-4, vec![comp(2.0, 0.0, 0.0, Matrix2::identity())]);
    let other = map(1e-4, vec![comp(3.0, 1.0, 0.0, Matrix2::identity())]);
    let f = fuse_pair(&own, 0.5, &other, &CFG);
    assert_eq!(f.len(), 1);
    assert_eq!(f.delta, 1e-4);
    let c = f.components[0];
    assert!(close(c.weight, 6f64.sqrt() * (-0.125f64).exp(), 1e-13), "{}", c.weight);
    assert!((c.mean - Vector2::new(0.5, 0.0)).norm() < 1e-14);
    assert!((c.cov - Matrix2::identity()).norm() < 1e-14);
}

#[test]
fn unmatched_components_take_the_delta_factors() {
    // Far apart (T = 100²/(4 + 4/3) ≫ 5): (40) and (41) with π = ¼, Δ = 10⁻³.
    // [α N(μ, P)]^π = α^π κ(π, P) N(μ, P/π), κ(π, I) = (2π)^(1−π) / π in 2-D.
    let (pi, delta) = (0.25, 1e-3);
    let own = map(delta, vec![comp(2.0, 0.0, 0.0, Matrix2::identity())]);
    let other = map(delta, vec![comp(3.0, 100.0, 0.0, Matrix2::identity())]);
    let f = fuse_pair(&own, pi, &other, &CFG);
    assert_eq!(f.len(), 2);
    let (a, b) = (f.components[0], f.components[1]);
    let wa = 2f64.powf(0.25) * (2.0 * PI).powf(0.75) / 0.25 * delta.powf(0.75);
    let wb = 3f64.powf(0.75) * (2.0 * PI).powf(0.25) / 0.75 * delta.powf(0.25);
    assert!(close(a.weight, wa, 1e-13), "{} vs {wa}", a.weight);
    assert!(close(b.weight, wb, 1e-13), "{} vs {wb}", b.weight);
    assert_eq!(a.mean, Vector2::new(0.0, 0.0));
    assert_eq!(b.mean, Vector2::new(100.0, 0.0));
    assert!((a.cov - Matrix2::identity() * 4.0).norm() < 1e-14);
    assert!((b.cov - Matrix2::identity() / 0.75).norm() < 1e-14);
}

#[test]
fn gate_edge_is_inclusive() {
    // π = ½, P = I on both sides: powered covs 2I, S = 4I; d = (4, 0) → T = 16/4 = 4 exactly.
    let cfg = FusionConfig { gate: 4.0, ..CFG };
    let own = map(1e-4, vec![comp(1.0, 0.0, 0.0, Matrix2::identity())]);
    let at = map(1e-4, vec![comp(1.0, 4.0, 0.0, Matrix2::identity())]);
    assert_eq!(fuse_pair(&own, 0.5, &at, &cfg).len(), 1, "T = T_ω is matched");
    let beyond = map(1e-4, vec![comp(1.0, 4.0 + 1e-9, 0.0, Matrix2::identity())]);
    assert_eq!(fuse_pair(&own, 0.5, &beyond, &cfg).len(), 2, "T > T_ω is unmatched");
    // The gate is on the *powered* covariances: with π = 0.1 the powered covs are 10I and
    // I/0.9, S = (10 + 10/9) I, so d = 4 gives T = 16/11.1 < 4 and matches.
    assert_eq!(fuse_pair(&own, 0.1, &beyond, &cfg).len(), 1);
}

#[test]
fn remark4_copies_and_consumes() {
    let i = Matrix2::identity();
    let a = comp(2.0, 0.0, 0.0, i);
    let b = comp(3.0, 1e-6, 0.0, i); // T = 10⁻¹²/4 ≤ ε = 10⁻⁹: consensus with a
    let c = comp(0.5, 1.0, 0.0, i * 2.0); // gated with a only (T = 1/6), but a is consumed
    let d = comp(0.7, 0.0, 50.0, i); // own, matched with e (T = 1/4)
    let e = comp(0.9, 1.0, 50.0, i);
    let delta = 1e-4;
    let own = map(delta, vec![a, d]);
    let other = map(delta, vec![b, c, e]);
    let f = fuse_pair(&own, 0.5, &other, &CFG);
    // pairs in (k, n) order: (0, 0) copy of a, (1, 2) fused d·e; then unmatched other c.
    assert_eq!(f.len(), 3, "{f:?}");
    assert_eq!(f.components[0], a, "copied unchanged, not powered");
    let de = d.power(0.5).product(&e.power(0.5)).unwrap();
    assert_eq!(f.components[1], de);
    let cp = c.power(0.5);
    assert_eq!(f.components[2], Component { weight: cp.weight * delta.powf(0.5), ..cp });

    // Two own components in consensus with the same single other component: the first (by
    // index) takes it; the second's only gated partner is consumed, so it is unmatched.
    let a2 = comp(1.0, 2e-6, 0.0, i);
    let f = fuse_pair(&map(delta, vec![a, a2]), 0.5, &map(delta, vec![b]), &CFG);
    assert_eq!(f.len(), 2);
    assert_eq!(f.components[0], a);
    let p = a2.power(0.5);
    assert_eq!(f.components[1], Component { weight: p.weight * delta.powf(0.5), ..p });

    // b, consumed by its consensus with a, does not fuse with g either, although they are
    // gated (T = ½²/4): g has no other partner, so it is unmatched.
    let g = comp(1.0, 0.5, 0.0, i);
    let f = fuse_pair(&map(delta, vec![a, g]), 0.5, &map(delta, vec![b]), &CFG);
    let p = g.power(0.5);
    assert_eq!(f.components, vec![a, Component { weight: p.weight * delta.powf(0.5), ..p }]);

    // With Remark 4 disabled, a and b are fused instead.
    let f = fuse_pair(&map(delta, vec![a]), 0.5, &map(delta, vec![b]), &NO_R4);
    assert_eq!(f.components, vec![a.power(0.5).product(&b.power(0.5)).unwrap()]);
}

#[test]
fn exponent_edge_cases_are_exact() {
    let own = map(1e-4, vec![comp(2.0, 0.0, 0.0, Matrix2::identity())]);
    let other = map(1e-4, vec![comp(3.0, 1.0, 0.0, Matrix2::identity())]);
    assert_eq!(fuse_pair(&own, 1.0, &other, &CFG), own);
    assert_eq!(fuse_pair(&own, 0.0, &other, &CFG), other);
    assert_eq!(fuse_pair(&map(1e-4, vec![]), 0.5, &map(1e-4, vec![]), &CFG), map(1e-4, vec![]));
}

/// The map with its components sorted by mean (x, then y), for order-free comparisons.
fn by_mean(m: &GmMap) -> GmMap {
    let mut c = m.components.clone();
    c.sort_by(|a, b| a.mean.x.total_cmp(&b.mean.x).then(a.mean.y.total_cmp(&b.mean.y)));
    GmMap { components: c, delta: m.delta, viewpoint: None }
}

fn arb_cov() -> impl Strategy<Value = Matrix2<f64>> {
    (0.1..3.0f64, 0.1..3.0f64, -0.99..0.99f64)
        .prop_map(|(a, c, rho)| Matrix2::new(a, rho * (a * c).sqrt(), rho * (a * c).sqrt(), c))
}

/// Components on a coarse grid (some coincident) so that gates, Remark 4 and misses all occur.
fn arb_map(max: usize) -> impl Strategy<Value = GmMap> {
    prop::collection::vec((0.01..3.0f64, -6i32..6, -3i32..3, 0.0..1.0f64, arb_cov()), 0..max).prop_map(|v| {
        let comps = v
            .into_iter()
            .map(|(w, gx, gy, jitter, cov)| {
                // half the time exactly on the grid point (Remark 4 pairs), else jittered
                let j = if jitter < 0.5 { 0.0 } else { jitter };
                comp(w, 1.5 * gx as f64 + j, 1.5 * gy as f64, cov)
            })
            .collect();
        map(1e-4, comps)
    })
}

/// The flat prior of the property tests ([`FlatPrior`]).
fn flat_prior() -> FlatPrior {
    FlatPrior { cov: Matrix2::identity() * 1.2, cell_area: 2.25, floor: 0.0 }
}

/// The property tests' choices of flat prior: none, or [`flat_prior`] with a floor of 0 or with
/// one above the test maps' Δ = 1e-4, so that it is the Δ of (40)-(41).
fn arb_flat() -> impl Strategy<Value = Option<FlatPrior>> {
    prop::sample::select(vec![None, Some(0.0), Some(1e-3)])
        .prop_map(|f| f.map(|floor| FlatPrior { floor, ..flat_prior() }))
}

/// `m` with every third component turned into a flat one (the flat prior's covariance).
fn flatten(m: &GmMap) -> GmMap {
    let components = m
        .components
        .iter()
        .enumerate()
        .map(|(k, c)| if k % 3 == 0 { Component { cov: flat_prior().cov, ..*c } } else { *c })
        .collect();
    GmMap { components, ..*m }
}

/// Well-separated components (50 apart, powered covariances ≤ 60 each): no cross gating.
fn arb_separated_map() -> impl Strategy<Value = GmMap> {
    prop::collection::vec((0.01..5.0f64, -5.0..5.0f64, arb_cov()), 1..20).prop_map(|v| {
        let comps = v
            .into_iter()
            .enumerate()
            .map(|(i, (w, y, cov))| comp(w, 50.0 * (i % 5) as f64, 50.0 * (i / 5) as f64 + y, cov))
            .collect();
        map(1e-4, comps)
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1024))]
    /// The x-windowed gate gives exactly (bit for bit) the result of the full double loop, with
    /// and without flat components (and a floor).
    #[test]
    fn windowed_equals_quadratic(own in arb_map(30), other in arb_map(30), pi in 0.05..0.95f64,
                                 gate in 0.5..12.0f64, eps in prop::sample::select(vec![-1.0, 1e-9, 0.3]),
                                 pairing in prop::sample::select(vec![Pairing::AllGated, Pairing::OneToOne]),
                                 flat in arb_flat()) {
        let cfg = FusionConfig { gate, consensus_epsilon: eps, pairing, flat, ..CFG };
        let (own, other) = if flat.is_some() { (flatten(&own), flatten(&other)) } else { (own, other) };
        prop_assert_eq!(fuse_pair(&own, pi, &other, &cfg), fuse_pair_reference(&own, pi, &other, &cfg));
    }

    /// fuse(a, a) = a: with Remark 4 on, exactly (every component is its own consensus
    /// partner); with it off, for well-separated components the product of the π and 1 − π
    /// powers, within 1e-9 relative (weights, covariances; means relative to 1 + |μ|).
    #[test]
    fn fusing_a_map_with_itself_is_the_identity(a in arb_map(30), s in arb_separated_map(),
                                                pi in 0.05..0.95f64) {
        prop_assert_eq!(fuse_pair(&a, pi, &a, &CFG), a.clone());
        let f = fuse_pair(&s, pi, &s, &NO_R4);
        assert_maps_close(&f, &s, 1e-9);
        for c in &f.components { prop_assert!(is_valid_cov(&c.cov)); }
    }

    /// A one-neighbour chain is `fuse_pair` followed by the reducer, bit for bit (dyadic
    /// weights, so that `π + (1 − π) = 1` exactly and the chain's exponents are π and 1 − π).
    #[test]
    fn one_neighbour_chain_is_fuse_pair_then_reduce(own in arb_map(30), other in arb_map(30),
                                                    pi in prop::sample::select(vec![0.125, 0.25, 0.5, 0.75, 0.875]),
                                                    eps in prop::sample::select(vec![-1.0, 1e-9, 0.3])) {
        let cfg = FusionConfig { consensus_epsilon: eps, ..CFG };
        let mut expect = fuse_pair(&own, pi, &other, &cfg);
        expect.reduce(&cfg.reducer);
        prop_assert_eq!(Neighbourhood::new(pi, &[(1.0 - pi, &other)], cfg).fuse(&own), expect);
    }

    /// A neighbourhood whose maps all equal `own` returns `own`, for any weights: exactly
    /// with Remark 4, within 1e-9 relative without.
    #[test]
    fn neighbourhood_of_equal_maps_is_the_identity(s in arb_separated_map(),
                                                   w in prop::collection::vec(0.05..1.0f64, 2..5)) {
        let total: f64 = w.iter().sum();
        let own_w = w[0] / total;
        let nb: Vec<(f64, &GmMap)> = w[1..].iter().map(|&x| (x / total, &s)).collect();
        // The reducer reorders by weight; reducing a separated map again changes nothing.
        let mut expect = s.clone();
        expect.reduce(&CFG.reducer);
        let f = Neighbourhood::new(own_w, &nb, CFG).fuse(&s);
        prop_assert_eq!(&f, &expect);
        let f = Neighbourhood::new(own_w, &nb, NO_R4).fuse(&s);
        assert_maps_close(&by_mean(&f), &by_mean(&s), 1e-9);
    }
}

#[test]
fn neighbourhood_is_shareable_across_threads() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<Neighbourhood>();
}

#[test]
fn no_neighbours_returns_own() {
    let own = map(1e-4, vec![comp(2.0, 0.0, 0.0, Matrix2::identity())]);
    let n = Neighbourhood::new(1.0, &[], CFG);
    assert!(n.is_empty());
    assert_eq!(n.fuse(&own), own);
    // zero-weight neighbours are skipped
    let other = map(1e-4, vec![comp(3.0, 1.0, 0.0, Matrix2::identity())]);
    let n = Neighbourhood::new(1.0, &[(0.0, &other)], CFG);
    assert_eq!(n.len(), 0);
    assert_eq!(n.fuse(&own), own);
}

/// Single components at one location μ: the chain is exact (powers and products of single
/// Gaussians are closed form, and every pair is gated with T = 0). Writing
/// `α_s N(m; μ, P_s) = exp(c_s − ½ (m−μ)ᵀ P_s⁻¹ (m−μ))` with `c_s = ln α_s − ½ ln det(2πP_s)`,
/// the product `Π_s [α_s N(m; μ, P_s)]^{π_s}` is `exp(Σ π_s c_s − ½ (m−μ)ᵀ Q⁻¹ (m−μ))`
/// with `Q⁻¹ = Σ π_s P_s⁻¹`, i.e. the component
/// `w N(m; μ, Q)` with `w = Π_s α_s^{π_s} · det(2πQ)^½ / Π_s det(2πP_s)^{π_s/2}`.
/// The κ factors of the powers and the normalisers of the products collapse to that ratio;
/// for equal covariances it is 1 and `w = Π α_s^{π_s}`.
fn single_location_kla(comps: &[(f64, Component)]) -> (f64, Matrix2<f64>) {
    let info: Matrix2<f64> = comps.iter().map(|(p, c)| c.cov.try_inverse().unwrap() * *p).sum();
    let q = info.try_inverse().unwrap();
    let det2pi = |m: &Matrix2<f64>| 4.0 * PI * PI * m.determinant();
    let log_w: f64 =
        comps.iter().map(|(p, c)| p * (c.weight.ln() - 0.5 * det2pi(&c.cov).ln())).sum::<f64>() + 0.5 * det2pi(&q).ln();
    (log_w.exp(), q)
}

#[test]
fn chain_exponents_single_location() {
    let mu = (3.0, -2.0);
    let weights = [0.4, 0.25, 0.2, 0.15];
    let alphas = [0.9, 2.5, 0.3, 1.7];
    for covs in [
        [Matrix2::identity(); 4],
        [
            Matrix2::new(1.0, 0.2, 0.2, 0.5),
            Matrix2::new(2.0, -0.3, -0.3, 1.0),
            Matrix2::new(0.7, 0.0, 0.0, 1.4),
            Matrix2::new(3.0, 1.0, 1.0, 2.0),
        ],
    ] {
        let maps: Vec<GmMap> = (0..4).map(|s| map(1e-4, vec![comp(alphas[s], mu.0, mu.1, covs[s])])).collect();
        let nb: Vec<(f64, &GmMap)> = (1..4).map(|s| (weights[s], &maps[s])).collect();
        // Remark 4 off: T = 0 here, which would otherwise copy the own component.
        let f = Neighbourhood::new(weights[0], &nb, NO_R4).fuse(&maps[0]);
        assert_eq!(f.len(), 1);
        let c = f.components[0];
        let all: Vec<(f64, Component)> = (0..4).map(|s| (weights[s], maps[s].components[0])).collect();
        let (w, q) = single_location_kla(&all);
        assert!(close(c.weight, w, 1e-12), "{} vs {w}", c.weight);
        assert!((c.mean - Vector2::new(mu.0, mu.1)).norm() < 1e-12);
        assert!((c.cov - q).norm() < 1e-12 * q.norm());
        if covs[0] == covs[1] {
            let prod: f64 = (0..4).map(|s| alphas[s].powf(weights[s])).product();
            assert!(close(c.weight, prod, 1e-12), "{} vs Π α^π = {prod}", c.weight);
        }
    }
}

#[test]
fn chain_unmatched_components_get_total_exponents() {
    // Components seen by one vehicle only end as [β N]^{π_s} Δ^{1−π_s} ((40)-(41) for the
    // whole neighbourhood): the chain's exponents multiply to π_s for the power and add up
    // to 1 − π_s for Δ (e.g. own: Δ^{(π1/c1)(c1/c2) + π2/c2} = Δ^{1−π_rr}).
    let delta = 1e-3;
    let (p0, p1, p2) = (0.5, 0.3, 0.2);
    let c0 = comp(2.0, 0.0, 0.0, Matrix2::new(1.0, 0.1, 0.1, 2.0));
    let c1 = comp(0.7, 100.0, 0.0, Matrix2::new(0.5, 0.0, 0.0, 0.5));
    let c2 = comp(1.3, 0.0, 100.0, Matrix2::new(1.5, -0.2, -0.2, 1.0));
    let (m0, m1, m2) = (map(delta, vec![c0]), map(delta, vec![c1]), map(delta, vec![c2]));
    let f = Neighbourhood::new(p0, &[(p1, &m1), (p2, &m2)], CFG).fuse(&m0);
    assert_eq!(f.len(), 3);
    for (c, p) in [(c0, p0), (c1, p1), (c2, p2)] {
        let e = c.power(p);
        let got = f.components.iter().find(|x| (x.mean - c.mean).norm() < 1e-9).unwrap();
        assert!(close(got.weight, e.weight * delta.powf(1.0 - p), 1e-12), "{got:?} vs {e:?}");
        assert!((got.cov - e.cov).norm() < 1e-12 * e.cov.norm());
    }
}

#[test]
fn chain_output_is_reduced() {
    // A neighbour with two nearby components and a negligible one: the products are merged
    // into one component and the negligible one is pruned (below T_P after powering).
    let i = Matrix2::identity();
    let own = map(1e-4, vec![comp(1.0, 0.0, 0.0, i)]);
    let n1 = map(1e-4, vec![comp(1.0, 0.2, 0.0, i), comp(1.0, 0.0, 0.2, i), comp(1e-30, 40.0, 0.0, i)]);
    let f = Neighbourhood::new(0.5, &[(0.25, &n1), (0.25, &n1)], CFG).fuse(&own);
    assert_eq!(f.len(), 1, "{f:?}");
    assert!(f.components.iter().all(|c| c.weight >= REDUCER.prune_threshold));
}

/// One-to-one pairing: a landmark held as two components on each side is fused into two
/// products (nearest first), not four, so the fused mass does not double; a light remnant next
/// to a landmark that loses its partner is scaled by Δ^(1−π) like any unmatched component.
#[test]
fn one_to_one_pairing_does_not_inflate() {
    let c = |w: f64, x: f64| Component::new(w, Vector2::new(x, 0.0), Matrix2::identity());
    let own = GmMap { components: vec![c(0.5, 0.0), c(0.5, 0.4)], delta: 1e-4, viewpoint: None };
    let other = GmMap { components: vec![c(0.5, 0.05), c(0.5, 0.45)], delta: 1e-4, viewpoint: None };
    let all = fuse_pair(&own, 0.5, &other, &NO_R4);
    let one = fuse_pair(&own, 0.5, &other, &FusionConfig { pairing: Pairing::OneToOne, ..NO_R4 });
    assert_eq!(all.len(), 4);
    assert_eq!(one.len(), 2);
    // nearest first: (0, 0) at distance 0.05 and (1, 1) at 0.05, not the crossed pairs
    assert!((one.components[0].mean.x - 0.025).abs() < 1e-12);
    assert!((one.components[1].mean.x - 0.425).abs() < 1e-12);
    assert!(one.total_weight() < 0.75 * all.total_weight());
    // a heavy landmark and a light remnant beside it against one neighbour component
    let own = GmMap { components: vec![c(1.0, 0.0), c(0.01, 1.0)], delta: 1e-4, viewpoint: None };
    let other = GmMap { components: vec![c(1.0, 0.1)], delta: 1e-4, viewpoint: None };
    let one = fuse_pair(&own, 0.5, &other, &FusionConfig { pairing: Pairing::OneToOne, ..NO_R4 });
    assert_eq!(one.len(), 2);
    let remnant = one.components[1];
    let expect = c(0.01, 1.0).power(0.5).weight * 1e-4f64.powf(0.5);
    assert!((remnant.weight - expect).abs() < 1e-15);
}

/// `OwnUnmatched::Kept`: an own component with no partner is copied bit for bit, while the
/// matched product and the neighbour's unmatched component (41) are exactly what the paper's
/// (40) variant gives; the windowed fusion and the reference agree.
#[test]
fn kept_own_unmatched_copies_only_the_unmatched_own_components() {
    let i = Matrix2::identity();
    let own = map(1e-4, vec![comp(1.0, 0.0, 0.0, i * 0.2), comp(0.9, 50.0, 0.0, i * 0.1)]);
    let other = map(1e-4, vec![comp(1.0, 0.1, 0.0, i * 0.2), comp(0.8, -60.0, 0.0, i * 0.3)]);
    let kept = FusionConfig { own_unmatched: OwnUnmatched::Kept, ..NO_R4 };
    let a = fuse_pair(&own, 0.5, &other, &NO_R4);
    let b = fuse_pair(&own, 0.5, &other, &kept);
    assert_eq!((a.len(), b.len()), (3, 3));
    // order: products, own unmatched, other unmatched
    assert_eq!(a.components[0], b.components[0]);
    assert_eq!(b.components[1], own.components[1]);
    assert!(a.components[1].weight < 0.05, "(40) scales it by Δ^(1−π): {:?}", a.components[1]);
    assert_eq!(a.components[2], b.components[2]);
    assert_eq!(fuse_pair_reference(&own, 0.5, &other, &kept), b);
}

/// `keep_min_weight`: with `Kept`, an own unmatched component lighter than the threshold
/// follows (40) exactly (as with `Scaled`), a heavier one is copied; the windowed fusion and
/// the reference agree.
#[test]
fn kept_spares_only_components_at_least_as_heavy_as_the_threshold() {
    let i = Matrix2::identity();
    let own = map(1e-4, vec![comp(0.9, 50.0, 0.0, i * 0.1), comp(0.01, 80.0, 0.0, i * 0.5)]);
    let other = map(1e-4, vec![comp(0.8, -60.0, 0.0, i * 0.3)]);
    let scaled = fuse_pair(&own, 0.5, &other, &NO_R4);
    let cfg = FusionConfig { own_unmatched: OwnUnmatched::Kept, keep_min_weight: 0.5, ..NO_R4 };
    let kept = fuse_pair(&own, 0.5, &other, &cfg);
    assert_eq!(kept.len(), 3);
    assert_eq!(kept.components[0], own.components[0]);
    assert_eq!(kept.components[1], scaled.components[1]);
    // by hand: 0.01^½ · κ(½, ½I) · Δ^½, κ = det(2π I)^½ / det(π I)^¼ = 2π / √π = 2√π
    let by_hand = 0.1 * 2.0 * std::f64::consts::PI.sqrt() * 1e-2;
    assert!((kept.components[1].weight - by_hand).abs() < 1e-12, "{:?} vs {by_hand}", kept.components[1]);
    assert_eq!(kept.components[2], scaled.components[2]);
    assert_eq!(fuse_pair_reference(&own, 0.5, &other, &cfg), kept);
}

/// With `Kept`, repeated consensus with a neighbour that has never seen a landmark leaves it at
/// full weight, while (40) drives it towards the fixed point `Δ κ^(1/(1−π))`.
#[test]
fn kept_landmarks_survive_repeated_fusion_with_a_blind_neighbour() {
    let i = Matrix2::identity() * 0.1;
    let own = map(1e-4, vec![comp(1.0, 0.0, 0.0, i)]);
    let blind = map(1e-4, vec![]);
    let mut scaled = own.clone();
    let mut kept = own.clone();
    let kept_cfg = FusionConfig { own_unmatched: OwnUnmatched::Kept, ..CFG };
    for _ in 0..20 {
        scaled = fuse_pair(&scaled, 0.5, &blind, &CFG);
        kept = fuse_pair(&kept, 0.5, &blind, &kept_cfg);
    }
    assert_eq!(kept, own);
    assert!(scaled.total_weight() < 0.01, "{scaled:?}");
}

/// Particle maps drawn from one pool of components (so most are shared bit for bit between
/// maps, some repeated inside a map), each in its own order, plus a few components of its own.
/// Some are instead the previous map cut short and extended, so that consecutive maps share a
/// run at the same positions, as resampled and corrected particle maps do (the shortcut of
/// `Neighbourhood::covered`).
fn arb_particle_maps() -> impl Strategy<Value = Vec<GmMap>> {
    let pick = (prop::collection::vec(0usize..24, 0..24), arb_map(4), any::<bool>());
    (arb_map(24), prop::collection::vec(pick, 1..6)).prop_map(|(pool, picks)| {
        let mut maps: Vec<GmMap> = Vec::new();
        for (idx, extra, derived) in picks {
            let mut comps: Vec<Component> = match maps.last() {
                Some(prev) if derived => prev.components[..idx.len().min(prev.len())].to_vec(),
                _ => idx.iter().filter_map(|&i| pool.components.get(i).copied()).collect(),
            };
            comps.extend(extra.components);
            maps.push(map(1e-4, comps));
        }
        maps
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]
    /// `fuse_many` (per-component work shared between maps) equals `fuse` map by map, bit for
    /// bit, and both equal the chain computed step by step on the whole map: with Remark 4
    /// copies (the neighbours hold some of the pool's components exactly), both pairings, both
    /// fates of own unmatched components, chains of one to three neighbours, scoped, unscoped
    /// and partly scoped, with and without flat components (and a floor).
    #[test]
    fn fuse_many_equals_fuse_map_by_map(maps in arb_particle_maps(), extra in arb_map(12),
                                        shared in prop::collection::vec(0usize..6, 0..12),
                                        weights in prop::collection::vec(0.05..1.0f64, 2..5),
                                        eps in prop::sample::select(vec![-1.0, 1e-9, 0.3]),
                                        pairing in prop::sample::select(vec![Pairing::AllGated, Pairing::OneToOne]),
                                        own_unmatched in prop::sample::select(vec![OwnUnmatched::Scaled, OwnUnmatched::Kept]),
                                        views in prop::option::of(prop::collection::vec((-9.0..9.0f64, -4.0..4.0f64, -PI..PI), 4)),
                                        all_scoped in any::<bool>(), flat in arb_flat()) {
        let (maps, extra) = if flat.is_some() { (maps.iter().map(flatten).collect(), flatten(&extra)) } else { (maps, extra) };
        // Neighbour maps: some components copied from the particle maps (Remark 4 pairs) and
        // some of their own.
        let mut nb_comps: Vec<Component> = extra.components.clone();
        for (j, &i) in shared.iter().enumerate() {
            let m = &maps[i % maps.len()];
            if let Some(c) = m.components.get(j % m.len().max(1)) {
                nb_comps.push(*c);
            }
        }
        // With `views`, the fusion is scoped (Remark 4) to 6 m half discs around the own and the
        // neighbours' viewpoints, so components fall inside and outside; unless `all_scoped`,
        // one neighbour of three sends no viewpoint and is fused whole.
        let pose = |v: &(f64, f64, f64)| Pose::new(v.0, v.1, v.2);
        let mut nb_maps: Vec<GmMap> =
            (0..weights.len() - 1).map(|s| map(1e-4, nb_comps.iter().skip(s).step_by(s + 1).copied().collect())).collect();
        if let Some(v) = &views {
            for (s, m) in nb_maps.iter_mut().enumerate() {
                m.viewpoint = (s != 1 || all_scoped).then(|| pose(&v[s + 1]));
            }
        }
        let total: f64 = weights.iter().sum();
        let nb: Vec<(f64, &GmMap)> = weights[1..].iter().zip(&nb_maps).map(|(&w, m)| (w / total, m)).collect();
        let scope = views.as_ref().map(|_| small_sight());
        let cfg = FusionConfig { consensus_epsilon: eps, pairing, own_unmatched, keep_min_weight: 0.5, scope, flat, ..CFG };
        let n = Neighbourhood::viewed_from(views.as_ref().map(|v| pose(&v[0])), weights[0] / total, &nb, cfg);
        let slices: Vec<&[Component]> = maps.iter().map(|m| &m.components[..]).collect();
        let many = n.fuse_many(&slices, 1e-4);
        let each: Vec<GmMap> = maps.iter().map(|m| n.fuse(m)).collect();
        prop_assert_eq!(&many, &each);
        // and `fuse` (the first split, the in-place chain) is the chain step by step
        let step_by_step: Vec<GmMap> = maps.iter().map(|m| n.fuse_step_by_step(m)).collect();
        prop_assert_eq!(&each, &step_by_step);
        // With a tail (the imports): each fused map with the tail appended, in place.
        let tail = &extra.components[..extra.len().min(3)];
        let then = n.fuse_many_then(&slices, 1e-4, tail);
        let appended: Vec<GmMap> = each.into_iter().map(|mut m| { m.components.extend_from_slice(tail); m }).collect();
        prop_assert_eq!(then, appended);
    }
}

/// The shared path really shares: the same map fused through `fuse_many` many times over
/// equals one `fuse`, with Remark 4 copies (a neighbour equal to the map) and without.
#[test]
fn fuse_many_of_repeated_maps_with_remark4_copies() {
    let i = Matrix2::identity();
    let own = map(1e-4, vec![comp(0.9, 0.0, 0.0, i), comp(0.4, 10.0, 5.0, i), comp(0.7, 30.0, 1.0, i * 0.5)]);
    let other = map(1e-4, vec![own.components[0], comp(0.8, 30.2, 1.0, i * 0.5), comp(0.6, -40.0, 0.0, i)]);
    for pairing in [Pairing::AllGated, Pairing::OneToOne] {
        let n = Neighbourhood::new(0.5, &[(0.5, &other)], FusionConfig { pairing, ..CFG });
        let expect = n.fuse(&own);
        // the copy of component 0 is there, unchanged
        assert_eq!(expect.components.iter().filter(|c| **c == own.components[0]).count(), 1, "{expect:?}");
        let slices: Vec<&[Component]> = (0..40).map(|_| &own.components[..]).collect();
        assert!(n.fuse_many(&slices, 1e-4).iter().all(|m| *m == expect));
    }
}

/// Without a neighbour that takes part (weight 0), `fuse_many_then` returns each map as it
/// came with the tail appended.
#[test]
fn fuse_many_then_without_steps_appends_the_tail() {
    let i = Matrix2::identity();
    let own = map(1e-4, vec![comp(0.9, 0.0, 0.0, i), comp(0.4, 10.0, 5.0, i)]);
    let other = map(1e-4, vec![comp(0.8, 0.1, 0.0, i)]);
    let n = Neighbourhood::new(1.0, &[(0.0, &other)], CFG);
    assert!(n.is_empty());
    let tail = [comp(0.95, 50.0, 50.0, i)];
    let out = n.fuse_many_then(&[&own.components[..], &own.components[..1]], 1e-4, &tail);
    assert_eq!(out[0].components, [own.components[0], own.components[1], tail[0]]);
    assert_eq!(out[1].components, [own.components[0], tail[0]]);
}

/// A sensor that sees the half disc of radius `r` ahead.
fn sight(r: f64) -> Sight {
    crate::sight::half_disc(r)
}

fn small_sight() -> Sight {
    sight(6.0)
}

/// Remark 4 scoping, hand-built: own at the origin facing +x sees x ∈ [0, 10], the neighbour
/// at (30, 0) facing −x sees x ∈ [20, 30]. Own B (x = 15) is outside both and stays as it is;
/// neighbour D (x = −15) is outside both and is not imported; the rest is the whole-map fusion
/// of the two restricted maps, after the untouched own components.
#[test]
fn scoped_fusion_leaves_the_outside_alone() {
    let i = Matrix2::identity();
    let (a, b, c) = (comp(1.0, 5.0, 0.0, i), comp(1.0, 15.0, 0.0, i), comp(0.9, 21.0, 0.0, i));
    let (a2, d, e) = (comp(0.8, 5.1, 0.0, i), comp(1.0, -15.0, 0.0, i), comp(0.7, 29.0, 0.0, i));
    let own = map(1e-4, vec![a, b, c]);
    let mut other = map(1e-4, vec![a2, d, e]);
    other.viewpoint = Some(Pose::new(30.0, 0.0, PI));
    let cfg = FusionConfig { scope: Some(sight(10.0)), ..CFG };
    let own_view = Some(Pose::new(0.0, 0.0, 0.0));
    let scoped = Neighbourhood::viewed_from(own_view, 0.5, &[(0.5, &other)], cfg).fuse(&own);
    let inside = Neighbourhood::new(0.5, &[(0.5, &map(1e-4, vec![a2, e]))], CFG).fuse(&map(1e-4, vec![a, c]));
    let mut expect = vec![b];
    expect.extend(inside.components);
    assert_eq!(scoped.components, expect);
    assert_eq!(scoped.components.len(), 4, "A·A', B, C by (40), E by (41): {scoped:?}");
    assert!(!scoped.components.iter().any(|x| x.mean.x < 0.0), "D imported: {scoped:?}");
    // and unscoped, B decays by (40) and D is imported by (41)
    let whole = Neighbourhood::new(0.5, &[(0.5, &other)], CFG).fuse(&own);
    assert!(!whole.components.contains(&b));
    assert!(whole.components.iter().any(|x| x.mean.x < 0.0));
}

/// Without both viewpoints, or without a scope in the configuration, a scoped neighbourhood
/// fuses the whole map.
#[test]
fn scoped_fusion_falls_back_to_the_whole_map() {
    let i = Matrix2::identity();
    let own = map(1e-4, vec![comp(1.0, 5.0, 0.0, i), comp(1.0, 15.0, 0.0, i)]);
    let mut other = map(1e-4, vec![comp(0.8, 5.1, 0.0, i), comp(1.0, -15.0, 0.0, i)]);
    let whole = Neighbourhood::new(0.5, &[(0.5, &other)], CFG).fuse(&own);
    let scoped = FusionConfig { scope: Some(sight(10.0)), ..CFG };
    let view = Some(Pose::new(0.0, 0.0, 0.0));
    // the neighbour sent no viewpoint
    assert_eq!(Neighbourhood::viewed_from(view, 0.5, &[(0.5, &other)], scoped).fuse(&own), whole);
    other.viewpoint = Some(Pose::new(30.0, 0.0, PI));
    // no own viewpoint
    assert_eq!(Neighbourhood::viewed_from(None, 0.5, &[(0.5, &other)], scoped).fuse(&own), whole);
    // no scope configured
    let whole_with_view = Neighbourhood::new(0.5, &[(0.5, &other)], CFG).fuse(&own);
    assert_eq!(Neighbourhood::viewed_from(view, 0.5, &[(0.5, &other)], CFG).fuse(&own), whole_with_view);
    assert_eq!(whole_with_view, whole);
}

/// The import of [`Neighbourhood::imports`], hand-built on the geometry of
/// `scoped_fusion_leaves_the_outside_alone` (own at the origin sees x ∈ [0, 10], the neighbour at
/// (30, 0) sees x ∈ [20, 30]); all covariances I, exponents ½, so a pair is gated when its
/// squared distance is at most 5 · (2 + 2) = 20 m².
#[test]
fn imports_are_the_confirmed_neighbour_landmarks_outside_that_the_vehicle_lacks() {
    let i = Matrix2::identity();
    let own = vec![comp(1.0, 5.0, 0.0, i), comp(1.0, 15.0, 0.0, i)];
    let inside = comp(0.8, 5.1, 0.0, i); // in the own FoV: fused, not imported
    let new = comp(1.0, -15.0, 0.0, i); // outside both, nobody near: imported
    let held = comp(1.0, 15.3, 0.0, i); // outside both, own (15, 0) within the gate
    let light = comp(0.5, -40.0, 0.0, i); // below min_weight
    let twin = comp(0.95, -15.5, 0.0, i); // within the gate of `new`, which stands for both
    let just_in = comp(1.0, 15.0, 4.43, i); // T = 4.43² / 4 = 4.91 to own (15, 0): held
    let just_out = comp(1.0, 15.0, -4.52, i); // T = 5.11: imported
    let seen_by_other = comp(0.9, 29.0, 0.0, i);
    let mut other = map(1e-4, vec![inside, new, held, light, twin, just_in, just_out, seen_by_other]);
    other.viewpoint = Some(Pose::new(30.0, 0.0, PI));
    let cfg = FusionConfig { scope: Some(sight(10.0)), import_min_weight: Some(0.9), ..CFG };
    let view = Some(Pose::new(0.0, 0.0, 0.0));
    let nb = Neighbourhood::viewed_from(view, 0.5, &[(0.5, &other)], cfg);
    assert_eq!(nb.imports(&own), vec![new, just_out]);
    // the import does not change the fusion itself
    let without =
        Neighbourhood::viewed_from(view, 0.5, &[(0.5, &other)], FusionConfig { import_min_weight: None, ..cfg });
    let own_map = map(1e-4, own.clone());
    assert_eq!(nb.fuse(&own_map), without.fuse(&own_map));
    // off, unscoped, or without the sender's viewpoint: nothing is imported
    assert!(without.imports(&own).is_empty());
    let unscoped = FusionConfig { scope: None, ..cfg };
    assert!(Neighbourhood::viewed_from(view, 0.5, &[(0.5, &other)], unscoped).imports(&own).is_empty());
    other.viewpoint = None;
    assert!(Neighbourhood::viewed_from(view, 0.5, &[(0.5, &other)], cfg).imports(&own).is_empty());
}

/// With a flat prior (V1's grid), a flat cell of the own map is not a landmark the vehicle holds:
/// the neighbour's confirmed landmark over it is imported; a landmark of the own map still
/// holds one off, and without the flat prior the same cell does too.
#[test]
fn a_flat_cell_does_not_hold_off_an_import() {
    let i = Matrix2::identity();
    let flat = flat_prior();
    let cell = Component::new(1e-4 * flat.cell_area, Vector2::new(-15.0, 0.0), flat.cov);
    let own = vec![comp(1.0, 5.0, 0.0, i), cell, comp(1.0, 15.0, 0.0, i)];
    let over_cell = comp(1.0, -15.2, 0.3, i);
    let over_landmark = comp(1.0, 15.3, 0.0, i);
    let mut other = map(1e-4, vec![over_cell, over_landmark]);
    other.viewpoint = Some(Pose::new(30.0, 0.0, PI));
    let view = Some(Pose::new(0.0, 0.0, 0.0));
    let cfg = FusionConfig { scope: Some(sight(10.0)), import_min_weight: Some(0.9), ..CFG };
    let with_flat = FusionConfig { flat: Some(flat), ..cfg };
    // the cell is within the gate of the landmark over it (squared distance 0.13 m² against
    // 5 · (2 + 2.4) = 22 m²), so only the flat prior lets it through
    assert_eq!(Neighbourhood::viewed_from(view, 0.5, &[(0.5, &other)], with_flat).imports(&own), vec![over_cell]);
    assert!(Neighbourhood::viewed_from(view, 0.5, &[(0.5, &other)], cfg).imports(&own).is_empty());
}

/// Two neighbours holding the same landmark outside: the first step of the chain imports it,
/// and the second finds it held (gated with the chain's exponents, ½ | ½ then ⅔ | ⅓).
#[test]
fn a_landmark_two_neighbours_hold_is_imported_once() {
    let i = Matrix2::identity();
    let own = vec![comp(1.0, 5.0, 0.0, i)];
    let landmark = comp(1.0, -15.0, 0.0, i);
    let mut first = map(1e-4, vec![landmark]);
    first.viewpoint = Some(Pose::new(30.0, 0.0, PI));
    let mut second = map(1e-4, vec![comp(1.0, -15.2, 0.1, i), comp(1.0, -15.0, 30.0, i)]);
    second.viewpoint = Some(Pose::new(0.0, 30.0, PI / 2.0));
    let cfg = FusionConfig { scope: Some(sight(10.0)), import_min_weight: Some(0.9), ..CFG };
    let third = 1.0 / 3.0;
    let nb =
        Neighbourhood::viewed_from(Some(Pose::new(0.0, 0.0, 0.0)), third, &[(third, &first), (third, &second)], cfg);
    assert_eq!(nb.imports(&own), vec![landmark, second.components[1]]);
}

/// [`Neighbourhood::imports`] written as its doc states it, without the x-window: every
/// candidate against every held component.
fn imports_reference(
    own: &[Component],
    view: Pose,
    own_weight: f64,
    nbs: &[(f64, &GmMap)],
    cfg: &FusionConfig,
) -> Vec<Component> {
    let (mut held, mut out, mut acc) = (own.to_vec(), Vec::new(), own_weight);
    for &(w, m) in nbs {
        let next = acc + w;
        let (own_exp, nb_exp) = (acc / next, w / next);
        acc = next;
        let scope = CollectiveFov::new(cfg.scope.unwrap(), view, m.viewpoint.unwrap());
        for x in m.components.iter().filter(|x| x.weight >= cfg.import_min_weight.unwrap() && !scope.covers(&x.mean)) {
            let x_pow = Component { cov: x.cov / nb_exp, ..*x };
            if !held.iter().any(|h| x_pow.gate_distance(&Component { cov: h.cov / own_exp, ..*h }) <= cfg.gate) {
                held.push(*x);
                out.push(*x);
            }
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// The windowed import equals the all-pairs reference, bit for bit, for one to three
    /// neighbours whose fields of view cover parts of the grid maps.
    #[test]
    fn imports_equal_the_all_pairs_reference(
        own in arb_map(30),
        nbs in prop::collection::vec((0.05..1.0f64, arb_map(20), -9.0..9.0f64, 0.0..6.3f64), 1..4),
        own_weight in 0.05..1.0f64,
        gate in 0.5..20.0f64,
    ) {
        let view = Pose::new(-3.0, 0.0, 0.0);
        let maps: Vec<GmMap> = nbs
            .iter()
            .map(|(_, m, x, th)| GmMap { viewpoint: Some(Pose::new(*x, 4.0, *th)), ..m.clone() })
            .collect();
        let list: Vec<(f64, &GmMap)> = nbs.iter().zip(&maps).map(|((w, ..), m)| (*w, m)).collect();
        let cfg = FusionConfig { gate, scope: Some(small_sight()), import_min_weight: Some(0.5), ..CFG };
        let got = Neighbourhood::viewed_from(Some(view), own_weight, &list, cfg).imports(&own.components);
        prop_assert_eq!(got, imports_reference(&own.components, view, own_weight, &list, &cfg));
    }
}
