//! [`fuse_pair`](super::fuse_pair) as Algorithm 3 writes it, without the windowed gate: the
//! reference the fast path is tested against and the baseline of the fusion benchmark.

use super::{flat, select_pairs, GatedPair, Selection};
use super::{Component, FusionConfig, GmMap};

/// [`fuse_pair`](super::fuse_pair) computed as Algorithm 3 writes it, with the full J×J double
/// loop over the powered components: the reference the windowed gate is tested against (they
/// agree bit for bit) and the baseline for the fusion benchmark. Same rules, edge cases
/// excluded: `π` must be in (0, 1).
#[must_use]
pub fn fuse_pair_reference(own: &GmMap, pi: f64, other: &GmMap, cfg: &FusionConfig) -> GmMap {
    let a: Vec<Component> = own.components.iter().map(|c| c.power(pi)).collect();
    let b: Vec<Component> = other.components.iter().map(|c| c.power(1.0 - pi)).collect();
    let b_scale = cfg.flat.map_or_else(Vec::new, |f| f.scales(&other.components, 1.0 - pi));
    let t: Vec<Vec<f64>> = a.iter().map(|x| b.iter().map(|y| x.gate_distance(y)).collect()).collect();
    let mut consumed_a = vec![false; a.len()];
    let mut consumed_b = vec![false; b.len()];
    let mut copy_of = vec![None; a.len()];
    for k in 0..a.len() {
        for n in 0..b.len() {
            if t[k][n] <= cfg.gate && t[k][n] <= cfg.consensus_epsilon && !consumed_b[n] {
                consumed_a[k] = true;
                consumed_b[n] = true;
                copy_of[k] = Some(n);
                break;
            }
        }
    }
    let mut pairs = Vec::new();
    for (k, row) in t.iter().enumerate() {
        for (n, &tkn) in row.iter().enumerate() {
            if tkn <= cfg.gate {
                pairs.push(GatedPair { k, n, t: tkn, consensus: copy_of[k] == Some(n) });
            }
        }
    }
    let mut selection = Selection::default();
    let flats = cfg.flat.map(|f| flat::FlatSides::new(&f, &own.components, &b_scale, &pairs, &consumed_a, &consumed_b));
    let selected = match &flats {
        None => select_pairs(&pairs, &consumed_a, &consumed_b, cfg.pairing, &mut selection),
        Some(f) => select_pairs(&pairs, &f.own_blocked, &f.other_blocked, cfg.pairing, &mut selection),
    };
    let mut out = Vec::new();
    let mut used_a = vec![false; a.len()];
    let mut used_b = vec![false; b.len()];
    for (p, &sel) in pairs.iter().zip(selected) {
        let (k, n) = (p.k, p.n);
        if p.consensus {
            out.push(own.components[k]);
        } else if sel {
            if let Some(f) = a[k].product(&b[n]) {
                out.push(f);
                used_a[k] = true;
                used_b[n] = true;
            }
        }
    }
    let d = own.delta;
    let rule = cfg.unmatched_rule(pi, d);
    let other_rule = cfg.unmatched_rule(1.0 - pi, other.delta);
    for k in (0..a.len()).filter(|&k| !consumed_a[k] && !used_a[k]) {
        match flats.as_ref().and_then(|f| f.own_scale(k)) {
            Some(scale) => out.push(Component { weight: a[k].weight * scale, ..a[k] }),
            None => out.push(cfg.own_unmatched_component(&own.components[k], &a[k], &rule)),
        }
    }
    for n in (0..b.len()).filter(|&n| !consumed_b[n] && !used_b[n]) {
        match flats.as_ref().and_then(|f| f.other_level(n)) {
            Some(level) => out.push(Component { weight: b[n].weight * level.powf(pi), ..b[n] }),
            None => out.push(other_rule.apply(&other.components[n], &b[n])),
        }
    }
    GmMap { components: out, delta: d, viewpoint: None }
}
