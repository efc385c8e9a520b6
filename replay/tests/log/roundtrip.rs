//! Writing a log and reading it back gives the same records, bit for bit; the writer refuses
//! what the log cannot hold.

use crate::common;

use dmv_replay::*;
use proptest::prelude::*;

fn both() -> [RecordOptions; 2] {
    [
        RecordOptions { compression: LogCompression::None, fsync: false },
        RecordOptions { compression: LogCompression::Zstd, fsync: true },
    ]
}

#[test]
fn synthetic_log_reads_back_equal() {
    let dir = tempfile::tempdir().unwrap();
    let log = common::run_log(4, 5, 12, 2);
    for (i, opts) in both().into_iter().enumerate() {
        let path = dir.path().join(format!("run{i}.mcap"));
        let summary = common::write(&path, &log, opts);
        assert_eq!(summary.steps, 5);
        assert_eq!(summary.bytes, std::fs::metadata(&path).unwrap().len());
        let back = read_log(&path).unwrap();
        assert_eq!(back, log);
        let (lenient, err) = read_log_lenient(&path);
        assert!(err.is_none(), "{err:?}");
        assert_eq!(lenient, log);
    }
}

#[test]
fn planted_extremes_keep_their_bits() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let log = common::run_log(4, 4, 5, 1);
    common::write(&path, &log, RecordOptions::default());
    let back = read_log(&path).unwrap();
    let delta = |t: usize, v: usize| back.steps[t].maps.iter().find(|m| m.vehicle == v).unwrap().delta;
    assert_eq!(delta(2, 3).to_bits(), 1);
    assert_eq!(delta(1, 0).to_bits(), (-0.0f64).to_bits());
    assert_eq!(delta(3, 2), f64::MAX);
    let c = &back.steps[0].estimates[0].components;
    assert_eq!(c[1].pxy.to_bits(), (-0.0f64).to_bits());
    assert_eq!(c[2].pxy.to_bits(), 1);
    assert_eq!(c[3].pxy.to_bits(), (-f64::MIN_POSITIVE / 3.0).to_bits());
}

#[test]
fn serde_json_round_trips_the_extremes() {
    for v in [
        0.0,
        -0.0,
        f64::MIN_POSITIVE,
        f64::from_bits(1),
        f64::from_bits(0x000f_ffff_ffff_ffff),
        -f64::from_bits(0x0000_0000_dead_beef),
        f64::MAX,
        f64::MIN,
        f64::EPSILON,
        1.0 + f64::EPSILON,
        9_007_199_254_740_993.0,
        0.1 + 0.2,
        std::f64::consts::PI,
        1e308,
        2.225_073_858_507_201e-308,
    ] {
        let s = serde_json::to_string(&v).unwrap();
        let back: f64 = serde_json::from_str(&s).unwrap();
        assert_eq!(back.to_bits(), v.to_bits(), "{v:e} -> {s}");
    }
}

proptest! {
    #[test]
    fn serde_json_round_trips_every_finite_f64(bits in any::<u64>()) {
        let v = f64::from_bits(bits);
        prop_assume!(v.is_finite());
        let c = ComponentRecord { w: v, mx: -v, my: v / 3.0, pxx: v * 0.5, pxy: v, pyy: v };
        let s = serde_json::to_string(&c).unwrap();
        let back: ComponentRecord = serde_json::from_str(&s).unwrap();
        for (a, b) in [(back.w, c.w), (back.mx, c.mx), (back.my, c.my), (back.pxx, c.pxx), (back.pxy, c.pxy), (back.pyy, c.pyy)] {
            prop_assert_eq!(a.to_bits(), b.to_bits(), "{} via {}", b, s);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn arbitrary_f64s_survive_the_whole_log(bits in proptest::collection::vec(any::<u64>(), 1..40)) {
        let vals: Vec<f64> = bits.into_iter().map(f64::from_bits).filter(|v| v.is_finite()).collect();
        prop_assume!(!vals.is_empty());
        let mut log = common::run_log(2, 1, 0, 1);
        log.steps[0].maps[0].components = vals
            .chunks(6)
            .map(|c| ComponentRecord { w: c[0], mx: c[c.len() - 1], my: c[c.len() / 2], pxx: c[0], pxy: c[c.len() - 1], pyy: c[0] })
            .collect();
        log.steps[0].maps[1].delta = vals[0];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.mcap");
        common::write(&path, &log, RecordOptions::default());
        let back = read_log(&path).unwrap();
        let bits_of = |l: &RunLog| -> Vec<u64> {
            l.steps[0].maps.iter().flat_map(|m| {
                std::iter::once(m.delta).chain(m.components.iter().flat_map(|c| [c.w, c.mx, c.my, c.pxx, c.pxy, c.pyy]))
            }).map(f64::to_bits).collect()
        };
        prop_assert_eq!(bits_of(&back), bits_of(&log));
    }
}

#[test]
fn writer_rejects_non_finite_values_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nan.mcap");
    let log = common::run_log(2, 1, 3, 1);
    let mut w = LogWriter::create(&path, log.header.as_ref().unwrap(), None, RecordOptions::default()).unwrap();
    w.begin_step(0).unwrap();
    let mut m = log.steps[0].maps[0].clone();
    m.components[2].pyy = f64::NAN;
    let err = w.write_map(&m).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(&err, RecordError::NonFinite { field, topic: "/maps", t: Some(0), .. } if field == "components[2].pyy"),
        "{msg}"
    );
    assert!(msg.contains("nan.mcap") && msg.contains("components[2].pyy"), "{msg}");
    let mut metrics = log.steps[0].metrics[0].clone();
    metrics.ospa = f64::INFINITY;
    assert!(matches!(w.write_metrics(&metrics), Err(RecordError::NonFinite { .. })));
    let mut bad_header = log.header.clone().unwrap();
    bad_header.dt = f64::NAN;
    assert!(matches!(
        LogWriter::create(dir.path().join("h.mcap"), &bad_header, None, RecordOptions::default()),
        Err(RecordError::BadHeader { .. })
    ));
    bad_header.dt = 0.5;
    bad_header.format_version = FORMAT_VERSION + 1;
    assert!(matches!(
        LogWriter::create(dir.path().join("h.mcap"), &bad_header, None, RecordOptions::default()),
        Err(RecordError::BadHeader { .. })
    ));
}

#[test]
fn writer_enforces_step_structure() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("order.mcap");
    let log = common::run_log(2, 3, 2, 1);
    let s = &log.steps;
    let mut w = LogWriter::create(&path, log.header.as_ref().unwrap(), None, RecordOptions::default()).unwrap();
    assert!(matches!(w.write_inputs(&s[0].inputs), Err(RecordError::OutOfOrder { .. })));
    assert!(matches!(w.end_step(), Err(RecordError::OutOfOrder { .. })));
    w.begin_step(0).unwrap();
    assert!(matches!(w.begin_step(1), Err(RecordError::OutOfOrder { .. })));
    assert!(matches!(w.write_inputs(&s[1].inputs), Err(RecordError::OutOfOrder { .. })));
    w.write_inputs(&s[0].inputs).unwrap();
    let err = w.end_step().unwrap_err();
    assert!(matches!(&err, RecordError::IncompleteStep { t: 0, detail, .. } if detail.contains("/adjacency")), "{err}");
    w.write_adjacency(&s[0].adjacency).unwrap();
    w.end_step().unwrap();
    assert!(matches!(w.begin_step(0), Err(RecordError::OutOfOrder { .. })));
    w.write_step(&s[2]).unwrap();
    w.begin_step(5).unwrap();
    assert!(matches!(w.finish(), Err(RecordError::IncompleteStep { t: 5, .. })));
}

#[test]
fn steps_may_skip_indices_but_keep_their_own() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sparse.mcap");
    let mut log = common::run_log(3, 4, 2, 1);
    log.steps.remove(1);
    log.end.as_mut().unwrap().steps = 3;
    common::write(&path, &log, RecordOptions::default());
    let back = read_log(&path).unwrap();
    assert_eq!(back.steps.iter().map(|s| s.t).collect::<Vec<_>>(), vec![0, 2, 3]);
    assert_eq!(back, log);
}

/// Gives every f64 of the maps and estimates full-precision mantissa noise (a SplitMix64
/// stream), as real estimator output has; the synthetic values alone compress unrealistically.
fn full_precision(log: &mut RunLog) {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut noise = move || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        1.0 + ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64 * 1e-3
    };
    for s in &mut log.steps {
        let comps = s
            .maps
            .iter_mut()
            .flat_map(|m| m.components.iter_mut())
            .chain(s.estimates.iter_mut().flat_map(|e| e.components.iter_mut()));
        for c in comps {
            for v in [&mut c.w, &mut c.mx, &mut c.my, &mut c.pxx, &mut c.pxy, &mut c.pyy] {
                *v *= noise();
            }
        }
    }
}

/// Size of one 4-vehicle step with 100-component maps and L = 1: 4 maps and 4 estimates of 100
/// components (printed; run with `--nocapture` to see it).
#[test]
fn log_size_per_step() {
    let dir = tempfile::tempdir().unwrap();
    let steps = 10;
    let mut log = common::run_log(4, steps, 100, 1);
    full_precision(&mut log);
    let mut sizes = Vec::new();
    for (name, compression) in [("uncompressed", LogCompression::None), ("zstd", LogCompression::Zstd)] {
        let path = dir.path().join(format!("{name}.mcap"));
        let empty =
            common::write(&path, &RunLog { steps: vec![], ..log.clone() }, RecordOptions { compression, fsync: false });
        let full = common::write(&path, &log, RecordOptions { compression, fsync: false });
        assert_eq!(read_log(&path).unwrap(), log);
        let per_step = (full.bytes - empty.bytes) / steps;
        println!("{name}: {per_step} bytes per 4-vehicle step (100 components, 4 maps + 4 estimates)");
        sizes.push(per_step);
    }
    // 8 maps of 100 components of 6 full-precision numbers: at least ~15 bytes per number.
    assert!(sizes[0] > 8 * 100 * 6 * 15, "{sizes:?}");
    assert!(sizes[1] < sizes[0], "{sizes:?}");
}
