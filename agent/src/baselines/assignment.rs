//! Gated 2-D assignment \[76\]: the optimal one-to-one matching of two sets (measurements and
//! landmarks, or two vehicles' landmarks) that minimises the sum of squared Mahalanobis
//! distances, where a pair outside the gate costs the same as leaving both unmatched.
//!
//! Formally, with the capped cost `c_ij = min(d²_ij, g)`, the matching of the smaller set into
//! the larger one that minimises `Σ c_ij` is found, and matched pairs with `d² ≥ g` are then
//! dropped. Since every ungated pair costs exactly `g`, pairs in different connected components
//! of the gated bipartite graph never interact, so each component is solved on its own with
//! `lsap` (the exact solver already used for OSPA, see [`crate::metrics`]). Components are small
//! in practice (a landmark gates with one or two others), so this is near linear where a dense
//! solve on all landmarks would be cubic.

/// The optimal gated assignment of rows `0..rows` to columns `0..cols`, given the gated pairs
/// `(i, j, d²)` (pairs not listed, and pairs with `d²` not below `gate`, are outside the gate).
/// Returns, for each row, its column. Deterministic: the result does not depend on the order of
/// `pairs` beyond ties between equal total costs, which `lsap` breaks by index.
#[must_use]
pub fn gated_assignment(rows: usize, cols: usize, gate: f64, pairs: &[(usize, usize, f64)]) -> Vec<Option<usize>> {
    let mut out = vec![None; rows];
    let gated: Vec<(usize, usize, f64)> =
        pairs.iter().copied().filter(|&(i, j, d)| i < rows && j < cols && d < gate && d.is_finite()).collect();
    if gated.is_empty() {
        return out;
    }
    // Union-find over rows 0..rows and columns rows..rows+cols.
    let mut parent: Vec<usize> = (0..rows + cols).collect();
    fn find(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    for &(i, j, _) in &gated {
        let (a, b) = (find(&mut parent, i), find(&mut parent, rows + j));
        if a != b {
            parent[a.max(b)] = a.min(b);
        }
    }
    // Group the gated pairs by component, in order of the component's smallest node.
    let mut roots: Vec<usize> = Vec::new();
    let mut groups: Vec<Vec<(usize, usize, f64)>> = Vec::new();
    for &(i, j, d) in &gated {
        let root = find(&mut parent, i);
        let g = match roots.iter().position(|&r| r == root) {
            Some(g) => g,
            None => {
                roots.push(root);
                groups.push(Vec::new());
                groups.len() - 1
            }
        };
        groups[g].push((i, j, d));
    }
    for group in groups {
        let mut ri: Vec<usize> = group.iter().map(|p| p.0).collect();
        let mut cj: Vec<usize> = group.iter().map(|p| p.1).collect();
        ri.sort_unstable();
        ri.dedup();
        cj.sort_unstable();
        cj.dedup();
        let (n, m) = (ri.len(), cj.len());
        let mut cost = vec![gate; n * m];
        for &(i, j, d) in &group {
            let (a, b) = (ri.binary_search(&i).unwrap_or(0), cj.binary_search(&j).unwrap_or(0));
            cost[a * m + b] = cost[a * m + b].min(d);
        }
        // Finite costs: lsap cannot fail; an error would leave this component unmatched.
        if let Ok((r, c)) = lsap::solve(n, m, &cost, false) {
            for (a, b) in r.into_iter().zip(c) {
                if cost[a * m + b] < gate {
                    out[ri[a]] = Some(cj[b]);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn total(assign: &[Option<usize>], pairs: &[(usize, usize, f64)], gate: f64) -> f64 {
        let matched: f64 = assign
            .iter()
            .enumerate()
            .filter_map(|(i, c)| c.map(|j| pairs.iter().find(|p| p.0 == i && p.1 == j).unwrap().2))
            .sum();
        let unmatched = assign.iter().filter(|c| c.is_none()).count() as f64;
        matched + gate * unmatched
    }

    /// Greedy nearest neighbour takes (0,0) at cost 1 and then (1,1) at 8: 9 in all; the
    /// assignment takes (0,1) and (1,0): 2 + 2 = 4.
    #[test]
    fn beats_greedy_by_hand() {
        let pairs = [(0, 0, 1.0), (0, 1, 2.0), (1, 0, 2.0), (1, 1, 8.0)];
        assert_eq!(gated_assignment(2, 2, 9.0, &pairs), vec![Some(1), Some(0)]);
    }

    /// A pair at or beyond the gate is never matched; rows and columns without pairs stay free.
    #[test]
    fn gate_and_empty() {
        assert_eq!(gated_assignment(2, 1, 9.0, &[(0, 0, 9.0), (1, 0, 3.0)]), vec![None, Some(0)]);
        assert_eq!(gated_assignment(3, 0, 9.0, &[]), vec![None; 3]);
        assert_eq!(gated_assignment(1, 1, 9.0, &[(0, 0, f64::NAN)]), vec![None]);
    }

    /// Brute force over every partial matching of the capped problem.
    fn brute(rows: usize, cols: usize, gate: f64, pairs: &[(usize, usize, f64)]) -> f64 {
        fn go(i: usize, rows: usize, used: &mut Vec<bool>, gate: f64, cost: &dyn Fn(usize, usize) -> f64) -> f64 {
            if i == rows {
                return 0.0;
            }
            let mut best = gate + go(i + 1, rows, used, gate, cost);
            for j in 0..used.len() {
                if !used[j] {
                    used[j] = true;
                    best = best.min(cost(i, j) + go(i + 1, rows, used, gate, cost));
                    used[j] = false;
                }
            }
            best
        }
        let cost = |i: usize, j: usize| {
            pairs.iter().filter(|p| p.0 == i && p.1 == j).map(|p| p.2.min(gate)).fold(gate, f64::min)
        };
        go(0, rows, &mut vec![false; cols], gate, &cost)
    }

    proptest! {
        /// The componentwise solution has the optimal capped total (1e-9) and is one-to-one.
        #[test]
        fn optimal_and_one_to_one(rows in 0usize..5, cols in 0usize..5,
                                  raw in prop::collection::vec((0usize..5, 0usize..5, 0.0..12.0f64), 0..14)) {
            let mut pairs: Vec<(usize, usize, f64)> = Vec::new();
            for (i, j, d) in raw {
                if i < rows && j < cols && !pairs.iter().any(|p| p.0 == i && p.1 == j) {
                    pairs.push((i, j, d));
                }
            }
            let a = gated_assignment(rows, cols, 9.0, &pairs);
            let mut used: Vec<usize> = a.iter().flatten().copied().collect();
            let n = used.len();
            used.sort_unstable();
            used.dedup();
            prop_assert_eq!(used.len(), n);
            prop_assert!((total(&a, &pairs, 9.0) - brute(rows, cols, 9.0, &pairs)).abs() < 1e-9);
        }
    }
}
