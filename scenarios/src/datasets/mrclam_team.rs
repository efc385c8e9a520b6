//! A team's inputs from an MRCLAM sub-dataset (Section VII-B): the chosen robots' odometry and
//! landmark measurements resampled into filter steps of `dt` on the common clock
//! ([`MrclamDataset::steps`]), the Vicon truth at each step's end, the adjacency, and the truth
//! map, as a [`SimRun`] — the same currency the simulator produces, so `run`, `launch` and
//! `run --record` / `replay` take it unchanged.
//!
//! - **Clock**: step `k` covers `[t0 + k·dt, t0 + (k+1)·dt)` with `t0` the dataset's common start
//!   (the latest first odometry row of the five robots); its pose is the one at the step's end.
//! - **Truth poses**: Vicon ground truth interpolated at the step's end. A folder without robot
//!   ground truth (Dataset1) has none: those steps are not scored on localization.
//! - **Initial poses**: the ground truth at `t0`. Without ground truth, they are fitted to the
//!   first seconds of landmark sightings against `Landmark_Groundtruth.dat`
//!   ([`fit_initial_pose`]), and the run's notes say so.
//! - **Measurements**: the landmark measurements of the step inside the filter's FoV (the others
//!   are dropped, as the paper sets the FoV to [−0.576, 0.576] rad × [0.8, 8] m).
//! - **Truth map**: the landmark ground truth; landmark `j` is "in view" at a step where the robot
//!   measured it (its barcode identifies it), so the truth map RFS at `t` is every landmark some
//!   robot has detected up to `t` (Section VII: "been in the FoV of some robot").
//! - **Adjacency**: the undirected link (a, b) is up iff the ground-truth positions are closer
//!   than `T_d`. Without ground truth (Dataset1), iff one of the two robots measured the other
//!   (their barcodes are in `Barcodes.dat`) at a range below `T_d` within the last
//!   [`SIGHTING_WINDOW`] seconds: the only evidence of the robots' distance in such a folder.

use super::mrclam::{MrclamDataset, RobotLog};
use crate::sim::{distance_edges, SimRun, SimStep, VehicleStep};
use dmv_agent::models::wrap_angle;
use dmv_agent::{FieldOfView, Measurement, Pose};
use nalgebra::Vector2;

/// Windows of sightings \[s\] the initial-pose fit tries in turn when there is no ground truth:
/// the first one in which the robot saw [`FIT_MIN_LANDMARKS`] different landmarks (short
/// windows keep the odometry drift inside the fit small).
pub const FIT_WINDOWS: [f64; 5] = [8.0, 15.0, 30.0, 60.0, 120.0];
/// Distinct landmarks the fit needs.
pub const FIT_MIN_LANDMARKS: usize = 3;
/// Without ground truth, a sighting keeps a link up for this long \[s\].
pub const SIGHTING_WINDOW: f64 = 2.0;

/// A team built from a dataset: the inputs and what the report should say about them.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetTeam {
    pub run: SimRun,
    /// Plain-language facts about the scoring (e.g. "scored on the map alone").
    pub notes: Vec<String>,
}

/// Why the team could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TeamError {
    #[error("robot {0} is not in the dataset (robots are subjects 1-5)")]
    UnknownRobot(u32),
    #[error("robot {robot} is listed twice")]
    DuplicateRobot { robot: u32 },
    #[error("the dataset spans {available} steps of {dt} s, {asked} asked for")]
    TooShort { available: usize, asked: usize, dt: f64 },
    #[error("robot {robot}: no ground truth at the start and no landmark sightings to fit an initial pose to")]
    NoInitialPose { robot: u32 },
    #[error("{0}")]
    Invalid(String),
}

/// The team of robots `robots` (subjects, vehicle `i` is `robots[i]`) over `steps` steps of `dt`
/// (all the dataset holds when `None`), links below `comm_range`.
pub fn mrclam_team(
    ds: &MrclamDataset,
    robots: &[u32],
    dt: f64,
    comm_range: f64,
    fov: &FieldOfView,
    steps: Option<usize>,
) -> Result<DatasetTeam, TeamError> {
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(TeamError::Invalid(format!("dt must be positive, got {dt}")));
    }
    let mut logs: Vec<&RobotLog> = Vec::with_capacity(robots.len());
    for (i, &r) in robots.iter().enumerate() {
        if robots[..i].contains(&r) {
            return Err(TeamError::DuplicateRobot { robot: r });
        }
        logs.push(ds.robot(r).ok_or(TeamError::UnknownRobot(r))?);
    }
    let available = ds.step_count(dt);
    let n = steps.unwrap_or(available);
    if n > available || n == 0 {
        return Err(TeamError::TooShort { available, asked: n, dt });
    }
    let t0 = ds.start_time;
    let with_truth = logs.iter().all(|l| l.has_ground_truth());
    let landmarks: Vec<Vector2<f64>> = ds.landmarks.iter().map(|l| Vector2::new(l.x, l.y)).collect();
    let index_of = |subject: u32| ds.landmarks.iter().position(|l| l.subject == subject);
    let mut notes = Vec::new();
    let mut initial_poses = Vec::with_capacity(logs.len());
    for log in &logs {
        let pose = match log.ground_truth_at(t0) {
            Some(p) => p,
            None => {
                let p = fit_initial_pose(log, &ds.landmarks_xy(), t0)
                    .ok_or(TeamError::NoInitialPose { robot: log.robot })?;
                notes.push(format!(
                    "robot {}: no ground truth at the start; initial pose ({:.2}, {:.2}, {:.3}) fitted to its \
                     first landmark sightings (see fit_initial_pose)",
                    log.robot, p.x, p.y, p.theta
                ));
                p
            }
        };
        initial_poses.push(pose);
    }
    if !with_truth {
        notes.push(
            "no robot ground truth in this folder: scored on the map alone (localization error not measured); \
             links from robot sightings"
                .to_string(),
        );
    }
    let per_robot: Vec<_> = logs.iter().map(|l| l.steps(t0, dt, n)).collect();
    let mut last_truth = initial_poses.clone();
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let t_end = t0 + (k + 1) as f64 * dt;
        let mut vehicles = Vec::with_capacity(logs.len());
        for (i, (log, robot_steps)) in logs.iter().zip(&per_robot).enumerate() {
            let input = &robot_steps[k];
            let truth = log.ground_truth_at(t_end);
            if let Some(p) = truth {
                last_truth[i] = p;
            }
            // measurements outside the FoV the filter assumes are dropped (the paper's FoV setting)
            let kept: Vec<(u32, Measurement)> = input
                .landmark_ids
                .iter()
                .zip(&input.measurements)
                .filter(|(_, z)| fov.contains(z))
                .map(|(&s, z)| (s, *z))
                .collect();
            let mut in_view: Vec<usize> = kept.iter().filter_map(|(s, _)| index_of(*s)).collect();
            in_view.sort_unstable();
            in_view.dedup();
            // the barcode's landmark is the label a known-association baseline uses
            let labels = kept.iter().map(|(s, _)| index_of(*s)).collect();
            vehicles.push(VehicleStep {
                true_pose: last_truth[i],
                has_truth: truth.is_some(),
                odometry: input.control,
                measurements: kept.into_iter().map(|(_, z)| z).collect(),
                in_view,
                labels,
            });
        }
        let edges = if vehicles.iter().all(|v| v.has_truth) {
            let poses: Vec<Pose> = vehicles.iter().map(|v| v.true_pose).collect();
            distance_edges(&poses, comm_range)
        } else {
            sighting_edges(&logs, t_end, comm_range)
        };
        out.push(SimStep { t: k, vehicles, edges });
    }
    Ok(DatasetTeam {
        run: SimRun { landmarks, initial_scans: vec![Vec::new(); initial_poses.len()], initial_poses, steps: out },
        notes,
    })
}

/// Links from sightings: (a, b), a < b, iff robot a saw robot b or b saw a at a range below
/// `range` in `(t − SIGHTING_WINDOW, t]`.
fn sighting_edges(logs: &[&RobotLog], t: f64, range: f64) -> Vec<(usize, usize)> {
    let saw = |a: &RobotLog, b: u32| {
        let s = &a.robot_sightings;
        let lo = s.partition_point(|m| m.t <= t - SIGHTING_WINDOW);
        let hi = s.partition_point(|m| m.t <= t);
        s[lo..hi.max(lo)].iter().any(|m| m.subject == b && m.measurement.range < range)
    };
    let mut edges = Vec::new();
    for a in 0..logs.len() {
        for b in a + 1..logs.len() {
            if saw(logs[a], logs[b].robot) || saw(logs[b], logs[a].robot) {
                edges.push((a, b));
            }
        }
    }
    edges
}

impl MrclamDataset {
    /// `(subject, position)` of every surveyed landmark.
    #[must_use]
    pub fn landmarks_xy(&self) -> Vec<(u32, Vector2<f64>)> {
        self.landmarks.iter().map(|l| (l.subject, Vector2::new(l.x, l.y))).collect()
    }
}

/// The pose at `t0` that best explains the landmark sightings of `[t0, t0 + w)`, given
/// the odometry dead-reckoned from `t0` and the surveyed landmark positions: least squares on
/// the range-bearing residuals (59), started from a grid of 72 headings (each with the position
/// that the sightings imply on average) and refined by Gauss-Newton. `w` is the first of
/// [`FIT_WINDOWS`] with sightings of [`FIT_MIN_LANDMARKS`] landmarks; `None` if none has.
#[must_use]
pub fn fit_initial_pose(log: &RobotLog, landmarks: &[(u32, Vector2<f64>)], t0: f64) -> Option<Pose> {
    FIT_WINDOWS.iter().find_map(|&w| fit_in_window(log, landmarks, t0, w))
}

/// [`fit_initial_pose`] over the sightings of `[t0, t0 + window)`; `None` with fewer than
/// [`FIT_MIN_LANDMARKS`] distinct landmarks seen.
fn fit_in_window(log: &RobotLog, landmarks: &[(u32, Vector2<f64>)], t0: f64, window: f64) -> Option<Pose> {
    // (relative pose at the sighting in the start frame, landmark position, measurement)
    let rel = dead_reckoned(log, t0, t0 + window);
    let obs: Vec<(Pose, Vector2<f64>, Measurement)> = log
        .landmark_measurements
        .iter()
        .filter(|m| m.t >= t0 && m.t < t0 + window)
        .filter_map(|m| {
            let (_, pos) = landmarks.iter().find(|(s, _)| *s == m.subject)?;
            let i = rel.partition_point(|(t, _)| *t <= m.t).saturating_sub(1);
            Some((rel[i].1, *pos, m.measurement))
        })
        .collect();
    let mut subjects: Vec<u32> =
        log.landmark_measurements.iter().filter(|m| m.t >= t0 && m.t < t0 + window).map(|m| m.subject).collect();
    subjects.sort_unstable();
    subjects.dedup();
    if subjects.len() < FIT_MIN_LANDMARKS {
        return None;
    }
    let cost = |p: &Pose| residuals(p, &obs).iter().map(|r| r * r).sum::<f64>();
    let mut best: Option<(f64, Pose)> = None;
    for k in 0..72 {
        let th = -std::f64::consts::PI + k as f64 * std::f64::consts::PI / 36.0;
        // position implied by each sighting for this heading, averaged
        let mut acc = Vector2::zeros();
        for (d, m, z) in &obs {
            let start_rot =
                |v: Vector2<f64>| Vector2::new(th.cos() * v.x - th.sin() * v.y, th.sin() * v.x + th.cos() * v.y);
            let a = d.theta + z.bearing;
            let local = Vector2::new(d.x + z.range * a.cos(), d.y + z.range * a.sin());
            acc += m - start_rot(local);
        }
        let p = gauss_newton(Pose::new(acc.x / obs.len() as f64, acc.y / obs.len() as f64, th), &obs);
        let c = cost(&p);
        if best.as_ref().is_none_or(|(b, _)| c < *b) {
            best = Some((c, p));
        }
    }
    best.map(|(_, p)| p)
}

/// `(t, pose relative to the pose at t0)` at every odometry row in `[t0, t1]`, unicycle (54)
/// integrated row by row (zero-order hold), starting with `(t0, 0)`.
fn dead_reckoned(log: &RobotLog, t0: f64, t1: f64) -> Vec<(f64, Pose)> {
    let mut out = vec![(t0, Pose::default())];
    let mut p = Pose::default();
    let mut t = t0;
    let lo = log.odometry.partition_point(|o| o.t <= t0).saturating_sub(1);
    for (i, o) in log.odometry.iter().enumerate().skip(lo) {
        let next_t = log.odometry.get(i + 1).map_or(t1, |n| n.t.min(t1));
        if next_t <= t {
            continue;
        }
        let span = next_t - t;
        p = Pose::new(
            p.x + span * p.theta.cos() * o.control.speed,
            p.y + span * p.theta.sin() * o.control.speed,
            wrap_angle(p.theta + span * o.control.turn_rate),
        );
        t = next_t;
        out.push((t, p));
        if t >= t1 {
            break;
        }
    }
    out
}

/// The pose at the sighting: the start pose composed with the relative pose `d`.
fn compose(start: &Pose, d: &Pose) -> Pose {
    let (s, c) = start.theta.sin_cos();
    Pose::new(start.x + c * d.x - s * d.y, start.y + s * d.x + c * d.y, start.theta + d.theta)
}

fn residuals(start: &Pose, obs: &[(Pose, Vector2<f64>, Measurement)]) -> Vec<f64> {
    let mut r = Vec::with_capacity(2 * obs.len());
    for (d, m, z) in obs {
        let p = compose(start, d);
        let dx = m.x - p.x;
        let dy = m.y - p.y;
        r.push((z.range - dx.hypot(dy)) / 0.5);
        r.push(wrap_angle(z.bearing - (dy.atan2(dx) - p.theta)) / 0.05);
    }
    r
}

/// Gauss-Newton on the start pose with a numerical Jacobian (20 iterations, step halving).
fn gauss_newton(mut p: Pose, obs: &[(Pose, Vector2<f64>, Measurement)]) -> Pose {
    let cost = |p: &Pose| residuals(p, obs).iter().map(|r| r * r).sum::<f64>();
    for _ in 0..20 {
        let r0 = residuals(&p, obs);
        let h = 1e-6;
        let shifted =
            [Pose::new(p.x + h, p.y, p.theta), Pose::new(p.x, p.y + h, p.theta), Pose::new(p.x, p.y, p.theta + h)];
        let cols: Vec<Vec<f64>> =
            shifted.iter().map(|q| residuals(q, obs).iter().zip(&r0).map(|(a, b)| (a - b) / h).collect()).collect();
        let mut jtj = nalgebra::Matrix3::<f64>::zeros();
        let mut jtr = nalgebra::Vector3::<f64>::zeros();
        for a in 0..3 {
            jtr[a] = cols[a].iter().zip(&r0).map(|(j, r)| j * r).sum();
            for b in 0..3 {
                jtj[(a, b)] = cols[a].iter().zip(&cols[b]).map(|(x, y)| x * y).sum();
            }
        }
        let Some(step) = jtj.try_inverse().map(|inv| inv * jtr) else { break };
        let c0 = cost(&p);
        let mut scale = 1.0;
        let mut moved = false;
        for _ in 0..10 {
            let q = Pose::new(p.x - scale * step[0], p.y - scale * step[1], wrap_angle(p.theta - scale * step[2]));
            if cost(&q) < c0 {
                p = q;
                moved = true;
                break;
            }
            scale *= 0.5;
        }
        if !moved || step.norm() < 1e-9 {
            break;
        }
    }
    Pose::new(p.x, p.y, wrap_angle(p.theta))
}
