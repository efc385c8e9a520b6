//! Files that are sound MCAP but hold bad run-log records (written here with the `mcap` crate
//! directly, as a buggy or foreign writer would): each is reported by kind, topic and step.

use crate::common;

use dmv_replay::*;
use std::collections::BTreeMap;
use std::path::Path;

/// Writes `(topic, payload)` messages, one chunk per message, as a valid MCAP file.
fn raw_log(path: &Path, messages: &[(&str, Vec<u8>)]) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new().compression(None).chunk_size(None).create(file).unwrap();
    let mut ids = BTreeMap::new();
    for topic in TOPICS {
        let (name, schema) = schema::schema_for(topic).unwrap();
        let sid = w.add_schema(name, "jsonschema", schema.to_string().as_bytes()).unwrap();
        ids.insert(topic, w.add_channel(sid, topic, "json", &BTreeMap::new()).unwrap());
    }
    for (i, (topic, data)) in messages.iter().enumerate() {
        let header =
            mcap::records::MessageHeader { channel_id: ids[topic], sequence: i as u32, log_time: 0, publish_time: 0 };
        w.write_to_known_channel(&header, data).unwrap();
        w.flush().unwrap();
    }
    w.finish().unwrap();
}

fn json<T: serde::Serialize>(v: &T) -> Vec<u8> {
    serde_json::to_vec(v).unwrap()
}

fn step_messages(s: &StepRecord) -> Vec<(&'static str, Vec<u8>)> {
    let mut out = vec![("/inputs", json(&s.inputs)), ("/adjacency", json(&s.adjacency))];
    out.extend(s.maps.iter().map(|m| ("/maps", json(m))));
    out.extend(s.estimates.iter().map(|m| ("/estimates", json(m))));
    out.extend(s.metrics.iter().map(|m| ("/metrics", json(m))));
    out.extend(s.truth.iter().map(|m| ("/truth", json(m))));
    let end = StepEnd {
        t: s.t,
        inputs: 1,
        adjacency: 1,
        maps: s.maps.len() as u32,
        estimates: s.estimates.len() as u32,
        metrics: s.metrics.len() as u32,
        truth: u32::from(s.truth.is_some()),
    };
    out.push(("/step_end", json(&end)));
    out
}

#[test]
fn a_hand_written_valid_file_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("raw.mcap");
    let log = common::run_log(2, 2, 3, 1);
    let mut msgs =
        vec![("/header", json(log.header.as_ref().unwrap())), ("/truth_map", json(log.truth_map.as_ref().unwrap()))];
    for s in &log.steps {
        msgs.extend(step_messages(s));
    }
    raw_log(&path, &msgs);
    // without a /run_end (a version-2 writer wrote none): read, with no end
    assert_eq!(read_log(&path).unwrap(), RunLog { end: None, ..log.clone() });
    // with it, after the last step
    let end = log.end.as_ref().unwrap();
    msgs.push(("/run_end", json(end)));
    raw_log(&path, &msgs);
    assert_eq!(read_log(&path).unwrap(), log);
    // a /run_end that miscounts the steps, or a step after it, is refused, naming the record
    let n = msgs.len();
    msgs[n - 1] = ("/run_end", json(&RunEnd { steps: 5, ..end.clone() }));
    raw_log(&path, &msgs);
    let e = read_log(&path).unwrap_err().to_string();
    assert!(e.contains("/run_end says 5 steps, the log holds 2"), "{e}");
    msgs[n - 1] = ("/run_end", json(&RunEnd { steps: 1, ..end.clone() }));
    let last_step: Vec<_> = step_messages(&log.steps[1]);
    msgs.truncate(n - 1 - last_step.len());
    msgs.push(("/run_end", json(&RunEnd { steps: 1, ..end.clone() })));
    msgs.extend(last_step);
    raw_log(&path, &msgs);
    let e = read_log(&path).unwrap_err().to_string();
    assert!(e.contains("after the /run_end"), "{e}");
}

#[test]
fn undecodable_json_names_the_topic_and_the_readable_steps() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("badjson.mcap");
    let log = common::run_log(2, 2, 3, 1);
    let mut msgs = vec![("/header", json(log.header.as_ref().unwrap()))];
    msgs.extend(step_messages(&log.steps[0]));
    let mut step1 = step_messages(&log.steps[1]);
    step1[2].1 = br#"{"t":1,"round":0,"vehicle":0,"delta":0.1,"components":[{"w":"heavy"}]}"#.to_vec();
    msgs.extend(step1);
    raw_log(&path, &msgs);
    let err = read_log(&path).unwrap_err();
    assert!(matches!(&err, LogError::BadRecord { topic, .. } if topic == "/maps"), "{err}");
    assert_eq!(err.last_complete_step(), Some(0));
    let msg = err.to_string();
    assert!(msg.contains("badjson.mcap") && msg.contains("/maps") && msg.contains("step 0"), "{msg}");
    let (back, lenient) = read_log_lenient(&path);
    assert_eq!(back.steps, log.steps[..1].to_vec());
    assert!(matches!(lenient, Some(LogError::BadRecord { .. })));
}

#[test]
fn a_step_marker_that_does_not_match_its_records_is_inconsistent() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("counts.mcap");
    let log = common::run_log(2, 2, 3, 1);
    let mut msgs = vec![("/header", json(log.header.as_ref().unwrap()))];
    msgs.extend(step_messages(&log.steps[0]));
    let mut step1 = step_messages(&log.steps[1]);
    step1.retain(|(topic, _)| *topic != "/estimates");
    msgs.extend(step1); // the marker still announces 2 estimates
    raw_log(&path, &msgs);
    let err = read_log(&path).unwrap_err();
    assert!(matches!(&err, LogError::Inconsistent { detail, .. } if detail.contains("step 1")), "{err}");
    assert_eq!(err.last_complete_step(), Some(0));
}

#[test]
fn records_out_of_step_order_are_inconsistent() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("order.mcap");
    let log = common::run_log(2, 3, 1, 1);
    let mut msgs = vec![("/header", json(log.header.as_ref().unwrap()))];
    msgs.extend(step_messages(&log.steps[0]));
    let mut step2 = step_messages(&log.steps[2]);
    step2.insert(1, ("/inputs", json(&log.steps[1].inputs)));
    msgs.extend(step2);
    raw_log(&path, &msgs);
    let err = read_log(&path).unwrap_err();
    assert!(
        matches!(&err, LogError::Inconsistent { detail, .. } if detail.contains("step 1") && detail.contains("step 2")),
        "{err}"
    );
    assert_eq!(err.last_complete_step(), Some(0));
}

#[test]
fn header_problems_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let log = common::run_log(1, 1, 1, 1);
    let path = dir.path().join("future.mcap");
    let mut h = log.header.clone().unwrap();
    h.format_version = FORMAT_VERSION + 1;
    raw_log(&path, &[("/header", json(&h))]);
    let err = read_log(&path).unwrap_err();
    assert!(matches!(err, LogError::UnsupportedVersion { found, .. } if found == FORMAT_VERSION + 1), "{err}");

    let path = dir.path().join("headless.mcap");
    raw_log(&path, &[]);
    assert!(matches!(read_log(&path), Err(LogError::MissingHeader { .. })));

    let path = dir.path().join("early.mcap");
    let mut msgs = step_messages(&log.steps[0]);
    msgs.push(("/header", json(log.header.as_ref().unwrap())));
    raw_log(&path, &msgs);
    let err = read_log(&path).unwrap_err();
    assert!(matches!(&err, LogError::Inconsistent { detail, .. } if detail.contains("before the /header")), "{err}");

    let path = dir.path().join("twice.mcap");
    raw_log(&path, &[("/header", json(log.header.as_ref().unwrap())), ("/header", json(log.header.as_ref().unwrap()))]);
    assert!(matches!(read_log(&path), Err(LogError::Inconsistent { .. })));
}
