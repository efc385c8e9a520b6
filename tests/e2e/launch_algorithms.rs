use crate::common::*;
use crate::hostile::{start_hostile, start_hostile_scans, SCAN_KINDS};
use crate::vehicle::{assert_same_metrics, run_report};
use dmv_fabric::algorithms::Algorithm;
use dmv_fabric::launch::{plan_of, LaunchOptions};
use dmv_fabric::wire::RejectReason;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// A topology script in the temp dir, removed by the caller.
fn script(tag: &str, text: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("dmvslam-e2e-alg-{tag}-{}.toml", std::process::id()));
    std::fs::write(&p, text).unwrap();
    p
}

/// A ring from the first step on, whatever the distances: fusion crosses the wire every round.
const RING: &str =
    "vehicles = 4\n[[window]]\nfrom = 0\nto = 1000\nmode = \"replace\"\nedges = [[0, 1], [1, 2], [2, 3], [0, 3]]\n";

/// `dmvslam launch --scenario paper-sim --algorithm ALG --steps N -L L --topology SCRIPT`, then
/// `dmvslam run` with the same options: the launch report (and its JSON) and run's.
fn launch_and_run(
    algorithm: &str,
    steps: usize,
    l: usize,
    topology: &std::path::Path,
    tag: u64,
    extra: &[&str],
) -> (dmv_fabric::launch_report::Report, String, dmv_fabric::report::Report) {
    let id = run_id(tag);
    let (steps, l, topo) = (steps.to_string(), l.to_string(), topology.display().to_string());
    let common = ["--algorithm", algorithm, "--steps", &steps, "-L", &l, "--topology", &topo];
    let mut args = strings(&["launch", "--quiet", "--scenario", "paper-sim", "--run-id", &format!("{id:x}")]);
    args.extend(strings(&common));
    args.extend(strings(&["--report", &report_path(id).display().to_string()]));
    args.extend(strings(extra));
    let out = run(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (r, json) = read_report_json(id);
    assert_clean(id);
    let in_process = run_report(&common, id);
    (r, json, in_process)
}

/// D-FastSLAM-KA and D-FastSLAM in agent processes equal `run --algorithm` bit for bit: poses,
/// maps, every metric and the communication burden. Their labelled feature maps cross the wire
/// every round (KA fuses by label, so a lost label would change the maps); 12 steps pass two
/// false-landmark periods (5 steps each), so confirmed landmarks are broadcast and fused.
#[test]
fn feature_map_algorithms_launch_as_they_run() {
    let ring = script("ring", RING);
    for (algorithm, tag) in [(Algorithm::DFastSlamKa, 80u64), (Algorithm::DFastSlam, 81)] {
        let (r, json, in_process) = launch_and_run(&algorithm.cli_name(), 12, 2, &ring, tag, &[]);
        assert!(r.faults.is_empty(), "{algorithm}: {:?}", r.faults);
        assert_eq!(r.rejected_total.values().sum::<u64>(), 0, "{algorithm}: {:?}", r.rejected_total);
        assert_eq!(r.algorithm.as_deref(), Some(algorithm.name()));
        assert_eq!(in_process.algorithm.as_deref(), Some(algorithm.name()));
        assert!(r.agents.iter().all(|a| a.components_sent > 0), "{algorithm}: no landmark was broadcast");
        assert!(r.agents.iter().all(|a| a.final_map.as_ref().is_some_and(|m| !m.is_empty())));
        // a feature map on the wire: weight-1 landmarks and no Δ
        for a in &r.agents {
            let m = a.final_map.as_ref().unwrap();
            assert!(m.delta == 0.0 && m.components.iter().all(|c| c.weight == 1.0), "{algorithm} vehicle {}", a.id);
        }
        assert_same_metrics(&r, &json, &in_process);
    }
    std::fs::remove_file(&ring).unwrap();
}

/// DMV-PHD-SLAM-V1 (slow: its maps hold the whole 5 x 5 m grid, ~30 000 components) on two
/// steps with one link at the second: the grid maps cross the wire in that round and at the end,
/// and `launch` equals `run`.
#[test]
fn v1_launches_as_it_runs() {
    let one = script(
        "one-link",
        "vehicles = 4\n[[window]]\nfrom = 0\nto = 1000\nmode = \"replace\"\nedges = []\n\
         [[window]]\nfrom = 1\nto = 1\nmode = \"replace\"\nedges = [[0, 1]]\n",
    );
    // fusing two grid maps takes seconds: V1's default phase deadline has room for it
    let (r, json, in_process) = launch_and_run("dmv-phd-slam-v1", 2, 1, &one, 82, &[]);
    std::fs::remove_file(&one).unwrap();
    assert!(r.faults.is_empty(), "{:?}", r.faults);
    assert_eq!(r.algorithm.as_deref(), Some("DMV-PHD-SLAM-V1"));
    let sent: Vec<u64> = r.agents.iter().map(|a| a.components_sent).collect();
    assert!(sent[0] > 1000 && sent[1] > 1000 && sent[2] == 0 && sent[3] == 0, "{sent:?}");
    assert_same_metrics(&r, &json, &in_process);
}

/// A hostile publisher on vehicle 1's map service of a D-FastSLAM-KA team: every defect of a
/// feature map (a landmark without a label, a weight other than 1, a Δ, another algorithm's
/// buffer) and every other defect is rejected and counted by name, and nothing of it is fused:
/// the team equals `run --algorithm d-fastslam-ka` bit for bit.
#[test]
fn hostile_feature_maps_are_rejected_counted_and_never_fused() {
    let (steps, l, tag) = (25usize, 2usize, 83u64);
    let ring = script("hostile-ring", RING);
    let id = run_id(tag);
    let opts = LaunchOptions {
        scenario: "paper-sim".into(),
        run_id: Some(id),
        steps: Some(steps),
        consensus_steps: l,
        topology_script: Some(ring.clone()),
        algorithm: Algorithm::DFastSlamKa,
        ..Default::default()
    };
    let plan = plan_of(&opts).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let hostile = start_hostile(&plan, l, stop.clone());
    let (steps_s, l_s, topo) = (steps.to_string(), l.to_string(), ring.display().to_string());
    let common = ["--algorithm", "d-fastslam-ka", "--steps", &steps_s, "-L", &l_s, "--topology", &topo];
    let mut args = strings(&["launch", "--quiet", "--scenario", "paper-sim", "--run-id", &format!("{id:x}")]);
    args.extend(strings(&common));
    args.extend(strings(&["--report", &report_path(id).display().to_string()]));
    let out = run(&args);
    stop.store(true, Ordering::Relaxed);
    let sent = hostile.join().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(sent >= 16, "hostile sent only {sent}");
    let (r, json) = read_report_json(id);
    assert!(r.faults.is_empty(), "{:?}", r.faults);
    for reason in RejectReason::ALL.iter().filter(|r| **r != RejectReason::Duplicate) {
        assert!(r.rejected_total[reason.key()] > 0, "{}: {:?}", reason.key(), r.rejected_total);
    }
    let in_process = run_report(&common, id);
    std::fs::remove_file(&ring).unwrap();
    assert_same_metrics(&r, &json, &in_process);
    dmv_fabric::preflight::remove_run_leftovers(id);
    assert_clean(id);
}

/// What `launch --algorithm` refuses, up front and by name: an unknown name, a baseline with
/// `--record` (C-EKF-SLAM too: it has a fusion centre now, but no run-log form), and an
/// algorithm on the stand-in. Nothing is started and nothing is left.
#[test]
fn launch_algorithm_errors_are_clear() {
    let out = run(&strings(&["launch", "--algorithm", "ekf-fastslam"]));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("ekf-fastslam") && err.contains("d-fastslam-ka") && err.contains("dmv-phd-slam-v1"), "{err}");

    let log = std::env::temp_dir().join(format!("dmvslam-e2e-alg-record-{}.mcap", std::process::id()));
    let out =
        run(&strings(&["launch", "--algorithm", "d-fastslam-ka", "--steps", "3", "--record", log.to_str().unwrap()]));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("D-FastSLAM-KA cannot be recorded"), "{err}");
    assert!(!log.exists(), "a log was written");
    for (algorithm, name) in [("c-ekf-slam", "C-EKF-SLAM"), ("c-ekf-slam-ka", "C-EKF-SLAM-KA")] {
        let id = run_id(84);
        let args = ["launch", "--algorithm", algorithm, "--steps", "3", "--run-id", &format!("{id:x}")];
        let mut args = strings(&args);
        args.extend(strings(&["--record", log.to_str().unwrap()]));
        let out = run(&args);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(&format!("{name} cannot be recorded")), "{err}");
        assert!(!String::from_utf8_lossy(&out.stdout).contains(" pid "), "a process was started");
        assert!(!log.exists(), "a log was written");
        assert_clean(id);
    }

    let out = run(&strings(&["launch", "--scenario", "standin", "--algorithm", "d-fastslam"]));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--algorithm d-fastslam needs a scenario"), "{err}");
}

/// C-EKF-SLAM and C-EKF-SLAM-KA with a fusion centre process: every vehicle process sends its
/// scans over iceoryx2, the centre steps the team, and the report equals `run --algorithm`'s bit
/// for bit (poses, the team map every vehicle reports, every metric; communication 0 as in the
/// paper). 12 steps pass two false-landmark periods. The scan bytes on the wire are reported:
/// what the vehicles sent is what the centre accepted, and nothing was rejected.
#[test]
fn centralised_algorithms_launch_with_a_fusion_centre_as_they_run() {
    let ring = script("centre-ring", RING);
    for (algorithm, tag) in [(Algorithm::CEkfSlam, 85u64), (Algorithm::CEkfSlamKa, 86)] {
        let (r, json, in_process) = launch_and_run(&algorithm.cli_name(), 12, 1, &ring, tag, &[]);
        assert!(r.faults.is_empty(), "{algorithm}: {:?}", r.faults);
        assert_eq!(r.algorithm.as_deref(), Some(algorithm.name()));
        let c = r.centre.as_ref().expect("a centre report");
        assert!(c.finished, "{c:?}");
        assert!(c.rejected.values().all(|n| *n == 0) && c.rejected.len() == 9, "{c:?}");
        let sent: Vec<u64> = r.agents.iter().map(|a| a.scan_bytes_sent.unwrap()).collect();
        // 12 headers of 48 bytes at least per vehicle, and measurements
        assert!(sent.iter().all(|b| *b > 12 * 48), "{sent:?}");
        assert_eq!(c.scan_bytes_sent, sent.iter().sum::<u64>());
        assert_eq!(c.scan_bytes_received, c.scan_bytes_sent);
        assert_eq!(c.scan_bytes_per_vehicle_step.to_bits(), (c.scan_bytes_sent as f64 / 48.0).to_bits());
        assert!(r.notes.iter().any(|n| n.contains("not counted as communication")), "{:?}", r.notes);
        assert!(c.peak_rss_kib.is_some_and(|k| k > 0));
        // one team map, every vehicle's; nothing broadcast between vehicles
        let m0 = r.agents[0].final_map.as_ref().unwrap();
        assert!(!m0.is_empty());
        assert!(r.agents.iter().all(|a| a.final_map.as_ref() == Some(m0) && a.components_sent == 0));
        let s = r.summary.as_ref().unwrap();
        assert_eq!((s.comm_bytes_per_step, s.comm_bytes_per_step_paper), (0.0, 0.0));
        assert_eq!(r.timing.round_ms, 0.0, "no consensus rounds");
        assert_same_metrics(&r, &json, &in_process);
    }
    std::fs::remove_file(&ring).unwrap();
}

/// Starts `launch --algorithm c-ekf-slam` on the whole of paper-sim, kills (SIGKILL) the process
/// `victim` picks from (centre pid, vehicle pids) after step 3, and returns the launch's stderr
/// once it has exited, which it must do with a failure, leaving no report, no process and no
/// file of the run.
fn kill_in_a_centralised_run(tag: u64, victim: impl Fn(i32, &[i32]) -> i32) -> String {
    let id = run_id(tag);
    let report = report_path(id);
    let run_id = format!("{id:x}");
    let mut child = spawn_piped(&strings(&[
        "launch",
        "--scenario",
        "paper-sim",
        "--algorithm",
        "c-ekf-slam",
        "--run-id",
        &run_id,
        "--report",
        report.to_str().unwrap(),
    ]));
    let mut out = reader(&mut child);
    let lines = read_until(&mut out, |l| l.starts_with("step 3/"));
    let centre: Vec<i32> =
        lines.iter().filter_map(|l| l.strip_prefix("centre pid ").and_then(|p| p.parse().ok())).collect();
    let pids = agent_pids(&lines);
    assert_eq!((centre.len(), pids.len()), (1, 4), "{lines:?}");
    kill9(victim(centre[0], &pids));
    read_until(&mut out, |_| false);
    let output = child.wait_with_output().unwrap();
    assert!(!output.status.success());
    for p in pids.iter().chain(&centre) {
        assert!(wait_foreign_exit(*p, std::time::Duration::from_secs(60)), "pid {p} still running");
    }
    assert!(!report.exists(), "a report was written");
    assert_clean(id);
    assert!(!dmv_fabric::preflight::run_dir(id).exists());
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// SIGKILL of the fusion centre mid-run: the launch fails with an error that names the centre,
/// the vehicles exit, and nothing of the run is left.
#[test]
fn sigkill_of_the_fusion_centre_fails_the_run_by_name() {
    let err = kill_in_a_centralised_run(87, |centre, _| centre);
    assert!(err.contains("the fusion centre (`dmvslam agent --centre`) was lost at step"), "{err}");
    assert!(err.contains("process died"), "{err}");
}

/// SIGKILL of a vehicle of a centralised run: the centre cannot step the team without its
/// scans, so the launch fails with an error that names the vehicle, and everything exits.
#[test]
fn sigkill_of_a_vehicle_of_a_centralised_run_fails_it_by_name() {
    let err = kill_in_a_centralised_run(89, |_, vehicles| vehicles[2]);
    assert!(err.contains("vehicle 2 dropped at step"), "{err}");
    assert!(
        err.contains("C-EKF-SLAM is centralised, the fusion centre cannot step the team without its inputs"),
        "{err}"
    );
}

/// A hostile publisher on vehicle 1's scan service of a C-EKF-SLAM team: every defect a
/// forgery can have (version, run, vehicle, count, a NaN, the label flag, and an exact copy from
/// another publisher) is rejected and counted by name by the fusion centre, and nothing of it is
/// used: the team equals `run --algorithm c-ekf-slam` bit for bit.
#[test]
fn hostile_scans_are_rejected_counted_and_never_used() {
    let (steps, tag) = (40usize, 88u64);
    let ring = script("hostile-centre-ring", RING);
    let id = run_id(tag);
    let opts = LaunchOptions {
        scenario: "paper-sim".into(),
        run_id: Some(id),
        steps: Some(steps),
        consensus_steps: 1,
        topology_script: Some(ring.clone()),
        algorithm: Algorithm::CEkfSlam,
        ..Default::default()
    };
    let plan = plan_of(&opts).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let hostile = start_hostile_scans(&plan, stop.clone());
    let (steps_s, topo) = (steps.to_string(), ring.display().to_string());
    let common = ["--algorithm", "c-ekf-slam", "--steps", &steps_s, "-L", "1", "--topology", &topo];
    let mut args = strings(&["launch", "--quiet", "--scenario", "paper-sim", "--run-id", &format!("{id:x}")]);
    args.extend(strings(&common));
    args.extend(strings(&["--report", &report_path(id).display().to_string()]));
    let out = run(&args);
    stop.store(true, Ordering::Relaxed);
    let sent = hostile.join().unwrap() as u64;
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(sent >= 2 * SCAN_KINDS as u64, "hostile sent only {sent}");
    let (r, json) = read_report_json(id);
    assert!(r.faults.is_empty(), "{:?}", r.faults);
    let c = r.centre.as_ref().unwrap();
    for reason in dmv_fabric::scan_wire::ScanReject::ALL.iter().take(SCAN_KINDS) {
        assert!(c.rejected[reason.key()] > 0, "{}: {:?}", reason.key(), c.rejected);
    }
    // every forgery read is counted once; those the hostile sends after the centre's last step
    // (it lags behind the run when the cores are busy) are never read
    let total: u64 = c.rejected.values().sum();
    assert!(total <= sent && total >= SCAN_KINDS as u64, "{total} rejected of {sent}: {:?}", c.rejected);
    assert_eq!(c.scan_bytes_received, c.scan_bytes_sent, "a forgery was accepted");
    assert!(String::from_utf8_lossy(&out.stdout).contains("the fusion centre rejected scan buffers"));
    let in_process = run_report(&common, id);
    std::fs::remove_file(&ring).unwrap();
    assert_same_metrics(&r, &json, &in_process);
    dmv_fabric::preflight::remove_run_leftovers(id);
    assert_clean(id);
}
