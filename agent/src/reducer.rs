//! The reducer of Vo & Ma 2006, Table II, on a bare component list: pruning (T_P), greedy
//! merging by decreasing weight (T_M on the squared Mahalanobis distance) and the J_max cap.
//!
//! It runs once per touched part of every particle map in the local step and once per chain
//! step of every fused map, on a few dozen components each time, so what costs is not the
//! merging but the setting up: the two sorts, the window starts and a dozen buffers. The
//! buffers are kept per thread (`Scratch`) and the window starts are found by one sweep.

use crate::gaussian::{spd_inverse, Component};
use crate::gm::{merge_moments, total_order_key, ReducerConfig};
use nalgebra::Matrix2;
use std::cell::RefCell;

/// Relative slack on the merging pre-test of [`reduce_components`]: it only guards against the
/// rounding of `d_x² / P_xx` against that of the full quadratic form (relative error
/// ≲ cond(P)·ε_mach, covered up to cond(P) ~ 10⁶), so the pre-test never rejects a pair the
/// full test would merge.
const MERGE_SLACK: f64 = 1.0 + 1e-9;

/// The working buffers of one reduction, reused by the next one on the same thread (a
/// reduction allocated eleven of them, a tenth of the fusion's time).
#[derive(Default)]
struct Scratch {
    keyed: Vec<(i64, u32)>,
    /// Original index of each x-sorted position.
    order: Vec<u32>,
    /// The components by increasing x (ties by original index).
    sorted: Vec<Component>,
    xs: Vec<f64>,
    inverses: Vec<Option<Matrix2<f64>>>,
    /// x-sorted position of each original index.
    position: Vec<u32>,
    /// x-sorted positions by decreasing weight (ties by original index): the seeds' order.
    by_weight: Vec<u32>,
    /// For each x-sorted position p, the first position whose x is not below `xs[p] − reach`.
    window_start: Vec<u32>,
    taken: Vec<bool>,
    cluster: Vec<u32>,
    out: Vec<Component>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::default());
}

/// The reducer on a bare component list; see [`crate::gm::GmMap::reduce`].
///
/// Candidates for a cluster are searched in a window of the x-sorted means: for positive-definite
/// `P`, `dᵀ P⁻¹ d ≥ d_x² / P_xx`, so a component farther than `√(T_M · max P_xx)` in x cannot
/// merge. The result is identical to the quadratic scan of Table II (tested bit for bit).
pub fn reduce_components(comps: &mut Vec<Component>, cfg: &ReducerConfig) {
    comps.retain(|c| c.weight >= cfg.prune_threshold);
    if comps.len() <= 1 {
        return;
    }
    SCRATCH.with(|s| match s.try_borrow_mut() {
        Ok(mut s) => reduce_with(comps, cfg, &mut s),
        // Not reentrant in practice; a fresh scratch keeps it correct if it ever is.
        Err(_) => reduce_with(comps, cfg, &mut Scratch::default()),
    });
}

/// [`reduce_components`] after pruning, on at least two components, with the buffers of `s`.
fn reduce_with(comps: &mut Vec<Component>, cfg: &ReducerConfig, s: &mut Scratch) {
    let n = comps.len();
    assert!(n <= u32::MAX as usize, "at most 2³² components");
    // Sort by x (ties by index) to window the candidate search. Sorting (key, index) pairs
    // with distinct indices gives exactly the stable `total_cmp` order, without chasing the
    // components through an index in every comparison.
    s.keyed.clear();
    s.keyed.extend(comps.iter().enumerate().map(|(i, c)| (total_order_key(c.mean.x), i as u32)));
    s.keyed.sort_unstable();
    s.order.clear();
    s.order.extend(s.keyed.iter().map(|&(_, i)| i));
    s.sorted.clear();
    s.sorted.extend(s.order.iter().map(|&i| comps[i as usize]));
    s.xs.clear();
    s.xs.extend(s.sorted.iter().map(|c| c.mean.x));
    let max_pxx = s.sorted.iter().map(|c| c.cov[(0, 0)]).fold(0.0f64, f64::max);
    let reach = (cfg.merge_threshold * max_pxx).sqrt();
    s.inverses.clear();
    s.inverses.extend(s.sorted.iter().map(|c| spd_inverse(&c.cov)));
    window_starts(&s.xs, reach, &mut s.window_start);
    // Seeds in order of decreasing weight; ties by original index (determinism).
    // `!key` reverses the order (decreasing weight); the original index breaks ties, and
    // `position[i]` takes original index i back to its place in `sorted`.
    s.position.clear();
    s.position.resize(n, 0);
    for (p, &i) in s.order.iter().enumerate() {
        s.position[i as usize] = p as u32;
    }
    s.keyed.clear();
    s.keyed.extend(comps.iter().enumerate().map(|(i, c)| (!total_order_key(c.weight), i as u32)));
    s.keyed.sort_unstable();
    s.by_weight.clear();
    s.by_weight.extend(s.keyed.iter().map(|&(_, i)| s.position[i as usize]));
    s.taken.clear();
    s.taken.resize(n, false);
    s.out.clear();
    let bound = cfg.merge_threshold * MERGE_SLACK;
    for &j in &s.by_weight {
        let j = j as usize;
        if s.taken[j] {
            continue;
        }
        let seed = s.sorted[j].mean;
        let end = seed.x + reach;
        s.cluster.clear();
        // The window ends at the first x beyond `end` (what a second binary search would find).
        let lo = s.window_start[j] as usize;
        for (i, &x) in s.xs.iter().enumerate().skip(lo) {
            if !(x <= end) {
                break;
            }
            if s.taken[i] {
                continue;
            }
            let c = &s.sorted[i];
            let d = c.mean - seed;
            // Cheap exact pre-test, as in the fusion gate: `dᵀ P⁻¹ d ≥ d_x² / P_xx` (and
            // `d_y² / P_yy`), so a candidate failing it cannot merge; the slack keeps borderline
            // ones for the full test.
            let far = d.x * d.x > bound * c.cov[(0, 0)] || d.y * d.y > bound * c.cov[(1, 1)];
            let close = i == j
                || (!far && s.inverses[i].is_some_and(|pi| (d.transpose() * pi * d)[(0, 0)] <= cfg.merge_threshold));
            if close {
                s.cluster.push(i as u32);
            }
        }
        // Merge in original-index order so the floating-point sums do not depend on the window.
        let order = &s.order;
        s.cluster.sort_unstable_by_key(|&i| order[i as usize]);
        for &i in &s.cluster {
            s.taken[i as usize] = true;
        }
        if let Some(m) = merge_moments(s.cluster.iter().map(|&i| &s.sorted[i as usize])) {
            s.out.push(m);
        }
    }
    if s.out.len() > cfg.max_components {
        s.out.sort_by(|a, b| b.weight.total_cmp(&a.weight));
        s.out.truncate(cfg.max_components);
    }
    // Copied back rather than swapped: the map keeps its own allocation (no larger than it
    // was) and the scratch keeps its buffer.
    comps.clear();
    comps.extend_from_slice(&s.out);
}

/// `out[p]` = the first position of the increasing `xs` whose value is not below
/// `xs[p] − reach`: `xs.partition_point(|&x| x < xs[p] − reach)` for every p. The thresholds
/// increase with p, so one pointer sweeps the list once; where they do not (non-finite values),
/// the binary search gives the answer.
fn window_starts(xs: &[f64], reach: f64, out: &mut Vec<u32>) {
    out.clear();
    let finite = reach.is_finite() && xs.iter().all(|x| x.is_finite());
    let mut lo = 0usize;
    for &x in xs {
        let t = x - reach;
        if finite {
            // `t` is non-decreasing, so every x before `lo` stays below it.
            while lo < xs.len() && xs[lo] < t {
                lo += 1;
            }
        } else {
            lo = xs.partition_point(|&v| v < t);
        }
        out.push(lo as u32);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gm::tests::{comp, CFG};
    use proptest::prelude::*;

    #[test]
    fn pruning_drops_light_components() {
        let mut v = vec![comp(1e-6, 0.0, 0.0, 1.0), comp(0.5, 100.0, 0.0, 1.0)];
        reduce_components(&mut v, &CFG);
        assert_eq!(v.len(), 1);
        assert_eq!(v[0].mean.x, 100.0);
    }

    #[test]
    fn merging_uses_the_threshold() {
        // distance² from the heavy seed under the light one's P = I: 1.5² = 2.25 ≤ 2.5 → merged
        let mut v = vec![comp(0.2, 1.5, 0.0, 1.0), comp(0.9, 0.0, 0.0, 1.0)];
        reduce_components(&mut v, &CFG);
        assert_eq!(v.len(), 1);
        assert!((v[0].weight - 1.1).abs() < 1e-15);
        // 1.6² = 2.56 > 2.5 → kept apart, heaviest first
        let mut v = vec![comp(0.2, 1.6, 0.0, 1.0), comp(0.9, 0.0, 0.0, 1.0)];
        reduce_components(&mut v, &CFG);
        assert_eq!(v.len(), 2);
        assert_eq!(v[0].weight, 0.9);
    }

    #[test]
    fn cap_keeps_the_heaviest() {
        let mut v: Vec<Component> = (0..10).map(|i| comp(0.1 * (i + 1) as f64, 10.0 * i as f64, 0.0, 1.0)).collect();
        reduce_components(&mut v, &ReducerConfig { max_components: 3, ..CFG });
        let w: Vec<f64> = v.iter().map(|c| c.weight).collect();
        assert_eq!(w.len(), 3);
        assert!((w[0] - 1.0).abs() < 1e-12 && (w[2] - 0.8).abs() < 1e-12);
    }

    /// Window starts by hand: xs = [0, 1, 2, 5], reach 1.5 → thresholds −1.5, −0.5, 0.5, 3.5
    /// → first positions not below them 0, 0, 1, 3; a NaN reach falls back to the binary
    /// search (every comparison false: 0).
    #[test]
    fn window_starts_hand_values() {
        let mut out = Vec::new();
        window_starts(&[0.0, 1.0, 2.0, 5.0], 1.5, &mut out);
        assert_eq!(out, [0, 0, 1, 3]);
        window_starts(&[0.0, 1.0], f64::NAN, &mut out);
        assert_eq!(out, [0, 0]);
    }

    /// The quadratic scan of Table II, as the reference for the windowed one.
    fn reduce_naive(comps: &[Component], cfg: &ReducerConfig) -> Vec<Component> {
        let mut rest: Vec<(usize, Component)> =
            comps.iter().copied().enumerate().filter(|(_, c)| c.weight >= cfg.prune_threshold).collect();
        let mut out = Vec::new();
        while !rest.is_empty() {
            let (jpos, _) = rest.iter().enumerate().fold((0, f64::NEG_INFINITY), |best, (p, (_, c))| {
                if c.weight > best.1 {
                    (p, c.weight)
                } else {
                    best
                }
            });
            let seed = rest[jpos].1.mean;
            let (close, far): (Vec<_>, Vec<_>) = rest.iter().enumerate().partition(|(p, (_, c))| {
                *p == jpos
                    || spd_inverse(&c.cov).is_some_and(|pi| {
                        let d = c.mean - seed;
                        (d.transpose() * pi * d)[(0, 0)] <= cfg.merge_threshold
                    })
            });
            let mut close: Vec<(usize, Component)> = close.into_iter().map(|(_, x)| *x).collect();
            close.sort_by_key(|(i, _)| *i);
            out.push(merge_moments(close.iter().map(|(_, c)| c)).unwrap());
            rest = far.into_iter().map(|(_, x)| *x).collect();
        }
        out
    }

    proptest! {
        /// The windowed reducer equals the quadratic scan bit for bit; total weight is preserved
        /// by merging (1e-12 rel) and every output covariance is valid. Each case reduces two
        /// lists in turn on one thread, so the second runs on the buffers the first left.
        #[test]
        fn windowed_equals_naive(
            raw in prop::collection::vec((0.0..1.0f64, -20.0..20.0f64, -5.0..5.0f64, 0.1..3.0f64), 0..40),
            second in prop::collection::vec((0.0..1.0f64, -20.0..20.0f64, -5.0..5.0f64, 0.1..3.0f64), 0..12),
        ) {
            for raw in [&raw, &second] {
                let comps: Vec<Component> = raw.iter().map(|&(w, x, y, s)| comp(w, x, y, s)).collect();
                let mut fast = comps.clone();
                reduce_components(&mut fast, &CFG);
                let slow = reduce_naive(&comps, &CFG);
                prop_assert_eq!(&fast, &slow);
                let kept: f64 = comps.iter().filter(|c| c.weight >= CFG.prune_threshold).map(|c| c.weight).sum();
                let after: f64 = fast.iter().map(|c| c.weight).sum();
                prop_assert!((kept - after).abs() <= 1e-12 * kept.max(1.0));
                for c in &fast { prop_assert!(crate::gaussian::is_valid_cov(&c.cov)); }
            }
        }

        /// The sweep gives the binary search's window starts, on sorted lists with repeats and
        /// negative zeros.
        #[test]
        fn window_starts_equal_the_binary_search(
            raw in prop::collection::vec(-40i32..40, 0..30),
            reach in 0.0..10.0f64,
        ) {
            let mut xs: Vec<f64> = raw.iter().map(|&v| if v == 0 { -0.0 } else { f64::from(v) * 0.5 }).collect();
            xs.sort_by(f64::total_cmp);
            let mut out = Vec::new();
            window_starts(&xs, reach, &mut out);
            let expect: Vec<u32> = xs.iter().map(|&x| xs.partition_point(|&v| v < x - reach) as u32).collect();
            prop_assert_eq!(out, expect);
        }
    }
}
