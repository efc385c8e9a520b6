//! DMV-PHD-SLAM-V1 on one trial of paper-sim at L = 1, stepped by hand as `DistributedTeam`
//! steps it (fusion with the step's links under the scenario's weight rule, then the local
//! step), following one vehicle and one point of the map. Per step: the links, the vehicle's
//! position and heading error, the summed weight of the landmark components (grid cells left
//! out) of its MAP particle within 150 m of its true position, and the untouched grid cells
//! within 10 m of the point, with the weight there, before the fusion, after it and after the
//! local step. What `agent/src/baselines/v1.rs` cites for trial 1:
//! `cargo run --release -p dmv-fabric --example v1_trial_diag -- 1 0 470 422 260`
//! (TRIAL VEHICLE X Y [STEPS]).
use dmv_agent::baselines::estimator::DistributedEstimator;
use dmv_agent::baselines::v1::V1Vehicle;
use dmv_agent::baselines::Scan;
use dmv_agent::models::{wrap_angle, Pose};
use dmv_fabric::algorithms::{v1_grid, v1_member};
use nalgebra::Vector2;

/// Untouched grid cells within 10 m of `point` in the MAP particle's map, and the weight of all
/// components there (`+ 0.0`: an empty `f64` sum is −0.0).
fn cells_near(v: &V1Vehicle, point: &Vector2<f64>) -> (usize, f64) {
    let inner = v.vehicle();
    let map = &inner.particles()[inner.best_particle()].map;
    let near = map.iter().filter(|c| (c.mean - point).norm() < 10.0);
    let cells = near.clone().filter(|c| v.grid().untouched_index(c).is_some()).count();
    (cells, near.map(|c| c.weight).sum::<f64>() + 0.0)
}

/// The weight of the MAP particle's landmark components (not grid cells) within 150 m of `at`.
fn landmark_weight_near(v: &V1Vehicle, at: &Pose) -> f64 {
    let inner = v.vehicle();
    let cell_cov = v.grid().cov();
    inner.particles()[inner.best_particle()]
        .map
        .iter()
        .filter(|c| c.cov != cell_cov && (c.mean - at.position()).norm() < 150.0)
        .map(|c| c.weight)
        .sum::<f64>()
        + 0.0
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |i: usize, default: f64| args.get(i).map_or(default, |s| s.parse().expect("a number"));
    let trial = arg(1, 1.0) as u64;
    let focus = arg(2, 0.0) as usize;
    let point = Vector2::new(arg(3, 470.0), arg(4, 422.0));
    let s = dmv_scenarios::load("paper-sim").expect("paper-sim");
    let steps = (arg(5, s.steps as f64) as usize).min(s.steps);
    let sim = dmv_scenarios::simulate(&s, trial);
    let grid = std::sync::Arc::new(v1_grid(&s).expect("grid"));
    let n = s.vehicles.len();
    let mut team: Vec<_> = (0..n).map(|i| v1_member(&s, trial, i, grid.clone(), &sim.initial_scans)).collect();
    for st in &sim.steps[..steps] {
        let before = cells_near(&team[focus], &point);
        let weights = s.consensus_weights.weights(n, &st.edges).expect("valid links");
        let sent: Vec<_> = team.iter().map(|v| v.broadcast()).collect();
        for (r, v) in team.iter_mut().enumerate() {
            if !weights.neighbours[r].is_empty() {
                let nbs: Vec<_> = weights.neighbours[r].iter().map(|&(j, w)| (w, &sent[j])).collect();
                v.fuse(weights.own[r], &nbs);
            }
        }
        let fused = cells_near(&team[focus], &point);
        for (v, vs) in team.iter_mut().zip(&st.vehicles) {
            v.local_step(&vs.odometry, &Scan::unlabelled(&vs.measurements)).expect("local step");
        }
        let after = cells_near(&team[focus], &point);
        let truth = st.vehicles[focus].true_pose;
        let pose = team[focus].pose_estimate();
        println!(
            "t={:3} links={:?} error={:6.2} m heading={:+.3} rad landmark weight within 150 m={:5.2} cells near ({}, {}): {} ({:.4}) -> {} ({:.4}) -> {} ({:.4})",
            st.t,
            st.edges,
            pose.distance(&truth),
            wrap_angle(pose.theta - truth.theta),
            landmark_weight_near(&team[focus], &truth),
            point.x,
            point.y,
            before.0,
            before.1,
            fused.0,
            fused.1,
            after.0,
            after.1
        );
    }
}
