use crate::common::*;
use dmv_fabric::services::{create_node, map_publisher, map_service};
use dmv_fabric::topology::TopologySpec;
use dmv_fabric::wire::{MapHeader, RejectReason, WireComponent, WIRE_VERSION};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// The defects the hostile publisher cycles through, each applied to a copy of a real map.
fn corrupt(kind: usize, h: &mut MapHeader, c: &mut [WireComponent], capacity: usize, l: u32) {
    match kind {
        0 => h.version = WIRE_VERSION + 98,
        1 => h.count = capacity as u64 + 1,
        2 => h.count += 1,
        3 => h.run_id ^= 1,
        4 => h.agent = 99,
        5 => h.agent = 2,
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
        _ => {} // an exact copy of vehicle 1's map of this round
    }
}

const KINDS: usize = 13;

#[test]
fn hostile_buffers_are_rejected_counted_and_never_fused() {
    let id = run_id(20);
    let (n, steps, l) = (4, 40, 2);
    let plan = plan(id, n, steps, l, TopologySpec::Complete);
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let p2 = plan.clone();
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
                if s.origin() == publisher.id() || h.agent != 1 || h.flags != 0 {
                    continue;
                }
                let mut comps: Vec<WireComponent> = s.payload().to_vec();
                let mut hh = h;
                corrupt(sent % KINDS, &mut hh, &mut comps, p2.limits.max_components, l as u32);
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
    let out = run(&launch_args(id, n, steps, l, "complete"));
    stop.store(true, Ordering::Relaxed);
    let sent = hostile.join().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(sent >= 2 * KINDS, "hostile sent only {sent}");
    let r = read_report(id);
    assert!(r.faults.is_empty(), "{:?}", r.faults);
    // every defect of the cycle is seen by the receivers under its own name (the forgeries as
    // sender mismatches)
    for reason in &RejectReason::ALL[..RejectReason::COUNT - 1] {
        assert!(r.rejected_total[reason.key()] > 0, "{}: {:?}", reason.key(), r.rejected_total);
    }
    // the receivers of vehicle 1's service are 0, 2 and 3; the hostile never reaches vehicle 1
    assert_eq!(r.agents[1].rejected.values().sum::<u64>(), 0);
    // nothing hostile was fused: the maps equal the undisturbed in-process team
    assert_matches_reference(&r, &plan);
    dmv_fabric::preflight::remove_run_leftovers(id);
    assert_clean(id);
}
