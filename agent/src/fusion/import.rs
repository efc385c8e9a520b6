//! The neighbour's confirmed landmarks outside the collective field of view that the vehicle does
//! not hold: copied into every particle map (`[filter.fusion_import]`, not in the paper).
//!
//! # Why
//! With Remark 4's scope ([`super::FusionScope::CollectiveFov`]) a pairwise fusion touches only
//! what one of the two vehicles sees now, and neighbour components outside are not imported
//! ([`super::scope`]). A vehicle then learns from its neighbours only the part of their maps in
//! view at the steps they are linked, while the OSPA of Section VII scores every vehicle against
//! every landmark any vehicle has seen. Fusing the whole map does not fill the gap: (41) scales a
//! neighbour component that the own map does not match by `Δ^π` (about 0.002 for paper-sim's
//! Δ = 3.8e-6, π = ½), because it reads the own density there, Δ, as "looked and saw nothing".
//! Outside the collective field of view the vehicle has mostly not looked at all, so its map is
//! no evidence either way: the geometric mean with an uninformative density is the neighbour's
//! density itself. This is the counterpart, for the neighbour's side, of
//! [`super::OwnUnmatched::Kept`] for the own side.
//!
//! # The rule
//! At each consensus iteration, for each pairwise step of the chain ([`super::Neighbourhood`])
//! whose scope is the collective field of view: a component of the neighbour's broadcast
//! estimate `D̂^s` that lies outside that field of view, weighs at least `min_weight`, and has
//! no partner within the fusion gate T_ω of (45) among the vehicle's MAP map and what earlier
//! candidates took (in this step or an earlier one), each side raised to its exponent of the
//! step as Algorithm 3 raises it, is appended unchanged to every particle map. Next time it is
//! matched, so it is imported once; inside a later collective field of view it is fused like
//! any other landmark. Light components (clutter remnants, fresh births, landmarks only some
//! particles hold) stay with their owner: on paper-sim a threshold of 0.2 raised the OSPA
//! instead of lowering it.
//!
//! # Measured (paper-sim, `dmvslam run -L N --trials T`, seed 1; localization m / OSPA m)
//! These figures are from before paper-sim set `broadcast_frame_variance = 4` (2026-12-22,
//! `FilterConfig::broadcast_frame_variance`): an import now arrives with the widened
//! covariance its sender broadcast, and paper-sim's L = 1 gives 2.03 / 9.53 (trials 0-9) and
//! 3.12 / 10.18 (0-29) with both (the table is in `scenarios/data/paper-sim.toml`).
//! | `min_weight` | L = 1, trials 0-9 | L = 1, trials 10-19 | L = 1, trials 0-29 | L = 2, trials 0-9 |
//! |---|---|---|---|---|
//! | off (the paper's rule) | 2.49 / 13.82 | 5.24 / 14.39 | 4.45 / 14.26 | 3.34 / 14.07 |
//! | 0.9 (the default) | 2.41 / 11.11 | 4.44 / 12.00 | 4.30 / 11.93 | 2.85 / 11.10 |
//!
//! Over the 30 trials, paired: the OSPA is lower by 2.33 ± 0.16 m (mean ± standard error) and
//! lower in 30 of 30 trials; the localization error changes by −0.15 ± 0.33 m (lower in 16 of
//! 30), which is no measurable change. L = 0 (2.91 / 16.15 over the 30 trials) does not fuse:
//! against it, L = 1 now lowers the OSPA by 4.22 ± 0.19 m (30 of 30), and its localization error
//! is still higher, by 1.39 ± 0.37 m (lower in 9 of 30). Victoria Park (`-L 1 --trials 4`, also
//! scoped) gave 4.49 m against 4.44 m without the import, inside its ±1 m trial spread. MRCLAM
//! fuses the whole map, where nothing is imported; scoped with the import, its first 10 000
//! steps (`--steps 10000 --trials 2`) gave 0.49 m / 0.69 m against 0.25 m / 0.65 m for the
//! whole map. DMV-PHD-SLAM-V1 (`--algorithm dmv-phd-slam-v1 -L 1 --trials 1`) gave 42.5 m /
//! 18.1 m against 37.3 m / 18.3 m: it did not help V1's collapse at L ≥ 1 either. That was
//! with V1's grid cells holding off every import (each confirmed landmark is within the gate of
//! some cell). A flat-prior component ([`super::FlatPrior`]) no longer counts as a landmark the
//! vehicle holds (2026-12-22). With the flat rule of [`super::flat`] as well, V1 at L = 1 on
//! trials 0-3 gives 7.17 m / 11.05 m against 5.22 m / 16.52 m, and at L = 2 9.57 / 11.36 against
//! 19.21 / 17.16 (`agent/src/baselines/v1.rs` has the table).
//!
//! Importing with the powered covariance `P/π` of (41) instead of `P` (looser, so that an
//! import misplaced by the neighbour's pose error pulls the particles less) gave 2.34 / 10.84
//! (trials 0-9) and 5.39 / 12.19 (trials 10-29) against 2.41 / 11.11 and 5.25 / 12.34: no
//! difference beyond the trial spread, so the import keeps the neighbour's component as it is.
//! What it does not fix: on trial 0 (`cargo run --release -p dmv-fabric --example map_offsets
//! -- 0 1 20`) vehicle 0 takes, at its link of step 360, landmarks that vehicles 1 and 3 hold
//! more than 5 m from the truth (its count of such landmarks goes from 15 to 33), and its
//! heading error grows from 0.015 to 0.17 rad by step 600 (25 m at the end, against 8.6 m
//! without the import); on trial 11 vehicles 0 and 2 diverge (to 54 m and 29 m) with or without
//! the import, after the fully linked steps 140-200.
//!
//! Trials 0-9 with the gate on unpowered components (not the rule above): thresholds 0.2, 0.5,
//! 0.65, 0.8, 0.9, 0.95 gave OSPA 14.29 (4 trials), 12.44, 11.78, 11.73, 11.44, 11.24 m and
//! localization 2.28, 2.44, 2.67, 2.55, 2.21, 2.65 m; 0.9 was chosen on those trials and then
//! run on trials 10-29. L = 0 does not fuse and is unchanged (2.42 / 16.07).

use super::{Neighbourhood, XIndex, WINDOW_SLACK};
use crate::gaussian::Component;
use serde::{Deserialize, Serialize};

/// Parameters of the import (`[filter.fusion_import]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImportConfig {
    /// On by default (not in the paper: see the module doc). Only scoped steps import.
    pub enabled: bool,
    /// The lightest neighbour component that is imported.
    pub min_weight: f64,
}

impl Default for ImportConfig {
    fn default() -> Self {
        Self { enabled: true, min_weight: 0.9 }
    }
}

/// The neighbour components of one scoped step that may be imported: outside the step's
/// collective field of view and at least `min_weight` heavy, in the neighbour map's order.
#[derive(Clone, Debug)]
pub(super) struct ImportCandidates {
    /// The exponent the step raises the neighbour's map to (π^rs / c_k).
    pub(super) exponent: f64,
    pub(super) components: Vec<Component>,
}

impl Neighbourhood {
    /// The components [`ImportConfig`] copies into every particle map at this iteration, given
    /// the vehicle's MAP map `own` (in the chain's order of neighbours, each neighbour's in its
    /// map's order). Empty when the import is off or no step is scoped.
    #[must_use]
    pub fn imports(&self, own: &[Component]) -> Vec<Component> {
        if self.steps.iter().all(|s| s.import.as_ref().is_none_or(|c| c.components.is_empty())) {
            return Vec::new();
        }
        // A flat-prior component (V1's grid) is the prior, not a landmark the vehicle holds: it
        // does not stand in the way of an import ([`super::flat`] keeps it out of (47) alike).
        let landmarks: Vec<Component>;
        let own = match &self.cfg.flat {
            Some(f) => {
                landmarks = own.iter().filter(|c| f.level(c).is_none()).copied().collect();
                OwnIndex::new(&landmarks)
            }
            None => OwnIndex::new(own),
        };
        let mut taken: Vec<Component> = Vec::new();
        for step in &self.steps {
            let Some(cand) = &step.import else { continue };
            for c in &cand.components {
                let c_pow = Component { cov: c.cov / cand.exponent, ..*c };
                // What the earlier candidates took is held from then on and gated like the own
                // map (two neighbour components within the gate of each other: the first
                // stands for both).
                let held = |h: &Component| gated(&c_pow, h, step.own_exponent, self.cfg.gate);
                if !own.any_gated(&c_pow, step.own_exponent, self.cfg.gate) && !taken.iter().any(held) {
                    taken.push(*c);
                }
            }
        }
        taken
    }
}

/// Whether the candidate `c_pow` (already raised to its exponent) and the held `h` raised to
/// `own_exponent` are within the gate (45): the test [`super::fuse_pair`] matches with.
fn gated(c_pow: &Component, h: &Component, own_exponent: f64, gate: f64) -> bool {
    c_pow.gate_distance(&Component { cov: h.cov / own_exponent, ..*h }) <= gate
}

/// The vehicle's map with its [`XIndex`], built once for every step of the chain: a step only
/// changes the exponent, which scales the covariances and so the window, not the order.
struct OwnIndex<'a> {
    comps: &'a [Component],
    index: XIndex,
}

impl<'a> OwnIndex<'a> {
    fn new(comps: &'a [Component]) -> Self {
        Self { comps, index: XIndex::new(comps) }
    }

    /// Whether some component, raised to `own_exponent`, is within the gate of `c_pow`.
    fn any_gated(&self, c_pow: &Component, own_exponent: f64, gate: f64) -> bool {
        let reach = (gate * (c_pow.cov[(0, 0)] + self.index.max_pxx / own_exponent)).sqrt() * WINDOW_SLACK;
        self.index.window(c_pow.mean.x, reach).any(|k| gated(c_pow, &self.comps[k], own_exponent, gate))
    }
}
