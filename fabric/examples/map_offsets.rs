//! Where a vehicle's estimate goes wrong: per step of one trial of paper-sim (or another simulated scenario), each vehicle's pose
//! error vector (estimate − truth), its heading error and scan size, the spread of its particles, and its MAP particle's map
//! against the truth: the median displacement of its confirmed landmarks (weight > 0.5) from the
//! nearest true landmark (a map carried along with the pose error shows the same vector), the
//! landmarks that are more than 5 m from any true one, and the true landmarks held twice
//! (two confirmed components within 10 m).
//! `cargo run --release -p dmv-fabric --example map_offsets -- TRIAL L [EVERY [SCENARIO]]`.
use dmv_agent::team::TeamInputs;
use dmv_fabric::inprocess::{build_team, scripted_inputs};
use nalgebra::Vector2;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |i: usize, d: u64| args.get(i).map_or(d, |s| s.parse().expect("a number"));
    let (trial, l, every) = (arg(1, 0), arg(2, 1) as usize, arg(3, 10) as usize);
    let name = args.get(4).map_or("paper-sim", String::as_str);
    let s = dmv_scenarios::load(name).expect("a scenario");
    let sim = scripted_inputs(&s, trial, None);
    let mut team = build_team(&s, trial, l, &sim.initial_scans);
    for st in &sim.steps {
        let controls: Vec<_> = st.vehicles.iter().map(|v| v.odometry).collect();
        let scans: Vec<_> = st.vehicles.iter().map(|v| v.measurements.clone()).collect();
        team.step(&TeamInputs { controls: &controls, scans: &scans, edges: &st.edges });
        if st.t % every != 0 && st.edges.is_empty() {
            continue;
        }
        let cols: Vec<String> = team
            .vehicles()
            .iter()
            .map(|v| {
                let truth = st.vehicles[v.id()].true_pose;
                let est = v.pose_estimate();
                let w = v.weights();
                let (mx, my) = v.particles().iter().zip(&w).fold((0.0, 0.0), |(x, y), (p, w)| (x + w * p.pose.x, y + w * p.pose.y));
                let spread = v
                    .particles()
                    .iter()
                    .zip(&w)
                    .map(|(p, w)| w * ((p.pose.x - mx).powi(2) + (p.pose.y - my).powi(2)))
                    .sum::<f64>()
                    .sqrt();
                let map = v.landmark_map();
                let heavy: Vec<Vector2<f64>> = map.components.iter().filter(|c| c.weight > 0.5).map(|c| c.mean).collect();
                let nearest = |m: &Vector2<f64>| {
                    s.landmarks.iter().map(|t| m - t).min_by(|a, b| a.norm().total_cmp(&b.norm())).unwrap_or_default()
                };
                let mut dx: Vec<f64> = heavy.iter().map(|m| nearest(m).x).collect();
                let mut dy: Vec<f64> = heavy.iter().map(|m| nearest(m).y).collect();
                let median = |v: &mut Vec<f64>| {
                    v.sort_by(f64::total_cmp);
                    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
                };
                let far = heavy.iter().filter(|m| nearest(m).norm() > 5.0).count();
                let twice = s
                    .landmarks
                    .iter()
                    .filter(|t| heavy.iter().filter(|m| (*m - *t).norm() < 10.0).count() >= 2)
                    .count();
                let dth = dmv_agent::models::wrap_angle(est.theta - truth.theta);
                let zs = st.vehicles[v.id()].measurements.len();
                format!(
                    "v{} err ({:+5.1},{:+5.1}) θ {:+6.3} z {} sd {:4.1} map ({:+5.1},{:+5.1}) n {:3} far {:2} twice {:2}",
                    v.id(),
                    est.x - truth.x,
                    est.y - truth.y,
                    dth,
                    zs,
                    spread,
                    median(&mut dx),
                    median(&mut dy),
                    heavy.len(),
                    far,
                    twice
                )
            })
            .collect();
        println!("t={:3} {:?}\n  {}", st.t, st.edges, cols.join("\n  "));
    }
}
