use super::*;
use crate::gaussian::gaussian_pdf;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

fn models() -> (UnicycleModel, RangeBearingModel) {
    (
        UnicycleModel { dt: 1.0, sigma_speed: 0.2, sigma_turn: 0.05 },
        RangeBearingModel { sigma_range: 0.3, sigma_bearing: 0.02, bearing_offset: 0.0 },
    )
}

fn landmark(x: f64, y: f64, var: f64) -> Component {
    Component::new(1.0, Vector2::new(x, y), Matrix2::identity() * var)
}

#[test]
fn motion_prior_is_the_motion_model_with_zero_log_ratio() {
    let (m, s) = models();
    let cfg = ProposalConfig { kind: ProposalKind::MotionPrior, ..ProposalConfig::default() };
    let pose = Pose { x: 1.0, y: 2.0, theta: 0.3 };
    let u = Control::new(3.0, 0.1);
    let map = [landmark(5.0, 3.0, 0.1)];
    let out = sample(&cfg, &m, &s, &pose, &u, &map, &[Measurement::new(2.0, 0.1)], [0.5, -1.0]);
    assert_eq!(out.pose, m.propagate(&pose, &u, [0.5 * 0.2, -0.05]));
    assert_eq!(out.log_ratio, 0.0);
}

/// Hand-worked: vehicle at the origin heading along x, u = (10 m/s, 0), T = 1, a known landmark
/// (P = 0) at (20, 0): x̄ = (10, 0, 0), ẑ = (10, 0), H_w = H_x B = −I, so S = Q + R,
/// μ = Q (Q + R)⁻¹ (−ν)·(−1)… i.e. μ_δ = q_δ/(q_δ + r_d)·(−ν_r)·(−1) and Σ = Q − Q (Q + R)⁻¹ Q.
#[test]
fn noise_posterior_matches_the_hand_worked_kalman_update() {
    let (m, s) = models();
    let cfg = ProposalConfig::default();
    let pose = Pose { x: 0.0, y: 0.0, theta: 0.0 };
    let u = Control::new(10.0, 0.0);
    let map = [landmark(20.0, 0.0, 0.0)];
    let z = Measurement::new(9.9, 0.01);
    let (mean, cov, n) = noise_posterior(&cfg, &m, &s, &pose, &u, &map, &[z]).unwrap();
    assert_eq!(n, 1);
    let (qv, qo, rr, rb) = (0.04, 0.0025, 0.09, 0.0004);
    // ν = z − ẑ = (−0.1, 0.01); μ = K ν with K = Q H_wᵀ S⁻¹ = −Q (Q + R)⁻¹
    let expect_mean = Vector2::new(-qv / (qv + rr) * -0.1, -qo / (qo + rb) * 0.01);
    let expect_cov = Matrix2::new(qv * rr / (qv + rr), 0.0, 0.0, qo * rb / (qo + rb));
    assert!((mean - expect_mean).norm() < 1e-12, "{mean} vs {expect_mean}");
    assert!((cov - expect_cov).norm() < 1e-12, "{cov} vs {expect_cov}");
}

#[test]
fn light_components_and_far_measurements_leave_the_prior() {
    let (m, s) = models();
    let cfg = ProposalConfig::default();
    let pose = Pose { x: 0.0, y: 0.0, theta: 0.0 };
    let u = Control::new(10.0, 0.0);
    let mut light = landmark(20.0, 0.0, 0.01);
    light.weight = 0.1;
    let far = [landmark(20.0, 0.0, 0.01)];
    for (map, z) in [(vec![light], Measurement::new(10.0, 0.0)), (far.to_vec(), Measurement::new(30.0, 1.0))] {
        let (mean, cov, n) = noise_posterior(&cfg, &m, &s, &pose, &u, &map, &[z]).unwrap();
        assert_eq!(n, 0);
        assert_eq!(mean, Vector2::zeros());
        assert!((cov - Matrix2::new(0.04, 0.0, 0.0, 0.0025)).norm() < 1e-15);
        let out = sample(&cfg, &m, &s, &pose, &u, &map, &[z], [0.3, 0.7]);
        assert_eq!(out.log_ratio, 0.0);
    }
}

#[test]
fn each_component_conditions_at_most_one_measurement() {
    let (m, s) = models();
    let cfg = ProposalConfig::default();
    let pose = Pose { x: 0.0, y: 0.0, theta: 0.0 };
    let u = Control::new(10.0, 0.0);
    let map = [landmark(20.0, 0.0, 0.01)];
    let z = Measurement::new(10.0, 0.0);
    let (_, _, n) = noise_posterior(&cfg, &m, &s, &pose, &u, &map, &[z, z]).unwrap();
    assert_eq!(n, 1);
}

#[test]
fn log_normal_agrees_with_the_density() {
    let p = Matrix2::new(2.0, 0.3, 0.3, 0.5);
    let m = Vector2::new(1.0, -2.0);
    for x in [Vector2::new(0.0, 0.0), Vector2::new(1.5, -1.0), Vector2::new(-3.0, 4.0)] {
        let a = log_normal(&x, &m, &p).unwrap();
        let b = gaussian_pdf(&x, &m, &p).ln();
        assert!((a - b).abs() < 1e-12, "{a} vs {b}");
    }
    assert!(log_normal(&m, &m, &Matrix2::zeros()).is_none());
}

/// Importance identity: with ζ the single-landmark measurement likelihood, the weight
/// ζ(w) p(w) / q(w) under the proposal has the mean E_p[ζ] of the motion-prior weight (the
/// marginal likelihood); both estimated by Monte Carlo, agreement within 2 %. Its spread is
/// small (coefficient of variation under 0.1) because q is the prior conditioned on ζ.
/// `draw(cfg, rng)` samples one pose with `cfg`, drawing its standard normals from `rng`; the
/// proposal's 20 000 draws come first, then the prior's 400 000, from one stream seeded `seed`.
fn assert_weights_keep_the_marginal_likelihood(
    s: &RangeBearingModel,
    landmark: &Component,
    z: Measurement,
    seed: u64,
    mut draw: impl FnMut(&ProposalConfig, &mut rand_chacha::ChaCha8Rng) -> Sampled,
) {
    let zeta = |p: &Pose| {
        let hm = s.jacobian(&landmark.mean, p).unwrap();
        let zh = s.predict(&landmark.mean, p);
        let nu = Vector2::new(z.range - zh.range, wrap_angle(z.bearing - zh.bearing));
        gaussian_pdf(&nu, &Vector2::zeros(), &(hm * landmark.cov * hm.transpose() + s.noise_cov()))
    };
    let cfg = ProposalConfig::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let n = 20_000;
    let weights: Vec<f64> = (0..n)
        .map(|_| {
            let out = draw(&cfg, &mut rng);
            assert_eq!(out.associated, 1);
            zeta(&out.pose) * out.log_ratio.exp()
        })
        .collect();
    let mean_q = weights.iter().sum::<f64>() / f64::from(n);
    let sd_q = (weights.iter().map(|w| (w - mean_q).powi(2)).sum::<f64>() / f64::from(n)).sqrt();
    let prior = ProposalConfig { kind: ProposalKind::MotionPrior, ..cfg };
    let n_p = 400_000;
    let mean_p = (0..n_p).map(|_| zeta(&draw(&prior, &mut rng).pose)).sum::<f64>() / f64::from(n_p);
    assert!((mean_q / mean_p - 1.0).abs() < 0.02, "E_q[ζ p/q] = {mean_q}, E_p[ζ] = {mean_p}");
    assert!(sd_q / mean_q < 0.1, "coefficient of variation {}", sd_q / mean_q);
}

#[test]
fn proposal_weights_estimate_the_same_marginal_likelihood_as_the_prior() {
    let (m, s) = models();
    let pose = Pose { x: 0.0, y: 0.0, theta: 0.0 };
    let u = Control::new(10.0, 0.0);
    let map = [landmark(20.0, 5.0, 0.05)];
    let x = m.propagate(&pose, &u, [0.0, 0.0]);
    let z = s.predict(&Vector2::new(20.3, 5.2), &x);
    assert_weights_keep_the_marginal_likelihood(&s, &map[0], z, 7, |cfg, rng| {
        let e = [StandardNormal.sample(&mut *rng), StandardNormal.sample(&mut *rng)];
        sample(cfg, &m, &s, &pose, &u, &map, &[z], e)
    });
}

/// A car with the Victoria Park geometry but the noise of a test: σ_ξ = σ_η = 0.1 m, σ_θ = 0.01.
fn car() -> AckermannModel {
    AckermannModel { sigma_x: 0.1, sigma_y: 0.1, sigma_theta: 0.01, ..AckermannModel::victoria_park(0.025) }
}

#[test]
fn car_motion_prior_is_the_car_model_with_zero_log_ratio() {
    let (_, s) = models();
    let c = car();
    let cfg = ProposalConfig { kind: ProposalKind::MotionPrior, ..ProposalConfig::default() };
    let pose = Pose { x: 1.0, y: 2.0, theta: 0.3 };
    let u = Control::new(3.0, 0.1);
    let map = [landmark(5.0, 3.0, 0.1)];
    let out = sample_car(&cfg, &c, &s, &pose, &u, &map, &[Measurement::new(2.0, 0.1)], [0.5, -1.0, 2.0]);
    assert_eq!(out.pose, c.propagate(&pose, 3.0, 0.1, [0.5 * 0.1, -0.1, 2.0 * 0.01]));
    assert_eq!((out.log_ratio, out.associated), (0.0, 0));
    // the linearized proposal with nothing to associate falls back to the same draw
    let lin =
        sample_car(&ProposalConfig::default(), &c, &s, &pose, &u, &[], &[Measurement::new(2.0, 0.1)], [0.5, -1.0, 2.0]);
    assert_eq!(lin, out);
}

/// Hand-worked: a car standing still (speed 0, so f(x, u) = x) at the origin heading along x, a
/// known landmark (P = 0) straight ahead at (10, 0). The car's noise is added to the pose, so
/// `H_w = H_x`: the range row is (−1, 0, 0) and the bearing row (0, −1/10, −1), block-diagonal,
/// so the joint update of z = (r, φ) splits. With ν = (δ_r, 0): the range part moves w_ξ alone, μ = (−q_ξ δ_r / (q_ξ + r_d), 0, 0), and
/// Σ_ξξ = q_ξ r_d / (q_ξ + r_d); the bearing part (ν_φ = 0) leaves the mean and couples η, θ:
/// with h = (−1/10, −1), Σ_ηθ = Q_ηθ − Q h hᵀ Q / (hᵀ Q h + r_φ).
#[test]
fn car_noise_posterior_matches_the_hand_worked_kalman_update() {
    let (_, s) = models();
    let c = car();
    let cfg = ProposalConfig::default();
    let pose = Pose { x: 0.0, y: 0.0, theta: 0.0 };
    let map = [landmark(10.0, 0.0, 0.0)];
    let delta = 0.05;
    let at = |w: &Vector3<f64>| c.propagate(&pose, 0.0, 0.0, [w.x, w.y, w.z]);
    let (mean, cov, n) = condition(
        &cfg,
        &c.noise_cov(),
        &Matrix3::identity(),
        at,
        &s,
        &map,
        &[Measurement::new(10.0 + delta, 0.0)],
        NEAR_SHIFT,
    )
    .unwrap();
    assert_eq!(n, 1);
    let (qx, qy, qt, rr, rb) = (0.01, 0.01, 1e-4, 0.09, 0.0004);
    // ν_r = δ and H_ξ = −1: μ_ξ = q_ξ (−1) δ / (q_ξ + r_d)
    assert!((mean - Vector3::new(-qx * delta / (qx + rr), 0.0, 0.0)).norm() < 1e-12, "{mean}");
    assert!((cov[(0, 0)] - qx * rr / (qx + rr)).abs() < 1e-12, "{cov}");
    let h = Vector2::new(-0.1, -1.0);
    let q2 = Matrix2::new(qy, 0.0, 0.0, qt);
    let expect = q2 - q2 * h * h.transpose() * q2 / ((h.transpose() * q2 * h)[(0, 0)] + rb);
    let got = Matrix2::new(cov[(1, 1)], cov[(1, 2)], cov[(2, 1)], cov[(2, 2)]);
    assert!((got - expect).norm() < 1e-12, "{got} vs {expect}");
    assert_eq!((cov[(0, 1)], cov[(0, 2)]), (0.0, 0.0));
}

/// The importance identity of [`assert_weights_keep_the_marginal_likelihood`] for the car.
#[test]
fn car_proposal_weights_estimate_the_same_marginal_likelihood_as_the_prior() {
    let (_, s) = models();
    let c = car();
    let pose = Pose { x: 0.0, y: 0.0, theta: 0.0 };
    let u = Control::new(4.0, 0.05);
    let map = [landmark(20.0, 5.0, 0.05)];
    let x = c.propagate(&pose, 4.0, 0.05, [0.0; 3]);
    let z = s.predict(&Vector2::new(20.1, 5.1), &x);
    assert_weights_keep_the_marginal_likelihood(&s, &map[0], z, 11, |cfg, rng| {
        let e = [(); 3].map(|()| StandardNormal.sample(&mut *rng));
        sample_car(cfg, &c, &s, &pose, &u, &map, &[z], e)
    });
}

#[test]
fn log_normal_in_three_dimensions_is_the_product_of_independent_marginals() {
    let p = Matrix3::from_diagonal(&Vector3::new(0.5, 2.0, 0.01));
    let x = Vector3::new(0.3, -1.0, 0.05);
    let got = log_normal(&x, &Vector3::zeros(), &p).unwrap();
    let want: f64 = (0..3).map(|i| -0.5 * x[i] * x[i] / p[(i, i)] - 0.5 * (2.0 * PI * p[(i, i)]).ln()).sum();
    assert!((got - want).abs() < 1e-12, "{got} vs {want}");
    assert!(log_normal(&x, &Vector3::zeros(), &Matrix3::zeros()).is_none());
}

/// The squared-distance shell test never rejects a landmark the exact range pre-gate keeps
/// (`|z − ‖m − x‖| ≤ gate`, with the predicted range), at the shell's edges included.
#[test]
fn range_shell_pretest_rejects_only_what_the_exact_gate_rejects() {
    let (_, sensor) = models();
    let x = Pose::new(3.0, -1.0, 0.4);
    let (range, gate) = (40.0, 7.5);
    for i in 0..3000 {
        let a = f64::from(i) * 0.0021;
        for d in [0.0, 1e-3, 32.5, 32.5 + 1e-13, 32.5 - 1e-13, 40.0, 47.5, 47.5 + 1e-13, 47.5 - 1e-13, 60.0] {
            let m = Vector2::new(x.x + d * a.cos(), x.y + d * a.sin());
            let exact_keeps = (range - sensor.predict(&m, &x).range).abs() <= gate;
            if exact_keeps {
                assert!(!outside_range_annulus(&m, &x, (range, range), gate), "d {d}, angle {a}");
            }
        }
        // well inside and well outside the shell it does reject
        let far = Vector2::new(x.x + 80.0 * a.cos(), x.y + 80.0 * a.sin());
        let near = Vector2::new(x.x + 10.0 * a.cos(), x.y + 10.0 * a.sin());
        assert!(
            outside_range_annulus(&far, &x, (range, range), gate)
                && outside_range_annulus(&near, &x, (range, range), gate)
        );
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]
    /// The list of nearby components changes nothing: conditioning with it (a 5 m pose shift
    /// allowed, and a 0.05 m one that makes later measurements rescan the whole map) equals
    /// scanning the whole map for every measurement, bit for bit.
    #[test]
    fn the_nearby_list_changes_no_association(
        lms in proptest::collection::vec((-80.0..80.0f64, -80.0..80.0f64, 0.01..2.0f64, 0.05..4.0f64), 0..60),
        zs in proptest::collection::vec((0.5..70.0f64, -1.5..1.5f64), 0..8),
        shift in proptest::sample::select(vec![0.05, NEAR_SHIFT]),
    ) {
        let (motion, sensor) = models();
        let map: Vec<Component> = lms
            .iter()
            .map(|&(x, y, w, v)| Component::new(w, Vector2::new(x, y), nalgebra::Matrix2::new(v, 0.1 * v, 0.1 * v, 0.5 * v)))
            .collect();
        let zs: Vec<Measurement> = zs.iter().map(|&(r, b)| Measurement::new(r, b)).collect();
        let pose = Pose::new(1.0, -2.0, 0.3);
        let u = Control { speed: 2.0, turn_rate: 0.1 };
        let cfg = ProposalConfig { min_weight: 0.1, ..ProposalConfig::default() };
        let b = noise_to_pose(&motion, &pose);
        let run = |near| condition(&cfg, &prior_cov(&motion), &b, |w| apply(&motion, &pose, &u, w), &sensor, &map, &zs, near);
        proptest::prop_assert_eq!(run(shift), run(f64::INFINITY));
    }
}
