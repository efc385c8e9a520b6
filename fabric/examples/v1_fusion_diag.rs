//! V1 on trial 0 of paper-sim (or the scenario given), L = 1, stepped by hand as
//! `DistributedTeam` steps it: at every fusion, what became of each landmark (w ≥ 0.5) of each
//! vehicle's MAP particle: kept (a component within 1 m, w ≥ 0.1), and if lost, what the
//! neighbour map held near it. The counts `agent/src/baselines/v1.rs` cites:
//! `cargo run --release -p dmv-fabric --example v1_fusion_diag -- [STEPS] [SCENARIO]`
//! (β = 7.2: a paper-sim copy with `[filter.v1_grid] beta = 7.2`).
use dmv_agent::baselines::estimator::DistributedEstimator;
use dmv_agent::baselines::Scan;
use dmv_agent::consensus::metropolis_weights;
use dmv_fabric::algorithms::{v1_grid, v1_member};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let steps: usize = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(720);
    let s = dmv_scenarios::load(args.get(2).map_or("paper-sim", String::as_str)).unwrap();
    let sim = dmv_scenarios::simulate(&s, 0);
    let grid = std::sync::Arc::new(v1_grid(&s).unwrap());
    let mut team: Vec<_> = (0..4).map(|i| v1_member(&s, 0, i, grid.clone(), &sim.initial_scans)).collect();
    let (mut kept, mut lost_near_flat, mut lost_near_lm, mut lost_alone) = (0usize, 0usize, 0usize, 0usize);
    let mut lost_d = Vec::new();
    for st in &sim.steps[..steps] {
        let w = metropolis_weights(4, &st.edges).unwrap();
        let sent: Vec<_> = team.iter().map(|v| v.broadcast()).collect();
        for (r, v) in team.iter_mut().enumerate() {
            if w.neighbours[r].is_empty() {
                continue;
            }
            let best = v.vehicle().best_particle();
            let before: Vec<_> =
                v.vehicle().particles()[best].map.iter().filter(|c| c.weight >= 0.5).copied().collect();
            let nbs: Vec<_> = w.neighbours[r].iter().map(|&(s, x)| (x, &sent[s])).collect();
            v.fuse(w.own[r], &nbs);
            let after = &v.vehicle().particles()[best].map;
            for c in &before {
                if after.iter().any(|a| a.weight >= 0.1 && (a.mean - c.mean).norm() < 1.0) {
                    kept += 1;
                    continue;
                }
                // nearest neighbour component (any neighbour)
                let mut nearest: Option<(f64, bool, f64)> = None;
                for &(sv, _) in &w.neighbours[r] {
                    for n in sent[sv].components.iter() {
                        let d = (n.mean - c.mean).norm();
                        if nearest.is_none_or(|(bd, _, _)| d < bd) {
                            nearest = Some((d, grid.untouched_index(n).is_some() || n.cov == grid.cov(), n.weight));
                        }
                    }
                }
                match nearest {
                    Some((d, true, _)) if d < 10.0 => lost_near_flat += 1,
                    Some((d, false, _)) if d < 10.0 => {
                        lost_near_lm += 1;
                        lost_d.push(d)
                    }
                    _ => lost_alone += 1,
                }
            }
        }
        let scans: Vec<_> = st.vehicles.iter().map(|v| Scan::unlabelled(&v.measurements)).collect();
        for (i, v) in team.iter_mut().enumerate() {
            v.local_step(&st.vehicles[i].odometry, &scans[i]).unwrap();
        }
    }
    lost_d.sort_by(f64::total_cmp);
    let q = |p: f64| lost_d.get(((lost_d.len() as f64 - 1.0) * p) as usize).copied().unwrap_or(f64::NAN);
    println!(
        "kept {kept} lost: near a flat {lost_near_flat}, near a landmark {lost_near_lm} (d quartiles {:.2} {:.2} {:.2}), alone {lost_alone}",
        q(0.25),
        q(0.5),
        q(0.75)
    );
    for (i, v) in team.iter().enumerate() {
        println!(
            "v{i} err {:.1}",
            (v.pose_estimate().position() - sim.steps[steps - 1].vehicles[i].true_pose.position()).norm()
        );
    }
}
