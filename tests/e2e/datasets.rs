//! The real-data scenarios `mrclam` and `victoria-park` through the real binary: a short prefix
//! through `run`, and through `launch` with the same final estimates as `run`, bit for bit.
//! Each test says plainly when `../shared/data` is absent, and skips only then.

use crate::common::take_json as json;
use crate::common::*;
use dmv_fabric::estimator::load_scenario_with;
use serde_json::Value;

/// Runs `run` and `launch` on the same prefix (with `extra` options for both) and checks they
/// agree bit for bit; returns the run report.
fn run_and_launch(scenario: &str, dataset: &str, steps: usize, l: usize, tag: u64, extra: &[&str]) -> Value {
    let run_report = std::env::temp_dir().join(format!("dmvslam-e2e-data-{}-{tag}.json", std::process::id()));
    let (steps_s, l_s) = (steps.to_string(), l.to_string());
    let mut common = strings(&["--scenario", scenario, "--dataset", dataset, "--steps", &steps_s, "-L", &l_s]);
    common.extend(strings(extra));
    let mut a = strings(&["run", "--quiet", "--trials", "1", "--report", &run_report.display().to_string()]);
    a.extend(common.iter().cloned());
    let out = run(&a);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(table.contains(&format!("scenario {scenario}")), "{table}");
    let r = json(&run_report);

    let id = run_id(60 + tag);
    let mut a = strings(&["launch", "--quiet", "--run-id", &format!("{id:x}"), "--report"]);
    a.push(report_path(id).display().to_string());
    a.extend(common);
    let out = run(&a);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lr = read_report(id);
    assert!(lr.faults.is_empty(), "{:?}", lr.faults);
    assert_eq!(lr.completed_steps, steps);
    let (s, _) = load_scenario_with(scenario, Some(dataset), None, Some(steps), 0).unwrap();
    let vehicles = r["vehicles"].as_array().unwrap();
    assert_eq!(lr.agents.len(), vehicles.len());
    for (agent, v) in lr.agents.iter().zip(vehicles) {
        let pose = agent.pose.unwrap();
        for (k, p) in pose.iter().enumerate() {
            let want = v["final_pose"][k].as_f64().unwrap();
            assert_eq!(p.to_bits(), want.to_bits(), "vehicle {} pose[{k}]: launch {p} run {want}", agent.id);
        }
        let map = agent.final_map.as_ref().unwrap().extract(s.filter.extraction_threshold, s.filter.extraction);
        let want: Vec<[f64; 2]> = serde_json::from_value(v["final_map"].clone()).unwrap();
        let got: Vec<[f64; 2]> = map.iter().map(|m| [m.x, m.y]).collect();
        assert_eq!(got, want, "vehicle {} map", agent.id);
    }
    assert_clean(id);
    r
}

#[test]
fn mrclam_prefix_runs_and_launch_equals_run() {
    let Some(dir) = data("mrclam/MRCLAM_Dataset6") else { return };
    let d = dir.display().to_string();
    // enough steps for a link to come up, so maps cross the wire
    let (_, sim) = load_scenario_with("mrclam", Some(&d), None, None, 0).unwrap();
    let first = sim.steps.iter().position(|st| !st.edges.is_empty()).expect("Dataset6 has links");
    let steps = first + 10;
    let r = run_and_launch("mrclam", &d, steps, 1, 1, &[]);
    assert!(r["summary"]["localization_error_m"].as_f64().unwrap() < 1.0, "{}", r["summary"]);
    assert!(r["summary"]["ospa_m"].as_f64().is_some());
    assert!(r["summary"]["comm_bytes_per_step"].as_f64().unwrap() > 0.0);
    let notes: Vec<String> = serde_json::from_value(r["notes"].clone()).unwrap();
    assert!(notes.iter().any(|n| n.contains("MRCLAM_Dataset6")), "{notes:?}");
}

#[test]
fn mrclam_dataset1_is_scored_on_the_map_alone_through_run() {
    let Some(dir) = data("mrclam/MRCLAM_Dataset1") else { return };
    let path = std::env::temp_dir().join(format!("dmvslam-e2e-data-{}-ds1.json", std::process::id()));
    let a = strings(&[
        "run",
        "--quiet",
        "--scenario",
        "mrclam",
        "--dataset",
        &dir.display().to_string(),
        "--steps",
        "40",
        "--report",
        &path.display().to_string(),
    ]);
    let out = run(&a);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("scored on the map alone"), "{table}");
    let r = json(&path);
    assert!(r["summary"]["localization_error_m"].is_null(), "{}", r["summary"]);
    assert!(r["summary"]["ospa_m"].as_f64().is_some());
}

#[test]
fn victoria_park_prefix_runs_and_launch_equals_run() {
    let Some(dir) = data("victoria_park") else { return };
    // links are up every 40th step (1 Hz): steps 0, 40, 80 exchange maps
    let r = run_and_launch("victoria-park", &dir.display().to_string(), 100, 1, 2, &[]);
    assert!(r["summary"]["ospa_m"].is_null(), "no landmark truth: {}", r["summary"]);
    let e = r["summary"]["localization_error_m"].as_f64().unwrap();
    assert!(e.is_finite() && e < 10.0, "{e}");
    let links: Vec<usize> = serde_json::from_value(r["series"]["links"].clone()).unwrap();
    assert!(links.iter().enumerate().all(|(k, &n)| k % 40 == 0 || n == 0), "{links:?}");
}

/// Table II's baseline in processes: D-FastSLAM-KA on MRCLAM (labels from the barcodes) through
/// `launch --algorithm` equals `run --algorithm`; on Victoria Park (car model) it is refused.
#[test]
fn mrclam_d_fastslam_ka_launch_equals_run() {
    let Some(dir) = data("mrclam/MRCLAM_Dataset6") else { return };
    let d = dir.display().to_string();
    let (_, sim) = load_scenario_with("mrclam", Some(&d), None, None, 0).unwrap();
    let link = sim.steps.iter().position(|st| !st.edges.is_empty()).expect("Dataset6 has links");
    let labelled = |st: &dmv_scenarios::SimStep| st.vehicles.iter().any(|v| v.labels.iter().any(Option::is_some));
    let label = sim.steps.iter().position(labelled).expect("Dataset6 sees landmarks");
    let r = run_and_launch("mrclam", &d, link.max(label) + 10, 1, 3, &["--algorithm", "d-fastslam-ka"]);
    assert_eq!(r["algorithm"], "D-FastSLAM-KA");
    assert!(r["summary"]["comm_bytes_per_step"].as_f64().unwrap() > 0.0, "{}", r["summary"]);
    let Some(vp) = data("victoria_park") else { return };
    let out = run(&strings(&[
        "launch",
        "--scenario",
        "victoria-park",
        "--dataset",
        &vp.display().to_string(),
        "--algorithm",
        "d-fastslam",
        "--steps",
        "3",
    ]));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("D-FastSLAM implements the unicycle model (54) only"), "{err}");
}

/// C-EKF-SLAM-KA on MRCLAM through `launch` (vehicle processes sending their scans, with the
/// barcodes' labels, to the fusion centre) equals `run --algorithm c-ekf-slam-ka`.
#[test]
fn mrclam_c_ekf_slam_ka_launch_equals_run() {
    let Some(dir) = data("mrclam/MRCLAM_Dataset6") else { return };
    let d = dir.display().to_string();
    let (_, sim) = load_scenario_with("mrclam", Some(&d), None, None, 0).unwrap();
    let labelled = |st: &dmv_scenarios::SimStep| st.vehicles.iter().any(|v| v.labels.iter().any(Option::is_some));
    let label = sim.steps.iter().position(labelled).expect("Dataset6 sees landmarks");
    let r = run_and_launch("mrclam", &d, label + 10, 1, 4, &["--algorithm", "c-ekf-slam-ka"]);
    assert_eq!(r["algorithm"], "C-EKF-SLAM-KA");
    assert!(r["vehicles"].as_array().unwrap().iter().all(|v| !v["final_map"].as_array().unwrap().is_empty()));
}

#[test]
fn dataset_option_errors_are_plain() {
    let out =
        run(&strings(&["run", "--quiet", "--scenario", "mrclam", "--dataset", "/no/such/mrclam", "--steps", "2"]));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/no/such/mrclam") && err.contains("dataset.dir"), "{err}");
    let out = run(&strings(&["run", "--quiet", "--scenario", "paper-sim", "--dataset", "/tmp", "--steps", "2"]));
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("dataset scenarios"));
}
