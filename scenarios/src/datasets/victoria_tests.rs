use super::*;
use crate::datasets::victoria_team::{victoria_team, VictoriaSpec};
use crate::datasets::{real_data, temp_dir, TempDir};
use dmv_agent::FieldOfView;
use proptest::prelude::*;
use std::f64::consts::FRAC_PI_2;

fn fixture(name: &str, inputs: &str, measurements: &str, gps: &str) -> TempDir {
    let dir = temp_dir(name);
    std::fs::write(dir.join("inputs.dat"), inputs).unwrap();
    std::fs::write(dir.join("measurements.dat"), measurements).unwrap();
    std::fs::write(dir.join("gps.dat"), gps).unwrap();
    dir
}

const MEAS: &str = "0.5 10.0 1.5707963267948966 0.3\n0.5 20.0 0.0 0.2\n0.7 5.0 3.0 0.1\n";
const GPS: &str = "0.0 0 0\n0.2 1 0\n0.4 2 0\n3.0 10 0\n";

#[test]
fn scans_group_by_time_and_bearings_convert() {
    let vp = load_victoria_park(&fixture("scans", "0.0 1.0 0.0\n0.025 1.0 0.1\n", MEAS, GPS)).unwrap();
    assert_eq!(vp.inputs[1], ControlInput { t: 0.025, speed_encoder: 1.0, steering: 0.1 });
    assert_eq!(vp.scans, vec![Scan { t: 0.5, start: 0, end: 2 }, Scan { t: 0.7, start: 2, end: 3 }]);
    let first = vp.scan_detections(&vp.scans[0]);
    assert_eq!(first.len(), 2);
    // π/2 in the laser frame is straight ahead: bearing 0 relative to the heading.
    assert!(first[0].measurement().bearing.abs() < 1e-15);
    assert!((first[1].measurement().bearing + FRAC_PI_2).abs() < 1e-15, "0 in the laser frame is to the right");
    assert_eq!(first[1].raw_measurement(), Measurement::new(20.0, 0.0));
    assert_eq!(vp.scans_between(0.5, 0.7).len(), 1);
    assert_eq!(vp.scans_between(0.0, 1.0).len(), 2);
    assert!(vp.scans_between(0.8, 0.1).is_empty());
}

#[test]
fn gps_lookup_is_nearest_within_tolerance_and_none_in_gaps() {
    let vp = load_victoria_park(&fixture("gps", "0 0 0\n", MEAS, GPS)).unwrap();
    assert_eq!(vp.gps_near(0.25, GPS_TOLERANCE).map(|g| g.x), Some(1.0));
    assert_eq!(vp.gps_near(0.3, GPS_TOLERANCE).map(|g| g.x), Some(1.0), "tie → earlier fix");
    assert_eq!(vp.gps_near(0.85, GPS_TOLERANCE).map(|g| g.x), Some(2.0));
    assert!(vp.gps_near(1.5, GPS_TOLERANCE).is_none(), "inside the 2.6 s gap");
    assert_eq!(vp.gps_near(2.6, GPS_TOLERANCE).map(|g| g.x), Some(10.0));
    assert!(vp.gps_near(3.6, GPS_TOLERANCE).is_none() && vp.gps_near(-0.6, GPS_TOLERANCE).is_none());
}

#[test]
fn gps_heading_points_along_the_track() {
    let gps = "0 0 0\n0.2 0.1 0.1\n0.4 1 1\n0.6 2 2\n5 2 2\n5.2 2 2\n";
    let vp = load_victoria_park(&fixture("heading", "0 0 0\n", MEAS, gps)).unwrap();
    // From (0, 0) the first fix ≥ 1 m away is (1, 1): 45°.
    assert!((vp.gps_heading(0.0, 1.0, 2.0).unwrap() - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
    // Standing still at (2, 2) from 5 s: no heading.
    assert!(vp.gps_heading(5.0, 1.0, 2.0).is_none());
    // The 1.4 m baseline to (1, 1) needs 0.4 s; a 0.3 s span is too short for a 2 m baseline.
    assert!(vp.gps_heading(0.0, 2.0, 0.3).is_none());
    assert!(vp.gps_heading(3.0, 1.0, 2.0).is_none(), "inside a GPS gap");
}

#[test]
fn gps_outliers_are_the_fixes_most_neighbours_disagree_with() {
    // A track along x at 1 m per 0.2 s (5 m/s), one fix 100 m off at t = 1.0 s; a lone fix
    // 20 s later has no neighbours and stays.
    let mut gps: String = (0..11).map(|i| format!("{:.1} {}.0 0\n", 0.2 * f64::from(i), i)).collect();
    gps = gps.replace("1.0 5.0 0\n", "1.0 5.0 100\n");
    gps.push_str("22.0 500 0\n");
    let vp = load_victoria_park(&fixture("outlier", "0 0 0\n", MEAS, &gps)).unwrap();
    assert_eq!(vp.gps_outliers(), vec![5], "only the jump; its neighbours agree with each other");
    let (clean, removed) = vp.without_gps_outliers();
    assert_eq!(removed.iter().map(|g| (g.t, g.y)).collect::<Vec<_>>(), vec![(1.0, 100.0)]);
    assert_eq!(clean.gps.len(), vp.gps.len() - 1);
    assert!(clean.gps_outliers().is_empty());
    assert_eq!((clean.inputs.len(), clean.detections.len()), (vp.inputs.len(), vp.detections.len()));
    // Two fixes that disagree with each other and have no other neighbour: each has more
    // disagreements than agreements (1 against 0), so neither is trusted.
    let vp = load_victoria_park(&fixture("outlier2", "0 0 0\n", MEAS, "0 0 0\n0.2 100 0\n")).unwrap();
    assert_eq!(vp.gps_outliers(), vec![0, 1]);
}

#[test]
fn malformed_files_name_file_line_and_column() {
    let ok_in = "0.0 1 0\n";
    let e = load_victoria_park(&fixture("vbad1", "0.0 1 0\n0.025 x 0\n", MEAS, GPS)).unwrap_err();
    assert!(matches!(e, DatasetError::NotANumber { line: 2, column: 2, .. }), "{e:?}");
    assert!(e.to_string().contains("inputs.dat:2"), "{e}");
    let e = load_victoria_park(&fixture("vbad2", ok_in, "0.5 10 1.0\n", GPS)).unwrap_err();
    assert!(matches!(e, DatasetError::ColumnCount { line: 1, expected: 4, found: 3, .. }), "{e:?}");
    assert!(e.to_string().contains("measurements.dat:1"), "{e}");
    let e = load_victoria_park(&fixture("vbad3", ok_in, MEAS, "0 0 0\n1 0 0\n0.5 0 0\n")).unwrap_err();
    assert!(matches!(e, DatasetError::TimeBackwards { line: 3, .. }) && e.to_string().contains("gps.dat:3"), "{e}");
    let e = load_victoria_park(&fixture("vbad4", ok_in, "0.5 NaN 1.0 0.1\n", GPS)).unwrap_err();
    assert!(matches!(e, DatasetError::NonFinite { line: 1, column: 2, .. }), "{e:?}");
    let e = load_victoria_park(&fixture("vbad5", ok_in, "0.5 10 4.0 0.1\n", GPS)).unwrap_err();
    assert!(matches!(e, DatasetError::InvalidValue { line: 1, column: 3, .. }), "{e:?}");
    let e = load_victoria_park(&fixture("vbad6", "# none\n", MEAS, GPS)).unwrap_err();
    assert!(matches!(e, DatasetError::Empty { .. }), "{e:?}");
    let e = load_victoria_park(Path::new("/nonexistent/victoria")).unwrap_err();
    assert!(matches!(e, DatasetError::Io { .. }) && e.to_string().contains("inputs.dat"), "{e}");
}

/// 40 inputs at 1 Hz; GPS along x at every second except a gap at 10..=19 s.
fn line_park() -> VictoriaPark {
    let inputs: String = (0..40).map(|i| format!("{i}.0 1 0\n")).collect();
    let gps: String = (0..40).filter(|i| !(10..20).contains(i)).map(|i| format!("{i}.0 {}.0 0\n", i * 10)).collect();
    load_victoria_park(&fixture("line", &inputs, MEAS, &gps)).unwrap()
}

#[test]
fn spread_cut_maximises_the_smallest_start_distance() {
    let vp = line_park();
    // Two windows of 10: starts at x = 10·i; the widest spread is 0 and 30 (start ≤ 30).
    let cut = vp.spread_cut(2, 10, 1).unwrap();
    assert_eq!(cut.iter().map(|v| v.start_index).collect::<Vec<_>>(), vec![0, 30]);
    assert_eq!((cut[1].t_start, cut[1].t_end, cut[1].start_gps.x), (30.0, 39.0, 300.0));
    assert_eq!(vp.vehicle_inputs(&cut[0]).len(), 10);
    // Three windows of 10: starts 0, >=20 (the gap excludes 10..19), >= start+10, <= 30.
    let cut = vp.spread_cut(3, 10, 1).unwrap();
    let starts: Vec<usize> = cut.iter().map(|v| v.start_index).collect();
    assert_eq!(starts, vec![0, 20, 30]);
    // Windows are disjoint and in time order.
    assert!(cut.windows(2).all(|w| w[0].start_index + w[0].len <= w[1].start_index));
    // Four windows of 10 fit exactly only as 0, 10, 20, 30, but 10 has no GPS fix.
    assert_eq!(vp.spread_cut(4, 10, 1), Err(CutError::NoGpsStarts { count: 4, len: 10 }));
    assert_eq!(vp.spread_cut(5, 10, 1), Err(CutError::DoesNotFit { count: 5, len: 10, available: 40 }));
    assert_eq!(vp.spread_cut(2, 10, 0), Err(CutError::Zero));
    // The grid restricts the starts to multiples of it.
    let cut = vp.spread_cut(2, 10, 4).unwrap();
    assert_eq!(cut.iter().map(|v| v.start_index).collect::<Vec<_>>(), vec![0, 28]);
}

/// The GPS of the synthetic park below, hand-written: out at 5 m/s along x for 50 s, then
/// back at 5 m/s.
fn x_at(t: f64) -> f64 {
    if t <= 50.0 {
        5.0 * t
    } else {
        250.0 - 5.0 * (t - 50.0)
    }
}

/// Links (the 350 m rule, here with a smaller range on a synthetic park): up only
/// on every `exchange_every`-th step, between the vehicles whose GPS positions at the end of
/// the step are at most `comm_range` apart, the bound included. 100 inputs at 1 Hz, GPS at
/// every second; two windows of 20 start at inputs 0 and 40 (the cut's widest spread on the
/// 40-input grid), so at step k vehicle 0 is at x(k + 1) and vehicle 1 at x(41 + k), 200 m
/// apart up to k = 9 and 290 − 10 k m after: 150 m (the range) exactly at k = 14.
#[test]
fn links_join_vehicles_within_comm_range_on_exchange_steps_only() {
    let inputs: String = (0..100).map(|i| format!("{i}.0 5 0\n")).collect();
    let gps: String = (0..100).map(|i| format!("{i}.0 {} 0\n", x_at(f64::from(i)))).collect();
    let vp = load_victoria_park(&fixture("links", &inputs, MEAS, &gps)).unwrap();
    let fov = FieldOfView { min_range: 0.0, max_range: 75.0, min_bearing: 0.0, max_bearing: std::f64::consts::PI };
    let spec = |comm_range: f64| VictoriaSpec {
        vehicles: 2,
        inputs_per_vehicle: 20,
        exchange_every: 2,
        comm_range,
        initial_headings: Some(vec![0.0, 0.0]),
        fov,
        steps: None,
    };
    let team = victoria_team(&vp, &spec(150.0)).unwrap();
    assert_eq!(team.run.initial_poses.iter().map(|p| p.x).collect::<Vec<_>>(), vec![0.0, 200.0]);
    let linked: Vec<usize> = team.run.steps.iter().filter(|s| !s.edges.is_empty()).map(|s| s.t).collect();
    assert_eq!(linked, vec![14, 16, 18]);
    for s in &team.run.steps {
        let apart = x_at(41.0 + s.t as f64) - x_at(1.0 + s.t as f64);
        let expected = if s.t % 2 == 0 && apart <= 150.0 { vec![(0, 1)] } else { vec![] };
        assert_eq!(s.edges, expected, "step {} ({apart} m apart)", s.t);
    }
    // every exchange step with a range wider than the park, none with a range of 0
    let wide = victoria_team(&vp, &spec(1e6)).unwrap();
    assert!(wide.run.steps.iter().all(|s| s.edges.is_empty() == (s.t % 2 == 1)));
    let none = victoria_team(&vp, &spec(0.0)).unwrap();
    assert!(none.run.steps.iter().all(|s| s.edges.is_empty()));
}

#[test]
fn real_victoria_park_facts_and_cut() {
    let Some(dir) = real_data("victoria_park") else { return };
    let vp = load_victoria_park(&dir).unwrap();
    assert_eq!(vp.inputs.len(), 61_945);
    assert_eq!(vp.detections.len(), 52_974);
    assert_eq!(vp.scans.len(), 7_230);
    assert_eq!(vp.gps.len(), 4_466);
    assert!(vp.scans.iter().all(|s| s.end > s.start && vp.scan_detections(s).iter().all(|d| d.t == s.t)));
    let gaps = vp.gps.windows(2).filter(|w| w[1].t - w[0].t > 5.0).count();
    assert_eq!(gaps, 41, "README: 41 GPS gaps longer than 5 s");
    let outliers: Vec<f64> = vp.gps_outliers().iter().map(|&i| vp.gps[i].t).collect();
    assert_eq!(outliers, vec![1223.284], "the one fix 141 m off the track");
    let (r_min, r_max) = vp.detections.iter().fold((f64::MAX, f64::MIN), |(a, b), d| (a.min(d.range), b.max(d.range)));
    assert!(r_min > 1.4 && r_max < 76.0, "{r_min} {r_max}");
    let span = vp.inputs[vp.inputs.len() - 1].t - vp.inputs[0].t;
    let rate = (vp.inputs.len() - 1) as f64 / span;
    assert!((rate - 40.0).abs() < 0.01, "{rate}");
    eprintln!(
        "Victoria Park: inputs {:.3}..{:.3} s ({rate:.2} Hz); {} scans ({:.2} Hz); GPS {} fixes, {gaps} gaps > 5 s",
        vp.inputs[0].t,
        vp.inputs[vp.inputs.len() - 1].t,
        vp.scans.len(),
        vp.scans.len() as f64 / span,
        vp.gps.len()
    );

    let cut = vp.paper_cut().unwrap();
    assert_eq!(cut.len(), 4);
    assert!(cut.iter().all(|v| v.len == 13_000 && vp.vehicle_inputs(v).len() == 13_000));
    assert!(cut.windows(2).all(|w| w[0].start_index + w[0].len <= w[1].start_index), "disjoint");
    assert!(cut[3].start_index + 13_000 <= vp.inputs.len());
    let mut min_d = f64::INFINITY;
    for (i, a) in cut.iter().enumerate() {
        for b in &cut[i + 1..] {
            min_d = min_d.min((a.start_gps.x - b.start_gps.x).hypot(a.start_gps.y - b.start_gps.y));
        }
        eprintln!(
            "vehicle {}: inputs [{}, {}) t [{:.3}, {:.3}) s, start GPS ({:.3}, {:.3}) at {:.3} s, {} scans",
            a.vehicle,
            a.start_index,
            a.start_index + a.len,
            a.t_start,
            a.t_end,
            a.start_gps.x,
            a.start_gps.y,
            a.start_gps.t,
            vp.vehicle_scans(a).len()
        );
    }
    eprintln!("smallest distance between start points: {min_d:.2} m");
    for v in &cut {
        eprintln!("vehicle {} GPS start heading: {:?} rad", v.vehicle, vp.gps_heading(v.t_start, 2.0, 10.0));
    }
    // A sequential cut (0, 13 000, 26 000, 39 000) spreads less than the chosen one.
    let seq: Vec<GpsFix> = (0..4).filter_map(|k| vp.gps_near(vp.inputs[k * 13_000].t, CUT_GPS_TOLERANCE)).collect();
    if seq.len() == 4 {
        let mut seq_min = f64::INFINITY;
        for i in 0..4 {
            for j in i + 1..4 {
                seq_min = seq_min.min((seq[i].x - seq[j].x).hypot(seq[i].y - seq[j].y));
            }
        }
        assert!(min_d >= seq_min, "{min_d} < sequential {seq_min}");
    }
    assert!(min_d > 100.0, "start points spread over the park, got {min_d} m");
}

#[test]
fn vehicle_model_runs_over_a_real_window() {
    let Some(dir) = real_data("victoria_park") else { return };
    let vp = load_victoria_park(&dir).unwrap();
    let model = dmv_agent::ackermann::AckermannModel::victoria_park(0.025);
    let mut pose = dmv_agent::Pose::default();
    for u in &vp.inputs {
        assert!(model.axle_speed(u.speed_encoder, u.steering).is_some(), "{u:?}");
        pose = model.propagate(&pose, u.speed_encoder, u.steering, [0.0; 3]);
    }
    assert!(pose.x.is_finite() && pose.y.is_finite() && pose.theta.is_finite());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Any file content either loads or is a located error; cutting and lookups never panic.
    #[test]
    fn loader_never_panics_on_arbitrary_files(
        inputs in "([0-9.\\- \t#e]{0,16}\n?){0,8}",
        meas in "([0-9.\\- \t#]{0,16}\n?){0,8}",
    ) {
        let dir = fixture("vfuzz", &inputs, &meas, GPS);
        if let Ok(vp) = load_victoria_park(&dir) {
            let _ = vp.spread_cut(2, 1, 1);
            let _ = vp.gps_heading(0.1, 0.5, 1.0);
            prop_assert!(vp.scans.iter().all(|s| vp.scan_detections(s).len() == s.end - s.start));
        }
    }
}
