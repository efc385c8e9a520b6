//! A writer killed at any byte leaves a file whose complete steps are all recovered, and the
//! reader says up to which step the log is readable; damaged bytes are reported.

use crate::common;

use dmv_replay::*;
use proptest::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

const STEPS: u64 = 6;

struct Crash {
    log: RunLog,
    /// The file as a killed writer leaves it: every byte written by the last `end_step`.
    unfinished: Vec<u8>,
    /// File length after `create` and after each `end_step`, copied while the writer lived.
    lengths: Vec<usize>,
    /// End offset of each chunk (header chunk, then one per step), from the finished file.
    chunk_ends: Vec<usize>,
}

fn crash(compression: LogCompression) -> Crash {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("crash.mcap");
    let log = common::run_log(3, STEPS, 8, 2);
    let mut w = LogWriter::create(
        &path,
        log.header.as_ref().unwrap(),
        log.truth_map.as_ref(),
        RecordOptions { compression, fsync: false },
    )
    .unwrap();
    let mut lengths = vec![std::fs::read(&path).unwrap().len()];
    let mut snapshots = vec![std::fs::read(&path).unwrap()];
    for s in &log.steps {
        w.write_step(s).unwrap();
        let copy = std::fs::read(&path).unwrap();
        lengths.push(copy.len());
        snapshots.push(copy);
    }
    let unfinished = snapshots.last().unwrap().clone();
    w.finish().unwrap();
    let finished = std::fs::read(&path).unwrap();
    // What a killed writer leaves is a prefix of the finished file: nothing is rewritten.
    for s in &snapshots {
        assert_eq!(&finished[..s.len()], &s[..]);
    }
    let summary = mcap::Summary::read(&finished).unwrap().unwrap();
    let mut chunk_ends: Vec<usize> =
        summary.chunk_indexes.iter().map(|c| (c.chunk_start_offset + c.chunk_length) as usize).collect();
    chunk_ends.sort_unstable();
    assert_eq!(chunk_ends.len() as u64, STEPS + 2, "one chunk for the header, one per step, one for /run_end");
    // the /run_end chunk is written by `finish`, which a killed writer never reaches
    chunk_ends.pop();
    Crash { log, unfinished, lengths, chunk_ends }
}

fn crashes() -> &'static [Crash; 2] {
    static C: OnceLock<[Crash; 2]> = OnceLock::new();
    C.get_or_init(|| [crash(LogCompression::None), crash(LogCompression::Zstd)])
}

/// Steps whose chunk ends at or before `cut` must be recovered, and no others.
fn expected(c: &Crash, cut: usize) -> RunLog {
    let header_ok = c.chunk_ends[0] <= cut;
    let complete = c.chunk_ends[1..].iter().filter(|&&e| e <= cut).count();
    RunLog {
        header: if header_ok { c.log.header.clone() } else { None },
        truth_map: if header_ok { c.log.truth_map.clone() } else { None },
        steps: c.log.steps[..complete].to_vec(),
        end: None,
    }
}

fn check_cut(c: &Crash, cut: usize) -> Result<(), TestCaseError> {
    let path = Path::new("/runs/killed.mcap");
    let (log, err) = read_log_bytes_lenient(path, &c.unfinished[..cut]);
    let want = expected(c, cut);
    prop_assert_eq!(&log, &want, "cut at {}", cut);
    let err = err.expect("an unfinished file is reported");
    prop_assert!(matches!(err, LogError::Truncated { .. }), "cut at {cut}: {err}");
    prop_assert_eq!(err.last_complete_step(), want.last_step());
    let msg = err.to_string();
    prop_assert!(msg.contains("/runs/killed.mcap"), "{}", msg);
    match want.last_step() {
        Some(t) => prop_assert!(msg.contains(&format!("up to and including step {t}")), "{}", msg),
        None => prop_assert!(msg.contains("no step is readable"), "{}", msg),
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    #[test]
    fn every_cut_recovers_exactly_the_complete_steps(frac in 0.0f64..=1.0, zstd in any::<bool>()) {
        let c = &crashes()[usize::from(zstd)];
        let cut = ((c.unfinished.len() as f64) * frac) as usize;
        check_cut(c, cut.min(c.unfinished.len()))?;
    }
}

#[test]
fn cuts_at_every_step_boundary_and_around_it() {
    for c in crashes() {
        for &len in &c.lengths {
            for cut in [len.saturating_sub(1), len, (len + 1).min(c.unfinished.len())] {
                check_cut(c, cut).unwrap();
            }
        }
        for &end in &c.chunk_ends {
            for cut in [end - 1, end] {
                check_cut(c, cut.min(c.unfinished.len())).unwrap();
            }
        }
        for cut in 0..16 {
            check_cut(c, cut).unwrap();
        }
    }
}

#[test]
fn killed_file_on_disk_via_both_readers() {
    let dir = tempfile::tempdir().unwrap();
    for c in crashes() {
        let path = dir.path().join("killed.mcap");
        std::fs::write(&path, &c.unfinished).unwrap();
        let (log, err) = read_log_lenient(&path);
        assert_eq!(log, RunLog { end: None, ..c.log.clone() }, "every step was ended before the kill");
        let err = err.unwrap();
        assert_eq!(err.last_complete_step(), Some(STEPS - 1), "{err}");
        let strict = read_log(&path).unwrap_err();
        assert!(matches!(strict, LogError::Truncated { .. }), "{strict}");
        assert_eq!(strict.last_complete_step(), Some(STEPS - 1));
    }
}

#[test]
fn a_step_in_progress_at_the_kill_is_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mid.mcap");
    let log = common::run_log(3, 3, 400, 1);
    let mut w = LogWriter::create(&path, log.header.as_ref().unwrap(), None, RecordOptions::default()).unwrap();
    w.write_step(&log.steps[0]).unwrap();
    w.write_step(&log.steps[1]).unwrap();
    w.begin_step(2).unwrap();
    w.write_inputs(&log.steps[2].inputs).unwrap();
    w.write_adjacency(&log.steps[2].adjacency).unwrap();
    for m in &log.steps[2].maps {
        w.write_map(m).unwrap();
    }
    let copy = std::fs::read(&path).unwrap();
    let (back, err) = read_log_bytes_lenient(&path, &copy);
    assert_eq!(back.steps, log.steps[..2].to_vec());
    assert_eq!(err.unwrap().last_complete_step(), Some(1));
    drop(w);
}

fn find(hay: &[u8], needle: &[u8]) -> usize {
    hay.windows(needle.len()).position(|w| w == needle).expect("needle present")
}

#[test]
fn a_corrupted_byte_in_a_map_record_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("corrupt.mcap");
    let log = common::run_log(3, 5, 6, 1);
    common::write(&path, &log, RecordOptions { compression: LogCompression::None, fsync: false });
    let mut bytes = std::fs::read(&path).unwrap();
    let at = find(&bytes, br#"{"t":3,"round":0,"vehicle":1,"delta":"#);
    let digit = at + find(&bytes[at..], br#""pxx":1"#) + 6;
    assert_eq!(bytes[digit], b'1');
    bytes[digit] = b'7'; // still valid JSON: only the CRC can tell
    std::fs::write(&path, &bytes).unwrap();
    let err = read_log(&path).unwrap_err();
    assert!(matches!(err, LogError::Corrupt { .. }), "{err}");
    assert_eq!(err.last_complete_step(), Some(2));
    let msg = err.to_string();
    assert!(msg.contains("corrupt.mcap") && msg.contains("CRC") && msg.contains("step 2"), "{msg}");
    let (back, lenient_err) = read_log_lenient(&path);
    assert_eq!(back.steps, log.steps[..3].to_vec());
    assert_eq!(lenient_err.unwrap().last_complete_step(), Some(2));
}

#[test]
fn a_corrupted_byte_in_a_compressed_step_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("corrupt.mcap");
    let log = common::run_log(3, 5, 20, 1);
    common::write(&path, &log, RecordOptions::default());
    let mut bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut chunks = summary.chunk_indexes.clone();
    chunks.sort_by_key(|c| c.chunk_start_offset);
    let step3 = &chunks[4];
    let mid = (step3.chunk_start_offset + step3.chunk_length - step3.compressed_size / 2) as usize;
    bytes[mid] ^= 0x5a;
    std::fs::write(&path, &bytes).unwrap();
    let err = read_log(&path).unwrap_err();
    assert!(matches!(err, LogError::Corrupt { offset, .. } if offset == step3.chunk_start_offset), "{err}");
    assert_eq!(err.last_complete_step(), Some(2));
    let (back, _) = read_log_lenient(&path);
    assert_eq!(back.steps, log.steps[..3].to_vec());
}

#[test]
fn a_corrupted_byte_outside_the_chunks_fails_the_data_crc() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("index.mcap");
    let log = common::run_log(2, 3, 2, 1);
    common::write(&path, &log, RecordOptions::default());
    let mut bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut chunks = summary.chunk_indexes.clone();
    chunks.sort_by_key(|c| c.chunk_start_offset);
    // The message index records right after the last chunk: a timestamp byte in the first.
    let index_at = (chunks[3].chunk_start_offset + chunks[3].chunk_length) as usize;
    assert_eq!(bytes[index_at], 0x07, "a message index follows the chunk");
    bytes[index_at + 9 + 2 + 4 + 3] ^= 0x01;
    std::fs::write(&path, &bytes).unwrap();
    let err = read_log(&path).unwrap_err();
    assert!(matches!(&err, LogError::Corrupt { detail, .. } if detail.contains("data section CRC")), "{err}");
}

#[test]
fn not_a_log_and_missing_files_name_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notes.mcap");
    std::fs::write(&path, b"hello, this is not an MCAP file at all").unwrap();
    let err = read_log(&path).unwrap_err();
    assert!(matches!(err, LogError::NotMcap { .. }) && err.to_string().contains("notes.mcap"), "{err}");
    let missing = dir.path().join("missing.mcap");
    let err = read_log(&missing).unwrap_err();
    assert!(matches!(err, LogError::Io { .. }) && err.to_string().contains("missing.mcap"), "{err}");
    let (log, err) = read_log_lenient(&missing);
    assert_eq!(log, RunLog::default());
    assert!(matches!(err, Some(LogError::Io { .. })));
}
