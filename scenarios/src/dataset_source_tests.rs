//! Dataset scenarios: the embedded `mrclam` and `victoria-park` on the real data when it is
//! there (each test says plainly when it is not), and the errors of `[dataset]` tables.

use crate::datasets::mrclam_team::fit_initial_pose;
use crate::datasets::{load_mrclam, real_data};
use crate::{load, load_with, parse, trial_inputs, ScenarioError};

fn field_of(e: &ScenarioError) -> String {
    e.field().unwrap_or("").to_string()
}

#[test]
fn mrclam_dataset6_team_from_the_ground_truth() {
    let Some(dir) = real_data("mrclam/MRCLAM_Dataset6") else { return };
    let s = load_with("mrclam", Some(&dir)).unwrap();
    let d = s.dataset.as_ref().unwrap();
    assert!(d.scores_map && d.scores_pose);
    assert_eq!(s.vehicles.len(), 4);
    let ds = load_mrclam(&dir).unwrap();
    // the whole common span at T = 0.02 s
    assert_eq!(s.steps, ds.step_count(0.02));
    let run = trial_inputs(&s, 0);
    assert_eq!(run, trial_inputs(&s, 3), "dataset inputs do not depend on the trial");
    for (i, robot) in [2u32, 3, 4, 5].into_iter().enumerate() {
        let gt = ds.robot(robot).unwrap().ground_truth_at(ds.start_time).unwrap();
        assert_eq!(s.vehicles[i].initial_pose, gt);
        assert_eq!(run.initial_poses[i], gt);
    }
    // every step scored; on every 10th step (map exchange) links exactly where the Vicon
    // positions are closer than T_d = 3.5 m, none in between
    let mut links = 0;
    for st in &run.steps {
        assert!(st.vehicles.iter().all(|v| v.has_truth));
        for a in 0..4 {
            for b in a + 1..4 {
                let close = st.vehicles[a].true_pose.distance(&st.vehicles[b].true_pose) < 3.5;
                assert_eq!(close && st.t % 10 == 0, st.edges.contains(&(a, b)), "step {}", st.t);
            }
        }
        links += st.edges.len();
        // measurements inside the FoV only, and "in view" names surveyed landmarks
        for v in &st.vehicles {
            assert!(v.measurements.iter().all(|z| s.filter.fov.contains(z)));
            assert!(v.in_view.iter().all(|&j| j < run.landmarks.len()));
        }
    }
    assert!(links > 0, "robots meet in Dataset6");
    assert_eq!(run.landmarks.len(), 15);
    // --steps: a prefix of the same inputs
    let mut short = s.clone();
    short.steps = 10;
    assert_eq!(trial_inputs(&short, 0).steps[..], run.steps[..10]);
}

#[test]
fn initial_pose_fit_recovers_the_ground_truth_of_dataset6() {
    let Some(dir) = real_data("mrclam/MRCLAM_Dataset6") else { return };
    let ds = load_mrclam(&dir).unwrap();
    for robot in 2..=5 {
        let log = ds.robot(robot).unwrap();
        let gt = log.ground_truth_at(ds.start_time).unwrap();
        let fit = fit_initial_pose(log, &ds.landmarks_xy(), ds.start_time).unwrap();
        let dth = dmv_agent::models::wrap_angle(fit.theta - gt.theta);
        // robots 2, 3, 5 see 3 landmarks within 8-15 s; robot 4 only after
        // ~30 s, so its fit carries 30 s of odometry drift (0.41 m, 0.16 rad measured)
        assert!(fit.distance(&gt) < 0.5 && dth.abs() < 0.2, "robot {robot}: fit {fit:?} truth {gt:?}");
    }
}

#[test]
fn mrclam_dataset1_is_scored_on_the_map_alone() {
    let Some(dir) = real_data("mrclam/MRCLAM_Dataset1") else { return };
    let s = load_with("mrclam", Some(&dir)).unwrap();
    let d = s.dataset.as_ref().unwrap();
    assert!(d.scores_map && !d.scores_pose);
    assert!(d.team.notes.iter().any(|n| n.contains("scored on the map alone")), "{:?}", d.team.notes);
    let run = trial_inputs(&s, 0);
    assert!(run.steps.iter().all(|st| st.vehicles.iter().all(|v| !v.has_truth)));
    // initial poses fitted inside the arena, links from sightings below T_d
    assert!(run.initial_poses.iter().all(|p| s.area.contains(&p.position())), "{:?}", run.initial_poses);
    assert!(run.steps.iter().any(|st| !st.edges.is_empty()));
}

#[test]
fn victoria_park_four_virtual_vehicles_spread_over_the_park() {
    let Some(_) = real_data("victoria_park") else { return };
    let s = load("victoria-park").unwrap();
    let d = s.dataset.as_ref().unwrap();
    assert!(!d.scores_map && d.scores_pose);
    assert_eq!((s.vehicles.len(), s.steps), (4, 13_000));
    assert!(matches!(s.filter.vehicle_model, dmv_agent::VehicleModel::Ackermann(_)));
    assert_eq!(s.filter.sensor.bearing_offset, std::f64::consts::FRAC_PI_2);
    let run = trial_inputs(&s, 0);
    let p = &run.initial_poses;
    for a in 0..4 {
        for b in a + 1..4 {
            assert!(p[a].distance(&p[b]) > 50.0, "start points {a} and {b} too close: {p:?}");
        }
    }
    let mut scored = 0;
    for st in &run.steps {
        // 1 Hz map exchange: links only every 40th step
        if st.t % 40 != 0 {
            assert!(st.edges.is_empty(), "step {}", st.t);
        }
        for v in &st.vehicles {
            assert!(v
                .measurements
                .iter()
                .all(|z| z.range <= 75.0 && (0.0..=std::f64::consts::PI).contains(&z.bearing)));
            scored += usize::from(v.has_truth);
        }
    }
    // GPS at ~3 Hz on average over 13 000 steps of 25 ms, less its gaps
    assert!(scored > 2000 && scored < 13_000, "{scored}");
    assert!(run.steps.iter().any(|st| !st.edges.is_empty()));
}

const MINIMAL: &str = "seed = 1\ndt = 0.2\ncomm_range = 3.5\narea = { x = [0.0, 10.0], y = [0.0, 10.0] }
odometry = { sigma_speed = 0.03, sigma_turn = 0.3 }
sensor = { sigma_range = 0.5, sigma_bearing = 0.05, detection_probability = 0.7, clutter_intensity = 0.01 }
fov = { min_range = 0.8, max_range = 8.0, min_bearing = -0.576, max_bearing = 0.576 }
";

#[test]
fn dataset_table_errors_name_the_field() {
    let missing = format!("{MINIMAL}[dataset]\nkind = \"mrclam\"\ndir = \"/nonexistent/dmv\"\nrobots = [2, 3]\n");
    let e = parse(&missing, "t.toml").unwrap_err();
    assert_eq!(field_of(&e), "dataset.dir");
    assert!(e.to_string().contains("/nonexistent/dmv") && e.to_string().contains("--dataset"), "{e}");
    let here = std::env::temp_dir().display().to_string();
    let one = format!("{MINIMAL}[dataset]\nkind = \"mrclam\"\ndir = \"{here}\"\nrobots = [2]\n");
    assert_eq!(field_of(&parse(&one, "t.toml").unwrap_err()), "dataset.robots");
    let kind = format!("{MINIMAL}[dataset]\nkind = \"kitti\"\ndir = \"x\"\n");
    let e = parse(&kind, "t.toml").unwrap_err();
    assert!(e.to_string().contains("kitti"), "{e}");
    let with_vehicles = format!(
        "{MINIMAL}[[vehicles]]\ninitial_pose = {{ x = 1.0, y = 1.0, theta = 0.0 }}\ncontrols = [{{ steps = 1 }}]\n\
         [dataset]\nkind = \"mrclam\"\ndir = \"{here}\"\nrobots = [2, 3]\n"
    );
    assert_eq!(field_of(&parse(&with_vehicles, "t.toml").unwrap_err()), "vehicles");
    // a simulated scenario still needs steps and landmarks
    assert_eq!(field_of(&parse(MINIMAL, "t.toml").unwrap_err()), "steps");
}

/// A straight drive at 2 m/s with heading 0.7 rad and GPS every 0.2 s, one outlier at t = 10 s.
fn straight_park() -> crate::datasets::VictoriaPark {
    use crate::datasets::victoria::{ControlInput, GpsFix};
    let (th, v) = (0.7_f64, 2.0);
    let inputs = (0..1200).map(|i| ControlInput { t: 0.025 * f64::from(i), speed_encoder: v, steering: 0.0 }).collect();
    let mut gps: Vec<GpsFix> = (0..150)
        .map(|k| {
            let t = 0.2 * f64::from(k);
            GpsFix { t, x: 5.0 + v * t * th.cos(), y: 5.0 + v * t * th.sin() }
        })
        .collect();
    gps[50] = GpsFix { t: 10.0, x: 100.0, y: 100.0 };
    crate::datasets::VictoriaPark { inputs, detections: Vec::new(), scans: Vec::new(), gps }
}

#[test]
fn heading_fit_recovers_the_heading_of_a_straight_drive() {
    use crate::datasets::victoria_team::fit_heading;
    let vp = straight_park();
    let th = fit_heading(&vp, 0, 8.0).unwrap();
    assert!((th - 0.7).abs() <= 0.005, "{th}");
    // no fix in the span: no heading
    assert_eq!(fit_heading(&vp, 1199, 0.01), None);
}

#[test]
fn gps_outliers_are_not_consistent() {
    let vp = straight_park();
    assert!(!vp.gps_consistent(&vp.gps[50]));
    assert!(vp.gps_consistent(&vp.gps[10]));
    // the fixes next to the outlier see it, but only the outlier itself is judged here
    assert!(vp.gps_consistent(&vp.gps[100]));
}

/// A replay rebuilds a dataset scenario from what its log recorded: no folder is read (this
/// one does not exist), the vehicles start at the recorded poses, and the filter is the one
/// the scenario text gives, the same as when the dataset is loaded.
#[test]
fn a_recorded_dataset_scenario_parses_without_its_folder() {
    use crate::{parse_recorded, RecordedDataset, MRCLAM_TOML, VICTORIA_PARK_TOML};
    use dmv_agent::Pose;
    let poses = vec![Pose::new(1.0, 2.0, 0.5), Pose::new(-1.0, 0.0, 3.0)];
    let recorded = |landmarks: Vec<nalgebra::Vector2<f64>>| RecordedDataset {
        dir: "/no/such/mrclam".into(),
        initial_poses: poses.clone(),
        landmarks,
        steps: 40,
        scores_pose: false,
        notes: vec!["scored on the map alone".into()],
    };
    let r = recorded(vec![nalgebra::Vector2::new(3.0, 4.0)]);
    let s = parse_recorded(MRCLAM_TOML, "log:/header.scenario_text", &r).unwrap();
    assert_eq!(s.steps, 40);
    assert_eq!(s.vehicles.iter().map(|v| v.initial_pose).collect::<Vec<_>>(), poses);
    assert!(s.vehicles.iter().all(|v| v.controls.is_empty()));
    let d = s.dataset.as_ref().unwrap();
    assert_eq!((d.kind.as_str(), d.dir.to_str().unwrap()), ("mrclam", "/no/such/mrclam"));
    assert!(d.scores_map && !d.scores_pose);
    assert_eq!(d.team.notes, r.notes);
    assert!(trial_inputs(&s, 0).steps.is_empty(), "the inputs are the log's");
    // the [filter] table of the text, as when the dataset is read ([filter] sets delta)
    assert_eq!(s.filter.particles, 200);
    assert_eq!(s.filter.delta, 0.17);
    assert_eq!(s.filter.extraction, dmv_agent::Extraction::PerComponent);
    assert_eq!(s.ospa_cutoff, 1.0);
    // Victoria Park: no landmark truth, so no map score
    let s = parse_recorded(VICTORIA_PARK_TOML, "log", &recorded(vec![])).unwrap();
    assert!(!s.dataset.as_ref().unwrap().scores_map);
    assert_eq!(s.dataset.as_ref().unwrap().kind, "victoria-park");
    // a simulated scenario ignores what a dataset would have recorded
    let sim = parse_recorded(crate::PAPER_SIM_TOML, "log", &r).unwrap();
    assert!(sim.dataset.is_none());
    assert_eq!(sim, parse(crate::PAPER_SIM_TOML, "log").unwrap());
}
