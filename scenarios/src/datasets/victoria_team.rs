//! A team's inputs from the Victoria Park dataset (Section VII-C) as a [`SimRun`]: the single
//! vehicle's 40 Hz input stream cut into virtual vehicles ([`VictoriaPark::spread_cut`]), run
//! side by side from step 0.
//!
//! - **Steps**: one filter step per control input (T = 0.025 s, the input spacing): step `k` of
//!   virtual vehicle `v` applies input `start_v + k` over `[t_i, t_{i+1})` with the car model
//!   (55)-(58) (`Control::speed` = encoder speed, `Control::turn_rate` = steering angle) and then
//!   corrects with the detections of the scans stamped in that interval, bearings raw in the laser
//!   frame (the filter's sensor adds the footnote-3 offset π/2), detections outside the FoV
//!   (range above 75 m) dropped as the paper does.
//! - **Truth**: GPS only. A step is scored where a GPS fix is stamped inside its interval (so
//!   the estimate and the fix are at most 25 ms apart); GPS gives no heading, so the truth pose's
//!   heading is 0 and only the position is compared. There is no landmark truth.
//! - **Adjacency**: map exchange at 1 Hz: links are up only on every `exchange_every`-th step
//!   (40 steps of 25 ms), between vehicles whose GPS positions (linearly interpolated between
//!   fixes, held beyond the ends) are at most `comm_range` (350 m) apart.
//! - **Initial poses**: position of the GPS fix at the window's start (the cut only starts
//!   windows at a fix), heading given per vehicle (from a single-vehicle run, see the scenario
//!   file) or else the direction of the GPS track ([`VictoriaPark::gps_heading`]).

use super::mrclam_team::{DatasetTeam, TeamError};
use super::victoria::{VictoriaPark, CUT_GRID};
use crate::sim::{SimRun, SimStep, VehicleStep};
use dmv_agent::{Control, FieldOfView, Pose};

/// Baseline and longest span for the GPS-track heading of a start point ([`VictoriaPark::gps_heading`]).
pub const HEADING_BASELINE_M: f64 = 3.0;
pub const HEADING_MAX_SPAN_S: f64 = 15.0;

/// How the Victoria Park team is made.
#[derive(Clone, Debug, PartialEq)]
pub struct VictoriaSpec {
    pub vehicles: usize,
    pub inputs_per_vehicle: usize,
    /// Steps between map exchanges (40 at 40 Hz: 1 Hz).
    pub exchange_every: usize,
    /// Links iff the GPS distance is at most this [m].
    pub comm_range: f64,
    /// Initial headings per vehicle [rad]; `None`: from the GPS track.
    pub initial_headings: Option<Vec<f64>>,
    /// Detections outside are dropped (bearing in the laser frame, as in the file).
    pub fov: FieldOfView,
    /// Run only the first `steps` steps.
    pub steps: Option<usize>,
}

/// The GPS position at `t`: linear between the bracketing fixes, the first / last fix outside.
fn gps_position(vp: &VictoriaPark, t: f64) -> Option<(f64, f64)> {
    let g = &vp.gps;
    let i = g.partition_point(|f| f.t <= t);
    match (i.checked_sub(1).and_then(|j| g.get(j)), g.get(i)) {
        (Some(a), Some(b)) if b.t > a.t => {
            let s = (t - a.t) / (b.t - a.t);
            Some((a.x + s * (b.x - a.x), a.y + s * (b.y - a.y)))
        }
        (Some(a), _) => Some((a.x, a.y)),
        (None, Some(b)) => Some((b.x, b.y)),
        (None, None) => None,
    }
}

/// Builds the team (see the module doc).
pub fn victoria_team(vp: &VictoriaPark, spec: &VictoriaSpec) -> Result<DatasetTeam, TeamError> {
    let cut = vp
        .spread_cut(spec.vehicles, spec.inputs_per_vehicle, CUT_GRID)
        .map_err(|e| TeamError::Invalid(e.to_string()))?;
    if spec.exchange_every == 0 {
        return Err(TeamError::Invalid("exchange_every must be at least 1".into()));
    }
    if let Some(h) = &spec.initial_headings {
        if h.len() != spec.vehicles || h.iter().any(|x| !x.is_finite()) {
            return Err(TeamError::Invalid(format!(
                "initial_headings: {} finite values needed, got {:?}",
                spec.vehicles, h
            )));
        }
    }
    let n = spec.steps.unwrap_or(spec.inputs_per_vehicle);
    if n == 0 || n > spec.inputs_per_vehicle {
        return Err(TeamError::TooShort { available: spec.inputs_per_vehicle, asked: n, dt: 0.025 });
    }
    let mut notes = vec![
        "Victoria Park: no landmark ground truth, OSPA not scored; localization error against GPS at the steps \
         with a GPS fix inside the step"
            .to_string(),
    ];
    let mut initial_poses = Vec::with_capacity(cut.len());
    for (v, w) in cut.iter().enumerate() {
        let theta = match &spec.initial_headings {
            Some(h) => h[v],
            None => vp.gps_heading(w.start_gps.t, HEADING_BASELINE_M, HEADING_MAX_SPAN_S).ok_or_else(|| {
                TeamError::Invalid(format!("vehicle {v}: no GPS track to take an initial heading from"))
            })?,
        };
        initial_poses.push(Pose::new(w.start_gps.x, w.start_gps.y, theta));
        notes.push(format!(
            "virtual vehicle {v}: inputs {}..{} (t = {:.1}..{:.1} s), start ({:.1}, {:.1}) heading {:.3} rad",
            w.start_index,
            w.start_index + w.len,
            w.t_start,
            w.t_end,
            w.start_gps.x,
            w.start_gps.y,
            theta
        ));
    }
    let mut last_truth = initial_poses.clone();
    let mut steps = Vec::with_capacity(n);
    for k in 0..n {
        let mut vehicles = Vec::with_capacity(cut.len());
        let mut positions = Vec::with_capacity(cut.len());
        for (v, w) in cut.iter().enumerate() {
            let i = w.start_index + k;
            let input = vp.inputs[i];
            let t1 = vp.inputs.get(i + 1).map_or(input.t + 0.025, |x| x.t);
            let measurements = vp
                .scans_between(input.t, t1)
                .iter()
                .flat_map(|s| vp.scan_detections(s))
                .map(|d| d.raw_measurement())
                .filter(|z| spec.fov.contains(z))
                .collect();
            let fix = vp.gps.get(vp.gps.partition_point(|g| g.t < input.t)).filter(|g| g.t < t1);
            if let Some(g) = fix {
                last_truth[v] = Pose::new(g.x, g.y, 0.0);
            }
            positions.push(gps_position(vp, t1).unwrap_or((last_truth[v].x, last_truth[v].y)));
            vehicles.push(VehicleStep {
                true_pose: last_truth[v],
                has_truth: fix.is_some(),
                odometry: Control::new(input.speed_encoder, input.steering),
                measurements,
                in_view: Vec::new(),
            });
        }
        let mut edges = Vec::new();
        if k % spec.exchange_every == 0 {
            for a in 0..positions.len() {
                for b in a + 1..positions.len() {
                    let d = (positions[a].0 - positions[b].0).hypot(positions[a].1 - positions[b].1);
                    if d <= spec.comm_range {
                        edges.push((a, b));
                    }
                }
            }
        }
        steps.push(SimStep { t: k, vehicles, edges });
    }
    Ok(DatasetTeam { run: SimRun { landmarks: Vec::new(), initial_poses, steps }, notes })
}
