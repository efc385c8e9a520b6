//! Tests of [`super`]: the vehicle's local step, its fusion and its broadcast.

use super::*;
use crate::models::Measurement;
use nalgebra::Vector2;
use rand_distr::{Distribution, Normal};

/// A straight drive past a row of landmarks, simulated inline (no clutter).
fn drive(cfg: &FilterConfig, seed: u64, steps: usize) -> (Vehicle, Vec<Pose>, Vec<Vector2<f64>>, Pose) {
    let landmarks: Vec<Vector2<f64>> =
        (0..12).map(|i| Vector2::new(20.0 * i as f64, if i % 2 == 0 { 30.0 } else { -25.0 })).collect();
    drive_with(cfg, seed, steps, Control::new(2.0, 0.0), landmarks, false)
}

/// The scan at the initial pose: every particle gets the same map, made of the birth
/// components (48 c) of the scan seen from the initial pose, and the weights stay uniform;
/// an empty scan changes nothing.
#[test]
fn initial_scan_gives_every_particle_the_birth_map_of_the_known_pose() {
    let cfg = small_cfg();
    let pose = Pose::new(1.0, 2.0, 0.5);
    let mut v = Vehicle::new(0, cfg.clone(), pose, 3);
    let before = v.clone();
    v.observe_initial(&[]);
    assert_eq!(v.particles(), before.particles());
    let zs = [Measurement::new(20.0, 0.1), Measurement::new(35.0, -0.4)];
    v.observe_initial(&zs);
    let map = &v.particles()[0].map;
    assert_eq!(map.len(), 2);
    for z in &zs {
        let b = crate::update::birth_component(&cfg, z, &pose);
        let c = map.iter().find(|c| (c.mean - b.mean).norm() < 1e-9).expect("a birth at g(z, x0)");
        assert!((c.cov - b.cov).norm() < 1e-9);
        // empty map: w = P_D Δ r / (κ + P_D Δ r)
        let expect = b.weight / (cfg.clutter_intensity + b.weight);
        assert!((c.weight - expect).abs() < 1e-12, "{c:?}, expected weight {expect}");
    }
    assert!(v.particles().iter().all(|p| Arc::ptr_eq(&p.map, map) && p.pose == pose));
    assert_eq!(v.weights(), before.weights());
}

/// On the straight drive, the scan at the known initial pose anchors the heading: summed
/// over four seeds, the final position error is well below the run without it (whose
/// first-step heading error is unobservable) and small in absolute terms.
#[test]
fn initial_scan_anchors_the_heading() {
    let cfg = small_cfg();
    let landmarks: Vec<Vector2<f64>> =
        (0..12).map(|i| Vector2::new(20.0 * i as f64, if i % 2 == 0 { 30.0 } else { -25.0 })).collect();
    let (mut with, mut without) = (0.0, 0.0);
    for seed in 0..4 {
        for (anchored, sum) in [(true, &mut with), (false, &mut without)] {
            let (v, path, _, _) = drive_with(&cfg, seed, 80, Control::new(2.0, 0.0), landmarks.clone(), anchored);
            *sum += v.pose_estimate().distance(path.last().unwrap());
        }
    }
    assert!(with < 0.6 * without, "with {with} m, without {without} m");
    assert!(with / 4.0 < 1.5, "mean final error {} m", with / 4.0);
}

fn drive_with(
    cfg: &FilterConfig,
    seed: u64,
    steps: usize,
    u: Control,
    landmarks: Vec<Vector2<f64>>,
    initial_scan: bool,
) -> (Vehicle, Vec<Pose>, Vec<Vector2<f64>>, Pose) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xABCD);
    let mut truth = Pose::new(0.0, 0.0, 0.0);
    let mut v = Vehicle::new(0, cfg.clone(), truth, seed);
    if initial_scan {
        let zs = noisy_scan(cfg, &landmarks, &truth, &mut rng);
        v.observe_initial(&zs);
    }
    let mut path = Vec::new();
    let mut dead_reckoning = truth;
    let ns = Normal::new(0.0, cfg.motion.sigma_speed).unwrap();
    let nt = Normal::new(0.0, cfg.motion.sigma_turn).unwrap();
    for _ in 0..steps {
        truth = cfg.motion.propagate(&truth, &u, [0.0, 0.0]);
        let odo = Control::new(u.speed + ns.sample(&mut rng), u.turn_rate + nt.sample(&mut rng));
        dead_reckoning = cfg.motion.propagate(&dead_reckoning, &odo, [0.0, 0.0]);
        let zs = noisy_scan(cfg, &landmarks, &truth, &mut rng);
        v.step(&odo, &zs);
        path.push(truth);
    }
    (v, path, landmarks, dead_reckoning)
}

/// The scan of `landmarks` from `truth`: those in the field of view, range and bearing
/// perturbed by the sensor's noise (range then bearing, landmark by landmark, from `rng`).
fn noisy_scan(cfg: &FilterConfig, landmarks: &[Vector2<f64>], truth: &Pose, rng: &mut ChaCha8Rng) -> Vec<Measurement> {
    let nr = Normal::new(0.0, cfg.sensor.sigma_range).unwrap();
    let nb = Normal::new(0.0, cfg.sensor.sigma_bearing).unwrap();
    landmarks
        .iter()
        .map(|m| cfg.sensor.predict(m, truth))
        .filter(|z| cfg.fov.contains(z))
        .map(|z| Measurement::new(z.range + nr.sample(rng), wrap_angle(z.bearing + nb.sample(rng))))
        .collect()
}

/// A neighbour whose map is this vehicle's own, shifted by 3 m (its frame is off): with
/// frame alignment the fusion leaves the landmarks where they were (within 0.3 m); without,
/// they are pulled towards the shifted copy or doubled.
#[test]
fn alignment_fuses_a_shifted_copy_in_the_own_frame() {
    let mut cfg = small_cfg();
    let (v, _, _, _) = drive(&cfg, 1, 30);
    let before = v.landmarks();
    assert!(before.len() >= 4, "{before:?}");
    let shift = crate::fusion::Rigid2 { theta: 0.0, t: Vector2::new(3.0, -1.0) };
    let sent = v.broadcast_map();
    let shifted = GmMap {
        components: sent.components.iter().map(|c| shift.apply(c)).collect(),
        delta: sent.delta,
        viewpoint: sent.viewpoint.map(|p| shift.pose(&p)),
    };
    let mut moved = |aligned: bool| {
        cfg.fusion_align.enabled = aligned;
        let mut f = v.clone();
        f.cfg = cfg.clone();
        f.fuse(0.5, &[(0.5, &shifted)]);
        let after = f.landmarks();
        let worst = before
            .iter()
            .map(|b| after.iter().map(|a| (a - b).norm()).fold(f64::INFINITY, f64::min))
            .fold(0.0, f64::max);
        (after.len(), worst)
    };
    let (n, worst) = moved(true);
    assert_eq!(n, before.len(), "aligned: worst {worst} m, {before:?}");
    assert!(worst < 0.3, "aligned: a landmark moved {worst} m");
    let (n, worst) = moved(false);
    assert!(n != before.len() || worst > 1.0, "unaligned: {n} landmarks, worst {worst} m");
}

fn small_cfg() -> FilterConfig {
    let mut c = FilterConfig { particles: 100, ..FilterConfig::default() };
    c.fov.max_range = 60.0;
    c
}

#[test]
fn tracks_landmarks_on_a_straight_drive() {
    // Over 160 m the heading error of the first step, unobservable without a prior map,
    // makes the estimate drift (as any SLAM without loop closure), so the check is that the
    // map is built and consistent with the pose.
    let cfg = small_cfg();
    for seed in 0..3 {
        let (v, path, landmarks, _) = drive(&cfg, seed, 80);
        // every landmark passed (and seen more than once) is mapped, within the drift
        let found = v.landmarks();
        for m in landmarks.iter().filter(|m| m.x > 10.0 && m.x < 120.0) {
            let d = found.iter().map(|f| (f - m).norm()).fold(f64::INFINITY, f64::min);
            assert!(d < 10.0, "seed {seed}: landmark {m:?} not mapped (nearest {d})");
        }
        assert!(found.len() <= 2 * landmarks.len(), "{} estimates", found.len());
        // landmarks in view now, seen from the estimated pose, sit where the truth sees them
        let est = v.pose_estimate();
        let truth = path.last().unwrap();
        for m in landmarks.iter().filter(|m| cfg.fov.contains(&cfg.sensor.predict(m, truth))) {
            let z = cfg.sensor.predict(m, truth);
            let expect = cfg.sensor.inverse(&z, &est);
            let d = found.iter().map(|f| (f - expect).norm()).fold(f64::INFINITY, f64::min);
            assert!(d < 2.0, "seed {seed}: landmark {m:?} in view is {d} m off relative to the pose");
        }
    }
}

/// Two laps of a circle among landmarks: the map built on the first lap anchors the second,
/// so the error stays far below dead reckoning on the same odometry, whose heading error
/// keeps growing.
#[test]
fn loop_closure_beats_dead_reckoning() {
    let cfg = small_cfg();
    // radius 2 / 0.05 = 40 m around (0, 40); a lap is 2π / 0.05 ≈ 126 steps
    let landmarks: Vec<Vector2<f64>> = (0..16)
        .map(|i| {
            let a = i as f64 * std::f64::consts::PI / 8.0;
            let r = if i % 2 == 0 { 25.0 } else { 55.0 };
            Vector2::new(r * a.cos(), 40.0 + r * a.sin())
        })
        .collect();
    let (mut err, mut dr) = (0.0, 0.0);
    for seed in 0..4 {
        let (v, path, _, dead) = drive_with(&cfg, seed, 252, Control::new(2.0, 0.05), landmarks.clone(), false);
        err += v.pose_estimate().distance(path.last().unwrap()) / 4.0;
        dr += dead.distance(path.last().unwrap()) / 4.0;
    }
    assert!(err < 0.5 * dr, "mean error {err} m vs dead reckoning {dr} m");
}

#[test]
fn runs_are_deterministic() {
    let cfg = small_cfg();
    let (a, _, _, _) = drive(&cfg, 3, 40);
    let (b, _, _, _) = drive(&cfg, 3, 40);
    assert_eq!(a.particles(), b.particles());
    assert_eq!(a.weights(), b.weights());
    let (c, _, _, _) = drive(&cfg, 4, 40);
    assert_ne!(a.particles(), c.particles());
}

#[test]
fn weights_stay_normalised_and_map_particle_survives_resampling() {
    let cfg = FilterConfig { resample_fraction: 1.0, ..small_cfg() };
    let (v, _, _, _) = drive(&cfg, 11, 20);
    let s: f64 = v.weights().iter().sum();
    assert!((s - 1.0).abs() < 1e-12);
    assert!(v.best_particle() < v.particles().len());
}

#[test]
fn fusing_with_itself_changes_nothing_much() {
    let cfg = small_cfg();
    // the identity holds for the MAP estimate: every particle holding the MAP map fuses
    // with itself (the EAP mixture differs from each particle's own map)
    let cfg = FilterConfig { estimate: EstimateKind::Map, ..cfg };
    let (mut v, _, _, _) = drive(&cfg, 5, 30);
    // fuse(a, a) = a up to the reducer, which also runs after a fusion
    let mut before = v.map_estimate();
    let copy = before.clone();
    before.reduce(&cfg.reducer);
    v.fuse(0.5, &[(0.5, &copy)]);
    let after = v.map_estimate();
    assert_eq!(before.len(), after.len());
    for (a, b) in before.components.iter().zip(&after.components) {
        assert!((a.weight - b.weight).abs() < 1e-6 * a.weight.max(1e-3));
        assert!((a.mean - b.mean).norm() < 1e-6);
    }
}

/// Fusing once per distinct (shared) map gives exactly what fusing every particle's map on
/// its own gives.
#[test]
fn shared_map_fusion_equals_per_particle_fusion() {
    let cfg = FilterConfig { resample_fraction: 1.0, ..small_cfg() };
    let (v, _, _, _) = drive(&cfg, 9, 25);
    let distinct = (0..v.particles().len())
        .filter(|&i| (0..i).all(|j| !Arc::ptr_eq(&v.particles()[i].map, &v.particles()[j].map)))
        .count();
    assert!(distinct < v.particles().len(), "resampling shares maps");
    let (other, _, _, _) = drive(&cfg, 10, 25);
    let nb_map = other.map_estimate();
    let mut fused = v.clone();
    fused.fuse(0.5, &[(0.5, &nb_map)]);
    let nb = Neighbourhood::new(0.5, &[(0.5, &nb_map)], FusionConfig::from(&cfg));
    for (p, f) in v.particles().iter().zip(fused.particles()) {
        let expect = nb.fuse(&GmMap { components: p.map.to_vec(), delta: cfg.delta, viewpoint: None }).components;
        assert_eq!(*f.map, expect);
    }
}

/// The fusion works in the buffers of the maps it alone holds, and copies the others: a
/// clone's maps stay as they were, and the vehicle fuses to the same maps whether its maps
/// were shared with a clone or not ([`Vehicle::unshared`], which keeps the sharing
/// between particles).
#[test]
fn fusion_in_place_leaves_a_clones_maps_alone() {
    let cfg = FilterConfig { resample_fraction: 1.0, ..small_cfg() };
    let (v, _, _, _) = drive(&cfg, 9, 25);
    let (other, _, _, _) = drive(&cfg, 10, 25);
    let sent = GmMap { viewpoint: Some(other.pose_estimate()), ..other.map_estimate() };
    let snapshot: Vec<Vec<Component>> = v.particles().iter().map(|p| p.map.to_vec()).collect();
    let mut shared = v.clone();
    let mut alone = v.unshared();
    let sharing = |v: &Vehicle| -> Vec<Vec<bool>> {
        let ps = v.particles();
        ps.iter().map(|a| ps.iter().map(|b| Arc::ptr_eq(&a.map, &b.map)).collect()).collect()
    };
    assert_eq!(sharing(&alone), sharing(&v), "unshared keeps the sharing between particles");
    assert!(v.particles().iter().zip(alone.particles()).all(|(a, b)| !Arc::ptr_eq(&a.map, &b.map)));
    shared.fuse(0.5, &[(0.5, &sent)]);
    alone.fuse(0.5, &[(0.5, &sent)]);
    assert_eq!(sharing(&alone), sharing(&v), "the particles of a group still share one map");
    let maps = |v: &Vehicle| v.particles().iter().map(|p| p.map.to_vec()).collect::<Vec<_>>();
    assert_eq!(maps(&v), snapshot, "the clone's maps are untouched");
    assert_eq!(maps(&shared), maps(&alone));
    assert_ne!(maps(&alone), snapshot, "the fusion changed something");
}

/// `broadcast_estimate = "map"` sends the MAP particle's map (12), with the broadcast
/// threshold and the viewpoint, while the vehicle's own estimates (map and pose) stay EAP;
/// unset, the broadcast is of the kind `estimate` names.
#[test]
fn broadcast_estimate_picks_the_sent_map() {
    let cfg = FilterConfig { resample_fraction: 1.0, ..small_cfg() };
    let sent_part = |mut m: GmMap| {
        m.components.retain(|c| c.weight >= cfg.broadcast_threshold);
        m.components
    };
    let (v, _, _, _) = drive(&cfg, 9, 25);
    let eap = v.broadcast_map();
    assert_eq!(eap.components, sent_part(v.map_estimate()));
    let map_cfg = FilterConfig { broadcast_estimate: Some(EstimateKind::Map), ..cfg.clone() };
    let (w, _, _, _) = drive(&map_cfg, 9, 25);
    assert_eq!((w.map_estimate(), w.pose_estimate()), (v.map_estimate(), v.pose_estimate()));
    let sent = w.broadcast_map();
    assert_eq!(sent.components, sent_part(w.landmark_map()));
    assert_ne!(sent.components, eap.components, "the MAP map is not the mixture");
    assert_eq!(sent.viewpoint, Some(w.pose_estimate()));
    let all_map = FilterConfig { estimate: EstimateKind::Map, ..cfg.clone() };
    let (u, _, _, _) = drive(&all_map, 9, 25);
    assert_eq!(u.broadcast_map().components, sent.components, "unset, it follows `estimate`");
}

/// Remark 3 (34): every particle takes one fused estimate, the map of the broadcast kind (here
/// the MAP map) fused with the neighbour's, followed by the imports.
#[test]
fn remark3_gives_every_particle_the_fused_broadcast_estimate() {
    let cfg = FilterConfig {
        remark3: true,
        broadcast_estimate: Some(EstimateKind::Map),
        resample_fraction: 1.0,
        ..small_cfg()
    };
    let (v, _, _, _) = drive(&cfg, 9, 25);
    let (other, _, _, _) = drive(&cfg, 10, 25);
    let sent = other.broadcast_map();
    let mut fused = v.clone();
    fused.fuse(0.5, &[(0.5, &sent)]);
    let nb = Neighbourhood::viewed_from(Some(v.pose_estimate()), 0.5, &[(0.5, &sent)], FusionConfig::from(&cfg));
    let mut expect = nb.fuse(&v.landmark_map()).components;
    expect.extend(nb.imports(&v.particles()[v.best_particle()].map));
    let first = &fused.particles()[0].map;
    assert!(fused.particles().iter().all(|p| Arc::ptr_eq(&p.map, first)));
    assert_eq!(**first, expect);
    assert_ne!(**first, v.landmark_map().components, "the fusion changed the map");
}

/// The frame variance widens the broadcast covariances by σ² I and nothing else: the
/// weights, means and off-diagonal terms are those of `D̂`, the vehicle's own maps stay
/// as they were, and 0 sends `D̂` as it is.
#[test]
fn broadcast_frame_variance_widens_only_the_sent_covariances() {
    let cov = nalgebra::Matrix2::new(2.0, 0.5, 0.5, 1.0);
    let held = Component::new(0.75, Vector2::new(3.0, -4.0), cov);
    let faint = Component::new(1e-4, Vector2::new(30.0, 40.0), cov);
    let cfg = FilterConfig { particles: 4, ..small_cfg() };
    let plain = Vehicle::with_initial_map(0, cfg.clone(), Pose::new(0.0, 0.0, 0.0), 1, vec![held, faint]);
    let sent = plain.broadcast_map();
    assert_eq!(sent.components.len(), 1, "the faint component stays below the broadcast threshold");
    assert_eq!(sent.components[0].mean, held.mean);
    assert_eq!(sent.components[0].cov, cov);
    assert!((sent.components[0].weight - 0.75).abs() < 1e-12, "{}", sent.components[0].weight);

    let wide_cfg = FilterConfig { broadcast_frame_variance: 2.5, ..cfg };
    let wide = Vehicle::with_initial_map(0, wide_cfg, Pose::new(0.0, 0.0, 0.0), 1, vec![held, faint]);
    let widened = wide.broadcast_map();
    assert_eq!(widened.components.len(), 1);
    let c = widened.components[0];
    assert_eq!((c.weight, c.mean), (sent.components[0].weight, held.mean));
    assert_eq!(c.cov, nalgebra::Matrix2::new(4.5, 0.5, 0.5, 3.5));
    assert_eq!(widened.viewpoint, sent.viewpoint);
    assert_eq!(wide.map_estimate(), plain.map_estimate(), "only the message is widened");
}

/// `[filter.fusion_import]`: a confirmed landmark of the neighbour far outside both fields
/// of view ends every particle map, unchanged, and is extracted; a light one is not taken.
#[test]
fn fusion_imports_the_neighbours_confirmed_landmarks_into_every_particle() {
    let cfg = small_cfg();
    let (v, _, _, _) = drive(&cfg, 3, 20);
    let far = Component::new(1.0, Vector2::new(-500.0, 400.0), nalgebra::Matrix2::identity());
    let faint = Component::new(0.3, Vector2::new(-500.0, -400.0), nalgebra::Matrix2::identity());
    let sent = GmMap { components: vec![far, faint], delta: cfg.delta, viewpoint: Some(Pose::new(-500.0, 0.0, 0.0)) };
    let mut fused = v.clone();
    fused.fuse(0.5, &[(0.5, &sent)]);
    assert!(fused.particles().iter().all(|p| p.map.last() == Some(&far)));
    assert!(fused.particles().iter().all(|p| !p.map.contains(&faint)));
    assert!(fused.landmarks().contains(&far.mean));
    let mut off = v.clone();
    off.cfg.fusion_import.enabled = false;
    off.fuse(0.5, &[(0.5, &sent)]);
    assert!(off.particles().iter().all(|p| !p.map.contains(&far)));
}

#[test]
fn seeds_differ_per_vehicle_and_trial() {
    let a = vehicle_seed(1, 0, 0);
    assert_ne!(a, vehicle_seed(1, 0, 1));
    assert_ne!(a, vehicle_seed(1, 1, 0));
    assert_ne!(a, vehicle_seed(2, 0, 0));
    assert_eq!(a, vehicle_seed(1, 0, 0));
}

/// The car (55)-(58) through the linearized proposal (`proposal::sample_car`): a car driving
/// a gentle arc past a row of landmarks with noisy encoder speed and steering, filtered with
/// additive pose noise of the car model. Returns the mean and the final position error of
/// the estimate, and the mean error of dead reckoning on the same odometry.
fn car_drive(kind: crate::proposal::ProposalKind, seed: u64) -> (f64, f64, f64) {
    use crate::ackermann::AckermannModel;
    let car = AckermannModel { sigma_x: 0.05, sigma_y: 0.05, sigma_theta: 0.004, ..AckermannModel::victoria_park(0.1) };
    let mut cfg = small_cfg();
    cfg.vehicle_model = VehicleModel::Ackermann(car);
    cfg.proposal.kind = kind;
    let landmarks: Vec<Vector2<f64>> =
        (0..15).map(|i| Vector2::new(10.0 * f64::from(i), if i % 2 == 0 { 12.0 } else { -10.0 })).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xCA7);
    let (speed, steer) = (10.0, 0.002);
    let ns = Normal::new(0.0, 0.3).unwrap();
    let na = Normal::new(0.0, 0.01).unwrap();
    let mut truth = Pose::new(0.0, 0.0, 0.0);
    let mut dead = truth;
    let mut v = Vehicle::new(0, cfg.clone(), truth, seed);
    let (mut err, mut dead_err, mut last) = (0.0, 0.0, 0.0);
    let steps = 120;
    for _ in 0..steps {
        truth = car.propagate(&truth, speed, steer, [0.0; 3]);
        let odo = Control::new(speed + ns.sample(&mut rng), steer + na.sample(&mut rng));
        dead = car.propagate(&dead, odo.speed, odo.turn_rate, [0.0; 3]);
        let zs = noisy_scan(&cfg, &landmarks, &truth, &mut rng);
        let est = v.step(&odo, &zs).pose;
        last = (est.x - truth.x).hypot(est.y - truth.y);
        err += last;
        dead_err += (dead.x - truth.x).hypot(dead.y - truth.y);
    }
    (err / f64::from(steps), last, dead_err / f64::from(steps))
}

/// The car keeps its track through either proposal (the up-front motion-prior draw and
/// `proposal::sample_car`): over 120 steps (120 m) the estimate stays within 0.75 m on
/// average and 1.5 m at the end, and over three seeds its mean error is at most 3/4 of dead
/// reckoning's on the same odometry.
#[test]
fn car_tracks_a_drive_with_either_proposal() {
    use crate::proposal::ProposalKind;
    for kind in [ProposalKind::Linearized, ProposalKind::MotionPrior] {
        let (mut sum, mut dead_sum) = (0.0, 0.0);
        for seed in [1, 2, 3] {
            let (mean, last, dead) = car_drive(kind, seed);
            assert!(mean < 0.75 && last < 1.5, "{kind:?} seed {seed}: mean {mean} m, final {last} m");
            sum += mean;
            dead_sum += dead;
        }
        assert!(sum < 0.75 * dead_sum, "{kind:?}: {} m against dead reckoning {} m", sum / 3.0, dead_sum / 3.0);
    }
}
