//! One vehicle's DMV-PHD-SLAM filter (Algorithms 1 and 2): a Rao-Blackwellized particle filter
//! over the pose, one GM map PHD `G + Δ` per particle, consensus fusion with the neighbours'
//! estimates (30), and MAP / EAP estimates (7)-(12).
//!
//! The per-step call order, shared by the in-process team and the multi-process agents so that
//! both are bit-identical:
//! 1. for ℓ = 1..L: publish [`Vehicle::broadcast_map`], then [`Vehicle::fuse`] with exactly the
//!    neighbours' estimates of iteration ℓ − 1 (Algorithm 2, lines 3-10);
//! 2. [`Vehicle::step`] with the odometry and the scan (Algorithm 2, line 12: Algorithm 1,
//!    steps 2-8).

use crate::config::{EstimateKind, FilterConfig, VehicleModel};
use crate::fusion::{FusionConfig, Neighbourhood};
use crate::gaussian::Component;
use crate::gm::{eap_mixture, reduce_components, GmMap};
use crate::models::{weighted_mean_pose, wrap_angle, Control, Measurement, Pose};
use crate::proposal;
use crate::resample::{effective_sample_size, resample_if_degenerate, reweight};
use crate::update::correct;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// One extended particle (24): a pose hypothesis and its conditional map PHD's GM part.
///
/// The map is shared (`Arc`) between the copies that resampling makes of one ancestor, so that
/// resampling copies no map and a fusion is computed once per distinct map: fusion is a pure
/// function of the map, so sharing changes no result.
#[derive(Clone, Debug, PartialEq)]
pub struct Particle {
    pub pose: Pose,
    pub map: Arc<Vec<Component>>,
}

/// What one local step reports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepReport {
    /// The pose estimate after the step (MAP (11) or EAP (7)).
    pub pose: Pose,
    /// Effective sample size before resampling.
    pub ess: f64,
    /// Whether the particles were resampled.
    pub resampled: bool,
    /// The largest normalised particle weight before resampling.
    pub max_weight: f64,
    /// Number of components of the estimated map.
    pub components: usize,
}

/// Derives the per-vehicle RNG seed from (scenario seed, trial, vehicle id) with SplitMix64
/// steps, so vehicles and trials get independent, reproducible streams.
#[must_use]
pub fn vehicle_seed(scenario_seed: u64, trial: u64, vehicle: u64) -> u64 {
    let mut x = scenario_seed;
    for v in [trial, vehicle] {
        x = splitmix64(x ^ splitmix64(v.wrapping_add(0x9E37_79B9_7F4A_7C15)));
    }
    x
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The estimator of one vehicle.
#[derive(Clone, Debug)]
pub struct Vehicle {
    id: usize,
    cfg: FilterConfig,
    particles: Vec<Particle>,
    log_weights: Vec<f64>,
    /// Index of the MAP particle (10); after resampling, of a copy of it.
    best: usize,
    rng: ChaCha8Rng,
    steps: usize,
}

impl Vehicle {
    /// A vehicle whose particles all start at the known `initial_pose` with the empty map (the
    /// initial PHD is the uniform Δ, (27) at t = 0).
    #[must_use]
    pub fn new(id: usize, cfg: FilterConfig, initial_pose: Pose, seed: u64) -> Self {
        let m = cfg.particles.max(1);
        Self {
            id,
            particles: vec![Particle { pose: initial_pose, map: Arc::new(Vec::new()) }; m],
            log_weights: vec![-(m as f64).ln(); m],
            best: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            steps: 0,
            cfg,
        }
    }

    /// A vehicle whose particles all start at `initial_pose` with one shared initial map GM
    /// `initial` instead of the empty one: the hook for DMV-PHD-SLAM-V1's flat grid prior
    /// ([`crate::baselines::v1`]), which also sets `cfg.delta = 0`. `Vehicle::new` is this with
    /// an empty `initial`.
    #[must_use]
    pub fn with_initial_map(
        id: usize,
        cfg: FilterConfig,
        initial_pose: Pose,
        seed: u64,
        initial: Vec<Component>,
    ) -> Self {
        let mut v = Self::new(id, cfg, initial_pose, seed);
        let map = Arc::new(initial);
        for p in &mut v.particles {
            p.map = Arc::clone(&map);
        }
        v
    }

    #[must_use]
    pub fn id(&self) -> usize {
        self.id
    }

    #[must_use]
    pub fn config(&self) -> &FilterConfig {
        &self.cfg
    }

    #[must_use]
    pub fn particles(&self) -> &[Particle] {
        &self.particles
    }

    /// Normalised particle weights.
    #[must_use]
    pub fn weights(&self) -> Vec<f64> {
        self.log_weights.iter().map(|l| l.exp()).collect()
    }

    /// Number of local steps taken.
    #[must_use]
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The MAP particle index (10).
    #[must_use]
    pub fn best_particle(&self) -> usize {
        self.best
    }

    /// The pose estimate: MAP (11) or EAP (7), per the configuration.
    #[must_use]
    pub fn pose_estimate(&self) -> Pose {
        match self.cfg.estimate {
            EstimateKind::Map => self.particles[self.best].pose,
            EstimateKind::Eap => {
                weighted_mean_pose(self.particles.iter().zip(&self.log_weights).map(|(p, lw)| (&p.pose, lw.exp())))
            }
        }
    }

    /// A copy of the vehicle that holds its maps alone: particles that share a map here share
    /// one copy there, but no map is shared with `self` (a clone shares them all). That is how
    /// a vehicle in a run holds its maps, and [`Vehicle::fuse`] then fuses each in its own
    /// buffer; a benchmark starting every iteration from a clone would measure the copies.
    #[must_use]
    pub fn unshared(&self) -> Self {
        let (distinct, group) = self.map_groups();
        // With the same spare capacity, which the fusion appends into.
        let copies: Vec<Arc<Vec<Component>>> = distinct
            .iter()
            .map(|&d| {
                let map = &self.particles[d].map;
                let mut copy = Vec::with_capacity(map.capacity());
                copy.extend_from_slice(map);
                Arc::new(copy)
            })
            .collect();
        let mut v = self.clone();
        for (p, g) in v.particles.iter_mut().zip(group) {
            p.map = Arc::clone(&copies[g]);
        }
        v
    }

    /// The particles grouped by the map they share: the first particle of each distinct map,
    /// in particle order, and each particle's group (an index into the first list).
    fn map_groups(&self) -> (Vec<usize>, Vec<usize>) {
        let mut distinct: Vec<usize> = Vec::new();
        let group = self
            .particles
            .iter()
            .enumerate()
            .map(|(i, p)| match distinct.iter().position(|&d| Arc::ptr_eq(&self.particles[d].map, &p.map)) {
                Some(g) => g,
                None => {
                    distinct.push(i);
                    distinct.len() - 1
                }
            })
            .collect();
        (distinct, group)
    }

    /// The map the vehicle broadcasts to its neighbours: `D̂` (of the kind
    /// [`FilterConfig::broadcast_estimate`] names) as [`Self::broadcast_of`] sends it.
    #[must_use]
    pub fn broadcast_map(&self) -> GmMap {
        self.broadcast_of(self.estimate_of(self.broadcast_kind()))
    }

    /// The estimate `m` as it is sent: without the components lighter than the broadcast
    /// threshold, each covariance widened by the frame variance
    /// ([`FilterConfig::broadcast_frame_variance`]; weights and means as they are) except those
    /// of the flat prior's components ([`FilterConfig::fusion_flat_prior`], V1's grid cells: they
    /// stand for the flat density, which no frame error moves, and the receiver's fusion tells
    /// them by their covariance), with the pose estimate as the viewpoint.
    #[must_use]
    pub fn broadcast_of(&self, mut m: GmMap) -> GmMap {
        m.components.retain(|c| c.weight >= self.cfg.broadcast_threshold);
        let frame = self.cfg.broadcast_frame_variance;
        if frame > 0.0 {
            let flat = self.cfg.fusion_flat_prior.as_ref();
            for c in m.components.iter_mut().filter(|c| flat.is_none_or(|f| f.level(c).is_none())) {
                c.cov[(0, 0)] += frame;
                c.cov[(1, 1)] += frame;
            }
        }
        m.viewpoint = Some(self.pose_estimate());
        m
    }

    /// The distinct particle maps, each with the summed weight of its holders, in particle
    /// order: resampled copies share one map, consecutive after resampling and fusion, so each
    /// distinct map enters the EAP mixture (9) once.
    #[must_use]
    pub fn held_maps(&self) -> Vec<(f64, &[Component])> {
        let mut held: Vec<(f64, &[Component])> = Vec::new();
        let mut i = 0;
        while i < self.particles.len() {
            let map = &self.particles[i].map;
            let mut w = 0.0;
            while i < self.particles.len() && Arc::ptr_eq(&self.particles[i].map, map) {
                w += self.log_weights[i].exp();
                i += 1;
            }
            held.push((w, &map[..]));
        }
        held
    }

    /// The unconditional map PHD `D̂` (9) or (12), as [`FilterConfig::estimate`] names.
    #[must_use]
    pub fn map_estimate(&self) -> GmMap {
        self.estimate_of(self.cfg.estimate)
    }

    /// The kind of `D̂` broadcast and, with Remark 3, fused.
    fn broadcast_kind(&self) -> EstimateKind {
        self.cfg.broadcast_estimate.unwrap_or(self.cfg.estimate)
    }

    /// The map PHD `D̂` of the given kind: the EAP mixture (9) or the MAP map (12).
    fn estimate_of(&self, kind: EstimateKind) -> GmMap {
        let components = match kind {
            EstimateKind::Map => self.particles[self.best].map.to_vec(),
            EstimateKind::Eap => eap_mixture(&self.held_maps(), &self.cfg.reducer),
        };
        GmMap { components, delta: self.cfg.delta, viewpoint: None }
    }

    /// Landmark estimates (Algorithm 1, step 7), extracted from the MAP particle's map (12)
    /// whatever [`EstimateKind`] the broadcast `D̂` uses: the EAP mixture (9) spreads one
    /// landmark over the particles' slightly different maps (further apart than T_M when the
    /// covariances are tight), and extracting from it would count the landmark several times.
    #[must_use]
    pub fn landmarks(&self) -> Vec<nalgebra::Vector2<f64>> {
        self.landmark_map().extract(self.cfg.extraction_threshold, self.cfg.extraction)
    }

    /// The map the landmark estimates are extracted from: the MAP particle's (12).
    #[must_use]
    pub fn landmark_map(&self) -> GmMap {
        GmMap { components: self.particles[self.best].map.to_vec(), delta: self.cfg.delta, viewpoint: None }
    }

    /// One consensus iteration (30): every particle's conditional map raised to `own_weight`
    /// times the neighbours' estimates raised to their weights, fused pairwise (Algorithm 3).
    /// With Remark 3 the estimate is fused once and every particle takes the result (34).
    /// `neighbours` must be sorted by vehicle id; an empty list leaves the maps unchanged.
    pub fn fuse(&mut self, own_weight: f64, neighbours: &[(f64, &GmMap)]) {
        if neighbours.is_empty() {
            return;
        }
        let delta = self.cfg.delta;
        let own_view = self.pose_estimate();
        let fusion = FusionConfig::from(&self.cfg);
        let aligned: Vec<(f64, GmMap)>;
        let moved: Vec<(f64, &GmMap)>;
        let neighbours = if self.cfg.fusion_align.enabled {
            aligned = neighbours.iter().map(|&(w, m)| (w, self.aligned(fusion.scope, &own_view, m))).collect();
            moved = aligned.iter().map(|(w, m)| (*w, m)).collect();
            &moved[..]
        } else {
            neighbours
        };
        let nb = Neighbourhood::viewed_from(Some(own_view), own_weight, neighbours, fusion);
        // Decided on the maps before this iteration's fusion, like the fusion itself, and
        // appended to every fused map.
        let imports = nb.imports(&self.particles[self.best].map);
        if self.cfg.remark3 {
            let own = GmMap { components: self.estimate_of(self.broadcast_kind()).components, delta, viewpoint: None };
            let mut fused = nb.fuse(&own).components;
            fused.extend_from_slice(&imports);
            let fused = Arc::new(fused);
            for p in &mut self.particles {
                p.map = Arc::clone(&fused);
            }
        } else {
            // One fusion per distinct map, in particle order of first appearance.
            let (distinct, group) = self.map_groups();
            // The particles let go of their maps, so that each distinct map is held once and
            // (with every step scoped, the default) is fused in its own buffer; copied only if
            // someone else, a clone of the vehicle, still holds it.
            let empty = Arc::new(Vec::new());
            let held: Vec<Arc<Vec<Component>>> =
                self.particles.iter_mut().map(|p| std::mem::replace(&mut p.map, Arc::clone(&empty))).collect();
            let mut maps: Vec<Option<Arc<Vec<Component>>>> = vec![None; distinct.len()];
            for (map, g) in held.into_iter().zip(&group) {
                maps[*g].get_or_insert(map);
            }
            let maps: Vec<Vec<Component>> = maps.into_iter().flatten().map(Arc::unwrap_or_clone).collect();
            // Distinct maps share most components bit for bit; `fuse_many_owned` does their
            // per-component work once (and in parallel over the maps), with the results of
            // `fuse` map by map.
            let fused: Vec<Arc<Vec<Component>>> =
                nb.fuse_many_owned(maps, delta, &imports).into_iter().map(Arc::new).collect();
            for (p, g) in self.particles.iter_mut().zip(group) {
                p.map = Arc::clone(&fused[g]);
            }
        }
    }

    /// A neighbour's map moved into this vehicle's frame ([`crate::fusion::align`]): matched
    /// on the confirmed landmarks both hold inside the two vehicles' collective field of view
    /// (the whole maps without a scope or a viewpoint), against the MAP particle's map; as it
    /// came when too few match.
    fn aligned(&self, sight: Option<crate::fusion::Sight>, own_view: &Pose, m: &GmMap) -> GmMap {
        let own = &self.particles[self.best].map[..];
        let cfg = &self.cfg.fusion_align;
        let r = match (sight, m.viewpoint) {
            (Some(sight), Some(other)) => {
                let scope = crate::fusion::CollectiveFov::new(sight, *own_view, other);
                crate::fusion::align::estimate(&scope.inside(own), &scope.inside(&m.components), cfg)
            }
            _ => crate::fusion::align::estimate(own, &m.components, cfg),
        };
        match r {
            Some(r) => GmMap {
                components: m.components.iter().map(|c| r.apply(c)).collect(),
                delta: m.delta,
                viewpoint: m.viewpoint.map(|p| r.pose(&p)),
            },
            None => m.clone(),
        }
    }

    /// A scan taken before the first motion, at the known initial pose: Algorithm 1's correction
    /// (48)-(50) without the prediction. Every particle still sits at the initial pose with the
    /// same map, so the weights stay uniform and the map is anchored to the known frame; without
    /// it, the heading sampled in the first step is unobservable for the rest of the run.
    pub fn observe_initial(&mut self, zs: &[Measurement]) {
        if zs.is_empty() {
            return;
        }
        let cfg = &self.cfg;
        let first = &self.particles[0];
        let (map, _) = corrected(cfg, &first.map, &first.pose, zs);
        let map = Arc::new(map);
        for p in &mut self.particles {
            p.map = Arc::clone(&map);
        }
    }

    /// Algorithm 1, steps 2-8: sample each particle's pose (the unicycle (54) or the car
    /// (55)-(58), per `vehicle_model`, through the proposal of [`crate::proposal`]) driven by
    /// the odometry, correct its map with the scan (48)-(50), reweight
    /// (6) in log space, estimate, and resample (low variance) when the ESS falls below the set
    /// fraction. With `empty_scan_is_no_scan`, a step without measurements only predicts.
    pub fn step(&mut self, control: &Control, zs: &[Measurement]) -> StepReport {
        let motion = self.cfg.motion;
        // the noise draws come first, in particle order, so threading cannot change them
        let draws = match self.cfg.vehicle_model {
            VehicleModel::Unicycle => 2,
            VehicleModel::Ackermann(_) => 3,
        };
        let eps: Vec<[f64; 3]> = (0..self.particles.len())
            .map(|_| {
                let mut e = [0.0; 3];
                for x in e.iter_mut().take(draws) {
                    *x = self.rng.sample(StandardNormal);
                }
                e
            })
            .collect();
        let predict_only = zs.is_empty() && self.cfg.empty_scan_is_no_scan;
        // The car samples from its motion prior up front when there is nothing to condition on
        // (no scan, or the motion-prior proposal); otherwise through `proposal::sample_car` below.
        let car_prior = predict_only || self.cfg.proposal.kind == proposal::ProposalKind::MotionPrior;
        if let (VehicleModel::Ackermann(car), true) = (self.cfg.vehicle_model, car_prior) {
            for (p, e) in self.particles.iter_mut().zip(&eps) {
                let w = [e[0] * car.sigma_x, e[1] * car.sigma_y, e[2] * car.sigma_theta];
                p.pose = car.propagate(&p.pose, control.speed, control.turn_rate, w);
            }
        } else if predict_only {
            for (p, e) in self.particles.iter_mut().zip(&eps) {
                p.pose = motion.propagate(&p.pose, control, [e[0] * motion.sigma_speed, e[1] * motion.sigma_turn]);
            }
        }
        if predict_only {
            // No sensing at this step: prediction only, weights and maps unchanged.
            self.steps += 1;
            let weights = self.weights();
            return StepReport {
                pose: self.pose_estimate(),
                ess: effective_sample_size(&weights),
                resampled: false,
                max_weight: weights[self.best],
                components: self.particles[self.best].map.len(),
            };
        }
        let cfg = &self.cfg;
        let log_l: Vec<f64> = self
            .particles
            .par_iter_mut()
            .zip(eps)
            .map(|(p, e)| {
                let log_ratio = if let VehicleModel::Unicycle = cfg.vehicle_model {
                    let s = proposal::sample(
                        &cfg.proposal,
                        &motion,
                        &cfg.sensor,
                        &p.pose,
                        control,
                        &p.map,
                        zs,
                        [e[0], e[1]],
                    );
                    p.pose = s.pose;
                    s.log_ratio
                } else if let (VehicleModel::Ackermann(car), false) = (cfg.vehicle_model, car_prior) {
                    let s = proposal::sample_car(&cfg.proposal, &car, &cfg.sensor, &p.pose, control, &p.map, zs, e);
                    p.pose = s.pose;
                    s.log_ratio
                } else {
                    0.0
                };
                let (map, log_likelihood) = corrected(cfg, &p.map, &p.pose, zs);
                p.map = Arc::new(map);
                log_likelihood + log_ratio
            })
            .collect();
        let (weights, best, ess) = reweight(&mut self.log_weights, &log_l);
        self.best = best;
        let max_weight = weights[self.best];
        let pose = self.pose_estimate();
        let components = self.particles[self.best].map.len();
        let resampled = resample_if_degenerate(
            &mut self.particles,
            &mut self.log_weights,
            &mut self.best,
            &weights,
            ess,
            self.cfg.resample_fraction,
            &mut self.rng,
        );
        self.steps += 1;
        StepReport { pose, ess, resampled, max_weight, components }
    }
}

/// One particle's corrected map (48)-(50) and `log ζ`: the components the scan touched are pruned
/// and merged, those outside the field of view are kept as they were (first, in order).
fn corrected(cfg: &FilterConfig, map: &[Component], pose: &Pose, zs: &[Measurement]) -> (Vec<Component>, f64) {
    let c = correct(cfg, map, pose, zs);
    let mut map = c.map;
    let mut touched = map.split_off(c.untouched);
    reduce_components(&mut touched, &cfg.reducer);
    map.append(&mut touched);
    (map, c.log_likelihood)
}

/// Index of the largest value, the lowest index on ties.
/// The heading difference `a − b` wrapped, for pose errors.
#[must_use]
pub fn heading_error(a: f64, b: f64) -> f64 {
    wrap_angle(a - b)
}

#[cfg(test)]
#[path = "slam_tests.rs"]
mod tests;
