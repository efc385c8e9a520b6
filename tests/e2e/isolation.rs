use crate::common::*;
use dmv_fabric::topology::TopologySpec;
use std::time::Duration;

#[test]
fn two_teams_on_one_host_do_not_interfere() {
    let (a, b) = (run_id(30), run_id(31));
    let mut ca = spawn(&launch_args(a, 3, 20, 2, "ring"));
    let mut cb = spawn(&launch_args(b, 4, 20, 2, "switching"));
    let (oa, ob) = (read_until(&mut reader(&mut ca), |_| false), read_until(&mut reader(&mut cb), |_| false));
    assert!(ca.wait().unwrap().success(), "{oa:?}");
    assert!(cb.wait().unwrap().success(), "{ob:?}");
    let (ra, rb) = (read_report(a), read_report(b));
    assert!(ra.faults.is_empty() && rb.faults.is_empty());
    assert_eq!(ra.rejected_total.values().sum::<u64>() + rb.rejected_total.values().sum::<u64>(), 0);
    assert_matches_reference(&ra, &plan(a, 3, 20, 2, TopologySpec::Ring));
    assert_matches_reference(&rb, &plan(b, 4, 20, 2, TopologySpec::Switching));
    assert_clean(a);
    assert_clean(b);
}

#[test]
fn preflight_refuses_a_run_that_does_not_fit_in_dev_shm() {
    let id = run_id(32);
    let mut args = launch_args(id, 4, 2, 1, "ring");
    args.extend(["--max-components".to_string(), (1u64 << 40).to_string()]);
    let out = run(&args);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/dev/shm") && err.contains("shared memory"), "{err}");
    assert_clean(id);
}

#[test]
fn stale_resources_of_a_crashed_run_are_cleaned_at_start() {
    let crashed = run_id(33);
    let mut child = spawn(&launch_args(crashed, 2, 100_000, 1, "ring"));
    let lines = read_until(&mut reader(&mut child), |l| l.starts_with("step 2/"));
    let pids = agent_pids(&lines);
    assert_eq!(pids.len(), 2, "{lines:?}");
    // the whole run dies at once: nobody is left to clean up
    for p in &pids {
        kill9(*p);
    }
    kill9(child.id() as i32);
    child.wait().unwrap();
    for p in &pids {
        assert!(wait_foreign_exit(*p, Duration::from_secs(60)));
    }
    let stale = dmv_fabric::preflight::run_files(crashed);
    assert!(stale.iter().any(|f| f.starts_with("/dev/shm/")), "{stale:?}");
    let id = run_id(34);
    let out = run(&launch_args(id, 2, 1, 1, "ring"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    read_report(id);
    // the launcher's run lock is free, so the crashed run is cleaned completely
    assert_clean(crashed);
    assert!(!dmv_fabric::preflight::run_dir(crashed).exists());
}
