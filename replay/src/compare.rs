//! Bit-exact comparison of a recorded step with a replayed one, for `dmvslam replay`: the
//! first difference is named by step, stream, vehicle, round and field.
//!
//! Records are visited in the order they were produced; the fields of one record in name
//! order. Every `f64` is compared by its bits (so `0.0 != -0.0` and NaN payloads count). The
//! wall-clock fields `Metrics::local_ms` and `Metrics::fusion_ms` are not compared: they are
//! measurements, not results.

use crate::record::*;
use serde::Serialize;
use serde_json::Value;

/// The first place where a replayed step differs from the recorded one.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("step {t}, {stream}{}{}: `{field}` recorded {recorded}, replayed {replayed}",
    vehicle.map(|v| format!(", vehicle {v}")).unwrap_or_default(),
    round.map(|r| format!(", round {r}")).unwrap_or_default())]
pub struct Mismatch {
    pub t: u64,
    /// The topic of the record that differs (`/maps`, `/estimates`, ...).
    pub stream: &'static str,
    pub vehicle: Option<usize>,
    pub round: Option<u32>,
    /// Field path inside the record, e.g. `components[3].pxy`, or `(count)` when the number of
    /// records differs.
    pub field: String,
    /// The recorded and replayed values as text (f64 with their bits in hex).
    pub recorded: String,
    pub replayed: String,
}

fn show(v: &Value) -> String {
    match v.as_f64() {
        Some(x) if v.is_f64() => format!("{x:e} (0x{:016x})", x.to_bits()),
        _ => v.to_string(),
    }
}

/// First differing field path between two JSON trees, f64 compared by bits.
fn first_diff(a: &Value, b: &Value, path: &mut String) -> Option<(String, String, String)> {
    let here = |path: &str| Some((path.to_string(), show(a), show(b)));
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, va) in x {
                let len = path.len();
                if !path.is_empty() {
                    path.push('.');
                }
                path.push_str(k);
                let d = match y.get(k) {
                    Some(vb) => first_diff(va, vb, path),
                    None => Some((path.clone(), show(va), "(absent)".into())),
                };
                if d.is_some() {
                    return d;
                }
                path.truncate(len);
            }
            None
        }
        (Value::Array(x), Value::Array(y)) => {
            for (i, (va, vb)) in x.iter().zip(y).enumerate() {
                let len = path.len();
                path.push_str(&format!("[{i}]"));
                if let Some(d) = first_diff(va, vb, path) {
                    return Some(d);
                }
                path.truncate(len);
            }
            (x.len() != y.len()).then(|| (format!("{path}.len()"), x.len().to_string(), y.len().to_string()))
        }
        (Value::Number(x), Value::Number(y)) => {
            let same = match (x.as_u64(), y.as_u64(), x.as_i64(), y.as_i64()) {
                (Some(p), Some(q), _, _) => p == q,
                (None, None, Some(p), Some(q)) => p == q,
                _ => x.is_f64() && y.is_f64() && x.as_f64().map(f64::to_bits) == y.as_f64().map(f64::to_bits),
            };
            if same {
                None
            } else {
                here(path)
            }
        }
        _ if a == b => None,
        _ => here(path),
    }
}

fn value<T: Serialize>(r: &T) -> Value {
    serde_json::to_value(r).expect("records serialise")
}

fn compare_list<T: Serialize>(
    t: u64,
    stream: &'static str,
    recorded: &[T],
    replayed: &[T],
    key: impl Fn(&T) -> (Option<usize>, Option<u32>),
    strip: impl Fn(&mut Value),
) -> Option<Mismatch> {
    for (a, b) in recorded.iter().zip(replayed) {
        let (mut va, mut vb) = (value(a), value(b));
        strip(&mut va);
        strip(&mut vb);
        if let Some((field, rec, rep)) = first_diff(&va, &vb, &mut String::new()) {
            let (vehicle, round) = key(a);
            return Some(Mismatch { t, stream, vehicle, round, field, recorded: rec, replayed: rep });
        }
    }
    (recorded.len() != replayed.len()).then(|| Mismatch {
        t,
        stream,
        vehicle: None,
        round: None,
        field: "(count)".into(),
        recorded: recorded.len().to_string(),
        replayed: replayed.len().to_string(),
    })
}

/// The first difference between a recorded and a replayed step, in the order the records are
/// produced: step index, adjacency, maps (as published), estimates, metrics. `None` when the
/// replay is bit-identical.
#[must_use]
pub fn compare_steps(recorded: &StepRecord, replayed: &StepRecord) -> Option<Mismatch> {
    let t = recorded.t;
    if recorded.t != replayed.t {
        return Some(Mismatch {
            t,
            stream: "/step_end",
            vehicle: None,
            round: None,
            field: "t".into(),
            recorded: recorded.t.to_string(),
            replayed: replayed.t.to_string(),
        });
    }
    let none = |_: &mut Value| {};
    compare_list(
        t,
        "/adjacency",
        std::slice::from_ref(&recorded.adjacency),
        std::slice::from_ref(&replayed.adjacency),
        |_| (None, None),
        none,
    )
    .or_else(|| compare_list(t, "/maps", &recorded.maps, &replayed.maps, |m| (Some(m.vehicle), Some(m.round)), none))
    .or_else(|| {
        compare_list(t, "/estimates", &recorded.estimates, &replayed.estimates, |e| (Some(e.vehicle), None), none)
    })
    .or_else(|| {
        let wall_clock = |v: &mut Value| {
            if let Some(o) = v.as_object_mut() {
                o.remove("local_ms");
                o.remove("fusion_ms");
            }
        };
        compare_list(t, "/metrics", &recorded.metrics, &replayed.metrics, |m| (Some(m.vehicle), None), wall_clock)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step() -> StepRecord {
        let c = ComponentRecord { w: 0.5, mx: 1.0, my: 2.0, pxx: 1.0, pxy: 0.0, pyy: 1.0 };
        StepRecord {
            t: 4,
            inputs: StepInputs { t: 4, vehicles: vec![] },
            adjacency: Adjacency { t: 4, edges: vec![(0, 1)], weights: vec![] },
            maps: (0..2)
                .flat_map(|round| {
                    (0..2).map(move |vehicle| MapMessage {
                        t: 4,
                        round,
                        vehicle,
                        delta: 1e-6,
                        components: vec![c; 3],
                        viewpoint: None,
                    })
                })
                .collect(),
            estimates: vec![],
            metrics: vec![Metrics {
                t: 4,
                vehicle: 1,
                position_error: 0.5,
                ospa: 3.0,
                local_ms: 1.0,
                fusion_ms: 2.0,
                bytes_sent: 24,
            }],
            truth: None,
        }
    }

    #[test]
    fn identical_steps_match_and_wall_clock_is_ignored() {
        let a = step();
        let mut b = step();
        assert_eq!(compare_steps(&a, &b), None);
        b.metrics[0].local_ms = 99.0;
        assert_eq!(compare_steps(&a, &b), None);
        b.metrics[0].ospa = 3.000_000_000_000_000_4;
        let m = compare_steps(&a, &b).unwrap();
        assert_eq!((m.stream, m.vehicle, m.field.as_str()), ("/metrics", Some(1), "ospa"));
    }

    #[test]
    fn names_round_vehicle_and_field_of_the_first_difference() {
        let a = step();
        let mut b = step();
        b.maps[3].components[2].pxy = -0.0; // round 1, vehicle 1: only the sign bit differs
        b.maps[3].delta = 2e-6; // fields of one record are visited in name order
        let m = compare_steps(&a, &b).unwrap();
        assert_eq!(
            (m.t, m.stream, m.vehicle, m.round, m.field.as_str()),
            (4, "/maps", Some(1), Some(1), "components[2].pxy")
        );
        b.maps[1].delta = 3e-6; // an earlier record (round 0, vehicle 1) wins
        let m = compare_steps(&a, &b).unwrap();
        assert_eq!((m.vehicle, m.round, m.field.as_str()), (Some(1), Some(0), "delta"));
        b.maps[1].delta = 1e-6;
        b.maps[3].delta = 1e-6;
        let m = compare_steps(&a, &b).unwrap();
        assert_eq!(m.field, "components[2].pxy");
        assert!(m.recorded.contains("0x0000000000000000") && m.replayed.contains("0x8000000000000000"), "{m}");
        let text = m.to_string();
        assert!(text.contains("step 4, /maps, vehicle 1, round 1: `components[2].pxy`"), "{text}");
    }

    #[test]
    fn missing_records_and_components_are_named() {
        let a = step();
        let mut b = step();
        b.maps[0].components.pop();
        assert_eq!(compare_steps(&a, &b).unwrap().field, "components.len()");
        let mut b = step();
        b.maps.pop();
        let m = compare_steps(&a, &b).unwrap();
        assert_eq!(
            (m.stream, m.field.as_str(), m.recorded.as_str(), m.replayed.as_str()),
            ("/maps", "(count)", "4", "3")
        );
        let mut b = step();
        b.adjacency.edges.clear();
        assert_eq!(compare_steps(&a, &b).unwrap().stream, "/adjacency");
    }
}
