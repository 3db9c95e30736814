//! Tests of `lighthouse status`: parsing, aggregation and rendering over built samples.
use super::aggregate::*;
use super::report::*;
use super::samples::*;
use super::*;
use serde_json::{Value, json};

const MOTE: &str = "00124b0000000001";
const S: u64 = 1_000_000_000;
const T0: u64 = 1_800_000_000 * S;

fn options() -> ReportOptions {
    ReportOptions {
        window_s: 2.0,
        stale_after_s: 1.0,
        nominal_hz: 10.82e6,
    }
}

/// A pose with the schema's fields; `covariance` adds an EKF covariance.
fn pose(seq: u64, host_ns: u64, ticks: u64, rate_hz: f64, covariance: bool) -> Value {
    json!({
        "mote": MOTE,
        "seq": seq,
        "time": { "host_unix_ns": host_ns, "mote_ticks": ticks, "mote_s": ticks as f64 / rate_hz },
        "position_m": [0.1, 0.6, 0.9],
        "uncertainty": {
            "std_m": [0.001, 0.002, 0.003],
            "covariance_m2": if covariance {
                json!([[1e-6, 0.0, 0.0], [0.0, 4e-6, 0.0], [0.0, 0.0, 9e-6]])
            } else { Value::Null },
        },
        "method": "ekf",
        "tracker": "ekf",
        "quality": { "reprojection_rms_deg": 0.01, "ray_distance_m": null,
                     "max_angle_age_s": 0.02, "angle_ages_s": [[0.01, 0.02], [0.0, 0.01]] },
        "lighthouses": [0, 1],
        "gateway": "gw0",
    })
}

fn daemon_status(uptime_s: f64, fixes: u64, refused_stale: u64) -> Value {
    json!({
        "uptime_s": uptime_s,
        "tracker": "ekf",
        "motes": 1,
        "mote_table_bytes": 988,
        "pipeline": { "bytes": 1000, "frames": 10, "crc_errors": 0, "fixes": fixes,
                      "refused_stale": refused_stale, "evictions": 0, "measurements": 40 },
        "published": fixes + 3,
        "publish_errors": 0,
        "queries": 1,
        "gateways": [{ "name": "gw0", "path": "/dev/ttyUSB0", "connected": true,
                       "bytes_read": 1000, "opens": 1, "failures": 0, "frames": 10,
                       "crc_errors": 0, "framing_errors": 0, "radio_errors": 0,
                       "reports": 40 }],
        "sources_done": false,
    })
}

/// A live put of `payload` on `key` received at `at`.
fn raw(key: &str, payload: impl Into<Vec<u8>>, at: u64) -> Event {
    Event {
        key: key.to_owned(),
        origin: Origin::Live,
        delete: false,
        payload: payload.into(),
        received_unix_ns: at,
    }
}

fn put(key: &str, v: &Value, at: u64) -> Event {
    raw(key, v.to_string(), at)
}

fn key(leaf: &str) -> String {
    format!("lighthouse/{leaf}")
}

#[test]
fn fix_rate_lost_age_and_clock_from_a_window_of_poses() {
    let rate = 10.82e6 * (1.0 + 250e-6);
    let mut agg = Aggregator::new("lighthouse", T0);
    agg.ingest(Event {
        origin: Origin::Liveliness,
        ..raw(&key(&format!("alive/{MOTE}")), Vec::new(), T0)
    });
    // 0.5 s of poses at 100 Hz, seq 10..=60 with 5 missing.
    let mut received = 0;
    for i in 0..=50u64 {
        if (20..25).contains(&i) {
            continue;
        }
        let host = T0 + i * S / 100;
        let ticks = 1_000_000 + (i as f64 * rate / 100.0) as u64;
        agg.ingest(put(
            &key(&format!("mote/{MOTE}/pose")),
            &pose(10 + i, host, ticks, rate, true),
            host,
        ));
        received += 1;
    }
    let now = T0 + 2 * S;
    let r = agg.report(now, &options());
    assert!(r.reachable);
    assert_eq!(r.motes.len(), 1);
    let m = &r.motes[0];
    assert_eq!(m.id, MOTE);
    assert!(m.alive);
    assert_eq!(m.fixes_in_window, received);
    assert!((m.fix_rate_hz - received as f64 / 2.0).abs() < 1e-9);
    assert_eq!(m.lost_in_window, 5);
    assert_eq!(m.seq, Some(60));
    // The latest pose was measured at 0.5 s: 1.5 s old at 2 s, past the 1 s stale limit.
    assert!((m.pose_age_s.unwrap() - 1.5).abs() < 1e-6);
    assert!(m.stale);
    assert_eq!(m.std_m, Some([0.001, 0.002, 0.003]));
    let clock = m.clock.as_ref().expect("a clock from the ticks");
    assert!((clock.ppm - 250.0).abs() < 1.0, "{clock:?}");
    assert_eq!(clock.source, "pose ticks per mote second");
    assert!(clock.std_ppm.is_none());
    // Fresh enough at 0.9 s.
    let r = agg.report(T0 + S * 14 / 10, &options());
    assert!(!r.motes[0].stale);
}

#[test]
fn a_pose_without_covariance_has_no_std_and_its_published_clock_wins() {
    let mut v = pose(0, T0, 100, 10.82e6, false);
    // The daemon's pose clock: the rate that converted the angles, its std in ppm.
    v["clock"] = json!({ "rate_hz": 10.83e6, "std_ppm": 3.5 });
    let mut agg = Aggregator::new("lighthouse", T0);
    agg.ingest(put(&key(&format!("mote/{MOTE}/pose")), &v, T0));
    let r = agg.report(T0 + S / 10, &options());
    let m = &r.motes[0];
    assert_eq!(m.std_m, None);
    assert!(!m.alive, "no liveliness token seen");
    let c = m.clock.as_ref().unwrap();
    assert_eq!(c.source, "pose");
    assert_eq!(c.std_ppm, Some(3.5));
    assert_eq!(c.locked, None);
    assert!((c.ppm - (10.83 / 10.82 - 1.0) * 1e6).abs() < 1e-6);
    assert!(render_table(&r).contains("10.8300 MHz +924 ppm +-3.5  "));
}

/// A mote status as the daemon publishes it (schema mote-status.schema.json).
fn mote_status(state: &str, host_ns: u64, rate_hz: f64, std_ppm: Option<f64>) -> Value {
    let fixed = std_ppm.is_none();
    json!({
        "mote": MOTE, "gateway": "gw0", "state": state, "recent_s": 1.0,
        "host_unix_ns": host_ns, "last_heard_age_s": 0.01, "last_fix_age_s": 0.02,
        "last_fix_seq": 41, "last_position_m": [0.1, 0.6, 0.9], "mote_s": 12.5,
        "tracker": "ekf",
        "counters": { "reports": 5000, "rejected": 3, "refused_stale": 1, "restarts": 2,
                      "fixes": 42, "measurements": 4997 },
        "clock": {
            "mode": if fixed { "fixed" } else { "estimate" }, "nominal_hz": 10.82e6,
            "rate_hz": rate_hz, "std_ppm": std_ppm,
            "ppm_from_nominal": (rate_hz / 10.82e6 - 1.0) * 1e6,
            "locked": std_ppm.is_some_and(|s| s <= 20.0), "lock_std_ppm": 20.0,
            "events": if fixed { Value::Null }
                      else { json!({ "accepted": 4000, "anchored": 3, "rejected": 7 }) },
        },
    })
}

#[test]
fn the_mote_status_gives_state_rate_ppm_and_std_over_the_pose_clock() {
    let mut agg = Aggregator::new("lighthouse", T0);
    let mut p = pose(3, T0, 100, 10.82e6, true);
    p["clock"] = json!({ "rate_hz": 10.80e6, "std_ppm": 9.0 });
    agg.ingest(put(&key(&format!("mote/{MOTE}/pose")), &p, T0));
    let k = key(&format!("mote/{MOTE}/status"));
    let rate = 10.82e6 * (1.0 - 640e-6);
    agg.ingest(put(&k, &mote_status("coasting", T0, rate, Some(25.0)), T0));
    agg.ingest(put(
        &k,
        &mote_status("tracking", T0 + S / 5, rate, Some(1.7)),
        T0 + S / 5,
    ));
    // An older status arriving late does not replace the newer one.
    agg.ingest(put(
        &k,
        &mote_status("lost", T0 + S / 10, 1e7, None),
        T0 + S / 4,
    ));
    let r = agg.report(T0 + S / 2, &options());
    let m = &r.motes[0];
    assert_eq!(m.state.as_deref(), Some("tracking"));
    assert!((m.status_age_s.unwrap() - 0.3).abs() < 1e-9);
    assert_eq!(m.restarts, Some(2));
    let c = m.clock.as_ref().unwrap();
    assert_eq!(c.source, "mote status");
    assert_eq!(c.rate_hz, rate);
    assert!((c.ppm + 640.0).abs() < 1e-6, "{c:?}");
    assert_eq!(c.std_ppm, Some(1.7));
    assert_eq!(c.mode.as_deref(), Some("estimate"));
    assert_eq!(c.locked, Some(true));
    let table = render_table(&r);
    assert!(table.contains("tracking"), "{table}");
    assert!(
        table.contains("10.8131 MHz -640 ppm +-1.7 locked"),
        "{table}"
    );
    // The JSON report carries the same.
    let v: Value = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
    assert_eq!(v["motes"][0]["clock"]["std_ppm"], 1.7);
    assert_eq!(v["motes"][0]["state"], "tracking");
    // A fixed rate: no std, shown as fixed; a status alone lists the mote (no pose yet).
    let mut agg = Aggregator::new("lighthouse", T0);
    agg.ingest(put(&k, &mote_status("coasting", T0, 10.82e6, None), T0));
    let r = agg.report(T0, &options());
    let m = &r.motes[0];
    assert_eq!(m.id, MOTE);
    assert_eq!(m.position_m, None);
    assert_eq!(m.tracker.as_deref(), Some("ekf"));
    let c = m.clock.as_ref().unwrap();
    assert_eq!((c.std_ppm, c.locked), (None, Some(false)));
    let table = render_table(&r);
    assert!(table.contains("10.8200 MHz +0 ppm fixed"), "{table}");
    assert!(table.contains("coasting"), "{table}");
}

#[test]
fn a_malformed_mote_status_is_counted() {
    let mut agg = Aggregator::new("lighthouse", T0);
    let k = key(&format!("mote/{MOTE}/status"));
    let mut no_rate = mote_status("tracking", T0, 10.82e6, Some(1.0));
    no_rate["clock"]["rate_hz"] = Value::Null;
    let mut other_mote = mote_status("tracking", T0, 10.82e6, Some(1.0));
    other_mote["mote"] = json!("0002");
    let mut no_state = mote_status("tracking", T0, 10.82e6, Some(1.0));
    no_state.as_object_mut().unwrap().remove("state");
    for v in [no_rate, other_mote, no_state] {
        agg.ingest(put(&k, &v, T0));
    }
    let r = agg.report(T0, &options());
    assert_eq!(r.malformed.count, 3, "{:?}", r.malformed);
    assert!(r.motes.is_empty());
}

#[test]
fn query_replies_give_the_latest_pose_but_no_rate() {
    let mut agg = Aggregator::new("lighthouse", T0);
    let k = key(&format!("mote/{MOTE}/pose"));
    agg.ingest(Event {
        origin: Origin::Query,
        ..put(&k, &pose(7, T0 - S / 2, 5, 10.82e6, true), T0)
    });
    // An older live pose (reordered) does not replace the newer latest.
    agg.ingest(put(&k, &pose(6, T0 - S, 4, 10.82e6, true), T0));
    let r = agg.report(T0 + S, &options());
    let m = &r.motes[0];
    assert_eq!(m.seq, Some(7));
    assert_eq!(m.fixes_in_window, 1);
    assert!((m.pose_age_s.unwrap() - 1.5).abs() < 1e-9);
}

#[test]
fn liveliness_delete_marks_a_mote_not_alive() {
    let mut agg = Aggregator::new("lighthouse", T0);
    let k = key("alive/0007");
    let alive = Event {
        origin: Origin::Liveliness,
        ..raw(&k, Vec::new(), T0)
    };
    agg.ingest(alive.clone());
    assert!(agg.report(T0, &options()).motes[0].alive);
    agg.ingest(Event {
        delete: true,
        ..alive
    });
    let r = agg.report(T0, &options());
    assert!(!r.motes[0].alive);
    assert!(r.motes[0].stale, "no pose at all is stale");
    assert_eq!(r.motes[0].pose_age_s, None);
}

#[test]
fn attack_counters_are_trouble_and_normal_ones_are_not() {
    for name in [
        "candidates_discarded",
        "admissions_throttled",
        "station_info_invalid",
        "station_info_conflicts",
        "security_bad_mic",
        "security_replayed",
        "security_unsecured_refused",
        "timeline_rewinds",
        "liveliness_refused",
        "shutdown_dropped_bytes",
    ] {
        assert!(is_trouble(name), "{name}");
    }
    // a second gateway's copies and motes joining are normal
    for name in [
        "duplicate_frames",
        "candidate_reports",
        "station_info_pending",
        "fixes",
    ] {
        assert!(!is_trouble(name), "{name}");
    }
}

#[test]
fn daemon_rates_trouble_and_gateways_from_status_samples() {
    let mut agg = Aggregator::new("lighthouse", T0);
    let k = key("daemon/lab1/status");
    agg.ingest(put(&k, &daemon_status(10.0, 1000, 0), T0));
    agg.ingest(put(&k, &daemon_status(11.0, 1350, 4), T0 + S));
    let g = key("gateway/gw0/status");
    let gw = |bytes: u64, connected: bool| {
        json!({ "name": "gw0", "path": "/dev/ttyUSB0", "connected": connected,
                "bytes_read": bytes, "opens": 1, "failures": 1, "frames": bytes / 100,
                "crc_errors": 2, "framing_errors": 1, "radio_errors": 4, "reports": 7 })
    };
    agg.ingest(put(&g, &gw(1000, true), T0));
    agg.ingest(put(&g, &gw(12_520, false), T0 + S / 2));
    let r = agg.report(T0 + S, &options());
    assert_eq!(r.daemons.len(), 1);
    let d = &r.daemons[0];
    assert_eq!(d.id, "lab1");
    assert!((d.fixes_per_s.unwrap() - 350.0).abs() < 1e-9);
    assert_eq!(d.fixes, Some(1350));
    assert_eq!(d.published, Some(1353));
    assert_eq!(
        d.trouble.iter().collect::<Vec<_>>(),
        vec![(&"refused_stale".to_string(), &4)]
    );
    assert_eq!(r.gateways.len(), 1);
    let gw = &r.gateways[0];
    assert_eq!(gw.state, "reconnecting");
    assert_eq!(gw.from, "gateway status");
    assert!((gw.bytes_per_s.unwrap() - 23_040.0).abs() < 1e-6);
    let table = render_table(&r);
    assert!(table.contains("daemon lab1: up 11.0s"), "{table}");
    assert_eq!(d.tracker.as_deref(), Some("ekf"));
    assert!(table.contains(", tracker ekf,"), "{table}");
    assert!(table.contains("350.0 fixes/s"), "{table}");
    assert!(table.contains("trouble: refused_stale 4"), "{table}");
    assert!(
        table.contains("gateway gw0 (/dev/ttyUSB0): reconnecting"),
        "{table}"
    );
    // The daemon's per-gateway decode counters: frames, and every `*error*` summed.
    assert!(table.contains(", 125 frames, 7 errors,"), "{table}");
    // A new window forgets the first samples: no rate from one sample.
    agg.begin_window(T0 + S);
    agg.ingest(put(&k, &daemon_status(12.0, 1700, 4), T0 + 2 * S));
    assert_eq!(
        agg.report(T0 + 2 * S, &options()).daemons[0].fixes_per_s,
        None
    );
}

#[test]
fn gateways_fall_back_to_the_daemon_status_entries() {
    let mut agg = Aggregator::new("lighthouse", T0);
    agg.ingest(put(&key("daemon/x/status"), &daemon_status(1.0, 0, 0), T0));
    let r = agg.report(T0, &options());
    assert_eq!(r.gateways.len(), 1);
    assert_eq!(r.gateways[0].name, "gw0");
    assert_eq!(r.gateways[0].state, "open");
    assert_eq!(r.gateways[0].from, "daemon status");
    assert!(r.daemons[0].trouble.is_empty());
    assert!(render_table(&r).contains("trouble: none"));
}

#[test]
fn malformed_samples_are_counted_never_fatal() {
    let mut agg = Aggregator::new("lighthouse", T0);
    let bad: Vec<(String, Vec<u8>)> = vec![
        (key(&format!("mote/{MOTE}/pose")), b"{not json".to_vec()),
        (key(&format!("mote/{MOTE}/pose")), vec![0xff, 0xfe, 0x00]),
        (key(&format!("mote/{MOTE}/pose")), b"[1,2,3]".to_vec()),
        (
            key(&format!("mote/{MOTE}/pose")),
            json!({"seq": 1, "time": {"host_unix_ns": 5}, "position_m": [1.0, "x", 2.0]})
                .to_string()
                .into_bytes(),
        ),
        (
            key("mote/0002/pose"),
            pose(1, T0, 1, 1.0, false).to_string().into_bytes(),
        ),
        (key("daemon/d/status"), b"{\"motes\": 3}".to_vec()),
        (
            key("gateway/g/status"),
            b"{\"connected\": \"yes\"}".to_vec(),
        ),
        (key("base/0/info"), b"42".to_vec()),
    ];
    let n = bad.len() as u64;
    for (k, payload) in bad {
        agg.ingest(raw(&k, payload, T0));
    }
    // Not ours: ignored, not malformed.
    agg.ingest(raw("lighthouse/mote/x/angles", b"garbage".to_vec(), T0));
    agg.ingest(put(
        &key(&format!("mote/{MOTE}/pose")),
        &pose(3, T0, 9, 10.82e6, false),
        T0,
    ));
    let r = agg.report(T0, &options());
    assert_eq!(r.malformed.count, n);
    assert_eq!(r.malformed.examples.len(), MALFORMED_EXAMPLES);
    assert!(
        r.malformed.examples[0].contains("not JSON"),
        "{:?}",
        r.malformed
    );
    assert!(r.reachable);
    // The mote whose id did not match its key's is not listed; the good pose is.
    let ids: Vec<&str> = r.motes.iter().map(|m| m.id.as_str()).collect();
    assert_eq!(ids, vec![MOTE]);
    assert!(r.daemons.is_empty() && r.gateways.is_empty() && r.bases.is_empty());
    assert!(render_table(&r).contains(&format!("{n} malformed samples")));
}

#[test]
fn nothing_received_is_unreachable() {
    let agg = Aggregator::new("lighthouse", T0);
    let r = agg.report(T0 + 2 * S, &options());
    assert!(!r.reachable);
    assert!(render_table(&r).starts_with("no lighthoused reachable"));
    let m = unreachable_message("lighthouse", 2.0, &[]);
    assert!(m.starts_with("no lighthoused reachable: "), "{m}");
    assert!(m.contains("--connect"), "{m}");
    let m = unreachable_message("lighthouse", 2.0, &["tcp/10.0.0.1:7447".into()]);
    assert!(m.contains("tcp/10.0.0.1:7447"), "{m}");
}

#[test]
fn base_info_is_shown_as_published_and_the_json_report_parses() {
    let mut agg = Aggregator::new("lighthouse", T0);
    // The daemon's station-info fields (schema station-info.schema.json).
    agg.ingest(put(
        &key("base/1/info"),
        &json!({ "lighthouse": 1, "id": "1234abcd", "fw_version": 563, "protocol_version": 6,
                 "mode": 1, "hw_version": 9, "accel_dir": [0, 127, 0], "sys_faults": 0,
                 "sys_unlock_count": 3, "fcal": [], "mote": MOTE, "gateway": "gw0",
                 "host_unix_ns": T0 - 4 * S }),
        T0,
    ));
    // Something else entirely: shown field by field.
    agg.ingest(put(&key("base/7/info"), &json!({ "colour": "red" }), T0));
    let r = agg.report(T0 + S, &options());
    assert_eq!(r.bases.len(), 2);
    assert!(
        (r.bases[0].age_s - 5.0).abs() < 1e-9,
        "age from host_unix_ns"
    );
    let table = render_table(&r);
    assert!(
        table.contains("base 1: id 1234abcd, fw version 563, protocol version 6, mode B"),
        "{table}"
    );
    assert!(
        table.contains(&format!("mote {MOTE}, gateway gw0, 5.0s ago")),
        "{table}"
    );
    assert!(table.contains("base 7: colour red, 1.0s ago"), "{table}");
    let v: Value = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
    assert_eq!(v["bases"][0]["info"]["fw_version"], 563);
    assert_eq!(v["bases"][0]["index"], "1");
    assert_eq!(v["reachable"], true);
}

#[test]
fn lost_counts_gaps_only_forward() {
    assert_eq!(lost_in_sequence([1, 2, 3]), 0);
    assert_eq!(lost_in_sequence([1, 4, 5, 9]), 5);
    assert_eq!(
        lost_in_sequence([10, 11, 0, 1, 3]),
        1,
        "restart counts nothing"
    );
    assert_eq!(lost_in_sequence([]), 0);
}

#[test]
fn durations_read_well() {
    assert!(window_duration(2.0).is_ok());
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e30] {
        assert!(window_duration(bad).is_err(), "{bad}");
    }
    assert_eq!(duration_text(4.31), "4.3s");
    assert_eq!(duration_text(125.0), "2m05s");
    assert_eq!(duration_text(3723.0), "1h02m03s");
    assert_eq!(duration_text(f64::NAN), "?");
}

#[test]
fn the_class_of_the_latest_fix_and_the_adaptation_are_shown() {
    let mut agg = Aggregator::new("lighthouse", T0);
    let mut p = pose(3, T0, 100, 10.82e6, true);
    p["quality"]["class"] = json!("coarse");
    agg.ingest(put(&key(&format!("mote/{MOTE}/pose")), &p, T0));
    let mut status = mote_status("tracking", T0, 10.82e6, Some(2.0));
    status["adaptation"] = json!({
        "angle_std_deg": [[0.061, 0.058], [0.2, 0.25]],
        "motion_models": [0.9, 0.1],
        "steady_process_scale": 0.05,
    });
    agg.ingest(put(&key(&format!("mote/{MOTE}/status")), &status, T0));
    let r = agg.report(T0 + S / 10, &options());
    let m = &r.motes[0];
    assert_eq!(m.class.as_deref(), Some("coarse"));
    let a = m.adaptation.as_ref().unwrap();
    assert_eq!(a.angle_std_deg, vec![[0.061, 0.058], [0.2, 0.25]]);
    let table = render_table(&r);
    assert!(table.contains("coarse"), "{table}");
    assert!(
        table.contains(
            "adapted: angle noise A az 0.061 el 0.058, B az 0.200 el 0.250 deg; motion steady 0.90 agile 0.10 (steady process noise x0.050)"
        ),
        "{table}"
    );
    let v: Value = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
    assert_eq!(v["motes"][0]["class"], "coarse");
    assert_eq!(v["motes"][0]["adaptation"]["motion_models"][1], 0.1);
    // Older publishers: no class, no adaptation, no line.
    let mut agg = Aggregator::new("lighthouse", T0);
    agg.ingest(put(
        &key(&format!("mote/{MOTE}/pose")),
        &pose(3, T0, 100, 10.82e6, true),
        T0,
    ));
    let r = agg.report(T0 + S / 10, &options());
    assert_eq!(
        (r.motes[0].class.as_ref(), r.motes[0].adaptation.as_ref()),
        (None, None)
    );
    assert!(!render_table(&r).contains("adapted:"));
}
