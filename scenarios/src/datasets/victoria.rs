//! Loader for the Victoria Park dataset (Section VII-C; formats in `../shared/data/README.md`):
//! `inputs.dat` (40 Hz encoder speed and steering, for [`dmv_agent::ackermann::AckermannModel`]),
//! `measurements.dat` (tree detections, grouped into scans by time stamp) and `gps.dat` (the only
//! ground truth, with gaps), plus the cut of the control stream into virtual vehicles
//! ([`VictoriaPark::spread_cut`]).
//!
//! Bearings: the file's bearing is in the laser frame, 0..π with π/2 straight ahead. Footnote 3
//! of the paper handles this by adding π/2 to the predicted bearing of (59); equivalently the
//! bearing relative to the heading is `bearing − π/2`. [`Detection::measurement`] gives the
//! converted one (use with `RangeBearingModel { bearing_offset: 0.0, .. }`),
//! [`Detection::raw_measurement`] the raw one (use with `bearing_offset: LASER_BEARING_OFFSET`).

use super::parse::{non_empty, read_table, DatasetError, Schema};
use dmv_agent::Measurement;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The laser frame's bearing of "straight ahead" (footnote 3) \[rad\].
pub const LASER_BEARING_OFFSET: f64 = std::f64::consts::FRAC_PI_2;

/// Control inputs per virtual vehicle in the paper (Section VII-C).
pub const PAPER_INPUTS_PER_VEHICLE: usize = 13_000;
/// Virtual vehicles in the paper.
pub const PAPER_VEHICLES: usize = 4;
/// Grid of candidate start indices for [`VictoriaPark::spread_cut`]: every 40 inputs = 1 s.
pub const CUT_GRID: usize = 40;
/// A cut's start point must have a GPS fix within this many seconds of its first input \[s\].
/// GPS is nominally 5 Hz (0.2 s), so 0.5 s accepts any regular fix and nothing inside a gap.
pub const CUT_GPS_TOLERANCE: f64 = 0.5;
/// Neighbourhood of [`VictoriaPark::gps_consistent`] \[s\].
pub const GPS_NEIGHBOURHOOD_S: f64 = 3.0;
/// Speed bound of [`VictoriaPark::gps_consistent`] [m/s].
pub const GPS_MAX_SPEED: f64 = 10.0;
/// Default tolerance of [`VictoriaPark::gps_near`] \[s\]: with it, times inside a GPS gap longer
/// than 1 s (= 2 × 0.5 s) get `None`.
pub const GPS_TOLERANCE: f64 = 0.5;

const INPUTS: Schema<3> =
    Schema { columns: ["time [s]", "encoder speed [m/s]", "steering [rad]"], time_column: Some(0) };
const MEASUREMENTS: Schema<4> =
    Schema { columns: ["time [s]", "range [m]", "bearing [rad]", "diameter [m]"], time_column: Some(0) };
const GPS: Schema<3> = Schema { columns: ["time [s]", "x [m]", "y [m]"], time_column: Some(0) };

/// One control input, applied from `t` until the next input.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControlInput {
    pub t: f64,
    /// Rear-wheel encoder speed v_e (δ of (56)) [m/s].
    pub speed_encoder: f64,
    /// Steering angle α (Ω of (55)-(56)) \[rad\].
    pub steering: f64,
}

/// One tree detection.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    pub t: f64,
    pub range: f64,
    /// Bearing in the laser frame: 0..π, π/2 straight ahead \[rad\].
    pub bearing_laser: f64,
    /// Tree diameter \[m\].
    pub diameter: f64,
}

impl Detection {
    /// The measurement with the bearing relative to the heading: `bearing_laser − π/2`.
    #[must_use]
    pub fn measurement(&self) -> Measurement {
        Measurement::new(self.range, self.bearing_laser - LASER_BEARING_OFFSET)
    }

    /// The measurement with the raw laser-frame bearing (pair with a sensor bearing offset of
    /// [`LASER_BEARING_OFFSET`], footnote 3).
    #[must_use]
    pub fn raw_measurement(&self) -> Measurement {
        Measurement::new(self.range, self.bearing_laser)
    }
}

/// The detections sharing one time stamp: `detections[start..end]` of [`VictoriaPark`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scan {
    pub t: f64,
    pub start: usize,
    pub end: usize,
}

/// One GPS fix.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GpsFix {
    pub t: f64,
    pub x: f64,
    pub y: f64,
}

/// One virtual vehicle: the inputs `inputs[start_index .. start_index + len]`, the time span
/// `[t_start, t_end)` they cover, and the GPS fix at the start.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct VirtualVehicle {
    pub vehicle: usize,
    pub start_index: usize,
    pub len: usize,
    pub t_start: f64,
    /// The time of the first input after the window (or of the window's last input at the end of
    /// the file).
    pub t_end: f64,
    pub start_gps: GpsFix,
}

/// Why no cut could be made.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CutError {
    /// `count` disjoint windows of `len` inputs do not fit in the input stream.
    #[error("{count} disjoint windows of {len} inputs need {} inputs, the dataset has {available}", count * len)]
    DoesNotFit { count: usize, len: usize, available: usize },
    /// No arrangement has a GPS fix at every window's start.
    #[error("no arrangement of {count} windows of {len} inputs starts every window at a GPS fix")]
    NoGpsStarts { count: usize, len: usize },
    /// `count`, `len` or `grid` is zero.
    #[error("count, len and grid must be positive")]
    Zero,
}

/// Whether two GPS fixes are consistent with the car's top speed: at most
/// `GPS_MAX_SPEED · Δt + 2 m` apart (the car drives at most 6.6 m/s; 2 m of receiver noise).
fn gps_agree(a: &GpsFix, b: &GpsFix) -> bool {
    (a.x - b.x).hypot(a.y - b.y) <= GPS_MAX_SPEED * (a.t - b.t).abs() + 2.0
}

/// The Victoria Park dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VictoriaPark {
    pub inputs: Vec<ControlInput>,
    /// All detections, time-ordered.
    pub detections: Vec<Detection>,
    /// Detections grouped by identical time stamp, time-ordered.
    pub scans: Vec<Scan>,
    pub gps: Vec<GpsFix>,
}

/// Loads `inputs.dat`, `measurements.dat` and `gps.dat` from `dir`.
pub fn load_victoria_park(dir: &Path) -> Result<VictoriaPark, DatasetError> {
    let path = dir.join("inputs.dat");
    let inputs: Vec<ControlInput> = non_empty(&path, read_table(&path, &INPUTS)?)?
        .iter()
        .map(|r| ControlInput { t: r.values[0], speed_encoder: r.values[1], steering: r.values[2] })
        .collect();
    let path = dir.join("measurements.dat");
    let rows = read_table(&path, &MEASUREMENTS)?;
    let mut detections = Vec::with_capacity(rows.len());
    for row in &rows {
        let [t, range, bearing_laser, diameter] = row.values;
        for (column, value, ok, reason) in [
            (1, range, range >= 0.0, "a range cannot be negative"),
            (
                2,
                bearing_laser,
                (0.0..=std::f64::consts::PI).contains(&bearing_laser),
                "laser bearing must be in [0, π]",
            ),
            (3, diameter, diameter >= 0.0, "a diameter cannot be negative"),
        ] {
            if !ok {
                return Err(DatasetError::InvalidValue {
                    path: path.clone(),
                    line: row.line,
                    column: column + 1,
                    name: MEASUREMENTS.columns[column],
                    value,
                    reason,
                });
            }
        }
        detections.push(Detection { t, range, bearing_laser, diameter });
    }
    let path = dir.join("gps.dat");
    let gps =
        read_table(&path, &GPS)?.iter().map(|r| GpsFix { t: r.values[0], x: r.values[1], y: r.values[2] }).collect();
    let scans = group_scans(&detections);
    Ok(VictoriaPark { inputs, detections, scans, gps })
}

fn group_scans(detections: &[Detection]) -> Vec<Scan> {
    let mut scans: Vec<Scan> = Vec::new();
    for (i, d) in detections.iter().enumerate() {
        match scans.last_mut() {
            Some(s) if s.t == d.t => s.end = i + 1,
            _ => scans.push(Scan { t: d.t, start: i, end: i + 1 }),
        }
    }
    scans
}

impl VictoriaPark {
    /// The detections of `scan`.
    #[must_use]
    pub fn scan_detections(&self, scan: &Scan) -> &[Detection] {
        self.detections.get(scan.start..scan.end).unwrap_or(&[])
    }

    /// The scans with `t0 <= t < t1`.
    #[must_use]
    pub fn scans_between(&self, t0: f64, t1: f64) -> &[Scan] {
        let lo = self.scans.partition_point(|s| s.t < t0);
        let hi = self.scans.partition_point(|s| s.t < t1).max(lo);
        &self.scans[lo..hi]
    }

    /// The GPS fix nearest to `t` if it is within `tolerance` seconds (ties: the earlier fix);
    /// `None` inside gaps longer than `2 × tolerance`, and outside the GPS span.
    #[must_use]
    pub fn gps_near(&self, t: f64, tolerance: f64) -> Option<GpsFix> {
        let i = self.gps.partition_point(|g| g.t < t);
        let before = i.checked_sub(1).and_then(|j| self.gps.get(j));
        let after = self.gps.get(i);
        let best = match (before, after) {
            (Some(b), Some(a)) => Some(if t - b.t <= a.t - t { b } else { a }),
            (b, a) => b.or(a),
        }?;
        ((best.t - t).abs() <= tolerance).then_some(*best)
    }

    /// The direction of travel at `t` from GPS alone: the bearing from the fix nearest `t` (within
    /// [`GPS_TOLERANCE`]) to the first later fix at least `baseline` metres away, if that fix comes
    /// within `max_span` seconds. `None` when the vehicle is (nearly) still or GPS is missing.
    /// A rough initial heading for a virtual vehicle (the paper combines GPS with an SV-SLAM run);
    /// it is the heading of the GPS track, which equals the laser's heading when driving forwards.
    #[must_use]
    pub fn gps_heading(&self, t: f64, baseline: f64, max_span: f64) -> Option<f64> {
        let from = self.gps_near(t, GPS_TOLERANCE)?;
        let i = self.gps.partition_point(|g| g.t <= from.t);
        self.gps[i..]
            .iter()
            .take_while(|g| g.t - from.t <= max_span)
            .find(|g| (g.x - from.x).hypot(g.y - from.y) >= baseline)
            .map(|g| (g.y - from.y).atan2(g.x - from.x))
    }

    /// Whether `fix` agrees with the fixes around it: every fix within
    /// [`GPS_NEIGHBOURHOOD_S`] seconds of it is within `GPS_MAX_SPEED · Δt + 2 m` (the car drives
    /// at most 6.6 m/s), so an outlier (a jump of tens of metres) is not taken as a start point.
    #[must_use]
    pub fn gps_consistent(&self, fix: &GpsFix) -> bool {
        let (lo, hi) = self.gps_neighbourhood(fix);
        self.gps[lo..hi].iter().all(|g| gps_agree(fix, g))
    }

    /// The index range of the fixes within [`GPS_NEIGHBOURHOOD_S`] seconds of `fix` (`fix`
    /// itself included when it is one of them).
    fn gps_neighbourhood(&self, fix: &GpsFix) -> (usize, usize) {
        let lo = self.gps.partition_point(|g| g.t < fix.t - GPS_NEIGHBOURHOOD_S);
        let hi = self.gps.partition_point(|g| g.t <= fix.t + GPS_NEIGHBOURHOOD_S);
        (lo, hi.max(lo))
    }

    /// Indices of the GPS fixes that disagree (in the sense of [`Self::gps_consistent`]'s speed
    /// bound) with more of the fixes within [`GPS_NEIGHBOURHOOD_S`] seconds than they agree
    /// with: isolated jumps of the receiver, such as the fix 141 m off the track at t = 1223.3 s.
    /// A good fix next to one outlier agrees with the rest of its neighbourhood and stays; a fix
    /// without neighbours is kept.
    #[must_use]
    pub fn gps_outliers(&self) -> Vec<usize> {
        (0..self.gps.len())
            .filter(|&i| {
                let fix = &self.gps[i];
                let (lo, hi) = self.gps_neighbourhood(fix);
                let others = (lo..hi).filter(|&j| j != i);
                let agreeing = others.clone().filter(|&j| gps_agree(fix, &self.gps[j])).count();
                others.count() > 2 * agreeing
            })
            .collect()
    }

    /// This dataset without its [`Self::gps_outliers`], and the fixes removed (in time order).
    /// Scoring, the adjacency and the initial-heading fit use it; the file is not changed.
    #[must_use]
    pub fn without_gps_outliers(&self) -> (VictoriaPark, Vec<GpsFix>) {
        let out = self.gps_outliers(); // ascending
        let removed = out.iter().map(|&i| self.gps[i]).collect();
        let gps = self.gps.iter().enumerate().filter(|(i, _)| out.binary_search(i).is_err()).map(|(_, g)| *g).collect();
        (VictoriaPark { gps, ..self.clone() }, removed)
    }

    /// The inputs of `vehicle`.
    #[must_use]
    pub fn vehicle_inputs(&self, vehicle: &VirtualVehicle) -> &[ControlInput] {
        let end = vehicle.start_index.saturating_add(vehicle.len).min(self.inputs.len());
        self.inputs.get(vehicle.start_index.min(end)..end).unwrap_or(&[])
    }

    /// The scans during `vehicle`'s window `[t_start, t_end)`.
    #[must_use]
    pub fn vehicle_scans(&self, vehicle: &VirtualVehicle) -> &[Scan] {
        self.scans_between(vehicle.t_start, vehicle.t_end)
    }

    /// The paper's cut (Section VII-C): 4 virtual vehicles of 13 000 inputs each, see
    /// [`Self::spread_cut`].
    pub fn paper_cut(&self) -> Result<Vec<VirtualVehicle>, CutError> {
        self.spread_cut(PAPER_VEHICLES, PAPER_INPUTS_PER_VEHICLE, CUT_GRID)
    }

    /// Cuts the input stream into `count` **disjoint** windows of `len` consecutive inputs, in
    /// time order, whose start points are spread as widely as possible over the park.
    ///
    /// Rule: every window starts at an input index that is a multiple of `grid`, and at an input
    /// with a GPS fix within [`CUT_GPS_TOLERANCE`] that agrees with its neighbours
    /// ([`Self::gps_consistent`]: maximising the spread would otherwise favour GPS outliers, which
    /// lie far from everything); among all such arrangements with
    /// `start[i+1] >= start[i] + len` and `start[last] + len <= inputs.len()`, take the one that
    /// maximises the smallest pairwise distance between the start GPS positions (ties: the
    /// lexicographically smallest start indices, as the search is in increasing order and only
    /// strict improvements are kept). The search is exhaustive over the grid, pruned by the best
    /// minimum found so far, so the result is deterministic and optimal for the rule.
    ///
    /// With the paper's 4 × 13 000 = 52 000 of 61 945 inputs, 9 945 inputs (≈ 249 s) are left
    /// over to place between and around the windows: disjoint windows fit, with no overlap.
    pub fn spread_cut(&self, count: usize, len: usize, grid: usize) -> Result<Vec<VirtualVehicle>, CutError> {
        if count == 0 || len == 0 || grid == 0 {
            return Err(CutError::Zero);
        }
        let n = self.inputs.len();
        let needed = count.checked_mul(len).filter(|&k| k <= n);
        if needed.is_none() {
            return Err(CutError::DoesNotFit { count, len, available: n });
        }
        // Candidates: (index, GPS fix) on the grid with a fix near the input's time.
        let candidates: Vec<(usize, GpsFix)> = (0..=n - len)
            .step_by(grid)
            .filter_map(|i| Some((i, self.gps_near(self.inputs[i].t, CUT_GPS_TOLERANCE)?)))
            .filter(|(_, fix)| self.gps_consistent(fix))
            .collect();
        let mut search = CutSearch { candidates: &candidates, count, len, n, best: f64::NEG_INFINITY, best_set: None };
        let mut chosen = Vec::with_capacity(count);
        search.extend(&mut chosen, 0, f64::INFINITY);
        let starts = search.best_set.ok_or(CutError::NoGpsStarts { count, len })?;
        Ok(starts
            .iter()
            .enumerate()
            .map(|(vehicle, &c)| {
                let (start_index, start_gps) = candidates[c];
                let t_end = match self.inputs.get(start_index + len) {
                    Some(next) => next.t,
                    None => self.inputs[n - 1].t,
                };
                VirtualVehicle { vehicle, start_index, len, t_start: self.inputs[start_index].t, t_end, start_gps }
            })
            .collect())
    }
}

/// Depth-first search of [`VictoriaPark::spread_cut`]; positions are indices into `candidates`.
struct CutSearch<'a> {
    candidates: &'a [(usize, GpsFix)],
    count: usize,
    len: usize,
    n: usize,
    best: f64,
    best_set: Option<Vec<usize>>,
}

impl CutSearch<'_> {
    fn extend(&mut self, chosen: &mut Vec<usize>, from: usize, current_min: f64) {
        if chosen.len() == self.count {
            if current_min > self.best {
                self.best = current_min;
                self.best_set = Some(chosen.clone());
            }
            return;
        }
        let remaining = self.count - chosen.len();
        // The latest start that leaves room for the remaining windows.
        let latest = self.n - remaining * self.len;
        let earliest = chosen.last().map_or(0, |&c| self.candidates[c].0 + self.len);
        let first = from + self.candidates[from..].partition_point(|(i, _)| *i < earliest);
        for c in first..self.candidates.len() {
            let (index, fix) = self.candidates[c];
            if index > latest {
                break;
            }
            let mut m = current_min;
            for &p in chosen.iter() {
                let q = self.candidates[p].1;
                m = m.min((fix.x - q.x).hypot(fix.y - q.y));
            }
            // Adding windows can only lower the minimum: prune what cannot beat the best.
            if m <= self.best {
                continue;
            }
            chosen.push(c);
            self.extend(chosen, c + 1, m);
            chosen.pop();
        }
    }
}

#[cfg(test)]
#[path = "victoria_tests.rs"]
mod tests;
