//! Every chart is rendered (PNG and SVG) and its axis ranges hold all the data without being
//! much wider than it.

use crate::common;

use dmv_replay::*;
use std::collections::BTreeMap;

fn extent(vals: &[f64]) -> (f64, f64) {
    vals.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)))
}

/// `range` holds every value and is at most 12 % wider than the data's span (10 % padding).
fn check_axis(name: &str, axis: &str, range: (f64, f64), vals: &[f64], from_zero: bool) {
    assert!(!vals.is_empty(), "{name}: no data on {axis}");
    let (mut lo, mut hi) = extent(vals);
    for &v in vals {
        assert!(range.0 <= v && v <= range.1, "{name} {axis}: {v} outside {range:?}");
    }
    if from_zero {
        lo = lo.min(0.0);
        hi = hi.max(0.0);
        assert!(range.0 <= 0.0, "{name} {axis}: starts at {} above 0", range.0);
    }
    let span = (hi - lo).max(1e-9);
    assert!(range.1 - range.0 <= 1.12 * span + 1.0 + 1e-9, "{name} {axis}: {range:?} too wide for data [{lo}, {hi}]");
}

#[test]
fn every_plot_is_rendered_with_ranges_that_fit_the_data() {
    let dir = tempfile::tempdir().unwrap();
    // DMV_REPLAY_PLOT_DIR keeps the plots for a look.
    let out = std::env::var_os("DMV_REPLAY_PLOT_DIR").map_or_else(|| dir.path().join("plots"), Into::into);
    let log = common::run_log(4, 12, 20, 1);
    let infos = render_all(&log, &out).unwrap();
    let by_name: BTreeMap<&str, &PlotInfo> = infos.iter().map(|i| (i.name.as_str(), i)).collect();
    let names: Vec<&str> = by_name.keys().copied().collect();
    assert_eq!(names, ["comm_bytes", "computation", "links", "ospa", "position_error", "trajectories"]);
    for info in &infos {
        let png = std::fs::read(&info.png).unwrap();
        assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"), "{}", info.png.display());
        assert!(png.len() > 5_000, "{}: {} bytes", info.png.display(), png.len());
        let svg = std::fs::read_to_string(&info.svg).unwrap();
        assert!(svg.contains("<svg") && svg.contains("<text"), "{}", info.svg.display());
        assert!(info.points > 0);
    }
    let dt = 0.5;
    let times: Vec<f64> = log.steps.iter().map(|s| s.t as f64 * dt).collect();

    // Trajectories and maps.
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    for s in &log.steps {
        for p in s.truth.iter().flat_map(|t| &t.poses).chain(s.estimates.iter().map(|e| &e.pose)) {
            xs.push(p.x);
            ys.push(p.y);
        }
    }
    for l in &log.truth_map.as_ref().unwrap().landmarks {
        xs.push(l.x);
        ys.push(l.y);
    }
    for e in &log.steps.last().unwrap().estimates {
        for c in e.components.iter().filter(|c| c.w > plots::LANDMARK_WEIGHT) {
            xs.push(c.mx);
            ys.push(c.my);
        }
    }
    let tr = by_name["trajectories"];
    check_axis("trajectories", "x", tr.x_range, &xs, false);
    check_axis("trajectories", "y", tr.y_range, &ys, false);

    // Time series.
    let metric =
        |f: fn(&Metrics) -> f64| -> Vec<f64> { log.steps.iter().flat_map(|s| s.metrics.iter().map(f)).collect() };
    for (name, vals) in [("position_error", metric(|m| m.position_error)), ("ospa", metric(|m| m.ospa))] {
        let info = by_name[name];
        check_axis(name, "x", info.x_range, &times, false);
        check_axis(name, "y", info.y_range, &vals, true);
        assert_eq!(info.points, log.steps.len() * 4);
    }
    let links: Vec<f64> = log.steps.iter().map(|s| s.adjacency.edges.len() as f64).collect();
    assert_eq!(by_name["links"].points, 2 * log.steps.len() - 1, "a staircase");
    check_axis("links", "x", by_name["links"].x_range, &times, false);
    check_axis("links", "y", by_name["links"].y_range, &links, true);
    assert_eq!(extent(&links), (0.0, 3.0));

    // Bars: per-vehicle means.
    let mean = |v: usize, f: fn(&Metrics) -> f64| -> f64 {
        let vals: Vec<f64> =
            log.steps.iter().flat_map(|s| s.metrics.iter().filter(|m| m.vehicle == v).map(f)).collect();
        vals.iter().sum::<f64>() / vals.len() as f64
    };
    let bytes: Vec<f64> = (0..4).map(|v| mean(v, |m| m.bytes_sent as f64)).collect();
    let compute: Vec<f64> = (0..4).map(|v| mean(v, |m| m.local_ms) + mean(v, |m| m.fusion_ms)).collect();
    let bar_x = [-0.35, 3.35];
    check_axis("comm_bytes", "x", by_name["comm_bytes"].x_range, &bar_x, false);
    check_axis("comm_bytes", "y", by_name["comm_bytes"].y_range, &bytes, true);
    check_axis("computation", "y", by_name["computation"].y_range, &compute, true);
    assert_eq!(by_name["computation"].points, 8, "local and fusion segment per vehicle");
}

#[test]
fn logs_without_data_render_what_they_have_and_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    assert_eq!(render_all(&RunLog::default(), dir.path()).unwrap(), vec![]);
    let mut log = common::run_log(2, 3, 4, 1);
    log.truth_map = None;
    for s in &mut log.steps {
        s.truth = None;
        s.metrics.clear();
    }
    let infos = render_all(&log, &dir.path().join("sub/dir")).unwrap();
    let names: Vec<&str> = infos.iter().map(|i| i.name.as_str()).collect();
    assert_eq!(names, ["trajectories", "links"]);
    // A single step: zero-span data still gets a usable range.
    let one = common::run_log(1, 1, 2, 1);
    for info in render_all(&one, dir.path()).unwrap() {
        assert!(info.x_range.0 < info.x_range.1 && info.y_range.0 < info.y_range.1, "{info:?}");
    }
}
