use super::*;
use crate::config::FilterConfig;
use crate::gaussian::is_valid_cov;
use std::f64::consts::FRAC_PI_2;

fn cfg(association: Association) -> BaselineConfig {
    let mut c = BaselineConfig::from_filter(&FilterConfig::default(), association);
    c.sensor.sigma_range = 1.0;
    c.sensor.sigma_bearing = 0.1;
    c.motion.sigma_speed = 0.0;
    c.motion.sigma_turn = 0.0;
    c
}

/// One vehicle at the origin (heading 0) and one landmark with the given covariances.
fn with_landmark(c: BaselineConfig, pose_cov: Matrix3<f64>, lm: Vector2<f64>, lm_cov: Matrix2<f64>) -> CentralEkfSlam {
    let mut e = CentralEkfSlam::new(c, &[Pose::new(0.0, 0.0, 0.0)]);
    e.x = DVector::from_vec(vec![0.0, 0.0, 0.0, lm.x, lm.y]);
    e.p = DMatrix::zeros(5, 5);
    e.p.fixed_view_mut::<3, 3>(0, 0).copy_from(&pose_cov);
    e.p.fixed_view_mut::<2, 2>(3, 3).copy_from(&lm_cov);
    e.tracks.push(Track::born(LandmarkEstimate { label: 4, mean: lm, cov: lm_cov }));
    e
}

/// Known pose, landmark N((10, 0), I), z = (11, 0.05), R = diag(1, 0.01): the stacked EKF
/// reduces to the landmark EKF of `landmark_ekf` (μ' = (10.5, 0.25), P' = ½ I), pose unchanged.
#[test]
fn landmark_correction_by_hand() {
    let mut e =
        with_landmark(cfg(Association::Unknown), Matrix3::zeros(), Vector2::new(10.0, 0.0), Matrix2::identity());
    let zs = [Measurement::new(11.0, 0.05)];
    e.step_all(&[Control::default()], &[Scan::unlabelled(&zs)]).unwrap();
    let m = e.map_estimate();
    assert_eq!(m.len(), 1);
    assert!((m[0].mean - Vector2::new(10.5, 0.25)).norm() < 1e-12, "{}", m[0].mean);
    assert!((m[0].cov - Matrix2::identity() * 0.5).norm() < 1e-12, "{}", m[0].cov);
    assert_eq!(e.pose(0), Pose::new(0.0, 0.0, 0.0));
    assert_eq!(e.tracks[0].detections, 2);
}

/// Known landmark at (10, 0), heading variance 0.01, z = (10, 0.05): H_x = [[−1, 0, 0],
/// [0, −0.1, −1]], S = diag(1, 0.02), the heading gain is −0.01 / 0.02 = −½, so θ' = −0.025 and
/// P_θθ' = (1 − ½) 0.01 = 0.005; the landmark, exactly known, does not move.
#[test]
fn pose_correction_by_hand() {
    let pose_cov = Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01);
    let mut e = with_landmark(cfg(Association::Unknown), pose_cov, Vector2::new(10.0, 0.0), Matrix2::zeros());
    let zs = [Measurement::new(10.0, 0.05)];
    e.step_all(&[Control::default()], &[Scan::unlabelled(&zs)]).unwrap();
    let p = e.pose(0);
    assert!(p.x.abs() < 1e-12 && p.y.abs() < 1e-12 && (p.theta + 0.025).abs() < 1e-12, "{p:?}");
    assert!((e.p[(2, 2)] - 0.005).abs() < 1e-12, "{}", e.p[(2, 2)]);
    assert!((e.landmark_mean(0) - Vector2::new(10.0, 0.0)).norm() < 1e-12);
}

/// A new landmark from z = (5, 0) at (1, 2, π/2) with heading variance 0.01: m = (1, 7),
/// G_x's heading column is (−5, 0), so P_mm = diag(0.25 + 25 · 0.01, 1) and P_mθ = (−0.05, 0).
#[test]
fn augmentation_by_hand() {
    let mut e = CentralEkfSlam::new(cfg(Association::Unknown), &[Pose::new(1.0, 2.0, FRAC_PI_2)]);
    e.p[(2, 2)] = 0.01;
    let zs = [Measurement::new(5.0, 0.0)];
    e.step_all(&[Control::default()], &[Scan::unlabelled(&zs)]).unwrap();
    assert_eq!(e.x.len(), 5);
    assert!((e.landmark_mean(0) - Vector2::new(1.0, 7.0)).norm() < 1e-12);
    let pmm: Matrix2<f64> = e.p.fixed_view::<2, 2>(3, 3).into();
    assert!((pmm - Matrix2::new(0.5, 0.0, 0.0, 1.0)).norm() < 1e-12, "{pmm}");
    assert!((e.p[(3, 2)] + 0.05).abs() < 1e-12 && e.p[(4, 2)].abs() < 1e-12);
    assert_eq!(e.p, e.p.transpose());
    assert!(is_valid_cov(&e.map_estimate()[0].cov));
}

/// Prediction: straight at 2 m/s with heading variance s: P_yy grows by (T v)² s and P_yθ by
/// T v s (F's heading column is (−T v sin θ, T v cos θ, 1) = (0, 2, 1)), plus V M Vᵀ.
#[test]
fn prediction_by_hand() {
    let mut c = cfg(Association::Unknown);
    c.motion.sigma_speed = 0.1;
    c.motion.sigma_turn = 0.05;
    let mut e = CentralEkfSlam::new(c, &[Pose::new(0.0, 0.0, 0.0)]);
    e.p[(2, 2)] = 0.01;
    e.predict(&[Control::new(2.0, 0.0)]);
    assert_eq!(e.pose(0), Pose::new(2.0, 0.0, 0.0));
    assert!((e.p[(0, 0)] - 0.01).abs() < 1e-15); // σ_δ² T²
    assert!((e.p[(1, 1)] - 4.0 * 0.01).abs() < 1e-15);
    assert!((e.p[(1, 2)] - 2.0 * 0.01).abs() < 1e-15);
    assert!((e.p[(2, 2)] - (0.01 + 0.0025)).abs() < 1e-15);
}

/// A landmark that stays in view and is never seen again is removed at the end of the period
/// (detected once, five chances), with its rows of the state.
#[test]
fn false_landmark_leaves_the_state() {
    let mut e = CentralEkfSlam::new(cfg(Association::Unknown), &[Pose::new(0.0, 0.0, 0.0)]);
    let clutter = [Measurement::new(30.0, 0.2)];
    e.step_all(&[Control::default()], &[Scan::unlabelled(&clutter)]).unwrap();
    assert_eq!(e.map_estimate().len(), 1);
    for _ in 0..3 {
        e.step_all(&[Control::default()], &[Scan::unlabelled(&[])]).unwrap();
    }
    assert_eq!(e.x.len(), 5);
    e.step_all(&[Control::default()], &[Scan::unlabelled(&[])]).unwrap();
    assert_eq!(e.x.len(), 3);
    assert_eq!(e.p.shape(), (3, 3));
    assert!(e.map_estimate().is_empty());
}

/// A confirmed landmark in view through a period of empty scans: a false landmark by the rule
/// (five chances, no detection), unless empty scans mean "no frame" (`empty_scan_is_no_scan`,
/// datasets), when those steps are no chances and it stays.
#[test]
fn empty_scans_are_no_chances_when_they_mean_no_frame() {
    for no_frame in [false, true] {
        let mut c = cfg(Association::Unknown);
        c.empty_scan_is_no_scan = no_frame;
        let mut e = CentralEkfSlam::new(c, &[Pose::new(0.0, 0.0, 0.0)]);
        let z = [Measurement::new(30.0, 0.2)];
        // period 1 (steps 1-5): born and seen twice more, so confirmed at its end
        for k in 0..5 {
            let scan = if k < 3 { &z[..] } else { &[] };
            e.step_all(&[Control::default()], &[Scan::unlabelled(scan)]).unwrap();
        }
        assert_eq!(e.map_estimate().len(), 1);
        assert!(e.tracks[0].confirmed);
        // period 2 (steps 6-10): in view, nothing detected
        for _ in 0..5 {
            e.step_all(&[Control::default()], &[Scan::unlabelled(&[])]).unwrap();
        }
        assert_eq!(e.map_estimate().len(), usize::from(no_frame), "empty_scan_is_no_scan = {no_frame}");
    }
}

/// Known association needs labels; with them, a label starts one landmark and then updates it
/// even far outside the gate.
#[test]
fn known_association_by_label() {
    let mut e = CentralEkfSlam::new(cfg(Association::Known), &[Pose::new(0.0, 0.0, 0.0)]);
    let zs = [Measurement::new(20.0, 0.0)];
    let err = e.step_all(&[Control::default()], &[Scan::unlabelled(&zs)]).unwrap_err();
    assert_eq!(err, BaselineError::MissingLabels { vehicle: 0 });
    e.step_all(&[Control::default()], &[Scan::labelled(&zs, &[42]).unwrap()]).unwrap();
    let far = [Measurement::new(30.0, 0.0)];
    e.step_all(&[Control::default()], &[Scan::labelled(&far, &[42]).unwrap()]).unwrap();
    let m = e.map_estimate();
    assert_eq!(m.len(), 1);
    assert_eq!(m[0].label, 42);
    assert!(m[0].mean.x > 24.0, "{}", m[0].mean);
    let bad = e.step_all(&[], &[]).unwrap_err();
    assert_eq!(bad, BaselineError::TeamInputs { what: "controls", got: 0, vehicles: 1 });
}
