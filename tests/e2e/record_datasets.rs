//! Run logs of the real-data scenarios: `run --record` and `launch --record` score `mrclam` and
//! `victoria-park` by the dataset's rules (as `run` does: no position error where there is no
//! truth pose, no OSPA without landmark truth), and `replay` re-runs them from the recorded
//! inputs without reading the dataset folder. Each test says plainly when `../shared/data` is
//! absent, and skips only then.

use crate::common::*;
use dmv_fabric::recording::metric_means;
use dmv_replay::{compare_steps, read_log, RunMode};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    temp_path("recdata", name)
}

/// `run --record` of a prefix of a dataset scenario, read from a symlink to the folder that is
/// removed afterwards, so a replay that read the folder would fail; returns the log and the
/// run's JSON report.
fn record_run(scenario: &str, dir: &Path, steps: usize, log: &Path) -> serde_json::Value {
    let link = tmp(&format!("{scenario}-data"));
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(dir, &link).unwrap();
    let report = tmp(&format!("{scenario}-report.json"));
    let out = run(&strings(&[
        "run",
        "--quiet",
        "--scenario",
        scenario,
        "--dataset",
        &link.display().to_string(),
        "--steps",
        &steps.to_string(),
        "--record",
        &log.display().to_string(),
        "--report",
        &report.display().to_string(),
    ]));
    std::fs::remove_file(&link).unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let r = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let _ = std::fs::remove_file(&report);
    r
}

fn replays_bit_identically(log: &Path, steps: usize) {
    let out = run(&strings(&["replay", &log.display().to_string()]));
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains(&format!("replay: {steps} steps bit-identical")), "{}", text(&out.stdout));
}

/// The log's means equal the run report's summary (the same scores, the same rules).
fn same_summary(log: &dmv_replay::RunLog, report: &serde_json::Value) {
    let m = metric_means(&log.steps);
    let as_json = |v: f64| if v.is_nan() { serde_json::Value::Null } else { serde_json::json!(v) };
    assert_eq!(as_json(m.localization_error_m), report["summary"]["localization_error_m"], "{}", report["summary"]);
    assert_eq!(as_json(m.ospa_m), report["summary"]["ospa_m"], "{}", report["summary"]);
}

#[test]
fn mrclam_dataset1_is_recorded_scored_on_the_map_alone_and_replays_without_the_folder() {
    let Some(dir) = data("mrclam/MRCLAM_Dataset1") else { return };
    let (log_path, steps) = (tmp("ds1.mcap"), 40);
    let report = record_run("mrclam", &dir, steps, &log_path);
    let log = read_log(&log_path).unwrap();
    let h = log.header.as_ref().unwrap();
    let d = h.dataset.as_ref().expect("the header names the dataset");
    assert_eq!(d.kind, "mrclam");
    assert!(!d.scores_pose);
    assert!(d.notes.iter().any(|n| n.contains("map alone")), "{:?}", d.notes);
    assert_eq!(h.initial_poses.len(), 4);
    assert!(!log.truth_map.as_ref().unwrap().landmarks.is_empty());
    let metrics = || log.steps.iter().flat_map(|s| &s.metrics);
    assert!(metrics().all(|m| m.position_error.is_nan()), "no robot truth in Dataset1: no position error");
    assert!(metrics().all(|m| m.ospa.is_finite()));
    assert!(log.steps.iter().all(|s| s.truth.as_ref().unwrap().has_pose.iter().all(|h| !h)));
    same_summary(&log, &report);
    // the folder (the symlink) is gone: the replay runs on the recorded inputs
    replays_bit_identically(&log_path, steps);
    let out_dir = tmp("ds1-plots");
    let out = run(&strings(&["report", &log_path.display().to_string(), "--out", &out_dir.display().to_string()]));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("dataset mrclam") && stdout.contains("not scored"), "{stdout}");
    let _ = std::fs::remove_file(&log_path);
    let _ = std::fs::remove_dir_all(&out_dir);
}

/// Victoria Park: localization against GPS at the steps with a fix only, no OSPA (no landmark
/// truth); `launch --record` scores it the same way as `run --record`, step for step.
#[test]
fn victoria_park_is_recorded_against_gps_by_run_and_launch_alike() {
    let Some(dir) = data("victoria_park") else { return };
    // links are up every 40th step: steps 0, 40, 80 exchange maps
    let (ran, steps) = (tmp("vp-run.mcap"), 100);
    let report = record_run("victoria-park", &dir, steps, &ran);
    let log = read_log(&ran).unwrap();
    assert_eq!(log.header.as_ref().unwrap().dataset.as_ref().unwrap().kind, "victoria-park");
    assert!(log.truth_map.as_ref().unwrap().landmarks.is_empty());
    let mut scored = 0;
    for s in &log.steps {
        let truth = s.truth.as_ref().unwrap();
        for m in &s.metrics {
            assert!(m.ospa.is_nan(), "no landmark truth: no OSPA");
            assert_eq!(!m.position_error.is_nan(), truth.has_pose(m.vehicle), "step {} vehicle {}", s.t, m.vehicle);
            scored += usize::from(truth.has_pose(m.vehicle));
        }
    }
    assert!(scored > 0 && scored < 4 * steps, "{scored} of {} vehicle-steps have a GPS fix", 4 * steps);
    same_summary(&log, &report);
    replays_bit_identically(&ran, steps);

    let id = run_id(70);
    let launched = tmp("vp-launch.mcap");
    let out = run(&strings(&[
        "launch",
        "--quiet",
        "--scenario",
        "victoria-park",
        "--dataset",
        &dir.display().to_string(),
        "--steps",
        &steps.to_string(),
        "--run-id",
        &format!("{id:x}"),
        "--record",
        &launched.display().to_string(),
    ]));
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_clean(id);
    let l = read_log(&launched).unwrap();
    assert_eq!(l.header.as_ref().unwrap().mode, RunMode::MultiProcess);
    assert_eq!(l.steps.len(), steps);
    assert!(l.steps.iter().any(|s| !s.adjacency.edges.is_empty()), "maps crossed the wire");
    for (a, b) in log.steps.iter().zip(&l.steps) {
        assert_eq!(compare_steps(a, b), None);
        assert_eq!((&a.inputs, &a.truth), (&b.inputs, &b.truth));
    }
    assert!(l.end.as_ref().unwrap().complete);
    for p in [&ran, &launched] {
        let _ = std::fs::remove_file(p);
    }
}
