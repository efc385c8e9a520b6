//! The per-step pose table of a run log: one CSV row per vehicle and step with the estimated
//! pose beside the true one and the step's metrics, for scripts (numpy, pandas, a spreadsheet)
//! that want more than the plots. `dmvslam report` writes it as `poses.csv`.
//!
//! Columns (header row first): `t, vehicle, x, y, theta, true_x, true_y, true_theta,
//! has_truth, position_error, ospa, ess, max_weight, resampled, components, measurements`.
//! Where a step has no truth pose (datasets between fixes), the true pose is the last known one
//! (as in [`Truth::poses`](crate::Truth)), `has_truth` is `false` and `position_error` is empty;
//! an unscored OSPA is empty too. Values are written with Rust's shortest round-trip format,
//! so they read back bit for bit.

use crate::record::{RunLog, StepRecord};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// One row of the pose table.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PoseRow {
    pub t: u64,
    pub vehicle: usize,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub true_x: Option<f64>,
    pub true_y: Option<f64>,
    pub true_theta: Option<f64>,
    pub has_truth: bool,
    /// `‖p̂ − p‖` as the run scored it; `None` where it was not scored.
    pub position_error: Option<f64>,
    pub ospa: Option<f64>,
    pub ess: f64,
    pub max_weight: f64,
    pub resampled: bool,
    /// Components of the estimated map.
    pub components: usize,
    /// Measurements of the step's scan, clutter included.
    pub measurements: usize,
}

/// Errors of writing the pose table.
#[derive(Debug, thiserror::Error)]
pub enum PoseTableError {
    /// The file could not be created or written.
    #[error("{}: cannot write the pose table: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// The CSV encoder failed.
    #[error("{}: cannot write the pose table: {source}", path.display())]
    Csv { path: PathBuf, source: csv::Error },
}

/// The rows of one step, in the order of its estimates (vehicle order as logged).
fn step_rows(step: &StepRecord) -> impl Iterator<Item = PoseRow> + '_ {
    step.estimates.iter().map(move |e| {
        let truth = step.truth.as_ref();
        let true_pose = truth.and_then(|tr| tr.poses.get(e.vehicle));
        let metrics = step.metrics.iter().find(|m| m.vehicle == e.vehicle);
        let finite = |v: f64| v.is_finite().then_some(v);
        PoseRow {
            t: step.t,
            vehicle: e.vehicle,
            x: e.pose.x,
            y: e.pose.y,
            theta: e.pose.theta,
            true_x: true_pose.map(|p| p.x),
            true_y: true_pose.map(|p| p.y),
            true_theta: true_pose.map(|p| p.theta),
            has_truth: truth.is_some_and(|tr| tr.has_pose(e.vehicle)),
            position_error: metrics.and_then(|m| finite(m.position_error)),
            ospa: metrics.and_then(|m| finite(m.ospa)),
            ess: e.ess,
            max_weight: e.max_weight,
            resampled: e.resampled,
            components: e.components.len(),
            measurements: step.inputs.vehicles.iter().find(|v| v.id == e.vehicle).map_or(0, |v| v.measurements.len()),
        }
    })
}

/// The header row: [`PoseRow`]'s fields in order.
pub const COLUMNS: [&str; 16] = [
    "t",
    "vehicle",
    "x",
    "y",
    "theta",
    "true_x",
    "true_y",
    "true_theta",
    "has_truth",
    "position_error",
    "ospa",
    "ess",
    "max_weight",
    "resampled",
    "components",
    "measurements",
];

/// Every row of `log`, step by step, without collecting them.
fn rows(log: &RunLog) -> impl Iterator<Item = PoseRow> + '_ {
    log.steps.iter().flat_map(step_rows)
}

/// Every row of `log`, step by step.
#[must_use]
pub fn pose_rows(log: &RunLog) -> Vec<PoseRow> {
    rows(log).collect()
}

/// Writes [`pose_rows`] of `log` to `path` as CSV with a header row; returns the number of rows.
pub fn write_pose_table(log: &RunLog, path: &Path) -> Result<usize, PoseTableError> {
    let file = std::fs::File::create(path).map_err(|source| PoseTableError::Io { path: path.to_path_buf(), source })?;
    // The header is written up front (serde would only write it with the first row), so a
    // log without steps still gives a table with its columns.
    let mut w = csv::WriterBuilder::new().has_headers(false).from_writer(std::io::BufWriter::new(file));
    let csv_err = |source| PoseTableError::Csv { path: path.to_path_buf(), source };
    w.write_record(COLUMNS).map_err(csv_err)?;
    let mut n = 0;
    for row in rows(log) {
        w.serialize(&row).map_err(csv_err)?;
        n += 1;
    }
    w.flush().map_err(|source| PoseTableError::Io { path: path.to_path_buf(), source })?;
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::*;
    use dmv_agent::{Control, Measurement, Pose};

    /// Two vehicles; vehicle 0 has a truth pose at this step, vehicle 1 only its last known one.
    fn log() -> RunLog {
        let c = ComponentRecord { w: 0.5, mx: 1.0, my: 2.0, pxx: 1.0, pxy: 0.0, pyy: 1.0 };
        let estimate = |vehicle, x: f64| Estimate {
            t: 7,
            vehicle,
            pose: Pose::new(x, 2.0, 0.25),
            ess: 40.5,
            max_weight: 0.125,
            resampled: vehicle == 1,
            delta: 1e-4,
            components: vec![c; vehicle + 1],
        };
        let metrics = |vehicle, position_error| Metrics {
            t: 7,
            vehicle,
            position_error,
            ospa: f64::NAN,
            local_ms: 1.0,
            fusion_ms: 0.0,
            bytes_sent: 0,
        };
        let z = Measurement::new(5.0, 0.1);
        RunLog {
            header: None,
            truth_map: None,
            steps: vec![StepRecord {
                t: 7,
                inputs: StepInputs {
                    t: 7,
                    vehicles: vec![
                        VehicleInputs { id: 0, control: Control::new(1.0, 0.0), measurements: vec![z; 3] },
                        VehicleInputs { id: 1, control: Control::new(1.0, 0.0), measurements: vec![] },
                    ],
                },
                adjacency: Adjacency { t: 7, edges: vec![], weights: vec![] },
                maps: vec![],
                estimates: vec![estimate(0, 4.0), estimate(1, -0.1)],
                metrics: vec![metrics(0, 3.0), metrics(1, f64::NAN)],
                truth: Some(Truth {
                    t: 7,
                    poses: vec![Pose::new(1.0, -2.0, 0.0), Pose::new(9.0, 9.0, 0.0)],
                    has_pose: vec![true, false],
                    landmarks_in_view: vec![vec![], vec![]],
                }),
            }],
            end: None,
        }
    }

    #[test]
    fn rows_put_the_estimate_beside_the_truth_and_leave_unscored_values_empty() {
        let rows = pose_rows(&log());
        assert_eq!(rows.len(), 2);
        let (a, b) = (&rows[0], &rows[1]);
        assert_eq!((a.t, a.vehicle, a.x, a.true_x, a.true_y), (7, 0, 4.0, Some(1.0), Some(-2.0)));
        assert!(a.has_truth && !b.has_truth);
        // the logged error, which is ‖(4, 2) − (1, −2)‖ = 5 in a real run; here 3 as written
        assert_eq!((a.position_error, b.position_error), (Some(3.0), None));
        assert_eq!((a.ospa, b.ospa), (None, None));
        assert_eq!((a.components, b.components, a.measurements, b.measurements), (1, 2, 3, 0));
        assert_eq!((a.resampled, b.resampled, a.ess, a.max_weight), (false, true, 40.5, 0.125));
    }

    #[test]
    fn the_csv_has_the_header_and_values_that_read_back_bit_for_bit() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("poses.csv");
        let mut log = log();
        log.steps[0].estimates[1].pose.x = -0.1; // not a short binary fraction
        assert_eq!(write_pose_table(&log, &path).unwrap(), 2);
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], COLUMNS.join(","));
        assert_eq!(lines.len(), 3);
        let fields: Vec<&str> = lines[2].split(',').collect();
        assert_eq!(fields.len(), COLUMNS.len());
        assert_eq!(fields[2].parse::<f64>().unwrap().to_bits(), (-0.1f64).to_bits());
        assert_eq!((fields[8], fields[9], fields[10]), ("false", "", ""));
        // the documented columns are the struct's fields in order (what serde would write)
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(&pose_rows(&log)[0]).unwrap();
        let with_serde = String::from_utf8(w.into_inner().unwrap()).unwrap();
        assert_eq!(with_serde.lines().next().unwrap(), lines[0]);
        // an empty log still has the header; an unwritable path is named
        assert_eq!(write_pose_table(&RunLog::default(), &path).unwrap(), 0);
        assert_eq!(std::fs::read_to_string(&path).unwrap().trim_end(), COLUMNS.join(","));
        let bad = dir.path().join("no/such/dir/poses.csv");
        let e = write_pose_table(&log, &bad).unwrap_err();
        assert!(e.to_string().contains("no/such/dir/poses.csv"), "{e}");
    }
}
