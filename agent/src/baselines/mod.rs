//! The paper's baseline estimators (Section VII-A, Appendix C), built from the same models as
//! DMV-PHD-SLAM and driven by the same team loop:
//!
//! - [`fastslam::FastSlam`]: FastSLAM 2.0 per vehicle with nearest-neighbour association
//!   (D-FastSLAM) or with known association from measurement labels (D-FastSLAM-KA), and
//!   consensus on the MAP maps, eq. (81)-(82) ([`map_fusion`]);
//! - [`ekf_slam::CentralEkfSlam`]: one centralised EKF over the stacked state of all vehicles
//!   and landmarks (C-EKF-SLAM), 2-D assignment for association;
//! - [`estimator`]: the traits the team runner drives ([`estimator::DistributedEstimator`] for a
//!   per-vehicle estimator with consensus, [`estimator::TeamEstimator`] for a whole team,
//!   distributed or centralised), implemented for DMV-PHD-SLAM's [`crate::slam::Vehicle`] too;
//! - [`team::DistributedTeam`]: the team loop of [`crate::team::Team`] for any distributed
//!   estimator;
//! - [`v1::V1Vehicle`]: DMV-PHD-SLAM-V1, the paper's earlier version: DMV-PHD-SLAM's vehicle
//!   started from a flat grid PHD, without the Δ term, fused with Remark 4.
//!
//! Parts shared by the baselines: [`config::BaselineConfig`], the per-landmark EKF
//! ([`landmark_ekf`]), the landmark tracks with the false-landmark removal rule
//! ([`tracks`]) and gated 2-D assignment ([`assignment`]).

pub mod assignment;
pub mod config;
pub mod ekf_slam;
pub mod estimator;
pub mod fastslam;
pub mod landmark_ekf;
pub mod map_fusion;
pub mod team;
pub mod tracks;
pub mod v1;

#[cfg(test)]
mod drive_tests;

use crate::models::Measurement;

/// Bad input to a baseline estimator's step.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BaselineError {
    /// A scan's label slice does not have one label per measurement.
    #[error("scan has {measurements} measurements but {labels} labels")]
    LabelCount { measurements: usize, labels: usize },
    /// A known-association estimator was given a scan without landmark labels.
    #[error("vehicle {vehicle}: known association needs labelled measurements, the scan has none")]
    MissingLabels { vehicle: usize },
    /// A team step did not get one control and one scan per vehicle.
    #[error("team step: {what} has {got} entries for {vehicles} vehicles")]
    TeamInputs { what: &'static str, got: usize, vehicles: usize },
    /// The communication graph of a step is invalid.
    #[error("team step: {0}")]
    Topology(#[from] crate::consensus::TopologyError),
}

/// One vehicle's scan: the measurements and, for known association, one landmark label per
/// measurement (simulated landmark ids, MRCLAM barcodes). A parallel slice rather than a field of
/// [`Measurement`], so every existing use of measurements is unchanged.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scan<'a> {
    measurements: &'a [Measurement],
    labels: Option<&'a [u64]>,
}

impl<'a> Scan<'a> {
    /// A scan without labels.
    #[must_use]
    pub fn unlabelled(measurements: &'a [Measurement]) -> Self {
        Self { measurements, labels: None }
    }

    /// A scan with one label per measurement.
    ///
    /// # Errors
    /// [`BaselineError::LabelCount`] when the lengths differ.
    pub fn labelled(measurements: &'a [Measurement], labels: &'a [u64]) -> Result<Self, BaselineError> {
        if labels.len() != measurements.len() {
            return Err(BaselineError::LabelCount { measurements: measurements.len(), labels: labels.len() });
        }
        Ok(Self { measurements, labels: Some(labels) })
    }

    #[must_use]
    pub fn measurements(&self) -> &'a [Measurement] {
        self.measurements
    }

    /// The labels, one per measurement, when the scan has them.
    #[must_use]
    pub fn labels(&self) -> Option<&'a [u64]> {
        self.labels
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labelled_scan_checks_lengths() {
        let zs = [Measurement::new(1.0, 0.0), Measurement::new(2.0, 0.1)];
        assert_eq!(Scan::labelled(&zs, &[7]), Err(BaselineError::LabelCount { measurements: 2, labels: 1 }));
        let s = Scan::labelled(&zs, &[7, 9]).unwrap();
        assert_eq!(s.labels(), Some(&[7u64, 9][..]));
        assert_eq!(Scan::unlabelled(&zs).labels(), None);
        assert_eq!(s.measurements().len(), 2);
    }
}
