//! The JSON Schema of every channel (schema encoding `jsonschema`), so that Foxglove, the
//! `mcap` CLI and the Python `mcap` reader show the records' fields. A test checks that each
//! schema names exactly the fields `serde` writes.

use serde_json::{json, Value};

fn num(description: &str) -> Value {
    json!({ "type": "number", "description": description })
}

fn int(description: &str) -> Value {
    json!({ "type": "integer", "minimum": 0, "description": description })
}

fn score(description: &str) -> Value {
    json!({ "type": ["number", "null"], "description": description })
}

fn object(description: &str, properties: Value) -> Value {
    let required: Vec<String> = properties.as_object().map(|m| m.keys().cloned().collect()).unwrap_or_default();
    json!({
        "type": "object",
        "description": description,
        "properties": properties,
        "required": required,
    })
}

fn pose() -> Value {
    object("Planar pose [x y theta]", json!({ "x": num("x [m]"), "y": num("y [m]"), "theta": num("heading [rad]") }))
}

/// `schema` that also admits `null`.
fn nullable(mut schema: Value, description: &str) -> Value {
    let ty = schema["type"].clone();
    schema["type"] = json!([ty, "null"]);
    schema["description"] = json!(description);
    schema
}

fn components() -> Value {
    json!({
        "type": "array",
        "description": "Gaussian components w N(m; (mx,my), [[pxx,pxy],[pxy,pyy]])",
        "items": object("Gaussian component", json!({
            "w": num("weight"),
            "mx": num("mean x [m]"),
            "my": num("mean y [m]"),
            "pxx": num("covariance xx [m^2]"),
            "pxy": num("covariance xy [m^2]"),
            "pyy": num("covariance yy [m^2]"),
        })),
    })
}

fn pair(description: &str, second: Value) -> Value {
    json!({
        "type": "array",
        "description": description,
        "prefixItems": [{ "type": "integer", "minimum": 0 }, second],
        "minItems": 2,
        "maxItems": 2,
    })
}

fn root(title: &str, description: &str, properties: Value) -> Value {
    let mut v = object(description, properties);
    v["$schema"] = json!("https://json-schema.org/draft/2020-12/schema");
    v["title"] = json!(title);
    v
}

/// `(schema name, JSON Schema)` of the record type on `topic`; `None` for an unknown topic.
#[must_use]
pub fn schema_for(topic: &str) -> Option<(&'static str, Value)> {
    let t = || int("step index");
    Some(match topic {
        "/header" => (
            "dmvslam.RunHeader",
            root(
                "dmvslam.RunHeader",
                "Run configuration: everything needed to re-run the estimators",
                json!({
                    "format_version": int("record layout version"),
                    "scenario_name": { "type": "string" },
                    "scenario_text": { "type": "string", "description": "full scenario TOML" },
                    "seed": int("scenario seed"),
                    "consensus_steps": int("consensus iterations L per step"),
                    "topology_text": { "type": ["string", "null"], "description": "topology script" },
                    "mode": { "type": "string", "enum": ["in-process", "multi-process"] },
                    "run_id": { "type": ["string", "null"], "description": "run id of a launch (hex)" },
                    "dmvslam_version": { "type": "string" },
                    "vehicles": int("number of vehicles"),
                    "steps": int("configured number of steps"),
                    "dt": num("sampling interval [s]"),
                    "initial_scans": { "type": "array", "description": "per vehicle, the scan at its initial pose",
                        "items": { "type": "array", "items": object("range-bearing", json!({
                            "range": num("range [m]"), "bearing": num("bearing [rad]"),
                        })) } },
                    "initial_poses": { "type": "array", "description": "per vehicle, its initial pose", "items": pose() },
                    "dataset": {
                        "type": ["object", "null"],
                        "description": "where a dataset run's inputs came from (null: simulation)",
                        "properties": {
                            "kind": { "type": "string", "enum": ["mrclam", "victoria-park"] },
                            "dir": { "type": "string", "description": "the folder read" },
                            "scores_pose": { "type": "boolean", "description": "some step has a truth pose" },
                            "notes": { "type": "array", "items": { "type": "string" } },
                        },
                        "required": ["kind", "dir", "scores_pose", "notes"],
                    },
                }),
            ),
        ),
        "/truth_map" => (
            "dmvslam.TruthMap",
            root(
                "dmvslam.TruthMap",
                "True landmarks",
                json!({ "landmarks": { "type": "array", "items": object("landmark", json!({
                    "x": num("x [m]"), "y": num("y [m]"),
                })) } }),
            ),
        ),
        "/inputs" => (
            "dmvslam.StepInputs",
            root(
                "dmvslam.StepInputs",
                "Odometry and scan of every vehicle in one step",
                json!({
                    "t": t(),
                    "vehicles": { "type": "array", "items": object("inputs of one vehicle", json!({
                        "id": int("vehicle id"),
                        "control": object("odometry", json!({
                            "speed": num("speed [m/s]"), "turn_rate": num("turn rate [rad/s]"),
                        })),
                        "measurements": { "type": "array", "items": object("range-bearing", json!({
                            "range": num("range [m]"), "bearing": num("bearing [rad]"),
                        })) },
                    })) },
                }),
            ),
        ),
        "/adjacency" => (
            "dmvslam.Adjacency",
            root(
                "dmvslam.Adjacency",
                "Links up in one step and the consensus weights",
                json!({
                    "t": t(),
                    "edges": { "type": "array", "items": pair("link (a, b), a < b", json!({ "type": "integer", "minimum": 0 })) },
                    "weights": { "type": "array", "items": object("weights of one vehicle", json!({
                        "id": int("vehicle id"),
                        "own": num("own weight"),
                        "neighbours": { "type": "array", "items": pair("(neighbour id, weight)", json!({ "type": "number" })) },
                    })) },
                }),
            ),
        ),
        "/maps" => (
            "dmvslam.MapMessage",
            root(
                "dmvslam.MapMessage",
                "A map PHD published in one consensus round",
                json!({
                    "t": t(),
                    "round": int("consensus round"),
                    "vehicle": int("publishing vehicle"),
                    "delta": num("uniform term Delta"),
                    "components": components(),
                    "viewpoint": nullable(pose(), "publisher's pose estimate sent with the map, or null"),
                }),
            ),
        ),
        "/estimates" => (
            "dmvslam.Estimate",
            root(
                "dmvslam.Estimate",
                "Pose and map estimate of one vehicle after one step",
                json!({
                    "t": t(),
                    "vehicle": int("vehicle id"),
                    "pose": pose(),
                    "ess": num("effective sample size"),
                    "max_weight": num("largest particle weight"),
                    "resampled": { "type": "boolean" },
                    "delta": num("uniform term Delta"),
                    "components": components(),
                }),
            ),
        ),
        "/metrics" => (
            "dmvslam.Metrics",
            root(
                "dmvslam.Metrics",
                "Performance of one vehicle in one step",
                json!({
                    "t": t(),
                    "vehicle": int("vehicle id"),
                    "position_error": score("position error [m]; null: no truth pose at this step"),
                    "ospa": score("OSPA map distance [m]; null: no landmark truth"),
                    "local_ms": num("local step wall time [ms]"),
                    "fusion_ms": num("fusion wall time [ms]"),
                    "bytes_sent": int("bytes broadcast (paper convention)"),
                }),
            ),
        ),
        "/truth" => (
            "dmvslam.Truth",
            root(
                "dmvslam.Truth",
                "Ground truth of one step",
                json!({
                    "t": t(),
                    "poses": { "type": "array", "items": pose() },
                    "has_pose": { "type": "array", "description": "per vehicle: is poses[i] a truth pose at this step",
                        "items": { "type": "boolean" } },
                    "landmarks_in_view": { "type": "array", "items": { "type": "array", "items": { "type": "integer", "minimum": 0 } } },
                }),
            ),
        ),
        "/step_end" => (
            "dmvslam.StepEnd",
            root(
                "dmvslam.StepEnd",
                "End-of-step marker with the record count of each stream",
                json!({
                    "t": t(),
                    "inputs": int("records on /inputs"),
                    "adjacency": int("records on /adjacency"),
                    "maps": int("records on /maps"),
                    "estimates": int("records on /estimates"),
                    "metrics": int("records on /metrics"),
                    "truth": int("records on /truth"),
                }),
            ),
        ),
        "/run_end" => (
            "dmvslam.RunEnd",
            root(
                "dmvslam.RunEnd",
                "How the recorded run ended: every configured step, or early and why; rejected buffers",
                json!({
                    "steps": int("complete steps in the log"),
                    "complete": { "type": "boolean", "description": "every configured step was recorded" },
                    "reason": { "type": ["string", "null"], "description": "why the recording ended early" },
                    "rejected": { "type": "object", "description": "rejected buffers by reason",
                        "additionalProperties": { "type": "integer", "minimum": 0 } },
                }),
            ),
        ),
        _ => return None,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use serde_json::Value;

    /// Checks that `value` has exactly the properties `schema` declares, recursively, and that
    /// leaf types agree. Returns the first mismatch as a path.
    pub(crate) fn conforms(schema: &Value, value: &Value, path: &str) -> Result<(), String> {
        let ty = &schema["type"];
        let allows = |name: &str| ty == name || ty.as_array().is_some_and(|a| a.iter().any(|t| t == name));
        match value {
            Value::Object(map) => {
                if !allows("object") {
                    return Err(format!("{path}: object where schema says {ty}"));
                }
                if let Some(each) = schema.get("additionalProperties") {
                    // a map: any keys, every value of one schema
                    for (k, v) in map {
                        conforms(each, v, &format!("{path}.{k}"))?;
                    }
                    return Ok(());
                }
                let props = schema["properties"].as_object().ok_or(format!("{path}: no properties"))?;
                for k in map.keys() {
                    if !props.contains_key(k) {
                        return Err(format!("{path}.{k}: not in schema"));
                    }
                }
                for (k, s) in props {
                    let v = map.get(k).ok_or(format!("{path}.{k}: in schema, not written"))?;
                    conforms(s, v, &format!("{path}.{k}"))?;
                }
                Ok(())
            }
            Value::Array(items) => {
                if !allows("array") {
                    return Err(format!("{path}: array where schema says {ty}"));
                }
                for (i, v) in items.iter().enumerate() {
                    let s = match schema.get("prefixItems") {
                        Some(p) => &p[i],
                        None => &schema["items"],
                    };
                    conforms(s, v, &format!("{path}[{i}]"))?;
                }
                Ok(())
            }
            Value::Number(n) if n.is_u64() && (allows("integer") || allows("number")) => Ok(()),
            Value::Number(_) if allows("number") => Ok(()),
            Value::String(_) if allows("string") => Ok(()),
            Value::Bool(_) if allows("boolean") => Ok(()),
            Value::Null if allows("null") => Ok(()),
            other => Err(format!("{path}: {other} does not match {ty}")),
        }
    }

    #[test]
    fn every_schema_names_exactly_the_fields_serde_writes() {
        use crate::record::*;
        use dmv_agent::{Control, Measurement, Pose};
        let c = ComponentRecord { w: 0.5, mx: 1.0, my: 2.0, pxx: 1.0, pxy: 0.0, pyy: 1.0 };
        let header = |topology: Option<String>| RunHeader {
            format_version: FORMAT_VERSION,
            scenario_name: "s".into(),
            scenario_text: "x = 1".into(),
            seed: 1,
            consensus_steps: 1,
            topology_text: topology,
            mode: RunMode::MultiProcess,
            run_id: Some("00000000000000ab".into()),
            dmvslam_version: "0".into(),
            vehicles: 2,
            steps: 3,
            dt: 1.0,
            initial_scans: vec![vec![Measurement::new(5.0, 0.1)], vec![]],
            initial_poses: vec![Pose::new(1.0, 2.0, 0.5); 2],
            dataset: None,
        };
        let dataset = DatasetInfo {
            kind: "mrclam".into(),
            dir: "/data/mrclam".into(),
            scores_pose: false,
            notes: vec!["scored on the map alone".into()],
        };
        let samples: Vec<(&str, Value)> = vec![
            ("/header", serde_json::to_value(header(None)).unwrap()),
            ("/header", serde_json::to_value(header(Some("t".into()))).unwrap()),
            ("/header", serde_json::to_value(RunHeader { dataset: Some(dataset), ..header(None) }).unwrap()),
            ("/truth_map", serde_json::to_value(TruthMap { landmarks: vec![Point { x: 1.0, y: 2.0 }] }).unwrap()),
            (
                "/inputs",
                serde_json::to_value(StepInputs {
                    t: 1,
                    vehicles: vec![VehicleInputs {
                        id: 0,
                        control: Control::new(1.0, 0.1),
                        measurements: vec![Measurement::new(3.0, 0.2)],
                    }],
                })
                .unwrap(),
            ),
            (
                "/adjacency",
                serde_json::to_value(Adjacency {
                    t: 1,
                    edges: vec![(0, 1)],
                    weights: vec![ConsensusWeights { id: 0, own: 0.5, neighbours: vec![(1, 0.5)] }],
                })
                .unwrap(),
            ),
            (
                "/maps",
                serde_json::to_value(MapMessage {
                    t: 1,
                    round: 0,
                    vehicle: 1,
                    delta: 0.1,
                    components: vec![c],
                    viewpoint: Some(dmv_agent::Pose::new(1.0, 2.0, 0.5)),
                })
                .unwrap(),
            ),
            (
                "/estimates",
                serde_json::to_value(Estimate {
                    t: 1,
                    vehicle: 0,
                    pose: Pose::new(1.0, 2.0, 0.5),
                    ess: 3.0,
                    max_weight: 0.2,
                    resampled: true,
                    delta: 0.0,
                    components: vec![c],
                })
                .unwrap(),
            ),
            (
                "/metrics",
                serde_json::to_value(Metrics {
                    t: 1,
                    vehicle: 0,
                    position_error: 1.0,
                    ospa: 2.0,
                    local_ms: 3.0,
                    fusion_ms: 4.0,
                    bytes_sent: 24,
                })
                .unwrap(),
            ),
            (
                "/truth",
                serde_json::to_value(Truth {
                    t: 1,
                    poses: vec![Pose::new(0.0, 0.0, 0.0)],
                    has_pose: vec![true],
                    landmarks_in_view: vec![vec![0, 3]],
                })
                .unwrap(),
            ),
            (
                "/metrics",
                serde_json::to_value(Metrics {
                    t: 1,
                    vehicle: 0,
                    position_error: f64::NAN,
                    ospa: f64::NAN,
                    local_ms: 3.0,
                    fusion_ms: 4.0,
                    bytes_sent: 24,
                })
                .unwrap(),
            ),
            (
                "/run_end",
                serde_json::to_value(RunEnd {
                    steps: 2,
                    complete: false,
                    reason: Some("vehicle 1 died (step 2)".into()),
                    rejected: [("map.non_finite".to_string(), 3)].into(),
                })
                .unwrap(),
            ),
            (
                "/step_end",
                serde_json::to_value(StepEnd {
                    t: 1,
                    inputs: 1,
                    adjacency: 1,
                    maps: 2,
                    estimates: 2,
                    metrics: 2,
                    truth: 0,
                })
                .unwrap(),
            ),
        ];
        for topic in crate::writer::TOPICS {
            assert!(samples.iter().any(|(t, _)| *t == topic), "no sample for {topic}");
        }
        for (topic, value) in &samples {
            let (name, schema) = super::schema_for(topic).unwrap();
            assert_eq!(schema["title"], name);
            conforms(&schema, value, topic).unwrap();
        }
        // The checker itself rejects a missing and an extra field.
        let (_, maps) = super::schema_for("/maps").unwrap();
        let mut v = samples[5].1.clone();
        v.as_object_mut().unwrap().remove("delta");
        assert!(conforms(&maps, &v, "/maps").is_err());
        let mut v = samples[5].1.clone();
        v["extra"] = serde_json::json!(1);
        assert!(conforms(&maps, &v, "/maps").is_err());
        assert!(super::schema_for("/nope").is_none());
    }
}
