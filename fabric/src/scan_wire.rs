//! The scans of a centralised algorithm (C-EKF-SLAM(-KA)) on their way from the vehicles to the
//! fusion centre: one [`ScanHeader`] (format version, run, vehicle, step, the step's odometry,
//! measurement count, label flag) and a slice of fixed-layout [`WireMeasurement`]s (range,
//! bearing, label) per vehicle and step, on the service `scan/<i>` of vehicle i
//! ([`crate::services::scan_service`]).
//!
//! The copy is exact (every f64 travels as its bits), so the centre steps on the inputs `run`
//! steps on. The centre trusts nothing it reads: [`validate_scan`] checks a buffer against what
//! the step expects and names the first defect ([`ScanReject`]), which the centre counts and
//! reports instead of using the buffer.

use dmv_agent::baselines::{BaselineError, Scan};
use dmv_agent::{Control, Measurement};
use iceoryx2::prelude::*;

/// Version of the scan layout ([`ScanHeader`] + [`WireMeasurement`]).
pub const SCAN_FORMAT_VERSION: u32 = 1;

/// [`ScanHeader::flags`]: the measurements carry landmark labels (known association).
pub const SCAN_LABELLED: u32 = 1;

/// The most measurements one scan may carry (a paper-sim scan has a few dozen with clutter):
/// a count beyond it is a defect, not a scan.
pub const MAX_SCAN_MEASUREMENTS: usize = 4096;

/// The header of one vehicle's scan of one step.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("dmvslam.ScanHeader.v1")]
pub struct ScanHeader {
    /// [`SCAN_FORMAT_VERSION`].
    pub version: u32,
    /// The vehicle whose scan this is (the owner of the service).
    pub vehicle: u32,
    pub run_id: u64,
    /// The time step the odometry and the scan belong to.
    pub step: u64,
    /// The step's odometry (54): speed [m/s] and turn rate [rad/s].
    pub speed: f64,
    pub turn_rate: f64,
    /// Measurements in the slice.
    pub count: u32,
    /// `SCAN_LABELLED` or 0.
    pub flags: u32,
}

/// One range-bearing measurement (59) and its landmark label (0 when the scan is unlabelled).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("dmvslam.WireMeasurement.v1")]
pub struct WireMeasurement {
    pub range: f64,
    pub bearing: f64,
    pub label: u64,
}

/// Bytes one scan of `count` measurements occupies on the wire (header and slice).
#[must_use]
pub const fn scan_bytes(count: usize) -> u64 {
    (std::mem::size_of::<ScanHeader>() + count * std::mem::size_of::<WireMeasurement>()) as u64
}

/// Why the centre did not use a scan buffer. Part of the report (keys): never renamed. In the
/// order of the checks: first what no well-formed scan can be, then the publisher (a forgery is
/// named as one whatever step it is stamped with), then what a genuine scan can still be (late,
/// or twice).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScanReject {
    /// The header's format version is not [`SCAN_FORMAT_VERSION`].
    Version,
    /// The buffer belongs to another run.
    RunId,
    /// The header names a vehicle other than the owner of the service.
    Vehicle,
    /// The count disagrees with the slice, or exceeds [`MAX_SCAN_MEASUREMENTS`].
    Count,
    /// The odometry or a measurement is not finite, or a range is negative.
    NonFinite,
    /// Labels missing for known association, present without it, or an unknown flag.
    Labels,
    /// A well-formed scan from a publisher other than the one the vehicle announced.
    SenderMismatch,
    /// The buffer is of another time step than the one the centre steps.
    Step,
    /// A second valid scan of the same vehicle in the same step.
    Duplicate,
}

impl ScanReject {
    pub const COUNT: usize = 9;
    pub const ALL: [Self; Self::COUNT] = [
        Self::Version,
        Self::RunId,
        Self::Vehicle,
        Self::Count,
        Self::NonFinite,
        Self::Labels,
        Self::SenderMismatch,
        Self::Step,
        Self::Duplicate,
    ];

    /// The index of the reason in a status's counters.
    #[must_use]
    pub fn index(self) -> usize {
        Self::ALL.iter().position(|r| *r == self).unwrap_or(0)
    }

    /// The key of the reason in the report.
    #[must_use]
    pub const fn key(self) -> &'static str {
        match self {
            Self::Version => "version",
            Self::RunId => "run_id",
            Self::Step => "step",
            Self::Vehicle => "vehicle",
            Self::Count => "count",
            Self::NonFinite => "non_finite",
            Self::Labels => "labels",
            Self::SenderMismatch => "sender_mismatch",
            Self::Duplicate => "duplicate",
        }
    }
}

/// What the centre expects of vehicle `vehicle`'s scan in step `step`.
#[derive(Clone, Copy, Debug)]
pub struct ScanExpectation {
    pub run_id: u64,
    pub step: u64,
    pub vehicle: u32,
    /// The algorithm associates by label (the KA variant).
    pub labelled: bool,
}

/// Checks a scan buffer against the step's expectation: [`validate_contents`], then the step.
///
/// # Errors
/// The [`ScanReject`] reason of the first defect.
pub fn validate_scan(h: &ScanHeader, zs: &[WireMeasurement], e: &ScanExpectation) -> Result<(), ScanReject> {
    validate_contents(h, zs, e)?;
    if h.step != e.step {
        return Err(ScanReject::Step);
    }
    Ok(())
}

/// What no well-formed scan of the vehicle in this run can be (any step); the first defect, in
/// the order of [`ScanReject::ALL`].
///
/// # Errors
/// The [`ScanReject`] reason of the first defect.
pub fn validate_contents(h: &ScanHeader, zs: &[WireMeasurement], e: &ScanExpectation) -> Result<(), ScanReject> {
    if h.version != SCAN_FORMAT_VERSION {
        return Err(ScanReject::Version);
    }
    if h.run_id != e.run_id {
        return Err(ScanReject::RunId);
    }
    if h.vehicle != e.vehicle {
        return Err(ScanReject::Vehicle);
    }
    if h.count as usize != zs.len() || zs.len() > MAX_SCAN_MEASUREMENTS {
        return Err(ScanReject::Count);
    }
    let finite = h.speed.is_finite()
        && h.turn_rate.is_finite()
        && zs.iter().all(|z| z.range.is_finite() && z.range >= 0.0 && z.bearing.is_finite());
    if !finite {
        return Err(ScanReject::NonFinite);
    }
    let labelled = match h.flags {
        0 => false,
        SCAN_LABELLED => true,
        _ => return Err(ScanReject::Labels),
    };
    if labelled != e.labelled || (!labelled && zs.iter().any(|z| z.label != 0)) {
        return Err(ScanReject::Labels);
    }
    Ok(())
}

/// Every check of the centre, in the order of [`ScanReject::ALL`]: [`validate_contents`]; the
/// buffer must come from the publisher the vehicle announced (`announced`; `origin` is the
/// sample's), be of the step, and be the first valid scan of the vehicle in it (`seen`: one was
/// accepted already).
///
/// # Errors
/// The [`ScanReject`] reason of the first defect.
pub fn check_scan(
    h: &ScanHeader,
    zs: &[WireMeasurement],
    e: &ScanExpectation,
    origin: u128,
    announced: Option<u128>,
    seen: bool,
) -> Result<(), ScanReject> {
    validate_contents(h, zs, e)?;
    if announced != Some(origin) {
        return Err(ScanReject::SenderMismatch);
    }
    if h.step != e.step {
        return Err(ScanReject::Step);
    }
    if seen {
        return Err(ScanReject::Duplicate);
    }
    Ok(())
}

/// One vehicle's inputs of one step, owned: what it sends and what the centre decodes.
#[derive(Clone, Debug, PartialEq)]
pub struct ScanMessage {
    pub control: Control,
    pub measurements: Vec<Measurement>,
    /// One label per measurement (known association).
    pub labels: Option<Vec<u64>>,
}

impl ScanMessage {
    /// The header of this scan as vehicle `vehicle` sends it in step `step` of run `run_id`.
    #[must_use]
    pub fn header(&self, run_id: u64, vehicle: u32, step: u64) -> ScanHeader {
        ScanHeader {
            version: SCAN_FORMAT_VERSION,
            vehicle,
            run_id,
            step,
            speed: self.control.speed,
            turn_rate: self.control.turn_rate,
            count: self.measurements.len() as u32,
            flags: if self.labels.is_some() { SCAN_LABELLED } else { 0 },
        }
    }

    /// Measurement `k` in its wire form.
    #[must_use]
    pub fn wire(&self, k: usize) -> WireMeasurement {
        let z = self.measurements[k];
        let label = self.labels.as_ref().map_or(0, |l| l[k]);
        WireMeasurement { range: z.range, bearing: z.bearing, label }
    }

    /// The scan of a buffer that passed [`validate_scan`].
    #[must_use]
    pub fn of_sample(h: &ScanHeader, zs: &[WireMeasurement]) -> Self {
        Self {
            control: Control { speed: h.speed, turn_rate: h.turn_rate },
            measurements: zs.iter().map(|z| Measurement::new(z.range, z.bearing)).collect(),
            labels: (h.flags & SCAN_LABELLED != 0).then(|| zs.iter().map(|z| z.label).collect()),
        }
    }

    /// The scan as the estimator takes it.
    ///
    /// # Errors
    /// [`BaselineError::LabelCount`] when the labels do not match the measurements.
    pub fn scan(&self) -> Result<Scan<'_>, BaselineError> {
        match &self.labels {
            Some(l) => Scan::labelled(&self.measurements, l),
            None => Ok(Scan::unlabelled(&self.measurements)),
        }
    }

    /// Bytes on the wire ([`scan_bytes`]).
    #[must_use]
    pub fn wire_bytes(&self) -> u64 {
        scan_bytes(self.measurements.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXP: ScanExpectation = ScanExpectation { run_id: 0xfeed, step: 7, vehicle: 2, labelled: true };

    fn message() -> ScanMessage {
        ScanMessage {
            // values whose bits a lossy copy would change
            control: Control { speed: 1.0 / 3.0, turn_rate: -0.0 },
            measurements: vec![Measurement::new(12.5, -2.5e-310), Measurement::new(0.1 + 0.2, std::f64::consts::PI)],
            labels: Some(vec![u64::MAX - 1, 17]),
        }
    }

    fn encode(m: &ScanMessage, e: &ScanExpectation) -> (ScanHeader, Vec<WireMeasurement>) {
        (m.header(e.run_id, e.vehicle, e.step), (0..m.measurements.len()).map(|k| m.wire(k)).collect())
    }

    #[test]
    fn scans_round_trip_bit_for_bit() {
        let m = message();
        let (h, zs) = encode(&m, &EXP);
        assert_eq!(validate_scan(&h, &zs, &EXP), Ok(()));
        let back = ScanMessage::of_sample(&h, &zs);
        assert_eq!(back.control.turn_rate.to_bits(), (-0.0f64).to_bits());
        assert_eq!(back.measurements[0].bearing.to_bits(), (-2.5e-310f64).to_bits());
        assert_eq!(back, m);
        assert_eq!(back.scan().unwrap().labels(), Some(&[u64::MAX - 1, 17][..]));
        assert_eq!(m.wire_bytes(), 48 + 2 * 24);
        // unlabelled: flag 0, labels 0, none decoded
        let plain = ScanMessage { labels: None, ..m };
        let e = ScanExpectation { labelled: false, ..EXP };
        let (h, zs) = encode(&plain, &e);
        assert_eq!((h.flags, zs[1].label), (0, 0));
        assert_eq!(validate_scan(&h, &zs, &e), Ok(()));
        assert_eq!(ScanMessage::of_sample(&h, &zs), plain);
        assert_eq!(ScanMessage::of_sample(&h, &zs).scan().unwrap().labels(), None);
        // an empty scan is a scan
        let empty = ScanMessage { measurements: Vec::new(), labels: Some(Vec::new()), ..message() };
        let (h, zs) = encode(&empty, &EXP);
        assert_eq!(validate_scan(&h, &zs, &EXP), Ok(()));
        assert_eq!(ScanMessage::of_sample(&h, &zs), empty);
    }

    /// A hand-built buffer for every reason, each with only that defect.
    #[test]
    fn every_defect_is_rejected_by_name() {
        let (good_h, good_zs) = encode(&message(), &EXP);
        let bad = |f: &dyn Fn(&mut ScanHeader, &mut Vec<WireMeasurement>)| {
            let (mut h, mut zs) = (good_h, good_zs.clone());
            f(&mut h, &mut zs);
            validate_scan(&h, &zs, &EXP).unwrap_err()
        };
        assert_eq!(bad(&|h, _| h.version = 0), ScanReject::Version);
        assert_eq!(bad(&|h, _| h.run_id ^= 1), ScanReject::RunId);
        assert_eq!(bad(&|h, _| h.step = 6), ScanReject::Step);
        assert_eq!(bad(&|h, _| h.vehicle = 3), ScanReject::Vehicle);
        assert_eq!(bad(&|h, _| h.count = 3), ScanReject::Count);
        assert_eq!(bad(&|_, zs| zs.pop().map_or((), drop)), ScanReject::Count);
        assert_eq!(
            bad(&|h, zs| {
                *zs = vec![good_zs[0]; MAX_SCAN_MEASUREMENTS + 1];
                h.count = zs.len() as u32;
            }),
            ScanReject::Count
        );
        assert_eq!(bad(&|h, _| h.speed = f64::NAN), ScanReject::NonFinite);
        assert_eq!(bad(&|h, _| h.turn_rate = f64::INFINITY), ScanReject::NonFinite);
        assert_eq!(bad(&|_, zs| zs[1].bearing = f64::NEG_INFINITY), ScanReject::NonFinite);
        assert_eq!(bad(&|_, zs| zs[0].range = -1.0), ScanReject::NonFinite);
        // labels missing for known association, an unknown flag
        assert_eq!(bad(&|h, _| h.flags = 0), ScanReject::Labels);
        assert_eq!(bad(&|h, _| h.flags = 2), ScanReject::Labels);
        // labels where the algorithm has none, flagged or not
        let plain = ScanExpectation { labelled: false, ..EXP };
        assert_eq!(validate_scan(&good_h, &good_zs, &plain), Err(ScanReject::Labels));
        let h = ScanHeader { flags: 0, ..good_h };
        assert_eq!(validate_scan(&h, &good_zs, &plain), Err(ScanReject::Labels));
        // a valid scan from another publisher, and a second valid one
        assert_eq!(check_scan(&good_h, &good_zs, &EXP, 5, Some(5), false), Ok(()));
        assert_eq!(check_scan(&good_h, &good_zs, &EXP, 6, Some(5), false), Err(ScanReject::SenderMismatch));
        assert_eq!(check_scan(&good_h, &good_zs, &EXP, 5, None, false), Err(ScanReject::SenderMismatch));
        assert_eq!(check_scan(&good_h, &good_zs, &EXP, 5, Some(5), true), Err(ScanReject::Duplicate));
        // a defect of the contents is named before the sender, the sender before the step
        let h = ScanHeader { vehicle: 1, step: 8, ..good_h };
        assert_eq!(check_scan(&h, &good_zs, &EXP, 6, Some(5), true), Err(ScanReject::Vehicle));
        let h = ScanHeader { step: 8, ..good_h };
        assert_eq!(check_scan(&h, &good_zs, &EXP, 6, Some(5), true), Err(ScanReject::SenderMismatch));
        assert_eq!(check_scan(&h, &good_zs, &EXP, 5, Some(5), true), Err(ScanReject::Step));
        // keys are distinct and indices cover the counters
        let keys: std::collections::BTreeSet<_> = ScanReject::ALL.iter().map(|r| r.key()).collect();
        assert_eq!(keys.len(), ScanReject::COUNT);
        assert!(ScanReject::ALL.iter().enumerate().all(|(k, r)| r.index() == k));
    }

    #[test]
    fn message_type_names_are_explicit() {
        assert_eq!(unsafe { <ScanHeader as ZeroCopySend>::type_name() }, "dmvslam.ScanHeader.v1");
        assert_eq!(unsafe { <WireMeasurement as ZeroCopySend>::type_name() }, "dmvslam.WireMeasurement.v1");
        assert_eq!((std::mem::size_of::<ScanHeader>(), std::mem::size_of::<WireMeasurement>()), (48, 24));
    }
}
