//! A synthetic run log built by hand: plausible trajectories and maps, with a few extreme
//! f64 values (subnormals, -0.0, huge magnitudes) planted where the estimator could put them.

use dmv_agent::{Control, Measurement, Pose};
use dmv_replay::*;
use std::f64::consts::PI;

pub fn header(vehicles: usize, steps: u64, consensus_steps: usize) -> RunHeader {
    RunHeader {
        format_version: FORMAT_VERSION,
        scenario_name: "synthetic".into(),
        scenario_text: "[scenario]\nname = \"synthetic\"\nseed = 7\n# unicode: θ σ_δ\n".into(),
        seed: 7,
        consensus_steps,
        topology_text: Some("t = 0: 0-1\n".into()),
        mode: RunMode::InProcess,
        run_id: None,
        dmvslam_version: "0.1.0-test".into(),
        vehicles,
        steps,
        dt: 0.5,
        initial_scans: (0..vehicles).map(|i| vec![Measurement::new(10.0 + i as f64, 0.25)]).collect(),
        initial_poses: (0..vehicles).map(|v| true_pose(0, v)).collect(),
        dataset: None,
    }
}

pub fn truth_map() -> TruthMap {
    TruthMap {
        landmarks: (0..30)
            .map(|k| {
                let k = k as f64;
                Point { x: 450.0 + 300.0 * (0.7 * k).cos(), y: 450.0 + 300.0 * (1.3 * k).sin() }
            })
            .collect(),
    }
}

fn true_pose(t: u64, v: usize) -> Pose {
    let a = 0.05 * t as f64 + v as f64 * PI / 2.0;
    let r = 100.0 + 20.0 * v as f64;
    Pose::new(450.0 + r * a.cos(), 450.0 + r * a.sin(), a + PI / 2.0)
}

pub fn components(t: u64, v: usize, n: usize) -> Vec<ComponentRecord> {
    (0..n)
        .map(|k| {
            let kf = k as f64;
            let mut c = ComponentRecord {
                w: ((k * 37 + t as usize * 11 + v * 5) % 100) as f64 / 100.0 + 0.005,
                mx: 450.0 + 300.0 * (0.7 * kf).cos() + 0.01 * v as f64,
                my: 450.0 + 300.0 * (1.3 * kf).sin() - 0.02 * t as f64,
                pxx: 1.0 + 0.01 * kf,
                pxy: 0.1 / (1.0 + kf),
                pyy: 2.0 + 0.02 * kf,
            };
            match k {
                1 => c.pxy = -0.0,
                2 => c.pxy = f64::from_bits(1), // the smallest subnormal
                3 => c.pxy = -f64::MIN_POSITIVE / 3.0,
                _ => {}
            }
            c
        })
        .collect()
}

pub fn edges(t: u64) -> Vec<(usize, usize)> {
    match t % 3 {
        0 => vec![(0, 1)],
        1 => vec![(0, 1), (1, 2), (2, 3)],
        _ => vec![],
    }
}

pub fn step(t: u64, n: usize, comps: usize, rounds: u32, with_truth: bool) -> StepRecord {
    let edges: Vec<(usize, usize)> = edges(t).into_iter().filter(|&(a, b)| a < n && b < n).collect();
    let neighbours = |v: usize| -> Vec<usize> {
        let mut ns: Vec<usize> = edges
            .iter()
            .filter_map(|&(a, b)| {
                if a == v {
                    Some(b)
                } else if b == v {
                    Some(a)
                } else {
                    None
                }
            })
            .collect();
        ns.sort_unstable();
        ns
    };
    let inputs = StepInputs {
        t,
        vehicles: (0..n)
            .map(|v| VehicleInputs {
                id: v,
                control: Control::new(1.0 + 0.01 * v as f64, 0.05),
                measurements: (0..3 + (t as usize + v) % 4)
                    .map(|j| Measurement::new(10.0 + j as f64 + 0.001 * t as f64, 0.1 * j as f64 - 0.3))
                    .collect(),
            })
            .collect(),
    };
    let adjacency = Adjacency {
        t,
        weights: (0..n)
            .map(|v| {
                let ns = neighbours(v);
                let w = 1.0 / (ns.len() as f64 + 1.0);
                ConsensusWeights { id: v, own: w, neighbours: ns.into_iter().map(|s| (s, w)).collect() }
            })
            .collect(),
        edges: edges.clone(),
    };
    let mut maps = Vec::new();
    for round in 0..rounds {
        for v in 0..n {
            let delta = match (t, v) {
                (2, 3) => f64::from_bits(1),
                (1, 0) => -0.0,
                (3, 2) => f64::MAX,
                _ => 1e-6 * (v as f64 + 1.0) + t as f64 * 1e-9 + f64::from(round) * 1e-12,
            };
            maps.push(MapMessage {
                t,
                round,
                vehicle: v,
                delta,
                components: components(t + u64::from(round), v, comps),
                // every other message carries its publisher's pose, the rest none
                viewpoint: (v % 2 == 0).then(|| true_pose(t, v)),
            });
        }
    }
    let estimates = (0..n)
        .map(|v| {
            let p = true_pose(t, v);
            Estimate {
                t,
                vehicle: v,
                pose: Pose::new(p.x + 0.3 * (t as f64 + v as f64).sin(), p.y - 0.2, p.theta),
                ess: 42.5 + v as f64,
                max_weight: 0.03,
                resampled: (t + v as u64) % 2 == 0,
                delta: 2e-6,
                components: components(t, v, comps),
            }
        })
        .collect();
    let metrics = (0..n)
        .map(|v| Metrics {
            t,
            vehicle: v,
            position_error: 0.5 + 0.1 * ((t as usize + v) % 5) as f64,
            ospa: 20.0 - 0.5 * t as f64 - v as f64 * 0.25,
            local_ms: 1.5 + 0.1 * v as f64,
            fusion_ms: 0.3 + 0.05 * t as f64,
            bytes_sent: if neighbours(v).is_empty() { 0 } else { 24 * comps as u64 * u64::from(rounds) },
        })
        .collect();
    let truth = with_truth.then(|| Truth {
        t,
        poses: (0..n).map(|v| true_pose(t, v)).collect(),
        has_pose: (0..n).map(|v| v != 1 || t % 3 != 0).collect(),
        landmarks_in_view: (0..n).map(|v| (0..30).filter(|k| (k + v + t as usize) % 7 == 0).collect()).collect(),
    });
    StepRecord { t, inputs, adjacency, maps, estimates, metrics, truth }
}

/// A whole log of `steps` steps (truth on every step but the second).
pub fn run_log(n: usize, steps: u64, comps: usize, rounds: u32) -> RunLog {
    RunLog {
        header: Some(header(n, steps, rounds as usize)),
        truth_map: Some(truth_map()),
        steps: (0..steps).map(|t| step(t, n, comps, rounds, t != 1)).collect(),
        // what `write` finishes it with
        end: Some(RunEnd { steps, complete: true, reason: None, rejected: Default::default() }),
    }
}

/// Writes `log` to `path` and finishes.
pub fn write(path: &std::path::Path, log: &RunLog, options: RecordOptions) -> LogSummary {
    let mut w = LogWriter::create(path, log.header.as_ref().unwrap(), log.truth_map.as_ref(), options).unwrap();
    for s in &log.steps {
        w.write_step(s).unwrap();
    }
    w.finish().unwrap()
}
