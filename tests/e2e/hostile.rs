use crate::common::*;
use dmv_fabric::launch::{plan_of, LaunchOptions};
use dmv_fabric::plan::Plan;
use dmv_fabric::recorder::RecordTarget;
use dmv_fabric::scan_wire::{ScanHeader, WireMeasurement, SCAN_FORMAT_VERSION, SCAN_LABELLED};
use dmv_fabric::services::{create_node, map_publisher, map_service, scan_publisher, scan_service};
use dmv_fabric::topology::TopologySpec;
use dmv_fabric::wire::{
    MapHeader, MapKind, RejectReason, WireComponent, FLAG_FINAL, FLAG_VIEWPOINT, NO_LABEL, WIRE_VERSION,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// The defects the hostile publisher cycles through, each applied to a copy of a real map of
/// the run's kind (`map`: Gaussian mixtures, or labelled feature maps).
fn corrupt(kind: usize, map: MapKind, h: &mut MapHeader, c: &mut [WireComponent], capacity: usize, l: u32) {
    match kind {
        0 => h.version = WIRE_VERSION + 98,
        1 => h.count = capacity as u64 + 1,
        2 => h.count += 1,
        3 => h.run_id ^= 1,
        4 => h.agent = 99,
        // a neighbour of vehicle 1's receivers 0 and 2 in a complete graph and in a ring, so the
        // stamp is a sender mismatch whatever round it is read in
        5 => h.agent = 3,
        6 => h.step += 1000,
        7 => c[0].mean_x = f64::NAN,
        8 => c[0].weight = -1.0,
        9 => c[0].cov_xy = 100.0,
        10 => h.delta = f64::INFINITY,
        // a forgery without a defect: vehicle 1's map stamped for the next round, sent before
        // vehicle 1 sends its own; only the publisher id tells it apart
        11 => {
            if h.iteration + 1 < l {
                h.iteration += 1;
            } else {
                h.step += 1;
                h.iteration = 0;
            }
        }
        12 => h.algorithm = h.algorithm.wrapping_add(1),
        13 if map == MapKind::Gaussian => c[0].label = 42,
        13 => c[0].label = NO_LABEL,
        14 if map == MapKind::Landmarks => c[0].weight = 0.5,
        // the sender's viewpoint (what a scoped fusion reads the neighbour's FoV from)
        14 if h.flags & FLAG_VIEWPOINT != 0 => h.view_theta = f64::NAN,
        15 if map == MapKind::Landmarks => h.delta = 1e-3,
        _ => {} // an exact copy of vehicle 1's map of this round
    }
}

const KINDS: usize = 16;

/// A hostile publisher on vehicle 1's map service: for every map vehicle 1 publishes in a round
/// it sends a corrupted copy (the defects of [`corrupt`], in turn). Returns the thread (it
/// answers how many it sent) once its ports exist, so no map of vehicle 1 is missed. Empty maps
/// (a feature map before its first landmark is confirmed) have no component to corrupt and are
/// left alone.
pub fn start_hostile(plan: &Plan, l: usize, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<usize> {
    let p2 = plan.clone();
    let stop2 = stop;
    // The hostile publisher shares vehicle 1's map service; it wakes on vehicle 1's own event,
    // so it paces itself by the run without polling.
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let hostile = std::thread::spawn(move || {
        let node = create_node("hostile", &p2.iceoryx_config()).unwrap();
        let (name, f, ev) = map_service(&node, &p2, 1).unwrap();
        let publisher = map_publisher(&name, &f, &p2).unwrap();
        let sub = f.subscriber_builder().create().unwrap();
        let listener = ev.listener_builder().create().unwrap();
        let notifier = ev.notifier_builder().create().unwrap();
        // the ports exist before the team starts, so no map of vehicle 1 is missed
        ready_tx.send(()).unwrap();
        let mut sent = 0usize;
        while !stop2.load(Ordering::Relaxed) {
            listener.timed_wait(|_| {}, Duration::from_millis(100)).unwrap();
            while let Some(s) = sub.receive().unwrap() {
                let h = *s.user_header();
                if s.origin() == publisher.id() || h.agent != 1 || h.flags & FLAG_FINAL != 0 || s.payload().is_empty() {
                    continue;
                }
                let mut comps: Vec<WireComponent> = s.payload().to_vec();
                let mut hh = h;
                let kind = p2.wire_format().kind;
                corrupt(sent % KINDS, kind, &mut hh, &mut comps, p2.limits.max_components, l as u32);
                let mut out = publisher.loan_slice_uninit(comps.len()).unwrap();
                *out.user_header_mut() = hh;
                out.write_from_fn(|k| comps[k]).send().unwrap();
                notifier.notify().unwrap();
                sent += 1;
            }
        }
        sent
    });
    ready_rx.recv().unwrap();
    hostile
}

/// The defects the hostile scan publisher cycles through, each on a copy of vehicle 1's scan;
/// the last is an exact copy (a forgery only its publisher id gives away).
fn corrupt_scan(kind: usize, h: &mut ScanHeader, zs: &mut [WireMeasurement]) {
    match kind {
        0 => h.version = SCAN_FORMAT_VERSION + 1,
        1 => h.run_id ^= 1,
        2 => h.vehicle = 3,
        3 => h.count += 1,
        4 => zs[0].range = f64::NAN,
        5 => h.flags ^= SCAN_LABELLED,
        _ => {}
    }
}

/// Kinds of [`corrupt_scan`].
pub const SCAN_KINDS: usize = 7;

/// A hostile publisher on vehicle 1's scan service (a centralised run): for every scan vehicle 1
/// sends, a corrupted copy (the defects of [`corrupt_scan`], in turn; empty scans are left
/// alone). Returns the thread (it answers how many it sent) once its ports exist.
pub fn start_hostile_scans(plan: &Plan, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<usize> {
    let p2 = plan.clone();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let hostile = std::thread::spawn(move || {
        let node = create_node("hostile", &p2.iceoryx_config()).unwrap();
        let (name, f, ev) = scan_service(&node, &p2, 1).unwrap();
        let publisher = scan_publisher(&name, &f).unwrap();
        let sub = f.subscriber_builder().create().unwrap();
        let listener = ev.listener_builder().create().unwrap();
        let notifier = ev.notifier_builder().create().unwrap();
        ready_tx.send(()).unwrap();
        let mut sent = 0usize;
        while !stop.load(Ordering::Relaxed) {
            listener.timed_wait(|_| {}, Duration::from_millis(100)).unwrap();
            while let Some(s) = sub.receive().unwrap() {
                if s.origin() == publisher.id() || s.payload().is_empty() {
                    continue;
                }
                let (mut h, mut zs) = (*s.user_header(), s.payload().to_vec());
                corrupt_scan(sent % SCAN_KINDS, &mut h, &mut zs);
                let mut out = publisher.loan_slice_uninit(zs.len()).unwrap();
                *out.user_header_mut() = h;
                out.write_from_fn(|k| zs[k]).send().unwrap();
                notifier.notify().unwrap();
                sent += 1;
            }
        }
        sent
    });
    ready_rx.recv().unwrap();
    hostile
}

#[test]
fn hostile_buffers_are_rejected_counted_and_never_fused() {
    let id = run_id(20);
    let (n, steps, l) = (4, 40, 2);
    let plan = plan(id, n, steps, l, TopologySpec::Complete);
    let stop = Arc::new(AtomicBool::new(false));
    let hostile = start_hostile(&plan, l, stop.clone());
    let out = run(&launch_args(id, n, steps, l, "complete"));
    stop.store(true, Ordering::Relaxed);
    let sent = hostile.join().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(sent >= 2 * KINDS, "hostile sent only {sent}");
    let r = read_report(id);
    assert!(r.faults.is_empty(), "{:?}", r.faults);
    // every defect of the cycle is seen by the receivers under its own name (the forgeries as
    // sender mismatches); a Gaussian mixture has no landmark weights to get wrong
    for reason in RejectReason::ALL.iter().filter(|r| !matches!(r, RejectReason::Duplicate | RejectReason::BadLandmark))
    {
        assert!(r.rejected_total[reason.key()] > 0, "{}: {:?}", reason.key(), r.rejected_total);
    }
    // the receivers of vehicle 1's service are 0, 2 and 3; the hostile never reaches vehicle 1
    assert_eq!(r.agents[1].rejected.values().sum::<u64>(), 0);
    // nothing hostile was fused: the maps equal the undisturbed in-process team
    assert_matches_reference(&r, &plan);
    dmv_fabric::preflight::remove_run_leftovers(id);
    assert_clean(id);
}

/// The same hostile publisher on a recorded launch of the paper scenario: the recorder, which
/// subscribes to every map service, rejects and counts every defect by reason, records none of
/// them (the log replays bit-identically on the in-process team), and records every step.
#[test]
fn hostile_buffers_where_the_recorder_listens_are_rejected_counted_and_never_recorded() {
    let id = run_id(21);
    let (steps, l) = (20, 2);
    let log = std::env::temp_dir().join(format!("dmvslam-e2e-hostile-{}.mcap", std::process::id()));
    let target = RecordTarget { path: log.clone(), options: Default::default(), topology_text: None };
    let opts = LaunchOptions {
        scenario: "paper-sim".into(),
        run_id: Some(id),
        steps: Some(steps),
        consensus_steps: l,
        record: Some(target),
        ..Default::default()
    };
    let plan = plan_of(&opts).unwrap();
    // paper-sim has no link in its first steps, and a vehicle nobody hears publishes an empty
    // map (which the hostile leaves alone): vehicle 1 is linked from the start
    let script = temp_path("hostile", "links.toml");
    std::fs::write(&script, "vehicles = 4\n\n[[event]]\nat = 0\nup = [[0, 1], [1, 2]]\n").unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let hostile = start_hostile(&plan, l, stop.clone());
    let args: Vec<String> = [
        "launch",
        "--scenario",
        "paper-sim",
        "--steps",
        &steps.to_string(),
        "-L",
        &l.to_string(),
        "--run-id",
        &format!("{id:x}"),
        "--topology",
        &script.display().to_string(),
        "--record",
        &log.display().to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let out = run(&args);
    stop.store(true, Ordering::Relaxed);
    let sent = hostile.join().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(sent >= 2 * KINDS, "hostile sent only {sent}");
    let recorded = dmv_replay::read_log(&log).unwrap();
    assert_eq!(recorded.steps.len(), steps);
    let end = recorded.end.as_ref().unwrap();
    assert!(end.complete, "{end:?}");
    // the recorder checks contents, run and publisher: a buffer from the hostile's publisher
    // that passes the content checks is a forgery (sender mismatch)
    for reason in [
        RejectReason::BadVersion,
        RejectReason::OverCapacity,
        RejectReason::CountMismatch,
        RejectReason::WrongRun,
        RejectReason::SenderMismatch,
        RejectReason::NonFinite,
        RejectReason::NegativeWeight,
        RejectReason::BadCovariance,
    ] {
        let key = format!("map.{}", reason.key());
        assert!(end.rejected.get(&key).is_some_and(|&k| k > 0), "{key}: {:?}", end.rejected);
    }
    let total: u64 = end.rejected.values().sum();
    assert!(total <= sent as u64, "{total} rejected of {sent} sent");
    assert!(stdout.contains("the recorder rejected") && stdout.contains("map.sender_mismatch"), "{stdout}");
    // nothing hostile is in the log: the in-process team reproduces every recorded map
    let replayed = dmv_fabric::recording::replay(&recorded, "hostile.mcap", l).unwrap();
    for (a, b) in recorded.steps.iter().zip(&replayed) {
        assert_eq!(dmv_replay::compare_steps(a, b), None);
    }
    // as in the test above: the hostile's own node files are the test's to remove
    dmv_fabric::preflight::remove_run_leftovers(id);
    assert_clean(id);
    let _ = std::fs::remove_file(&log);
    let _ = std::fs::remove_file(&script);
}
