//! `dmvslam launch --record` through the real binary: the log of the multi-process team replays
//! bit-identically, equals the log of `run --record` step for step, renders with `report`, and
//! a SIGKILL of the recording launch leaves every completed step readable.

use crate::common::*;
use dmv_fabric::estimator::load_scenario;
use dmv_replay::{compare_steps, read_log, read_log_lenient, RunMode};
use std::path::PathBuf;
use std::time::Duration;

fn tmp(name: &str) -> PathBuf {
    temp_path("reclaunch", name)
}

fn launch_record(id: u64, steps: usize, log: &std::path::Path) -> Vec<String> {
    strings(&[
        "launch",
        "--scenario",
        "paper-sim",
        "--steps",
        &steps.to_string(),
        "--consensus-steps",
        "1",
        "--run-id",
        &format!("{id:x}"),
        "--record",
        &log.display().to_string(),
    ])
}

#[test]
fn a_recorded_launch_replays_bit_identically_and_equals_the_recorded_run() {
    // enough steps of the paper scenario for links to come up, so maps cross the wire
    let (_, sim) = load_scenario("paper-sim", None, None, 0).unwrap();
    let first_link = sim.steps.iter().position(|st| !st.edges.is_empty()).expect("paper-sim has links");
    let steps = first_link + 3;
    let id = run_id(50);
    let (launched, ran) = (tmp("launch.mcap"), tmp("run.mcap"));
    let out = run(&launch_record(id, steps, &launched));
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stdout).contains(&format!("recorded {steps} steps to {}", launched.display())),
        "{}",
        text(&out.stdout)
    );
    assert_clean(id);

    let out = run(&strings(&["replay", &launched.display().to_string()]));
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains(&format!("replay: {steps} steps bit-identical")), "{}", text(&out.stdout));

    // the same scenario, seed and L in process: every recorded step is the same
    let out = run(&strings(&[
        "run",
        "--quiet",
        "--steps",
        &steps.to_string(),
        "-L",
        "1",
        "--record",
        &ran.display().to_string(),
    ]));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let (a, b) = (read_log(&launched).unwrap(), read_log(&ran).unwrap());
    let h = a.header.as_ref().unwrap();
    assert_eq!(h.mode, RunMode::MultiProcess);
    assert_eq!(h.run_id, Some(format!("{id:016x}")));
    assert_eq!(b.header.as_ref().unwrap().run_id, None);
    assert_eq!((a.steps.len(), b.steps.len()), (steps, steps));
    assert!(a.steps.iter().any(|s| !s.adjacency.edges.is_empty()));
    for (x, y) in a.steps.iter().zip(&b.steps) {
        assert_eq!(x.maps.len(), 4, "one map per vehicle per round");
        assert_eq!(compare_steps(x, y), None);
    }
    assert_eq!(a.truth_map, b.truth_map);

    let dir = tmp("plots");
    let out = run(&strings(&["report", &launched.display().to_string(), "--out", &dir.display().to_string()]));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("MultiProcess") && stdout.contains(&format!("{steps} of {steps} steps")), "{stdout}");
    for ext in ["png", "svg"] {
        let n = std::fs::read_dir(&dir)
            .unwrap()
            .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == ext))
            .count();
        assert!(n > 0, "no {ext} plot");
    }
    for p in [&launched, &ran] {
        let _ = std::fs::remove_file(p);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigkill_of_a_recording_launch_leaves_every_completed_step_readable() {
    let (id, steps, seen) = (run_id(51), 150, 4);
    let log = tmp("killed.mcap");
    let mut child = spawn(&launch_record(id, steps, &log));
    let mut out = reader(&mut child);
    let lines = read_until(&mut out, |l| l.starts_with(&format!("step {seen}/")));
    let pids = agent_pids(&lines);
    assert_eq!(pids.len(), 4, "{lines:?}");
    kill9(child.id() as i32);
    child.wait().unwrap();
    for p in pids {
        assert!(wait_foreign_exit(p, Duration::from_secs(60)), "agent pid {p} still running");
    }
    assert_clean(id);
    let _ = std::fs::remove_dir_all(dmv_fabric::preflight::run_dir(id));

    // a step the launcher reported done is on disk; the log ends where the kill hit it
    let (recovered, err) = read_log_lenient(&log);
    let k = recovered.steps.len();
    assert!(k >= seen && k < steps, "{k} steps read");
    assert!(recovered.steps.iter().enumerate().all(|(i, s)| s.t == i as u64));
    assert_eq!(recovered.header.as_ref().unwrap().mode, RunMode::MultiProcess);
    let err = err.expect("an unfinished log says where it stops").to_string();
    assert!(err.contains(&format!("up to and including step {}", k - 1)), "{err}");
    assert!(recovered.end.is_none(), "the killed writer wrote no /run_end");
    // every step read back is the right one: the in-process team reproduces it bit for bit
    let replayed = dmv_fabric::recording::replay(&recovered, "killed.mcap", 1).unwrap();
    for (a, b) in recovered.steps.iter().zip(&replayed) {
        assert_eq!(compare_steps(a, b), None);
    }
    let dir = tmp("killed-plots");
    let out = run(&strings(&["report", &log.display().to_string(), "--out", &dir.display().to_string()]));
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains("warning"), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains(&format!("{k} of {steps} steps")), "{}", text(&out.stdout));
    assert!(text(&out.stdout).contains("run end: not recorded"), "{}", text(&out.stdout));
    let _ = std::fs::remove_file(&log);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A vehicle killed mid-run: the recorder stops (a log of a team with a dropped vehicle cannot
/// be replayed), finishes the log with a `/run_end` saying why, the supervisor detaches it, the
/// others finish (no hang), and the launch fails naming the vehicle and how many steps the log
/// holds.
#[test]
fn sigkill_of_an_agent_ends_the_log_and_the_launch_says_so() {
    let (id, steps) = (run_id(53), 60);
    let log = tmp("agent-killed.mcap");
    let mut args = launch_record(id, steps, &log);
    args.extend(strings(&["--report", &report_path(id).display().to_string()]));
    let mut child = spawn_piped(&args);
    let mut out = reader(&mut child);
    let lines = read_until(&mut out, |l| l.starts_with("step 3/"));
    let pids = agent_pids(&lines);
    assert_eq!(pids.len(), 4, "{lines:?}");
    kill9(pids[1]);
    let rest = read_until(&mut out, |_| false);
    let output = child.wait_with_output().unwrap();
    let err = text(&output.stderr);
    assert!(!output.status.success(), "{rest:?}");
    assert!(err.contains("recording stopped after") && err.contains("vehicle 1"), "{err}");
    let r = read_report(id);
    assert_eq!(r.completed_steps, steps, "the team finished without vehicle 1");
    // the recorder finished the log: it reads whole, and its last record says why it ended
    let recovered = read_log(&log).unwrap();
    let k = recovered.steps.len();
    assert!(k >= 3 && k < steps, "{k} steps");
    assert!(err.contains(&format!("after {k} complete step(s)")), "{err}");
    let end = recovered.end.as_ref().expect("a /run_end record");
    assert_eq!(end.steps, k as u64);
    assert!(!end.complete);
    let reason = end.reason.as_deref().unwrap();
    assert!(reason.contains("vehicle(s) [1]") || reason.contains("vehicle 1"), "{reason}");
    // every step in it is the right one
    let replayed = dmv_fabric::recording::replay(&recovered, "agent-killed.mcap", 1).unwrap();
    for (a, b) in recovered.steps.iter().zip(&replayed) {
        assert_eq!(compare_steps(a, b), None);
    }
    let dir = tmp("agent-killed-plots");
    let out = run(&strings(&["report", &log.display().to_string(), "--out", &dir.display().to_string()]));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains(&format!("run end: ended early after {k} step(s): {reason}")), "{stdout}");
    assert_clean(id);
    let _ = std::fs::remove_file(&log);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--topology FILE --compress`: the script text is in the header, the chunks are zstd, and the
/// log replays bit-identically on the scripted adjacency.
#[test]
fn a_scripted_compressed_recording_keeps_the_script_and_replays() {
    let (id, steps) = (run_id(55), 3);
    let script = tmp("ring.toml");
    let ring =
        "vehicles = 4\n[[window]]\nfrom = 0\nto = 1000\nmode = \"replace\"\nedges = [[0, 1], [1, 2], [2, 3], [0, 3]]\n";
    std::fs::write(&script, ring).unwrap();
    let log = tmp("scripted.mcap");
    let mut args = launch_record(id, steps, &log);
    args.extend(strings(&["--topology", &script.display().to_string(), "--compress"]));
    let out = run(&args);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_clean(id);
    let l = read_log(&log).unwrap();
    assert_eq!(l.header.as_ref().unwrap().topology_text.as_deref(), Some(ring));
    for s in &l.steps {
        assert_eq!(s.adjacency.edges, vec![(0, 1), (0, 3), (1, 2), (2, 3)]);
    }
    let bytes = std::fs::read(&log).unwrap();
    // in the clear only the schemas name `mx` (maps and estimates); the records are in zstd
    assert_eq!(bytes.windows(5).filter(|w| w == b"\"mx\":").count(), 2, "chunks are compressed");
    let out = run(&strings(&["replay", &log.display().to_string()]));
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains(&format!("replay: {steps} steps bit-identical")), "{}", text(&out.stdout));
    let _ = std::fs::remove_file(&log);
    let _ = std::fs::remove_file(&script);
}

#[test]
fn launch_record_needs_a_scenario() {
    let id = run_id(52);
    let log = tmp("standin.mcap");
    let mut args = launch_args(id, 3, 2, 1, "ring");
    args.extend(strings(&["--record", &log.display().to_string()]));
    let out = run(&args);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("recording needs a scenario"), "{}", text(&out.stderr));
    assert!(!log.exists());
    assert_clean(id);
    // a log that cannot be created stops the launch before any agent starts
    let id = run_id(54);
    let out = run(&launch_record(id, 2, std::path::Path::new("/no/such/dir/run.mcap")));
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("/no/such/dir/run.mcap"), "{}", text(&out.stderr));
    assert!(!text(&out.stdout).contains(" pid "), "{}", text(&out.stdout));
    assert_clean(id);
}
