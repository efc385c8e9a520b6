//! `dmvslam bench rounds`: the time of one consensus round without the fusion math, for a team
//! of vehicles on a complete graph (each vehicle a thread with its own iceoryx2 node, so every
//! map crosses real shared memory), against a copying baseline measured in the same run: the
//! same maps bincode-serialised over Unix sockets.
//!
//! One round, both ways: every vehicle sends its map to every other vehicle, then waits for all
//! of theirs and decodes each into a `GmMap` (the zero-copy path also validates the buffer as
//! the agent does). A vehicle starts round r + 1 only once it has every map of round r.

use crate::plan::{Deadlines, EstimatorSpec, Limits, Plan};
use crate::services::{create_node, map_publisher, map_service, port, ServiceError, Svc};
use crate::topology::TopologySpec;
use crate::wire::{self, Expectation};
use dmv_agent::{Component, GmMap};
use iceoryx2::prelude::*;
use nalgebra::{Matrix2, Vector2};
use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::sync::{mpsc, Arc, Barrier};
use std::time::{Duration, Instant};

/// What to measure.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    pub vehicles: usize,
    /// Map sizes in components.
    pub sizes: Vec<usize>,
    /// Rounds per size are `max(3, budget / size)`, plus a few warm-up rounds.
    pub component_budget: usize,
}

impl Default for BenchOptions {
    fn default() -> Self {
        Self { vehicles: 4, sizes: vec![10, 1_000, 100_000], component_budget: 2_000_000 }
    }
}

/// One size's result.
#[derive(Clone, Debug)]
pub struct BenchRow {
    pub components: usize,
    pub rounds: usize,
    /// Mean wall time of one round over iceoryx2, buffers validated in place \[µs\].
    pub in_place_us: f64,
    /// The same, each received map also decoded into a `GmMap` (what the agent fuses) \[µs\].
    pub zero_copy_us: f64,
    /// Mean wall time of one round over Unix sockets with bincode \[µs\].
    pub socket_us: f64,
}

impl BenchRow {
    /// How many times faster the zero-copy round is.
    #[must_use]
    pub fn speedup(&self) -> f64 {
        self.socket_us / self.zero_copy_us
    }
}

/// A failed benchmark.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// An iceoryx2 service or port failed.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// A socket of the baseline failed.
    #[error("baseline socket: {0}")]
    Socket(#[from] std::io::Error),
    /// A peer's map did not arrive within the deadline.
    #[error("vehicle {0}: a peer's map did not arrive within the deadline")]
    Timeout(usize),
    /// A received buffer failed validation (a bug in the benchmark).
    #[error("vehicle {0}: received an invalid map")]
    Invalid(usize),
    /// Fewer than two vehicles, or a size of zero.
    #[error("bench needs at least 2 vehicles and sizes ≥ 1")]
    Options,
}

/// A deterministic map of `n` components for vehicle `id`.
#[must_use]
pub fn bench_map(id: usize, n: usize) -> GmMap {
    let comps = (0..n)
        .map(|k| {
            let x = k as f64;
            Component::new(0.5 + 1e-6 * x, Vector2::new(x, id as f64), Matrix2::new(2.0, 0.1, 0.1, 1.0 + 1e-9 * x))
        })
        .collect();
    GmMap { components: comps, delta: 1e-4, viewpoint: None }
}

const DEADLINE: Duration = Duration::from_secs(30);
const WARMUP: usize = 3;

/// Runs the benchmark over every size.
pub fn bench_rounds(opts: &BenchOptions) -> Result<Vec<BenchRow>, BenchError> {
    if opts.vehicles < 2 || opts.sizes.contains(&0) {
        return Err(BenchError::Options);
    }
    let mut rows = Vec::new();
    for &size in &opts.sizes {
        let rounds = (opts.component_budget / size).clamp(3, 5_000);
        let in_place_us = zero_copy(opts.vehicles, size, rounds, false)?;
        let zero_copy_us = zero_copy(opts.vehicles, size, rounds, true)?;
        let socket_us = sockets(opts.vehicles, size, rounds)?;
        rows.push(BenchRow { components: size, rounds, in_place_us, zero_copy_us, socket_us });
    }
    Ok(rows)
}

/// A plain-text table of the rows.
#[must_use]
pub fn table(rows: &[BenchRow], vehicles: usize) -> String {
    let mut s = format!(
        "consensus round, {vehicles} vehicles, complete graph, no fusion math (mean µs per round)\n\
         {:>10} {:>7} {:>14} {:>14} {:>14} {:>8} {:>8}\n",
        "components", "rounds", "iox2 in place", "iox2 decoded", "socket+bincode", "speedup", "in place"
    );
    for r in rows {
        s += &format!(
            "{:>10} {:>7} {:>14.1} {:>14.1} {:>14.1} {:>7.2}x {:>7.2}x\n",
            r.components,
            r.rounds,
            r.in_place_us,
            r.zero_copy_us,
            r.socket_us,
            r.speedup(),
            r.socket_us / r.in_place_us
        );
    }
    s += "speedup: socket+bincode / iox2 decoded; in place: socket+bincode / iox2 in place\n";
    s
}

fn bench_plan(vehicles: usize, size: usize) -> Plan {
    Plan {
        run_id: crate::launch::fresh_run_id(),
        vehicles,
        steps: 1,
        consensus_steps: 1,
        seed: 0,
        estimator: EstimatorSpec::StandIn { components: 0 },
        topology: TopologySpec::Complete,
        weights: dmv_agent::WeightRule::Metropolis,
        limits: Limits { max_components: size, initial_slice_len: size, subscriber_buffer: 4 },
        deadlines: Deadlines::default(),
        record: false,
    }
}

/// Mean µs per round over iceoryx2, measured by vehicle 0; `decode` also copies every received
/// map into a `GmMap`.
fn zero_copy(n: usize, size: usize, rounds: usize, decode: bool) -> Result<f64, BenchError> {
    let plan = Arc::new(bench_plan(n, size));
    crate::preflight::preflight(&plan)
        .map_err(|e| ServiceError::Open { name: "bench".into(), detail: e.to_string() })?;
    let start = Arc::new(Barrier::new(n));
    let end = Arc::new(Barrier::new(n));
    let handles: Vec<_> = (0..n)
        .map(|id| {
            let (plan, start, end) = (plan.clone(), start.clone(), end.clone());
            std::thread::spawn(move || zero_copy_vehicle(&plan, id, rounds, decode, &start, &end))
        })
        .collect();
    let mut out = 0.0;
    for (id, h) in handles.into_iter().enumerate() {
        let r = h.join().map_err(|_| BenchError::Invalid(id))??;
        if id == 0 {
            out = r;
        }
    }
    crate::preflight::remove_run_leftovers(plan.run_id);
    Ok(out)
}

fn zero_copy_vehicle(
    plan: &Plan,
    id: usize,
    rounds: usize,
    decode: bool,
    start: &Barrier,
    end: &Barrier,
) -> Result<f64, BenchError> {
    let n = plan.vehicles;
    let node = create_node(&format!("bench-{id}"), &plan.iceoryx_config())?;
    let (name, f, ev) = map_service(&node, plan, id)?;
    let publisher = map_publisher(&name, &f, plan)?;
    let notifier = port(&name, ev.notifier_builder().create())?;
    let mut peers = Vec::new();
    for j in (0..n).filter(|&j| j != id) {
        let (pn, pf, pev) = map_service(&node, plan, j)?;
        let sub = port(&pn, pf.subscriber_builder().create())?;
        let listener = port(&pn, pev.listener_builder().create())?;
        peers.push((j, pn, pf, sub, listener));
    }
    let waitset = port("waitset", WaitSetBuilder::new().create::<Svc>())?;
    let mut guards = Vec::new();
    for p in &peers {
        guards.push(port(&p.1, waitset.attach_notification(&p.4))?);
    }
    let map = bench_map(id, plan.limits.max_components);
    let all: Vec<u32> = (0..n as u32).collect();
    // maps of a round a fast peer already sent, kept until that round
    let mut early: BTreeMap<(usize, u32), Option<GmMap>> = BTreeMap::new();
    start.wait();
    let mut t0 = Instant::now();
    for r in 0..(rounds + WARMUP) as u32 {
        if r == WARMUP as u32 {
            t0 = Instant::now();
        }
        let mut s = port(&name, publisher.loan_slice_uninit(map.len()))?;
        *s.user_header_mut() = wire::header_for(&map, plan.wire_format().algorithm, plan.run_id, id as u32, 0, r, 0);
        port(&name, s.write_from_fn(|k| wire::encode_component(&map.components[k])).send())?;
        port(&name, notifier.notify())?;
        let mut got = 0;
        let deadline = Instant::now() + DEADLINE;
        loop {
            for (j, pn, _, sub, listener) in &peers {
                port(pn, listener.try_wait(|_| {}))?;
                while let Some(s) = port(pn, sub.receive())? {
                    let h = s.user_header();
                    let exp = Expectation {
                        run_id: plan.run_id,
                        step: 0,
                        iteration: h.iteration,
                        owner: *j as u32,
                        neighbours: &all,
                        capacity: plan.limits.max_components,
                        format: plan.wire_format(),
                    };
                    wire::validate(h, s.payload(), &exp).map_err(|_| BenchError::Invalid(id))?;
                    early.insert((*j, h.iteration), decode.then(|| wire::decode_map(h, s.payload())));
                }
            }
            for (j, ..) in &peers {
                if early.remove(&(*j, r)).is_some() {
                    got += 1;
                }
            }
            if got == peers.len() {
                break;
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(BenchError::Timeout(id));
            }
            port(
                "waitset",
                waitset.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, deadline - now),
            )?;
        }
    }
    let us = t0.elapsed().as_secs_f64() * 1e6 / rounds as f64;
    // a publisher that goes away takes its undelivered samples with it: leave together
    end.wait();
    drop(guards);
    Ok(us)
}

/// Mean µs per round over Unix sockets, measured by vehicle 0.
fn sockets(n: usize, size: usize, rounds: usize) -> Result<f64, BenchError> {
    // one socket pair per unordered pair of vehicles
    let mut ends: Vec<Vec<(usize, UnixStream)>> = (0..n).map(|_| Vec::new()).collect();
    for i in 0..n {
        for j in i + 1..n {
            let (a, b) = UnixStream::pair()?;
            ends[i].push((j, a));
            ends[j].push((i, b));
        }
    }
    let start = Arc::new(Barrier::new(n));
    let handles: Vec<_> = ends
        .into_iter()
        .enumerate()
        .map(|(id, links)| {
            let start = start.clone();
            std::thread::spawn(move || socket_vehicle(id, size, rounds, links, &start))
        })
        .collect();
    let mut out = 0.0;
    for (id, h) in handles.into_iter().enumerate() {
        let r = h.join().map_err(|_| BenchError::Invalid(id))??;
        if id == 0 {
            out = r;
        }
    }
    Ok(out)
}

fn socket_vehicle(
    id: usize,
    size: usize,
    rounds: usize,
    links: Vec<(usize, UnixStream)>,
    start: &Barrier,
) -> Result<f64, BenchError> {
    let cfg = bincode::config::standard();
    let map = bench_map(id, size);
    // a reader thread per link forwards whole messages, so writers never block each other
    let (tx, rx) = mpsc::channel::<std::io::Result<Vec<u8>>>();
    let mut writers = Vec::new();
    for (_, s) in links {
        let mut r = s.try_clone()?;
        let tx = tx.clone();
        std::thread::spawn(move || loop {
            let mut len = [0u8; 8];
            let msg = r.read_exact(&mut len).and_then(|()| {
                let mut buf = vec![0u8; u64::from_le_bytes(len) as usize];
                r.read_exact(&mut buf).map(|()| buf)
            });
            // EOF once the peer is done: everything it sent has been forwarded by then
            let Ok(msg) = msg else { return };
            if tx.send(Ok(msg)).is_err() {
                return;
            }
        });
        writers.push(s);
    }
    drop(tx);
    let mut early: BTreeMap<u32, usize> = BTreeMap::new();
    start.wait();
    let mut t0 = Instant::now();
    for r in 0..(rounds + WARMUP) as u32 {
        if r == WARMUP as u32 {
            t0 = Instant::now();
        }
        let bytes = bincode::serde::encode_to_vec((r, id as u32, &map), cfg)
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string()))?;
        for w in &mut writers {
            w.write_all(&(bytes.len() as u64).to_le_bytes())?;
            w.write_all(&bytes)?;
        }
        while early.get(&r).copied().unwrap_or(0) < writers.len() {
            let buf = rx.recv_timeout(DEADLINE).map_err(|_| BenchError::Timeout(id))??;
            let ((round, _from, m), _): ((u32, u32, GmMap), usize) = bincode::serde::decode_from_slice(&buf, cfg)
                .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string()))?;
            if m.len() != size {
                return Err(BenchError::Invalid(id));
            }
            *early.entry(round).or_default() += 1;
        }
        early.remove(&r);
    }
    let us = t0.elapsed().as_secs_f64() * 1e6 / rounds as f64;
    for w in &writers {
        let _ = w.shutdown(std::net::Shutdown::Both);
    }
    Ok(us)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_maps_are_valid_wire_maps() {
        let m = bench_map(3, 50);
        wire::check_encodable(&m, 50).unwrap();
        let w: Vec<_> = m.components.iter().map(wire::encode_component).collect();
        let format = wire::WireFormat { algorithm: wire::STANDIN_ALGORITHM, kind: wire::MapKind::Gaussian };
        let h = wire::header_for(&m, format.algorithm, 1, 3, 0, 0, 0);
        assert_eq!(wire::validate_contents(&h, &w, 50, format), Ok(()));
    }

    #[test]
    fn both_transports_complete_small_rounds() {
        let rows = bench_rounds(&BenchOptions { vehicles: 3, sizes: vec![7], component_budget: 35 }).unwrap();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].rounds, 5);
        assert!(rows[0].in_place_us > 0.0 && rows[0].zero_copy_us > 0.0 && rows[0].socket_us > 0.0);
        assert!(table(&rows, 3).contains("speedup"));
        assert!(matches!(bench_rounds(&BenchOptions { vehicles: 1, ..Default::default() }), Err(BenchError::Options)));
    }
}
