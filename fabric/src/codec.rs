//! Every distributed algorithm's consensus message in the wire form of [`crate::wire`]: a
//! [`MapCodec`] per message type of `dmv_agent::baselines::estimator::DistributedEstimator`.
//!
//! - [`GmMap`] (DMV-PHD-SLAM, DMV-PHD-SLAM-V1, the stand-in): [`MapKind::Gaussian`], every
//!   component unlabelled ([`NO_LABEL`]), Δ in the header.
//! - `Vec<LandmarkEstimate>` (D-FastSLAM, D-FastSLAM-KA: the MAP feature map of Appendix C):
//!   [`MapKind::Landmarks`], one component per landmark `(l, m, P)` with weight exactly 1, its
//!   label, Δ = 0. Known association fuses by label ((81)-(82)), so the labels must survive.
//!
//! Both directions are exact (every f64 bit, every label, the order), so a team in processes
//! fuses what the in-process team fuses.

use crate::wire::{self, EncodeError, MapKind, WireComponent, WireMap, NO_LABEL};
use dmv_agent::baselines::landmark_ekf::LandmarkEstimate;
use dmv_agent::{Extraction, GmMap};
use nalgebra::{Matrix2, Vector2};

/// A consensus message that crosses the wire.
pub trait MapCodec: Sized {
    /// What its components are.
    const KIND: MapKind;

    /// The wire form (exact).
    ///
    /// # Errors
    /// [`EncodeError`] when a covariance is not exactly symmetric or a landmark has no label.
    fn encode(&self) -> Result<WireMap, EncodeError>;

    /// The message of a map that passed [`wire::validate_contents`] for [`Self::KIND`].
    #[must_use]
    fn decode(map: &WireMap) -> Self;
}

impl MapCodec for GmMap {
    const KIND: MapKind = MapKind::Gaussian;

    fn encode(&self) -> Result<WireMap, EncodeError> {
        wire::check_encodable(self, usize::MAX)?;
        Ok(WireMap {
            delta: self.delta,
            components: self.components.iter().map(wire::encode_component).collect(),
            viewpoint: self.viewpoint,
        })
    }

    fn decode(map: &WireMap) -> Self {
        GmMap {
            components: map.components.iter().map(wire::decode_component).collect(),
            delta: map.delta,
            viewpoint: map.viewpoint,
        }
    }
}

impl MapCodec for Vec<LandmarkEstimate> {
    const KIND: MapKind = MapKind::Landmarks;

    fn encode(&self) -> Result<WireMap, EncodeError> {
        let components = self
            .iter()
            .enumerate()
            .map(|(index, l)| {
                wire::check_symmetric(index, &l.cov)?;
                if l.label == NO_LABEL {
                    return Err(EncodeError::MissingLabel { index });
                }
                Ok(WireComponent {
                    weight: 1.0,
                    mean_x: l.mean.x,
                    mean_y: l.mean.y,
                    cov_xx: l.cov[(0, 0)],
                    cov_xy: l.cov[(0, 1)],
                    cov_yy: l.cov[(1, 1)],
                    label: l.label,
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(WireMap { delta: 0.0, components, viewpoint: None })
    }

    fn decode(map: &WireMap) -> Self {
        map.components
            .iter()
            .map(|c| LandmarkEstimate {
                label: c.label,
                mean: Vector2::new(c.mean_x, c.mean_y),
                cov: Matrix2::new(c.cov_xx, c.cov_xy, c.cov_xy, c.cov_yy),
            })
            .collect()
    }
}

/// The landmark positions of a final map of `kind` (the map RFS a report scores): for a
/// Gaussian mixture those `GmMap::extract(threshold, rule)` gives, for a feature map every landmark's
/// mean in order (what `FastSlam::landmarks` gives).
#[must_use]
pub fn final_landmarks(kind: MapKind, map: &WireMap, threshold: f64, rule: Extraction) -> Vec<Vector2<f64>> {
    match kind {
        MapKind::Gaussian => GmMap::decode(map).extract(threshold, rule),
        MapKind::Landmarks => map.components.iter().map(|c| Vector2::new(c.mean_x, c.mean_y)).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{validate, validate_contents, Expectation, RejectReason, WireFormat};
    use dmv_agent::Component;

    const KA: WireFormat = WireFormat { algorithm: 3, kind: MapKind::Landmarks };
    const GM: WireFormat = WireFormat { algorithm: 1, kind: MapKind::Gaussian };

    fn landmarks() -> Vec<LandmarkEstimate> {
        vec![
            LandmarkEstimate {
                label: 17,
                mean: Vector2::new(1.0 / 3.0, -2.5e-310),
                cov: Matrix2::new(0.1 + 0.2, 1e-3, 1e-3, 2.0),
            },
            // the labels known association gives clutter, and D-FastSLAM's own numbering
            LandmarkEstimate { label: u64::MAX - 1, mean: Vector2::new(-40.0, 7.0), cov: Matrix2::identity() },
            LandmarkEstimate {
                label: (3 << 40) | 5,
                mean: Vector2::new(f64::MAX, 0.0),
                cov: Matrix2::identity() * 1e-9,
            },
        ]
    }

    fn sent(m: &WireMap, format: WireFormat) -> (wire::MapHeader, Vec<WireComponent>) {
        (m.header(format.algorithm, 9, 1, 4, 0, 0), m.components.clone())
    }

    fn exp(format: WireFormat) -> Expectation<'static> {
        Expectation { run_id: 9, step: 4, iteration: 0, owner: 1, neighbours: &[1, 2], capacity: 8, format }
    }

    #[test]
    fn landmark_maps_round_trip_bit_exact_with_labels() {
        let ls = landmarks();
        let w = ls.encode().unwrap();
        assert_eq!(w.delta.to_bits(), 0.0f64.to_bits());
        assert!(w.components.iter().all(|c| c.weight.to_bits() == 1.0f64.to_bits()));
        assert_eq!(w.components.iter().map(|c| c.label).collect::<Vec<_>>(), vec![17, u64::MAX - 1, (3 << 40) | 5]);
        let (h, c) = sent(&w, KA);
        assert_eq!(validate(&h, &c, &exp(KA)), Ok(()));
        let back = Vec::<LandmarkEstimate>::decode(&WireMap::of_sample(&h, &c));
        assert_eq!(back.len(), ls.len());
        for (a, b) in back.iter().zip(&ls) {
            assert_eq!(a.label, b.label);
            assert_eq!([a.mean.x.to_bits(), a.mean.y.to_bits()], [b.mean.x.to_bits(), b.mean.y.to_bits()]);
            for (x, y) in a.cov.iter().zip(b.cov.iter()) {
                assert_eq!(x.to_bits(), y.to_bits());
            }
        }
        // the final landmarks are the means in order, whatever the extraction threshold
        let f = final_landmarks(MapKind::Landmarks, &w, 5.0, Extraction::Rounded);
        assert_eq!(f, ls.iter().map(|l| l.mean).collect::<Vec<_>>());
        // labels count in the digest of a feature map
        let mut relabelled = w.clone();
        relabelled.components[0].label = 18;
        assert_ne!(relabelled.digest(), w.digest());
    }

    #[test]
    fn gm_maps_round_trip_unlabelled() {
        let m = GmMap {
            components: vec![
                Component::new(0.7, Vector2::new(3.0, 4.0), Matrix2::new(2.0, 0.5, 0.5, 1.0)),
                Component::new(2.2, Vector2::new(-1.0, 0.0), Matrix2::identity()),
            ],
            delta: 1e-4,
            viewpoint: None,
        };
        let w = m.encode().unwrap();
        assert!(w.components.iter().all(|c| c.label == NO_LABEL));
        assert_eq!(GmMap::decode(&w), m);
        assert_eq!(w.digest(), wire::map_digest(&m));
        let (h, c) = sent(&w, GM);
        assert_eq!(validate(&h, &c, &exp(GM)), Ok(()));
        // extraction: 0.7 > 0.5 once, 2.2 rounds to two
        let f = final_landmarks(MapKind::Gaussian, &w, 0.5, Extraction::Rounded);
        assert_eq!(f, vec![Vector2::new(3.0, 4.0), Vector2::new(-1.0, 0.0), Vector2::new(-1.0, 0.0)]);
        // one per component: 2.2 counts once
        let f = final_landmarks(MapKind::Gaussian, &w, 0.5, Extraction::PerComponent);
        assert_eq!(f, vec![Vector2::new(3.0, 4.0), Vector2::new(-1.0, 0.0)]);
    }

    #[test]
    fn unencodable_messages_are_named() {
        let mut ls = landmarks();
        ls[1].label = NO_LABEL;
        assert_eq!(ls.encode(), Err(EncodeError::MissingLabel { index: 1 }));
        let mut ls = landmarks();
        ls[2].cov[(1, 0)] = 0.5;
        assert!(matches!(ls.encode(), Err(EncodeError::AsymmetricCovariance { index: 2, .. })));
    }

    /// A peer's buffer is checked against the run's format: a map of another algorithm, a
    /// Gaussian mixture where landmarks are expected (and the reverse), a landmark without a
    /// label, a weight other than 1, a Δ in a feature map.
    #[test]
    fn feature_map_defects_are_rejected_by_name() {
        let w = landmarks().encode().unwrap();
        let check = |f: &dyn Fn(&mut wire::MapHeader, &mut Vec<WireComponent>), format: WireFormat, want| {
            let (mut h, mut c) = sent(&w, KA);
            f(&mut h, &mut c);
            assert_eq!(validate_contents(&h, &c, 8, format), Err(want), "{want:?}");
        };
        check(&|h, _| h.algorithm = 2, KA, RejectReason::WrongAlgorithm);
        check(&|_, _| {}, WireFormat { algorithm: 3, kind: MapKind::Gaussian }, RejectReason::BadLabel);
        check(&|_, c| c[2].label = NO_LABEL, KA, RejectReason::BadLabel);
        check(&|_, c| c[0].weight = 0.999_999, KA, RejectReason::BadLandmark);
        check(&|_, c| c[1].weight = 2.0, KA, RejectReason::BadLandmark);
        check(&|h, _| h.delta = 1e-6, KA, RejectReason::BadLandmark);
        check(&|_, c| c[0].cov_xy = 10.0, KA, RejectReason::BadCovariance);
        // a GM map (unlabelled, any weights, Δ > 0) sent to a feature-map receiver of the same code
        let gm = GmMap {
            components: vec![Component::new(0.4, Vector2::zeros(), Matrix2::identity())],
            delta: 1e-4,
            viewpoint: None,
        };
        let gw = gm.encode().unwrap();
        let h = gw.header(KA.algorithm, 9, 1, 4, 0, 0);
        assert_eq!(validate_contents(&h, &gw.components, 8, KA), Err(RejectReason::BadLandmark));
        let mut h0 = h;
        h0.delta = 0.0;
        assert_eq!(validate_contents(&h0, &gw.components, 8, KA), Err(RejectReason::BadLabel));
    }

    /// A buffer built field by field, as a hostile peer would: a plausible landmark map with one
    /// landmark of weight 0 and one with a NaN label-free component. The first defect is named.
    #[test]
    fn a_hand_built_bad_buffer_is_rejected() {
        let good =
            WireComponent { weight: 1.0, mean_x: 10.0, mean_y: -3.0, cov_xx: 0.5, cov_xy: 0.0, cov_yy: 0.5, label: 4 };
        let zero_weight = WireComponent { weight: 0.0, label: 5, ..good };
        let h = wire::MapHeader {
            version: wire::WIRE_VERSION,
            flags: 0,
            run_id: 9,
            agent: 1,
            iteration: 0,
            step: 4,
            count: 2,
            delta: 0.0,
            algorithm: KA.algorithm,
            reserved: 0,
            view_x: 0.0,
            view_y: 0.0,
            view_theta: 0.0,
        };
        assert_eq!(validate(&h, &[good, good], &exp(KA)), Ok(()));
        assert_eq!(validate(&h, &[good, zero_weight], &exp(KA)), Err(RejectReason::BadLandmark));
        let nan = WireComponent { mean_y: f64::NAN, ..good };
        assert_eq!(validate(&h, &[nan, zero_weight], &exp(KA)), Err(RejectReason::NonFinite));
        assert_eq!(
            validate(&wire::MapHeader { count: 3, ..h }, &[good, good], &exp(KA)),
            Err(RejectReason::CountMismatch)
        );
    }
}
