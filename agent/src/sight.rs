//! Which points a sensor at a pose sees: the field-of-view test of the PHD update (48) and of
//! Remark 4's collective field of view ([`crate::fusion::CollectiveFov`]), with a prepared
//! form ([`View`]) that answers most points without `atan2` or `hypot`, bit for bit as the
//! full test.

use crate::models::{FieldOfView, Pose, RangeBearingModel};
use nalgebra::Vector2;
use std::f64::consts::PI;

/// The sensor geometry that decides whether a vehicle at a pose sees a point: the same test
/// the PHD update (48) uses for "inside the field of view".
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sight {
    pub sensor: RangeBearingModel,
    pub fov: FieldOfView,
}

impl Sight {
    /// Whether a sensor at `pose` has `m` in its field of view.
    ///
    /// Most of a map is far beyond the sensor's range, so a squared-distance test comes first;
    /// its bound has a relative slack of 1e-9 over the range (the predicted range is `hypot`,
    /// whose rounding differs from `sqrt(d²)` by an ulp or so), and anything it keeps gets the
    /// full test, so the answer is that of the full test alone.
    #[must_use]
    pub fn sees(&self, pose: &Pose, m: &Vector2<f64>) -> bool {
        let (dx, dy) = (m.x - pose.x, m.y - pose.y);
        !self.beyond_reach(dx * dx + dy * dy) && self.full_test(pose, m)
    }

    /// The squared-distance pre-test of [`Sight::sees`]: `q` (the squared distance) is beyond
    /// the range, slack included, so the point is certainly not seen.
    fn beyond_reach(&self, q: f64) -> bool {
        let reach = self.fov.max_range * (1.0 + 1e-9);
        q > reach * reach
    }

    /// The test itself: the predicted measurement lies in the field of view.
    fn full_test(&self, pose: &Pose, m: &Vector2<f64>) -> bool {
        self.fov.contains(&self.sensor.predict(m, pose))
    }
}

/// Relative margin of [`View::sees`]'s fast decisions: a point is decided without `atan2` and
/// `hypot` only when its range and its angle from the centre of the field of view are farther
/// than this (relative to the range, scaled by the angles' magnitudes) from the boundaries. The
/// full test's rounding (`hypot` within an ulp or two, the bearing within a few ulps of
/// `|θ| + π`, `wrap_angle`'s `2π` within 2.5e-16 per turn) is many orders smaller, so a fast
/// decision is always the full test's.
const VIEW_MARGIN: f64 = 1e-9;

/// A [`Sight`] from one pose, prepared for many [`View::sees`] tests: the same answers as
/// [`Sight::sees`], most of them without `atan2` or `hypot`.
///
/// The bearing test `b ∈ [b_min, b_max]`, with `b = wrap(atan2(dy, dx) − θ + offset)`, is the
/// test that the angle α between the direction to the point and the centre of the field of
/// view, `θ − offset + (b_min + b_max)/2` in the world frame, is at most the half-width
/// `h = (b_max − b_min)/2`: `cos α ≥ cos h`, and `r cos α` is a dot product with the centre's
/// unit vector, computed once per pose. That equivalence needs `−π ≤ b_min ≤ b_max ≤ π`; any
/// other field of view (or a non-finite pose) always takes the full test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    sight: Sight,
    pose: Pose,
    /// `(cos, sin)` of the centre direction and `cos h`, when the fast test applies.
    centre: Option<(f64, f64, f64)>,
    /// Absolute angle margin of the fast test, per metre of range.
    margin: f64,
}

impl View {
    #[must_use]
    pub fn new(sight: Sight, pose: Pose) -> Self {
        let fov = &sight.fov;
        let (lo, hi) = (fov.min_bearing, fov.max_bearing);
        let ok = pose.x.is_finite() && pose.y.is_finite() && pose.theta.is_finite();
        let ok = ok && sight.sensor.bearing_offset.is_finite() && -PI <= lo && lo <= hi && hi <= PI;
        let (mid, half) = ((lo + hi) / 2.0, (hi - lo) / 2.0);
        let dir = pose.theta - sight.sensor.bearing_offset + mid;
        let centre = ok.then(|| (dir.cos(), dir.sin(), half.cos()));
        let margin = VIEW_MARGIN * (1.0 + pose.theta.abs() + sight.sensor.bearing_offset.abs() + mid.abs());
        Self { sight, pose, centre, margin }
    }

    /// [`Sight::sees`] from this view's pose, bit for bit the same answer.
    #[must_use]
    pub fn sees(&self, m: &Vector2<f64>) -> bool {
        let (dx, dy) = (m.x - self.pose.x, m.y - self.pose.y);
        let fov = &self.sight.fov;
        let q = dx * dx + dy * dy;
        if self.sight.beyond_reach(q) {
            return false;
        }
        if let Some((c, s, cos_half)) = self.centre {
            let r = q.sqrt();
            let inside_range = r >= fov.min_range * (1.0 + VIEW_MARGIN) && r <= fov.max_range * (1.0 - VIEW_MARGIN);
            if r < fov.min_range * (1.0 - VIEW_MARGIN) {
                return false;
            }
            let g = dx * c + dy * s - r * cos_half;
            let tol = self.margin * r;
            if g < -tol {
                return false;
            }
            if inside_range && g > tol {
                return true;
            }
        }
        self.sight.full_test(&self.pose, m)
    }
}

/// The test sensor of this crate's tests: it sees the half disc of radius `max_range` ahead.
#[cfg(test)]
pub(crate) fn half_disc(max_range: f64) -> Sight {
    Sight {
        sensor: RangeBearingModel { sigma_range: 1.0, sigma_bearing: 0.01, bearing_offset: 0.0 },
        fov: FieldOfView { min_range: 0.0, max_range, min_bearing: -PI / 2.0, max_bearing: PI / 2.0 },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sight() -> Sight {
        half_disc(10.0)
    }

    #[test]
    fn sees_the_half_disc_ahead() {
        let s = sight();
        let p = Pose::new(0.0, 0.0, 0.0);
        assert!(s.sees(&p, &Vector2::new(5.0, 0.0)));
        assert!(s.sees(&p, &Vector2::new(0.0, 9.0)), "bearing +π/2 is inside");
        assert!(!s.sees(&p, &Vector2::new(-1.0, 0.0)), "behind");
        assert!(!s.sees(&p, &Vector2::new(10.5, 0.0)), "out of range");
        // turned to face −x, the point behind is ahead
        assert!(s.sees(&Pose::new(0.0, 0.0, PI), &Vector2::new(-1.0, 0.0)));
    }

    /// The distance pre-test changes no answer, at the range boundary included.
    #[test]
    fn the_distance_pretest_agrees_with_the_full_test() {
        let s = sight();
        let p = Pose::new(1.5, -2.0, 0.3);
        for i in 0..2000 {
            let a = f64::from(i) * 0.0137;
            for r in [9.999_999_999, 10.0, 10.000_000_001, 10.0 + 1e-15, 3.0, 12.0] {
                let m = Vector2::new(p.x + r * a.cos(), p.y + r * a.sin());
                assert_eq!(s.sees(&p, &m), s.fov.contains(&s.sensor.predict(&m, &p)), "r {r}, angle {a}");
            }
        }
    }

    /// The fields of view of the scenarios (paper-sim, MRCLAM, Victoria Park with its bearing
    /// offset), a full circle, and one past π that must always take the full test.
    fn sights() -> Vec<Sight> {
        let s = |offset: f64, lo: f64, hi: f64, min_range: f64, max_range: f64| Sight {
            sensor: RangeBearingModel { sigma_range: 1.0, sigma_bearing: 0.01, bearing_offset: offset },
            fov: FieldOfView { min_range, max_range, min_bearing: lo, max_bearing: hi },
        };
        vec![
            s(0.0, -PI / 2.0, PI / 2.0, 0.0, 150.0),
            s(0.0, -0.576, 0.576, 0.8, 8.0),
            s(PI / 2.0, 0.0, PI, 0.0, 75.0),
            s(0.0, -PI, PI, 1.0, 20.0),
            s(0.3, 0.5, 4.0, 0.0, 30.0),
        ]
    }

    #[test]
    fn the_fast_view_test_applies_exactly_where_it_is_exact() {
        let v = sights().into_iter().map(|s| View::new(s, Pose::new(0.0, 0.0, 0.1))).collect::<Vec<_>>();
        assert!(v[..4].iter().all(|v| v.centre.is_some()));
        assert!(v[4].centre.is_none(), "b_max > π: the bearing wraps inside the interval");
        let s = sights()[0];
        assert!(View::new(s, Pose::new(f64::NAN, 0.0, 0.0)).centre.is_none());
        // paper-sim's half disc faces +x at θ = 0: the centre is (1, 0) and cos h = cos(π/2)
        let (c, sn, cos_half) = View::new(s, Pose::new(0.0, 0.0, 0.0)).centre.unwrap();
        assert_eq!((c, sn), (1.0, 0.0));
        assert!(cos_half.abs() < 1e-16);
    }

    /// Points on and around every boundary (ranges and bearings within 1e-12 of them, the
    /// pose itself), from turned poses: the prepared view answers as the full test.
    #[test]
    fn the_view_agrees_with_the_full_test_at_the_boundaries() {
        for s in sights() {
            for theta in [0.0, 0.3, -2.9, PI, 40.0 * PI + 0.1, -1e3] {
                let p = Pose::new(3.0, -7.0, theta);
                let view = View::new(s, p);
                assert!(view.sees(&Vector2::new(p.x, p.y)) == s.sees(&p, &Vector2::new(p.x, p.y)));
                let (lo, hi) = (s.fov.min_bearing, s.fov.max_bearing);
                let mut bearings = vec![lo, hi, (lo + hi) / 2.0, lo - 0.7, hi + 0.7, PI, -PI, 0.0];
                for b in [lo, hi, PI, -PI] {
                    bearings.extend([b - 1e-12, b + 1e-12, b - 1e-9, b + 1e-9, b - 1e-7, b + 1e-7]);
                }
                let mut ranges = vec![0.5 * s.fov.max_range, 1e-12];
                for r in [s.fov.min_range, s.fov.max_range] {
                    ranges.extend([
                        r,
                        r * (1.0 - 1e-12),
                        r * (1.0 + 1e-12),
                        r * (1.0 - 1e-9),
                        r * (1.0 + 1e-9),
                        r + 1e-3,
                    ]);
                }
                for &b in &bearings {
                    // the world angle whose bearing is b
                    let a = b + theta - s.sensor.bearing_offset;
                    for &r in &ranges {
                        let m = Vector2::new(p.x + r * a.cos(), p.y + r * a.sin());
                        assert_eq!(view.sees(&m), s.sees(&p, &m), "fov {:?}, θ {theta}, b {b}, r {r}", s.fov);
                    }
                }
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4096))]
        /// Random poses and points (about half of them in range): the view and the full test
        /// give the same answer.
        #[test]
        fn the_view_agrees_with_the_full_test(
            which in 0usize..5, x in -100.0f64..100.0, y in -100.0f64..100.0, theta in -50.0f64..50.0,
            angle in -PI..PI, frac in 0.0f64..1.6,
        ) {
            let s = sights()[which];
            let p = Pose::new(x, y, theta);
            let r = frac * s.fov.max_range;
            let m = Vector2::new(x + r * angle.cos(), y + r * angle.sin());
            prop_assert_eq!(View::new(s, p).sees(&m), s.sees(&p, &m));
        }
    }
}
