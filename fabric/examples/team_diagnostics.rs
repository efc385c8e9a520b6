//! Prints, per step of paper-sim, each vehicle's map size, weight histogram (bins at
//! 1e-5, 1e-4, 1e-3, 1e-2, 0.1, 0.5), landmarks above 0.5, largest weight and covariance trace,
//! fusion time and position error: `cargo run --release -p dmv-fabric --example team_diagnostics -- STEPS L`.
use dmv_agent::team::TeamInputs;
use dmv_fabric::inprocess::build_team;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let steps: usize = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(140);
    let l: usize = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(1);
    let s = dmv_scenarios::load("paper-sim").unwrap();
    let sim = dmv_scenarios::simulate(&s, 0);
    let mut team = build_team(&s, 0, l, &sim.initial_scans);
    for st in &sim.steps[..steps] {
        let controls: Vec<_> = st.vehicles.iter().map(|v| v.odometry).collect();
        let scans: Vec<_> = st.vehicles.iter().map(|v| v.measurements.clone()).collect();
        let out = team.step(&TeamInputs { controls: &controls, scans: &scans, edges: &st.edges });
        if st.t % 10 == 0 || !st.edges.is_empty() {
            let sizes: Vec<String> = team
                .vehicles()
                .iter()
                .zip(&out)
                .map(|(v, o)| {
                    let ps = v.particles();
                    let tot: usize = ps.iter().map(|p| p.map.len()).sum();
                    let m = v.map_estimate();
                    let heavy = m.components.iter().filter(|c| c.weight > 0.5).count();
                    let maxw = m.components.iter().map(|c| c.weight).fold(0.0, f64::max);
                    let maxp = m.components.iter().map(|c| c.cov.trace()).fold(0.0, f64::max);
                    format!(
                        "[{} J={} avgJ={} heavy={} maxw={:.2} maxtr={:.1} fus={:.1}ms err={:.1}]",
                        hist(&m),
                        m.len(),
                        tot / ps.len(),
                        heavy,
                        maxw,
                        maxp,
                        o.fusion_seconds * 1e3,
                        o.report.pose.distance(&st.vehicles[v.id()].true_pose)
                    )
                })
                .collect();
            println!("t={} edges={:?} {}", st.t, st.edges, sizes.join(" "));
        }
    }
}
#[allow(dead_code)]
fn hist(m: &dmv_agent::GmMap) -> String {
    let edges = [1e-5, 1e-4, 1e-3, 1e-2, 0.1, 0.5, 10.0];
    let mut c = [0usize; 6];
    for comp in &m.components {
        for i in 0..6 {
            if comp.weight >= edges[i] && comp.weight < edges[i + 1] {
                c[i] += 1;
            }
        }
    }
    format!("{c:?}")
}
