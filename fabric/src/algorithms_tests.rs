use super::*;
use crate::inprocess::run_trial;
use dmv_agent::ackermann::AckermannModel;
use dmv_agent::slam::StepReport;
use dmv_agent::team::VehicleStepOutcome;
use dmv_agent::Control;
use dmv_scenarios::trial_inputs;

/// A short paper-sim with few particles (fast to run in a test).
fn short_sim(steps: usize) -> Scenario {
    let mut s = dmv_scenarios::load("paper-sim").unwrap();
    s.steps = steps;
    s.filter.particles = 8;
    s
}

/// A team that reads the truth: every pose estimate is the true pose shifted by `offset`, every
/// map the landmarks seen so far; it fails at step `fail_at` when set.
struct Oracle {
    sim: SimRun,
    k: usize,
    offset: Vector2<f64>,
    fail_at: Option<usize>,
}

impl Oracle {
    fn pose(&self, k: usize, i: usize) -> Pose {
        let p = self.sim.steps[k].vehicles[i].true_pose;
        Pose::new(p.x + self.offset.x, p.y + self.offset.y, p.theta)
    }
}

impl TeamEstimator for Oracle {
    fn vehicle_count(&self) -> usize {
        self.sim.initial_poses.len()
    }

    fn step(
        &mut self,
        controls: &[Control],
        scans: &[Scan<'_>],
        _edges: &[(usize, usize)],
    ) -> Result<Vec<VehicleStepOutcome>, BaselineError> {
        if self.fail_at == Some(self.k) {
            return Err(BaselineError::MissingLabels { vehicle: 1 });
        }
        assert_eq!(controls.len(), scans.len());
        self.k += 1;
        Ok((0..self.vehicle_count())
            .map(|i| VehicleStepOutcome {
                report: StepReport {
                    pose: self.pose(self.k - 1, i),
                    ess: 1.0,
                    resampled: false,
                    max_weight: 1.0,
                    components: 0,
                },
                local_seconds: 0.0,
                fusion_seconds: 0.0,
                components_sent: 0,
                neighbours: 0,
            })
            .collect())
    }

    fn pose_estimate(&self, vehicle: usize) -> Pose {
        self.pose(self.k - 1, vehicle)
    }

    fn landmarks(&self, _vehicle: usize) -> Vec<Vector2<f64>> {
        let seen = &truth_sets(&self.sim)[self.k - 1];
        seen.iter().map(|&j| self.sim.landmarks[j]).collect()
    }
}

fn options(s: &Scenario) -> ScoreOptions<'_> {
    ScoreOptions {
        algorithm: Algorithm::DFastSlam,
        scenario: &s.name,
        trial: 0,
        rules: Scoring::of(s),
        consensus_steps: 1,
        progress: None,
    }
}

#[test]
fn a_perfect_estimator_scores_zero_and_an_offset_one_its_offset() {
    let s = short_sim(12);
    let sim = trial_inputs(&s, 0);
    let mut perfect = Oracle { sim: sim.clone(), k: 0, offset: Vector2::zeros(), fail_at: None };
    let t = score_trial(&mut perfect, &sim, &options(&s)).unwrap();
    assert_eq!(t.steps.len(), 12);
    for r in t.steps.iter().flatten() {
        assert_eq!(r.position_error, 0.0);
        assert_eq!(r.ospa, 0.0);
    }
    assert_eq!(t.final_poses, t.truth_final_poses);
    assert_eq!(t.final_maps[0], t.truth_final_map);
    // shifted by (3, 4): a position error of 5 m at every vehicle and step, the map still exact
    let mut shifted = Oracle { sim: sim.clone(), k: 0, offset: Vector2::new(3.0, 4.0), fail_at: None };
    let t = score_trial(&mut shifted, &sim, &options(&s)).unwrap();
    for r in t.steps.iter().flatten() {
        assert!((r.position_error - 5.0).abs() < 1e-9, "{}", r.position_error);
        assert_eq!(r.ospa, 0.0);
    }
    let report = crate::inprocess::summarise_scores(&s, 1, "in-process", &[t.scores()]);
    assert!((report.summary.localization_error_m - 5.0).abs() < 1e-9);
    assert_eq!(report.summary.ospa_m, 0.0);
}

#[test]
fn a_rejected_step_names_algorithm_scenario_trial_and_step() {
    let s = short_sim(6);
    let sim = trial_inputs(&s, 0);
    let mut team = Oracle { sim: sim.clone(), k: 0, offset: Vector2::zeros(), fail_at: Some(4) };
    let e = score_trial(&mut team, &sim, &options(&s)).unwrap_err();
    assert!(matches!(e, AlgorithmError::Step { step: 4, trial: 0, .. }), "{e:?}");
    let text = e.to_string();
    assert!(text.contains("D-FastSLAM") && text.contains("paper-sim") && text.contains("step 4"), "{text}");
}

/// DMV-PHD-SLAM through the registry and the scoring loop gives `run`'s records (all but the
/// wall times) bit for bit.
#[test]
fn dmv_phd_slam_through_the_registry_is_runs_trial() {
    let s = short_sim(10);
    let reference = run_trial(&s, 1, 1, None);
    let sim = trial_inputs(&s, 1);
    let ours = run_algorithm_trial(Algorithm::DmvPhdSlam, &s, &sim, 1, 1, None).unwrap();
    assert_eq!(ours.steps.len(), reference.scored.steps.len());
    for (a, b) in ours.steps.iter().flatten().zip(reference.scored.steps.iter().flatten()) {
        assert_eq!(a.estimate, b.estimate);
        assert_eq!(a.position_error.to_bits(), b.position_error.to_bits());
        assert_eq!(a.ospa.to_bits(), b.ospa.to_bits());
        assert_eq!(
            (a.components_sent, a.messages_sent, a.map_components, a.resampled, a.in_view),
            (b.components_sent, b.messages_sent, b.map_components, b.resampled, b.in_view)
        );
    }
    assert_eq!(ours.final_maps, reference.scored.final_maps);
    assert_eq!(ours.final_poses, reference.scored.final_poses);
    assert_eq!(ours.links, reference.scored.links);
}

#[test]
fn every_baseline_runs_and_is_deterministic() {
    let s = short_sim(8);
    let sim = trial_inputs(&s, 0);
    // V1 (32 400 grid components per particle) is exercised in dmv-agent and end to end
    for a in Algorithm::ALL.into_iter().filter(|&a| a != Algorithm::DmvPhdSlamV1) {
        let x = run_algorithm_trial(a, &s, &sim, 0, 1, None).unwrap();
        let y = run_algorithm_trial(a, &s, &sim, 0, 1, None).unwrap();
        let scores = |t: &ScoredTrial| t.steps.iter().flatten().map(|r| (r.estimate, r.ospa)).collect::<Vec<_>>();
        assert_eq!(scores(&x), scores(&y), "{a}");
        assert!(x.steps.iter().flatten().all(|r| r.position_error.is_finite() && r.ospa.is_finite()), "{a}");
        if a.is_centralised() {
            assert!(x.steps.iter().flatten().all(|r| r.messages_sent == 0 && r.components_sent == 0), "{a}");
        }
    }
}

#[test]
fn labels_keep_landmark_ids_and_give_clutter_labels_of_its_own() {
    let s = short_sim(10);
    let sim = trial_inputs(&s, 0);
    let labels = association_labels(&sim);
    let mut own = Vec::new();
    for (st, ls) in sim.steps.iter().zip(&labels) {
        for (v, l) in st.vehicles.iter().zip(ls) {
            assert_eq!(v.labels.len(), l.len());
            for (truth, label) in v.labels.iter().zip(l) {
                match truth {
                    Some(j) => assert_eq!(*label, *j as u64),
                    None => own.push(*label),
                }
            }
        }
    }
    assert!(!own.is_empty(), "paper-sim has clutter");
    let n = own.len() as u64;
    // counting down from u64::MAX − 1, one each, in order
    assert_eq!(own, (0..n).map(|k| u64::MAX - 1 - k).collect::<Vec<_>>());
}

#[test]
fn algorithms_that_cannot_run_on_a_scenario_say_why() {
    let s = short_sim(4);
    let mut sim = trial_inputs(&s, 0);
    for st in &mut sim.steps {
        for v in &mut st.vehicles {
            v.labels.iter_mut().for_each(|l| *l = None);
        }
    }
    let e = check_runnable(Algorithm::DFastSlamKa, &s, &sim).unwrap_err();
    assert_eq!(e.to_string(), "D-FastSLAM-KA needs landmark labels (known association); scenario `paper-sim` has none");
    assert!(check_runnable(Algorithm::DFastSlam, &s, &sim).is_ok());
    assert!(check_runnable(Algorithm::DmvPhdSlam, &s, &sim).is_ok());
    let mut car = s.clone();
    car.filter.vehicle_model = VehicleModel::Ackermann(AckermannModel::victoria_park(0.025));
    let e = check_runnable(Algorithm::CEkfSlam, &car, &sim).unwrap_err();
    assert!(e.to_string().contains("unicycle model (54) only"), "{e}");
    assert!(check_runnable(Algorithm::DmvPhdSlam, &car, &sim).is_ok());
}

#[test]
fn cli_names_round_trip() {
    use clap::ValueEnum;
    let names: Vec<String> = Algorithm::ALL.iter().map(|a| a.cli_name()).collect();
    assert_eq!(
        names,
        ["dmv-phd-slam", "d-fastslam", "d-fastslam-ka", "c-ekf-slam", "c-ekf-slam-ka", "dmv-phd-slam-v1"]
    );
    for a in Algorithm::ALL {
        assert_eq!(Algorithm::from_str(&a.cli_name(), false), Ok(a));
        assert_eq!(serde_json::to_string(&a).unwrap(), format!("\"{}\"", a.cli_name()));
    }
}

/// The wire codes are distinct, never the stand-in's, and each algorithm's kind of map is that
/// of its message type.
#[test]
fn wire_codes_and_formats() {
    let codes: std::collections::BTreeSet<u32> = Algorithm::ALL.iter().map(|a| a.wire_code()).collect();
    assert_eq!(codes.len(), Algorithm::ALL.len());
    assert!(!codes.contains(&crate::wire::STANDIN_ALGORITHM));
    assert_eq!(Algorithm::default(), Algorithm::DmvPhdSlam);
    use crate::codec::MapCodec;
    use dmv_agent::baselines::landmark_ekf::LandmarkEstimate;
    assert_eq!(Algorithm::DmvPhdSlam.wire_format().kind, <dmv_agent::GmMap as MapCodec>::KIND);
    assert_eq!(Algorithm::DmvPhdSlamV1.wire_format().kind, <dmv_agent::GmMap as MapCodec>::KIND);
    assert_eq!(Algorithm::DFastSlam.wire_format().kind, <Vec<LandmarkEstimate> as MapCodec>::KIND);
    assert_eq!(Algorithm::DFastSlamKa.wire_format().kind, <Vec<LandmarkEstimate> as MapCodec>::KIND);
    // V1's final map holds the whole grid: the capacity covers it
    let s = dmv_scenarios::load("paper-sim").unwrap();
    let grid = v1_grid(&s).unwrap().len();
    assert_eq!(map_capacity(Algorithm::DmvPhdSlamV1, &s).unwrap(), s.filter.reducer.max_components + grid);
    assert_eq!(map_capacity(Algorithm::DFastSlamKa, &s).unwrap(), s.filter.reducer.max_components);
}

/// V1's flat grid is every landmark's prior: on paper-sim it sits at the map's density
/// 85 / 900² (component weight ρ b² with b = 5 m), not at the lower Δ the scenario sets for
/// DMV-PHD-SLAM's births; without listed landmarks it falls back to Δ.
#[test]
fn v1_grid_takes_the_map_density() {
    let mut s = dmv_scenarios::load("paper-sim").unwrap();
    assert!(s.filter.delta < 1e-5, "paper-sim sets a Δ below the map's density");
    let w = v1_grid(&s).unwrap().weight();
    assert!((w - 85.0 / (900.0 * 900.0) * 25.0).abs() < 1e-15, "{w}");
    s.landmarks.clear();
    let w = v1_grid(&s).unwrap().weight();
    assert!((w - s.filter.delta * 25.0).abs() < 1e-18, "{w}");
}

/// V1's grid takes the shape of the scenario's `[filter.v1_grid]`: the paper's 5 m bins and
/// β = 1.8 by default (covariance β b²/12 = 3.75 I, 180 × 180 bins on paper-sim); β = 7.2 gives
/// 15 I, and 10 m bins give 90 × 90 components of weight ρ · 100.
#[test]
fn v1_grid_takes_the_scenarios_shape() {
    let mut s = dmv_scenarios::load("paper-sim").unwrap();
    let g = v1_grid(&s).unwrap();
    assert_eq!((g.dims(), g.cov()), ((180, 180), nalgebra::Matrix2::identity() * 3.75));
    s.filter.v1_grid.beta = 7.2;
    assert_eq!(v1_grid(&s).unwrap().cov(), nalgebra::Matrix2::identity() * 15.0);
    s.filter.v1_grid.bin = 10.0;
    let g = v1_grid(&s).unwrap();
    assert_eq!(g.dims(), (90, 90));
    assert!((g.weight() - 85.0 / (900.0 * 900.0) * 100.0).abs() < 1e-15);
}
