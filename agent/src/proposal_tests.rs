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
#[test]
fn proposal_weights_estimate_the_same_marginal_likelihood_as_the_prior() {
    let (m, s) = models();
    let cfg = ProposalConfig::default();
    let pose = Pose { x: 0.0, y: 0.0, theta: 0.0 };
    let u = Control::new(10.0, 0.0);
    let map = [landmark(20.0, 5.0, 0.05)];
    let x = m.propagate(&pose, &u, [0.0, 0.0]);
    let z = s.predict(&Vector2::new(20.3, 5.2), &x);
    let zeta = |p: &Pose| {
        let hm = s.jacobian(&map[0].mean, p).unwrap();
        let zh = s.predict(&map[0].mean, p);
        let nu = Vector2::new(z.range - zh.range, wrap_angle(z.bearing - zh.bearing));
        gaussian_pdf(&nu, &Vector2::zeros(), &(hm * map[0].cov * hm.transpose() + s.noise_cov()))
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut draw = || [StandardNormal.sample(&mut rng), StandardNormal.sample(&mut rng)];
    let n = 20_000;
    let weights: Vec<f64> = (0..n)
        .map(|_| {
            let out = sample(&cfg, &m, &s, &pose, &u, &map, &[z], draw());
            assert_eq!(out.associated, 1);
            zeta(&out.pose) * out.log_ratio.exp()
        })
        .collect();
    let mean_q = weights.iter().sum::<f64>() / f64::from(n);
    let sd_q = (weights.iter().map(|w| (w - mean_q).powi(2)).sum::<f64>() / f64::from(n)).sqrt();
    let prior = ProposalConfig { kind: ProposalKind::MotionPrior, ..cfg };
    let n_p = 400_000;
    let mean_p = (0..n_p).map(|_| zeta(&sample(&prior, &m, &s, &pose, &u, &map, &[z], draw()).pose)).sum::<f64>()
        / f64::from(n_p);
    assert!((mean_q / mean_p - 1.0).abs() < 0.02, "E_q[ζ p/q] = {mean_q}, E_p[ζ] = {mean_p}");
    assert!(sd_q / mean_q < 0.1, "coefficient of variation {}", sd_q / mean_q);
}
