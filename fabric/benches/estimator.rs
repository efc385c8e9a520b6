//! Criterion benches of the estimator on a realistic state: the paper-sim team after 300 steps
//! with L = 1, then one vehicle's local step (all M particles), its EAP estimate (9) against the
//! reference reduction (what MRCLAM and Victoria Park broadcast), the estimate's summing of
//! shared components (through the runs consecutive particle maps share, against a table lookup
//! per component), its broadcast as configured (paper-sim: the MAP map), one fusion iteration
//! (in place, and copying), and the choice of its imports (`[filter.fusion_import]`) alone.
//! Run with `cargo bench -p dmv-fabric --bench estimator`.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};

/// The allocator of the `dmvslam` binary, so that the benches time what it runs.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;
use dmv_agent::consensus::metropolis_weights;
use dmv_agent::team::TeamInputs;
use dmv_agent::GmMap;
use dmv_fabric::inprocess::build_team;

fn bench(c: &mut Criterion) {
    let mut s = dmv_scenarios::load("paper-sim").expect("embedded scenario");
    let warm = 300.min(s.steps - 1);
    s.steps = warm + 1;
    let sim = dmv_scenarios::simulate(&s, 0);
    let mut team = build_team(&s, 0, 1, &dmv_scenarios::simulate(&s, 0).initial_scans);
    for st in &sim.steps[..warm] {
        let controls: Vec<_> = st.vehicles.iter().map(|v| v.odometry).collect();
        let scans: Vec<_> = st.vehicles.iter().map(|v| v.measurements.clone()).collect();
        team.step(&TeamInputs { controls: &controls, scans: &scans, edges: &st.edges });
    }
    let next = &sim.steps[warm];
    let v0 = team.vehicles()[0].clone();
    let control = next.vehicles[0].odometry;
    let scan = next.vehicles[0].measurements.clone();
    let mut g = c.benchmark_group("paper-sim");
    g.bench_function("local_step_vehicle0", |b| {
        b.iter_batched(|| v0.clone(), |mut v| v.step(&control, &scan), BatchSize::LargeInput)
    });
    // The EAP estimate (9): shared components summed before reducing, against
    // reducing every particle map's copy (`eap_mixture_reference`, the previous code).
    let held = v0.held_maps();
    let reducer = v0.config().reducer;
    g.bench_function("map_estimate_vehicle0", |b| b.iter(|| dmv_agent::gm::eap_mixture(&held, &reducer)));
    // What the vehicle broadcasts as configured (paper-sim: the MAP particle's map,
    // `broadcast_estimate = "map"`), against the EAP mixture above that it sent before.
    g.bench_function("broadcast_vehicle0", |b| b.iter(|| v0.broadcast_map()));
    g.bench_function("map_estimate_vehicle0_reference", |b| {
        b.iter(|| dmv_agent::gm::eap_mixture_reference(&held, &reducer))
    });
    // Its first part, the summing of the shared components: through the runs consecutive maps
    // share position by position, against one table lookup per component.
    g.bench_function("sum_shared_vehicle0_runs", |b| b.iter(|| dmv_agent::gm::sum_identical_maps(&held)));
    g.bench_function("sum_shared_vehicle0_table", |b| b.iter(|| dmv_agent::gm::sum_identical_maps_reference(&held)));
    // Fusion with every other vehicle as a neighbour (full connection: the worst case), on the
    // maps they broadcast: scoped to the collective field of view of each pair (Remark 4, the
    // default), and the same maps without their viewpoints, which fuses the whole maps.
    let n = team.vehicles().len();
    let edges: Vec<(usize, usize)> = (0..n).flat_map(|a| (a + 1..n).map(move |b| (a, b))).collect();
    let w = metropolis_weights(n, &edges).expect("valid graph");
    let maps: Vec<GmMap> = team.vehicles().iter().map(|v| v.broadcast_map()).collect();
    let whole: Vec<GmMap> = maps.iter().map(|m| GmMap { viewpoint: None, ..m.clone() }).collect();
    for (name, maps) in
        [("fusion_vehicle0_all_neighbours", &maps), ("fusion_vehicle0_all_neighbours_whole_map", &whole)]
    {
        let nbs: Vec<(f64, &GmMap)> = w.neighbours[0].iter().map(|&(s, wt)| (wt, &maps[s])).collect();
        // From a vehicle holding its maps alone, as in a run: each is fused in its own buffer.
        g.bench_function(name, |b| {
            b.iter_batched(|| v0.unshared(), |mut v| v.fuse(w.own[0], &nbs), BatchSize::LargeInput)
        });
    }
    // The baseline of the in-place fusion: the same fusion from a clone, whose maps `v0` still
    // holds, so every map is copied before it is fused (with no spare capacity, so appending
    // the fused part may copy it once more, which the copying code before did not). Its
    // neighbours, the scoped maps, are also those of the imports bench below.
    let nbs: Vec<(f64, &GmMap)> = w.neighbours[0].iter().map(|&(s, wt)| (wt, &maps[s])).collect();
    g.bench_function("fusion_vehicle0_all_neighbours_copying", |b| {
        b.iter_batched(|| v0.clone(), |mut v| v.fuse(w.own[0], &nbs), BatchSize::LargeInput)
    });
    // The part of the scoped fusion that decides the imports (`[filter.fusion_import]`): the
    // neighbours' confirmed landmarks outside each collective field of view gated against the
    // MAP map, on the same neighbourhood `Vehicle::fuse` builds.
    let cfg = dmv_agent::fusion::FusionConfig::from(v0.config());
    g.bench_function("fusion_imports_vehicle0_all_neighbours", |b| {
        b.iter(|| {
            let nb = dmv_agent::fusion::Neighbourhood::viewed_from(Some(v0.pose_estimate()), w.own[0], &nbs, cfg);
            nb.imports(&v0.landmark_map().components)
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
