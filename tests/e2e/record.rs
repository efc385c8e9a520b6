//! `dmvslam run --record`, `replay` and `report` through the real binary.

use crate::common::{run, strings as args, take_json as json_of, temp_path, text};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    temp_path("record", name)
}

/// Records a 20-step paper-sim run with L = 1 to `name`.
fn record(name: &str) -> PathBuf {
    let path = tmp(name);
    let p = path.display().to_string();
    let out = run(&args(&["run", "--quiet", "--steps", "20", "--seed", "4", "--record", &p]));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("recorded 20 steps to"), "{stdout}");
    path
}

fn replay(path: &Path, extra: &[&str]) -> std::process::Output {
    let mut a = args(&["replay", &path.display().to_string()]);
    a.extend(args(extra));
    run(&a)
}

/// A replay that must fail: its standard error.
fn replay_refused(path: &Path, extra: &[&str]) -> String {
    let out = replay(path, extra);
    assert!(!out.status.success(), "replay {extra:?} succeeded: {}", text(&out.stdout));
    text(&out.stderr)
}

#[test]
fn a_recorded_run_replays_bit_identically() {
    let path = record("identical.mcap");
    let out = replay(&path, &[]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("replay: 20 steps bit-identical"), "{}", text(&out.stdout));
    let _ = std::fs::remove_file(&path);
}

#[test]
fn replay_under_another_l_compares_the_summary_metrics() {
    let path = record("other-l.mcap");
    let out = replay(&path, &["--consensus-steps", "2"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(
        // paper-sim's ε is per step: at L = 2 each iteration takes half of it
        stdout
            .contains("recorded L = 1, Laplacian weights, ε = 0.0625; replayed L = 2, Laplacian weights, ε = 0.03125"),
        "{stdout}"
    );
    assert!(stdout.contains("mean localization error [m]") && stdout.contains("mean OSPA [m]"), "{stdout}");
    assert!(!stdout.contains("bit-identical"), "{stdout}");
    let _ = std::fs::remove_file(&path);
}

/// `--weights` replays under another consensus weight rule (the effect on the estimates is
/// tested in `dmv_fabric::recording`: paper-sim has no link in these 20 steps); the recorded
/// rule is the identity replay; a rule the team cannot take and a malformed one are refused.
#[test]
fn replay_under_another_weight_rule_names_both_rules() {
    let path = record("weights.mcap");
    let report = tmp("weights-report.json");
    let r = report.display().to_string();
    let out = replay(&path, &["--weights", "metropolis", "--report", &r]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(
        stdout.contains("recorded L = 1, Laplacian weights, ε = 0.0625; replayed L = 1, Metropolis weights"),
        "{stdout}"
    );
    let j = json_of(&report);
    assert_eq!(j["recorded"]["consensus_weights"], serde_json::json!({ "laplacian": 0.0625 }));
    assert_eq!(j["replayed"]["consensus_weights"], "metropolis");
    assert!(j["bit_identical"].is_null(), "{j}");
    // at the recorded L = 1, ε per step and ε per iteration are the recorded setting
    for rule in ["laplacian=0.0625", "laplacian_per_step=0.0625"] {
        let out = replay(&path, &["--weights", rule]);
        assert!(out.status.success(), "{}", text(&out.stderr));
        assert!(text(&out.stdout).contains("replay: 20 steps bit-identical"), "{rule}: {}", text(&out.stdout));
    }
    let err = replay_refused(&path, &["--weights", "laplacian=0.5"]);
    assert!(err.contains("--weights") && err.contains("1 / 3 for 4 vehicles"), "{err}");
    let err = replay_refused(&path, &["--weights", "uniform"]);
    assert!(err.contains("expected `metropolis`, `laplacian=EPS` or `laplacian_per_step=EPS`"), "{err}");
    let _ = std::fs::remove_file(&path);
}

/// One digit of a recorded map mean changed in the file: the chunk CRC catches it, or (if the
/// bytes still checked) the replay names the differing field. Either way the error says which
/// file and which step.
#[test]
fn a_changed_byte_in_a_recorded_map_fails_the_replay_with_a_specific_error() {
    let path = record("tampered.mcap");
    let mut bytes = std::fs::read(&path).unwrap();
    let key = b"\"mx\":";
    // A map in the middle of the run, not the first one of the file.
    let hits: Vec<usize> = bytes.windows(key.len()).enumerate().filter(|(_, w)| *w == key).map(|(i, _)| i).collect();
    assert!(hits.len() > 10, "the log holds /maps messages with components");
    let start = hits[hits.len() / 2] + key.len();
    let at = (start..bytes.len()).find(|&i| bytes[i].is_ascii_digit()).unwrap();
    bytes[at] = if bytes[at] == b'7' { b'3' } else { b'7' };
    let bad = tmp("tampered-copy.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    let err = replay_refused(&bad, &[]);
    assert!(err.contains(&bad.display().to_string()), "{err}");
    let names_mismatch = err.contains("/maps") && err.contains("vehicle") && err.contains("mx");
    let names_corruption = err.contains("corrupt") && err.contains("up to and including step");
    assert!(names_mismatch || names_corruption, "{err}");
    assert!(err.contains("step"), "{err}");
    let _ = std::fs::remove_file(&path);
    let _ = std::fs::remove_file(&bad);
}

#[test]
fn a_truncated_log_names_the_last_complete_step() {
    let path = record("whole.mcap");
    let bytes = std::fs::read(&path).unwrap();
    let cut = tmp("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 5]).unwrap();
    let err = replay_refused(&cut, &[]);
    assert!(err.contains(&cut.display().to_string()), "{err}");
    let last: u64 = err
        .split("readable up to and including step ")
        .nth(1)
        .and_then(|r| r.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|d| d.parse().ok())
        .unwrap_or_else(|| panic!("no last complete step in: {err}"));
    assert!((5..19).contains(&last), "{err}");
    // The complete steps are still reportable.
    let dir = tmp("cut-plots");
    let out = run(&args(&["report", &cut.display().to_string(), "--out", &dir.display().to_string()]));
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains("warning"), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains(&format!("{} of 20 steps", last + 1)), "{}", text(&out.stdout));
    let _ = std::fs::remove_file(&path);
    let _ = std::fs::remove_file(&cut);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn report_prints_the_summary_and_writes_png_svg_and_the_pose_table() {
    let path = record("report.mcap");
    let dir = tmp("plots");
    let out = run(&args(&["report", &path.display().to_string(), "--out", &dir.display().to_string()]));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("Vehicle localization error [m]") && stdout.contains("OSPA [m]"), "{stdout}");
    let files: Vec<PathBuf> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    for ext in ["png", "svg"] {
        let of_ext: Vec<_> = files.iter().filter(|p| p.extension().is_some_and(|e| e == ext)).collect();
        assert!(!of_ext.is_empty(), "no {ext} in {files:?}");
        for f in of_ext {
            assert!(std::fs::metadata(f).unwrap().len() > 100, "{} is empty", f.display());
            assert!(stdout.contains(&f.display().to_string()), "{} not listed", f.display());
        }
    }
    // the pose table: a header and one row per vehicle and step (20 steps × 4 vehicles of
    // paper-sim); in simulation every row has truth, and its error is the distance it lists
    let table = dir.join("poses.csv");
    assert!(stdout.contains(&format!("wrote {} (80 rows", table.display())), "{stdout}");
    let csv = std::fs::read_to_string(&table).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no {name}"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|f| if f == "true" { 1.0 } else { f.parse().unwrap_or(f64::NAN) }).collect())
        .collect();
    assert_eq!(rows.len(), 80);
    for r in &rows {
        assert_eq!(r[col("has_truth")], 1.0);
        let d = (r[col("x")] - r[col("true_x")]).hypot(r[col("y")] - r[col("true_y")]);
        assert!((d - r[col("position_error")]).abs() <= 1e-9 * (1.0 + d), "{d} vs {r:?}");
        assert!(r[col("ospa")] >= 0.0 && r[col("ess")] > 0.0);
    }
    let _ = std::fs::remove_file(&path);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn record_refuses_several_trials_and_replay_names_a_missing_file() {
    let p = tmp("never.mcap").display().to_string();
    let out = run(&args(&["run", "--quiet", "--steps", "3", "--trials", "2", "--record", &p]));
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("--trials 1"), "{}", text(&out.stderr));
    let err = replay_refused(Path::new("/no/such/log.mcap"), &[]);
    assert!(err.contains("/no/such/log.mcap"), "{err}");
}

/// `--set` and `--filter` over the recorded `[filter]` table: the same inputs under the new
/// setting, the metric differences printed and in the JSON report; a bad value names the key.
#[test]
fn replay_with_filter_overrides_reports_the_metric_differences() {
    let path = record("filter.mcap");
    let report = tmp("filter-report.json");
    let file = tmp("filter-overrides.toml");
    std::fs::write(&file, "[filter]\nparticles = 4\nextraction_threshold = 0.3\n").unwrap();
    let f = file.display().to_string();
    let r = report.display().to_string();
    let out = replay(&path, &["--filter", &f, "--set", "particles=5", "--report", &r]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("--set particles=5") && stdout.contains(&format!("--filter {f}")), "{stdout}");
    assert!(stdout.contains("mean OSPA [m]") && stdout.contains("per vehicle"), "{stdout}");
    let j = json_of(&report);
    assert_eq!(j["schema"], "dmvslam.replay.v1");
    assert_eq!(j["steps"], 20);
    assert!(j["bit_identical"].is_null(), "{j}");
    assert_eq!(j["replayed"]["filter_overrides"], serde_json::json!([format!("--filter {f}"), "--set particles=5"]));
    let d = &j["team"]["localization_error_m"];
    let (a, b) = (d["recorded"].as_f64().unwrap(), d["replayed"].as_f64().unwrap());
    assert_eq!(d["difference"].as_f64().unwrap(), b - a);
    assert_ne!(a, b, "5 particles instead of the recorded number change the estimates");
    assert_eq!(j["vehicles"].as_array().unwrap().len(), 4);
    assert!(j["vehicles"][2]["ospa_m"]["replayed"].as_f64().is_some(), "{j}");
    // a value the [filter] table refuses: named by override and key, nothing replayed
    let err = replay_refused(&path, &["--set", "particles=0"]);
    assert!(err.contains("--set particles=0") && err.contains("filter.particles"), "{err}");
    let err = replay_refused(&path, &["--set", "particles"]);
    assert!(err.contains("KEY=VALUE"), "{err}");
    let _ = std::fs::remove_file(&path);
    let _ = std::fs::remove_file(&file);
}

/// A topology script on top of the recorded adjacency; the JSON report of an identity replay;
/// `run --record --topology` keeps its script and replays bit-identically.
#[test]
fn replay_with_a_topology_script_and_a_scripted_recording() {
    let path = record("topology.mcap");
    let script = tmp("all-linked.toml");
    let all =
        "vehicles = 4\n[[window]]\nfrom = 0\nto = 1000\nmode = \"replace\"\nedges = [[0, 1], [1, 2], [2, 3], [0, 3]]\n";
    std::fs::write(&script, all).unwrap();
    let s = script.display().to_string();
    let report = tmp("topology-report.json");
    let r = report.display().to_string();
    let out = replay(&path, &["--topology", &s, "--report", &r]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains(&format!("topology {s}")), "{}", text(&out.stdout));
    let j = json_of(&report);
    assert_eq!(j["team"]["links_per_step"]["replayed"].as_f64(), Some(4.0), "{j}");
    let comm = &j["team"]["comm_bytes_per_step_paper"];
    assert!(comm["replayed"].as_f64().unwrap() > comm["recorded"].as_f64().unwrap(), "{comm}");
    // without overrides the report says bit-identical
    let out = replay(&path, &["--report", &r]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let j = json_of(&report);
    assert_eq!(j["bit_identical"], true);
    assert!(j["first_mismatch"].is_null());
    assert_eq!(j["team"]["ospa_m"]["difference"].as_f64(), Some(0.0));
    // recorded with the script: the header keeps it, the replay is bit-identical
    let scripted = tmp("scripted-run.mcap");
    let p = scripted.display().to_string();
    let out = run(&args(&["run", "--quiet", "--steps", "5", "--topology", &s, "--record", &p]));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let log = dmv_replay::read_log(&scripted).unwrap();
    assert_eq!(log.header.as_ref().unwrap().topology_text.as_deref(), Some(all));
    assert!(log.steps.iter().all(|s| s.adjacency.edges.len() == 4));
    let out = replay(&scripted, &[]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("replay: 5 steps bit-identical"), "{}", text(&out.stdout));
    for f in [&path, &script, &scripted] {
        let _ = std::fs::remove_file(f);
    }
}
