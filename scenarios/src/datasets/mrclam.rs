//! Loader for one UTIAS MRCLAM sub-dataset folder (Section VII-B; formats in
//! `../shared/data/README.md`).
//!
//! - Measurements carry **barcodes**; they are mapped to subjects with the folder's own
//!   `Barcodes.dat` (the mapping differs between sub-datasets). Barcodes in no `Barcodes.dat` are
//!   dropped and counted ([`RobotStats::stray`]); sightings of other robots (subjects 1-5) are kept
//!   out of the landmark measurements, in [`RobotLog::robot_sightings`]; landmark measurements are
//!   those of the subjects listed in `Landmark_Groundtruth.dat` (6-20).
//! - Times are kept as absolute Unix epoch seconds (f64 resolves ~2.4e-7 s there, far below the
//!   files' 1 ms resolution).
//! - [`MrclamDataset::steps`] resamples odometry and measurements into filter steps of a chosen
//!   `dt` on the common clock; [`RobotLog::ground_truth_at`] interpolates the Vicon poses for scoring.

use super::parse::{id_field, non_empty, read_table, DatasetError, Schema};
use dmv_agent::models::wrap_angle;
use dmv_agent::{Control, Measurement, Pose};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Robots are subjects 1..=5 in every MRCLAM sub-dataset.
pub const ROBOT_SUBJECTS: std::ops::RangeInclusive<u32> = 1..=5;

const BARCODES: Schema<2> = Schema { columns: ["subject #", "barcode #"], time_column: None };
const LANDMARKS: Schema<5> =
    Schema { columns: ["subject #", "x [m]", "y [m]", "x std-dev [m]", "y std-dev [m]"], time_column: None };
const ODOMETRY: Schema<3> =
    Schema { columns: ["time [s]", "forward velocity [m/s]", "angular velocity [rad/s]"], time_column: Some(0) };
const MEASUREMENTS: Schema<4> =
    Schema { columns: ["time [s]", "barcode #", "range [m]", "bearing [rad]"], time_column: Some(0) };
const GROUND_TRUTH: Schema<4> =
    Schema { columns: ["time [s]", "x [m]", "y [m]", "orientation [rad]"], time_column: Some(0) };

/// The barcode → subject mapping of one sub-dataset (`Barcodes.dat`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Barcodes {
    /// barcode → subject.
    pub subject_of: BTreeMap<u32, u32>,
}

impl Barcodes {
    /// The subject wearing `barcode`, `None` for a stray barcode.
    #[must_use]
    pub fn subject(&self, barcode: u32) -> Option<u32> {
        self.subject_of.get(&barcode).copied()
    }

    /// The barcode worn by `subject`.
    #[must_use]
    pub fn barcode(&self, subject: u32) -> Option<u32> {
        self.subject_of.iter().find(|(_, &s)| s == subject).map(|(&b, _)| b)
    }
}

/// A landmark's surveyed position and its standard deviations (`Landmark_Groundtruth.dat`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LandmarkTruth {
    pub subject: u32,
    pub x: f64,
    pub y: f64,
    pub sigma_x: f64,
    pub sigma_y: f64,
}

/// One odometry row: the commanded control from `t` until the next row.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OdometrySample {
    pub t: f64,
    pub control: Control,
}

/// One range-bearing measurement, with the barcode seen and the subject it maps to.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimedMeasurement {
    pub t: f64,
    pub barcode: u32,
    pub subject: u32,
    pub measurement: Measurement,
}

/// One Vicon ground-truth pose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthSample {
    pub t: f64,
    pub pose: Pose,
}

/// Everything logged by one robot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotLog {
    /// The robot's subject number (1..=5).
    pub robot: u32,
    pub odometry: Vec<OdometrySample>,
    /// Measurements of landmarks (subjects in `Landmark_Groundtruth.dat`), time-ordered.
    pub landmark_measurements: Vec<TimedMeasurement>,
    /// Measurements of other robots (subjects 1-5), time-ordered; not used by the landmark filter.
    pub robot_sightings: Vec<TimedMeasurement>,
    /// Vicon poses, time-ordered; empty when the folder has no `RobotN_Groundtruth.dat`.
    pub ground_truth: Vec<GroundTruthSample>,
    /// `∫v dt` and `∫ω dt` from the first odometry time up to each odometry row (zero-order hold).
    cumulative: Vec<(f64, f64)>,
}

/// Counts gathered while loading one robot.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RobotStats {
    pub robot: u32,
    pub odometry_rows: usize,
    pub measurement_rows: usize,
    pub landmark_measurements: usize,
    pub robot_sightings: usize,
    /// Measurements whose barcode is in no `Barcodes.dat` entry: dropped.
    pub stray: usize,
    pub stray_barcodes: BTreeSet<u32>,
    /// Measurements whose barcode maps to a subject that is neither a robot nor a surveyed
    /// landmark: dropped.
    pub unsurveyed: usize,
    pub ground_truth_rows: usize,
}

/// Counts gathered while loading a sub-dataset.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LoadStats {
    pub robots: Vec<RobotStats>,
}

impl LoadStats {
    #[must_use]
    pub fn stray(&self) -> usize {
        self.robots.iter().map(|r| r.stray).sum()
    }

    #[must_use]
    pub fn robot_sightings(&self) -> usize {
        self.robots.iter().map(|r| r.robot_sightings).sum()
    }

    #[must_use]
    pub fn landmark_measurements(&self) -> usize {
        self.robots.iter().map(|r| r.landmark_measurements).sum()
    }
}

/// One filter step's input: the control over `[t_start, t_start + dt)` and the landmark
/// measurements taken in that interval.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepInput {
    pub t_start: f64,
    pub dt: f64,
    /// Time-weighted mean of the odometry over the step (see [`MrclamDataset::steps`]).
    pub control: Control,
    pub measurements: Vec<Measurement>,
    /// The subject of each measurement, in the same order (for known-association baselines).
    pub landmark_ids: Vec<u32>,
}

/// One MRCLAM sub-dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MrclamDataset {
    /// Robots 1..=5, in order.
    pub robots: Vec<RobotLog>,
    /// Surveyed landmarks, in subject order.
    pub landmarks: Vec<LandmarkTruth>,
    pub barcodes: Barcodes,
    pub stats: LoadStats,
    /// The common start: the latest first-odometry time over the robots (every robot has control
    /// input from here on) [Unix s].
    pub start_time: f64,
    /// The common end: the earliest last-odometry time over the robots [Unix s].
    pub end_time: f64,
}

/// Loads the sub-dataset folder `dir` (e.g. `.../mrclam/MRCLAM_Dataset6`).
///
/// Needs `Barcodes.dat`, `Landmark_Groundtruth.dat` and `RobotN_Odometry.dat` /
/// `RobotN_Measurement.dat` for N = 1..=5; `RobotN_Groundtruth.dat` is optional.
pub fn load_mrclam(dir: &Path) -> Result<MrclamDataset, DatasetError> {
    let barcodes = load_barcodes(&dir.join("Barcodes.dat"))?;
    let landmarks = load_landmarks(&dir.join("Landmark_Groundtruth.dat"))?;
    let surveyed: BTreeSet<u32> = landmarks.iter().map(|l| l.subject).collect();
    let mut robots = Vec::new();
    let mut stats = LoadStats::default();
    for robot in ROBOT_SUBJECTS {
        let (log, robot_stats) = load_robot(dir, robot, &barcodes, &surveyed)?;
        robots.push(log);
        stats.robots.push(robot_stats);
    }
    // Odometry files are non-empty (checked), so first()/last() exist.
    let start_time = robots.iter().filter_map(|r| r.odometry.first()).map(|o| o.t).fold(f64::NEG_INFINITY, f64::max);
    let end_time = robots.iter().filter_map(|r| r.odometry.last()).map(|o| o.t).fold(f64::INFINITY, f64::min);
    Ok(MrclamDataset { robots, landmarks, barcodes, stats, start_time, end_time })
}

fn load_barcodes(path: &Path) -> Result<Barcodes, DatasetError> {
    let rows = non_empty(path, read_table(path, &BARCODES)?)?;
    let mut subject_of = BTreeMap::new();
    let mut first_line = BTreeMap::new();
    for row in &rows {
        let subject = id_field(path, row, &BARCODES, 0)?;
        let barcode = id_field(path, row, &BARCODES, 1)?;
        if let Some(&first) = first_line.get(&barcode) {
            return Err(DatasetError::Duplicate {
                path: path.to_path_buf(),
                line: row.line,
                column: 2,
                name: BARCODES.columns[1],
                key: barcode,
                first_line: first,
            });
        }
        first_line.insert(barcode, row.line);
        subject_of.insert(barcode, subject);
    }
    Ok(Barcodes { subject_of })
}

fn load_landmarks(path: &Path) -> Result<Vec<LandmarkTruth>, DatasetError> {
    let rows = non_empty(path, read_table(path, &LANDMARKS)?)?;
    let mut by_subject: BTreeMap<u32, (usize, LandmarkTruth)> = BTreeMap::new();
    for row in &rows {
        let subject = id_field(path, row, &LANDMARKS, 0)?;
        if ROBOT_SUBJECTS.contains(&subject) {
            return Err(DatasetError::InvalidValue {
                path: path.to_path_buf(),
                line: row.line,
                column: 1,
                name: LANDMARKS.columns[0],
                value: row.values[0],
                reason: "subjects 1-5 are robots, not landmarks",
            });
        }
        for column in [3, 4] {
            if row.values[column] < 0.0 {
                return Err(DatasetError::InvalidValue {
                    path: path.to_path_buf(),
                    line: row.line,
                    column: column + 1,
                    name: LANDMARKS.columns[column],
                    value: row.values[column],
                    reason: "a standard deviation cannot be negative",
                });
            }
        }
        if let Some((first, _)) = by_subject.get(&subject) {
            return Err(DatasetError::Duplicate {
                path: path.to_path_buf(),
                line: row.line,
                column: 1,
                name: LANDMARKS.columns[0],
                key: subject,
                first_line: *first,
            });
        }
        let [_, x, y, sigma_x, sigma_y] = row.values;
        by_subject.insert(subject, (row.line, LandmarkTruth { subject, x, y, sigma_x, sigma_y }));
    }
    Ok(by_subject.into_values().map(|(_, l)| l).collect())
}

fn load_robot(
    dir: &Path,
    robot: u32,
    barcodes: &Barcodes,
    surveyed: &BTreeSet<u32>,
) -> Result<(RobotLog, RobotStats), DatasetError> {
    let odo_path = dir.join(format!("Robot{robot}_Odometry.dat"));
    let odometry: Vec<OdometrySample> = non_empty(&odo_path, read_table(&odo_path, &ODOMETRY)?)?
        .iter()
        .map(|r| OdometrySample { t: r.values[0], control: Control::new(r.values[1], r.values[2]) })
        .collect();

    let meas_path = dir.join(format!("Robot{robot}_Measurement.dat"));
    let rows = read_table(&meas_path, &MEASUREMENTS)?;
    let mut stats =
        RobotStats { robot, odometry_rows: odometry.len(), measurement_rows: rows.len(), ..Default::default() };
    let mut landmark_measurements = Vec::new();
    let mut robot_sightings = Vec::new();
    for row in &rows {
        let barcode = id_field(&meas_path, row, &MEASUREMENTS, 1)?;
        if row.values[2] < 0.0 {
            return Err(DatasetError::InvalidValue {
                path: meas_path.clone(),
                line: row.line,
                column: 3,
                name: MEASUREMENTS.columns[2],
                value: row.values[2],
                reason: "a range cannot be negative",
            });
        }
        let Some(subject) = barcodes.subject(barcode) else {
            stats.stray += 1;
            stats.stray_barcodes.insert(barcode);
            continue;
        };
        let m = TimedMeasurement {
            t: row.values[0],
            barcode,
            subject,
            measurement: Measurement::new(row.values[2], row.values[3]),
        };
        if ROBOT_SUBJECTS.contains(&subject) {
            robot_sightings.push(m);
        } else if surveyed.contains(&subject) {
            landmark_measurements.push(m);
        } else {
            stats.unsurveyed += 1;
        }
    }
    stats.landmark_measurements = landmark_measurements.len();
    stats.robot_sightings = robot_sightings.len();

    let gt_path = dir.join(format!("Robot{robot}_Groundtruth.dat"));
    let ground_truth = if gt_path.exists() {
        read_table(&gt_path, &GROUND_TRUTH)?
            .iter()
            .map(|r| GroundTruthSample { t: r.values[0], pose: Pose::new(r.values[1], r.values[2], r.values[3]) })
            .collect()
    } else {
        Vec::new()
    };
    stats.ground_truth_rows = ground_truth.len();
    let log = RobotLog::new(robot, odometry, landmark_measurements, robot_sightings, ground_truth);
    Ok((log, stats))
}

impl RobotLog {
    /// Builds a log from time-ordered streams (times non-decreasing, as the loader guarantees).
    #[must_use]
    pub fn new(
        robot: u32,
        odometry: Vec<OdometrySample>,
        landmark_measurements: Vec<TimedMeasurement>,
        robot_sightings: Vec<TimedMeasurement>,
        ground_truth: Vec<GroundTruthSample>,
    ) -> Self {
        let mut cumulative = Vec::with_capacity(odometry.len());
        let mut acc = (0.0, 0.0);
        for (i, o) in odometry.iter().enumerate() {
            if i > 0 {
                let prev = &odometry[i - 1];
                let span = o.t - prev.t;
                acc.0 += prev.control.speed * span;
                acc.1 += prev.control.turn_rate * span;
            }
            cumulative.push(acc);
        }
        Self { robot, odometry, landmark_measurements, robot_sightings, ground_truth, cumulative }
    }

    /// Whether this robot has Vicon ground truth.
    #[must_use]
    pub fn has_ground_truth(&self) -> bool {
        !self.ground_truth.is_empty()
    }

    /// `(∫v dt, ∫ω dt)` from the first odometry time to `t`, with each odometry row held from its
    /// time until the next row's (zero-order hold); zero before the first row and after the last
    /// (the robot is not commanded outside its log).
    #[must_use]
    pub fn integrated_odometry(&self, t: f64) -> (f64, f64) {
        let n = self.odometry.partition_point(|o| o.t <= t);
        if n == 0 {
            return (0.0, 0.0);
        }
        let i = n - 1;
        let (v, w) = self.cumulative[i];
        if i + 1 == self.odometry.len() {
            return (v, w);
        }
        let o = &self.odometry[i];
        let held = t - o.t;
        (v + o.control.speed * held, w + o.control.turn_rate * held)
    }

    /// The ground-truth pose at `t`: linear in position, shortest arc in heading between the two
    /// bracketing Vicon samples; `None` outside the ground-truth time span or without ground truth.
    #[must_use]
    pub fn ground_truth_at(&self, t: f64) -> Option<Pose> {
        let gt = &self.ground_truth;
        let (first, last) = (gt.first()?, gt.last()?);
        if !(first.t..=last.t).contains(&t) {
            return None;
        }
        let n = gt.partition_point(|g| g.t <= t);
        let a = &gt[n.saturating_sub(1)];
        let Some(b) = gt.get(n) else { return Some(a.pose) };
        let span = b.t - a.t;
        let s = if span > 0.0 { (t - a.t) / span } else { 0.0 };
        Some(Pose::new(
            a.pose.x + s * (b.pose.x - a.pose.x),
            a.pose.y + s * (b.pose.y - a.pose.y),
            wrap_angle(a.pose.theta + s * wrap_angle(b.pose.theta - a.pose.theta)),
        ))
    }

    /// The time span `[first, last]` of the ground truth, if any.
    #[must_use]
    pub fn ground_truth_span(&self) -> Option<(f64, f64)> {
        Some((self.ground_truth.first()?.t, self.ground_truth.last()?.t))
    }

    /// Resamples this robot's log into `n` filter steps of `dt` seconds from `t0`; see
    /// [`MrclamDataset::steps`]. Returns no steps unless `dt > 0` and `t0` is finite.
    #[must_use]
    pub fn steps(&self, t0: f64, dt: f64, n: usize) -> Vec<StepInput> {
        if !(dt > 0.0 && dt.is_finite() && t0.is_finite()) {
            return Vec::new();
        }
        let meas = &self.landmark_measurements;
        // Cap the reservation: `n` is caller input and must not abort on a huge value.
        let mut out = Vec::with_capacity(n.min(1 << 16));
        let mut start_integral = self.integrated_odometry(t0);
        let mut lo = meas.partition_point(|m| m.t < t0);
        for k in 0..n {
            // Multiply rather than accumulate so step boundaries do not drift.
            let t_start = t0 + k as f64 * dt;
            let t_end = t0 + (k + 1) as f64 * dt;
            let end_integral = self.integrated_odometry(t_end);
            let span = t_end - t_start;
            let control =
                Control::new((end_integral.0 - start_integral.0) / span, (end_integral.1 - start_integral.1) / span);
            let hi = lo + meas[lo..].partition_point(|m| m.t < t_end);
            let taken = &meas[lo..hi];
            out.push(StepInput {
                t_start,
                dt,
                control,
                measurements: taken.iter().map(|m| m.measurement).collect(),
                landmark_ids: taken.iter().map(|m| m.subject).collect(),
            });
            start_integral = end_integral;
            lo = hi;
        }
        out
    }
}

impl MrclamDataset {
    /// Whether every robot has Vicon ground truth (false for Dataset1: score on the map alone).
    #[must_use]
    pub fn has_ground_truth(&self) -> bool {
        self.robots.iter().all(RobotLog::has_ground_truth)
    }

    /// The log of robot `robot` (subject 1..=5).
    #[must_use]
    pub fn robot(&self, robot: u32) -> Option<&RobotLog> {
        self.robots.iter().find(|r| r.robot == robot)
    }

    /// The number of whole steps of `dt` between [`Self::start_time`] and [`Self::end_time`].
    #[must_use]
    pub fn step_count(&self, dt: f64) -> usize {
        let n = ((self.end_time - self.start_time) / dt).floor();
        // NaN dt or span gives NaN n, which fails every comparison: no steps.
        if dt > 0.0 && n.is_finite() && n > 0.0 {
            n as usize
        } else {
            0
        }
    }

    /// Resamples robot `robot`'s log into `n` filter steps of `dt` seconds, step k covering
    /// `[t0 + k·dt, t0 + (k+1)·dt)`. `None` for an unknown robot.
    ///
    /// - **Control**: the time-weighted mean of the odometry over the step, each odometry row held
    ///   from its time until the next row's (zero-order hold; zero outside the log). So
    ///   `T·v̄ = ∫v dt` and `T·ω̄ = ∫ω dt` exactly: the heading increment `T·ω̄` of (54) is exact
    ///   and so is the distance travelled, whatever the odometry does inside the step; when the
    ///   odometry is constant over the step the mean *is* that control, so the unicycle is
    ///   integrated exactly up to (54)'s own first-order discretisation.
    /// - **Measurements**: a landmark measurement stamped `t` belongs to the step with
    ///   `t_start <= t < t_start + dt` (half-open, so consecutive calls with `t0' = t0 + n·dt` take
    ///   every measurement exactly once) and is meant to be applied in that step's update, i.e. at
    ///   the step's end `t_start + dt`: at most `dt` late, never early (causal).
    #[must_use]
    pub fn steps(&self, robot: u32, t0: f64, dt: f64, n: usize) -> Option<Vec<StepInput>> {
        Some(self.robot(robot)?.steps(t0, dt, n))
    }
}

#[cfg(test)]
#[path = "mrclam_tests.rs"]
mod tests;
