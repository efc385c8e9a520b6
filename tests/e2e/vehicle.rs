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
    // live progress (not a terminal: one line per step) names the links and each vehicle's error
    let stdout = String::from_utf8_lossy(&out.stdout);
    let last = stdout.lines().rfind(|l| l.starts_with("step ")).expect("progress lines");
    let expect = format!("step {steps}/{steps} alive 4 links {} error [m] ", sim.steps[steps - 1].edges.len());
    assert!(last.starts_with(&expect), "{last:?} does not start with {expect:?}");
    assert_eq!(last[expect.len()..].split(' ').filter(|e| e.parse::<f64>().is_ok()).count(), 4, "{last}");
    let r = read_report(id);
    assert!(r.faults.is_empty(), "{:?}", r.faults);
    assert_eq!(r.completed_steps, steps);
    assert_eq!(r.rejected_total.values().sum::<u64>(), 0);

    assert_matches_team(&r, &s, &sim, l, &|st| st.edges.clone());
    assert_clean(id);
}

#[test]
fn a_topology_script_drives_the_scenario_adjacency() {
    let (l, steps) = (1, 3);
    let script = std::env::temp_dir().join(format!("dmvslam-e2e-topo-{}.toml", std::process::id()));
    // a ring from the first step on, whatever the distances
    std::fs::write(
        &script,
        "vehicles = 4\n[[window]]\nfrom = 0\nto = 1000\nmode = \"replace\"\nedges = [[0, 1], [1, 2], [2, 3], [0, 3]]\n",
    )
    .unwrap();
    let id = run_id(41);
    let args: Vec<String> = [
        "launch",
        "--scenario",
        "paper-sim",
        "--steps",
        &steps.to_string(),
        "--consensus-steps",
        &l.to_string(),
        "--topology",
        script.to_str().unwrap(),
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
    let topo = dmv_scenarios::Topology::load(script.to_str().unwrap()).unwrap();
    std::fs::remove_file(&script).unwrap();
    let r = read_report(id);
    assert!(r.faults.is_empty(), "{:?}", r.faults);
    let (s, sim) = load_scenario("paper-sim", None, Some(steps), 0).unwrap();
    assert_matches_team(&r, &s, &sim, l, &|st| topo.edges(st.t, &st.edges, 4));
    assert_clean(id);
    // a bad script is named
    let mut bad = args.clone();
    let k = bad.iter().position(|a| a == "--topology").unwrap();
    bad[k + 1] = "/no/such/topology.toml".into();
    let out = run(&bad);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/no/such/topology.toml"));
}

/// The in-process `Team` on the same inputs, with `edges` per step, equals the report bit for bit.
fn assert_matches_team(
    r: &dmv_fabric::launch_report::Report,
    s: &dmv_scenarios::Scenario,
    sim: &dmv_scenarios::SimRun,
    l: usize,
    edges: &dyn Fn(&dmv_scenarios::SimStep) -> Vec<(usize, usize)>,
) {
    let mut team = build_team(s, 0, l, &sim.initial_scans);
    let mut sent = vec![0u64; s.vehicles.len()];
    for st in &sim.steps {
        let controls: Vec<_> = st.vehicles.iter().map(|v| v.odometry).collect();
        let scans: Vec<_> = st.vehicles.iter().map(|v| v.measurements.clone()).collect();
        let out = team.step(&TeamInputs { controls: &controls, scans: &scans, edges: &edges(st) });
        for (k, o) in out.iter().enumerate() {
            sent[k] += o.components_sent as u64;
        }
    }
    let got: Vec<u64> = r.agents.iter().map(|a| a.components_sent).collect();
    assert_eq!(got, sent, "components broadcast");
    assert!(sent.iter().sum::<u64>() > 0);
    assert_eq!(r.agents.len(), team.vehicles().len());
    for (a, v) in r.agents.iter().zip(team.vehicles()) {
        let want = v.landmark_map();
        assert!(!want.is_empty(), "vehicle {} mapped nothing", a.id);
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
}
