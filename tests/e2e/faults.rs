use crate::common::*;
use std::time::Duration;

/// Bound on how long the fabric may take to notice a death (a failure bound, not a timing claim).
const LIMIT: Duration = Duration::from_secs(60);

#[test]
fn sigkill_of_an_agent_drops_it_and_the_others_finish() {
    let id = run_id(10);
    let steps = 150;
    let mut child = spawn(&launch_args(id, 4, steps, 2, "ring"));
    let mut out = reader(&mut child);
    let lines = read_until(&mut out, |l| l.starts_with("step 3/"));
    let pids = agent_pids(&lines);
    assert_eq!(pids.len(), 4, "{lines:?}");
    kill9(pids[2]);
    let rest = read_until(&mut out, |_| false);
    let status = child.wait().unwrap();
    assert!(status.success(), "{rest:?}");
    let r = read_report(id);
    assert_eq!(r.completed_steps, steps);
    assert_eq!(r.faults.len(), 1, "{:?}", r.faults);
    let f = &r.faults[0];
    assert_eq!(f.agent, 2);
    assert!(f.step >= 3 && f.step < steps, "{f:?}");
    assert!(rest.iter().any(|l| l.contains("vehicle 2 dropped at step")), "{rest:?}");
    for a in &r.agents {
        assert_eq!(a.finished, a.id != 2, "{a:?}");
        assert_eq!(a.final_map.is_some(), a.id != 2);
    }
    assert!(r.leftover_files.is_empty(), "{:?}", r.leftover_files);
    assert_clean(id);
}

#[test]
fn agents_exit_when_the_supervisor_dies() {
    let id = run_id(11);
    let mut child = spawn(&launch_args(id, 3, 100_000, 2, "complete"));
    let mut out = reader(&mut child);
    let lines = read_until(&mut out, |l| l.starts_with("step 2/"));
    let pids = agent_pids(&lines);
    assert_eq!(pids.len(), 3, "{lines:?}");
    kill9(child.id() as i32);
    child.wait().unwrap();
    for p in pids {
        assert!(wait_foreign_exit(p, LIMIT), "agent pid {p} still running");
    }
    assert_clean(id);
    let _ = std::fs::remove_dir_all(dmv_fabric::preflight::run_dir(id));
}

#[test]
fn sigint_stops_the_whole_team_cleanly() {
    let id = run_id(12);
    let mut child = spawn_piped(&launch_args(id, 3, 100_000, 2, "ring"));
    let mut out = reader(&mut child);
    let lines = read_until(&mut out, |l| l.starts_with("step 2/"));
    let pids = agent_pids(&lines);
    assert_eq!(pids.len(), 3, "{lines:?}");
    // SAFETY: signalling the launcher this test started.
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
    read_until(&mut out, |_| false);
    let output = child.wait_with_output().unwrap();
    assert!(!output.status.success());
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(err.contains("interrupted"), "{err}");
    for p in pids {
        assert!(wait_foreign_exit(p, LIMIT), "agent pid {p} still running");
    }
    assert_clean(id);
    assert!(!dmv_fabric::preflight::run_dir(id).exists());
}
