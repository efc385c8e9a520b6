//! Consensus weights π^rs for the consensus steps (19) and (30) on an undirected communication
//! graph, by one of the two rules of Remark 1 ([`WeightRule`]): Metropolis weights \[64\] (the
//! default) or `Π = I − εΛ` \[65\], the latter also with ε given per time step and split over
//! the L iterations (not in the paper). All make the weight matrix Π symmetric and doubly
//! stochastic, so that on a connected graph Π is primitive and repeated consensus converges to
//! the unweighted KLA (20), (32)-(33).

use serde::{Deserialize, Serialize};

/// A communication graph that cannot be given consensus weights.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TopologyError {
    /// An edge joins a vehicle to itself; π^rr is not an edge weight.
    #[error("edge #{index} ({vertex}, {vertex}) is a self-loop")]
    SelfLoop { index: usize, vertex: usize },
    /// An edge names a vehicle id outside `0..n`.
    #[error("edge #{index} names vehicle {vertex}, but there are only {n} vehicles (ids 0..{n})")]
    OutOfRange { index: usize, vertex: usize, n: usize },
    /// The Laplacian rule's ε times a vehicle's degree is 1 or more, so its own weight
    /// π^rr = 1 − ε d_r would not be positive.
    #[error("vehicle {vertex} has {degree} neighbours: with epsilon = {epsilon} its own weight 1 - epsilon x {degree} is not positive")]
    EpsilonTooLarge { vertex: usize, degree: usize, epsilon: f64 },
    /// The Laplacian rule's ε is not a positive finite number.
    #[error("the laplacian epsilon must be positive and finite, got {epsilon}")]
    BadEpsilon { epsilon: f64 },
}

/// How the consensus weights follow from the links (Remark 1). In a scenario file:
/// `consensus_weights = "metropolis"` (the default), `consensus_weights = { laplacian = ε }` or
/// `consensus_weights = { laplacian_per_step = ε }`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WeightRule {
    /// Metropolis weights \[64\]: `π^rs = 1 / (1 + max(d_r, d_s))` ([`metropolis_weights`]).
    #[default]
    Metropolis,
    /// `Π = I − εΛ` \[65\], Λ the graph Laplacian: `π^rs = ε` for every neighbour and
    /// `π^rr = 1 − ε d_r` ([`laplacian_weights`]). A small ε pulls a vehicle's map less far
    /// towards a neighbour's per consensus iteration.
    Laplacian(f64),
    /// The Laplacian rule with ε given per time step rather than per iteration (not in the
    /// paper): each of a step's L consensus iterations takes `Π = I − (ε/L)Λ`
    /// ([`Self::per_iteration`]), so that to first order in ε the step's product
    /// `Π^L ≈ I − εΛ` pulls a vehicle's map as far towards its neighbours whatever L, and a
    /// larger L carries information further (more hops) instead of pulling harder. A team
    /// resolves it with its L before it computes weights; [`Self::weights`] alone gives the
    /// weights of a step of one iteration.
    LaplacianPerStep(f64),
}

/// "Metropolis weights", "Laplacian weights, ε = 0.0625" or "Laplacian weights, ε = 0.0625 per
/// step", as reports name the rule.
impl std::fmt::Display for WeightRule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Metropolis => write!(f, "Metropolis weights"),
            Self::Laplacian(eps) => write!(f, "Laplacian weights, ε = {eps}"),
            Self::LaplacianPerStep(eps) => write!(f, "Laplacian weights, ε = {eps} per step"),
        }
    }
}

impl WeightRule {
    /// The weights of the graph on vehicles `0..n` with these edges.
    ///
    /// # Errors
    /// As [`metropolis_weights`] and [`laplacian_weights`].
    pub fn weights(&self, n: usize, edges: &[(usize, usize)]) -> Result<ConsensusWeights, TopologyError> {
        match *self {
            Self::Metropolis => metropolis_weights(n, edges),
            Self::Laplacian(epsilon) | Self::LaplacianPerStep(epsilon) => laplacian_weights(n, edges, epsilon),
        }
    }

    /// The rule of each of a step's `consensus_steps` iterations: [`Self::LaplacianPerStep`]
    /// becomes `Laplacian(ε / L)` (unchanged for L ≤ 1); the per-iteration rules are returned
    /// as they are.
    #[must_use]
    pub fn per_iteration(self, consensus_steps: usize) -> Self {
        match self {
            Self::LaplacianPerStep(epsilon) => Self::Laplacian(epsilon / consensus_steps.max(1) as f64),
            rule => rule,
        }
    }

    /// Whether the rule gives valid weights on every graph of `n` vehicles: for the Laplacian
    /// rule, `0 < ε` and `ε (n − 1) < 1` (a vehicle linked to all the others keeps a positive
    /// own weight). The message names the bound.
    ///
    /// # Errors
    /// The reason, for a scenario loader to report with the field's position.
    pub fn validate(&self, n: usize) -> Result<(), String> {
        match *self {
            Self::Metropolis => Ok(()),
            Self::Laplacian(e) | Self::LaplacianPerStep(e) if !(e > 0.0 && e * (n.saturating_sub(1) as f64) < 1.0) => {
                Err(format!(
                    "laplacian epsilon must be above 0 and below 1 / (vehicles - 1) = 1 / {} for {n} vehicles, got {e}",
                    n.saturating_sub(1)
                ))
            }
            Self::Laplacian(_) | Self::LaplacianPerStep(_) => Ok(()),
        }
    }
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
    let adjacency = adjacency(n, edges)?;
    let degree: Vec<usize> = adjacency.iter().map(Vec::len).collect();
    let neighbours: Vec<Vec<(usize, f64)>> = adjacency
        .iter()
        .enumerate()
        .map(|(r, row)| row.iter().map(|&s| (s, 1.0 / (1.0 + degree[r].max(degree[s]) as f64))).collect())
        .collect();
    let own = neighbours.iter().map(|row| 1.0 - row.iter().map(|&(_, w)| w).sum::<f64>()).collect();
    Ok(ConsensusWeights { own, neighbours })
}

/// The weights `Π = I − εΛ` \[65\] for the undirected graph on vehicles `0..n`: `π^rs = ε` for
/// each edge (r, s) and `π^rr = 1 − ε d_r`. Duplicates and orientations count as one edge, as
/// in [`metropolis_weights`].
///
/// # Errors
/// As [`metropolis_weights`]; [`TopologyError::BadEpsilon`] unless `ε` is positive and finite;
/// [`TopologyError::EpsilonTooLarge`] when `ε d_r ≥ 1` for some vehicle of this graph
/// ([`WeightRule::validate`] rules that out for every graph of a team).
pub fn laplacian_weights(n: usize, edges: &[(usize, usize)], epsilon: f64) -> Result<ConsensusWeights, TopologyError> {
    if !(epsilon > 0.0 && epsilon.is_finite()) {
        return Err(TopologyError::BadEpsilon { epsilon });
    }
    let adjacency = adjacency(n, edges)?;
    if let Some((vertex, row)) = adjacency.iter().enumerate().find(|(_, row)| epsilon * row.len() as f64 >= 1.0) {
        return Err(TopologyError::EpsilonTooLarge { vertex, degree: row.len(), epsilon });
    }
    let neighbours: Vec<Vec<(usize, f64)>> =
        adjacency.iter().map(|row| row.iter().map(|&s| (s, epsilon)).collect()).collect();
    let own = adjacency.iter().map(|row| 1.0 - epsilon * row.len() as f64).collect();
    Ok(ConsensusWeights { own, neighbours })
}

/// The sorted, deduplicated neighbour list of every vehicle.
fn adjacency(n: usize, edges: &[(usize, usize)]) -> Result<Vec<Vec<usize>>, TopologyError> {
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
    Ok(adjacency)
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

    #[test]
    fn laplacian_hand_values() {
        // Path 0-1-2-3 with ε = 0.2: every edge 0.2; π^00 = π^33 = 0.8, π^11 = π^22 = 0.6.
        let w = laplacian_weights(4, &[(0, 1), (2, 1), (1, 2), (3, 2), (1, 0)], 0.2).unwrap();
        assert_eq!(w.neighbours[1], vec![(0, 0.2), (2, 0.2)]);
        assert_eq!(w.neighbours[3], vec![(2, 0.2)]);
        assert!((w.own[0] - 0.8).abs() < 1e-15 && (w.own[1] - 0.6).abs() < 1e-15);
        // Through the rule, and Metropolis through it is metropolis_weights.
        assert_eq!(WeightRule::Laplacian(0.2).weights(4, &[(0, 1), (1, 2), (2, 3)]).unwrap(), w);
        let edges = [(0, 1), (0, 2), (0, 3)];
        assert_eq!(WeightRule::Metropolis.weights(4, &edges), metropolis_weights(4, &edges));
        // Star with centre 0 and ε = 1/3: the centre's own weight 1 − 3/3 = 0 is refused.
        let e = laplacian_weights(4, &edges, 1.0 / 3.0).unwrap_err();
        assert_eq!(e, TopologyError::EpsilonTooLarge { vertex: 0, degree: 3, epsilon: 1.0 / 3.0 });
        assert!(e.to_string().contains("vehicle 0 has 3 neighbours"), "{e}");
        assert_eq!(
            laplacian_weights(3, &[(0, 3)], 0.1).unwrap_err(),
            TopologyError::OutOfRange { index: 0, vertex: 3, n: 3 }
        );
        for bad in [0.0, -0.1, f64::NAN, f64::INFINITY] {
            assert!(matches!(laplacian_weights(2, &[], bad), Err(TopologyError::BadEpsilon { .. })), "{bad}");
        }
    }

    #[test]
    fn laplacian_epsilon_is_validated_for_the_team_size() {
        assert!(WeightRule::Metropolis.validate(8).is_ok());
        assert!(WeightRule::Laplacian(0.3).validate(4).is_ok());
        // 4 vehicles: a vehicle may have 3 neighbours, so ε < 1/3
        let e = WeightRule::Laplacian(1.0 / 3.0).validate(4).unwrap_err();
        assert!(e.contains("below 1 / (vehicles - 1) = 1 / 3"), "{e}");
        for bad in [0.0, -0.1, f64::NAN, f64::INFINITY] {
            assert!(WeightRule::Laplacian(bad).validate(4).is_err(), "{bad}");
        }
    }

    #[test]
    fn weight_rule_serde_forms() {
        #[derive(Deserialize)]
        struct T {
            w: WeightRule,
        }
        let t: T = toml::from_str("w = \"metropolis\"").unwrap();
        assert_eq!(t.w, WeightRule::Metropolis);
        let t: T = toml::from_str("w = { laplacian = 0.0625 }").unwrap();
        assert_eq!(t.w, WeightRule::Laplacian(0.0625));
        let t: T = toml::from_str("w = { laplacian_per_step = 0.0625 }").unwrap();
        assert_eq!(t.w, WeightRule::LaplacianPerStep(0.0625));
        assert!(toml::from_str::<T>("w = \"laplace\"").is_err());
        // and as reports name them
        assert_eq!(WeightRule::Metropolis.to_string(), "Metropolis weights");
        assert_eq!(WeightRule::Laplacian(0.0625).to_string(), "Laplacian weights, ε = 0.0625");
        assert_eq!(WeightRule::LaplacianPerStep(0.0625).to_string(), "Laplacian weights, ε = 0.0625 per step");
    }

    /// ε per step, split over the L iterations: ε = 0.0625 at L = 2 is 0.03125 per iteration,
    /// L = 0 and 1 keep ε; the per-iteration rules ignore L. On the path 0-1-2 with ε = 0.2
    /// per step and L = 2, one iteration is Π = I − 0.1 Λ, and the step's Π² is I − 0.2 Λ +
    /// 0.01 Λ²: π^02 = 0.01 Λ²_02 = 0.01, π^01 = 0.2 + 0.01 Λ²_01 = 0.2 − 0.03 = 0.17 and
    /// π^00 = 1 − 0.2 + 0.02 = 0.82, the one-iteration step's weights to first order.
    #[test]
    fn per_step_laplacian_splits_epsilon_over_the_iterations() {
        let rule = WeightRule::LaplacianPerStep(0.0625);
        assert_eq!(rule.per_iteration(2), WeightRule::Laplacian(0.03125));
        assert_eq!(rule.per_iteration(1), WeightRule::Laplacian(0.0625));
        assert_eq!(rule.per_iteration(0), WeightRule::Laplacian(0.0625));
        assert_eq!(WeightRule::Laplacian(0.0625).per_iteration(4), WeightRule::Laplacian(0.0625));
        assert_eq!(WeightRule::Metropolis.per_iteration(3), WeightRule::Metropolis);
        let edges = [(0, 1), (1, 2)];
        assert_eq!(rule.weights(3, &edges), WeightRule::Laplacian(0.0625).weights(3, &edges));
        let pi = WeightRule::LaplacianPerStep(0.2).per_iteration(2).weights(3, &edges).unwrap().to_dense();
        let square: Vec<Vec<f64>> =
            (0..3).map(|r| (0..3).map(|s| (0..3).map(|k| pi[r][k] * pi[k][s]).sum()).collect()).collect();
        assert!((square[0][2] - 0.01).abs() < 1e-15, "{square:?}");
        assert!((square[0][1] - 0.17).abs() < 1e-15, "{square:?}");
        assert!((square[0][0] - 0.82).abs() < 1e-15, "{square:?}");
        assert!(WeightRule::LaplacianPerStep(0.5).validate(4).is_err());
        assert!(WeightRule::LaplacianPerStep(0.3).validate(4).is_ok());
    }

    /// Π of either rule is symmetric, non-negative with a positive diagonal, and doubly
    /// stochastic (rows and columns sum to 1 within 1e-12), with positive entries exactly on
    /// the links.
    #[allow(clippy::needless_range_loop)] // Π is indexed as a matrix on purpose
    fn check_doubly_stochastic(w: &ConsensusWeights, n: usize, edges: &[(usize, usize)]) -> Result<(), TestCaseError> {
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
        Ok(())
    }

    proptest! {
        /// The Laplacian rule with any ε that [`WeightRule::validate`] accepts for n vehicles.
        #[test]
        fn laplacian_is_doubly_stochastic(n in 1usize..12, share in 0.01f64..0.99, raw in prop::collection::vec((0usize..12, 0usize..12), 0..40)) {
            let edges: Vec<(usize, usize)> = raw.into_iter().map(|(a, b)| (a % n, b % n)).filter(|(a, b)| a != b).collect();
            let epsilon = share / n.saturating_sub(1).max(1) as f64;
            prop_assert!(WeightRule::Laplacian(epsilon).validate(n).is_ok());
            let w = WeightRule::Laplacian(epsilon).weights(n, &edges).unwrap();
            check_doubly_stochastic(&w, n, &edges)?;
        }

        /// Metropolis weights for random graphs with duplicate edges.
        #[test]
        fn metropolis_is_doubly_stochastic(n in 1usize..12, raw in prop::collection::vec((0usize..12, 0usize..12), 0..40)) {
            let edges: Vec<(usize, usize)> = raw.into_iter().map(|(a, b)| (a % n, b % n)).filter(|(a, b)| a != b).collect();
            let w = metropolis_weights(n, &edges).unwrap();
            check_doubly_stochastic(&w, n, &edges)?;
        }
    }

    /// Repeated consensus (19) on a path of 4 vehicles with either weight rule converges to the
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
        // Both rules (Laplacian ε = 0.25: Π's second eigenvalue 1 − 0.25 (2 − √2) ≈ 0.85,
        // so 200 steps leave ~1e-14 of the spread) reach the same limit.
        for rule in [WeightRule::Metropolis, WeightRule::Laplacian(0.25)] {
            let maps = consensus_200(&cfg, &start, delta, &rule.weights(4, &[(0, 1), (1, 2), (2, 3)]).unwrap());
            check_kla(&start, &maps);
        }
    }

    fn consensus_200(cfg: &FusionConfig, start: &[Component], delta: f64, weights: &ConsensusWeights) -> Vec<GmMap> {
        let mut maps: Vec<GmMap> =
            start.iter().map(|c| GmMap { components: vec![*c], delta, viewpoint: None }).collect();
        for _ in 0..200 {
            let prev = maps.clone();
            maps = (0..4)
                .map(|r| {
                    let nb: Vec<(f64, &GmMap)> = weights.neighbours[r].iter().map(|&(s, w)| (w, &prev[s])).collect();
                    Neighbourhood::new(weights.own[r], &nb, *cfg).fuse(&prev[r])
                })
                .collect();
        }
        maps
    }

    /// The maps hold one component each, the KLA of `start` within 1e-9 relative.
    fn check_kla(start: &[Component], maps: &[GmMap]) {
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
