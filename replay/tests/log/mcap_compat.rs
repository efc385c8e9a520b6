//! The log is a standard MCAP file: the `mcap` crate's own readers see the channels, JSON
//! schemas and message counts, and every payload is readable JSON.

use crate::common;

use dmv_replay::*;
use std::collections::BTreeMap;

#[test]
fn the_standard_reader_sees_channels_schemas_and_counts() {
    let dir = tempfile::tempdir().unwrap();
    for compression in [LogCompression::None, LogCompression::Zstd] {
        let path = dir.path().join("std.mcap");
        let (n, steps, rounds) = (3usize, 4u64, 2u32);
        let log = common::run_log(n, steps, 5, rounds);
        common::write(&path, &log, RecordOptions { compression, fsync: false });
        let bytes = std::fs::read(&path).unwrap();

        let mut counts: BTreeMap<String, u64> = BTreeMap::new();
        let mut last_time: BTreeMap<String, u64> = BTreeMap::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            assert_eq!(m.channel.message_encoding, "json");
            let schema = m.channel.schema.as_ref().expect("every channel has a schema");
            assert_eq!(schema.encoding, "jsonschema");
            let s: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
            assert_eq!(s["title"], schema.name.as_str());
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            if let Some(t) = v.get("t").and_then(|t| t.as_u64()) {
                assert_eq!(m.log_time, t * 500_000_000, "log time = t · dt (dt = 0.5 s)");
            } else if m.channel.topic == "/run_end" {
                assert_eq!(v["steps"], steps);
                assert_eq!(m.log_time, (steps - 1) * 500_000_000, "the run ends at its last step");
            } else {
                assert_eq!(m.log_time, 0);
            }
            assert!(m.log_time >= last_time.get(&m.channel.topic).copied().unwrap_or(0));
            last_time.insert(m.channel.topic.clone(), m.log_time);
            if m.channel.topic == "/maps" {
                assert!(v["components"][0]["pxx"].is_number() && v["round"].is_u64(), "{v}");
            }
            *counts.entry(m.channel.topic.clone()).or_default() += 1;
        }
        let maps = steps * u64::from(rounds) * n as u64;
        let expect: BTreeMap<String, u64> = [
            ("/header", 1),
            ("/truth_map", 1),
            ("/inputs", steps),
            ("/adjacency", steps),
            ("/maps", maps),
            ("/estimates", steps * n as u64),
            ("/metrics", steps * n as u64),
            ("/truth", steps - 1),
            ("/step_end", steps),
            ("/run_end", 1),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        assert_eq!(counts, expect);

        let summary = mcap::Summary::read(&bytes).unwrap().expect("a finished log has a summary");
        let topics: Vec<&str> = {
            let mut t: Vec<&str> = summary.channels.values().map(|c| c.topic.as_str()).collect();
            t.sort_unstable();
            t
        };
        let mut want: Vec<&str> = TOPICS.to_vec();
        want.sort_unstable();
        assert_eq!(topics, want);
        let stats = summary.stats.as_ref().unwrap();
        assert_eq!(stats.message_count, expect.values().sum::<u64>());
        // the header and true map, one per step, the /run_end
        assert_eq!(stats.chunk_count as u64, steps + 2);
        for (id, count) in &stats.channel_message_counts {
            assert_eq!(Some(count), expect.get(&summary.channels[id].topic));
        }
        for c in summary.channels.values() {
            let schema = c.schema.as_ref().unwrap();
            assert!(schema.name.starts_with("dmvslam."), "{}", schema.name);
            assert_eq!(c.metadata.get("format_version"), Some(&FORMAT_VERSION.to_string()));
        }
    }
}

/// The Python `mcap` reader (when installed: `pip install mcap zstandard`) reads the summary,
/// the JSON schemas and the messages of a zstd log. Skipped, saying so, without it.
#[test]
fn the_python_mcap_reader_reads_the_log_when_installed() {
    let has_mcap = std::process::Command::new("python3")
        .args(["-c", "import mcap.reader, zstandard"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_mcap {
        eprintln!("SKIPPED: python3 with the `mcap` and `zstandard` packages is not installed");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("py.mcap");
    let log = common::run_log(2, 3, 4, 1);
    common::write(&path, &log, RecordOptions::default());
    let script = r#"
import json, sys
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    r = make_reader(f)
    s = r.get_summary()
    assert all(sc.encoding == "jsonschema" for sc in s.schemas.values())
    counts = {}
    for schema, channel, message in r.iter_messages():
        assert channel.message_encoding == "json"
        json.loads(schema.data)
        rec = json.loads(message.data)
        if channel.topic == "/maps":
            assert "pxx" in rec["components"][0], rec
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
    print(json.dumps(counts, sort_keys=True))
"#;
    let out = std::process::Command::new("python3").arg("-c").arg(script).arg(&path).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let counts: BTreeMap<String, u64> = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(counts["/maps"], 3 * 2);
    assert_eq!(counts["/step_end"], 3);
    assert_eq!(counts["/header"], 1);
}
