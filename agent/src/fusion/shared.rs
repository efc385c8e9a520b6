//! The consensus step (30) for all the distinct particle maps of one vehicle at once, sharing
//! the per-component work between maps.
//!
//! Particle maps descended from one ancestor hold most of their components bit for bit in
//! common (everything outside the field of view since they split): on paper-sim at L = 1
//! (trials 0-2, counted at every fusion), ~49 distinct maps of ~350 components hold only
//! ~1 000 distinct components (6 %). In one chain step ([`fuse_powered`]), what a component's fate depends on splits in two:
//!
//! - a function of the component alone (and of the step: π, Δ, the prepared neighbour map, the
//!   gate): its power (43), its unmatched form (40), and its gated partners with their
//!   distances (45) (Algorithm 3, lines 2-9). These are memoised here, keyed by the exact bits
//!   of the component (`component_key::ComponentKey`), so a component shared by many maps
//!   costs one hash lookup after the first;
//! - a function of the whole map: the Remark 4 copies (greedy in (k, n) order), the
//!   [`Pairing::OneToOne`](super::Pairing) selection (greedy over all pairs), which components
//!   end unmatched, the products (47) and the reduction. These are computed for every map by
//!   the same [`assemble`] the single-map path uses, from the same pairs in the same order.
//!
//! The first split of the chain (which components lie in some collective field of view, a
//! function of the mean alone) is also shared: a map's answer for a component at the same
//! position and of the same mean as in the previous map of the run is reused.
//!
//! The result is therefore bit-identical to [`Neighbourhood::fuse`] map by map (tested).

use super::{assemble, gated_partners, AssembleScratch, ChainStep, FusionConfig, GatedPair, Neighbourhood};
use crate::component_key::{key, KeyMap};
use crate::gaussian::Component;
use crate::gm::{reduce_components, GmMap};
use rayon::prelude::*;

/// What one own component contributes to a chain step, whatever map it is in.
#[derive(Clone, Copy, Debug)]
struct Entry {
    /// The component raised to π (43).
    power: Component,
    /// Its fused form if it has no partner: (40), or a copy under `OwnUnmatched::Kept`.
    unmatched: Component,
    /// Its gated partners `(n, T)` (45): `partners[start..end]` of the cache, by increasing n.
    start: usize,
    end: usize,
}

/// The memo of one chain step: entries by component bits, valid for one (π, Δ, neighbour map,
/// configuration), i.e. for one [`ChainStep`] of one [`Neighbourhood`].
#[derive(Default)]
struct StepCache {
    index: KeyMap<usize>,
    entries: Vec<Entry>,
    partners: Vec<(usize, f64)>,
    /// Buffers reused from one map to the next (not part of the memo).
    ids: Vec<usize>,
    pairs: Vec<GatedPair>,
    scratch: AssembleScratch,
}

impl StepCache {
    /// [`fuse_powered`](super::fuse_powered) of `own` against the step's neighbour map, with the
    /// per-component work looked up (or computed once and remembered).
    fn fuse(&mut self, own: &[Component], delta: f64, step: &ChainStep, cfg: &FusionConfig) -> GmMap {
        let pi = step.own_exponent;
        if pi.is_nan() || pi <= 0.0 {
            return GmMap { components: step.other.powered.clone(), delta, viewpoint: None };
        }
        let rule = cfg.unmatched_rule(pi, delta);
        let (ids, pairs) = (&mut self.ids, &mut self.pairs);
        ids.clear();
        pairs.clear();
        for (k, c) in own.iter().enumerate() {
            let key = key(c);
            let id = match self.index.get(&key) {
                Some(&id) => id,
                None => {
                    let start = self.partners.len();
                    gated_partners(c, pi, &step.other, cfg.gate, &mut self.partners);
                    let power = c.power(pi);
                    let unmatched = cfg.own_unmatched_component(c, &power, &rule);
                    self.entries.push(Entry { power, unmatched, start, end: self.partners.len() });
                    self.index.insert(key, self.entries.len() - 1);
                    self.entries.len() - 1
                }
            };
            let e = &self.entries[id];
            pairs.extend(self.partners[e.start..e.end].iter().map(|&(n, t)| GatedPair { k, n, t, consensus: false }));
            ids.push(id);
        }
        let entries = &self.entries;
        let components = assemble(
            own,
            pi,
            pairs,
            &step.other,
            cfg,
            &mut self.scratch,
            |k| entries[ids[k]].power,
            |k, _| entries[ids[k]].unmatched,
        );
        GmMap { components, delta, viewpoint: None }
    }
}

impl Neighbourhood {
    /// [`Neighbourhood::fuse`] of every map in `maps` (all with uniform term `delta`), in order,
    /// bit for bit the same results, with the per-component work of each chain step shared
    /// between maps (see the module doc).
    ///
    /// The maps are split into one contiguous run per rayon thread, each with its own memo: no
    /// locks, and since a memo entry is a pure function of its key, the results do not depend
    /// on the split (a component shared across runs is merely computed once per run).
    #[must_use]
    pub fn fuse_many(&self, maps: &[&[Component]], delta: f64) -> Vec<GmMap> {
        self.fuse_many_then(maps, delta, &[])
    }

    /// [`Neighbourhood::fuse_many`] with `tail` appended to every fused map (the imports,
    /// [`Neighbourhood::imports`]): the same lists as appending afterwards, without growing
    /// every map once more for it.
    #[must_use]
    pub fn fuse_many_then(&self, maps: &[&[Component]], delta: f64, tail: &[Component]) -> Vec<GmMap> {
        let owned = maps.iter().map(|m| m.to_vec()).collect();
        self.fuse_many_owned(owned, delta, tail)
            .into_iter()
            .map(|components| GmMap { components, delta, viewpoint: None })
            .collect()
    }

    /// [`Neighbourhood::fuse_many_then`] of maps the caller gives up, the same lists bit for
    /// bit: with every step scoped, each result is built in its map's buffer (what no step
    /// touches stays where it is).
    #[must_use]
    pub fn fuse_many_owned(
        &self,
        mut maps: Vec<Vec<Component>>,
        delta: f64,
        tail: &[Component],
    ) -> Vec<Vec<Component>> {
        if self.steps.is_empty() {
            for m in &mut maps {
                m.extend_from_slice(tail);
            }
            return maps;
        }
        let run = maps.len().div_ceil(rayon::current_num_threads().max(1)).max(1);
        maps.par_chunks_mut(run).for_each(|chunk| {
            // The first split of every map first, each against the previous map as it came
            // (the maps are then fused in their own buffers).
            let mut covered: Vec<Option<Vec<bool>>> = Vec::with_capacity(chunk.len());
            for i in 0..chunk.len() {
                let prev = i.checked_sub(1).and_then(|j| covered[j].as_deref().map(|c| (&chunk[j][..], c)));
                let c = self.covered(&chunk[i], prev);
                covered.push(c);
            }
            let mut caches: Vec<StepCache> = self.steps.iter().map(|_| StepCache::default()).collect();
            for (own, covered) in chunk.iter_mut().zip(covered) {
                let map = std::mem::take(own);
                *own = self.fuse_cached(map, covered.as_deref(), delta, tail, &mut caches);
            }
        });
        maps
    }

    /// The chain of [`Neighbourhood::fuse`] for one map, each step through its memo.
    fn fuse_cached(
        &self,
        own: Vec<Component>,
        covered: Option<&[bool]>,
        delta: f64,
        tail: &[Component],
        caches: &mut [StepCache],
    ) -> Vec<Component> {
        let mut caches = caches.iter_mut();
        self.chain(own, covered, tail, |step, inside| {
            let cache = caches.next().expect("one memo per step");
            let mut f = cache.fuse(inside, delta, step, &self.cfg).components;
            reduce_components(&mut f, &self.cfg.reducer);
            f
        })
    }
}
