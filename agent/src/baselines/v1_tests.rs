//! Tests of DMV-PHD-SLAM-V1: the grid prior against hand-worked values, the missed-detection
//! scaling of a grid component in view, Remark 4 on untouched grids, determinism. The straight
//! drive past a single landmark is in `drive_tests.rs` with the other baselines.

use super::*;
use crate::baselines::estimator::TeamEstimator;
use crate::baselines::team::DistributedTeam;

const PAPER_AREA: GridArea = GridArea { min_x: 0.0, max_x: 900.0, min_y: 0.0, max_y: 900.0 };

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs())
}

/// The paper's grid on paper-sim: 900 / 5 = 180 bins per axis, 32 400 components of weight
/// ρ b² = 85/900² · 25 = 2.623457e-3 and covariance β b²/12 I = 1.8 · 25/12 I = 3.75 I, so the
/// flat prior integrates to 32 400 · 25 · 85 / 810 000 = 85 landmarks.
#[test]
fn paper_grid_integrates_to_the_expected_landmark_count() {
    let f = FilterConfig::default();
    let g = Grid::new(&PAPER_AREA, &GridConfig::of_filter(&f)).unwrap();
    assert_eq!(g.dims(), (180, 180));
    assert_eq!(g.len(), 32_400);
    assert!(close(g.weight(), 2.623_456_790_123_457e-3, 1e-12), "{}", g.weight());
    assert_eq!(g.cov(), Matrix2::identity() * 3.75);
    assert!(close(g.integral(), 85.0, 1e-12), "{}", g.integral());
    // bin centres: the first and the last, x-major order
    assert_eq!(g.component(0).mean, Vector2::new(2.5, 2.5));
    assert_eq!(g.component(1).mean, Vector2::new(2.5, 7.5));
    assert_eq!(g.component(32_399).mean, Vector2::new(897.5, 897.5));
}

/// In the interior the grid sums to `ρ θ(x) θ(y)`, by Poisson summation of a lattice of
/// Gaussians of variance s² b² (s² = β/12 = 0.15): `θ(u) = 1 + 2 Σ_k e^(−2π² k² s²) cos(2π k u)`,
/// u the offset in bins from a centre. θ(0) = 1.103561, θ(½) = 0.896468: the PHD is 1.21785 ρ
/// at bin centres, 0.80365 ρ at bin corners and 0.98931 ρ at edge midpoints (ρ = Δ = 85/900²).
#[test]
fn paper_grid_is_flat_to_the_poisson_sum() {
    let f = FilterConfig::default();
    let g = Grid::new(&PAPER_AREA, &GridConfig::of_filter(&f)).unwrap();
    let rho = f.delta;
    for (point, factor) in [
        (Vector2::new(452.5, 452.5), 1.217_846_67),
        (Vector2::new(450.0, 450.0), 0.803_654_58),
        (Vector2::new(450.0, 452.5), 0.989_306_85),
    ] {
        // components beyond 40 m add less than e^(−40²/7.5) relative
        let d = g.density_at(&point, 40.0);
        assert!(close(d, factor * rho, 1e-7), "{point:?}: {} ρ", d / rho);
    }
}

#[test]
fn partial_bins_and_bad_parameters() {
    let cfg = GridConfig { bin: 5.0, beta: 1.8, density: 1e-4 };
    let g = Grid::new(&GridArea { min_x: -10.0, max_x: 12.0, min_y: 0.0, max_y: 5.0 }, &cfg).unwrap();
    assert_eq!(g.dims(), (5, 1), "22 m = 4 bins and a partial one");
    let area = PAPER_AREA;
    let e = Grid::new(&area, &GridConfig { beta: 0.0, ..cfg }).unwrap_err();
    assert_eq!(e.field, "beta");
    assert!(e.to_string().contains("beta"), "{e}");
    assert_eq!(Grid::new(&area, &GridConfig { bin: f64::NAN, ..cfg }).unwrap_err().field, "bin");
    assert_eq!(Grid::new(&area, &GridConfig { density: -1.0, ..cfg }).unwrap_err().field, "density");
    assert_eq!(Grid::new(&area, &GridConfig { bin: 0.01, ..cfg }).unwrap_err().field, "bin");
    let flat = GridArea { max_y: 0.0, ..area };
    assert_eq!(Grid::new(&flat, &cfg).unwrap_err().field, "area.y");
}

#[test]
fn untouched_and_cell_index_recognise_only_grid_components() {
    let g = Grid::new(&PAPER_AREA, &GridConfig::of_filter(&FilterConfig::default())).unwrap();
    for k in [0, 181, 32_399] {
        assert_eq!(g.untouched_index(&g.component(k)), Some(k));
    }
    let mut c = g.component(181);
    c.weight *= 0.02;
    assert_eq!(g.untouched_index(&c), None);
    assert_eq!(g.cell_index(&c), Some(181), "a scaled cell is still the cell");
    let mut c = g.component(181);
    c.mean.x += 1e-9;
    assert_eq!(g.untouched_index(&c), None);
    assert_eq!(g.cell_index(&c), None);
    let mut c = g.component(181);
    c.cov[(0, 1)] = 1e-12;
    c.cov[(1, 0)] = 1e-12;
    assert_eq!(g.cell_index(&c), None);
}

/// A small world around the origin, for vehicles in the tests.
fn small() -> (FilterConfig, Arc<Grid>) {
    let f = FilterConfig { particles: 8, ..FilterConfig::default() };
    let area = GridArea { min_x: -200.0, max_x: 300.0, min_y: -200.0, max_y: 200.0 };
    (f.clone(), Arc::new(Grid::new(&area, &GridConfig::of_filter(&f)).unwrap()))
}

/// V1 takes the scenario's broadcast frame variance but not its broadcast estimate (paper-sim:
/// 4 m², the MAP map): against a vehicle built from the plain configuration, on the same seed
/// and scan, its broadcast holds the same components (same EAP estimate), each landmark's
/// covariance 4 I wider and each grid cell's unchanged.
#[test]
fn v1_broadcast_widens_its_landmarks_not_its_grid_cells() {
    let (f, grid) = small();
    let wide = FilterConfig { broadcast_frame_variance: 4.0, broadcast_estimate: Some(EstimateKind::Map), ..f.clone() };
    let cfg = v1_filter_config(&wide, &grid);
    assert_eq!((cfg.broadcast_frame_variance, cfg.broadcast_estimate), (4.0, None));
    assert_eq!(FilterConfig { broadcast_frame_variance: 0.0, ..cfg }, v1_filter_config(&f, &grid));
    let pose = Pose::new(0.0, 0.0, 0.0);
    let mut a = V1Vehicle::new(0, &f, Arc::clone(&grid), pose, 3);
    let mut b = V1Vehicle::new(0, &wide, Arc::clone(&grid), pose, 3);
    let z = [Measurement::new(40.0, 0.2)];
    a.observe_initial(&z);
    b.observe_initial(&z);
    let (sa, sb) = (a.broadcast_map(), b.broadcast_map());
    assert_eq!((sa.components.len(), sa.viewpoint, sa.delta), (sb.components.len(), sb.viewpoint, sb.delta));
    let (mut cells, mut landmarks) = (0, 0);
    for (ca, cb) in sa.components.iter().zip(&sb.components) {
        assert_eq!((ca.weight, ca.mean), (cb.weight, cb.mean));
        if ca.cov == grid.cov() {
            cells += 1;
            assert_eq!(cb.cov, grid.cov());
        } else {
            landmarks += 1;
            assert_eq!(cb.cov, ca.cov + Matrix2::identity() * 4.0);
        }
    }
    assert!(cells > 0 && landmarks > 0, "{cells} cells, {landmarks} landmarks");
}

/// One step with an empty scan: every particle's grid component 50 m ahead (in view) becomes
/// `(1 − P_D) ρ b² N(c, 3.75 I)` = 0.02 · 2.623457e-3 = 5.246914e-5, unmoved; those behind the
/// vehicle and beyond the 150 m range stay untouched grid components; Δ is 0.
#[test]
fn grid_component_in_view_without_detection_is_scaled_by_one_minus_pd() {
    let (f, grid) = small();
    let mut v = V1Vehicle::new(0, &f, Arc::clone(&grid), Pose::new(0.0, 2.5, 0.0), 5);
    assert_eq!(v.vehicle().config().delta, 0.0);
    assert_eq!(v.untouched_grid(), grid.len());
    v.local_step(&Control::new(1.0, 0.0), &Scan::unlabelled(&[])).unwrap();
    let ahead = Vector2::new(52.5, 2.5);
    let behind = Vector2::new(-52.5, 2.5);
    let far = Vector2::new(252.5, 2.5);
    for p in v.vehicle().particles() {
        let find = |m: &Vector2<f64>| p.map.iter().find(|c| c.mean == *m).copied();
        let a = find(&ahead).expect("the component ahead is kept (5.2e-5 ≥ T_P)");
        assert!(close(a.weight, 5.246_913_580_246_913e-5, 1e-12), "{}", a.weight);
        assert_eq!(a.cov, grid.cov());
        for m in [behind, far] {
            let c = find(&m).unwrap();
            assert!(grid.untouched_index(&c).is_some(), "{c:?}");
        }
    }
    // the half disc of 150 m ahead holds ~π 150²/2 / 25 ≈ 1 414 bins; they are all touched
    let touched = grid.len() - v.untouched_grid();
    assert!((1_300..1_550).contains(&touched), "{touched} grid components touched");
    // a second miss: 0.02² ρ b² = 1.05e-6 < T_P = 1e-5, pruned
    v.local_step(&Control::new(1.0, 0.0), &Scan::unlabelled(&[])).unwrap();
    let best = &v.vehicle().particles()[v.vehicle().best_particle()].map;
    assert!(best.iter().all(|c| c.mean != ahead), "missed twice, pruned");
}

/// Remark 4: two vehicles that have seen nothing hold the same grid; fusing with the other's
/// broadcast copies every component (distance (45) is 0) and the map is the grid bit for bit.
/// The EAP estimate of a fresh vehicle is the grid too (the per-cell sum of identical
/// components is exact: weight M · (1/M) · ρ b²).
#[test]
fn remark4_copies_untouched_grids_unchanged() {
    let (f, grid) = small();
    let mut a = V1Vehicle::new(0, &f, Arc::clone(&grid), Pose::new(0.0, 0.0, 0.0), 1);
    let b = V1Vehicle::new(1, &f, Arc::clone(&grid), Pose::new(50.0, 0.0, 0.0), 2);
    let msg = b.broadcast_map();
    assert_eq!(msg.len(), grid.len());
    for (m, g) in msg.components.iter().zip(grid.components()) {
        assert!(close(m.weight, g.weight, 1e-12) && m.mean == g.mean && m.cov == g.cov);
    }
    a.fuse(0.5, &[(0.5, &msg)]);
    for p in a.vehicle().particles() {
        assert_eq!(p.map.len(), grid.len());
        assert!(p.map.iter().all(|c| grid.untouched_index(c).is_some()));
    }
}

/// Vehicle 0 at the origin facing +x after two 1 m steps with empty scans: the sector ahead of
/// it is explored and empty.
fn explorer_of_two_empty_scans(f: &FilterConfig, grid: &Arc<Grid>) -> V1Vehicle {
    let mut explorer = V1Vehicle::new(0, f, Arc::clone(grid), Pose::new(0.0, 0.0, 0.0), 1);
    for _ in 0..2 {
        explorer.local_step(&Control::new(1.0, 0.0), &Scan::unlabelled(&[])).unwrap();
    }
    explorer
}

/// The weight of a paper-sim grid cell (ρ b² = 85/900² · 25) fused once with π = ½ against
/// the floor `f = T_P / b²` = 1e-5 / 25 = 4e-7 m⁻² of a neighbour that pruned its cell there
/// ([`crate::fusion::FlatPrior::fused_cell`]): `b² f (√(1 + ρ/f) − 1)` = 1e-5 · (√263.345679 − 1)
/// = 1.522793e-4, 0.058 of the cell.
const CELL_AT_THE_FLOOR: f64 = 1.522_792_898_099_895_5e-4;

/// After one vehicle has explored, fusion transfers the explored state: the other vehicle's
/// grid components where only the explorer has looked are unmatched, and the explorer's density
/// there is at most the floor its pruning leaves (`T_P / b²`), so they are lowered to the
/// geometric mean with it and stay flat cells (same mean and covariance); untouched grids
/// elsewhere are copied.
#[test]
fn fusion_lowers_the_grid_to_the_floor_where_the_neighbour_has_explored() {
    let (f, grid) = small();
    let explorer = explorer_of_two_empty_scans(&f, &grid);
    let mut other = V1Vehicle::new(1, &f, Arc::clone(&grid), Pose::new(0.0, 0.0, std::f64::consts::PI), 2);
    let before = other.untouched_grid();
    other.fuse(0.5, &[(0.5, &explorer.broadcast_map())]);
    let after = other.untouched_grid();
    let lost = before - after;
    assert!((1_300..1_550).contains(&lost), "{lost} grid components changed by fusion");
    let best = &other.vehicle().particles()[other.vehicle().best_particle()].map;
    let explored: Vec<&Component> = best.iter().filter(|c| (c.mean - Vector2::new(60.0, 0.0)).norm() < 5.0).collect();
    assert_eq!(explored.len(), 4, "the four cells around (60, 0): {explored:?}");
    for c in explored {
        assert_eq!(c.cov, grid.cov(), "still a flat cell");
        assert!(close(c.weight, CELL_AT_THE_FLOOR, 1e-12), "{}", c.weight);
    }
    assert!(
        best.iter().any(|c| c.mean == Vector2::new(-52.5, 2.5) && c.weight == grid.weight()),
        "unexplored area copied"
    );
    // every particle holds the lowered cell; the EAP estimate sums them per cell (one component,
    // weights summing to 1 over the particles)
    let estimate = other.map_estimate();
    let at = Vector2::new(62.5, 2.5);
    let cells: Vec<&Component> = estimate.components.iter().filter(|c| c.mean == at).collect();
    assert_eq!(cells.len(), 1, "{cells:?}");
    assert!(close(cells[0].weight, CELL_AT_THE_FLOOR, 1e-12) && cells[0].cov == grid.cov(), "{:?}", cells[0]);
}

/// Where fusion lowered the grid, a landmark is born lighter: V1's births come from the grid
/// (Δ = 0, no (48 c)), and a cell's share of a detection is `w P_D q / (κ + Σ w P_D q)`, so the
/// odds `w / (1 − w)` of the birth are linear in the grid's level. The vehicle of the previous
/// test turns round and detects a landmark 60 m ahead, in the area the explorer emptied. Unfused
/// it births the landmark with about `P_D ρ r / (κ + P_D ρ r)` = 0.98 · 85/900² · 60 / (0.0075 +
/// 0.98 · 85/900² · 60) = 0.451 (the grid smoothed by the measurement's spread is ~ρ there, see
/// `paper_grid_is_flat_to_the_poisson_sum`); fused, the odds are 0.058 of that
/// ([`CELL_AT_THE_FLOOR`]), 0.047, to within 1 % (the cells' missed parts and the particles'
/// poses differ a little). A second detection makes it a landmark.
#[test]
fn a_landmark_where_fusion_lowered_the_grid_is_born_lighter() {
    let (f, grid) = small();
    let explorer = explorer_of_two_empty_scans(&f, &grid);
    let fresh = || V1Vehicle::new(1, &f, Arc::clone(&grid), Pose::new(0.0, 0.0, std::f64::consts::PI), 2);
    let mut fused = fresh();
    fused.fuse(0.5, &[(0.5, &explorer.broadcast_map())]);
    let mut unfused = fresh();
    let landmark = Vector2::new(60.0, 0.0);
    let weight_near = |v: &V1Vehicle| -> f64 {
        let best = &v.vehicle().particles()[v.vehicle().best_particle()].map;
        best.iter().filter(|c| (c.mean - landmark).norm() < 5.0).map(|c| c.weight).sum()
    };
    let z = [Measurement::new(60.0, 0.0)];
    for v in [&mut fused, &mut unfused] {
        // turn to face +x; the scan is taken at the new pose
        v.local_step(&Control::new(0.0, std::f64::consts::PI), &Scan::unlabelled(&z)).unwrap();
    }
    let born = weight_near(&unfused);
    assert!((0.39..0.51).contains(&born), "unfused: {born}");
    let odds = born / (1.0 - born) * CELL_AT_THE_FLOOR / grid.weight();
    let expected = odds / (1.0 + odds);
    let lighter = weight_near(&fused);
    assert!(close(lighter, expected, 0.01), "fused: {lighter} against {expected}");
    assert!(lighter < born / 8.0);
    fused.local_step(&Control::new(0.0, 0.0), &Scan::unlabelled(&z)).unwrap();
    assert!(weight_near(&fused) > 0.9, "seen twice: {}", weight_near(&fused));
    assert!(fused.landmarks().iter().any(|l| (l - landmark).norm() < 2.0));
}

/// Remark 4 in V1's fusion (Section VII-A): the broadcast carries the sender's pose estimate,
/// and an area the explorer emptied but neither vehicle sees now is outside their collective
/// field of view, so the other vehicle's grid there is left untouched, while the area both see
/// now, which the explorer emptied, is lowered to the floor as in
/// `fusion_lowers_the_grid_to_the_floor_where_the_neighbour_has_explored`.
#[test]
fn remark4_scope_keeps_the_grid_outside_both_fields_of_view() {
    let (f, grid) = small();
    let mut explorer = explorer_of_two_empty_scans(&f, &grid);
    // turn round on the spot: the explored sector ahead (x > 0) is now behind the explorer
    explorer.local_step(&Control::new(0.0, std::f64::consts::PI), &Scan::unlabelled(&[])).unwrap();
    let msg = explorer.broadcast_map();
    assert_eq!(msg.viewpoint, Some(explorer.vehicle().pose_estimate()));
    assert!(msg.viewpoint.unwrap().theta.cos() < -0.99);
    let mut other = V1Vehicle::new(1, &f, Arc::clone(&grid), Pose::new(0.0, 0.0, std::f64::consts::PI), 2);
    other.fuse(0.5, &[(0.5, &msg)]);
    let best = &other.vehicle().particles()[other.vehicle().best_particle()].map;
    let kept = Component { weight: grid.weight(), mean: Vector2::new(62.5, 2.5), cov: grid.cov() };
    assert!(best.contains(&kept), "the grid outside both fields of view is kept");
    let lowered = Component { weight: CELL_AT_THE_FLOOR, mean: Vector2::new(-62.5, 2.5), cov: grid.cov() };
    let near = best.iter().find(|c| c.mean == lowered.mean).expect("the cell is kept, lowered");
    assert!(close(near.weight, lowered.weight, 1e-12) && near.cov == lowered.cov, "{near:?}");
}

/// A landmark only the explorer holds, fused into a vehicle that still holds the flat grid
/// there, is the explorer's landmark powered to 1 − π and scaled by the grid's level to the
/// power π ((41) with Δ = ρ, [`crate::fusion::FlatPrior`]): the same mean bit for bit, not
/// moved towards the centre of the bin it lies in, covariance P/(1 − π). The other vehicle's
/// cells meet nothing but the floor in the one-landmark message and are lowered
/// ([`CELL_AT_THE_FLOOR`]), not moved either.
#[test]
fn a_transferred_landmark_keeps_its_mean_against_the_flat_grid() {
    let (f, grid) = small();
    let pose = Pose::new(0.0, 0.0, 0.0);
    // a landmark at the bin corner (40, 10): every cell centre is 3.54 m from it, beyond the
    // merge threshold T_M = 2.5 of a cell (3.06 m), so the reducer leaves it alone (a lowered
    // cell within reach would be merged in, moving the mean by the cell's ~1 % share)
    let z = [Measurement::new(1700f64.sqrt(), 0.25f64.atan())];
    let mut explorer = V1Vehicle::new(0, &f, Arc::clone(&grid), pose, 1);
    explorer.observe_initial(&z);
    explorer.local_step(&Control::new(0.0, 0.0), &Scan::unlabelled(&z)).unwrap();
    let msg = explorer.broadcast_map();
    let sent: Vec<&Component> = msg.components.iter().filter(|c| c.weight > 0.5).collect();
    assert_eq!(sent.len(), 1, "one landmark sent: {sent:?}");
    let lm = *sent[0];
    assert!(grid.untouched_index(&lm).is_none() && lm.cov != grid.cov());
    // the landmark alone (the lighter components the broadcast also holds near it would be
    // transferred too and merged with it by the reducer); the other vehicle looks the other
    // way, so its grid near the landmark is untouched
    let only = GmMap { components: vec![lm], ..msg };
    let mut other = V1Vehicle::new(1, &f, Arc::clone(&grid), Pose::new(0.0, 0.0, std::f64::consts::PI), 2);
    other.fuse(0.5, &[(0.5, &only)]);
    let powered = lm.power(0.5);
    let level = grid.weight() / grid.cell_area();
    for p in other.vehicle().particles() {
        let (cells, got): (Vec<&Component>, Vec<&Component>) =
            p.map.iter().filter(|c| (c.mean - lm.mean).norm() < 5.0).partition(|c| c.cov == grid.cov());
        assert_eq!(got.len(), 1, "{got:?}");
        assert_eq!(got[0].mean, lm.mean, "not pulled towards a bin centre");
        assert!(
            close(got[0].weight, powered.weight * level.sqrt(), 1e-12),
            "{} vs {}",
            got[0].weight,
            powered.weight * level.sqrt()
        );
        assert!((got[0].cov - lm.cov * 2.0).abs().max() < 1e-12);
        assert!(!cells.is_empty() && cells.iter().all(|c| close(c.weight, CELL_AT_THE_FLOOR, 1e-12)), "{cells:?}");
    }
}

/// V1 through `DistributedTeam`, two linked vehicles, L = 1, with a few landmarks: run A ==
/// run B bit for bit (particles, weights, outcomes), and a different seed differs.
#[test]
fn team_of_two_runs_deterministically() {
    use crate::models::wrap_angle;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};
    let (f, grid) = small();
    let landmarks: Vec<Vector2<f64>> =
        (0..5).map(|i| Vector2::new(20.0 * i as f64, 35.0 - 70.0 * (i % 2) as f64)).collect();
    let run = |seed: u64| {
        let starts = [Pose::new(0.0, 0.0, 0.0), Pose::new(0.0, 15.0, 0.0)];
        let members: Vec<V1Vehicle> = starts
            .iter()
            .enumerate()
            .map(|(i, p)| V1Vehicle::new(i, &f, Arc::clone(&grid), *p, seed + i as u64))
            .collect();
        let mut team = DistributedTeam::new(members, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x55);
        let nr = Normal::new(0.0, f.sensor.sigma_range).unwrap();
        let nb = Normal::new(0.0, f.sensor.sigma_bearing).unwrap();
        let mut truth = starts;
        let u = Control::new(2.0, 0.0);
        let mut outcomes = Vec::new();
        for _ in 0..6 {
            let scans: Vec<Vec<Measurement>> = truth
                .iter_mut()
                .map(|t| {
                    *t = f.motion.propagate(t, &u, [0.0, 0.0]);
                    landmarks
                        .iter()
                        .map(|m| f.sensor.predict(m, t))
                        .filter(|z| f.fov.contains(z))
                        .map(|z| {
                            Measurement::new(z.range + nr.sample(&mut rng), wrap_angle(z.bearing + nb.sample(&mut rng)))
                        })
                        .collect()
                })
                .collect();
            let wrapped: Vec<Scan<'_>> = scans.iter().map(|s| Scan::unlabelled(s)).collect();
            let out = team.step(&[u, u], &wrapped, &[(0, 1)]).unwrap();
            outcomes.push(out.iter().map(|o| (o.report.clone(), o.components_sent)).collect::<Vec<_>>());
        }
        let state: Vec<_> =
            team.members().iter().map(|m| (m.vehicle().particles().to_vec(), m.vehicle().weights())).collect();
        (outcomes, state, team.landmarks(0))
    };
    let a = run(3);
    let b = run(3);
    assert!(a.0.iter().all(|o| o.iter().all(|(_, sent)| *sent > 0)), "the vehicles exchanged maps");
    assert_eq!(a.0, b.0);
    assert_eq!(a.1, b.1);
    assert_eq!(a.2, b.2);
    assert!(!a.2.is_empty(), "landmarks mapped");
    let c = run(4);
    assert_ne!(a.1, c.1);
}
