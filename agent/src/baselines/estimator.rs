//! The seams the team runner drives, for DMV-PHD-SLAM and every baseline alike.
//!
//! - [`DistributedEstimator`]: one vehicle's estimator in a distributed team: a local step with
//!   the odometry and the scan, a message to broadcast, one consensus iteration with the
//!   neighbours' messages, and the estimates. [`DistributedTeam`](super::team::DistributedTeam)
//!   runs any of them in the call order of [`crate::slam`] (L consensus iterations, then the
//!   local step).
//! - [`TeamEstimator`]: a whole team, distributed or centralised (C-EKF-SLAM has one state for
//!   all vehicles), one step at a time: what a runner, a report or a table needs.
//!
//! DMV-PHD-SLAM's [`Vehicle`] implements [`DistributedEstimator`] by delegation, so its
//! behaviour is that of [`crate::team::Team`] bit for bit (tested in [`super::team`]).

use super::fastslam::FastSlam;
use super::landmark_ekf::LandmarkEstimate;
use super::{BaselineError, Scan};
use crate::gm::GmMap;
use crate::models::{Control, Pose};
use crate::slam::{StepReport, Vehicle};
use crate::team::VehicleStepOutcome;
use nalgebra::Vector2;

/// One vehicle's estimator in a distributed team.
pub trait DistributedEstimator: Send + Sync {
    /// What a vehicle broadcasts in a consensus iteration.
    type Message: Clone + Send + Sync;

    /// The vehicle id (its index in the team).
    fn id(&self) -> usize;

    /// The message of the current consensus iteration.
    fn broadcast(&self) -> Self::Message;

    /// The message of a consensus iteration in which no vehicle hears this one (it has no
    /// neighbour in the current adjacency): an empty map. Nobody fuses it, so the broadcast
    /// estimate (for DMV-PHD-SLAM the EAP mixture (9), a fifth of a step's work) is not
    /// computed; the vehicle's state is the same either way, since `broadcast` only reads it.
    fn unheard(&self) -> Self::Message;

    /// Number of map elements (Gaussian components or landmarks) in a message, for the
    /// communication burden.
    fn message_len(message: &Self::Message) -> usize;

    /// One consensus iteration: own weight π^rr and the neighbours' messages `(π^rs, message)`
    /// sorted by vehicle id. An empty list leaves the estimator unchanged.
    fn fuse(&mut self, own_weight: f64, neighbours: &[(f64, &Self::Message)]);

    /// The local step with the odometry and the scan.
    ///
    /// # Errors
    /// [`BaselineError`] for a scan the estimator cannot use (e.g. no labels for known
    /// association).
    fn local_step(&mut self, control: &Control, scan: &Scan<'_>) -> Result<StepReport, BaselineError>;

    /// The pose estimate.
    fn pose_estimate(&self) -> Pose;

    /// The landmark position estimates (the map RFS scored by OSPA).
    fn landmarks(&self) -> Vec<Vector2<f64>>;
}

/// A whole team, distributed or centralised.
pub trait TeamEstimator: Send {
    /// Number of vehicles.
    fn vehicle_count(&self) -> usize;

    /// One time step of the team: `controls` and `scans` indexed by vehicle, `edges` the
    /// undirected links `(a, b)` up during the step. A centralised estimator ignores the edges
    /// and reports no fusion.
    ///
    /// # Errors
    /// [`BaselineError`] for inputs of the wrong length, invalid edges or unusable scans.
    fn step(
        &mut self,
        controls: &[Control],
        scans: &[Scan<'_>],
        edges: &[(usize, usize)],
    ) -> Result<Vec<VehicleStepOutcome>, BaselineError>;

    /// The pose estimate of `vehicle` (`< vehicle_count()`).
    fn pose_estimate(&self, vehicle: usize) -> Pose;

    /// The landmark estimates held by `vehicle` (a centralised estimator: the shared map).
    fn landmarks(&self, vehicle: usize) -> Vec<Vector2<f64>>;
}

impl DistributedEstimator for Vehicle {
    type Message = GmMap;

    fn id(&self) -> usize {
        Vehicle::id(self)
    }

    fn broadcast(&self) -> GmMap {
        self.broadcast_map()
    }

    fn unheard(&self) -> GmMap {
        GmMap::new(self.config().delta)
    }

    fn message_len(message: &GmMap) -> usize {
        message.len()
    }

    fn fuse(&mut self, own_weight: f64, neighbours: &[(f64, &GmMap)]) {
        Vehicle::fuse(self, own_weight, neighbours);
    }

    fn local_step(&mut self, control: &Control, scan: &Scan<'_>) -> Result<StepReport, BaselineError> {
        Ok(self.step(control, scan.measurements()))
    }

    fn pose_estimate(&self) -> Pose {
        Vehicle::pose_estimate(self)
    }

    fn landmarks(&self) -> Vec<Vector2<f64>> {
        Vehicle::landmarks(self)
    }
}

impl DistributedEstimator for FastSlam {
    type Message = Vec<LandmarkEstimate>;

    fn id(&self) -> usize {
        FastSlam::id(self)
    }

    fn broadcast(&self) -> Vec<LandmarkEstimate> {
        self.broadcast_map()
    }

    fn unheard(&self) -> Vec<LandmarkEstimate> {
        Vec::new()
    }

    fn message_len(message: &Vec<LandmarkEstimate>) -> usize {
        message.len()
    }

    fn fuse(&mut self, own_weight: f64, neighbours: &[(f64, &Vec<LandmarkEstimate>)]) {
        let nbs: Vec<(f64, &[LandmarkEstimate])> = neighbours.iter().map(|(w, m)| (*w, m.as_slice())).collect();
        FastSlam::fuse(self, own_weight, &nbs);
    }

    fn local_step(&mut self, control: &Control, scan: &Scan<'_>) -> Result<StepReport, BaselineError> {
        self.step(control, scan)
    }

    fn pose_estimate(&self) -> Pose {
        FastSlam::pose_estimate(self)
    }

    fn landmarks(&self) -> Vec<Vector2<f64>> {
        FastSlam::landmarks(self)
    }
}
