use super::*;
use crate::datasets::{real_data, temp_dir, TempDir};
use proptest::prelude::*;
use std::f64::consts::PI;

const HEADER: &str = "# UTIAS Multi-Robot Cooperative Localization and Mapping Dataset\n# test fixture\n";

/// Five robots; robot 1 has the interesting streams, robots 2-5 one odometry row each.
fn fixture(name: &str, overrides: &[(&str, &str)], with_gt: bool) -> TempDir {
    let dir = temp_dir(name);
    let mut files: BTreeMap<String, String> = BTreeMap::new();
    // Subjects 1-5 robots (barcodes 5, 14, 41, 32, 23), 6-7 landmarks (barcodes 72, 27); subject 8
    // (barcode 54) has a barcode but no surveyed position.
    files.insert("Barcodes.dat".into(), format!("{HEADER}  1 \t 5\n 2 \t 14\n 3\t41\n4 32\n5 23\n6 72\n7 27\n8 54\n"));
    files.insert(
        "Landmark_Groundtruth.dat".into(),
        format!("{HEADER}6 \t 1.0 \t 2.0 \t 0.001 \t 0.002\n7 3.0 4.0 0.0 0.0\n"),
    );
    files.insert("Robot1_Odometry.dat".into(), format!("{HEADER}10.0 1.0 0.0\n10.5 3.0 1.0\n12.0 0.0 0.0\n"));
    // 72 → landmark 6, 14 → robot 2, 99 → stray, 54 → subject 8 (unsurveyed), 27 → landmark 7.
    files.insert(
        "Robot1_Measurement.dat".into(),
        format!("{HEADER}10.0 72 2.5 0.1\n10.2 14 1.0 -0.2\n10.999 99 3.0 0.0\n11.0 54 1.0 0.0\n11.0 27 4.0 0.3\n"),
    );
    if with_gt {
        files.insert("Robot1_Groundtruth.dat".into(), format!("{HEADER}9.0 0.0 0.0 3.0\n11.0 2.0 4.0 -3.0\n"));
    }
    for r in 2..=5 {
        files.insert(format!("Robot{r}_Odometry.dat"), format!("{HEADER}{}.0 0.0 0.0\n13.0 0 0\n", 8 + r));
        files.insert(format!("Robot{r}_Measurement.dat"), HEADER.to_string());
        if with_gt {
            files.insert(format!("Robot{r}_Groundtruth.dat"), format!("{HEADER}9.0 0 0 0\n"));
        }
    }
    for (file, text) in overrides {
        files.insert((*file).to_string(), (*text).to_string());
    }
    for (file, text) in &files {
        std::fs::write(dir.join(file), text).expect("write fixture");
    }
    dir
}

#[test]
fn maps_barcodes_and_separates_sightings_strays_and_unsurveyed() {
    let d = load_mrclam(&fixture("map", &[], true)).unwrap();
    assert_eq!(d.barcodes.subject(72), Some(6));
    assert_eq!(d.barcodes.barcode(2), Some(14));
    assert_eq!(d.landmarks.len(), 2);
    assert_eq!(d.landmarks[0], LandmarkTruth { subject: 6, x: 1.0, y: 2.0, sigma_x: 0.001, sigma_y: 0.002 });
    let r1 = d.robot(1).unwrap();
    let subjects: Vec<u32> = r1.landmark_measurements.iter().map(|m| m.subject).collect();
    assert_eq!(subjects, vec![6, 7]);
    assert_eq!(r1.robot_sightings.len(), 1);
    assert_eq!((r1.robot_sightings[0].subject, r1.robot_sightings[0].barcode), (2, 14));
    let s = &d.stats.robots[0];
    assert_eq!(
        (s.measurement_rows, s.landmark_measurements, s.robot_sightings, s.stray, s.unsurveyed),
        (5, 2, 1, 1, 1)
    );
    assert_eq!(s.stray_barcodes, BTreeSet::from([99]));
    // Robots 1-5 start at 10, 10, 11, 12, 13 s: the latest first-odometry time is 13 s; robot 1 ends first.
    assert_eq!(d.start_time, 13.0);
    assert_eq!(d.end_time, 12.0);
    assert_eq!(d.step_count(0.5), 0);
    assert!(d.has_ground_truth());
}

#[test]
fn step_control_is_the_time_weighted_mean_and_measurements_are_half_open() {
    let d = load_mrclam(&fixture("steps", &[], false)).unwrap();
    assert!(!d.has_ground_truth());
    let steps = d.steps(1, 10.0, 1.0, 3).unwrap();
    // [10, 11): 0.5 s at 1 m/s and 0.5 s at 3 m/s → 2 m/s; 0.5 s at 1 rad/s → 0.5 rad/s.
    assert_eq!(steps[0].control, Control::new(2.0, 0.5));
    // [11, 12): the 10.5 row holds until 12.0.
    assert_eq!(steps[1].control, Control::new(3.0, 1.0));
    // [12, 13): the last row (at 12.0) holds for no time: zero outside the log.
    assert_eq!(steps[2].control, Control::new(0.0, 0.0));
    // 10.0 → step 0; 11.0 (two rows, one unsurveyed) → step 1.
    assert_eq!(steps[0].landmark_ids, vec![6]);
    assert_eq!(steps[0].measurements, vec![Measurement::new(2.5, 0.1)]);
    assert_eq!(steps[1].landmark_ids, vec![7]);
    assert!(steps[2].measurements.is_empty());
    assert_eq!(steps[1].t_start, 11.0);
    // Before the log the control is zero; splitting a run into two calls changes nothing.
    let before = d.steps(1, 8.0, 1.0, 2).unwrap();
    assert_eq!(before[0].control, Control::new(0.0, 0.0));
    let whole = d.steps(1, 10.0, 0.25, 8).unwrap();
    let mut split = d.steps(1, 10.0, 0.25, 3).unwrap();
    split.extend(d.steps(1, 10.75, 0.25, 5).unwrap());
    assert_eq!(whole, split);
    assert!(d.steps(9, 10.0, 1.0, 1).is_none());
    assert!(d.steps(1, 10.0, 0.0, 5).unwrap().is_empty());
    assert!(d.steps(1, f64::NAN, 1.0, 5).unwrap().is_empty());
}

#[test]
fn mean_control_preserves_integrated_distance_and_heading() {
    let d = load_mrclam(&fixture("integral", &[], false)).unwrap();
    let r1 = d.robot(1).unwrap();
    let dt = 0.3;
    let steps = r1.steps(9.8, dt, 10);
    let (dist, turn) =
        steps.iter().fold((0.0, 0.0), |acc, s| (acc.0 + s.control.speed * dt, acc.1 + s.control.turn_rate * dt));
    // ∫v over [9.8, 12.8) = 0.5·1 + 1.5·3 = 5.0 m; ∫ω = 1.5 rad.
    assert!((dist - 5.0).abs() < 1e-12 && (turn - 1.5).abs() < 1e-12, "{dist} {turn}");
}

#[test]
fn ground_truth_interpolates_linearly_and_on_the_shortest_arc() {
    let d = load_mrclam(&fixture("gt", &[], true)).unwrap();
    let r1 = d.robot(1).unwrap();
    let p = r1.ground_truth_at(10.0).unwrap();
    assert!((p.x - 1.0).abs() < 1e-12 && (p.y - 2.0).abs() < 1e-12);
    // From 3.0 to -3.0 the short way passes through π (the long way would pass through 0).
    assert!(wrap_angle(p.theta - PI).abs() < 1e-12, "{}", p.theta);
    let q = r1.ground_truth_at(10.5).unwrap();
    assert!(wrap_angle(q.theta - (3.0 + 0.75 * (2.0 * PI - 6.0))).abs() < 1e-12);
    assert!(pose_close(&r1.ground_truth_at(11.0).unwrap(), &Pose::new(2.0, 4.0, -3.0)));
    assert!(r1.ground_truth_at(8.999).is_none() && r1.ground_truth_at(11.001).is_none());
    assert_eq!(r1.ground_truth_span(), Some((9.0, 11.0)));
    let no_gt = load_mrclam(&fixture("nogt", &[], false)).unwrap();
    assert!(no_gt.robot(1).unwrap().ground_truth_at(10.0).is_none());
}

fn pose_close(p: &Pose, o: &Pose) -> bool {
    (p.x - o.x).abs() < 1e-12 && (p.y - o.y).abs() < 1e-12 && wrap_angle(p.theta - o.theta).abs() < 1e-12
}

fn load_err(name: &str, file: &str, text: &str) -> DatasetError {
    load_mrclam(&fixture(name, &[(file, text)], true)).unwrap_err()
}

#[test]
fn malformed_files_name_file_line_and_column() {
    let e = load_err("back", "Robot1_Odometry.dat", "# c\n10.0 1 0\n10.5 1 0\n10.4 1 0\n");
    assert!(matches!(e, DatasetError::TimeBackwards { line: 4, column: 1, .. }), "{e:?}");
    assert!(e.to_string().contains("Robot1_Odometry.dat:4"), "{e}");

    let e = load_err("nan", "Robot3_Measurement.dat", "# c\n10.0 72 nan 0.1\n");
    assert!(matches!(e, DatasetError::NonFinite { line: 2, column: 3, name: "range [m]", .. }), "{e:?}");
    assert!(e.to_string().contains("Robot3_Measurement.dat:2"), "{e}");

    let e = load_err("word", "Robot2_Groundtruth.dat", "9.0 0 zero 0\n");
    assert!(matches!(e, DatasetError::NotANumber { line: 1, column: 3, name: "y [m]", .. }), "{e:?}");

    let e = load_err("cols", "Landmark_Groundtruth.dat", "6 1.0 2.0 0.1\n");
    assert!(matches!(e, DatasetError::ColumnCount { line: 1, expected: 5, found: 4, .. }), "{e:?}");
    assert!(e.to_string().contains("Landmark_Groundtruth.dat:1"), "{e}");

    let e = load_err("dup", "Barcodes.dat", "1 5\n2 5\n");
    assert!(matches!(e, DatasetError::Duplicate { line: 2, first_line: 1, key: 5, .. }), "{e:?}");

    let e = load_err("barcode", "Robot1_Measurement.dat", "10.0 7.5 1.0 0.0\n");
    assert!(matches!(e, DatasetError::InvalidValue { line: 1, column: 2, .. }), "{e:?}");

    let e = load_err("robotlm", "Landmark_Groundtruth.dat", "3 1.0 2.0 0.1 0.1\n");
    assert!(matches!(e, DatasetError::InvalidValue { line: 1, column: 1, .. }), "{e:?}");

    let e = load_err("range", "Robot1_Measurement.dat", "10.0 72 -1.0 0.0\n");
    assert!(matches!(e, DatasetError::InvalidValue { line: 1, column: 3, .. }), "{e:?}");

    let e = load_err("empty", "Robot4_Odometry.dat", "# only a comment\n");
    assert!(matches!(e, DatasetError::Empty { .. }) && e.to_string().contains("Robot4_Odometry.dat"), "{e}");

    let dir = fixture("missing", &[], true);
    std::fs::remove_file(dir.join("Robot5_Measurement.dat")).unwrap();
    let e = load_mrclam(&dir).unwrap_err();
    assert!(matches!(e, DatasetError::Io { .. }) && e.to_string().contains("Robot5_Measurement.dat"), "{e}");
}

#[test]
fn real_dataset6_facts() {
    let Some(dir) = real_data("mrclam/MRCLAM_Dataset6") else { return };
    let d = load_mrclam(&dir).unwrap();
    assert_eq!(d.robots.len(), 5);
    assert!(d.has_ground_truth());
    assert_eq!(d.landmarks.len(), 15);
    assert!(d.landmarks.iter().all(|l| (6..=20).contains(&l.subject)));
    assert!(d.stats.stray() > 0, "stray barcodes are dropped and counted");
    assert!(d.stats.robot_sightings() > 0);
    for (r, s) in d.robots.iter().zip(&d.stats.robots) {
        assert!(r.landmark_measurements.iter().all(|m| (6..=20).contains(&m.subject)));
        assert!(r.robot_sightings.iter().all(|m| (1..=5).contains(&m.subject) && m.subject != r.robot));
        assert_eq!(s.landmark_measurements + s.robot_sightings + s.stray + s.unsurveyed, s.measurement_rows);
        for m in &r.landmark_measurements {
            assert!((0.5..10.0).contains(&m.measurement.range) && m.measurement.bearing.abs() < 0.7, "{m:?}");
        }
        let span = r.odometry.last().unwrap().t - r.odometry[0].t;
        let rate = r.odometry.len() as f64 / span;
        let (g0, g1) = r.ground_truth_span().unwrap();
        eprintln!(
            "Dataset6 robot {}: odometry {} rows {:.1} Hz over {span:.1} s; measurements {} ({:.2} Hz): \
             {} landmark, {} robot, {} stray {:?}; ground truth {} rows [{:.1}, {:.1}] s rel. start",
            r.robot,
            s.odometry_rows,
            rate,
            s.measurement_rows,
            s.measurement_rows as f64 / span,
            s.landmark_measurements,
            s.robot_sightings,
            s.stray,
            s.stray_barcodes,
            s.ground_truth_rows,
            g0 - d.start_time,
            g1 - d.start_time,
        );
        assert!((55.0..80.0).contains(&rate), "odometry ~67 Hz, got {rate}");
    }
    // Robot 1's ground truth ends about 128 s before the others'.
    let end = |r: u32| d.robot(r).unwrap().ground_truth_span().unwrap().1;
    assert!((end(2) - end(1) - 128.0).abs() < 2.0, "{}", end(2) - end(1));
    assert!(d.robot(1).unwrap().ground_truth_at(end(1) + 1.0).is_none());
    assert!(d.robot(2).unwrap().ground_truth_at(end(1) + 1.0).is_some());
    // Ground truth starts ~12 s before odometry.
    let lead = d.robot(1).unwrap().odometry[0].t - d.robot(1).unwrap().ground_truth[0].t;
    assert!((10.0..14.0).contains(&lead), "{lead}");
    // Steps over the whole common span take every landmark measurement inside it exactly once.
    let dt = 0.2;
    let n = d.step_count(dt);
    assert!(n > 4000, "{n}");
    for r in &d.robots {
        let steps = r.steps(d.start_time, dt, n);
        let taken: usize = steps.iter().map(|s| s.measurements.len()).sum();
        let t_end = d.start_time + n as f64 * dt;
        let inside = r.landmark_measurements.iter().filter(|m| m.t >= d.start_time && m.t < t_end).count();
        assert_eq!(taken, inside);
        assert!(steps.iter().all(|s| s.control.speed.is_finite() && s.landmark_ids.len() == s.measurements.len()));
    }
    eprintln!("Dataset6 common span [{:.3}, {:.3}] = {:.1} s", d.start_time, d.end_time, d.end_time - d.start_time);
}

#[test]
fn real_dataset1_facts() {
    let Some(dir) = real_data("mrclam/MRCLAM_Dataset1") else { return };
    let d = load_mrclam(&dir).unwrap();
    assert_eq!(d.robots.len(), 5);
    assert!(!d.has_ground_truth(), "Dataset1 has no RobotN_Groundtruth.dat: score on the map only");
    assert!(d.robots.iter().all(|r| r.ground_truth_at(d.start_time + 10.0).is_none()));
    assert_eq!(d.landmarks.len(), 15);
    // Dataset1's own Barcodes.dat differs from Dataset6's: subject 6 wears 72 here.
    assert_eq!(d.barcodes.subject(72), Some(6));
    assert!(d.stats.robot_sightings() > 0 && d.stats.landmark_measurements() > 0);
    eprintln!(
        "Dataset1: {} landmark measurements, {} robot sightings, {} stray; span {:.1} s",
        d.stats.landmark_measurements(),
        d.stats.robot_sightings(),
        d.stats.stray(),
        d.end_time - d.start_time
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Any measurement or landmark file content either loads or is a located error; never a panic.
    #[test]
    fn loader_never_panics_on_arbitrary_files(
        meas in "([0-9.\\- \t#]{0,16}\n?){0,8}",
        lm in "([0-9.\\- \t#]{0,16}\n?){0,6}",
    ) {
        let dir = fixture("fuzz", &[("Robot1_Measurement.dat", &meas), ("Landmark_Groundtruth.dat", &lm)], true);
        if let Ok(d) = load_mrclam(&dir) {
            let steps = d.steps(1, 10.0, 0.5, 8).unwrap();
            prop_assert_eq!(steps.len(), 8);
        }
    }
}
