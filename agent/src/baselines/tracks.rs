//! Landmark tracks of the feature-based baselines and the false-landmark rule of Section VII-A:
//! "every period of 5 s ... remove false landmarks (i.e., landmarks that are detected no more
//! than twice during this period)".
//!
//! What had to be inferred: read literally, the rule would also delete every true landmark
//! that has left the field of view (it is detected zero times in the next period), so that no
//! map could be built. The rule here is:
//! - a new landmark is *tentative*; at the first period end at least one period after its
//!   birth, it is removed if it was detected no more than `max_false_detections` times since
//!   its birth, and *confirmed* otherwise (the literal rule, over its first full period);
//! - a confirmed landmark is removed at a period end when, during that period, it had more
//!   *opportunities* than `max_false_detections` (steps at which its mean, seen from the
//!   estimated pose, lay inside the field of view) but no more detections than that: a landmark
//!   out of view keeps its state;
//! - a landmark received from a neighbour by map fusion counts as confirmed (the neighbour has
//!   checked it), so it is only removed when this vehicle should see it and does not.

use super::landmark_ekf::LandmarkEstimate;
use crate::models::{FieldOfView, Pose, RangeBearingModel};
use serde::{Deserialize, Serialize};

/// One landmark with its detection counters for the current period.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Track {
    pub estimate: LandmarkEstimate,
    /// Detections (associated measurements) in the current period.
    pub detections: u32,
    /// Steps in the current period at which the landmark was predicted inside the FoV.
    pub opportunities: u32,
    /// Steps since the landmark was born, its birth step included.
    pub age: u32,
    /// Whether the landmark has passed its first check (module doc).
    pub confirmed: bool,
}

impl Track {
    /// A track just initialised from a measurement: tentative, one detection, one opportunity,
    /// age one step.
    #[must_use]
    pub fn born(estimate: LandmarkEstimate) -> Self {
        Self { estimate, detections: 1, opportunities: 1, age: 1, confirmed: false }
    }

    /// A track received from a neighbour by map fusion: confirmed, no evidence of its own yet.
    #[must_use]
    pub fn imported(estimate: LandmarkEstimate) -> Self {
        Self { estimate, detections: 0, opportunities: 0, age: 1, confirmed: true }
    }

    /// The counters of one step of an existing track: whether it was detected and whether it
    /// was predicted in view.
    pub fn tick(&mut self, detected: bool, in_view: bool) {
        self.detections += u32::from(detected);
        self.opportunities += u32::from(detected || in_view);
        self.age += 1;
    }

    /// Whether the rule of the module doc declares this track false at the end of a period of
    /// `period` steps.
    #[must_use]
    pub fn is_false(&self, max_false_detections: u32, period: usize) -> bool {
        if self.confirmed {
            self.opportunities > max_false_detections && self.detections <= max_false_detections
        } else {
            self.age as usize >= period && self.detections <= max_false_detections
        }
    }
}

/// Whether the landmark mean, seen from `pose`, lies inside the field of view.
#[must_use]
pub fn in_view(sensor: &RangeBearingModel, fov: &FieldOfView, pose: &Pose, estimate: &LandmarkEstimate) -> bool {
    fov.contains(&sensor.predict(&estimate.mean, pose))
}

/// End of a period of `period` steps: removes the false tracks (module doc), confirms the
/// tentative ones that passed their check, and resets the counters of the confirmed ones (a
/// tentative track younger than a period keeps counting). Returns the indices of the removed
/// tracks in increasing order, so that a caller with a stacked state (EKF-SLAM) can drop the
/// same rows.
pub fn end_period(tracks: &mut Vec<Track>, max_false_detections: u32, period: usize) -> Vec<usize> {
    let removed: Vec<usize> =
        tracks.iter().enumerate().filter(|(_, t)| t.is_false(max_false_detections, period)).map(|(i, _)| i).collect();
    tracks.retain(|t| !t.is_false(max_false_detections, period));
    for t in tracks.iter_mut() {
        if !t.confirmed && t.age as usize >= period {
            t.confirmed = true;
        }
        if t.confirmed {
            t.detections = 0;
            t.opportunities = 0;
        }
    }
    removed
}

/// Whether `step` (0-based, counted after it is taken) ends a check period of `period` steps.
#[must_use]
pub fn ends_period(steps_taken: usize, period: usize) -> bool {
    steps_taken.checked_rem(period) == Some(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    fn track(detections: u32, opportunities: u32, age: u32, confirmed: bool) -> Track {
        let estimate = LandmarkEstimate { label: 0, mean: Vector2::zeros(), cov: Matrix2::identity() };
        Track { estimate, detections, opportunities, age, confirmed }
    }

    #[test]
    fn rule_by_hand() {
        // confirmed: seen twice in five chances is false, three times is kept; out of view (two
        // chances or fewer) is kept whatever it was detected
        assert!(track(2, 5, 30, true).is_false(2, 5));
        assert!(track(0, 3, 30, true).is_false(2, 5));
        assert!(!track(3, 5, 30, true).is_false(2, 5));
        assert!(!track(0, 2, 30, true).is_false(2, 5));
        // tentative: judged on detections once a period old, in view or not
        assert!(track(2, 2, 5, false).is_false(2, 5));
        assert!(!track(3, 3, 5, false).is_false(2, 5));
        assert!(!track(1, 1, 4, false).is_false(2, 5));
        let mut ts = vec![
            track(2, 5, 30, true),
            track(3, 5, 30, true),
            track(0, 0, 30, true),
            track(1, 4, 7, false),
            track(3, 4, 6, false),
            track(1, 2, 2, false),
        ];
        for (i, t) in ts.iter_mut().enumerate() {
            t.estimate.label = i as u64;
        }
        assert_eq!(end_period(&mut ts, 2, 5), vec![0, 3]);
        assert_eq!(ts.iter().map(|t| t.estimate.label).collect::<Vec<_>>(), vec![1, 2, 4, 5]);
        assert!(ts[..3].iter().all(|t| t.confirmed && t.detections == 0 && t.opportunities == 0));
        assert_eq!(ts[3], Track { estimate: ts[3].estimate, ..track(1, 2, 2, false) });
        assert!(ends_period(5, 5) && ends_period(10, 5) && !ends_period(4, 5) && !ends_period(3, 0));
    }

    #[test]
    fn tick_counts() {
        let mut t = Track::born(LandmarkEstimate { label: 1, mean: Vector2::zeros(), cov: Matrix2::identity() });
        t.tick(true, false);
        t.tick(false, true);
        t.tick(false, false);
        assert_eq!((t.detections, t.opportunities, t.age, t.confirmed), (2, 3, 4, false));
        assert!(Track::imported(t.estimate).confirmed);
    }
}
