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
//! - **Truth**: GPS only, without its outliers ([`VictoriaPark::gps_outliers`]; the report's notes
//!   list them). A step is scored where a GPS fix is stamped inside its interval (so
//!   the estimate and the fix are at most 25 ms apart); GPS gives no heading, so the truth pose's
//!   heading is 0 and only the position is compared. There is no landmark truth.
//! - **Adjacency**: map exchange at 1 Hz: links are up only on every `exchange_every`-th step
//!   (40 steps of 25 ms), between vehicles whose GPS positions (linearly interpolated between
//!   fixes, held beyond the ends) are at most `comm_range` (350 m) apart.
//! - **Initial poses**: position of the GPS fix at the window's start (the cut only starts
//!   windows at a consistent fix), heading given per vehicle or else the heading at the window's
//!   first input of the whole dataset's track smoothed from odometry and GPS
//!   ([`super::gps_smoother`], which says why).

use super::gps_smoother::{smooth_track, SmoothedState, SmootherConfig};
use super::mrclam_team::{DatasetTeam, TeamError};
use super::victoria::{VictoriaPark, CUT_GRID};
use crate::sim::{SimRun, SimStep, VehicleStep};
use dmv_agent::{Control, FieldOfView, Measurement, Pose};

/// Seconds of GPS the initial-heading fit ([`fit_heading`]) uses.
pub const HEADING_FIT_S: f64 = 20.0;

/// The spacing of the control inputs \[s\] (40 Hz), the team's filter step.
const INPUT_DT: f64 = 0.025;

/// The initial heading at input `start` that best explains the GPS of the next `span` seconds:
/// the car model (55)-(58) without noise is dead-reckoned from the start fix for every heading
/// on a 0.005 rad grid, and the heading with the least mean distance to the fixes in the span
/// wins (the lowest on ties). `None` without a fix at the start or in the span.
#[must_use]
pub fn fit_heading(vp: &VictoriaPark, start: usize, span: f64) -> Option<f64> {
    let t0 = vp.inputs.get(start)?.t;
    let from = vp.gps_near(t0, super::victoria::GPS_TOLERANCE)?;
    let car = dmv_agent::ackermann::AckermannModel::victoria_park(INPUT_DT);
    let end = vp.inputs.partition_point(|u| u.t < t0 + span).max(start + 1);
    let inputs = &vp.inputs[start..end];
    let fixes: Vec<(usize, f64, f64)> = vp
        .gps
        .iter()
        .filter(|g| g.t > t0 && g.t < t0 + span)
        .map(|g| (inputs.partition_point(|u| u.t <= g.t), g.x, g.y))
        .collect();
    if fixes.is_empty() {
        return None;
    }
    let mut best: Option<(f64, f64)> = None;
    for k in 0..1257 {
        let th = -std::f64::consts::PI + 0.005 * f64::from(k);
        let mut pose = Pose::new(from.x, from.y, th);
        let mut next = 0;
        let mut err = 0.0;
        for (i, u) in inputs.iter().enumerate() {
            while next < fixes.len() && fixes[next].0 <= i {
                err += (pose.x - fixes[next].1).hypot(pose.y - fixes[next].2);
                next += 1;
            }
            pose = car.propagate(&pose, u.speed_encoder, u.steering, [0.0; 3]);
        }
        for f in &fixes[next..] {
            err += (pose.x - f.1).hypot(pose.y - f.2);
        }
        if err.is_finite() && best.is_none_or(|(e, _)| err < e) {
            best = Some((err, th));
        }
    }
    best.map(|(_, th)| th)
}

/// How the Victoria Park team is made.
#[derive(Clone, Debug, PartialEq)]
pub struct VictoriaSpec {
    pub vehicles: usize,
    pub inputs_per_vehicle: usize,
    /// Steps between map exchanges (40 at 40 Hz: 1 Hz).
    pub exchange_every: usize,
    /// Links iff the GPS distance is at most this \[m\].
    pub comm_range: f64,
    /// Initial headings per vehicle \[rad\]; `None`: from the GPS track.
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

/// The smoothed track of the whole dataset ([`smooth_track`]): from the GPS position at the first
/// input, with the heading fitted to its first [`HEADING_FIT_S`] seconds (0 without GPS there;
/// the smoother's heading prior is wide).
pub(crate) fn smoothed_track(vp: &VictoriaPark) -> Result<Vec<SmoothedState>, TeamError> {
    let t0 = vp.inputs.first().map_or(0.0, |u| u.t);
    let (x, y) = gps_position(vp, t0).ok_or_else(|| TeamError::Invalid("the dataset has no GPS fixes".into()))?;
    let theta = fit_heading(vp, 0, HEADING_FIT_S).unwrap_or(0.0);
    let car = dmv_agent::ackermann::AckermannModel::victoria_park(INPUT_DT);
    smooth_track(vp, &vp.gps, &car, Pose::new(x, y, theta), &SmootherConfig::default())
        .map_err(|e| TeamError::Invalid(format!("initial headings: {e}")))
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
        return Err(TeamError::TooShort { available: spec.inputs_per_vehicle, asked: n, dt: INPUT_DT });
    }
    let mut notes =
        vec!["Victoria Park: no landmark ground truth, OSPA not scored; localization error against GPS at the steps \
         with a GPS fix inside the step"
            .to_string()];
    // The cut is made on the file's GPS (it already refuses starts near an outlier); truth,
    // links and headings come from the GPS without its outliers.
    let (clean, removed) = vp.without_gps_outliers();
    let vp = &clean;
    if !removed.is_empty() {
        let at: Vec<String> = removed.iter().map(|g| format!("{:.3} s ({:.1}, {:.1})", g.t, g.x, g.y)).collect();
        notes.push(format!(
            "GPS: {} outlier fix(es) not used as truth or for links (each disagrees with most fixes within {} s): {}",
            removed.len(),
            super::victoria::GPS_NEIGHBOURHOOD_S,
            at.join(", ")
        ));
    }
    // (heading, where it comes from) per vehicle
    let headings: Vec<(f64, String)> = match &spec.initial_headings {
        Some(h) => h.iter().map(|&th| (th, "given".to_string())).collect(),
        None => {
            let track = smoothed_track(vp)?;
            let offsets: Vec<String> =
                cut.iter().map(|w| format!("{:+.4}", track[w.start_index].steering_offset)).collect();
            notes.push(format!(
                "GPS/odometry smoother: steering offset at the window starts {} rad (the filter's car model has none)",
                offsets.join(", ")
            ));
            cut.iter()
                .map(|w| {
                    let s = track[w.start_index];
                    (s.pose.theta, format!("GPS/odometry smoother, sd {:.3} rad", s.heading_sd))
                })
                .collect()
        }
    };
    let mut initial_poses = Vec::with_capacity(cut.len());
    for (v, (w, (theta, how))) in cut.iter().zip(&headings).enumerate() {
        initial_poses.push(Pose::new(w.start_gps.x, w.start_gps.y, *theta));
        notes.push(format!(
            "virtual vehicle {v}: inputs {}..{} (t = {:.1}..{:.1} s), start ({:.1}, {:.1}) heading {:.3} rad ({how})",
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
            let t1 = vp.inputs.get(i + 1).map_or(input.t + INPUT_DT, |x| x.t);
            let measurements: Vec<Measurement> = vp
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
                // no landmark labels in this dataset
                labels: vec![None; measurements.len()],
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
    Ok(DatasetTeam {
        run: SimRun {
            landmarks: Vec::new(),
            initial_scans: vec![Vec::new(); initial_poses.len()],
            initial_poses,
            steps,
        },
        notes,
    })
}
