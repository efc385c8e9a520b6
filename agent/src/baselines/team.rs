//! The in-process team loop of [`crate::team::Team`] for any [`DistributedEstimator`]: per
//! step, L consensus iterations with the team's consensus weights ([`WeightRule`], Metropolis
//! by default) over the step's links (every vehicle broadcasts, then fuses exactly the
//! neighbours' messages of the same iteration), then every vehicle's local step. Vehicles run in
//! parallel (rayon); the math of each is sequential and its inputs are fixed before the parallel
//! part, so the result does not depend on scheduling.

use super::estimator::{DistributedEstimator, TeamEstimator};
use super::{BaselineError, Scan};
use crate::consensus::WeightRule;
use crate::models::{Control, Pose};
use crate::team::VehicleStepOutcome;
use nalgebra::Vector2;
use rayon::prelude::*;
use std::time::Instant;

/// A distributed team of estimators of one kind.
#[derive(Clone, Debug)]
pub struct DistributedTeam<E> {
    members: Vec<E>,
    consensus_steps: usize,
    weight_rule: WeightRule,
}

impl<E: DistributedEstimator> DistributedTeam<E> {
    /// `members[i].id()` must equal `i`.
    #[must_use]
    pub fn new(members: Vec<E>, consensus_steps: usize) -> Self {
        debug_assert!(members.iter().enumerate().all(|(i, v)| v.id() == i));
        Self { members, consensus_steps, weight_rule: WeightRule::default() }
    }

    /// The same team with consensus weights by `rule` instead of Metropolis weights, resolved
    /// for the team's L ([`WeightRule::per_iteration`]: a per-step ε is split over the
    /// iterations).
    #[must_use]
    pub fn with_weight_rule(mut self, rule: WeightRule) -> Self {
        self.weight_rule = rule.per_iteration(self.consensus_steps);
        self
    }

    /// The rule of each consensus iteration (a per-step rule already resolved for L).
    #[must_use]
    pub fn weight_rule(&self) -> WeightRule {
        self.weight_rule
    }

    #[must_use]
    pub fn members(&self) -> &[E] {
        &self.members
    }

    #[must_use]
    pub fn consensus_steps(&self) -> usize {
        self.consensus_steps
    }
}

impl<E: DistributedEstimator> DistributedTeam<E> {
    /// [`TeamEstimator::step`], calling `on_round(ℓ, published)` in every consensus iteration ℓ
    /// with the messages the vehicles published (indexed by vehicle) before they fuse them. The
    /// observer only reads: the math and its order are those of `step`, bit for bit.
    ///
    /// # Errors
    /// As [`TeamEstimator::step`].
    pub fn step_observed(
        &mut self,
        controls: &[Control],
        scans: &[Scan<'_>],
        edges: &[(usize, usize)],
        mut on_round: impl FnMut(usize, &[E::Message]),
    ) -> Result<Vec<VehicleStepOutcome>, BaselineError> {
        let n = self.members.len();
        for (what, got) in [("controls", controls.len()), ("scans", scans.len())] {
            if got != n {
                return Err(BaselineError::TeamInputs { what, got, vehicles: n });
            }
        }
        let weights = self.weight_rule.weights(n, edges)?;
        let mut fusion_seconds = vec![0.0; n];
        let mut sent = vec![0usize; n];
        for round in 0..self.consensus_steps {
            // Computing the broadcast estimate (Algorithm 2, steps 2 and 9) is part of the
            // consensus iteration's cost, so it is timed as fusion. A vehicle that nobody hears
            // this iteration (no neighbour; links are undirected) publishes the empty
            // `unheard` message instead: nothing fuses it.
            let (published, broadcast_seconds): (Vec<E::Message>, Vec<f64>) = self
                .members
                .par_iter()
                .zip(&weights.neighbours)
                .map(|(v, heard_by)| {
                    let start = Instant::now();
                    let m = if heard_by.is_empty() { v.unheard() } else { v.broadcast() };
                    (m, start.elapsed().as_secs_f64())
                })
                .unzip();
            on_round(round, &published);
            let times: Vec<f64> = self
                .members
                .par_iter_mut()
                .enumerate()
                .map(|(r, v)| {
                    let nbs: Vec<(f64, &E::Message)> =
                        weights.neighbours[r].iter().map(|&(s, w)| (w, &published[s])).collect();
                    let start = Instant::now();
                    v.fuse(weights.own[r], &nbs);
                    start.elapsed().as_secs_f64()
                })
                .collect();
            for r in 0..n {
                fusion_seconds[r] += broadcast_seconds[r] + times[r];
                if !weights.neighbours[r].is_empty() {
                    sent[r] += E::message_len(&published[r]);
                }
            }
        }
        self.members
            .par_iter_mut()
            .enumerate()
            .map(|(r, v)| {
                let start = Instant::now();
                let report = v.local_step(&controls[r], &scans[r])?;
                Ok(VehicleStepOutcome {
                    report,
                    local_seconds: start.elapsed().as_secs_f64(),
                    fusion_seconds: fusion_seconds[r],
                    components_sent: sent[r],
                    neighbours: weights.neighbours[r].len(),
                })
            })
            .collect()
    }

    /// Mutable access to vehicle `i` (e.g. its scan at the initial pose).
    pub fn member_mut(&mut self, i: usize) -> &mut E {
        &mut self.members[i]
    }
}

impl<E: DistributedEstimator> TeamEstimator for DistributedTeam<E> {
    fn vehicle_count(&self) -> usize {
        self.members.len()
    }

    fn step(
        &mut self,
        controls: &[Control],
        scans: &[Scan<'_>],
        edges: &[(usize, usize)],
    ) -> Result<Vec<VehicleStepOutcome>, BaselineError> {
        self.step_observed(controls, scans, edges, |_, _| {})
    }

    fn pose_estimate(&self, vehicle: usize) -> Pose {
        self.members[vehicle].pose_estimate()
    }

    fn landmarks(&self, vehicle: usize) -> Vec<Vector2<f64>> {
        self.members[vehicle].landmarks()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::FilterConfig;
    use crate::gm::GmMap;
    use crate::models::{wrap_angle, Measurement};
    use crate::slam::Vehicle;
    use crate::team::{Team, TeamInputs};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// DMV-PHD-SLAM behind the trait: `DistributedTeam<Vehicle>` and `Team` give the same
    /// particles, weights and outcomes bit for bit on a two-vehicle drive with a link.
    #[test]
    fn vehicle_behind_the_trait_is_bit_identical_to_team() {
        let mut cfg = FilterConfig { particles: 20, ..FilterConfig::default() };
        cfg.fov.max_range = 60.0;
        let starts = [Pose::new(0.0, 0.0, 0.0), Pose::new(0.0, 20.0, 0.0)];
        let mk = || -> Vec<Vehicle> {
            starts.iter().enumerate().map(|(i, p)| Vehicle::new(i, cfg.clone(), *p, 7 + i as u64)).collect()
        };
        let mut team = Team::new(mk(), 1);
        let mut generic = DistributedTeam::new(mk(), 1);
        let landmarks: Vec<Vector2<f64>> =
            (0..6).map(|i| Vector2::new(15.0 * i as f64, 40.0 - 60.0 * (i % 2) as f64)).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let nr = Normal::new(0.0, cfg.sensor.sigma_range).unwrap();
        let nb = Normal::new(0.0, cfg.sensor.sigma_bearing).unwrap();
        let mut truth = starts;
        let u = Control::new(2.0, 0.0);
        for _ in 0..15 {
            let scans: Vec<Vec<Measurement>> = truth
                .iter_mut()
                .map(|t| {
                    *t = cfg.motion.propagate(t, &u, [0.0, 0.0]);
                    landmarks
                        .iter()
                        .map(|m| cfg.sensor.predict(m, t))
                        .filter(|z| cfg.fov.contains(z))
                        .map(|z| {
                            Measurement::new(z.range + nr.sample(&mut rng), wrap_angle(z.bearing + nb.sample(&mut rng)))
                        })
                        .collect()
                })
                .collect();
            let controls = [u, u];
            let edges = [(0, 1)];
            let a = team.step(&TeamInputs { controls: &controls, scans: &scans, edges: &edges });
            let wrapped: Vec<Scan<'_>> = scans.iter().map(|s| Scan::unlabelled(s)).collect();
            let b = generic.step(&controls, &wrapped, &edges).unwrap();
            for (x, y) in a.iter().zip(&b) {
                assert_eq!(x.report, y.report);
                assert_eq!(x.components_sent, y.components_sent);
                assert_eq!(x.neighbours, y.neighbours);
            }
        }
        for (x, y) in team.vehicles().iter().zip(generic.members()) {
            assert_eq!(x.particles(), y.particles());
            assert_eq!(x.weights(), y.weights());
        }
        assert_eq!(generic.landmarks(0), team.vehicles()[0].landmarks());
    }

    /// A vehicle nobody hears in a round publishes the empty `unheard` map; the vehicles of a
    /// link publish their broadcast map. Nothing else changes: the isolated vehicle's step is
    /// that of a team where it is alone.
    #[test]
    fn an_unheard_vehicle_publishes_an_empty_map() {
        let mut cfg = FilterConfig { particles: 10, ..FilterConfig::default() };
        cfg.fov.max_range = 60.0;
        let starts = [Pose::new(0.0, 0.0, 0.0), Pose::new(0.0, 20.0, 0.0), Pose::new(0.0, -20.0, 0.0)];
        let mk = |i: usize| Vehicle::new(i, cfg.clone(), starts[i], 7 + i as u64);
        let mut team = DistributedTeam::new((0..3).map(mk).collect(), 1);
        // vehicle 2 on its own: the same seed and start, id 0 of a team of one
        let mut alone = DistributedTeam::new(vec![Vehicle::new(0, cfg.clone(), starts[2], 9)], 1);
        let z = [Measurement::new(20.0, 0.1), Measurement::new(35.0, -0.4)];
        let u = Control::new(2.0, 0.0);
        for k in 0..3 {
            let expected: Vec<GmMap> = team.members()[..2].iter().map(Vehicle::broadcast_map).collect();
            assert!(k == 0 || expected.iter().all(|m| !m.is_empty()), "maps after the first correction");
            let mut published: Vec<Vec<GmMap>> = Vec::new();
            let scans = [Scan::unlabelled(&z), Scan::unlabelled(&z), Scan::unlabelled(&z)];
            let out = team.step_observed(&[u, u, u], &scans, &[(0, 1)], |_, m| published.push(m.to_vec())).unwrap();
            assert_eq!(published.len(), 1);
            assert_eq!(published[0][..2], expected[..]);
            assert!(published[0][2].is_empty());
            assert_eq!((out[2].components_sent, out[2].neighbours), (0, 0));
            let solo = alone.step(&[u], &[Scan::unlabelled(&z)], &[]).unwrap();
            assert_eq!(out[2].report, solo[0].report);
        }
        assert_eq!(team.members()[2].particles(), alone.members()[0].particles());
    }

    #[test]
    fn bad_inputs_are_errors() {
        let cfg = FilterConfig { particles: 2, ..FilterConfig::default() };
        let mut t = DistributedTeam::new(vec![Vehicle::new(0, cfg, Pose::default(), 1)], 1);
        let e = t.step(&[], &[Scan::unlabelled(&[])], &[]).unwrap_err();
        assert_eq!(e, BaselineError::TeamInputs { what: "controls", got: 0, vehicles: 1 });
        let e = t.step(&[Control::default()], &[Scan::unlabelled(&[])], &[(0, 3)]).unwrap_err();
        assert!(e.to_string().contains("vehicle 3"), "{e}");
    }
}
