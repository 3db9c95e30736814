//! Tests of the configuration file: parsing, defaults, and the range check of every number.
use super::*;

#[test]
fn empty_config_runs_the_simulator() {
    let config = Config::from_toml_str("").unwrap();
    assert_eq!(config.effective_source(), SourceKind::Simulator);
    assert_eq!(config, Config::default());
}

#[test]
fn congestion_blocks_for_replays_by_default_and_as_configured() {
    let auto = Config::from_toml_str("").unwrap().zenoh.congestion;
    assert_eq!(auto, Congestion::Auto);
    assert!(auto.blocks(SourceKind::Replay));
    for live in [SourceKind::Serial, SourceKind::Simulator] {
        assert!(!auto.blocks(live));
    }
    let block = Config::from_toml_str("[zenoh]\ncongestion = \"block\"\n").unwrap();
    assert!(block.zenoh.congestion.blocks(SourceKind::Serial));
    let drop = Config::from_toml_str("[zenoh]\ncongestion = \"drop\"\n").unwrap();
    assert!(!drop.zenoh.congestion.blocks(SourceKind::Replay));
    let err = Config::from_toml_str("[zenoh]\ncongestion = \"wait\"\n").unwrap_err();
    assert!(err.to_string().contains("wait"), "{err}");
}

#[test]
fn typo_in_a_key_names_the_key() {
    let err = Config::from_toml_str("[motes]\nmax_mote = 3\n").unwrap_err();
    let text = err.to_string();
    assert!(text.contains("max_mote"), "{text}");
}

#[test]
fn serial_needs_poses() {
    let err = Config::from_toml_str("[[gateway]]\npath = \"/dev/ttyUSB0\"\n").unwrap_err();
    assert!(err.to_string().contains("poses"), "{err}");
    let ok = Config::from_toml_str(
        "poses = \"p.json\"\n[[gateway]]\npath = \"/dev/ttyUSB0\"\nbaud = 230400\n",
    )
    .unwrap();
    assert_eq!(ok.effective_source(), SourceKind::Serial);
    assert_eq!(ok.gateways[0].baud, 230_400);
    assert_eq!(ok.gateway_name(0), "gw0");
}

#[test]
fn bad_legacy_id_is_refused() {
    let err = Config::from_toml_str(
        "poses = \"p.json\"\n[[gateway]]\npath = \"/dev/x\"\nlegacy_mote_id = \"xyz\"\n",
    )
    .unwrap_err();
    assert!(err.to_string().contains("legacy_mote_id"), "{err}");
}

#[test]
fn the_shipped_config_file_parses() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/lighthoused.toml");
    let config = Config::load(path).unwrap();
    assert_eq!(config.effective_source(), SourceKind::Simulator);
    // Its [tracking.ekf] lists the defaults, as it says.
    assert_eq!(config.tracking.ekf, lighthouse_track::EkfConfig::default());
    assert_eq!(config.tracking, TrackingConfig::default());
}

#[test]
fn roles_check_their_inputs() {
    let fwd = Config::from_toml_str(
        "role = \"forwarder\"\n[[gateway]]\nname = \"gw1\"\npath = \"/dev/ttyUSB0\"\n",
    )
    .unwrap();
    assert_eq!(fwd.role, Role::Forwarder);
    let err = Config::from_toml_str("role = \"tracker\"\nposes = \"p.json\"\n").unwrap_err();
    assert!(err.to_string().contains("tracker.forwarders"), "{err}");
    let err = Config::from_toml_str(
        "role = \"tracker\"\nposes = \"p.json\"\n[tracker]\nforwarders = [\"a/b\"]\n",
    )
    .unwrap_err();
    assert!(err.to_string().contains("key chunk"), "{err}");
    let err = Config::from_toml_str("[tracker]\nforwarders = [\"gw1\"]\n").unwrap_err();
    assert!(err.to_string().contains("only read"), "{err}");
    let ok = Config::from_toml_str(
        "role = \"tracker\"\nposes = \"p.json\"\n[tracker]\nforwarders = [\"gw1\", \"gw2\"]\n",
    )
    .unwrap();
    assert_eq!(ok.tracker.forwarders, ["gw1", "gw2"]);
    let err = Config::from_toml_str("[zenoh]\ntls_cert = \"c.pem\"\n").unwrap_err();
    assert!(err.to_string().contains("tls_key"), "{err}");
}

#[test]
fn replay_needs_exactly_one_recording() {
    let err = Config::from_toml_str("source = \"replay\"\nposes = \"p.json\"\n").unwrap_err();
    assert!(err.to_string().contains("replay"), "{err}");
    let ok =
        Config::from_toml_str("poses = \"p.json\"\n[replay]\nangle_log = \"a.csv\"\nspeed = 0\n")
            .unwrap();
    assert_eq!(ok.effective_source(), SourceKind::Replay);
}

/// Every numeric key of the config, by section, and whether it is an integer.
const NUMERIC_KEYS: &[(&str, &str, bool)] = &[
    ("simulator", "seed", true),
    ("simulator", "speed", false),
    ("simulator", "chunk_ms", true),
    ("simulator", "duration_s", false),
    ("replay", "speed", false),
    ("replay", "tick_hz", false),
    ("tracking", "tick_hz", false),
    ("tracking", "max_angle_age_ms", false),
    ("motes", "max_motes", true),
    ("motes", "idle_expiry_s", false),
    ("motes", "admission_reports", true),
    ("motes", "admission_rate_per_s", false),
    ("motes", "admission_burst", true),
    ("motes", "candidate_slots", true),
    ("validation", "min_angle_deg", false),
    ("validation", "max_angle_deg", false),
    ("validation", "restart_backstep_ms", false),
    ("validation", "jump_confirm_ms", false),
    ("validation", "timeline_confirm_reports", true),
    ("validation", "dedupe_window_ms", false),
    ("calibration", "quorum", true),
    ("calibration", "vote_window_s", false),
    ("log", "summary_interval_s", false),
    ("log", "status_interval_s", false),
    ("log", "shutdown_drain_s", false),
    ("gateway", "baud", true),
    ("zenoh", "liveliness_max_keys", true),
    ("gateway", "retry_initial_ms", true),
    ("gateway", "retry_max_ms", true),
    ("ros2", "domain_id", true),
    ("forwarder", "batch_max_frames", true),
    ("forwarder", "batch_max_delay_ms", true),
    ("forwarder", "buffer_frames", true),
    ("zenoh", "connect_retry_initial_ms", true),
    ("zenoh", "connect_retry_max_ms", true),
];

/// Values that break naive code: infinities, NaN, zero, negative, tiny, huge.
fn float_value() -> impl proptest::strategy::Strategy<Value = String> {
    use proptest::prelude::*;
    prop_oneof![
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("nan".to_string()),
        Just("0.0".to_string()),
        Just("-0.0".to_string()),
        Just("1e-12".to_string()),
        Just("1e300".to_string()),
        Just("-1.0".to_string()),
        (-1e7f64..1e7).prop_map(|v| format!("{v:e}")),
        (0.0f64..10.0).prop_map(|v| format!("{v:e}")),
    ]
}

fn int_value() -> impl proptest::strategy::Strategy<Value = String> {
    use proptest::prelude::*;
    prop_oneof![
        Just("0".to_string()),
        Just("-1".to_string()),
        Just("9223372036854775807".to_string()),
        Just("4294967296".to_string()),
        (0i64..100_000).prop_map(|v| v.to_string()),
        (0i64..10).prop_map(|v| v.to_string()),
    ]
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(400))]
    /// Any value of any numeric key (alone or two at once) is either refused with an error
    /// naming a key, or accepted and then usable: the engine's periods, the pipeline and a
    /// few frames through it never panic.
    #[test]
    fn no_numeric_value_panics(
        picks in proptest::collection::vec(
            (0..NUMERIC_KEYS.len(), float_value(), int_value()),
            1..3,
        ),
    ) {
        let mut sections: std::collections::BTreeMap<&str, Vec<String>> = Default::default();
        for (k, float, int) in &picks {
            let (section, key, integer) = NUMERIC_KEYS[*k];
            let value = if integer { int } else { float };
            sections.entry(section).or_default().push(format!("{key} = {value}"));
        }
        let mut text = String::from("poses = \"p.json\"\n");
        for (section, lines) in &sections {
            if *section == "gateway" {
                text.push_str("[[gateway]]\npath = \"/dev/null\"\n");
            } else {
                text.push_str(&format!("[{section}]\n"));
            }
            for line in lines {
                text.push_str(line);
                text.push('\n');
            }
        }
        match Config::from_toml_str(&text) {
            Err(ConfigError::Value { key, .. }) => {
                proptest::prop_assert!(NUMERIC_KEYS.iter().any(|(s, k, _)| key == format!("{s}.{k}"))
                    || key.starts_with("validation.") || key.starts_with("gateway."),
                    "{key} for {text}");
            }
            Err(_) => {} // a TOML type error (e.g. an integer out of range) names the key
            Ok(config) => {
                let settings = crate::Settings::resolve(config.clone())
                    .expect("a validated config resolves");
                let mut p = crate::Pipeline::new(&settings.pipeline, crate::pipeline::tests::poses())
                    .expect("a validated config builds a pipeline");
                p.add_gateway("gw0", crate::MoteId::Extended(1), false);
                let mut sink = NullSink;
                for r in 0..4u32 {
                    let frame = crate::pipeline::tests::round(
                        7,
                        r as u8,
                        r * 4 * crate::pipeline::tests::SLOT_TICKS,
                        crate::pipeline::tests::POINT_1,
                    );
                    p.push(0, &frame, u64::from(r) * 33_000_000, &mut sink);
                }
                p.expire(u64::MAX / 2, &mut sink);
            }
        }
    }
}

struct NullSink;
impl crate::Sink for NullSink {
    fn pose(&mut self, _: &crate::PoseEvent<'_>) {}
}

#[test]
fn an_infinite_or_tiny_status_interval_is_refused_naming_the_key() {
    for v in ["inf", "1e-12", "nan", "0.0"] {
        let err = Config::from_toml_str(&format!("[log]\nstatus_interval_s = {v}\n"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("log.status_interval_s"), "{v}: {err}");
    }
}

#[test]
fn ros2_is_off_by_default_and_on_with_its_section() {
    assert_eq!(Config::default().ros2, None);
    let on = Config::from_toml_str("[ros2]\n").unwrap();
    assert_eq!(on.ros2, Some(Ros2Config::default()));
    let d = Ros2Config::default();
    assert_eq!(
        (d.domain_id, &*d.frame_id, &*d.topic_prefix, &*d.node_name),
        (0, "lighthouse_world", "lighthouse", "lighthoused")
    );
    let c = Config::from_toml_str(
        "[ros2]\ndomain_id = 42\nframe_id = \"map\"\ntopic_prefix = \"robot_1/lh\"\nnode_name = \"lh\"\n",
    )
    .unwrap();
    assert_eq!(
        c.ros2,
        Some(Ros2Config {
            domain_id: 42,
            frame_id: "map".into(),
            topic_prefix: "robot_1/lh".into(),
            node_name: "lh".into(),
        })
    );
    // --print-config writes it back (and nothing when off)
    let text = toml::to_string_pretty(&c).unwrap();
    assert_eq!(Config::from_toml_str(&text).unwrap(), c);
    assert!(
        !toml::to_string_pretty(&Config::default())
            .unwrap()
            .contains("ros2")
    );
}

#[test]
fn bad_ros2_values_are_refused_naming_the_key() {
    for (text, key) in [
        ("domain_id = 233", "ros2.domain_id"),
        ("frame_id = \"\"", "ros2.frame_id"),
        ("frame_id = \"a\\u0000b\"", "ros2.frame_id"),
        ("topic_prefix = \"7up\"", "ros2.topic_prefix"),
        ("topic_prefix = \"a//b\"", "ros2.topic_prefix"),
        ("topic_prefix = \"a-b\"", "ros2.topic_prefix"),
        ("node_name = \"a/b\"", "ros2.node_name"),
        ("node_name = \"x__y\"", "ros2.node_name"),
    ] {
        let err = Config::from_toml_str(&format!("[ros2]\n{text}\n")).unwrap_err();
        assert!(
            matches!(&err, ConfigError::Value { key: k, .. } if *k == key),
            "{text}: {err}"
        );
    }
    let err = Config::from_toml_str("[ros2]\ndomain = 1\n")
        .unwrap_err()
        .to_string();
    assert!(err.contains("domain"), "{err}");
    // Two token keys per mote with ROS 2 on: the token budget is halved.
    let text = "[zenoh]\nliveliness_max_keys = 40000\n";
    assert!(Config::from_toml_str(text).is_ok());
    let err = Config::from_toml_str(&format!("{text}[ros2]\n")).unwrap_err();
    assert!(
        matches!(&err, ConfigError::Value { key, .. } if *key == "zenoh.liveliness_max_keys"),
        "{err}"
    );
}
