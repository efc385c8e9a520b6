//! The motion-model seam of `Vehicle::step`: particles move with the configured model.

use dmv_agent::ackermann::AckermannModel;
use dmv_agent::slam::Vehicle;
use dmv_agent::{Control, FilterConfig, Pose, UnicycleModel, VehicleModel};

fn noiseless(model: VehicleModel) -> FilterConfig {
    FilterConfig {
        particles: 3,
        motion: UnicycleModel { dt: 0.025, sigma_speed: 0.0, sigma_turn: 0.0 },
        vehicle_model: model,
        ..FilterConfig::default()
    }
}

#[test]
fn ackermann_particles_follow_the_car_model() {
    let mut car = AckermannModel::victoria_park(0.025);
    car.sigma_x = 0.0;
    car.sigma_y = 0.0;
    car.sigma_theta = 0.0;
    let start = Pose::new(1.0, -2.0, 0.3);
    let mut v = Vehicle::new(0, noiseless(VehicleModel::Ackermann(car)), start, 7);
    // encoder speed 2 m/s, steering 0.1 rad: the control's turn_rate carries the steering angle
    let u = Control::new(2.0, 0.1);
    let mut expect = start;
    for _ in 0..40 {
        v.step(&u, &[]);
        expect = car.propagate(&expect, 2.0, 0.1, [0.0; 3]);
    }
    for p in v.particles() {
        assert!((p.pose.x - expect.x).abs() < 1e-12 && (p.pose.y - expect.y).abs() < 1e-12, "{:?}", p.pose);
        assert!((p.pose.theta - expect.theta).abs() < 1e-12);
    }
    // and it is not the unicycle: heading rate V tan(α) / H₂ differs from α = 0.1 rad/s
    let mut uni = Vehicle::new(0, noiseless(VehicleModel::Unicycle), start, 7);
    for _ in 0..40 {
        uni.step(&u, &[]);
    }
    assert!((uni.pose_estimate().theta - (0.3 + 0.1)).abs() < 1e-12);
    assert!((uni.pose_estimate().theta - expect.theta).abs() > 1e-3);
}

#[test]
fn ackermann_process_noise_spreads_the_particles() {
    let car = AckermannModel::victoria_park(0.025);
    let cfg = FilterConfig { particles: 200, ..noiseless(VehicleModel::Ackermann(car)) };
    let mut v = Vehicle::new(0, cfg, Pose::new(0.0, 0.0, 0.0), 3);
    v.step(&Control::new(0.0, 0.0), &[]);
    // standing still, the spread is the process noise σ_ξ = 0.02 m alone (1 step)
    let xs: Vec<f64> = v.particles().iter().map(|p| p.pose.x).collect();
    let mean = xs.iter().sum::<f64>() / xs.len() as f64;
    let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (xs.len() - 1) as f64).sqrt();
    assert!((sd - 0.02).abs() < 0.005, "sd {sd}");
}

#[test]
fn an_empty_scan_predicts_only_when_configured() {
    use dmv_agent::Measurement;
    let cfg = FilterConfig { particles: 20, ..FilterConfig::default() };
    let u = Control::new(2.0, 0.01);
    let z = [Measurement::new(30.0, 0.2)];
    // build a map first, then an empty scan
    let run = |no_scan: bool| {
        let c = FilterConfig { empty_scan_is_no_scan: no_scan, ..cfg.clone() };
        let mut v = Vehicle::new(0, c, Pose::new(0.0, 0.0, 0.0), 5);
        v.step(&u, &z);
        let before: Vec<f64> = v.particles()[v.best_particle()].map.iter().map(|c| c.weight).collect();
        v.step(&u, &[]);
        let after: Vec<f64> = v.particles()[v.best_particle()].map.iter().map(|c| c.weight).collect();
        (before, after)
    };
    let (before, after) = run(true);
    assert_eq!(before, after, "no scan: the map is untouched");
    let (before, after) = run(false);
    // a real empty scan is a missed detection of the landmark born ahead: its weight drops
    assert!(after.iter().sum::<f64>() < before.iter().sum::<f64>() * 0.5, "{before:?} -> {after:?}");
}
