//! Map fusion between vehicles (Section VI-A, Algorithm 3): the consensus step (30)/(35) on map
//! PHDs of the affine form `G + Δ` (36)-(37), computed pairwise by the matched / unmatched split
//! of (39)-(47), with the Remark 4 shortcut for pairs already in consensus.
//!
//! Powers of GMs are taken component by component (Remark 2, the "well separated" strategy of
//! \[46\]): `[Σ α N]^π ≈ Σ [α N]^π`, each term exact via [`Component::power`].
//!
//! Several neighbours are fused as a chain of pairwise fusions with renormalised exponents
//! ([`Neighbourhood`]), reducing (pruning and merging) between steps, as the paper recommends
//! after (35) and in Section VI-C.

use crate::config::FilterConfig;
use crate::gaussian::Component;
use crate::gm::{reduce_components, total_order_key, GmMap, ReducerConfig};
use crate::models::Pose;
pub use align::{AlignConfig, Rigid2};
pub use flat::FlatPrior;
use import::ImportCandidates;
pub use import::ImportConfig;
pub use reference::fuse_pair_reference;
pub use scope::{CollectiveFov, FusionScope, Sight, View};

/// Relative slack on the x-window half-width and on the per-axis pre-tests. Both are supersets
/// of the gate (see [`PoweredMap`]); the slack only guards against the rounding of the bounds
/// versus that of (45) (relative error ≲ cond(S)·ε_mach, so covered up to cond(S) ~ 10⁶), so the
/// windowed scan gates exactly the pairs the quadratic scan gates.
const WINDOW_SLACK: f64 = 1.0 + 1e-9;

/// Parameters of the fusion step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FusionConfig {
    /// Gate T_ω on the squared Mahalanobis distance (45) between powered components: a pair is
    /// matched if `T ≤ T_ω`.
    pub gate: f64,
    /// Remark 4: a matched pair with `T ≤ consensus_epsilon` is already in consensus and the own
    /// component is copied unchanged. Since `T ≥ 0`, a negative value disables the shortcut.
    pub consensus_epsilon: f64,
    /// Pruning and merging applied after each pairwise fusion of a [`Neighbourhood`] chain.
    pub reducer: ReducerConfig,
    /// Which gated pairs are multiplied in (47).
    pub pairing: Pairing,
    /// What becomes of the own components that no neighbour component matches.
    pub own_unmatched: OwnUnmatched,
    /// With [`OwnUnmatched::Kept`], only own unmatched components at least this heavy are
    /// kept; lighter ones (clutter remnants, fresh births) follow (40).
    pub keep_min_weight: f64,
    /// With `Some`, each pairwise fusion is restricted to the collective field of view of its
    /// two vehicles seen through this geometry (Remark 4, [`FusionScope::CollectiveFov`]);
    /// `None` fuses the whole map.
    pub scope: Option<Sight>,
    /// With `Some(w)` and a scope, the neighbour's components outside the collective field of
    /// view at least `w` heavy that the vehicle does not hold are imported
    /// ([`Neighbourhood::imports`], [`ImportConfig`]).
    pub import_min_weight: Option<f64>,
    /// With `Some`, the components of this flat prior (DMV-PHD-SLAM-V1's grid) are fused as
    /// the density they stand for, not as Gaussians ([`FlatPrior`]); `None` for DMV-PHD-SLAM.
    pub flat: Option<FlatPrior>,
}

impl FusionConfig {
    /// (40)-(41) with exponent `pi` for the unmatched components of a map whose Δ is `delta`,
    /// with this configuration's flat prior if any ([`UnmatchedRule::new`]).
    #[must_use]
    fn unmatched_rule(&self, pi: f64, delta: f64) -> UnmatchedRule {
        UnmatchedRule::new(pi, delta, self.flat.as_ref())
    }

    /// The fused form of own component `c` that no neighbour component matches, `c_pow` being
    /// `c` raised to `pi` (43): (40) for [`OwnUnmatched::Scaled`] and for light components,
    /// `c` itself for [`OwnUnmatched::Kept`].
    #[must_use]
    fn own_unmatched_component(&self, c: &Component, c_pow: &Component, rule: &UnmatchedRule) -> Component {
        match self.own_unmatched {
            OwnUnmatched::Kept if c.weight >= self.keep_min_weight => *c,
            _ => rule.apply(c, c_pow),
        }
    }
}

/// The fate of an own component with no partner in the neighbour's map.
///
/// (40) raises it to π and scales it by `Δ^(1−π)`: the neighbour's density there is the uniform
/// birth term Δ, and the geometric mean with it pulls a confirmed landmark (weight 1,
/// P ≈ 0.1 m²) down to about 0.016 for π = ½, again at every step the link persists (towards
/// the fixed point `Δ κ^(1/(1−π))`, ~0.003). But the neighbour's Δ there mostly means "never
/// looked", not "looked and saw nothing": its map is blank outside the area it has explored.
/// GCI thus acts as an intersection of the fields of view and erases what only one vehicle
/// has seen, which is precisely the memory a vehicle needs to relocalise when it comes back.
/// `Kept` treats the neighbour as uninformative there (exponent 1 for the own component, as
/// FoV-aware GCI variants do), so only matched pairs (the product) and the neighbour's
/// unmatched components (41) change the map; own clutter remnants are then left to the
/// vehicle's own missed-detection updates (48 a).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OwnUnmatched {
    /// (40): powered and scaled by `Δ^(1−π)` (or its low-density limit, see [`unmatched`]); the
    /// default.
    Scaled,
    /// Copied unchanged if at least `keep_min_weight` heavy, (40) otherwise. Measured on
    /// paper-sim (4 trials, L = 1, EAP broadcast): with `keep_min_weight = 0` nothing decays,
    /// the maps grow to ~1 600 components and fusion to ~180 ms per step, and the localization
    /// error was 4.74 m against 2.80 m at L = 0; with 0.5 the maps stay at ~440 components and
    /// the error was 5.66 m (6.14 m under (40)); so it is an option, not the default.
    Kept,
}

/// Which gated pairs enter the product part of (47).
///
/// (47) sums over every pair of matched components. That is exact only when each map is well
/// separated (one component per landmark, Remark 2): a landmark held as two components on each
/// side yields four products, and since the power lifts light components (`w^π ≫ w` for small
/// `w`), clutter remnants next to a landmark that pass the gate are multiplied into it. Over
/// repeated consensus the landmark weights then grow without bound. `OneToOne` keeps at most one
/// partner per component: the gated pairs are taken greedily by increasing distance (45) (ties
/// by (k, n)), and gated components left without a partner count as unmatched (40)-(41).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pairing {
    /// At most one partner per component, nearest first (the default).
    OneToOne,
    /// Every gated pair, as (47) is written.
    AllGated,
}

impl From<&FilterConfig> for FusionConfig {
    fn from(c: &FilterConfig) -> Self {
        Self {
            gate: c.fusion_gate,
            consensus_epsilon: c.consensus_epsilon,
            reducer: c.reducer,
            pairing: c.fusion_pairing,
            own_unmatched: c.fusion_own_unmatched,
            keep_min_weight: c.fusion_keep_min_weight,
            scope: match c.fusion_scope {
                FusionScope::WholeMap => None,
                FusionScope::CollectiveFov => Some(Sight { sensor: c.sensor, fov: c.fov }),
            },
            import_min_weight: c.fusion_import.enabled.then_some(c.fusion_import.min_weight),
            flat: c.fusion_flat_prior,
        }
    }
}

/// A map whose components have been raised to `exponent` (43)-(44), with an index sorted by
/// mean x for the gating window.
///
/// Why the window is exact: for `S = P_a + P_b` positive definite, `dᵀ S⁻¹ d ≥ d_x² / S_xx`
/// (the x-marginal of a Gaussian is no wider than the Gaussian), and `S_xx ≤ P_a,xx + max P_b,xx`.
/// So `T ≤ T_ω` implies `|d_x| ≤ √(T_ω (P_a,xx + max P_b,xx))`; components outside that x-range
/// cannot be gated and are skipped, and those inside get the very same test (45) as in the full
/// scan.
#[derive(Clone, Debug)]
struct PoweredMap {
    /// Powered components, in the original order.
    powered: Vec<Component>,
    /// The unmatched form of each component, (41) or its low-density limit: see [`unmatched`].
    unmatched: Vec<Component>,
    /// `powered` by mean x, for the gating window.
    index: XIndex,
    /// With a flat prior, `ℓ^exponent` for each flat component of level ℓ and `None` for the
    /// others; empty without one.
    flat_scale: Vec<Option<f64>>,
}

impl PoweredMap {
    fn new(map: &GmMap, exponent: f64, flat: Option<&FlatPrior>) -> Self {
        let powered: Vec<Component> = map.components.iter().map(|c| c.power(exponent)).collect();
        let index = XIndex::new(&powered);
        let rule = UnmatchedRule::new(exponent, map.delta, flat);
        let unmatched = map.components.iter().zip(&powered).map(|(c, p)| rule.apply(c, p)).collect();
        let flat_scale = flat.map_or_else(Vec::new, |f| f.scales(&map.components, exponent));
        Self { powered, unmatched, index, flat_scale }
    }
}

/// An index of a component list sorted by mean x, for the gating window of [`PoweredMap`] (whose
/// doc says why the window is exact) and of the fusion's imports.
#[derive(Clone, Debug)]
struct XIndex {
    /// Indices into the list, sorted by mean x (stable: ties keep the original order).
    order: Vec<usize>,
    /// The means' x in that order, increasing.
    xs: Vec<f64>,
    /// Largest `P_xx` of the list.
    max_pxx: f64,
}

impl XIndex {
    fn new(comps: &[Component]) -> Self {
        let mut order: Vec<usize> = (0..comps.len()).collect();
        order.sort_by(|&a, &b| comps[a].mean.x.total_cmp(&comps[b].mean.x));
        let xs = order.iter().map(|&n| comps[n].mean.x).collect();
        let max_pxx = comps.iter().map(|c| c.cov[(0, 0)]).fold(0.0, f64::max);
        Self { order, xs, max_pxx }
    }

    /// The indices of the components whose mean x lies in `[x − reach, x + reach]`, by x.
    fn window(&self, x: f64, reach: f64) -> impl Iterator<Item = usize> + '_ {
        // One binary search for the window start; the end is found by the scan itself.
        let lo = self.xs.partition_point(|&v| v < x - reach);
        let end = x + reach;
        self.xs[lo..].iter().zip(&self.order[lo..]).take_while(move |(&v, _)| v <= end).map(|(_, &n)| n)
    }
}

/// The fused form of a component `c` that has no partner, given its power `p = [c]^π`.
///
/// (40)-(41) approximate `[G + Δ]^π Δ^(1−π) − Δ` by `[G]^π Δ^(1−π)`, which presumes `G ≫ Δ`
/// where the component lives. Where `G ≪ Δ` the first-order expansion
/// `(Δ + G)^π Δ^(1−π) = Δ + π G + O(G²/Δ)` is the right limit: the component keeps its shape and
/// its weight is scaled by π. The two forms have the same peak at the density
/// `p_c = Δ π^(−1/(1−π))` (4Δ for π = ½); we take (40)-(41) above it and the linear form below,
/// which is the smaller of the two everywhere. Without the linear branch, components that no
/// vehicle holds near the floor Δ (clutter remnants passed back and forth) converge to a peak of
/// about `p_c` while their covariance grows by 1/π at every fusion, and never get pruned.
#[must_use]
pub fn unmatched(c: &Component, p: &Component, pi: f64, delta: f64) -> Component {
    UnmatchedRule::new(pi, delta, None).apply(c, p)
}

/// [`unmatched`] for one exponent and Δ, with the two `powf` that depend on them alone (the
/// crossover density and the factor `Δ^(1−π)` of (40)-(41)) computed once per map instead of
/// once per component. Same expressions, so the same bits.
#[derive(Clone, Copy, Debug)]
struct UnmatchedRule {
    pi: f64,
    crossover: f64,
    scale: f64,
    /// With a flat prior: it, and the Δ its components are fused against
    /// ([`FlatPrior::fused_cell`]).
    flat: Option<(FlatPrior, f64)>,
}

impl UnmatchedRule {
    /// The rule for exponent `pi` and a map whose Δ is `delta`; with a flat prior, Δ is at least
    /// its floor ([`FlatPrior::fusion_delta`]) and its components are fused as flat densities.
    fn new(pi: f64, delta: f64, flat: Option<&FlatPrior>) -> Self {
        let delta = flat.map_or(delta, |f| f.fusion_delta(delta));
        Self {
            pi,
            crossover: delta * pi.powf(-1.0 / (1.0 - pi)),
            scale: delta.powf(1.0 - pi),
            flat: flat.map(|f| (*f, delta)),
        }
    }

    #[must_use]
    fn apply(&self, c: &Component, p: &Component) -> Component {
        if let Some(cell) = self.flat.and_then(|(f, delta)| f.fused_cell(c, self.pi, delta)) {
            return cell;
        }
        let peak = c.weight / (2.0 * std::f64::consts::PI * c.cov.determinant().max(0.0).sqrt());
        if peak > self.crossover {
            Component { weight: p.weight * self.scale, ..*p }
        } else {
            Component { weight: c.weight * self.pi, ..*c }
        }
    }
}

/// One gated pair (k, n) with its distance (45).
#[derive(Clone, Copy, Debug)]
struct GatedPair {
    k: usize,
    n: usize,
    t: f64,
    /// Chosen by Remark 4: the own component is copied and both are consumed.
    consensus: bool,
}

/// `[G_own + Δ]^π · [G_other + Δ]^(1−π)` for the two-map consensus step (35)/(38), in the GM
/// form (46)-(47); `π ∈ (0, 1)` is the own weight π^rr. Algorithm 3 with Remark 4:
///
/// 1. power every component (43)-(44): own with `π`, other with `1 − π` (Remark 2);
/// 2. gate every pair (k, n) with (45) on the powered components, covariance
///    `P_k/π + P_n/(1−π)`; matched if `T ≤ T_ω` (Algorithm 3, lines 2-9). The pairs are found
///    in an x-sorted window of the other map, which gives exactly the pairs of the full scan
///    ([`fuse_pair_reference`]);
/// 3. Remark 4: for k in order, the first unconsumed n (by index) with `T ≤ ε` forms a consensus
///    pair: own component k is copied unchanged (neither powered nor fused) and both k and n
///    are consumed, i.e. take part in no other fusion;
/// 4. every other gated pair with both ends unconsumed is fused by the product of the two
///    powered Gaussians (first sum of (47)). Only gated pairs are summed: two matched
///    components that are not gated *with each other* are omitted from the double sum of (47)
///    (their product carries the factor `exp(−T/2) < exp(−T_ω/2)`, and keeping every cross
///    term would make the component count quadratic);
/// 5. own components with no gated, unconsumed partner are unmatched (40): powered × Δ^(1−π);
///    other components likewise (41): powered × Δ^π. A component whose gated partners were all
///    consumed by Remark 4 is therefore unmatched.
///
/// Output order: the gated pairs in (k, n) order (a Remark 4 copy at its pair's place), then
/// unmatched own in k order, then unmatched other in n order. Output Δ = `own.delta` (46).
///
/// Edge cases are exact: `π ≥ 1` (or NaN) returns `own`, `π ≤ 0` returns `other` (with own's Δ).
/// Both maps must share the same Δ (the preset constant of (26)); `own.delta` is used.
#[must_use]
pub fn fuse_pair(own: &GmMap, pi_own: f64, other: &GmMap, cfg: &FusionConfig) -> GmMap {
    if pi_own.is_nan() || pi_own >= 1.0 {
        return own.clone();
    }
    if pi_own <= 0.0 {
        return GmMap { components: other.components.clone(), delta: own.delta, viewpoint: None };
    }
    let prepared = PoweredMap::new(other, 1.0 - pi_own, cfg.flat.as_ref());
    fuse_powered(&own.components, own.delta, pi_own, &prepared, cfg)
}

/// [`fuse_pair`] against a prepared (powered, x-sorted) other map whose exponent is `1 − π`
/// (up to rounding in a chain). `π ≤ 0` leaves the other map alone (`A^0 = 1`).
fn fuse_powered(own: &[Component], delta: f64, pi_own: f64, other: &PoweredMap, cfg: &FusionConfig) -> GmMap {
    if pi_own.is_nan() || pi_own <= 0.0 {
        // [A]^0 = 1: only the other side remains (exponent 1 in a chain).
        return GmMap { components: other.powered.clone(), delta, viewpoint: None };
    }
    // Step 2: gated pairs, in (k, n) order.
    let mut pairs: Vec<GatedPair> = Vec::new();
    let mut cand: Vec<(usize, f64)> = Vec::new();
    for (k, c) in own.iter().enumerate() {
        cand.clear();
        gated_partners(c, pi_own, other, cfg.gate, &mut cand);
        pairs.extend(cand.iter().map(|&(n, t)| GatedPair { k, n, t, consensus: false }));
    }
    let rule = cfg.unmatched_rule(pi_own, delta);
    // The weight's power (two `powf` and a determinant) is only taken for the components that
    // are not Remark 4 copies, which is the whole point of Remark 4.
    let components = assemble(
        own,
        pi_own,
        &mut pairs,
        other,
        cfg,
        &mut AssembleScratch::default(),
        |k| own[k].power(pi_own),
        |k, a| cfg.own_unmatched_component(&own[k], a, &rule),
    );
    GmMap { components, delta, viewpoint: None }
}

/// Step 2 of [`fuse_pair`] for one own component `c`: appends its gated partners `(n, T)` in
/// the other map, by increasing n, `T` being (45) between `c` raised to `pi_own` and the
/// powered `n`. A function of `c` (and of the step) alone, which is what lets
/// [`Neighbourhood::fuse_many`] compute it once per distinct component.
///
/// The gate (45) needs only the powered covariance `P/π` (the same value `Component::power`
/// gives), so the weight's power is not taken here.
fn gated_partners(c: &Component, pi_own: f64, other: &PoweredMap, gate: f64, out: &mut Vec<(usize, f64)>) {
    let first = out.len();
    let a = Component { cov: c.cov / pi_own, ..*c };
    let reach = (gate * (a.cov[(0, 0)] + other.index.max_pxx)).sqrt() * WINDOW_SLACK;
    for n in other.index.window(a.mean.x, reach) {
        let b = &other.powered[n];
        // Cheap exact pre-test: T ≥ d_y² / S_yy (and d_x² / S_xx), so a pair failing it
        // cannot be gated; the slack keeps borderline pairs for the full test (45).
        let (dx, dy) = (a.mean.x - b.mean.x, a.mean.y - b.mean.y);
        let bound = gate * WINDOW_SLACK;
        if dy * dy > bound * (a.cov[(1, 1)] + b.cov[(1, 1)]) || dx * dx > bound * (a.cov[(0, 0)] + b.cov[(0, 0)]) {
            continue;
        }
        let t = a.gate_distance(b);
        if t <= gate {
            out.push((n, t));
        }
    }
    out[first..].sort_unstable_by_key(|&(n, _)| n);
}

/// Steps 3-5 of [`fuse_pair`], given the gated `pairs` in (k, n) order: Remark 4 copies,
/// products of the selected pairs (47), then the unmatched components (40)-(41) (with a flat
/// prior, [`flat::FlatSides`]). `pi` is the own exponent. `power(k)` is
/// own component k raised to π (43) and `own_unmatched(k, power)` its fused form when it has no
/// partner; both are asked only for the components that are not Remark 4 copies. These depend
/// on the component alone; the copies, the pairing and the unmatched sets depend on the whole
/// map and are always computed here.
#[allow(clippy::too_many_arguments)]
fn assemble(
    own: &[Component],
    pi: f64,
    pairs: &mut [GatedPair],
    other: &PoweredMap,
    cfg: &FusionConfig,
    scratch: &mut AssembleScratch,
    power: impl Fn(usize) -> Component,
    own_unmatched: impl Fn(usize, &Component) -> Component,
) -> Vec<Component> {
    let AssembleScratch { own_copied, other_copied, own_pow, own_fused, other_fused, selection } = scratch;
    reset(own_copied, own.len());
    reset(other_copied, other.powered.len());
    // Step 3: Remark 4 consensus pairs, greedily in (k, n) order.
    for p in pairs.iter_mut() {
        if p.t <= cfg.consensus_epsilon && !own_copied[p.k] && !other_copied[p.n] {
            own_copied[p.k] = true;
            other_copied[p.n] = true;
            p.consensus = true;
        }
    }

    // Step 1 (43), for the components that are not copies.
    own_pow.clear();
    own_pow
        .extend(own.iter().zip(&*own_copied).enumerate().map(|(k, (c, &copied))| if copied { *c } else { power(k) }));

    // Step 4: copies and products, in (k, n) order; flat components ([`flat`]) take no part.
    let flats = cfg.flat.map(|f| flat::FlatSides::new(&f, own, &other.flat_scale, pairs, own_copied, other_copied));
    let selected = match &flats {
        None => select_pairs(pairs, own_copied, other_copied, cfg.pairing, selection),
        Some(f) => select_pairs(pairs, &f.own_blocked, &f.other_blocked, cfg.pairing, selection),
    };
    reset(own_fused, own_pow.len());
    reset(other_fused, other.powered.len());
    let mut out = Vec::with_capacity(pairs.len() + own_pow.len() + other.powered.len());
    for (p, &sel) in pairs.iter().zip(selected) {
        if p.consensus {
            out.push(own[p.k]);
        } else if sel {
            // `product` fails only if P_k + P_n is singular, and then the gate was infinite.
            if let Some(f) = own_pow[p.k].product(&other.powered[p.n]) {
                out.push(f);
                own_fused[p.k] = true;
                other_fused[p.n] = true;
            }
        }
    }

    // Step 5: unmatched components, (40)-(41) ([`unmatched`]); with a flat partner, its level as Δ.
    for (k, a) in own_pow.iter().enumerate() {
        if !own_copied[k] && !own_fused[k] {
            match flats.as_ref().and_then(|f| f.own_scale(k)) {
                Some(scale) => out.push(Component { weight: a.weight * scale, ..*a }),
                None => out.push(own_unmatched(k, a)),
            }
        }
    }
    for (n, b) in other.unmatched.iter().enumerate() {
        if !other_copied[n] && !other_fused[n] {
            match flats.as_ref().and_then(|f| f.other_level(n)) {
                Some(level) => {
                    let c = other.powered[n];
                    out.push(Component { weight: c.weight * level.powf(pi), ..c });
                }
                None => out.push(*b),
            }
        }
    }
    out
}

/// Which of the gated `pairs` (in (k, n) order) are multiplied: every pair whose components are
/// not Remark 4 copies, or with [`Pairing::OneToOne`] a greedy nearest-first one-to-one subset.
/// One flag per pair, in `s.selected`.
fn select_pairs<'s>(
    pairs: &[GatedPair],
    own_copied: &[bool],
    other_copied: &[bool],
    pairing: Pairing,
    s: &'s mut Selection,
) -> &'s [bool] {
    let free = |p: &GatedPair| !p.consensus && !own_copied[p.k] && !other_copied[p.n];
    s.selected.clear();
    match pairing {
        Pairing::AllGated => s.selected.extend(pairs.iter().map(free)),
        Pairing::OneToOne => {
            // (k, n) order is the index order, so sorting (distance, index) breaks ties by (k, n)
            // (the order of a stable sort by distance).
            s.keyed.clear();
            s.keyed.extend((0..pairs.len()).filter(|&i| free(&pairs[i])).map(|i| (total_order_key(pairs[i].t), i)));
            s.keyed.sort_unstable();
            reset(&mut s.own_taken, own_copied.len());
            reset(&mut s.other_taken, other_copied.len());
            s.selected.resize(pairs.len(), false);
            for &(_, i) in &s.keyed {
                let p = &pairs[i];
                if !s.own_taken[p.k] && !s.other_taken[p.n] {
                    s.own_taken[p.k] = true;
                    s.other_taken[p.n] = true;
                    s.selected[i] = true;
                }
            }
        }
    }
    &s.selected
}

/// The working buffers of [`assemble`], reused from one fusion to the next by the caller (a
/// fusion on a few dozen components allocated a dozen of them).
#[derive(Default)]
struct AssembleScratch {
    own_copied: Vec<bool>,
    other_copied: Vec<bool>,
    own_pow: Vec<Component>,
    own_fused: Vec<bool>,
    other_fused: Vec<bool>,
    selection: Selection,
}

/// The working buffers of [`select_pairs`].
#[derive(Default)]
struct Selection {
    keyed: Vec<(i64, usize)>,
    own_taken: Vec<bool>,
    other_taken: Vec<bool>,
    selected: Vec<bool>,
}

/// `v` as `len` times `false`, in its own allocation.
fn reset(v: &mut Vec<bool>, len: usize) {
    v.clear();
    v.resize(len, false);
}

/// One link of the chain: fuse the running product, raised to `own_exponent`, with a neighbour
/// map already raised to its exponent.
#[derive(Clone, Debug)]
struct ChainStep {
    own_exponent: f64,
    /// The neighbour's map raised to its exponent; with a scope, only its part inside.
    other: PoweredMap,
    /// The collective field of view of the step (Remark 4), or `None` for the whole map.
    scope: Option<CollectiveFov>,
    /// With a scope and the import on, the neighbour's components outside it that may be
    /// imported ([`Neighbourhood::imports`]).
    import: Option<ImportCandidates>,
}

impl ChainStep {
    /// The step applied to `acc` by `fuse_inside` (the fusion (39)-(47) followed by the
    /// reduction): on the whole of `acc` without a scope; with one, on the components inside
    /// the collective field of view, those outside coming first, unchanged and in order.
    fn apply(&self, acc: &[Component], fuse_inside: impl FnOnce(&[Component]) -> Vec<Component>) -> Vec<Component> {
        match &self.scope {
            None => fuse_inside(acc),
            Some(scope) => {
                // Sized up front: the fused inside is at most the own inside and the
                // neighbour's, one to one.
                let mut outside = Vec::with_capacity(acc.len() + self.other.powered.len());
                let mut inside = Vec::with_capacity(acc.len());
                scope.split_into(acc, &mut outside, &mut inside);
                outside.extend(fuse_inside(&inside));
                outside
            }
        }
    }
}

/// The neighbours of one vehicle for one consensus iteration ℓ, prepared once and applied to
/// every particle map (30): `D^{r,i}_ℓ = [D^{r,i}_{ℓ−1}]^{π^rr} Π_s [D̂^s_{ℓ−1}]^{π^rs}`.
///
/// The product is computed as a chain of pairwise fusions (Section VI-A, after (35)): with
/// `c_0 = π^rr` and `c_k = c_{k−1} + π^{s_k}`, step k computes
/// `A_k = A_{k−1}^{c_{k−1}/c_k} · D_{s_k}^{π^{s_k}/c_k}` by [`fuse_pair`]'s rules, then prunes
/// and merges. By induction `A_k = D_own^{c_0/c_k} Π_{j≤k} D_{s_j}^{π^{s_j}/c_k}`, so the last
/// step leaves every map raised to its own weight when the weights sum to one (otherwise they
/// are renormalised by their sum `c_K`). The neighbour powers do not depend on the particle and
/// are computed in [`Neighbourhood::new`]. It is `Send + Sync` and each particle's fusion is
/// independent, so particles may be fused in parallel with identical results.
#[derive(Clone, Debug)]
pub struct Neighbourhood {
    cfg: FusionConfig,
    steps: Vec<ChainStep>,
}

impl Neighbourhood {
    /// `own_weight` is π^rr; `neighbours` are `(π^rs, D̂^s_{ℓ−1})` in a fixed order (by vehicle
    /// id, chosen by the caller: the chain order changes the rounding and the reductions).
    /// Weights that are not finite and positive count as zero: a zero-weight neighbour is
    /// skipped (exact, `D^0 = 1`), and a zero own weight drops the particle's own map.
    #[must_use]
    pub fn new(own_weight: f64, neighbours: &[(f64, &GmMap)], cfg: FusionConfig) -> Self {
        Self::viewed_from(None, own_weight, neighbours, cfg)
    }

    /// [`Neighbourhood::new`] for a vehicle whose pose estimate is `own_view`: with a scope in
    /// `cfg`, every step whose neighbour map carries its sender's viewpoint is restricted to the
    /// two vehicles' collective field of view (Remark 4); steps without both viewpoints fuse
    /// the whole map.
    #[must_use]
    pub fn viewed_from(
        own_view: Option<Pose>,
        own_weight: f64,
        neighbours: &[(f64, &GmMap)],
        cfg: FusionConfig,
    ) -> Self {
        let valid = |w: f64| w.is_finite() && w > 0.0;
        let mut c = if valid(own_weight) { own_weight } else { 0.0 };
        let mut steps = Vec::with_capacity(neighbours.len());
        for &(w, map) in neighbours {
            if !valid(w) {
                continue;
            }
            let next = c + w;
            let scope = match (cfg.scope, own_view, map.viewpoint) {
                (Some(sight), Some(own), Some(other)) => Some(CollectiveFov::new(sight, own, other)),
                _ => None,
            };
            // One field-of-view test per neighbour component: the inside is fused, the outside
            // is where the imports come from.
            let (other, import) = match &scope {
                None => (PoweredMap::new(map, w / next, cfg.flat.as_ref()), None),
                Some(s) => {
                    let (outside, inside) = s.split(&map.components);
                    let import = cfg.import_min_weight.map(|min_weight| ImportCandidates {
                        exponent: w / next,
                        components: outside.into_iter().filter(|c| c.weight >= min_weight).collect(),
                    });
                    (PoweredMap::new(&GmMap { components: inside, ..*map }, w / next, cfg.flat.as_ref()), import)
                }
            };
            steps.push(ChainStep { own_exponent: c / next, other, scope, import });
            c = next;
        }
        Self { cfg, steps }
    }

    /// Number of neighbours that take part (non-zero weight).
    #[must_use]
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    /// No neighbour takes part: [`Neighbourhood::fuse`] returns its input.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// The consensus step (30) for one particle map `own` = `D^{r,i}_{ℓ−1}`.
    #[must_use]
    pub fn fuse(&self, own: &GmMap) -> GmMap {
        if self.steps.is_empty() {
            return own.clone();
        }
        let covered = self.covered(&own.components, None);
        self.fuse_split(own, covered.as_deref())
    }

    /// [`Neighbourhood::fuse`] with the first split `covered` given (`None`: none).
    fn fuse_split(&self, own: &GmMap, covered: Option<&[bool]>) -> GmMap {
        let components = self.chain(own.components.clone(), covered, &[], |step, inside| {
            let mut f = fuse_powered(inside, own.delta, step.own_exponent, &step.other, &self.cfg).components;
            reduce_components(&mut f, &self.cfg.reducer);
            f
        });
        GmMap { components, delta: own.delta, viewpoint: None }
    }

    /// The chain as (30) and Remark 4 describe it: each step applied to the whole of the map
    /// the previous one left (splitting off its own collective field of view), without the
    /// first split, so without the in-place path of [`Neighbourhood::chain`]. The reference of
    /// the tests.
    #[cfg(test)]
    pub(crate) fn fuse_step_by_step(&self, own: &GmMap) -> GmMap {
        self.fuse_split(own, None)
    }

    /// Whether each component of `own` lies in the collective field of view of some step (the
    /// first split of [`Neighbourhood::chain`]); `None` unless every step is scoped.
    ///
    /// `prev` is a map processed before with its answers: where `own` holds a component of the
    /// same mean at the same position (particle maps of one vehicle share long runs, see
    /// [`crate::gm::sum_identical_maps`]), its answer is reused, since it depends on the mean
    /// alone; two loads and compares instead of up to two field-of-view tests per step.
    fn covered(&self, own: &[Component], prev: Option<(&[Component], &[bool])>) -> Option<Vec<bool>> {
        let scopes: Vec<&CollectiveFov> = self.steps.iter().map(|s| s.scope.as_ref()).collect::<Option<_>>()?;
        if scopes.is_empty() {
            return None;
        }
        let (prev, prev_covered) = prev.unwrap_or((&[], &[]));
        let same = |a: &Component, b: &Component| {
            a.mean.x.to_bits() == b.mean.x.to_bits() && a.mean.y.to_bits() == b.mean.y.to_bits()
        };
        Some(
            own.iter()
                .enumerate()
                .map(|(k, c)| match (prev.get(k), prev_covered.get(k)) {
                    (Some(p), Some(&answer)) if same(c, p) => answer,
                    _ => scopes.iter().any(|s| s.covers(&c.mean)),
                })
                .collect(),
        )
    }

    /// The chain of steps over `own`, `fuse_step` fusing (and reducing) the part a step
    /// touches. When every step is scoped, the components outside all their collective fields
    /// of view (most of a map) are set aside first and come first in the result, unchanged and
    /// in order: no step would touch them, and the parts the steps fuse are the same as in the
    /// step-by-step chain, in the same order.
    ///
    /// With every step scoped, the result is built in `own`'s buffer: what is set aside stays
    /// where it is (the covered components are taken out behind it) and the fused parts and
    /// `tail` (the imports) are appended. Copying the set-aside part into a new list for every
    /// particle map was a fifth of the fusion's time. `covered` is [`Neighbourhood::covered`]
    /// of `own`: the first split (`None` unless every step is scoped: then the whole map is
    /// fused, into new lists).
    fn chain(
        &self,
        mut own: Vec<Component>,
        covered: Option<&[bool]>,
        tail: &[Component],
        mut fuse_step: impl FnMut(&ChainStep, &[Component]) -> Vec<Component>,
    ) -> Vec<Component> {
        let Some(covered) = covered else {
            // Nothing set aside: the whole map is fused, and the last step's list is the result.
            let mut acc = own;
            for step in &self.steps {
                acc = step.apply(&acc, |inside| fuse_step(step, inside));
            }
            acc.extend_from_slice(tail);
            return acc;
        };
        debug_assert_eq!(covered.len(), own.len());
        let mut acc = Vec::with_capacity(covered.iter().filter(|&&c| c).count());
        let mut k = 0;
        own.retain(|c| {
            let inside = covered[k];
            k += 1;
            if inside {
                acc.push(*c);
            }
            !inside
        });
        // With one scoped step, what is left is exactly what that step's split would keep
        // inside (and nothing outside), so the split is skipped: the same parts, one test less.
        if let [step] = &self.steps[..] {
            let fused = fuse_step(step, &acc);
            own.reserve(fused.len() + tail.len());
            own.extend_from_slice(&fused);
            own.extend_from_slice(tail);
            return own;
        }
        for step in &self.steps {
            acc = step.apply(&acc, |inside| fuse_step(step, inside));
        }
        own.reserve(acc.len() + tail.len());
        own.extend_from_slice(&acc);
        own.extend_from_slice(tail);
        own
    }
}

pub mod align;
mod flat;
mod import;
mod reference;
mod scope;
mod shared;

#[cfg(test)]
mod tests;
