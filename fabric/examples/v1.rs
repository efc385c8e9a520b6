use dmv_agent::slam::{vehicle_seed, Vehicle};
fn main() {
    let id: usize = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(1);
    let s = dmv_scenarios::load("paper-sim").unwrap();
    let sim = dmv_scenarios::simulate(&s, 0);
    let mut v = Vehicle::new(id, s.filter.clone(), s.vehicles[id].initial_pose, vehicle_seed(s.seed, 0, id as u64));
    for st in &sim.steps[..40] {
        let vs = &st.vehicles[id];
        let r = v.step(&vs.odometry, &vs.measurements);
        let tp = vs.true_pose;
        println!(
            "t={} z={} inview={} err={:.2} dth={:.3} ess={:.1} J={} true=({:.1},{:.1},{:.3}) odo=({:.3},{:.4})",
            st.t,
            vs.measurements.len(),
            vs.in_view.len(),
            r.pose.distance(&tp),
            r.pose.theta - tp.theta,
            r.ess,
            r.components,
            tp.x,
            tp.y,
            tp.theta,
            vs.odometry.speed,
            vs.odometry.turn_rate
        );
    }
}
