//! Remark 4's collective field of view: which components a consensus step fuses at all.
//!
//! Remark 4 says that "the detected landmarks located outside the collective FoV of the robots
//! involved in fusion remain unchanged". Read literally, a pairwise fusion (Algorithm 3) of
//! vehicle r with neighbour s then touches only the region that r or s sees now:
//!
//! - own components outside both fields of view are copied unchanged (exponent 1): they are not
//!   powered, not gated, not scaled by (40) and not reduced;
//! - neighbour components outside both fields of view are not fused: whatever s holds there
//!   was either fused when one of them last saw it, or is news to r, which the paper leaves
//!   for r to get when it is in view; our default imports s's confirmed landmarks there that r
//!   does not hold ([`super::import`], not in the paper);
//! - inside, the step is the whole-map fusion (39)-(47) of the two restricted maps.
//!
//! Why it matters: under (40) the geometric mean with the neighbour's uniform Δ scales a
//! landmark only r holds by about `Δ^(1−π)` at every linked step, so a link erases r's memory
//! of everything s has not seen, which is what r needs to close a loop later (traced on
//! paper-sim in the session notes of issue 2). The fields of view are those of the vehicles'
//! pose estimates: the own estimate, and the sender's as it travels with its map
//! ([`GmMap::viewpoint`](crate::gm::GmMap::viewpoint)).

use crate::gaussian::Component;
use crate::models::Pose;
pub use crate::sight::{Sight, View};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// Which part of the map space a consensus step fuses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum FusionScope {
    /// Every component, as (47) is written.
    WholeMap,
    /// Only the components inside the collective field of view of the two vehicles of each
    /// pairwise fusion (Remark 4); needs the sender's viewpoint with its map, and falls back to
    /// [`FusionScope::WholeMap`] for a map that has none. The default: on paper-sim at L = 1
    /// (10 trials, seed 1) the localization error is 3.40 m against 5.71 m for the whole map,
    /// with the same OSPA (15.30 m against 15.33 m).
    #[default]
    CollectiveFov,
}

/// The collective field of view of one pairwise fusion: the own and the neighbour's viewpoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CollectiveFov {
    own: View,
    other: View,
}

impl CollectiveFov {
    #[must_use]
    pub fn new(sight: Sight, own: Pose, other: Pose) -> Self {
        Self { own: View::new(sight, own), other: View::new(sight, other) }
    }

    /// Whether `m` is seen by either vehicle.
    #[must_use]
    pub fn covers(&self, m: &Vector2<f64>) -> bool {
        self.own.sees(m) || self.other.sees(m)
    }

    /// `comps` split by their means into (outside, inside), each in the original order.
    #[must_use]
    pub fn split(&self, comps: &[Component]) -> (Vec<Component>, Vec<Component>) {
        let (mut outside, mut inside) = (Vec::with_capacity(comps.len()), Vec::with_capacity(comps.len()));
        self.split_into(comps, &mut outside, &mut inside);
        (outside, inside)
    }

    /// [`CollectiveFov::split`] appending to the caller's lists (sized by the caller for what it
    /// adds after: growing them by doubling was a fifth of the fusion's time).
    pub fn split_into(&self, comps: &[Component], outside: &mut Vec<Component>, inside: &mut Vec<Component>) {
        for c in comps {
            if self.covers(&c.mean) {
                inside.push(*c);
            } else {
                outside.push(*c);
            }
        }
    }

    /// The components of `comps` inside, in order.
    #[must_use]
    pub fn inside(&self, comps: &[Component]) -> Vec<Component> {
        comps.iter().filter(|c| self.covers(&c.mean)).copied().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix2;
    use std::f64::consts::PI;

    fn sight() -> Sight {
        crate::sight::half_disc(10.0)
    }

    #[test]
    fn collective_fov_is_the_union_and_split_keeps_order() {
        let c = CollectiveFov::new(sight(), Pose::new(0.0, 0.0, 0.0), Pose::new(30.0, 0.0, PI));
        let at = |x: f64| Component::new(1.0, Vector2::new(x, 0.0), Matrix2::identity());
        let comps = vec![at(5.0), at(-5.0), at(25.0), at(15.0), at(35.0), at(1.0)];
        // own sees x ∈ [0, 10], the other (at 30 facing −x) x ∈ [20, 30]
        let (outside, inside) = c.split(&comps);
        let xs = |v: &[Component]| v.iter().map(|c| c.mean.x).collect::<Vec<_>>();
        assert_eq!(xs(&outside), vec![-5.0, 15.0, 35.0]);
        assert_eq!(xs(&inside), vec![5.0, 25.0, 1.0]);
        assert_eq!(c.inside(&comps), inside);
    }
}
