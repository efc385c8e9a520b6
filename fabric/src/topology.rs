//! Time-varying adjacency of the team, as injected by the supervisor, and the consensus weights
//! (the plan's rule: Metropolis, or the Laplacian rule) it sends with every round command.
//!
//! Until `dmv_scenarios::Topology` lands, the adjacency comes from a [`TopologySpec`]: fixed
//! shapes, a switching shape, or a script (JSON: `[{"from_step": 0, "edges": [[0, 1], ...]}]`).

use serde::{Deserialize, Serialize};
use std::path::Path;

/// One segment of a topology script: `edges` hold from `from_step` until the next segment.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptSegment {
    pub from_step: usize,
    pub edges: Vec<[usize; 2]>,
}

/// Where the adjacency of each time step comes from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum TopologySpec {
    /// Every pair connected.
    Complete,
    /// `i — i+1 (mod n)`.
    Ring,
    /// Ring on even steps, path `0 — 1 — … — n-1` plus chords `i — i+2` on odd steps.
    Switching,
    /// A script of segments (sorted by `from_step`, the first at 0).
    Script(Vec<ScriptSegment>),
    /// The edges of every step (e.g. from a simulated scenario); none after the last.
    PerStep(Vec<Vec<[usize; 2]>>),
}

impl TopologySpec {
    /// Reads a topology script file.
    pub fn read_script(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let segs: Vec<ScriptSegment> = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(Self::Script(segs))
    }

    /// Checks the script against the team size.
    pub fn validate(&self, n: usize) -> Result<(), String> {
        if let Self::PerStep(steps) = self {
            for (t, es) in steps.iter().enumerate() {
                if let Some(e) = es.iter().find(|e| e[0] >= n || e[1] >= n || e[0] == e[1]) {
                    return Err(format!("step {t}: edge {e:?} is not a pair of distinct vehicles of 0..{n}"));
                }
            }
        }
        if let Self::Script(segs) = self {
            if segs.first().map(|s| s.from_step) != Some(0) {
                return Err("the first segment must start at step 0".into());
            }
            for (k, s) in segs.iter().enumerate() {
                if k > 0 && s.from_step <= segs[k - 1].from_step {
                    return Err(format!("segment {k}: from_step must increase"));
                }
                for e in &s.edges {
                    if e[0] >= n || e[1] >= n || e[0] == e[1] {
                        return Err(format!("segment {k}: edge {e:?} is not a pair of distinct vehicles of 0..{n}"));
                    }
                }
            }
        }
        Ok(())
    }

    /// Undirected edges `(i, j)`, `i < j`, sorted and unique, at step `t` for a team of `n`.
    #[must_use]
    pub fn edges(&self, t: usize, n: usize) -> Vec<(usize, usize)> {
        let mut e: Vec<(usize, usize)> = match self {
            Self::Complete => (0..n).flat_map(|i| (i + 1..n).map(move |j| (i, j))).collect(),
            Self::Ring => (0..n).map(|i| (i, (i + 1) % n)).collect(),
            Self::Switching if t & 1 == 0 => (0..n).map(|i| (i, (i + 1) % n)).collect(),
            Self::Switching => (0..n.saturating_sub(1))
                .map(|i| (i, i + 1))
                .chain((0..n.saturating_sub(2)).map(|i| (i, i + 2)))
                .collect(),
            Self::PerStep(steps) => {
                steps.get(t).map(|es| es.iter().map(|e| (e[0], e[1])).collect()).unwrap_or_default()
            }
            Self::Script(segs) => {
                let seg = segs.iter().rev().find(|s| s.from_step <= t);
                seg.map(|s| s.edges.iter().map(|e| (e[0], e[1])).collect()).unwrap_or_default()
            }
        };
        for p in &mut e {
            if p.0 > p.1 {
                *p = (p.1, p.0);
            }
        }
        e.retain(|p| p.0 != p.1);
        e.sort_unstable();
        e.dedup();
        e
    }
}

/// The edges restricted to the vehicles still alive.
#[must_use]
pub fn restrict(edges: &[(usize, usize)], alive: &[bool]) -> Vec<(usize, usize)> {
    edges.iter().copied().filter(|&(i, j)| alive[i] && alive[j]).collect()
}

/// Neighbours of `i`, sorted by id.
#[must_use]
pub fn neighbours(edges: &[(usize, usize)], i: usize) -> Vec<usize> {
    let mut v: Vec<usize> = edges
        .iter()
        .filter_map(|&(a, b)| {
            if a == i {
                Some(b)
            } else if b == i {
                Some(a)
            } else {
                None
            }
        })
        .collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// The consensus weights of `rule`, exactly those of the in-process team
/// (`dmv_agent::WeightRule::weights`: Metropolis, the paper's \[64\], `w_ij = 1 / (1 + max(d_i,
/// d_j))`, or the Laplacian rule `w_ij = ε`; `w_ii = 1 − Σ_j w_ij`). Returns, per vehicle,
/// `(w_ii, [(j, w_ij)] sorted by j)`. The edges must name vehicles of `0..n` (checked by
/// [`TopologySpec::validate`]); any that do not are dropped. A rule that cannot weight the graph
/// (a Laplacian ε too large for a degree, which [`crate::plan::Plan::validate`] rules out) leaves
/// every vehicle alone.
#[must_use]
pub fn consensus_weights(
    rule: dmv_agent::WeightRule,
    n: usize,
    edges: &[(usize, usize)],
) -> Vec<(f64, Vec<(usize, f64)>)> {
    let valid: Vec<(usize, usize)> = edges.iter().copied().filter(|&(a, b)| a < n && b < n && a != b).collect();
    match rule.weights(n, &valid) {
        Ok(w) => w.own.into_iter().zip(w.neighbours).collect(),
        Err(_) => vec![(1.0, Vec::new()); n],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes() {
        assert_eq!(TopologySpec::Complete.edges(0, 3), vec![(0, 1), (0, 2), (1, 2)]);
        assert_eq!(TopologySpec::Ring.edges(0, 4), vec![(0, 1), (0, 3), (1, 2), (2, 3)]);
        // a ring of two is one edge
        assert_eq!(TopologySpec::Ring.edges(0, 2), vec![(0, 1)]);
        assert_eq!(TopologySpec::Switching.edges(1, 4), vec![(0, 1), (0, 2), (1, 2), (1, 3), (2, 3)]);
        assert_eq!(TopologySpec::Switching.edges(2, 4), TopologySpec::Ring.edges(0, 4));
    }

    #[test]
    fn scripts() {
        let s = TopologySpec::Script(vec![
            ScriptSegment { from_step: 0, edges: vec![[1, 0]] },
            ScriptSegment { from_step: 5, edges: vec![[1, 2], [0, 2]] },
        ]);
        assert!(s.validate(3).is_ok());
        assert_eq!(s.edges(4, 3), vec![(0, 1)]);
        assert_eq!(s.edges(5, 3), vec![(0, 2), (1, 2)]);
        assert!(s.validate(2).is_err());
        let bad = TopologySpec::Script(vec![ScriptSegment { from_step: 1, edges: vec![] }]);
        assert!(bad.validate(3).is_err());
    }

    #[test]
    fn metropolis_hand_values() {
        // path 0 — 1 — 2: d = (1, 2, 1); w01 = w12 = 1/3; w00 = w22 = 2/3; w11 = 1/3
        let w = consensus_weights(dmv_agent::WeightRule::Metropolis, 3, &[(0, 1), (1, 2)]);
        assert_eq!(w[0].1, vec![(1, 1.0 / 3.0)]);
        assert!((w[0].0 - 2.0 / 3.0).abs() < 1e-15);
        assert!((w[1].0 - 1.0 / 3.0).abs() < 1e-15);
        assert_eq!(w[1].1, vec![(0, 1.0 / 3.0), (2, 1.0 / 3.0)]);
        // rows sum to one and the matrix is symmetric
        let e = TopologySpec::Switching.edges(1, 7);
        let w = consensus_weights(dmv_agent::WeightRule::Metropolis, 7, &e);
        for (i, (own, row)) in w.iter().enumerate() {
            assert!((own + row.iter().map(|x| x.1).sum::<f64>() - 1.0).abs() < 1e-15);
            for &(j, wij) in row {
                assert_eq!(w[j].1.iter().find(|x| x.0 == i).unwrap().1, wij);
            }
        }
    }

    #[test]
    fn dead_vehicles_drop_out() {
        let e = restrict(&TopologySpec::Ring.edges(0, 4), &[true, true, false, true]);
        assert_eq!(e, vec![(0, 1), (0, 3)]);
        assert_eq!(neighbours(&e, 0), vec![1, 3]);
        assert!(neighbours(&e, 2).is_empty());
    }
}
