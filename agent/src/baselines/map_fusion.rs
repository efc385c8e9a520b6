//! Consensus on feature maps (Appendix C, eq. (81)-(82)): vehicle r fuses each landmark of its
//! map with the matching landmarks of its neighbours' MAP maps in information form,
//!
//! `P = [π^rr P_r⁻¹ + Σ_s π^rs P_s⁻¹]⁻¹` (81), `m = P [π^rr P_r⁻¹ m_r + Σ_s π^rs P_s⁻¹ m_s]` (82),
//!
//! and takes the neighbours' landmarks it does not have as they are
//! (`M̂ = M̂^c ∪ M̃^{r,i} ∪ M̃^s`).
//!
//! What had to be inferred:
//! - (82) as printed lacks the leading `P` of (81); without it m is an information vector, not
//!   a position, so the fused mean is `P` times the bracket (the covariance-intersection form
//!   of the consensus on Gaussians, which (81) is the covariance of).
//! - Appendix C writes the sum over all neighbours, but a landmark is often held by only some of
//!   them. The weights of the vehicles that hold it (r and the matched neighbours) are
//!   renormalised to sum to one, so a landmark held by r alone is unchanged and the fused
//!   covariance of identical estimates is that estimate (fuse(a, a) = a); a landmark held only
//!   by neighbours is fused among them with their renormalised weights.
//! - Matching: by label with known association (Appendix C); otherwise by gated 2-D assignment
//!   ([`super::assignment`]), neighbour by neighbour in id order, each neighbour's landmarks
//!   against the current clusters (their first member: r's own landmark, or the first
//!   neighbour's that brought it). The cost is the squared Euclidean distance with a gate
//!   radius, not a Mahalanobis distance: a FastSLAM landmark covariance is conditional on its
//!   particle's path and ignores the vehicle's own pose error, so two drifting vehicles' estimates
//!   of one landmark typically lie many of those σ apart (measured on a straight drive: metres
//!   apart with σ of a few decimetres), and a Mahalanobis gate would duplicate every shared
//!   landmark.
//! - Imports (not in the paper): with unknown association, a neighbour's landmark that the
//!   assignment leaves unmatched but that lies within the exclusion radius of a cluster is
//!   neither fused nor imported. Two vehicles' frames drift apart (metres on paper-sim at
//!   L = 0, with landmarks ~100 m apart), so such a landmark is most likely one the vehicle
//!   already holds, seen from the neighbour's frame; imported, it stands as a duplicate, and
//!   when the vehicle drops it (in view, not detected) the next consensus step brings it back.
//!   On paper-sim (D-FastSLAM, L = 1, trial 0) the final maps held 227-283 landmarks per
//!   vehicle, against 85 in the world, with every unmatched landmark imported, and 102-121 with
//!   the exclusion (`scenarios/data/paper-sim.toml` has the figures).

use super::assignment::gated_assignment;
use super::landmark_ekf::LandmarkEstimate;
use crate::gaussian::{spd_inverse, symmetrize};
use nalgebra::{Matrix2, Vector2};
use std::collections::BTreeMap;

/// How landmarks of different vehicles are matched.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MapMatching {
    /// Same label, same landmark (known association).
    ByLabel,
    /// Gated 2-D assignment on the squared Euclidean distance, gate `radius` in metres; an
    /// unmatched landmark within `exclusion` metres of a cluster is dropped (module doc; 0 keeps
    /// every one).
    Assignment { radius: f64, exclusion: f64 },
}

/// Eq. (81)-(82) for one landmark held by several vehicles: `parts` are `(π, m, P)`; the weights
/// are renormalised to sum to one. `None` when a covariance or the fused information matrix is
/// not positive definite, or the weights do not have a positive sum.
#[must_use]
pub fn consensus_fuse(parts: &[(f64, Vector2<f64>, Matrix2<f64>)]) -> Option<(Vector2<f64>, Matrix2<f64>)> {
    let total: f64 = parts.iter().map(|p| p.0).sum();
    if !(total > 0.0 && total.is_finite()) {
        return None;
    }
    let mut info = Matrix2::zeros();
    let mut info_vec = Vector2::zeros();
    for (w, m, p) in parts {
        let pi = spd_inverse(&symmetrize(p))?;
        info += pi * (w / total);
        info_vec += pi * m * (w / total);
    }
    let cov = symmetrize(&spd_inverse(&symmetrize(&info))?);
    Some((cov * info_vec, cov))
}

/// The result of fusing one map with its neighbours' maps.
#[derive(Clone, Debug, PartialEq)]
pub struct FusedMap {
    /// The own landmarks, fused, in their original order (labels kept).
    pub own: Vec<LandmarkEstimate>,
    /// The neighbours' landmarks that matched no own landmark, fused among the neighbours that
    /// hold them (label of the first holder).
    pub imported: Vec<LandmarkEstimate>,
}

/// Where a neighbour's landmark goes.
enum Target {
    /// Fused into this cluster.
    Cluster(usize),
    /// A cluster of its own (imported, or fused with later neighbours' matches).
    New,
    /// Neither: an unmatched landmark inside the exclusion radius.
    Dropped,
}

/// One consensus iteration on a feature map (module doc): `own` with weight `own_weight`,
/// `neighbours` as `(π^rs, map)` sorted by vehicle id. With no neighbours the map is returned
/// unchanged. A cluster whose fusion fails (a non-positive-definite covariance from a peer) keeps
/// its first member.
#[must_use]
pub fn fuse_maps(
    own_weight: f64,
    own: &[LandmarkEstimate],
    neighbours: &[(f64, &[LandmarkEstimate])],
    matching: MapMatching,
) -> FusedMap {
    // clusters[c] = members (π, estimate); the first member represents the cluster.
    let mut clusters: Vec<Vec<(f64, LandmarkEstimate)>> = own.iter().map(|l| vec![(own_weight, *l)]).collect();
    for &(w, map) in neighbours {
        let matched: Vec<Target> = match matching {
            MapMatching::ByLabel => {
                let by_label: BTreeMap<u64, usize> =
                    clusters.iter().enumerate().map(|(c, m)| (m[0].1.label, c)).collect();
                map.iter().map(|l| by_label.get(&l.label).map_or(Target::New, |&c| Target::Cluster(c))).collect()
            }
            MapMatching::Assignment { radius, exclusion } => {
                let gate = radius * radius;
                let window = radius.max(exclusion);
                // clusters sorted by x: each landmark looks only at the window |Δx| < window
                let mut by_x: Vec<(f64, usize)> =
                    clusters.iter().enumerate().map(|(c, m)| (m[0].1.mean.x, c)).collect();
                by_x.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                let mut pairs = Vec::new();
                // nearest cluster distance² of each landmark, within the window
                let mut nearest = vec![f64::INFINITY; map.len()];
                for (j, l) in map.iter().enumerate() {
                    let lo = by_x.partition_point(|e| e.0 <= l.mean.x - window);
                    for &(x, c) in &by_x[lo..] {
                        if x >= l.mean.x + window {
                            break;
                        }
                        let d = (l.mean - clusters[c][0].1.mean).norm_squared();
                        nearest[j] = nearest[j].min(d);
                        if d < gate {
                            pairs.push((j, c, d));
                        }
                    }
                }
                let assigned = gated_assignment(map.len(), clusters.len(), gate, &pairs);
                assigned
                    .into_iter()
                    .zip(&nearest)
                    .map(|(a, &d)| match a {
                        None if d < exclusion * exclusion => Target::Dropped,
                        None => Target::New,
                        Some(c) => Target::Cluster(c),
                    })
                    .collect()
            }
        };
        for (l, m) in map.iter().zip(matched) {
            match m {
                Target::Cluster(c) => clusters[c].push((w, *l)),
                Target::New => clusters.push(vec![(w, *l)]),
                Target::Dropped => {}
            }
        }
    }
    let fused: Vec<LandmarkEstimate> = clusters
        .iter()
        .map(|members| {
            let first = members[0].1;
            if members.len() == 1 {
                return first;
            }
            let parts: Vec<_> = members.iter().map(|(w, l)| (*w, l.mean, l.cov)).collect();
            match consensus_fuse(&parts) {
                Some((mean, cov)) => LandmarkEstimate { label: first.label, mean, cov },
                None => first,
            }
        })
        .collect();
    let mut own_fused = fused;
    let imported = own_fused.split_off(own.len());
    FusedMap { own: own_fused, imported }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gaussian::is_valid_cov;
    use proptest::prelude::*;

    fn lm(label: u64, x: f64, y: f64, p: Matrix2<f64>) -> LandmarkEstimate {
        LandmarkEstimate { label, mean: Vector2::new(x, y), cov: p }
    }

    /// Two vehicles, π = ½ each, P_r = I at (0, 0) and P_s = 3 I at (4, 0):
    /// P = [½ I + ⅙ I]⁻¹ = 1.5 I, m = 1.5 (½ (0, 0) + ⅙ (4, 0)) = (1, 0).
    #[test]
    fn two_vehicle_fusion_by_hand() {
        let (m, p) = consensus_fuse(&[
            (0.5, Vector2::new(0.0, 0.0), Matrix2::identity()),
            (0.5, Vector2::new(4.0, 0.0), Matrix2::identity() * 3.0),
        ])
        .unwrap();
        assert!((p - Matrix2::identity() * 1.5).norm() < 1e-12, "{p}");
        assert!((m - Vector2::new(1.0, 0.0)).norm() < 1e-12, "{m}");
        // renormalisation: weights (1, 1) are the same as (½, ½)
        let (m2, p2) = consensus_fuse(&[
            (1.0, Vector2::new(0.0, 0.0), Matrix2::identity()),
            (1.0, Vector2::new(4.0, 0.0), Matrix2::identity() * 3.0),
        ])
        .unwrap();
        assert!((m2 - m).norm() < 1e-12 && (p2 - p).norm() < 1e-12);
        assert!(consensus_fuse(&[]).is_none());
        assert!(consensus_fuse(&[(1.0, Vector2::zeros(), Matrix2::zeros())]).is_none());
    }

    /// By label, with two neighbours: the common landmark is fused over all three holders, the
    /// one r and s₂ share over those two (weights ⅓, ⅓ renormalised to ½, ½), r's own stays,
    /// and the label only neighbours hold is imported, fused among them.
    #[test]
    fn fuse_maps_by_label() {
        let i = Matrix2::identity();
        let own = [lm(1, 0.0, 0.0, i), lm(2, 10.0, 0.0, i), lm(3, 20.0, 0.0, i)];
        let s1 = [lm(1, 3.0, 0.0, i), lm(9, 50.0, 0.0, i)];
        let s2 = [lm(1, 6.0, 0.0, i), lm(2, 12.0, 0.0, i), lm(9, 52.0, 0.0, i)];
        let third = 1.0 / 3.0;
        let f = fuse_maps(third, &own, &[(third, &s1), (third, &s2)], MapMatching::ByLabel);
        assert_eq!(f.own.len(), 3);
        assert!((f.own[0].mean - Vector2::new(3.0, 0.0)).norm() < 1e-12);
        assert!((f.own[0].cov - i).norm() < 1e-12);
        assert!((f.own[1].mean - Vector2::new(11.0, 0.0)).norm() < 1e-12);
        assert_eq!(f.own[2], own[2]);
        assert_eq!(f.imported.len(), 1);
        assert_eq!(f.imported[0].label, 9);
        assert!((f.imported[0].mean - Vector2::new(51.0, 0.0)).norm() < 1e-12);
        // no neighbours: unchanged
        let f = fuse_maps(1.0, &own, &[], MapMatching::ByLabel);
        assert_eq!(f.own, own.to_vec());
        assert!(f.imported.is_empty());
    }

    /// By assignment: labels are ignored, nearby landmarks match, far ones are imported.
    #[test]
    fn fuse_maps_by_assignment() {
        let i = Matrix2::identity();
        let own = [lm(1, 0.0, 0.0, i), lm(2, 10.0, 0.0, i)];
        let s = [lm(77, 10.5, 0.0, i), lm(78, 0.5, 0.0, i), lm(79, 100.0, 0.0, i)];
        let f = fuse_maps(0.5, &own, &[(0.5, &s)], MapMatching::Assignment { radius: 3.0, exclusion: 0.0 });
        assert!((f.own[0].mean - Vector2::new(0.25, 0.0)).norm() < 1e-12);
        assert!((f.own[1].mean - Vector2::new(10.25, 0.0)).norm() < 1e-12);
        assert_eq!(f.own[0].label, 1);
        assert_eq!(f.imported, vec![s[2]]);
    }

    /// The exclusion radius: own landmarks at 0 and 50 m; the neighbour's at 0.5 (matched),
    /// 8 (unmatched, 8 m from the own one at 0: dropped with an exclusion of 20 m, imported
    /// without one), 12 (another 12 m from it: dropped too), 80 (30 m from the nearest:
    /// imported) and 49 (matched with 50).
    #[test]
    fn fuse_maps_drops_unmatched_landmarks_near_own_ones() {
        let i = Matrix2::identity();
        let own = [lm(1, 0.0, 0.0, i), lm(2, 50.0, 0.0, i)];
        let s = [
            lm(70, 0.5, 0.0, i),
            lm(71, 8.0, 0.0, i),
            lm(72, 0.0, 12.0, i),
            lm(73, 80.0, 0.0, i),
            lm(74, 49.0, 0.0, i),
        ];
        let f = fuse_maps(0.5, &own, &[(0.5, &s)], MapMatching::Assignment { radius: 5.0, exclusion: 20.0 });
        assert!((f.own[0].mean - Vector2::new(0.25, 0.0)).norm() < 1e-12);
        assert!((f.own[1].mean - Vector2::new(49.5, 0.0)).norm() < 1e-12);
        assert_eq!(f.imported, vec![s[3]]);
        let f = fuse_maps(0.5, &own, &[(0.5, &s)], MapMatching::Assignment { radius: 5.0, exclusion: 0.0 });
        assert_eq!(f.imported, vec![s[1], s[2], s[3]]);
        // an exclusion below the gate radius: a gated landmark that lost its cluster to a nearer
        // one (71 at 2 m from 0 loses to 70) is dropped, as it is within both
        let s2 = [lm(70, 0.5, 0.0, i), lm(71, 2.0, 0.0, i)];
        let f = fuse_maps(0.5, &own, &[(0.5, &s2)], MapMatching::Assignment { radius: 5.0, exclusion: 3.0 });
        assert!(f.imported.is_empty());
        // the imports of one neighbour are clusters for the next: the second neighbour's copy of
        // 73 fuses with it, its landmark 15 m from 73 is dropped
        let s3 = [lm(90, 81.0, 0.0, i), lm(91, 95.0, 0.0, i)];
        let third = 1.0 / 3.0;
        let f = fuse_maps(
            third,
            &own,
            &[(third, &s), (third, &s3)],
            MapMatching::Assignment { radius: 5.0, exclusion: 20.0 },
        );
        assert_eq!(f.imported.len(), 1);
        assert!((f.imported[0].mean - Vector2::new(80.5, 0.0)).norm() < 1e-12);
        assert_eq!(f.imported[0].label, 73);
    }

    proptest! {
        /// fuse(a, a, …) = a for any weights, and the fused covariance of different estimates is
        /// valid and no larger (in trace) than the largest input (1e-9 relative).
        #[test]
        fn identities(mx in -100.0..100.0f64, my in -100.0..100.0f64, a in 0.1..10.0f64, c in 0.1..10.0f64,
                      rho in -0.9..0.9f64, w1 in 0.01..1.0f64, w2 in 0.01..1.0f64, w3 in 0.01..1.0f64,
                      dx in -5.0..5.0f64, scale in 0.2..5.0f64) {
            let b = rho * (a * c).sqrt();
            let p = Matrix2::new(a, b, b, c);
            let m = Vector2::new(mx, my);
            let (fm, fp) = consensus_fuse(&[(w1, m, p), (w2, m, p), (w3, m, p)]).unwrap();
            prop_assert!((fm - m).norm() < 1e-9 * (1.0 + m.norm()));
            prop_assert!((fp - p).norm() < 1e-9 * p.norm());
            let q = p * scale;
            let (_, gp) = consensus_fuse(&[(w1, m, p), (w2, m + Vector2::new(dx, 0.0), q)]).unwrap();
            prop_assert!(is_valid_cov(&gp));
            prop_assert!(gp.trace() <= p.trace().max(q.trace()) * (1.0 + 1e-9));
        }

        /// Metropolis weights of a neighbourhood sum to one, so fusing a map with copies of
        /// itself returns it (1e-9), by label and by assignment.
        #[test]
        fn fusing_identical_maps_returns_them(n in 1usize..4, xs in prop::collection::vec(-200.0..200.0f64, 1..8)) {
            let own: Vec<LandmarkEstimate> =
                xs.iter().enumerate().map(|(k, &x)| lm(k as u64, x + 1000.0 * k as f64, -x, Matrix2::new(2.0, 0.3, 0.3, 1.0))).collect();
            let edges: Vec<(usize, usize)> = (1..=n).map(|s| (0, s)).collect();
            let w = crate::consensus::metropolis_weights(n + 1, &edges).unwrap();
            let sum = w.own[0] + w.neighbours[0].iter().map(|x| x.1).sum::<f64>();
            prop_assert!((sum - 1.0).abs() < 1e-12);
            let nbs: Vec<(f64, &[LandmarkEstimate])> = w.neighbours[0].iter().map(|&(_, x)| (x, own.as_slice())).collect();
            for matching in [MapMatching::ByLabel, MapMatching::Assignment { radius: 3.0, exclusion: 0.0 }] {
                let f = fuse_maps(w.own[0], &own, &nbs, matching);
                prop_assert!(f.imported.is_empty());
                for (a, b) in f.own.iter().zip(&own) {
                    prop_assert!((a.mean - b.mean).norm() < 1e-9 * (1.0 + b.mean.norm()));
                    prop_assert!((a.cov - b.cov).norm() < 1e-9);
                    prop_assert_eq!(a.label, b.label);
                }
            }
        }
    }
}
