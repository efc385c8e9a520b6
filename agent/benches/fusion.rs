//! Map fusion cost (Section VI-A): the x-windowed gate of `fuse_pair` against the full J×J
//! double loop of Algorithm 3 (`fuse_pair_reference`), measured in the same run, and one
//! vehicle's consensus iteration over M = 100 particle maps (`Neighbourhood`).
//!
//! Maps mimic the paper's simulation: landmarks in a 900 m × 900 m square, covariances of a few
//! m². The neighbour shares 2/3 of the landmarks (perturbed, so they are fused, not copied by
//! Remark 4) and has 1/3 of its own; the particle maps are perturbations of the same map
//! (`neighbourhood_100_particles`: every component perturbed, nothing shared) or share 95 % of
//! its components bit for bit (`shared_components_100_particles`: `fuse_many` against `fuse`).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use dmv_agent::fusion::{fuse_pair, fuse_pair_reference, FusionConfig, Neighbourhood, Sight, View};
use dmv_agent::models::Pose;
use dmv_agent::{Component, FilterConfig, GmMap};
use nalgebra::{Matrix2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

const DELTA: f64 = 85.0 / (900.0 * 900.0);

fn landmark(rng: &mut ChaCha8Rng) -> Component {
    let (a, c) = (rng.random_range(0.5..4.0), rng.random_range(0.5..4.0));
    let b = rng.random_range(-0.5..0.5) * f64::sqrt(a * c);
    Component::new(
        rng.random_range(0.5..1.0),
        Vector2::new(rng.random_range(0.0..900.0), rng.random_range(0.0..900.0)),
        Matrix2::new(a, b, b, c),
    )
}

fn perturbed(c: &Component, rng: &mut ChaCha8Rng) -> Component {
    let mut p = *c;
    p.mean += Vector2::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5));
    p.weight *= rng.random_range(0.8..1.2);
    p
}

/// (own, neighbour) with `j` components each.
fn pair_of_maps(j: usize, rng: &mut ChaCha8Rng) -> (GmMap, GmMap) {
    let shared: Vec<Component> = (0..2 * j / 3).map(|_| landmark(rng)).collect();
    let mut own: Vec<Component> = shared.clone();
    let mut other: Vec<Component> = shared.iter().map(|c| perturbed(c, rng)).collect();
    own.extend((own.len()..j).map(|_| landmark(rng)));
    other.extend((other.len()..j).map(|_| landmark(rng)));
    (
        GmMap { components: own, delta: DELTA, viewpoint: None },
        GmMap { components: other, delta: DELTA, viewpoint: None },
    )
}

fn bench_pair(c: &mut Criterion) {
    let cfg = FusionConfig::from(&FilterConfig::default());
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut group = c.benchmark_group("fuse_pair");
    for j in [50usize, 300] {
        let (own, other) = pair_of_maps(j, &mut rng);
        assert_eq!(fuse_pair(&own, 0.5, &other, &cfg), fuse_pair_reference(&own, 0.5, &other, &cfg));
        group.bench_with_input(BenchmarkId::new("windowed", j), &j, |b, _| {
            b.iter(|| fuse_pair(black_box(&own), 0.5, black_box(&other), &cfg))
        });
        group.bench_with_input(BenchmarkId::new("quadratic", j), &j, |b, _| {
            b.iter(|| fuse_pair_reference(black_box(&own), 0.5, black_box(&other), &cfg))
        });
    }
    group.finish();
}

fn bench_neighbourhood(c: &mut Criterion) {
    let cfg = FusionConfig::from(&FilterConfig::default());
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut group = c.benchmark_group("neighbourhood_100_particles");
    group.sample_size(20);
    for j in [50usize, 300] {
        let (own, other) = pair_of_maps(j, &mut rng);
        let particles: Vec<GmMap> = (0..100)
            .map(|_| GmMap {
                components: own.components.iter().map(|c| perturbed(c, &mut rng)).collect(),
                delta: DELTA,
                viewpoint: None,
            })
            .collect();
        // One neighbour (π^rr = π^rs = ½) and, in steady state, the same map again (Remark 4).
        group.bench_with_input(BenchmarkId::new("one_neighbour", j), &j, |b, _| {
            b.iter(|| {
                let n = Neighbourhood::new(0.5, &[(0.5, black_box(&other))], cfg);
                particles.iter().map(|p| n.fuse(p).len()).sum::<usize>()
            })
        });
        group.bench_with_input(BenchmarkId::new("one_neighbour_in_consensus", j), &j, |b, _| {
            b.iter(|| {
                let n = Neighbourhood::new(0.5, &[(0.5, black_box(&own))], cfg);
                (0..100).map(|_| n.fuse(black_box(&own)).len()).sum::<usize>()
            })
        });
    }
    group.finish();
}

/// M = 100 particle maps that share most components bit for bit, as resampled particles do
/// outside their field of view: each holds the common map with 5 % of its components
/// perturbed. `fuse_many` (per-component work shared between maps) against `fuse` map by map,
/// on the same maps in the same run.
fn bench_shared(c: &mut Criterion) {
    let cfg = FusionConfig::from(&FilterConfig::default());
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let mut group = c.benchmark_group("shared_components_100_particles");
    group.sample_size(20);
    for j in [50usize, 300] {
        let (own, other) = pair_of_maps(j, &mut rng);
        let particles: Vec<GmMap> = (0..100)
            .map(|_| GmMap {
                components: own
                    .components
                    .iter()
                    .map(|c| if rng.random_range(0.0..1.0) < 0.05 { perturbed(c, &mut rng) } else { *c })
                    .collect(),
                delta: DELTA,
                viewpoint: None,
            })
            .collect();
        let slices: Vec<&[Component]> = particles.iter().map(|p| &p.components[..]).collect();
        let n = Neighbourhood::new(0.5, &[(0.5, &other)], cfg);
        assert_eq!(n.fuse_many(&slices, DELTA), particles.iter().map(|p| n.fuse(p)).collect::<Vec<_>>());
        group.bench_with_input(BenchmarkId::new("fuse_each", j), &j, |b, _| {
            b.iter(|| particles.iter().map(|p| n.fuse(black_box(p)).len()).sum::<usize>())
        });
        // On one thread, to compare like with like (`fuse_each` is sequential).
        let one_thread = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("a thread pool");
        group.bench_with_input(BenchmarkId::new("fuse_many_one_thread", j), &j, |b, _| {
            b.iter(|| {
                one_thread.install(|| n.fuse_many(black_box(&slices), DELTA).iter().map(GmMap::len).sum::<usize>())
            })
        });
    }
    group.finish();
}

/// The collective-field-of-view test of a scoped fusion (Remark 4) on one 400-component map of
/// the paper's area, two vehicles 100 m apart facing each other with paper-sim's half disc of
/// 150 m: the prepared [`View`] against [`Sight::sees`] (`atan2` and `hypot` for every point in
/// range), on the same points in the same run. Both give the same answers (asserted).
fn bench_scope(c: &mut Criterion) {
    let f = FilterConfig::default();
    let sight = Sight { sensor: f.sensor, fov: f.fov };
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (a, b) = (Pose::new(400.0, 450.0, 0.0), Pose::new(500.0, 450.0, std::f64::consts::PI));
    // half the points within 200 m of the pair, as a vehicle's map is around where it has been
    let points: Vec<Vector2<f64>> = (0..400)
        .map(|i| {
            if i % 2 == 0 {
                Vector2::new(rng.random_range(250.0..650.0), rng.random_range(250.0..650.0))
            } else {
                Vector2::new(rng.random_range(0.0..900.0), rng.random_range(0.0..900.0))
            }
        })
        .collect();
    let (va, vb) = (View::new(sight, a), View::new(sight, b));
    let full = |m: &Vector2<f64>| sight.sees(&a, m) || sight.sees(&b, m);
    let fast = |m: &Vector2<f64>| va.sees(m) || vb.sees(m);
    assert!(points.iter().all(|m| full(m) == fast(m)));
    let mut group = c.benchmark_group("collective_fov_400_points");
    group.bench_function("view", |bch| bch.iter(|| black_box(&points).iter().filter(|m| fast(m)).count()));
    group.bench_function("full_test", |bch| bch.iter(|| black_box(&points).iter().filter(|m| full(m)).count()));
    group.finish();
}

criterion_group!(benches, bench_pair, bench_neighbourhood, bench_shared, bench_scope);
criterion_main!(benches);
