use crate::common::*;
use dmv_fabric::topology::TopologySpec;

#[test]
fn launch_equals_in_process_reference() {
    let id = run_id(1);
    let out = run(&launch_args(id, 4, 6, 3, "switching"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(agent_pids(&stdout.lines().map(String::from).collect::<Vec<_>>()).len(), 4);
    assert!(stdout.contains("step 6/6"), "{stdout}");
    assert!(stdout.contains(dmv_fabric::launch_report::NO_TRUTH_NOTE), "{stdout}");
    assert!(stdout.contains("memory: agent peak RSS max"), "{stdout}");
    let (r, json) = read_report_json(id);
    // the report schema of `run`; without simulated truth its scores are null, and it says so
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!((v["schema"].as_str(), v["mode"].as_str()), (Some("dmvslam.report.v1"), Some("multi-process")));
    assert_eq!(
        (v["scenario"].as_str(), v["trials"].as_u64(), v["steps"].as_u64()),
        (Some("standin"), Some(1), Some(6))
    );
    for k in ["summary", "ospa", "vehicles", "truth", "series"] {
        assert!(v[k].is_null(), "{k}: {}", v[k]);
    }
    assert!(r.notes.iter().any(|n| n == dmv_fabric::launch_report::NO_TRUTH_NOTE), "{:?}", r.notes);
    assert!(r.memory.agent_peak_rss_kib.iter().all(|k| k.is_some_and(|k| k > 0)), "{:?}", r.memory);
    assert!(r.memory.shm.files > 0 && r.memory.shm.touched_bytes > 0, "{:?}", r.memory);
    assert_eq!(r.completed_steps, 6);
    assert!(r.faults.is_empty(), "{:?}", r.faults);
    assert_eq!(r.rejected_total.values().sum::<u64>(), 0);
    assert!(r.agents.iter().all(|a| a.finished && a.missing_maps == 0));
    assert!(r.leftover_files.is_empty());
    assert_matches_reference(&r, &plan(id, 4, 6, 3, TopologySpec::Switching));
    assert_clean(id);
}

#[test]
fn topology_script_drives_the_adjacency() {
    let id = run_id(2);
    let script = std::env::temp_dir().join(format!("dmvslam-e2e-topo-{id:x}.json"));
    std::fs::write(&script, r#"[{"from_step": 0, "edges": [[0, 1], [1, 2]]}, {"from_step": 2, "edges": [[0, 2]]}]"#)
        .unwrap();
    let out = run(&launch_args(id, 3, 4, 2, script.to_str().unwrap()));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let spec = TopologySpec::read_script(&script).unwrap();
    std::fs::remove_file(&script).unwrap();
    let r = read_report(id);
    assert_matches_reference(&r, &plan(id, 3, 4, 2, spec));
    assert_clean(id);
}

#[test]
fn a_team_of_32() {
    let id = run_id(3);
    let out = run(&launch_args(id, 32, 2, 1, "switching"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r = read_report(id);
    assert!(r.faults.is_empty(), "{:?}", r.faults);
    assert_matches_reference(&r, &plan(id, 32, 2, 1, TopologySpec::Switching));
    assert_clean(id);
}

#[test]
fn cli_errors_are_clear() {
    let out = run(&["launch".into(), "--scenario".into(), "nowhere".into()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nowhere"));
    let out = run(&["launch".into(), "--scenario".into(), "standin".into(), "--vehicles".into(), "33".into()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("33 vehicles"));
    let out = run(&[
        "launch".into(),
        "--scenario".into(),
        "standin".into(),
        "--topology".into(),
        "/no/such/topology.json".into(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/no/such/topology.json"));
    let out = run(&["agent".into(), "--plan".into(), "/no/such/plan.json".into(), "--id".into(), "0".into()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/no/such/plan.json"));
}

#[test]
fn bench_rounds_prints_both_transports() {
    let args: Vec<String> = ["bench", "rounds", "--vehicles", "3", "--sizes", "5,50", "--budget", "200"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let out = run(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let rows: Vec<&str> = text.lines().filter(|l| l.trim_end().ends_with('x')).collect();
    assert_eq!(rows.len(), 2, "{text}");
    assert!(rows[0].trim_start().starts_with("5 ") && rows[1].trim_start().starts_with("50 "), "{text}");
    let bad = run(&["bench".into(), "rounds".into(), "--vehicles".into(), "1".into()]);
    assert!(!bad.status.success());
}

#[test]
fn agents_that_fail_to_start_are_reported_at_once() {
    use dmv_fabric::launch::{launch, LaunchError, LaunchOptions};
    use dmv_fabric::supervisor::SupervisorError;
    let id = run_id(4);
    // an "agent" executable that exits at once, before it has a node
    let opts = LaunchOptions {
        run_id: Some(id),
        vehicles: 2,
        exe: Some("/bin/false".into()),
        quiet: true,
        ..Default::default()
    };
    match launch(&opts) {
        Err(LaunchError::Supervisor(SupervisorError::Startup { missing, .. })) => assert_eq!(missing, vec![0, 1]),
        other => panic!("{other:?}"),
    }
    assert_clean(id);
    assert!(!dmv_fabric::preflight::run_dir(id).exists());
}
