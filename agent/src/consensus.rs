//! Consensus weights π^rs for the consensus steps (19) and (30): Metropolis weights \[64\] on an
//! undirected communication graph. They make the weight matrix Π symmetric and doubly
//! stochastic, so that on a connected graph Π is primitive and repeated consensus converges to
//! the unweighted KLA (20), (32)-(33) (Remark 1).

/// A communication graph that cannot be given consensus weights.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TopologyError {
    /// An edge joins a vehicle to itself; π^rr is not an edge weight.
    #[error("edge #{index} ({vertex}, {vertex}) is a self-loop")]
    SelfLoop { index: usize, vertex: usize },
    /// An edge names a vehicle id outside `0..n`.
    #[error("edge #{index} names vehicle {vertex}, but there are only {n} vehicles (ids 0..{n})")]
    OutOfRange { index: usize, vertex: usize, n: usize },
}

/// The consensus weights of every vehicle, as used by (19)/(30): vehicle r fuses its own map
/// with weight `own[r]` = π^rr and neighbour s's map with weight π^rs, listed in
/// `neighbours[r]` as `(s, π^rs)` sorted by s (r itself not included). Each row sums to one.
///
/// A struct rather than a bare neighbour list, so the self weight (which the caller needs for
/// [`crate::fusion::Neighbourhood::new`]) is computed once, here, and cannot drift from the rule.
#[derive(Clone, Debug, PartialEq)]
pub struct ConsensusWeights {
    /// π^rr for each vehicle r.
    pub own: Vec<f64>,
    /// `(s, π^rs)` for each neighbour s of r, sorted by s.
    pub neighbours: Vec<Vec<(usize, f64)>>,
}

impl ConsensusWeights {
    /// Number of vehicles.
    #[must_use]
    pub fn len(&self) -> usize {
        self.own.len()
    }

    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.own.is_empty()
    }

    /// The entry π^rs of the weight matrix Π (0 for non-neighbours); `r`, `s` must be `< len()`.
    #[must_use]
    pub fn weight(&self, r: usize, s: usize) -> f64 {
        if r == s {
            return self.own[r];
        }
        let row = &self.neighbours[r];
        row.binary_search_by_key(&s, |&(j, _)| j).map_or(0.0, |p| row[p].1)
    }

    /// The dense weight matrix Π, row r = vehicle r.
    #[must_use]
    pub fn to_dense(&self) -> Vec<Vec<f64>> {
        (0..self.len()).map(|r| (0..self.len()).map(|s| self.weight(r, s)).collect()).collect()
    }
}

/// Metropolis weights \[64\] for the undirected graph on vehicles `0..n` with the given edges:
/// `π^rs = 1 / (1 + max(d_r, d_s))` for each edge (r, s), where d is the degree, and
/// `π^rr = 1 − Σ_s π^rs` (≥ 1/(1 + d_r) > 0). Duplicate edges and both orientations (a, b),
/// (b, a) count as one edge. An isolated vehicle gets π^rr = 1.
pub fn metropolis_weights(n: usize, edges: &[(usize, usize)]) -> Result<ConsensusWeights, TopologyError> {
    let mut adjacency: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (index, &(a, b)) in edges.iter().enumerate() {
        for vertex in [a, b] {
            if vertex >= n {
                return Err(TopologyError::OutOfRange { index, vertex, n });
            }
        }
        if a == b {
            return Err(TopologyError::SelfLoop { index, vertex: a });
        }
        adjacency[a].push(b);
        adjacency[b].push(a);
    }
    for row in &mut adjacency {
        row.sort_unstable();
        row.dedup();
    }
    let degree: Vec<usize> = adjacency.iter().map(Vec::len).collect();
    let neighbours: Vec<Vec<(usize, f64)>> = adjacency
        .iter()
        .enumerate()
        .map(|(r, row)| row.iter().map(|&s| (s, 1.0 / (1.0 + degree[r].max(degree[s]) as f64))).collect())
        .collect();
    let own = neighbours.iter().map(|row| 1.0 - row.iter().map(|&(_, w)| w).sum::<f64>()).collect();
    Ok(ConsensusWeights { own, neighbours })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fusion::{FusionConfig, Neighbourhood};
    use crate::gaussian::Component;
    use crate::gm::{GmMap, ReducerConfig};
    use nalgebra::{Matrix2, Vector2};
    use proptest::prelude::*;
    use std::f64::consts::PI;

    #[test]
    fn path_graph_hand_values() {
        // Path 0-1-2-3: degrees 1, 2, 2, 1, so every edge has 1/(1 + 2) = 1/3;
        // π^00 = π^33 = 2/3, π^11 = π^22 = 1/3. Edges given twice and reversed count once.
        let w = metropolis_weights(4, &[(0, 1), (2, 1), (1, 2), (3, 2), (1, 0)]).unwrap();
        let third = 1.0 / 3.0;
        assert_eq!(w.neighbours[0], vec![(1, third)]);
        assert_eq!(w.neighbours[1], vec![(0, third), (2, third)]);
        assert_eq!(w.neighbours[2], vec![(1, third), (3, third)]);
        assert!((w.own[0] - 2.0 / 3.0).abs() < 1e-15 && (w.own[1] - third).abs() < 1e-15);
        assert_eq!(w.weight(0, 3), 0.0);
        // Star with centre 0 and 3 leaves: every edge 1/4, centre 1/4, leaves 3/4.
        let w = metropolis_weights(4, &[(0, 1), (0, 2), (0, 3)]).unwrap();
        assert!((w.own[0] - 0.25).abs() < 1e-15 && (w.own[2] - 0.75).abs() < 1e-15);
        // Isolated vehicle.
        let w = metropolis_weights(2, &[]).unwrap();
        assert_eq!(w.own, vec![1.0, 1.0]);
        assert!(w.neighbours.iter().all(Vec::is_empty));
    }

    #[test]
    fn bad_edges_are_errors() {
        assert_eq!(metropolis_weights(3, &[(0, 1), (2, 2)]), Err(TopologyError::SelfLoop { index: 1, vertex: 2 }));
        let e = metropolis_weights(3, &[(0, 3)]).unwrap_err();
        assert_eq!(e, TopologyError::OutOfRange { index: 0, vertex: 3, n: 3 });
        assert!(e.to_string().contains("vehicle 3"));
    }

    proptest! {
        /// Π is symmetric, non-negative with a positive diagonal, and doubly stochastic (rows
        /// and columns sum to 1 within 1e-12) for random graphs with duplicate edges.
        #[test]
        #[allow(clippy::needless_range_loop)] // Π is indexed as a matrix on purpose
        fn metropolis_is_doubly_stochastic(n in 1usize..12, raw in prop::collection::vec((0usize..12, 0usize..12), 0..40)) {
            let edges: Vec<(usize, usize)> = raw.into_iter().map(|(a, b)| (a % n, b % n)).filter(|(a, b)| a != b).collect();
            let w = metropolis_weights(n, &edges).unwrap();
            let p = w.to_dense();
            for r in 0..n {
                prop_assert!(p[r][r] > 0.0);
                prop_assert!((p[r].iter().sum::<f64>() - 1.0).abs() < 1e-12);
                prop_assert!(((0..n).map(|q| p[q][r]).sum::<f64>() - 1.0).abs() < 1e-12);
                for s in 0..n {
                    prop_assert!(p[r][s] >= 0.0);
                    prop_assert_eq!(p[r][s], p[s][r]);
                    let linked = edges.contains(&(r, s)) || edges.contains(&(s, r));
                    prop_assert_eq!(r != s && p[r][s] > 0.0, linked);
                }
                prop_assert!(w.neighbours[r].windows(2).all(|x| x[0].0 < x[1].0));
            }
        }
    }

    /// Repeated consensus (19) on a path of 4 vehicles with Metropolis weights converges to the
    /// KLA (33). Each vehicle holds one component near the same point. For single Gaussians
    /// every step is exact (all pairs gated), and in natural parameters
    /// `α N(m; μ, P) = exp(c − ½ mᵀ Ω m + ηᵀ m)`, `Ω = P⁻¹`, `η = Ω μ`,
    /// `c = ln α − ½ ln det(2πP) − ½ μᵀ Ω μ`, a consensus step is the linear map Π on (c, η, Ω).
    /// So the limit has the averages `Ω̄`, `η̄`, `c̄`: covariance `Ω̄⁻¹` (information-weighted),
    /// mean `Ω̄⁻¹ η̄`, and weight `exp(c̄ + ½ η̄ᵀ Ω̄⁻¹ η̄) det(2π Ω̄⁻¹)^½` (the geometric-mean-like
    /// limit; for equal μ and P it is `(Π α_r)^{1/4}`). Π's second eigenvalue here is
    /// `1/3 + 2/3 cos(π/4) ≈ 0.80`, so after 200 steps the error is ~1e-19 of the initial spread;
    /// tolerance 1e-9 relative covers the rounding of 200 chained steps.
    #[test]
    fn repeated_consensus_converges_to_the_kla() {
        let reducer = ReducerConfig { prune_threshold: 1e-5, merge_threshold: 2.5, max_components: 100 };
        // Remark 4 off: means converge, and a zero-distance pair would be copied (frozen) rather
        // than fused although weights and covariances still differ.
        let cfg = FusionConfig {
            gate: 5.0,
            consensus_epsilon: -1.0,
            reducer,
            pairing: crate::fusion::Pairing::OneToOne,
            own_unmatched: crate::fusion::OwnUnmatched::Scaled,
            keep_min_weight: 0.0,
            scope: None,
            import_min_weight: None,
            flat: None,
        };
        let delta = 1e-4;
        let start = [
            Component::new(0.8, Vector2::new(10.0, 5.0), Matrix2::new(1.0, 0.2, 0.2, 0.6)),
            Component::new(1.6, Vector2::new(10.3, 5.1), Matrix2::new(2.0, -0.4, -0.4, 1.5)),
            Component::new(0.4, Vector2::new(9.8, 4.8), Matrix2::new(0.5, 0.0, 0.0, 0.5)),
            Component::new(1.1, Vector2::new(10.1, 5.2), Matrix2::new(3.0, 1.0, 1.0, 1.2)),
        ];
        let weights = metropolis_weights(4, &[(0, 1), (1, 2), (2, 3)]).unwrap();
        let mut maps: Vec<GmMap> =
            start.iter().map(|c| GmMap { components: vec![*c], delta, viewpoint: None }).collect();
        for _ in 0..200 {
            let prev = maps.clone();
            maps = (0..4)
                .map(|r| {
                    let nb: Vec<(f64, &GmMap)> = weights.neighbours[r].iter().map(|&(s, w)| (w, &prev[s])).collect();
                    Neighbourhood::new(weights.own[r], &nb, cfg).fuse(&prev[r])
                })
                .collect();
        }
        // The KLA in natural parameters.
        let info: Vec<Matrix2<f64>> = start.iter().map(|c| c.cov.try_inverse().unwrap()).collect();
        let omega = info.iter().sum::<Matrix2<f64>>() / 4.0;
        let eta = start.iter().zip(&info).map(|(c, o)| o * c.mean).sum::<Vector2<f64>>() / 4.0;
        let cbar = start
            .iter()
            .zip(&info)
            .map(|(c, o)| {
                c.weight.ln() - 0.5 * (4.0 * PI * PI * c.cov.determinant()).ln() - 0.5 * c.mean.dot(&(o * c.mean))
            })
            .sum::<f64>()
            / 4.0;
        let q = omega.try_inverse().unwrap();
        let mean = q * eta;
        let weight = (cbar + 0.5 * eta.dot(&(q * eta))).exp() * (4.0 * PI * PI * q.determinant()).sqrt();
        for (r, m) in maps.iter().enumerate() {
            assert_eq!(m.len(), 1, "vehicle {r}: {m:?}");
            let c = m.components[0];
            assert!((c.weight - weight).abs() < 1e-9 * weight, "vehicle {r}: weight {} vs {weight}", c.weight);
            assert!((c.mean - mean).norm() < 1e-9 * mean.norm(), "vehicle {r}: mean {} vs {mean}", c.mean);
            assert!((c.cov - q).norm() < 1e-9 * q.norm(), "vehicle {r}: cov {} vs {q}", c.cov);
        }
        // Sanity on the limit: the weight lies between the smallest and largest initial weight.
        assert!(weight > 0.4 && weight < 1.6, "{weight}");
    }
}
