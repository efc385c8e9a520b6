//! Scenario parsing: the valid format, the filter-default rule, and one malformed file per
//! error kind (each message must name the file, the line and the field).

use crate::scenario::{load, parse, ScenarioError};
use dmv_agent::FilterConfig;
use std::f64::consts::PI;

const BASE: &str = r#"name = "t"
seed = 3
dt = 1.0
steps = 50
comm_range = 100.0
area = { x = [0.0, 200.0], y = [0.0, 100.0] }
landmarks = [[10.0, 20.0], [150, 50]]
odometry = { sigma_speed = 0.1, sigma_turn = 0.01 }
sensor = { sigma_range = 0.5, sigma_bearing = { deg = 1 }, detection_probability = 0.9, clutter_intensity = 0.001 }
fov = { min_range = 0.0, max_range = 80.0, min_bearing = { deg = -60 }, max_bearing = { deg = 60 } }

[[vehicles]]
initial_pose = { x = 10.0, y = 10.0, theta = 0.0 }
controls = [{ steps = 30, speed = 1.0 }, { steps = 20, speed = 1.0, turn_rate = 0.05 }]

[[vehicles]]
id = 1
initial_pose = { x = 190.0, y = 90.0, theta = { deg = 180 } }
waypoints = [[100.0, 50.0], [20.0, 80.0]]
speed = 2.0

[filter]
particles = 10
"#;

/// BASE with line `n` (1-based) replaced.
fn with_line(n: usize, new: &str) -> String {
    BASE.lines().enumerate().map(|(i, l)| if i + 1 == n { new } else { l }).collect::<Vec<_>>().join("\n")
}

/// Parses `text` as `bad.toml`, expecting an error at `line` about `field`.
fn expect_err(text: &str, line: usize, field: &str) -> ScenarioError {
    let e = parse(text, "bad.toml").expect_err("malformed scenario must not parse");
    let msg = e.to_string();
    eprintln!("{msg}");
    assert!(msg.contains(&format!("bad.toml:{line}:")), "wrong file/line in: {msg}");
    assert!(msg.contains(field), "field `{field}` missing in: {msg}");
    assert_eq!(e.line(), Some(line), "{msg}");
    e
}

#[test]
fn base_parses_with_expanded_controls() {
    let s = parse(BASE, "ok.toml").unwrap();
    assert_eq!(s.name, "t");
    assert_eq!(s.origin, "ok.toml");
    assert_eq!(s.source, BASE);
    assert_eq!((s.seed, s.steps, s.dt, s.comm_range), (3, 50, 1.0, 100.0));
    assert_eq!(s.landmarks.len(), 2);
    assert_eq!(s.landmarks[1].x, 150.0);
    assert_eq!(s.vehicles.len(), 2);
    assert!(s.vehicles.iter().all(|v| v.controls.len() == 50));
    assert_eq!(s.vehicles[0].controls[29].turn_rate, 0.0);
    assert_eq!(s.vehicles[0].controls[30].turn_rate, 0.05);
    assert!((s.vehicles[1].initial_pose.theta.abs() - PI).abs() < 1e-12);
    assert!((s.world.sensor.sigma_bearing - 1f64.to_radians()).abs() < 1e-15);
    assert!((s.world.fov.max_bearing - PI / 3.0).abs() < 1e-12);
    // waypoints: bounded turn rate, positive speed until the last waypoint is reached
    assert!(s.vehicles[1].controls.iter().all(|c| c.turn_rate.abs() <= 0.1 + 1e-12 && c.speed <= 2.0));
    assert!(s.vehicles[1].controls[0].speed > 0.0);
}

#[test]
fn filter_defaults_come_from_the_world_and_keys_override_one_by_one() {
    let s = parse(BASE, "ok.toml").unwrap();
    let f = &s.filter;
    assert_eq!(f.particles, 10);
    assert_eq!(f.motion, s.world.motion);
    assert_eq!(f.sensor, s.world.sensor);
    assert_eq!(f.fov, s.world.fov);
    assert_eq!(f.detection_probability, 0.9);
    assert_eq!(f.clutter_intensity, 0.001);
    assert!((f.delta - 2.0 / 20_000.0).abs() < 1e-18);
    // everything else: FilterConfig::default()
    let d = FilterConfig::default();
    assert_eq!((f.fusion_gate, f.reducer, f.likelihood), (d.fusion_gate, d.reducer, d.likelihood));
    // override a single nested key: the rest of the table still comes from the world
    let text = format!("{BASE}\n[filter.sensor]\nsigma_range = 2.5\n");
    let s = parse(&text, "ok.toml").unwrap();
    assert_eq!(s.filter.sensor.sigma_range, 2.5);
    assert_eq!(s.filter.sensor.sigma_bearing, s.world.sensor.sigma_bearing);
    // no [filter] at all
    let s = parse(&with_line(23, ""), "ok.toml").unwrap();
    assert_eq!(s.filter.particles, d.particles);
}

#[test]
fn paper_sim_filter_is_the_default_filter_but_delta_and_the_broadcast() {
    let s = load("paper-sim").unwrap();
    assert_eq!(s.origin, "embedded:paper-sim");
    assert_eq!(crate::embedded_names(), &["paper-sim", "mrclam", "victoria-park", "shared-loop"]);
    let d = FilterConfig::default();
    let f = &s.filter;
    assert_eq!((f.particles, f.fusion_gate, f.reducer), (100, 5.0, d.reducer));
    assert_eq!((f.detection_probability, f.clutter_intensity), (0.98, 0.0075));
    assert_eq!(f.motion, d.motion);
    assert!((f.sensor.sigma_bearing - d.sensor.sigma_bearing).abs() < 1e-15);
    assert!(
        (f.fov.min_bearing - d.fov.min_bearing).abs() < 1e-15 && (f.fov.max_bearing - d.fov.max_bearing).abs() < 1e-15
    );
    // the settings of the file's [filter]: the density of undetected landmarks, 3.7 % of
    // the map's 85 / 900² (the derivation is in the file), the broadcast frame variance
    // (not in the paper) and the broadcast estimate (their measurements are in the file)
    assert!((d.delta - 85.0 / (900.0 * 900.0)).abs() < 1e-18);
    assert_eq!(f.delta, 3.8e-6);
    assert_eq!((f.broadcast_frame_variance, d.broadcast_frame_variance), (4.0, 0.0));
    // and the MAP map as the broadcast estimate (the pose and the own map stay EAP)
    assert_eq!((f.broadcast_estimate, d.broadcast_estimate), (Some(dmv_agent::EstimateKind::Map), None));
    assert_eq!(f.estimate, d.estimate);
    // Remark 1's Laplacian rule with ε per step (why: the file); shared-loop the same
    assert_eq!(s.consensus_weights, dmv_agent::WeightRule::LaplacianPerStep(0.0625));
    assert_eq!(load("shared-loop").unwrap().consensus_weights, dmv_agent::WeightRule::LaplacianPerStep(0.0625));
}

#[test]
fn landmarks_from_count_and_seed_are_reproducible_and_inside() {
    let text = with_line(7, "landmarks = { count = 500, seed = 11 }");
    let a = parse(&text, "ok.toml").unwrap();
    let b = parse(&text, "ok.toml").unwrap();
    assert_eq!(a.landmarks, b.landmarks);
    assert_eq!(a.landmarks.len(), 500);
    assert!(a.landmarks.iter().all(|p| a.area.contains(p)));
    // uniform: mean near the centre (σ of the mean ≈ 200/√12/√500 ≈ 2.6 m in x)
    let mx = a.landmarks.iter().map(|p| p.x).sum::<f64>() / 500.0;
    assert!((mx - 100.0).abs() < 13.0, "mean x {mx}");
    let c = parse(&with_line(7, "landmarks = { count = 500, seed = 12 }"), "ok.toml").unwrap();
    assert_ne!(a.landmarks, c.landmarks);
}

#[test]
fn syntax_error_names_line_and_key() {
    let e = expect_err(&with_line(3, "dt = = 1.0"), 3, "dt");
    assert!(matches!(e, ScenarioError::Syntax { .. }));
}

#[test]
fn type_errors_name_the_field() {
    let e = expect_err(&with_line(4, "steps = \"many\""), 4, "steps");
    assert!(matches!(e, ScenarioError::Field { .. }));
    expect_err(&with_line(14, "controls = [{ steps = 50, speed = \"fast\" }]"), 14, "vehicles[0].controls[0].speed");
    expect_err(
        &with_line(18, "initial_pose = { x = 190.0, y = 90.0, theta = { grad = 5 } }"),
        18,
        "vehicles[1].initial_pose.theta",
    );
}

#[test]
fn unknown_and_missing_fields() {
    expect_err(&with_line(17, "colour = 1"), 17, "colour");
    let e = expect_err(&with_line(3, ""), 1, "field `dt`");
    assert!(e.to_string().contains("missing"));
    let text = with_line(20, "speed = 2.0\n[vehicles.initial_pose]\nx = 1.0\ntheta = 0.0")
        .replace("initial_pose = { x = 190.0, y = 90.0, theta = { deg = 180 } }", "");
    expect_err(&text, 21, "vehicles[1].initial_pose.y");
    expect_err(&with_line(13, "initial_pose = { y = 10.0, theta = 0.0 }"), 13, "vehicles[0].initial_pose.x");
}

#[test]
fn negative_sigma() {
    expect_err(&with_line(8, "odometry = { sigma_speed = -0.1, sigma_turn = 0.01 }"), 8, "odometry.sigma_speed");
}

#[test]
fn empty_vehicle_list() {
    let text: String = BASE.lines().take(11).collect::<Vec<_>>().join("\n");
    expect_err(&text, 1, "vehicles");
}

#[test]
fn control_sequence_too_short() {
    let e = expect_err(&with_line(14, "controls = [{ steps = 30, speed = 1.0 }]"), 14, "vehicles[0].controls");
    assert!(e.to_string().contains("30") && e.to_string().contains("50"));
    // repeat makes it long enough
    let text = with_line(14, "controls = [{ steps = 10, speed = 1.0 }]\nrepeat = 5");
    assert_eq!(parse(&text, "ok.toml").unwrap().vehicles[0].controls.len(), 50);
    expect_err(&with_line(14, "controls = [{ steps = 0, speed = 1.0 }]"), 14, "vehicles[0].controls[0].steps");
}

#[test]
fn fov_min_above_max() {
    let l = "fov = { min_range = 0.0, max_range = 80.0, min_bearing = { deg = 60 }, max_bearing = { deg = -60 } }";
    expect_err(&with_line(10, l), 10, "fov.min_bearing");
    let l = "fov = { min_range = 90.0, max_range = 80.0, min_bearing = -1, max_bearing = 1 }";
    expect_err(&with_line(10, l), 10, "fov.max_range");
}

#[test]
fn landmark_outside_the_area() {
    let e = expect_err(&with_line(7, "landmarks = [[10.0, 20.0], [250.0, 50.0]]"), 7, "landmarks[1]");
    assert!(e.to_string().contains("outside"));
    expect_err(&with_line(7, "landmarks = { count = 5 }"), 7, "landmarks.seed");
    expect_err(&with_line(7, "landmarks = [[1.0]]"), 7, "landmarks[0]");
}

#[test]
fn filter_validation_points_at_the_key() {
    let e = expect_err(&format!("{BASE}detection_probability = 1.5\n"), 24, "filter.detection_probability");
    assert!(matches!(e, ScenarioError::Filter { .. }));
    assert!(e.to_string().contains("1.5"));
    // a value inherited from the world is blamed on the world key that set it
    let l = "sensor = { sigma_range = 0.0, sigma_bearing = { deg = 1 }, detection_probability = 0.9, clutter_intensity = 0.001 }";
    expect_err(&with_line(9, l), 9, "filter.sensor.sigma_range");
    // type error and unknown key inside [filter]
    expect_err(&with_line(23, "particles = \"ten\""), 23, "filter.particles");
    expect_err(&with_line(23, "partikles = 10"), 23, "partikles");
    expect_err(&format!("{BASE}[filter.motion]\ndt = 2.0\n"), 25, "filter.motion.dt");
    // V1's grid shape
    expect_err(&format!("{BASE}[filter.v1_grid]\nbeta = 0.0\n"), 25, "filter.v1_grid.beta");
    let s = parse(&format!("{BASE}[filter.v1_grid]\nbeta = 7.2\n"), "ok.toml").unwrap();
    assert_eq!((s.filter.v1_grid.bin, s.filter.v1_grid.beta), (5.0, 7.2));
}

#[test]
fn vehicle_plan_errors() {
    expect_err(&with_line(17, "id = 5"), 17, "vehicles[1].id");
    expect_err(&with_line(19, "waypoints = [[100.0, 50.0], [20.0, 180.0]]"), 19, "vehicles[1].waypoints[1]");
    expect_err(&with_line(20, "speed = -2.0"), 20, "vehicles[1].speed");
    expect_err(&with_line(20, ""), 19, "vehicles[1].waypoints");
    expect_err(&with_line(13, "initial_pose = { x = 500.0, y = 10.0, theta = 0.0 }"), 13, "vehicles[0].initial_pose");
    let both = with_line(20, "speed = 2.0\ncontrols = [{ steps = 50 }]");
    expect_err(&both, 19, "vehicles[1].waypoints");
}

#[test]
fn consensus_weights_rule_and_its_errors() {
    assert_eq!(parse(BASE, "ok.toml").unwrap().consensus_weights, dmv_agent::WeightRule::Metropolis);
    let lap = with_line(5, "comm_range = 100.0\nconsensus_weights = { laplacian = 0.25 }");
    assert_eq!(parse(&lap, "ok.toml").unwrap().consensus_weights, dmv_agent::WeightRule::Laplacian(0.25));
    let metro = with_line(5, "comm_range = 100.0\nconsensus_weights = \"metropolis\"");
    assert_eq!(parse(&metro, "ok.toml").unwrap().consensus_weights, dmv_agent::WeightRule::Metropolis);
    // two vehicles: a vehicle has at most one neighbour, so ε must stay below 1
    let e = expect_err(
        &with_line(5, "comm_range = 100.0\nconsensus_weights = { laplacian = 1.0 }"),
        6,
        "consensus_weights",
    );
    assert!(e.to_string().contains("below 1 / (vehicles - 1) = 1 / 1"), "{e}");
    expect_err(&with_line(5, "comm_range = 100.0\nconsensus_weights = { laplacian = -0.1 }"), 6, "consensus_weights");
    expect_err(&with_line(5, "comm_range = 100.0\nconsensus_weights = \"uniform\""), 6, "consensus_weights");
}

#[test]
fn scalar_range_errors() {
    expect_err(&with_line(3, "dt = 0.0"), 3, "dt");
    expect_err(&with_line(4, "steps = 0"), 4, "steps");
    expect_err(&with_line(6, "area = { x = [200.0, 0.0], y = [0.0, 100.0] }"), 6, "area.x");
    expect_err(&with_line(9, "sensor = { sigma_range = 0.5, sigma_bearing = 0.01, detection_probability = 2.0, clutter_intensity = 0.001 }"), 9, "sensor.detection_probability");
}

#[test]
fn missing_file_names_the_path() {
    let e = load("/nonexistent/dir/scenario.toml").unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, ScenarioError::Io { .. }));
    assert!(msg.contains("/nonexistent/dir/scenario.toml") && msg.contains("paper-sim"), "{msg}");
}

#[test]
fn loads_files_and_names_them_after_the_stem() {
    let dir = std::env::temp_dir().join(format!("dmv-scen-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("my-world.toml");
    std::fs::write(&path, with_line(1, "")).unwrap();
    let s = load(path.to_str().unwrap()).unwrap();
    assert_eq!(s.name, "my-world");
    std::fs::write(&path, with_line(4, "steps = -3")).unwrap();
    let msg = load(path.to_str().unwrap()).unwrap_err().to_string();
    assert!(msg.contains("my-world.toml:4:") && msg.contains("steps"), "{msg}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Extracts the ```toml block of a module's doc comment.
pub(crate) fn doc_example(source: &str) -> String {
    let lines: Vec<&str> =
        source.lines().map(|l| l.strip_prefix("//!").map_or(l, |r| r.strip_prefix(' ').unwrap_or(r))).collect();
    let start = lines.iter().position(|l| *l == "```toml").expect("doc has a toml example") + 1;
    let end = start + lines[start..].iter().position(|l| *l == "```").unwrap();
    lines[start..end].join("\n")
}

#[test]
fn the_documented_format_example_parses() {
    let text = doc_example(include_str!("scenario.rs"));
    let s = parse(&text, "doc-example.toml").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((s.vehicles.len(), s.steps), (2, 600));
    assert_eq!(s.filter.particles, 100);
}

#[test]
fn resource_bounds() {
    expect_err(&with_line(4, "steps = 100000000000"), 4, "steps");
    let l =
        "sensor = { sigma_range = 0.5, sigma_bearing = 0.01, detection_probability = 0.9, clutter_intensity = 1e6 }";
    expect_err(&with_line(9, l), 9, "sensor.clutter_intensity");
}
