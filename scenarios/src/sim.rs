//! The world simulator of Section VII-A: ground-truth trajectories, noisy odometry, detections
//! with clutter, and the distance-based communication graph.
//!
//! # Conventions
//! Step `t` (0-based) applies the control `u_t` to the pose of step `t − 1` (the initial pose
//! at `t = −1`) with the *noiseless* model (54), then senses at the new pose. The filter gets
//! the odometry `ũ_t = u_t + w`, `w ~ N(0, diag(σ_δ², σ_Ω²))`, so the truth is the filter's
//! model (54) driven by `ũ_t − w`.
//!
//! Before step 0 each vehicle scans once at its known initial pose (`sensor.initial_scan`, on
//! by default), from its own [`RngPurpose::InitialScan`] stream: it anchors the map to the
//! known frame (otherwise the heading sampled in the first step is unobservable).
//!
//! Detections: every landmark whose true measurement `h(m, x_t)` (59) lies in the FoV (15) is
//! detected with probability P_D; its measurement is `h + v`, `v ~ N(0, R)`, the bearing
//! wrapped (the range is left Gaussian, as the filter's likelihood (60) assumes). Clutter:
//! Poisson with mean `κ · fov.measurement_area()`, uniform over the FoV in (r, φ). The scan is
//! then shuffled, so clutter is not at the end. Links: the undirected edge (a, b), a < b,
//! exists iff the true distance is below T_d.
//!
//! # Determinism
//! Every random number comes from a ChaCha8 stream chosen by (scenario seed, trial, vehicle,
//! purpose), see [`rng_for`]: vehicles are independent, and e.g. changing the clutter rate
//! leaves the odometry noise untouched. The same (scenario, trial) always gives the same run.

use crate::scenario::{unit_f64, Scenario};
use dmv_agent::models::wrap_angle;
use dmv_agent::{Control, Measurement, Pose, UnicycleModel};
use nalgebra::Vector2;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Poisson, StandardNormal};

/// What a random stream is used for; the ChaCha stream is `8 · vehicle + purpose`, see
/// [`rng_for`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RngPurpose {
    /// Odometry noise.
    Odometry = 0,
    /// Detection draws and measurement noise.
    Detection = 1,
    /// Clutter count and positions.
    Clutter = 2,
    /// The order of measurements within a scan.
    Shuffle = 3,
    /// Reserved for the vehicle's own filter (particle noise, resampling).
    Filter = 4,
    /// The scan at the initial pose (detections, noise, clutter), so that turning it on or off
    /// leaves every later scan untouched.
    InitialScan = 5,
    /// The clutter of the scan at the initial pose.
    InitialClutter = 6,
}

/// The SplitMix64 finaliser (a bijection on u64).
#[must_use]
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The ChaCha8 RNG of one (scenario seed, trial, vehicle, purpose).
///
/// Key (32 bytes, little-endian words): `[s, splitmix64(s), r, splitmix64(r)]` with
/// `s = splitmix64(seed)` and `r = splitmix64(trial ^ 0x5452_4941_4c00_0000)`; since
/// splitmix64 is a bijection the key is injective in (seed, trial). The ChaCha stream is
/// `8 · vehicle + purpose`, so each vehicle and purpose gets its own independent sequence.
#[must_use]
pub fn rng_for(seed: u64, trial: u64, vehicle: usize, purpose: RngPurpose) -> ChaCha8Rng {
    let s = splitmix64(seed);
    let r = splitmix64(trial ^ 0x5452_4941_4c00_0000);
    let mut key = [0u8; 32];
    for (i, w) in [s, splitmix64(s), r, splitmix64(r)].into_iter().enumerate() {
        key[8 * i..8 * i + 8].copy_from_slice(&w.to_le_bytes());
    }
    let mut rng = ChaCha8Rng::from_seed(key);
    rng.set_stream((vehicle as u64).wrapping_mul(8).wrapping_add(purpose as u64));
    rng
}

/// One simulated run.
#[derive(Clone, Debug, PartialEq)]
pub struct SimRun {
    /// The true landmark positions.
    pub landmarks: Vec<Vector2<f64>>,
    /// The poses at t = −1, one per vehicle.
    pub initial_poses: Vec<Pose>,
    /// The scan each vehicle takes at its initial pose before the first motion (empty when the
    /// scenario turns `sensor.initial_scan` off).
    pub initial_scans: Vec<Vec<Measurement>>,
    pub steps: Vec<SimStep>,
}

/// Everything that happens at one step.
#[derive(Clone, Debug, PartialEq)]
pub struct SimStep {
    pub t: usize,
    pub vehicles: Vec<VehicleStep>,
    /// Communication links (a, b), a < b, sorted.
    pub edges: Vec<(usize, usize)>,
}

/// One vehicle at one step.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleStep {
    /// The pose after this step's motion.
    pub true_pose: Pose,
    /// Whether `true_pose` is known at this step. Always true in simulation; from a dataset,
    /// false where it has no ground truth at this time (MRCLAM Dataset1, Victoria Park between
    /// GPS fixes): `true_pose` is then the last known one and the step is not scored.
    pub has_truth: bool,
    /// The noisy control applied during this step (what the filter is told).
    pub odometry: Control,
    /// The scan taken at `true_pose`: detections and clutter, shuffled.
    pub measurements: Vec<Measurement>,
    /// Indices of the landmarks inside the FoV at `true_pose` (detected or not).
    pub in_view: Vec<usize>,
    /// For each measurement, the index of the landmark that produced it (`None` for clutter):
    /// the labels of known association (the baselines' KA setting). Shuffled with the
    /// measurements by the same permutation, so the measurements are those of an unlabelled
    /// simulation bit for bit.
    pub labels: Vec<Option<usize>>,
}

/// Per-vehicle random streams.
struct Streams {
    odometry: ChaCha8Rng,
    detection: ChaCha8Rng,
    clutter: ChaCha8Rng,
    shuffle: ChaCha8Rng,
}

fn gauss(rng: &mut ChaCha8Rng, sigma: f64) -> f64 {
    let n: f64 = StandardNormal.sample(rng);
    sigma * n
}

/// Simulates trial `trial` of scenario `s` (see the module doc for the conventions).
#[must_use]
pub fn simulate(s: &Scenario, trial: u64) -> SimRun {
    let w = &s.world;
    let truth = UnicycleModel { dt: s.dt, sigma_speed: 0.0, sigma_turn: 0.0 };
    let mut streams: Vec<Streams> = (0..s.vehicles.len())
        .map(|v| Streams {
            odometry: rng_for(s.seed, trial, v, RngPurpose::Odometry),
            detection: rng_for(s.seed, trial, v, RngPurpose::Detection),
            clutter: rng_for(s.seed, trial, v, RngPurpose::Clutter),
            shuffle: rng_for(s.seed, trial, v, RngPurpose::Shuffle),
        })
        .collect();
    let clutter_mean = w.clutter_intensity * w.fov.measurement_area();
    let clutter = (clutter_mean > 0.0).then(|| Poisson::new(clutter_mean).ok()).flatten();
    let mut poses: Vec<Pose> = s.vehicles.iter().map(|v| v.initial_pose).collect();
    let mut steps = Vec::with_capacity(s.steps);
    for t in 0..s.steps {
        let mut vehicles = Vec::with_capacity(poses.len());
        for (i, spec) in s.vehicles.iter().enumerate() {
            let rng = &mut streams[i];
            let u = spec.controls.get(t).copied().unwrap_or_default();
            let pose = truth.propagate(&poses[i], &u, [0.0, 0.0]);
            poses[i] = pose;
            let odometry = Control::new(
                u.speed + gauss(&mut rng.odometry, w.motion.sigma_speed),
                u.turn_rate + gauss(&mut rng.odometry, w.motion.sigma_turn),
            );
            let (mut measurements, in_view) =
                scan(s, &pose, &mut rng.detection, clutter.as_ref().map(|p| (p, &mut rng.clutter)));
            // the permutation depends only on the length and the stream, not the element type
            measurements.shuffle(&mut rng.shuffle);
            let (measurements, labels) = measurements.into_iter().unzip();
            vehicles.push(VehicleStep { true_pose: pose, has_truth: true, odometry, measurements, in_view, labels });
        }
        let edges = distance_edges(&poses, s.comm_range);
        steps.push(SimStep { t, vehicles, edges });
    }
    let initial_scans = s
        .vehicles
        .iter()
        .enumerate()
        .map(|(i, v)| {
            if !w.initial_scan {
                return Vec::new();
            }
            let mut rng = rng_for(s.seed, trial, i, RngPurpose::InitialScan);
            let mut clutter_rng = rng_for(s.seed, trial, i, RngPurpose::InitialClutter);
            let (mut zs, _) = scan(s, &v.initial_pose, &mut rng, clutter.as_ref().map(|p| (p, &mut clutter_rng)));
            zs.shuffle(&mut rng);
            zs.into_iter().map(|(z, _)| z).collect()
        })
        .collect();
    SimRun {
        landmarks: s.landmarks.clone(),
        initial_poses: s.vehicles.iter().map(|v| v.initial_pose).collect(),
        initial_scans,
        steps,
    }
}

/// One scan at `pose`: detections of the landmarks in the FoV (three draws each from
/// `detection`, whatever P_D is, so the stream stays aligned) and Poisson clutter. Returns the
/// measurements, not yet shuffled, each with the landmark behind it (`None` for clutter), and
/// the indices of the landmarks in view.
fn scan(
    s: &Scenario,
    pose: &Pose,
    detection: &mut ChaCha8Rng,
    clutter: Option<(&Poisson<f64>, &mut ChaCha8Rng)>,
) -> (Vec<(Measurement, Option<usize>)>, Vec<usize>) {
    let w = &s.world;
    let mut in_view = Vec::new();
    let mut measurements = Vec::new();
    for (j, m) in s.landmarks.iter().enumerate() {
        let z = w.sensor.predict(m, pose);
        if !w.fov.contains(&z) {
            continue;
        }
        in_view.push(j);
        let detected = unit_f64(detection) < w.detection_probability;
        let nr = gauss(detection, w.sensor.sigma_range);
        let nb = gauss(detection, w.sensor.sigma_bearing);
        if detected {
            measurements.push((Measurement::new(z.range + nr, wrap_angle(z.bearing + nb)), Some(j)));
        }
    }
    if let Some((p, rng)) = clutter {
        let n: f64 = p.sample(rng);
        let f = &w.fov;
        for _ in 0..n as usize {
            let r = f.min_range + (f.max_range - f.min_range) * unit_f64(rng);
            let b = f.min_bearing + (f.max_bearing - f.min_bearing) * unit_f64(rng);
            measurements.push((Measurement::new(r, b), None));
        }
    }
    (measurements, in_view)
}

/// Links of the distance rule: (a, b), a < b, iff `|p_a − p_b| < range`; sorted.
#[must_use]
pub fn distance_edges(poses: &[Pose], range: f64) -> Vec<(usize, usize)> {
    let mut edges = Vec::new();
    for a in 0..poses.len() {
        for b in a + 1..poses.len() {
            if poses[a].distance(&poses[b]) < range {
                edges.push((a, b));
            }
        }
    }
    edges
}

/// Summary figures of a run, for designing and checking scenarios.
#[derive(Clone, Debug, PartialEq)]
pub struct SimStats {
    pub vehicles: usize,
    pub steps: usize,
    /// Mean number of landmarks inside the FoV, over vehicles and steps.
    pub in_view_mean: f64,
    /// The same per vehicle.
    pub in_view_per_vehicle: Vec<f64>,
    /// Mean scan size (detections + clutter) per vehicle and step.
    pub measurements_mean: f64,
    /// Number of links at each step.
    pub links_per_step: Vec<usize>,
    pub links_mean: f64,
    /// The most links at any step.
    pub links_max: usize,
    /// Fraction of the landmarks that were in some vehicle's FoV at some step.
    pub coverage: f64,
    /// Length of each true trajectory (m), from the initial pose.
    pub distance_per_vehicle: Vec<f64>,
    /// First step with at least one link.
    pub first_link_step: Option<usize>,
    /// Fraction of steps at which all n(n−1)/2 links are up.
    pub fully_connected_fraction: f64,
    /// `[min_x, max_x, min_y, max_y]` of all true positions (initial poses included).
    pub bounds: [f64; 4],
}

/// Computes [`SimStats`] of a run.
#[must_use]
pub fn stats(run: &SimRun) -> SimStats {
    let n = run.initial_poses.len().max(run.steps.first().map_or(0, |s| s.vehicles.len()));
    let steps = run.steps.len();
    let denom = (steps.max(1)) as f64;
    let mut in_view_per_vehicle = vec![0.0; n];
    let mut seen = vec![false; run.landmarks.len()];
    let mut distance = vec![0.0; n];
    let mut prev: Vec<Pose> = run.initial_poses.clone();
    let mut bounds = [f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY];
    let mut grow = |p: &Pose| {
        bounds = [bounds[0].min(p.x), bounds[1].max(p.x), bounds[2].min(p.y), bounds[3].max(p.y)];
    };
    prev.iter().for_each(&mut grow);
    let mut scans = 0usize;
    for step in &run.steps {
        for (i, v) in step.vehicles.iter().enumerate() {
            in_view_per_vehicle[i] += v.in_view.len() as f64;
            scans += v.measurements.len();
            for &j in &v.in_view {
                if let Some(s) = seen.get_mut(j) {
                    *s = true;
                }
            }
            if let Some(p) = prev.get_mut(i) {
                distance[i] += p.distance(&v.true_pose);
                *p = v.true_pose;
            }
            grow(&v.true_pose);
        }
    }
    in_view_per_vehicle.iter_mut().for_each(|x| *x /= denom);
    let links_per_step: Vec<usize> = run.steps.iter().map(|s| s.edges.len()).collect();
    let full = n * n.saturating_sub(1) / 2;
    SimStats {
        vehicles: n,
        steps,
        in_view_mean: in_view_per_vehicle.iter().sum::<f64>() / n.max(1) as f64,
        in_view_per_vehicle,
        measurements_mean: scans as f64 / (denom * n.max(1) as f64),
        links_mean: links_per_step.iter().sum::<usize>() as f64 / denom,
        links_max: links_per_step.iter().copied().max().unwrap_or(0),
        first_link_step: links_per_step.iter().position(|&l| l > 0),
        fully_connected_fraction: if full == 0 {
            0.0
        } else {
            links_per_step.iter().filter(|&&l| l == full).count() as f64 / denom
        },
        links_per_step,
        coverage: if seen.is_empty() { 0.0 } else { seen.iter().filter(|&&s| s).count() as f64 / seen.len() as f64 },
        distance_per_vehicle: distance,
        bounds,
    }
}

impl std::fmt::Display for SimStats {
    /// A human summary, including the link count per 25-step bin as a one-line timeline.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "vehicles {} steps {}", self.vehicles, self.steps)?;
        let per: Vec<String> = self.in_view_per_vehicle.iter().map(|x| format!("{x:.2}")).collect();
        writeln!(
            f,
            "landmarks in view per vehicle per step: {:.2} (per vehicle {})",
            self.in_view_mean,
            per.join(", ")
        )?;
        writeln!(f, "scan size (detections + clutter): {:.2}", self.measurements_mean)?;
        writeln!(f, "coverage (landmarks ever in view): {:.1} %", 100.0 * self.coverage)?;
        let km: Vec<String> = self.distance_per_vehicle.iter().map(|d| format!("{:.2}", d / 1000.0)).collect();
        writeln!(f, "distance driven [km]: {}", km.join(", "))?;
        writeln!(f, "first link at step: {:?}", self.first_link_step)?;
        writeln!(
            f,
            "links: mean {:.2}, max {}, fully connected {:.1} % of steps",
            self.links_mean,
            self.links_max,
            100.0 * self.fully_connected_fraction
        )?;
        let [x0, x1, y0, y1] = self.bounds;
        writeln!(f, "positions within x [{x0:.1}, {x1:.1}] y [{y0:.1}, {y1:.1}]")?;
        let mut hist = vec![0usize; self.links_max + 1];
        self.links_per_step.iter().for_each(|&l| hist[l] += 1);
        let hist: Vec<String> = hist.iter().enumerate().map(|(k, c)| format!("{k}:{c}")).collect();
        writeln!(f, "steps with k links: {}", hist.join(" "))?;
        let bins: Vec<String> = self
            .links_per_step
            .chunks(25)
            .map(|c| format!("{:.1}", c.iter().sum::<usize>() as f64 / c.len() as f64))
            .collect();
        write!(f, "mean links per 25 steps: {}", bins.join(" "))
    }
}
