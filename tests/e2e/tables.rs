//! `dmvslam run --algorithm`, `dmvslam table1` (and its `--known-association --no-clutter`
//! setting) and `dmvslam table2` (and its `--dataset`) through the real binary: short runs,
//! every field present and finite, the algorithms' scores not all alike, and the errors of
//! algorithms that cannot run.

use crate::common::{data, run, strings as args, take_json as json, temp_path};
use serde_json::Value;
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    temp_path("tables", name)
}

fn finite(v: &Value, what: &str) -> f64 {
    let x = v.as_f64().unwrap_or_else(|| panic!("{what}: not a number: {v}"));
    assert!(x.is_finite(), "{what}: {x}");
    x
}

/// Checks a table JSON: schema, trials and seed stated, the expected rows with finite scores;
/// returns the rows' localization errors.
fn check_table(t: &Value, schema: &str, rows: &[(&str, u64)], trials: u64) -> Vec<f64> {
    assert_eq!(t["schema"], schema);
    assert_eq!(t["trials"], trials);
    assert!(t["seed"].is_u64());
    assert_eq!(t["trial_ids"].as_array().unwrap().len() as u64, trials);
    let got = t["rows"].as_array().unwrap();
    let names: Vec<(&str, u64)> =
        got.iter().map(|r| (r["cli_name"].as_str().unwrap(), r["consensus_steps"].as_u64().unwrap())).collect();
    assert_eq!(names, rows);
    got.iter()
        .map(|r| {
            let name = r["algorithm"].as_str().unwrap();
            for key in ["local_slam_ms_per_step", "fusion_ms_per_step", "ospa_m", "comm_bytes_per_step_paper"] {
                finite(&r["ours"][key], &format!("{name} ours.{key}"));
            }
            assert_eq!(r["per_trial"].as_array().unwrap().len() as u64, trials);
            finite(&r["ours"]["localization_error_m"], &format!("{name} localization"))
        })
        .collect()
}

fn distinct(xs: &[f64]) -> usize {
    let mut v: Vec<u64> = xs.iter().map(|x| x.to_bits()).collect();
    v.sort_unstable();
    v.dedup();
    v.len()
}

#[test]
fn run_algorithm_reports_each_baseline() {
    let mut errors = Vec::new();
    for algorithm in ["d-fastslam", "d-fastslam-ka", "c-ekf-slam", "c-ekf-slam-ka"] {
        let path = tmp(&format!("run-{algorithm}.json"));
        let p = path.display().to_string();
        let out = run(&args(&["run", "--quiet", "--algorithm", algorithm, "--steps", "30", "-L", "1", "--report", &p]));
        assert!(out.status.success(), "{algorithm}: {}", String::from_utf8_lossy(&out.stderr));
        let table = String::from_utf8_lossy(&out.stdout).to_string();
        let r = json(&path);
        let name = r["algorithm"].as_str().unwrap().to_string();
        assert!(table.starts_with(&format!("{name}, scenario paper-sim")), "{table}");
        assert_eq!(r["schema"], "dmvslam.report.v1");
        assert_eq!(r["steps"], 30);
        for key in ["localization_error_m", "ospa_m", "local_slam_ms_per_step", "comm_bytes_per_step_paper"] {
            finite(&r["summary"][key], &format!("{name} summary.{key}"));
        }
        let comm = r["summary"]["comm_bytes_per_step_paper"].as_f64().unwrap();
        if algorithm.starts_with("c-ekf") {
            assert_eq!(comm, 0.0, "{name}: centralised, nothing broadcast");
            // the centralised filter's time counts as local SLAM (the issue), none as fusion
            assert_eq!(r["summary"]["fusion_ms_per_step"], 0.0, "{name}");
            assert!(r["summary"]["local_slam_ms_per_step"].as_f64().unwrap() > 0.0, "{name}");
            assert!(r["notes"].as_array().unwrap().iter().any(|n| n.as_str().unwrap().contains("centralised")));
        }
        // the paper's figures for the unknown-association baselines on paper-sim (Table I)
        match algorithm {
            "d-fastslam" => assert!(table.contains("7.81"), "{table}"),
            "c-ekf-slam" => assert!(table.contains("11.39"), "{table}"),
            _ => {}
        }
        errors.push(r["summary"]["localization_error_m"].as_f64().unwrap());
    }
    assert!(distinct(&errors) > 1, "every algorithm scored alike: {errors:?}");
}

#[test]
fn run_default_algorithm_report_has_no_algorithm_field() {
    let path = tmp("run-default.json");
    let p = path.display().to_string();
    let out = run(&args(&["run", "--quiet", "--algorithm", "dmv-phd-slam", "--steps", "5", "--report", &p]));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).starts_with("DMV-PHD-SLAM, scenario paper-sim"));
    let r = json(&path);
    assert!(r.get("algorithm").is_none(), "the DMV-PHD-SLAM report is unchanged");
}

#[test]
fn run_algorithm_errors_are_clear() {
    let out = run(&args(&["run", "--quiet", "--algorithm", "c-ekf-slam", "--steps", "5", "--record", "/tmp/x.mcap"]));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--record records DMV-PHD-SLAM runs") && err.contains("C-EKF-SLAM"), "{err}");
    let out = run(&args(&["run", "--quiet", "--algorithm", "v2"]));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("d-fastslam-ka"), "the possible values are listed: {err}");
}

#[test]
fn table1_prints_and_writes_every_row() {
    let path = tmp("table1.json");
    let p = path.display().to_string();
    let out = run(&args(&["table1", "--quiet", "--trials", "1", "--steps", "25", "--seed", "5", "--json", &p]));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(text.starts_with("Table I (unknown association"), "{text}");
    assert!(text.contains("1 trial(s) (0..1) from seed 5"), "{text}");
    for needle in ["DMV-PHD-SLAM", "D-FastSLAM", "C-EKF-SLAM", "3.97", "12.08", "11.39", "1587.9"] {
        assert!(text.contains(needle), "{needle}: {text}");
    }
    assert!(text.contains("note: DMV-PHD-SLAM-V1") && text.contains("`--with-v1` adds its rows"), "{text}");
    assert!(!text.lines().any(|l| l.starts_with("DMV-PHD-SLAM-V1")), "V1 is opt-in: {text}");
    let t = json(&path);
    assert_eq!(t["kind"], "table1");
    assert_eq!(t["seed"], 5);
    assert_eq!(t["steps"], 25);
    let rows = [
        ("dmv-phd-slam", 0),
        ("dmv-phd-slam", 1),
        ("dmv-phd-slam", 2),
        ("d-fastslam", 0),
        ("d-fastslam", 1),
        ("d-fastslam", 2),
        ("c-ekf-slam", 0),
    ];
    let errors = check_table(&t, "dmvslam.table1.v1", &rows, 1);
    assert!(distinct(&errors) > 1, "{errors:?}");
    let paper = &t["rows"][0]["paper"];
    assert_eq!(paper["localization_error_m"], 3.97);
    assert!(paper["fusion_s"].is_null());
    assert!(t["clutter_intensity"].as_f64().unwrap() > 0.0);
}

/// `table1 --with-v1`: DMV-PHD-SLAM-V1's rows (L = 0, 1, 2) after DMV-PHD-SLAM's, scored, with
/// the paper's V1 figures beside them; and `run --algorithm dmv-phd-slam-v1`.
#[test]
fn table1_with_v1_adds_the_v1_rows() {
    let path = tmp("table1-v1.json");
    let p = path.display().to_string();
    let out = run(&args(&["table1", "--quiet", "--with-v1", "--steps", "3", "--json", &p]));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(text.lines().any(|l| l.starts_with("DMV-PHD-SLAM-V1")) && !text.contains("not run"), "{text}");
    let t = json(&path);
    let rows = [
        ("dmv-phd-slam", 0),
        ("dmv-phd-slam", 1),
        ("dmv-phd-slam", 2),
        ("dmv-phd-slam-v1", 0),
        ("dmv-phd-slam-v1", 1),
        ("dmv-phd-slam-v1", 2),
        ("d-fastslam", 0),
        ("d-fastslam", 1),
        ("d-fastslam", 2),
        ("c-ekf-slam", 0),
    ];
    check_table(&t, "dmvslam.table1.v1", &rows, 1);
    assert!(t["rows"][3]["paper"]["local_slam_s"].as_f64().unwrap() > 100.0, "V1's 116 s beside it");

    let report = tmp("run-v1.json");
    let rp = report.display().to_string();
    let out = run(&args(&["run", "--quiet", "--algorithm", "dmv-phd-slam-v1", "--steps", "2", "--report", &rp]));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r = json(&report);
    assert_eq!(r["algorithm"], "DMV-PHD-SLAM-V1");
    let out = run(&args(&["table1", "--quiet", "--with-v1", "--known-association", "--no-clutter", "--steps", "2"]));
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--with-v1 applies to Table I"));
}

#[test]
fn table1_known_association_no_clutter_runs_the_ka_baselines() {
    let path = tmp("table1-ka.json");
    let p = path.display().to_string();
    let out = run(&args(&["table1", "--quiet", "--known-association", "--no-clutter", "--steps", "25", "--json", &p]));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(text.starts_with("Fig. 5(b) setting"), "{text}");
    assert!(text.contains("D-FastSLAM-KA") && text.contains("C-EKF-SLAM-KA"), "{text}");
    let t = json(&path);
    assert_eq!(t["kind"], "table1-known-association");
    assert_eq!(t["clutter_intensity"], 0.0);
    let rows = [
        ("dmv-phd-slam", 0),
        ("dmv-phd-slam", 1),
        ("dmv-phd-slam", 2),
        ("d-fastslam-ka", 0),
        ("d-fastslam-ka", 1),
        ("d-fastslam-ka", 2),
        ("c-ekf-slam-ka", 0),
    ];
    let errors = check_table(&t, "dmvslam.table1.v1", &rows, 1);
    assert!(distinct(&errors) > 1, "{errors:?}");
    // one flag without the other is refused
    let out = run(&args(&["table1", "--quiet", "--known-association", "--steps", "2"]));
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--no-clutter"));
}

#[test]
fn table2_on_mrclam() {
    if data("mrclam/MRCLAM_Dataset6").is_none() {
        return;
    }
    let path = tmp("table2.json");
    let p = path.display().to_string();
    let out = run(&args(&["table2", "--quiet", "--steps", "300", "--json", &p]));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(text.starts_with("Table II (UTIAS MRCLAM)"), "{text}");
    for needle in ["DMV-PHD-SLAM", "D-FastSLAM-KA", "0.21", "284.6"] {
        assert!(text.contains(needle), "{needle}: {text}");
    }
    let t = json(&path);
    assert_eq!(t["kind"], "table2");
    assert_eq!(t["scenario"], "mrclam");
    let rows = [("dmv-phd-slam", 0), ("dmv-phd-slam", 1), ("d-fastslam-ka", 0), ("d-fastslam-ka", 1)];
    let errors = check_table(&t, "dmvslam.table2.v1", &rows, 1);
    assert!(distinct(&errors) > 1, "{errors:?}");
}

/// `table2 --dataset`: Dataset1 (no robot ground truth) replaces the scenario's folder; the
/// table says where its data came from and that it is scored on the map alone, and the JSON has
/// no localization error but a finite OSPA in every row.
#[test]
fn table2_dataset_replaces_the_folder() {
    let Some(dir) = data("mrclam/MRCLAM_Dataset1") else { return };
    let path = tmp("table2-dataset1.json");
    let p = path.display().to_string();
    let d = dir.display().to_string();
    let out = run(&args(&["table2", "--quiet", "--steps", "300", "--dataset", &d, "--json", &p]));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    for needle in ["MRCLAM_Dataset1", "scored on the map alone"] {
        assert!(text.contains(needle), "{needle}: {text}");
    }
    let t = json(&path);
    assert_eq!(t["schema"], "dmvslam.table2.v1");
    let rows = t["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    for r in rows {
        assert!(r["ours"]["localization_error_m"].is_null(), "{r}");
        finite(&r["ours"]["ospa_m"], "ospa");
    }
}

#[test]
fn ka_on_victoria_park_is_a_clear_error() {
    if data("victoria_park").is_none() {
        return;
    }
    for (algorithm, needle) in
        [("d-fastslam-ka", "unicycle model (54) only"), ("d-fastslam", "unicycle model (54) only")]
    {
        let out =
            run(&args(&["run", "--quiet", "--scenario", "victoria-park", "--algorithm", algorithm, "--steps", "5"]));
        assert!(!out.status.success(), "{algorithm}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle) && err.contains("victoria-park"), "{algorithm}: {err}");
    }
}
