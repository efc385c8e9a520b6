//! Version-3 additions: `/run_end` (how the run ended, what the recorder rejected) and scores
//! that are not there (`null`, read back as NaN) in a dataset run without truth.

use crate::common;

use dmv_replay::*;

#[test]
fn an_early_end_and_its_reason_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("early.mcap");
    let log = common::run_log(3, 4, 2, 1);
    let h = log.header.as_ref().unwrap();
    let mut w = LogWriter::create(&path, h, log.truth_map.as_ref(), RecordOptions::default()).unwrap();
    for s in &log.steps[..3] {
        w.write_step(s).unwrap();
    }
    let end = RunEnd {
        steps: 3,
        complete: false,
        reason: Some("vehicle 1 died (step 3)".into()),
        rejected: [("map.non_finite".to_string(), 2), ("record.wrong_run".to_string(), 1)].into(),
    };
    // a /run_end must count the steps written
    let wrong = LogWriter::create(dir.path().join("wrong.mcap"), h, None, RecordOptions::default()).unwrap();
    let e = wrong.finish_with(&RunEnd { steps: 1, ..end.clone() }).unwrap_err();
    assert!(e.to_string().contains("/run_end says 1 steps, 0 were written"), "{e}");
    // what a writer killed after its last step leaves (every step is flushed)
    let before_end = std::fs::metadata(&path).unwrap().len() as usize;
    let summary = w.finish_with(&end).unwrap();
    assert_eq!((summary.steps, &summary.end), (3, &end));
    let back = read_log(&path).unwrap();
    assert_eq!(back.steps, log.steps[..3]);
    assert_eq!(back.end, Some(end));
    // a log the writer did not finish has none
    let bytes = std::fs::read(&path).unwrap();
    let (cut, err) = read_log_bytes_lenient(&path, &bytes[..before_end]);
    assert!(err.is_some());
    assert_eq!((cut.end, cut.steps.len()), (None, 3));
}

#[test]
fn unscored_metrics_are_null_in_the_log_and_nan_when_read() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("unscored.mcap");
    let mut log = common::run_log(2, 2, 1, 1);
    log.steps[1].metrics[0].position_error = f64::NAN;
    log.steps[1].metrics[1].ospa = f64::NAN;
    common::write(&path, &log, RecordOptions { compression: LogCompression::None, fsync: false });
    let bytes = std::fs::read(&path).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    assert!(text.contains("\"position_error\":null") && text.contains("\"ospa\":null"));
    let back = read_log(&path).unwrap();
    let m = &back.steps[1].metrics;
    assert!(m[0].position_error.is_nan() && m[1].ospa.is_nan());
    assert_eq!(m[0].ospa.to_bits(), log.steps[1].metrics[0].ospa.to_bits());
    // a step compares equal to itself with its unscored fields
    assert_eq!(compare_steps(&back.steps[1], &back.steps[1]), None);
    // an infinite score is still refused, by field
    log.steps[1].metrics[1].position_error = f64::INFINITY;
    let mut w = LogWriter::create(&path, log.header.as_ref().unwrap(), None, RecordOptions::default()).unwrap();
    w.write_step(&log.steps[0]).unwrap();
    let e = w.write_step(&log.steps[1]).unwrap_err().to_string();
    assert!(e.contains("position_error"), "{e}");
}

#[test]
fn version_2_records_read_with_the_version_3_defaults() {
    // a version-2 header: none of the version-3 fields
    let mut v = serde_json::to_value(common::header(2, 3, 1)).unwrap();
    let o = v.as_object_mut().unwrap();
    o.remove("initial_poses");
    o.remove("dataset");
    o.insert("format_version".into(), 2.into());
    let h: RunHeader = serde_json::from_value(v).unwrap();
    assert!(h.initial_poses.is_empty() && h.dataset.is_none());
    assert!((OLDEST_READABLE_VERSION..=FORMAT_VERSION).contains(&h.format_version));
    // a missing has_pose means every pose is truth
    let t: Truth =
        serde_json::from_str(r#"{"t":0,"poses":[{"x":0,"y":0,"theta":0}],"landmarks_in_view":[[]]}"#).unwrap();
    assert!(t.has_pose(0));
    let t = Truth { has_pose: vec![false], ..t };
    assert!(!t.has_pose(0));
}
