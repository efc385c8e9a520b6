//! Turning a vehicle's plan into one control per step: run-length segments are expanded, and
//! waypoints are followed by a bounded-turn-rate pursuit law on the noiseless model (54).

use dmv_agent::models::wrap_angle;
use dmv_agent::{Control, Pose, UnicycleModel};
use nalgebra::Vector2;

/// One run-length segment: `steps` copies of `control`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    pub steps: usize,
    pub control: Control,
}

/// Expands segments (the whole list `repeat` times) into one control per step, truncated to
/// `steps`. Returns `None` when the expansion is shorter than `steps`.
#[must_use]
pub fn expand_segments(segments: &[Segment], repeat: usize, steps: usize) -> Option<Vec<Control>> {
    let mut out = Vec::with_capacity(steps);
    'outer: for _ in 0..repeat {
        for s in segments {
            for _ in 0..s.steps {
                if out.len() == steps {
                    break 'outer;
                }
                out.push(s.control);
            }
        }
    }
    (out.len() == steps).then_some(out)
}

/// How a vehicle follows waypoints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pursuit {
    /// Cruise speed δ [m/s].
    pub speed: f64,
    /// Bound on |Ω| [rad/s].
    pub max_turn_rate: f64,
    /// Start again at the first waypoint after the last.
    pub looped: bool,
}

/// Controls that drive a vehicle from `start` through `points` for `steps` steps of `dt`.
///
/// Each step turns towards the current waypoint at `Ω = clamp(e / T, ±Ω_max)` (e the wrapped
/// heading error) and drives at `δ = min(speed · max(cos e, 0), d / T)`: slowing in sharp
/// turns keeps every waypoint reachable despite the bounded turn rate (no orbiting), and the
/// `d / T` cap lands on the waypoint instead of overshooting. A waypoint counts as reached
/// within `max(speed · T, 1 m)`. After the last waypoint the vehicle stops (Ω = δ = 0)
/// unless `looped`. Poses are propagated with the noiseless model (54), the same one the
/// simulator uses for the ground truth, so the truth passes through the waypoints.
#[must_use]
pub fn follow_waypoints(start: Pose, points: &[Vector2<f64>], p: &Pursuit, dt: f64, steps: usize) -> Vec<Control> {
    let model = UnicycleModel { dt, sigma_speed: 0.0, sigma_turn: 0.0 };
    let accept = (p.speed * dt).max(1.0);
    let mut pose = start;
    let mut k = 0usize;
    let mut done = points.is_empty();
    let mut out = Vec::with_capacity(steps);
    for _ in 0..steps {
        // skip waypoints already reached (at most one full lap, so coincident points end)
        let mut skipped = 0;
        while !done && (points[k] - pose.position()).norm() <= accept && skipped <= points.len() {
            skipped += 1;
            k += 1;
            if k == points.len() {
                if p.looped {
                    k = 0;
                } else {
                    done = true;
                }
            }
        }
        let u = if done {
            Control::new(0.0, 0.0)
        } else {
            let d = points[k] - pose.position();
            let err = wrap_angle(d.y.atan2(d.x) - pose.theta);
            let turn = (err / dt).clamp(-p.max_turn_rate, p.max_turn_rate);
            let speed = (p.speed * err.cos().max(0.0)).min(d.norm() / dt);
            Control::new(speed, turn)
        };
        pose = model.propagate(&pose, &u, [0.0, 0.0]);
        out.push(u);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn segments_expand_repeat_and_truncate() {
        let a = Segment { steps: 2, control: Control::new(1.0, 0.0) };
        let b = Segment { steps: 1, control: Control::new(2.0, 0.1) };
        let u = expand_segments(&[a, b], 2, 5).unwrap();
        let speeds: Vec<f64> = u.iter().map(|c| c.speed).collect();
        assert_eq!(speeds, vec![1.0, 1.0, 2.0, 1.0, 1.0]);
        assert!(expand_segments(&[a, b], 1, 4).is_none());
        assert_eq!(expand_segments(&[a], 1, 2).unwrap().len(), 2);
    }

    fn drive(start: Pose, u: &[Control], dt: f64) -> Vec<Pose> {
        let m = UnicycleModel { dt, sigma_speed: 0.0, sigma_turn: 0.0 };
        let mut p = start;
        u.iter()
            .map(|c| {
                p = m.propagate(&p, c, [0.0, 0.0]);
                p
            })
            .collect()
    }

    #[test]
    fn waypoints_are_reached_with_bounded_turn_rate() {
        // a target behind the vehicle and a sharp corner: both reached, |Ω| never above the bound
        let pts = [Vector2::new(-50.0, 0.0), Vector2::new(-50.0, 80.0), Vector2::new(40.0, 80.0)];
        let p = Pursuit { speed: 4.0, max_turn_rate: 0.1, looped: false };
        let start = Pose::new(0.0, 0.0, 0.0);
        let u = follow_waypoints(start, &pts, &p, 1.0, 400);
        assert!(u.iter().all(|c| c.turn_rate.abs() <= 0.1 + 1e-12 && c.speed >= 0.0 && c.speed <= 4.0));
        let poses = drive(start, &u, 1.0);
        for w in &pts {
            let closest = poses.iter().map(|q| (q.position() - w).norm()).fold(f64::INFINITY, f64::min);
            assert!(closest <= 4.0, "waypoint {w:?} missed by {closest}");
        }
        // stopped at the end
        assert_eq!(*u.last().unwrap(), Control::new(0.0, 0.0));
    }

    #[test]
    fn looped_waypoints_keep_going() {
        let pts =
            [Vector2::new(100.0, 0.0), Vector2::new(100.0, 100.0), Vector2::new(0.0, 100.0), Vector2::new(0.0, 0.0)];
        let p = Pursuit { speed: 5.0, max_turn_rate: 0.1, looped: true };
        let u = follow_waypoints(Pose::new(0.0, 0.0, 0.0), &pts, &p, 1.0, 300);
        let driven: f64 = u.iter().map(|c| c.speed).sum();
        // a 400 m square twice and more in 300 s at ≤ 5 m/s
        assert!(driven > 800.0, "drove {driven}");
        assert!(u.iter().all(|c| c.speed > 0.0));
        // coincident points only: no hang, the vehicle stops
        let same = [Vector2::new(0.0, 0.0); 3];
        let u = follow_waypoints(Pose::new(0.0, 0.0, PI), &same, &p, 1.0, 5);
        assert_eq!(u.len(), 5);
    }
}
