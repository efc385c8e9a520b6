//! Simulator: determinism and stream independence, the step convention, noise statistics,
//! detections, clutter, shuffling, links and stats; and the paper-sim design constraints.

use crate::scenario::{load, parse, Scenario};
use crate::sim::{distance_edges, rng_for, simulate, splitmix64, stats, RngPurpose, SimRun, SimStep, VehicleStep};
use dmv_agent::{Control, Measurement, Pose, UnicycleModel};
use nalgebra::Vector2;
use rand::RngCore;

/// A small world; `extra` is appended (e.g. a `[filter]` table).
fn world(sensor: &str, landmarks: &str, steps: usize, extra: &str) -> Scenario {
    let text = format!(
        r#"seed = 9
dt = 1.0
steps = {steps}
comm_range = 50.0
area = {{ x = [-500.0, 500.0], y = [-500.0, 500.0] }}
landmarks = {landmarks}
odometry = {{ sigma_speed = 0.2, sigma_turn = 0.05 }}
sensor = {sensor}
fov = {{ min_range = 0.0, max_range = 100.0, min_bearing = -1.5, max_bearing = 1.5 }}
[[vehicles]]
initial_pose = {{ x = 0.0, y = 0.0, theta = 0.0 }}
controls = [{{ steps = {steps}, speed = 1.0, turn_rate = 0.01 }}]
[[vehicles]]
initial_pose = {{ x = 0.0, y = 60.0, theta = 0.0 }}
controls = [{{ steps = {steps}, speed = 0.5 }}]
{extra}"#
    );
    parse(&text, "sim-test.toml").unwrap()
}

const NOISY: &str =
    "{ sigma_range = 1.0, sigma_bearing = 0.01, detection_probability = 0.9, clutter_intensity = 0.01 }";
const EXACT: &str = "{ sigma_range = 0.0, sigma_bearing = 0.0, detection_probability = 1.0, clutter_intensity = 0.0 }";
const FILTER_OK: &str =
    "[filter]\nclutter_intensity = 0.01\n[filter.sensor]\nsigma_range = 1.0\nsigma_bearing = 0.01\n";

#[test]
fn runs_are_deterministic_and_trials_differ() {
    let s = world(NOISY, "{ count = 40, seed = 2 }", 100, "");
    assert_eq!(simulate(&s, 4), simulate(&s, 4));
    let (a, b) = (simulate(&s, 4), simulate(&s, 5));
    assert_ne!(a.steps[0].vehicles[0].odometry, b.steps[0].vehicles[0].odometry);
    // the truth does not depend on the trial
    assert_eq!(a.steps[99].vehicles[1].true_pose, b.steps[99].vehicles[1].true_pose);
}

#[test]
fn vehicles_have_independent_streams() {
    // changing vehicle 1's plan leaves vehicle 0's noise, scans and all untouched
    let s = world(NOISY, "{ count = 40, seed = 2 }", 60, "");
    let mut t = s.clone();
    t.vehicles[1].controls = vec![Control::new(3.0, -0.05); 60];
    let (a, b) = (simulate(&s, 1), simulate(&t, 1));
    for (x, y) in a.steps.iter().zip(&b.steps) {
        assert_eq!(x.vehicles[0], y.vehicles[0]);
    }
    assert_ne!(a.steps[59].vehicles[1].true_pose, b.steps[59].vehicles[1].true_pose);
}

#[test]
fn rng_streams() {
    // SplitMix64 reference value: first output of the generator seeded with 0
    assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
    let draw = |seed, trial, v, p| rng_for(seed, trial, v, p).next_u64();
    assert_eq!(draw(1, 2, 3, RngPurpose::Odometry), draw(1, 2, 3, RngPurpose::Odometry));
    let all = [
        draw(1, 2, 3, RngPurpose::Odometry),
        draw(1, 2, 3, RngPurpose::Detection),
        draw(1, 2, 4, RngPurpose::Odometry),
        draw(1, 3, 3, RngPurpose::Odometry),
        draw(2, 2, 3, RngPurpose::Odometry),
        draw(2, 1, 3, RngPurpose::Odometry),
        draw(1, 2, 3, RngPurpose::Filter),
    ];
    for i in 0..all.len() {
        for j in i + 1..all.len() {
            assert_ne!(all[i], all[j], "streams {i} and {j} coincide");
        }
    }
}

#[test]
fn step_convention_and_odometry_noise() {
    let s = world(NOISY, "[]", 2000, "");
    let run = simulate(&s, 0);
    let m = UnicycleModel { dt: 1.0, sigma_speed: 0.0, sigma_turn: 0.0 };
    // step 0 applies u_0 to the initial pose; step t applies u_t to step t-1's pose
    let p0 = m.propagate(&s.vehicles[0].initial_pose, &s.vehicles[0].controls[0], [0.0, 0.0]);
    assert_eq!(run.steps[0].vehicles[0].true_pose, p0);
    assert_eq!(run.initial_poses[0], s.vehicles[0].initial_pose);
    for t in 1..2000 {
        let prev = run.steps[t - 1].vehicles[0].true_pose;
        assert_eq!(run.steps[t].vehicles[0].true_pose, m.propagate(&prev, &s.vehicles[0].controls[t], [0.0, 0.0]));
        assert_eq!(run.steps[t].t, t);
    }
    // odometry = control + N(0, σ²): mean within 4 standard errors, σ within 6 %
    let (mut e, mut e2) = ([0.0; 2], [0.0; 2]);
    for st in &run.steps {
        let v = &st.vehicles[0];
        let d = [v.odometry.speed - 1.0, v.odometry.turn_rate - 0.01];
        for k in 0..2 {
            e[k] += d[k];
            e2[k] += d[k] * d[k];
        }
    }
    for (k, sigma) in [0.2, 0.05].into_iter().enumerate() {
        let mean = e[k] / 2000.0;
        let sd = (e2[k] / 2000.0 - mean * mean).sqrt();
        assert!(mean.abs() < 4.0 * sigma / 2000f64.sqrt(), "mean {mean}");
        assert!((sd / sigma - 1.0).abs() < 0.06, "sd {sd} vs {sigma}");
    }
}

#[test]
fn noiseless_sensor_measures_exactly_the_landmarks_in_view() {
    let lms = "[[30.0, 5.0], [80.0, -40.0], [-20.0, 0.0], [10.0, 150.0], [200.0, 0.0]]";
    let s = world(EXACT, lms, 120, FILTER_OK);
    let run = simulate(&s, 0);
    let mut seen_any = false;
    for st in &run.steps {
        for v in &st.vehicles {
            let mut expect: Vec<Measurement> =
                v.in_view.iter().map(|&j| s.world.sensor.predict(&s.landmarks[j], &v.true_pose)).collect();
            let mut got = v.measurements.clone();
            let key = |m: &Measurement| (m.range, m.bearing);
            expect.sort_by(|a, b| key(a).partial_cmp(&key(b)).unwrap());
            got.sort_by(|a, b| key(a).partial_cmp(&key(b)).unwrap());
            assert_eq!(got, expect);
            // in_view is exactly the landmarks whose true measurement is in the FoV
            for (j, lm) in s.landmarks.iter().enumerate() {
                let inside = s.world.fov.contains(&s.world.sensor.predict(lm, &v.true_pose));
                assert_eq!(inside, v.in_view.contains(&j));
            }
            seen_any |= !v.in_view.is_empty();
        }
    }
    assert!(seen_any);
}

#[test]
fn detection_probability_and_measurement_noise() {
    // one landmark always in view of vehicle 0 (it drives slowly towards it); P_D = 0.9
    let sensor = "{ sigma_range = 1.0, sigma_bearing = 0.01, detection_probability = 0.9, clutter_intensity = 0.0 }";
    let mut s = world(sensor, "[[400.0, 0.0]]", 3000, FILTER_OK);
    s.vehicles[0].controls = vec![Control::new(0.01, 0.0); 3000];
    s.vehicles[0].initial_pose = Pose::new(320.0, 0.0, 0.0);
    let run = simulate(&s, 7);
    let (mut hits, mut n, mut r_err, mut r_err2) = (0, 0, 0.0, 0.0);
    for st in &run.steps {
        let v = &st.vehicles[0];
        assert_eq!(v.in_view, vec![0]);
        n += 1;
        if let Some(z) = v.measurements.first() {
            hits += 1;
            let truth = s.world.sensor.predict(&s.landmarks[0], &v.true_pose);
            r_err += z.range - truth.range;
            r_err2 += (z.range - truth.range).powi(2);
        }
    }
    let pd = hits as f64 / n as f64;
    // binomial σ = √(0.09 / 3000) ≈ 0.0055
    assert!((pd - 0.9).abs() < 0.025, "P_D estimate {pd}");
    let mean = r_err / hits as f64;
    let sd = (r_err2 / hits as f64 - mean * mean).sqrt();
    assert!(mean.abs() < 0.1 && (sd - 1.0).abs() < 0.06, "range noise mean {mean} sd {sd}");
}

#[test]
fn clutter_is_poisson_uniform_in_the_fov_and_shuffled() {
    let sensor = "{ sigma_range = 0.0, sigma_bearing = 0.0, detection_probability = 1.0, clutter_intensity = 0.01 }";
    let s = world(sensor, "[[30.0, 5.0], [60.0, 10.0], [40.0, -20.0]]", 1500, FILTER_OK);
    let run = simulate(&s, 3);
    let f = s.world.fov;
    let lambda = 0.01 * f.measurement_area(); // 3.0 per scan
    let (mut count, mut r_sum, mut scans, mut clutter_before_detection) = (0usize, 0.0, 0usize, false);
    for st in &run.steps {
        let v = &st.vehicles[0];
        let truth: Vec<Measurement> =
            v.in_view.iter().map(|&j| s.world.sensor.predict(&s.landmarks[j], &v.true_pose)).collect();
        let is_detection = |z: &Measurement| truth.contains(z);
        let clutter: Vec<&Measurement> = v.measurements.iter().filter(|z| !is_detection(z)).collect();
        assert_eq!(v.measurements.len() - clutter.len(), truth.len());
        // the labels follow the shuffle: a detection carries its landmark, clutter none
        assert_eq!(v.labels.len(), v.measurements.len());
        for (z, l) in v.measurements.iter().zip(&v.labels) {
            match l {
                Some(j) => assert_eq!(*z, s.world.sensor.predict(&s.landmarks[*j], &v.true_pose)),
                None => assert!(!is_detection(z)),
            }
        }
        count += clutter.len();
        r_sum += clutter.iter().map(|z| z.range).sum::<f64>();
        assert!(clutter.iter().all(|z| f.contains(z)));
        if let Some(first_clutter) = v.measurements.iter().position(|z| !is_detection(z)) {
            clutter_before_detection |= v.measurements[first_clutter..].iter().any(is_detection);
        }
        scans += 1;
    }
    let mean = count as f64 / scans as f64;
    assert!((mean - lambda).abs() < 4.0 * (lambda / scans as f64).sqrt(), "clutter mean {mean} vs {lambda}");
    let r_mean = r_sum / count as f64;
    assert!((r_mean - 50.0).abs() < 2.0, "clutter range mean {r_mean}");
    assert!(clutter_before_detection, "scans are not shuffled");
}

#[test]
fn links_follow_the_distance_rule() {
    let poses =
        [Pose::new(0.0, 0.0, 0.0), Pose::new(3.0, 4.0, 0.0), Pose::new(10.0, 0.0, 0.0), Pose::new(0.0, 5.0, 1.0)];
    assert_eq!(distance_edges(&poses, 5.0), vec![(1, 3)]);
    assert_eq!(distance_edges(&poses, 5.0001), vec![(0, 1), (0, 3), (1, 3)]);
    assert_eq!(distance_edges(&poses, 100.0).len(), 6);
    // in a run the two vehicles start 60 m apart with T_d = 50, then vehicle 0 pulls ahead
    let s = world(EXACT, "[]", 30, FILTER_OK);
    let run = simulate(&s, 0);
    for st in &run.steps {
        let d = st.vehicles[0].true_pose.distance(&st.vehicles[1].true_pose);
        assert_eq!(st.edges.is_empty(), d >= 50.0);
        assert!(st.edges.windows(2).all(|w| w[0] < w[1]));
    }
}

#[test]
fn stats_on_a_hand_made_run() {
    let vs = |x: f64, in_view: Vec<usize>| VehicleStep {
        true_pose: Pose::new(x, 0.0, 0.0),
        has_truth: true,
        odometry: Control::default(),
        measurements: vec![Measurement::default(); in_view.len() + 1],
        labels: vec![None; in_view.len() + 1],
        in_view,
    };
    let run = SimRun {
        landmarks: vec![Vector2::zeros(); 4],
        initial_poses: vec![Pose::new(0.0, 0.0, 0.0), Pose::new(10.0, 0.0, 0.0)],
        initial_scans: vec![vec![], vec![]],
        steps: vec![
            SimStep { t: 0, vehicles: vec![vs(1.0, vec![0]), vs(10.0, vec![])], edges: vec![] },
            SimStep { t: 1, vehicles: vec![vs(3.0, vec![0, 1]), vs(10.0, vec![1])], edges: vec![(0, 1)] },
        ],
    };
    let st = stats(&run);
    assert_eq!(st.in_view_per_vehicle, vec![1.5, 0.5]);
    assert_eq!(st.in_view_mean, 1.0);
    assert_eq!(st.measurements_mean, 2.0);
    assert_eq!(st.links_per_step, vec![0, 1]);
    assert_eq!((st.links_mean, st.links_max, st.first_link_step), (0.5, 1, Some(1)));
    assert_eq!(st.fully_connected_fraction, 0.5);
    assert_eq!(st.coverage, 0.5);
    assert_eq!(st.distance_per_vehicle, vec![3.0, 0.0]);
    assert_eq!(st.bounds, [0.0, 10.0, 0.0, 0.0]);
    assert!(st.to_string().contains("first link at step: Some(1)"));
}

/// The design constraints of the embedded paper-sim (Section VII-A and Fig. 3), measured on
/// the ground truth, which does not depend on the trial.
#[test]
fn paper_sim_design_constraints() {
    let s = load("paper-sim").unwrap();
    let pi = std::f64::consts::PI;
    // the paper's world
    assert_eq!((s.vehicles.len(), s.landmarks.len(), s.dt, s.comm_range), (4, 85, 1.0, 300.0));
    assert_eq!((s.area.min_x, s.area.max_x, s.area.min_y, s.area.max_y), (0.0, 900.0, 0.0, 900.0));
    let w = &s.world;
    assert_eq!((w.motion.sigma_speed, w.motion.sigma_turn), (0.025, 0.02));
    assert_eq!((w.sensor.sigma_range, w.detection_probability, w.clutter_intensity), (1.0, 0.98, 0.0075));
    assert!((w.sensor.sigma_bearing - 0.5 * pi / 180.0).abs() < 1e-15);
    assert!((w.fov.min_bearing + pi / 2.0).abs() < 1e-15 && (w.fov.max_bearing - pi / 2.0).abs() < 1e-15);
    assert_eq!((w.fov.min_range, w.fov.max_range), (0.0, 150.0));
    assert!((w.clutter_intensity * w.fov.measurement_area() - 3.5).abs() < 0.05);
    // moderate turn rates
    assert!(s.vehicles.iter().flat_map(|v| &v.controls).all(|u| u.turn_rate.abs() <= 0.1));
    assert!(s.steps >= 600);
    let st = stats(&simulate(&s, 0));
    // about 4 landmarks in view per vehicle and step (paper: 4.06)
    assert!((3.7..=4.4).contains(&st.in_view_mean), "in view {}", st.in_view_mean);
    // no links before about 100 s
    let first = st.first_link_step.expect("vehicles never meet");
    assert!((95..=140).contains(&first), "first link at {first}");
    // time-varying afterwards: every count 0..=6 occurs and the count changes often
    for k in 0..=6 {
        assert!(st.links_per_step.contains(&k), "link count {k} never occurs");
    }
    let changes = st.links_per_step.windows(2).filter(|w| w[0] != w[1]).count();
    assert!(changes >= 30, "only {changes} link changes");
    // links come back after the first meeting
    assert!(st.links_per_step[first + 200..].iter().any(|&l| l > 0));
    // full connection only briefly
    assert!(st.fully_connected_fraction > 0.0 && st.fully_connected_fraction < 0.1, "{}", st.fully_connected_fraction);
    // ≥ 2 km each, inside the area, ≥ 90 % of the landmarks seen
    assert!(st.distance_per_vehicle.iter().all(|&d| d >= 2000.0), "{:?}", st.distance_per_vehicle);
    let [x0, x1, y0, y1] = st.bounds;
    assert!(x0 >= 0.0 && x1 <= 900.0 && y0 >= 0.0 && y1 <= 900.0, "{:?}", st.bounds);
    assert!(st.coverage >= 0.9, "coverage {}", st.coverage);
    // the truth is trial-independent, so these are properties of the design
    assert_eq!(stats(&simulate(&s, 17)).links_per_step, st.links_per_step);
}

/// The scan at the initial pose sees exactly the landmarks in the FoV there (noiseless sensor),
/// comes from its own streams (turning it off leaves every later step bit-identical), and is
/// empty when `sensor.initial_scan = false`.
#[test]
fn initial_scan_measures_the_landmarks_in_view_of_the_initial_pose() {
    let lms = "[[30.0, 5.0], [80.0, -40.0], [-20.0, 0.0], [10.0, 150.0], [200.0, 0.0], [40.0, 70.0]]";
    let s = world(EXACT, lms, 20, FILTER_OK);
    let off_sensor =
        "{ sigma_range = 0.0, sigma_bearing = 0.0, detection_probability = 1.0, clutter_intensity = 0.0, initial_scan = false }";
    let off = world(off_sensor, lms, 20, FILTER_OK);
    assert!(s.world.initial_scan && !off.world.initial_scan);
    let (a, b) = (simulate(&s, 0), simulate(&off, 0));
    assert_eq!(a.steps, b.steps);
    assert!(b.initial_scans.iter().all(Vec::is_empty));
    assert_eq!(a.initial_scans.len(), 2);
    for (v, zs) in s.vehicles.iter().zip(&a.initial_scans) {
        let key = |m: &Measurement| (m.range, m.bearing);
        let mut expect: Vec<Measurement> = s
            .landmarks
            .iter()
            .map(|m| s.world.sensor.predict(m, &v.initial_pose))
            .filter(|z| s.world.fov.contains(z))
            .collect();
        let mut got = zs.clone();
        expect.sort_by(|x, y| key(x).partial_cmp(&key(y)).unwrap());
        got.sort_by(|x, y| key(x).partial_cmp(&key(y)).unwrap());
        assert_eq!(got, expect);
        assert!(!got.is_empty());
    }
}

/// The design of the embedded shared-loop: paper-sim's world and filter, the four robots on one
/// 600 m square loop (two each way), each completing a lap, links from early on that come and go.
#[test]
fn shared_loop_design_constraints() {
    let s = load("shared-loop").unwrap();
    let p = load("paper-sim").unwrap();
    assert_eq!(
        (s.world, s.filter.clone(), s.dt, s.steps, s.comm_range),
        (p.world, p.filter.clone(), p.dt, p.steps, p.comm_range)
    );
    assert_eq!((s.landmarks.clone(), s.area, s.ospa_cutoff), (p.landmarks.clone(), p.area, p.ospa_cutoff));
    assert_eq!(s.vehicles.len(), 4);
    let run = simulate(&s, 0);
    for (i, spec) in s.vehicles.iter().enumerate() {
        // on the loop: within the rounded corners' 0.293 R (<= 14.4 m at 4.8 m/s) of a side of the
        // square [150, 750]², give or take 4 m (simulated: x in [146.3, 751.7], y in [148.2, 750.9]:
        // legs are rounded to whole steps, and a turn is 16 steps, not the arc)
        for st in &run.steps {
            let q = st.vehicles[i].true_pose;
            let to_side = [q.x - 150.0, 750.0 - q.x, q.y - 150.0, 750.0 - q.y];
            assert!(to_side.iter().all(|&d| d > -4.0), "vehicle {i} at ({}, {}) leaves the square", q.x, q.y);
            let nearest = to_side.iter().copied().fold(f64::INFINITY, f64::min);
            assert!(nearest <= 18.0, "vehicle {i} at ({}, {}) is {nearest} m off the loop", q.x, q.y);
        }
        // 0 and 2 counter-clockwise, 1 and 3 clockwise, at least one whole lap each
        let turned: f64 = spec.controls.iter().take(s.steps).map(|u| u.turn_rate * s.dt).sum();
        let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
        assert!(sign * turned >= 2.0 * std::f64::consts::PI - 1e-9, "vehicle {i} turned {turned} rad");
    }
    let st = stats(&run);
    let first = st.first_link_step.expect("vehicles never meet");
    assert!(first <= 100, "first link at {first}");
    for k in 0..=2 {
        assert!(st.links_per_step.contains(&k), "link count {k} never occurs");
    }
    assert!(st.coverage >= 0.8, "coverage {}", st.coverage);
}
