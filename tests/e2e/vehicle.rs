use crate::common::*;
use dmv_agent::team::TeamInputs;
use dmv_fabric::estimator::load_scenario;
use dmv_fabric::inprocess::build_team;

#[test]
fn scenario_vehicles_in_processes_equal_the_in_process_team() {
    let (l, trial) = (2, 0);
    // enough steps of the paper scenario for some links to come up, so fusion crosses the wire
    let (full, sim) = load_scenario("paper-sim", None, None, trial).unwrap();
    let first_link = sim.steps.iter().position(|st| !st.edges.is_empty()).expect("paper-sim has links");
    let steps = (first_link + 3).min(full.steps);
    let (s, sim) = load_scenario("paper-sim", None, Some(steps), trial).unwrap();
    let links: usize = sim.steps.iter().map(|st| st.edges.len()).sum();
    assert!(links > 0);

    let id = run_id(40);
    let args: Vec<String> = [
        "launch",
        "--scenario",
        "paper-sim",
        "--steps",
        &steps.to_string(),
        "--consensus-steps",
        &l.to_string(),
        "--run-id",
        &format!("{id:x}"),
        "--report",
        &report_path(id).display().to_string(),
    ]
    .iter()
    .map(|a| a.to_string())
    .collect();
    let out = run(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r = read_report(id);
    assert!(r.faults.is_empty(), "{:?}", r.faults);
    assert_eq!(r.completed_steps, steps);
    assert_eq!(r.rejected_total.values().sum::<u64>(), 0);

    let mut team = build_team(&s, trial, l);
    for st in &sim.steps {
        let controls: Vec<_> = st.vehicles.iter().map(|v| v.odometry).collect();
        let scans: Vec<_> = st.vehicles.iter().map(|v| v.measurements.clone()).collect();
        team.step(&TeamInputs { controls: &controls, scans: &scans, edges: &st.edges });
    }
    assert_eq!(r.agents.len(), team.vehicles().len());
    for (a, v) in r.agents.iter().zip(team.vehicles()) {
        let want = v.map_estimate();
        assert!(!want.is_empty(), "vehicle {} mapped nothing in {steps} steps", a.id);
        assert_eq!(a.final_map.as_ref(), Some(&want), "vehicle {} map", a.id);
        let p = v.pose_estimate();
        let got = a.pose.unwrap();
        assert_eq!(
            [got[0].to_bits(), got[1].to_bits(), got[2].to_bits()],
            [p.x.to_bits(), p.y.to_bits(), p.theta.to_bits()],
            "vehicle {} pose",
            a.id
        );
    }
    assert_clean(id);
}
