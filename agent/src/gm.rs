//! Gaussian-mixture map PHDs of the affine form `D(m) = G(m) + Δ` (26, 36-37, 46, 51), and the
//! reducer of Vo & Ma 2006, Table II: pruning (T_P), merging (T_M, on the squared Mahalanobis
//! distance) and a J_max cap. Landmark extraction takes the significant peaks.

use crate::gaussian::{symmetrize, Component};
use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// A map PHD `D(m) = Σ_k α_k N(m; μ_k, P_k) + Δ`.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct GmMap {
    pub components: Vec<Component>,
    /// The uniform term Δ: the expected number of undiscovered landmarks per unit area.
    pub delta: f64,
    /// Where the sender stood: the pose estimate of the vehicle that broadcast this map, whose
    /// field of view bounds the "collective FoV" of Remark 4 in a scoped fusion
    /// ([`crate::fusion::FusionScope`]). `None` for a particle's own map and for maps whose
    /// sender gave no pose; fusion then treats the map as covering the whole map space.
    #[serde(default)]
    pub viewpoint: Option<crate::models::Pose>,
}

/// Parameters of the pruning and merging reducer (Vo & Ma 2006, Table II).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReducerConfig {
    /// Pruning threshold T_P: components with weight below it are discarded.
    pub prune_threshold: f64,
    /// Merging threshold T_M on the squared Mahalanobis distance.
    pub merge_threshold: f64,
    /// Maximum number of components J_max kept (largest weights).
    pub max_components: usize,
}

impl GmMap {
    #[must_use]
    pub fn new(delta: f64) -> Self {
        Self { components: Vec::new(), delta, viewpoint: None }
    }

    #[must_use]
    pub fn len(&self) -> usize {
        self.components.len()
    }

    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.components.is_empty()
    }

    /// Expected number of landmarks held by the GM part, `Σ_k α_k`.
    #[must_use]
    pub fn total_weight(&self) -> f64 {
        self.components.iter().map(|c| c.weight).sum()
    }

    /// The PHD value `G(m) + Δ` at `m`.
    #[must_use]
    pub fn eval(&self, m: &Vector2<f64>) -> f64 {
        self.delta + self.components.iter().map(|c| c.eval(m)).sum::<f64>()
    }

    /// Landmark estimates (Algorithm 1, step 7): the mean of every component with weight above
    /// `threshold`, in the order of the components, once or `round(weight)` times as `rule`
    /// says.
    #[must_use]
    pub fn extract(&self, threshold: f64, rule: Extraction) -> Vec<Vector2<f64>> {
        let mut out = Vec::new();
        for c in self.components.iter().filter(|c| c.weight > threshold) {
            let n = match rule {
                Extraction::Rounded => (c.weight.round() as usize).max(1),
                Extraction::PerComponent => 1,
            };
            out.extend(std::iter::repeat_n(c.mean, n));
        }
        out
    }

    /// Pruning and merging (Vo & Ma 2006, Table II), deterministic: the heaviest remaining
    /// component (lowest index on ties) seeds each cluster of components within T_M of it
    /// (`(μ_i − μ_j)ᵀ P_i⁻¹ (μ_i − μ_j) ≤ T_M`), merged by moment matching; at most J_max kept.
    pub fn reduce(&mut self, cfg: &ReducerConfig) {
        reduce_components(&mut self.components, cfg);
    }
}

/// How many landmarks a component above the extraction threshold stands for
/// ([`GmMap::extract`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Extraction {
    /// `round(w)` copies of its mean, at least one (Vo & Ma 2006, Table III): the PHD's mass
    /// near a peak is the expected number of landmarks there.
    #[default]
    Rounded,
    /// One landmark per component (the map estimate of Mullane et al.'s PHD-SLAM). Where the
    /// weights overshoot the count, as when the filter's P_D is below the sensor's detection
    /// rate (a weight settles near rate / P_D), rounding reports a landmark twice.
    PerComponent,
}

/// Moment-matched merge of a set of components: `w = Σ w_i`, `μ = Σ w_i μ_i / w`,
/// `P = Σ w_i (P_i + (μ − μ_i)(μ − μ_i)ᵀ) / w`. `None` for an empty set or zero total weight.
/// A single component is returned unchanged (no rounding churn).
#[must_use]
pub fn merge_moments<'a>(parts: impl IntoIterator<Item = &'a Component> + Clone) -> Option<Component> {
    let mut it = parts.clone().into_iter();
    if let (Some(only), None) = (it.next(), it.next()) {
        return (only.weight > 0.0).then_some(*only);
    }
    let w: f64 = parts.clone().into_iter().map(|c| c.weight).sum();
    if w.is_nan() || w <= 0.0 {
        return None;
    }
    let mean = parts.clone().into_iter().fold(Vector2::zeros(), |acc, c| acc + c.mean * c.weight) / w;
    let cov = parts.into_iter().fold(Matrix2::zeros(), |acc, c| {
        let d = mean - c.mean;
        acc + (c.cov + d * d.transpose()) * c.weight
    }) / w;
    Some(Component { weight: w, mean, cov: symmetrize(&cov) })
}

/// The mixture `parts` with the components of one Gaussian (the same mean and covariance, bit
/// for bit) summed into one: `Σ_i w_i N(m; μ, P) = (Σ_i w_i) N(m; μ, P)`, an identity of the GM.
/// Components keep the order of their first appearance and their weights are summed in order of
/// appearance, so the result is a function of the sequence alone.
#[must_use]
pub fn sum_identical(parts: impl IntoIterator<Item = Component>) -> Vec<Component> {
    let mut index: crate::component_key::KeyMap<usize> = Default::default();
    let mut out: Vec<Component> = Vec::new();
    for c in parts {
        match index.entry(crate::component_key::shape_key(&c)) {
            std::collections::hash_map::Entry::Occupied(e) => out[*e.get()].weight += c.weight,
            std::collections::hash_map::Entry::Vacant(e) => {
                e.insert(out.len());
                out.push(c);
            }
        }
    }
    out
}

/// [`sum_identical`] of the weighted maps of `held` (every component's weight scaled by its
/// map's weight, maps in order), bit for bit, with less work on maps that share a run.
///
/// Consecutive particle maps of a vehicle begin with the same long run of components (the
/// correction keeps the untouched ones first, in order: a vehicle's distinct maps share ~95 %
/// of their components, most of them at the same positions as in the previous map). Where the
/// map at hand agrees with the previous one position by position, the component's slot is the
/// one the previous map's component found, which is what the table lookup would return (a slot
/// is a function of the shape); only the rest go through the table. The sums are the same
/// additions in the same order.
#[must_use]
pub fn sum_identical_maps(held: &[(f64, &[Component])]) -> Vec<Component> {
    let first = held.first().map_or(0, |h| h.1.len());
    let mut index: crate::component_key::KeyMap<usize> =
        crate::component_key::KeyMap::with_capacity_and_hasher(2 * first, Default::default());
    let mut out: Vec<Component> = Vec::with_capacity(2 * first);
    // The sums apart from the components: 8 bytes a slot instead of 56, so the scattered
    // additions stay in the first-level cache.
    let mut weights: Vec<f64> = Vec::with_capacity(2 * first);
    let mut prev: &[Component] = &[];
    let mut prev_slots: Vec<usize> = Vec::new();
    let mut slots: Vec<usize> = Vec::new();
    for &(w, map) in held {
        slots.clear();
        for (k, c) in map.iter().enumerate() {
            let weight = c.weight * w;
            let found = if k < prev.len() && crate::component_key::same_shape(c, &prev[k]) {
                Some(prev_slots[k])
            } else {
                match index.entry(crate::component_key::shape_key(c)) {
                    std::collections::hash_map::Entry::Occupied(e) => Some(*e.get()),
                    std::collections::hash_map::Entry::Vacant(e) => {
                        e.insert(out.len());
                        None
                    }
                }
            };
            match found {
                Some(slot) => {
                    weights[slot] += weight;
                    slots.push(slot);
                }
                None => {
                    slots.push(out.len());
                    out.push(*c);
                    weights.push(weight);
                }
            }
        }
        prev = map;
        std::mem::swap(&mut prev_slots, &mut slots);
    }
    for (c, w) in out.iter_mut().zip(weights) {
        c.weight = w;
    }
    out
}

/// [`sum_identical_maps`] as written first, one table lookup per component: its reference in
/// the tests and its baseline in the `sum_shared` benchmark.
#[must_use]
pub fn sum_identical_maps_reference(held: &[(f64, &[Component])]) -> Vec<Component> {
    sum_identical(weighted(held))
}

/// Every component of every map in `held`, its weight scaled by its map's weight, in order.
fn weighted<'a>(held: &'a [(f64, &'a [Component])]) -> impl Iterator<Item = Component> + 'a {
    held.iter().flat_map(|&(w, map)| map.iter().map(move |c| Component { weight: c.weight * w, ..*c }))
}

/// The EAP map PHD (9), `Σ_i w_i D_i`, of maps `D_i` held with total weights `w_i`, reduced.
/// Distinct particle maps still share most components bit for bit (everything outside the
/// field of view since they split), so those are summed first ([`sum_identical`]); the
/// reducer then sees each shared landmark once instead of once per map.
#[must_use]
pub fn eap_mixture(held: &[(f64, &[Component])], cfg: &ReducerConfig) -> Vec<Component> {
    let mut all = sum_identical_maps(held);
    reduce_components(&mut all, cfg);
    all
}

/// [`eap_mixture`] without [`sum_identical`]: every weighted component of every map goes to the
/// reducer. The same mixture before reduction; the reference of the tests and the baseline of
/// the `map_estimate` benchmark.
#[must_use]
pub fn eap_mixture_reference(held: &[(f64, &[Component])], cfg: &ReducerConfig) -> Vec<Component> {
    let mut all: Vec<Component> = weighted(held).collect();
    reduce_components(&mut all, cfg);
    all
}

/// The integer whose order is `f64::total_cmp`'s (the transform `total_cmp` itself applies):
/// negative values have their magnitude bits flipped so that they sort below the positives.
#[must_use]
pub fn total_order_key(x: f64) -> i64 {
    let bits = x.to_bits() as i64;
    bits ^ ((((bits >> 63) as u64) >> 1) as i64)
}

pub use crate::reducer::reduce_components;

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A test component: weight `w` at (x, y) with covariance `s·I` (also the reducer's tests).
    pub(crate) fn comp(w: f64, x: f64, y: f64, s: f64) -> Component {
        Component::new(w, Vector2::new(x, y), Matrix2::identity() * s)
    }

    pub(crate) const CFG: ReducerConfig =
        ReducerConfig { prune_threshold: 1e-5, merge_threshold: 2.5, max_components: 1000 };

    #[test]
    fn total_order_key_orders_as_total_cmp() {
        let v = [f64::NEG_INFINITY, -1e300, -1.5, -f64::MIN_POSITIVE, -0.0, 0.0, 1e-310, 2.0, f64::INFINITY, f64::NAN];
        for a in v {
            for b in v {
                assert_eq!(total_order_key(a).cmp(&total_order_key(b)), a.total_cmp(&b), "{a} vs {b}");
            }
        }
        assert!(total_order_key(-0.0) < total_order_key(0.0));
    }

    #[test]
    fn merge_moments_hand_value() {
        // two unit-variance components at x = ±1, weights 1 and 3:
        // μ = (−1 + 3)/4 = 0.5; P_xx = 1 + (1·1.5² + 3·0.5²)/4 = 1.75, P_yy = 1
        let m = merge_moments(&[comp(1.0, -1.0, 0.0, 1.0), comp(3.0, 1.0, 0.0, 1.0)]).unwrap();
        assert_eq!(m.weight, 4.0);
        assert!((m.mean - Vector2::new(0.5, 0.0)).norm() < 1e-15);
        assert!((m.cov - Matrix2::new(1.75, 0.0, 0.0, 1.0)).norm() < 1e-15);
        assert!(merge_moments(&[]).is_none());
    }

    #[test]
    fn extraction_repeats_heavy_peaks() {
        let m = GmMap {
            components: vec![comp(0.4, 0.0, 0.0, 1.0), comp(0.7, 1.0, 0.0, 1.0), comp(2.2, 2.0, 0.0, 1.0)],
            delta: 1e-4,
            viewpoint: None,
        };
        let e = m.extract(0.5, Extraction::Rounded);
        assert_eq!(e.len(), 3);
        assert_eq!(e[0].x, 1.0);
        assert_eq!(e[1].x, 2.0);
        assert_eq!(e[2].x, 2.0);
    }

    #[test]
    fn per_component_extraction_takes_each_peak_once() {
        // the map above and a component of weight exactly the threshold, which is not above
        // it: 0.4 is below, 0.7 and 2.2 give one landmark each
        let m = GmMap {
            components: vec![
                comp(0.4, 0.0, 0.0, 1.0),
                comp(0.7, 1.0, 0.0, 1.0),
                comp(2.2, 2.0, 0.0, 1.0),
                comp(0.5, 3.0, 0.0, 1.0),
            ],
            delta: 1e-4,
            viewpoint: None,
        };
        let e = m.extract(0.5, Extraction::PerComponent);
        assert_eq!(e, vec![Vector2::new(1.0, 0.0), Vector2::new(2.0, 0.0)]);
        assert_eq!(m.extract(0.5, Extraction::Rounded).len(), 3);
        assert!(GmMap { components: vec![], delta: 1e-4, viewpoint: None }
            .extract(0.0, Extraction::PerComponent)
            .is_empty());
    }

    #[test]
    fn sum_identical_hand_values() {
        // Two copies of one Gaussian (weights 0.25 and 0.5) become one of weight 0.75 at the
        // place of the first; a component of the same mean but another covariance stays apart.
        let a = comp(0.25, 1.0, 2.0, 0.5);
        let b = comp(0.5, 1.0, 2.0, 0.5);
        let c = comp(0.125, 1.0, 2.0, 0.6);
        let d = comp(1.0, -3.0, 0.0, 0.5);
        let out = sum_identical([a, d, c, b]);
        assert_eq!(out, vec![comp(0.75, 1.0, 2.0, 0.5), d, c]);
        assert!(sum_identical(std::iter::empty()).is_empty());
    }

    #[test]
    fn sum_identical_maps_hand_values() {
        // Map 1 (weight 0.5) = [a, d], map 2 (weight 0.25) = [a, c, d]: `a` is found by the run
        // both maps begin with, `d` by the table; c is new. a: 0.5·0.5 + 0.25·0.5.
        let a = comp(0.5, 1.0, 2.0, 0.5);
        let c = comp(1.0, 1.0, 2.0, 0.6);
        let d = comp(1.0, -3.0, 0.0, 0.5);
        let (m1, m2) = ([a, d], [a, c, d]);
        let out = sum_identical_maps(&[(0.5, &m1[..]), (0.25, &m2[..])]);
        assert_eq!(out, vec![comp(0.375, 1.0, 2.0, 0.5), comp(0.75, -3.0, 0.0, 0.5), comp(0.25, 1.0, 2.0, 0.6)]);
        assert!(sum_identical_maps(&[]).is_empty());
    }

    /// Maps that share components: each of `n` maps holds the `shared` components and one own.
    fn shared_maps(shared: &[Component], own: &[Component]) -> Vec<Vec<Component>> {
        own.iter().map(|o| shared.iter().copied().chain(std::iter::once(*o)).collect()).collect()
    }

    proptest! {
        /// `eap_mixture` is the mixture of `eap_mixture_reference` reduced in another order: the
        /// same total weight (no pruning: 1e-12 rel) and the same first moment Σ w μ (1e-9 abs
        /// per unit weight), valid covariances; and the same components bit for bit when no
        /// component is shared (one map of distinct components: nothing to sum).
        #[test]
        fn eap_mixture_keeps_the_mixture(
            shared in prop::collection::vec((0.0..1.0f64, -50.0..50.0f64, -5.0..5.0f64, 0.1..3.0f64), 0..15),
            own in prop::collection::vec((0.0..1.0f64, -50.0..50.0f64, -5.0..5.0f64, 0.1..3.0f64, 0.01..1.0f64), 1..6),
        ) {
            let cfg = ReducerConfig { prune_threshold: 0.0, ..CFG };
            let shared: Vec<Component> = shared.iter().map(|&(w, x, y, s)| comp(w, x, y, s)).collect();
            let own_c: Vec<Component> = own.iter().map(|&(w, x, y, s, _)| comp(w, x, y, s)).collect();
            let maps = shared_maps(&shared, &own_c);
            let held: Vec<(f64, &[Component])> = maps.iter().zip(&own).map(|(m, o)| (o.4, &m[..])).collect();
            let fast = eap_mixture(&held, &cfg);
            let slow = eap_mixture_reference(&held, &cfg);
            let moments = |cs: &[Component]| cs.iter().fold((0.0, Vector2::zeros()), |(w, m), c| (w + c.weight, m + c.mean * c.weight));
            let (wf, mf) = moments(&fast);
            let (ws, ms) = moments(&slow);
            prop_assert!((wf - ws).abs() <= 1e-12 * ws.max(1.0), "{} vs {}", wf, ws);
            prop_assert!((mf - ms).norm() <= 1e-9 * ws.max(1.0), "{} vs {}", mf, ms);
            for c in &fast { prop_assert!(crate::gaussian::is_valid_cov(&c.cov)); }
            let one = [(0.5, &own_c[..])];
            prop_assert_eq!(eap_mixture(&one, &cfg), eap_mixture_reference(&one, &cfg));
        }
    }

    proptest! {
        /// [`sum_identical_maps`] equals its reference (the table alone) bit for bit, on
        /// maps that share runs at the same and at shifted positions (each map is a base with
        /// some components dropped and some own ones inserted), with repeated shapes inside one
        /// map, and `-0.0` against `0.0` coordinates.
        #[test]
        fn sum_identical_maps_equals_the_table(
            base in prop::collection::vec((0.0..1.0f64, -3i32..3, -2i32..2, 1u8..3), 0..20),
            edits in prop::collection::vec((0.0..1.0f64, prop::collection::vec(any::<bool>(), 20), 0usize..20, -2i32..2), 0..8),
        ) {
            // Coarse coordinates repeat shapes; a negative y draws `-0.0`, which differs from `0.0`.
            let c = |w: f64, x: i32, y: i32, s: u8| comp(w, f64::from(x) * 0.5, if y < 0 { -0.0 } else { f64::from(y) }, f64::from(s));
            let base: Vec<Component> = base.iter().map(|&(w, x, y, s)| c(w, x, y, s)).collect();
            let maps: Vec<Vec<Component>> = edits.iter().map(|(w, keep, at, x)| {
                let mut m: Vec<Component> = base.iter().zip(keep).filter(|(_, k)| **k).map(|(b, _)| *b).collect();
                m.insert((*at).min(m.len()), c(*w, *x, 1, 2));
                m
            }).collect();
            let held: Vec<(f64, &[Component])> = maps.iter().zip(&edits).map(|(m, e)| (e.0, &m[..])).collect();
            let fast = sum_identical_maps(&held);
            let slow = sum_identical_maps_reference(&held);
            prop_assert_eq!(fast.len(), slow.len());
            for (f, s) in fast.iter().zip(&slow) {
                prop_assert_eq!(crate::component_key::key(f) == crate::component_key::key(s), true, "{:?} vs {:?}", f, s);
            }
        }
    }
}
