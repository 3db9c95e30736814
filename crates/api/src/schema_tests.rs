//! The shipped JSON Schemas against the serde types: a full sample of every type validates,
//! and each schema's object properties are exactly the fields the type writes (so a field
//! added on one side and not the other fails here).
use serde::Serialize;
use serde_json::Value;

use crate::sample::*;
use crate::status::*;
use crate::{MoteId, PoseSample};

fn validator(schema: &str) -> (Value, jsonschema::Validator) {
    let schema: Value = serde_json::from_str(schema).expect("schema is JSON");
    let validator = jsonschema::validator_for(&schema).expect("schema compiles");
    (schema, validator)
}

/// Resolves a `$ref` of the form `#/$defs/<name>`.
fn resolve<'a>(root: &'a Value, node: &'a Value) -> &'a Value {
    match node.get("$ref").and_then(Value::as_str) {
        Some(r) => {
            let name = r.strip_prefix("#/$defs/").expect("local ref");
            &root["$defs"][name]
        }
        None => node,
    }
}

/// Every object in `sample` has exactly the properties its schema node declares.
fn same_fields(root: &Value, schema: &Value, sample: &Value, path: &str) {
    let schema = resolve(root, schema);
    match sample {
        Value::Object(map) => {
            let node = schema
                .get("oneOf")
                .and_then(|alts| {
                    alts.as_array()?
                        .iter()
                        .find(|a| resolve(root, a).get("properties").is_some())
                })
                .unwrap_or(schema);
            let node = resolve(root, node);
            let props = node["properties"]
                .as_object()
                .unwrap_or_else(|| panic!("{path}: no properties in {node}"));
            let mut want: Vec<_> = props.keys().cloned().collect();
            let mut got: Vec<_> = map.keys().cloned().collect();
            want.sort();
            got.sort();
            assert_eq!(
                got, want,
                "{path}: the type's fields and the schema's properties"
            );
            for (k, v) in map {
                same_fields(root, &props[k], v, &format!("{path}.{k}"));
            }
        }
        Value::Array(items) => {
            for (i, v) in items.iter().enumerate() {
                let item = schema.get("items").or_else(|| {
                    schema
                        .get("oneOf")?
                        .as_array()?
                        .iter()
                        .find_map(|a| a.get("items"))
                });
                if let Some(item) = item
                    && item.is_object()
                {
                    same_fields(root, item, v, &format!("{path}[{i}]"));
                }
            }
        }
        _ => {}
    }
}

fn check<T: Serialize + serde::de::DeserializeOwned + PartialEq + std::fmt::Debug>(
    schema: &str,
    sample: &T,
) {
    let (root, validator) = validator(schema);
    let json = serde_json::to_value(sample).unwrap();
    let errors: Vec<_> = validator
        .iter_errors(&json)
        .map(|e| e.to_string())
        .collect();
    assert!(errors.is_empty(), "{errors:?}\n{json:#}");
    same_fields(&root, &root, &json, "$");
    let back: T = serde_json::from_value(json).unwrap();
    assert_eq!(&back, sample);
}

const MOTE: MoteId = MoteId::Extended(0x0012_4b00_0000_0001);

fn time() -> SampleTime {
    SampleTime {
        host_unix_ns: 1_700_000_000_000_000_000,
        mote_ticks: 123_456_789,
        mote_s: 11.41,
    }
}

#[test]
fn pose_sample_matches_its_schema() {
    check(
        POSE_SCHEMA,
        &PoseSample {
            mote: MOTE,
            seq: 7,
            time: time(),
            position_m: [0.1, 0.2, 0.3],
            uncertainty: Uncertainty {
                std_m: [0.01, 0.01, 0.02],
                covariance_m2: Some([[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 4e-4]]),
            },
            method: Method::Ekf,
            tracker: "ekf".into(),
            quality: Quality {
                reprojection_rms_deg: Some(0.1),
                ray_distance_m: None,
                max_angle_age_s: 0.008,
                angle_ages_s: vec![[Some(0.0), Some(0.004)], [None, Some(0.008)]],
                class: Some(crate::QualityClass::Good),
            },
            lighthouses: vec![0, 1],
            gateway: "gw0".into(),
            clock: Some(PoseClock {
                rate_hz: 10.82e6,
                std_ppm: Some(3.0),
            }),
        },
    );
}

#[test]
fn angles_sample_matches_its_schema() {
    check(
        ANGLES_SCHEMA,
        &AnglesSample {
            mote: MoteId::Short(0xbeef),
            seq: 3,
            time: time(),
            lighthouse: 1,
            axis: AxisName::Elevation,
            angle_rad: 0.2,
            sweep_ticks: 40_000,
            gateway: "gw0".into(),
        },
    );
}

#[test]
fn mote_status_sample_matches_its_schema() {
    check(
        MOTE_STATUS_SCHEMA,
        &MoteStatusSample {
            mote: MOTE,
            gateway: "gw0".into(),
            state: MoteStateName::Tracking,
            recent_s: 1.0,
            host_unix_ns: 1,
            last_heard_age_s: 0.1,
            last_fix_age_s: Some(0.1),
            last_fix_seq: Some(9),
            last_position_m: Some([0.0, 1.0, 2.0]),
            mote_s: Some(4.0),
            tracker: "ekf".into(),
            counters: MoteCountersSample {
                reports: 10,
                rejected: 1,
                refused_stale: 0,
                restarts: 0,
                fixes: 4,
                measurements: 9,
            },
            clock: MoteClockSample {
                mode: ClockModeName::Estimate,
                nominal_hz: 10.82e6,
                rate_hz: 10.82e6,
                std_ppm: Some(2.0),
                ppm_from_nominal: 0.0,
                locked: true,
                lock_std_ppm: 20.0,
                events: Some(ClockEventsSample {
                    accepted: 5,
                    anchored: 1,
                    rejected: 0,
                }),
            },
            adaptation: Some(crate::sample::AdaptationSample {
                angle_std_deg: vec![[0.05, 0.04], [0.3, 0.6]],
                motion_models: Some([0.8, 0.2]),
                steady_process_scale: Some(0.2),
            }),
        },
    );
}

fn station_pose(world_frame: bool) -> StationPoseSample {
    let transform = FrameTransformSample {
        rotation: [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
        translation_m: [0.1, 0.2, 0.3],
    };
    StationPoseSample {
        lighthouse: 1,
        name: "B".into(),
        position_m: [0.5, -0.25, 2.0],
        orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        rotation_lighthouse_to_world: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        frame: Some("user frame".into()),
        world_frame: world_frame.then(|| WorldFrameSample {
            method: FrameMethodName::ThreePoints,
            points_m: Some(FramePointsSample {
                origin: [0.0, 0.0, 0.0],
                on_x: [1.0, 0.0, 0.0],
                in_xy: [0.0, 1.0, 0.0],
            }),
            note: None,
            transform,
            from_original: transform,
            applied_utc: "2026-12-17T11:00:00Z".into(),
        }),
    }
}

#[test]
fn station_pose_sample_matches_its_schema() {
    check(STATION_POSE_SCHEMA, &station_pose(true));
    check(STATION_POSE_SCHEMA, &station_pose(false));
    for method in [
        FrameMethodName::ThreePoints,
        FrameMethodName::Measured,
        FrameMethodName::Transform,
    ] {
        let mut sample = station_pose(true);
        if let Some(w) = sample.world_frame.as_mut() {
            w.method = method;
            w.points_m = None;
            w.note = Some("from mocap.toml".into());
        }
        check(STATION_POSE_SCHEMA, &sample);
    }
}

/// The info schema embeds the station-pose schema (no cross-file `$ref`: validators would
/// have to fetch it): the copy and its definitions are the station-pose schema's own.
#[test]
fn the_info_schema_embeds_the_station_pose_schema_unchanged() {
    let info: Value = serde_json::from_str(STATION_INFO_SCHEMA).unwrap();
    let pose: Value = serde_json::from_str(STATION_POSE_SCHEMA).unwrap();
    let copy = &info["$defs"]["station_pose"];
    for k in ["type", "additionalProperties", "required", "properties"] {
        assert_eq!(copy[k], pose[k], "{k}");
    }
    let defs = pose["$defs"].as_object().unwrap();
    assert!(!defs.is_empty());
    for (name, def) in defs {
        assert_eq!(&info["$defs"][name], def, "{name}");
    }
}

#[test]
fn station_info_sample_matches_its_schema() {
    let calibration = RotorCalibrationSample {
        phase: Some(0.01),
        tilt: Some(-0.002),
        curve: None,
        gibphase: Some(1.0),
        gibmag: Some(0.003),
    };
    check(
        STATION_INFO_SCHEMA,
        &StationInfoSample {
            lighthouse: 0,
            id: "0a1b2c3d".into(),
            fw_version: 436,
            protocol_version: 6,
            mode: 1,
            hw_version: 9,
            accel_dir: [0, 0, 127],
            sys_faults: 0,
            sys_unlock_count: 3,
            fcal: [calibration, calibration],
            mote: MOTE,
            gateway: "gw0".into(),
            host_unix_ns: 5,
            pose: Some(station_pose(true)),
        },
    );
    let mut without = serde_json::from_value::<StationInfoSample>(info_json(None)).unwrap();
    assert_eq!(without.pose, None);
    check(STATION_INFO_SCHEMA, &without);
    without.pose = Some(station_pose(false));
    check(STATION_INFO_SCHEMA, &without);
}

/// A station-info sample as JSON with `pose` set to `pose` (`None`: the key left out, as
/// publishers before the field wrote it).
fn info_json(pose: Option<Value>) -> Value {
    let rotor = serde_json::json!({"phase": 0.0, "tilt": 0.0, "curve": 0.0, "gibphase": 0.0, "gibmag": 0.0});
    let mut v = serde_json::json!({
        "lighthouse": 0, "id": "0a1b2c3d", "fw_version": 436, "protocol_version": 6,
        "mode": 1, "hw_version": 9, "accel_dir": [0, 0, 127], "sys_faults": 0,
        "sys_unlock_count": 3, "fcal": [rotor, rotor], "mote": "00124b0000000001",
        "gateway": "gw0", "host_unix_ns": 5
    });
    if let Some(p) = pose {
        v["pose"] = p;
    }
    v
}

#[test]
fn station_info_without_a_pose_parses_and_a_null_pose_validates() {
    let (_, validator) = validator(STATION_INFO_SCHEMA);
    let null = info_json(Some(Value::Null));
    assert!(validator.is_valid(&null));
    // the schema wants the key (this daemon always writes it), serde does not
    assert!(!validator.is_valid(&info_json(None)));
    let bad = info_json(Some(serde_json::json!({"lighthouse": 0})));
    assert!(!validator.is_valid(&bad));
}

fn gateway() -> GatewayStats {
    GatewayStats {
        name: "gw0".into(),
        path: "/dev/ttyUSB0".into(),
        connected: true,
        bytes_read: 1000,
        opens: 1,
        failures: 0,
        frames: 40,
        crc_errors: 1,
        framing_errors: 0,
        radio_errors: 2,
        reports: 39,
        forwarded: 38,
        forward_dropped: 0,
        forward_buffered: 2,
    }
}

#[test]
fn gateway_status_matches_its_schema() {
    check(GATEWAY_STATUS_SCHEMA, &gateway());
}

#[test]
fn daemon_status_matches_its_schema() {
    check(
        DAEMON_STATUS_SCHEMA,
        &StatsSnapshot {
            uptime_s: 12.5,
            tracker: "ekf".into(),
            motes: 3,
            mote_table_bytes: 3000,
            pipeline: PipelineCounters {
                fixes: 10,
                forwarded_batches: 3,
                forwarded_frames: 30,
                forwarded_lost: 1,
                forwarded_malformed: 1,
                ..PipelineCounters::default()
            },
            published: 40,
            publish_errors: 0,
            queries: 1,
            gateways: vec![gateway()],
            sources_done: false,
            liveliness_tokens: 3,
            liveliness_refused: 0,
            shutdown_dropped_bytes: 0,
            ros2: Some(crate::Ros2Stats {
                published: 7,
                publish_errors: 0,
                publisher_tokens: 3,
                tokens_refused: 1,
            }),
            role: "tracker".into(),
            zenoh_connected: true,
            unconnected_dropped: 4,
        },
    );
}

#[test]
fn older_status_samples_without_later_counters_still_parse() {
    let old = r#"{"uptime_s": 1.0, "motes": 0, "mote_table_bytes": 0,
        "pipeline": {"bytes": 5}, "published": 0, "publish_errors": 0, "queries": 0,
        "gateways": [{"name": "g", "path": "p", "connected": false, "bytes_read": 0,
        "opens": 0, "failures": 1}], "sources_done": false}"#;
    let s: StatsSnapshot = serde_json::from_str(old).unwrap();
    assert_eq!(s.pipeline.bytes, 5);
    assert_eq!(s.gateways[0].failures, 1);
    let (_, validator) = validator(DAEMON_STATUS_SCHEMA);
    assert!(validator.is_valid(&serde_json::from_str::<Value>(old).unwrap()));
}

#[test]
fn names_are_what_serde_writes() {
    use crate::sample::{ClockModeName, MoteStateName};
    for state in [
        MoteStateName::Tracking,
        MoteStateName::Coasting,
        MoteStateName::Lost,
        MoteStateName::Expired,
        MoteStateName::Evicted,
    ] {
        assert_eq!(serde_json::to_value(state).unwrap(), state.as_str());
    }
    for mode in [ClockModeName::Estimate, ClockModeName::Fixed] {
        assert_eq!(serde_json::to_value(mode).unwrap(), mode.as_str());
    }
    for method in [Method::Dlt, Method::Ekf] {
        assert_eq!(serde_json::to_value(method).unwrap(), method.as_str());
    }
}
