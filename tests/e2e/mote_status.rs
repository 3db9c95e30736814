//! Per-mote status against the simulator's truth: lighthoused on its built-in simulator (run
//! faster than real time) publishes `lighthouse/mote/<id>/status`; every sample validates
//! against `mote-status.schema.json`, and each simulated mote's estimated tick rate converges
//! to within 50 ppm of that mote's TRUE simulated rate (the simulator's own clock model, built
//! here from the same scenario and seed) within 15 s of simulated time, locked, with a small
//! uncertainty. The daemon status names its tracker and the gateway status counts its frames.

use std::collections::BTreeMap;
use std::time::Duration;

use serde_json::Value;

use crate::support::{daemon, schema::Schema, zenoh};

/// The demo scenario's seed in this test.
const SEED: u64 = 11;
/// Simulated seconds per wall-clock second (the daemon's `simulator.speed`).
const SPEED: f64 = 8.0;
/// Converged by this much simulated (mote) time.
const CONVERGED_BY_S: f64 = 15.0;
/// The bounds of the brief: rate error and its standard deviation once locked.
const MAX_ERROR_PPM: f64 = 50.0;
const MAX_STD_PPM: f64 = 50.0;

/// One status sample's figures, with the truth at its mote time.
#[derive(Debug, Clone, Copy)]
struct Point {
    mote_s: f64,
    rate_hz: f64,
    std_ppm: Option<f64>,
    locked: bool,
    true_hz: f64,
}

impl Point {
    fn error_ppm(&self) -> f64 {
        (self.rate_hz / self.true_hz - 1.0) * 1e6
    }
}

fn f64_at(v: &Value, path: &[&str]) -> Option<f64> {
    path.iter().try_fold(v, |v, k| v.get(k))?.as_f64()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn each_motes_clock_estimate_converges_on_its_true_simulated_rate() {
    // The motes' true clocks: the same scenario and seed the daemon's simulator uses.
    let options = lighthouse_sim::SimOptions {
        record_truth: false,
        threads: 1,
    };
    let sim = lighthouse_sim::Simulation::with_options(
        lighthouse_sim::Scenario::default_demo(),
        SEED,
        options,
    )
    .expect("the demo simulation");
    let truth: BTreeMap<String, lighthouse_sim::MoteClock> = sim
        .motes()
        .map(|m| (format!("{:016x}", m.address), m.clock))
        .collect();
    drop(sim);
    assert_eq!(truth.len(), 3, "the demo has three motes");

    let port = zenoh::free_port();
    let session = zenoh::listening_session(port).await;
    let statuses = session
        .declare_subscriber("lighthouse/mote/*/status")
        .with(::zenoh::handlers::FifoChannel::new(1 << 14))
        .await
        .expect("status subscriber");
    let daemon_statuses = session
        .declare_subscriber("lighthouse/daemon/*/status")
        .with(::zenoh::handlers::FifoChannel::new(1 << 12))
        .await
        .expect("daemon status subscriber");
    let gateway_statuses = session
        .declare_subscriber("lighthouse/gateway/*/status")
        .with(::zenoh::handlers::FifoChannel::new(1 << 12))
        .await
        .expect("gateway status subscriber");
    let toml = format!(
        "source = \"simulator\"\n[simulator]\nseed = {SEED}\nspeed = {SPEED:?}\n{}\
         daemon_id = \"mote-status-e2e\"\n[log]\nsummary_interval_s = 0.0\n\
         status_interval_s = 0.2\n",
        daemon::zenoh_table(port)
    );
    let config = lighthoused::Config::from_toml_str(&toml)
        .unwrap_or_else(|e| panic!("test config does not parse: {e}\n{toml}"));
    let daemon = daemon::start(config).await;

    // Statuses until every mote has one past the convergence time (a bound of 60 s wall for a
    // slow machine; the simulator's pace is not asserted).
    let schema = Schema::load("mote-status.schema.json");
    let mut points: BTreeMap<String, Vec<Point>> = BTreeMap::new();
    let mut last: BTreeMap<String, Value> = BTreeMap::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    let done = |points: &BTreeMap<String, Vec<Point>>| {
        truth.keys().all(|id| {
            points
                .get(id)
                .is_some_and(|p| p.iter().any(|p| p.mote_s > CONVERGED_BY_S + 2.0))
        })
    };
    while !done(&points) {
        let sample = match tokio::time::timeout_at(deadline, statuses.recv_async()).await {
            Ok(Ok(sample)) => sample,
            Ok(Err(e)) => panic!("subscriber closed: {e}"),
            Err(_) => break,
        };
        let key = sample.key_expr().as_str().to_owned();
        let json = schema
            .check(&sample.payload().to_bytes())
            .unwrap_or_else(|e| panic!("status on {key} violates the schema: {e}"));
        let id = json["mote"].as_str().expect("mote").to_owned();
        assert_eq!(key, format!("lighthouse/mote/{id}/status"));
        let clock = truth
            .get(&id)
            .unwrap_or_else(|| panic!("a status of an unknown mote {id}"));
        assert_eq!(json["clock"]["mode"], "estimate", "{json}");
        assert_eq!(json["tracker"], "ekf", "{json}");
        assert_eq!(json["gateway"], "sim", "{json}");
        if let Some(mote_s) = f64_at(&json, &["mote_s"]) {
            points.entry(id.clone()).or_default().push(Point {
                mote_s,
                rate_hz: f64_at(&json, &["clock", "rate_hz"]).expect("rate_hz"),
                std_ppm: f64_at(&json, &["clock", "std_ppm"]),
                locked: json["clock"]["locked"].as_bool().expect("locked"),
                // The simulation starts at t = 0 and the estimator's mote time at the mote's
                // first sync (within the first slots): mote_s is the simulated time to well
                // under a second, over which the drift moves the rate by ~1 ppm.
                true_hz: clock.rate_hz(mote_s),
            });
        }
        last.insert(id, json);
    }
    let final_stats = daemon::shutdown(daemon).await;

    let mut report = String::new();
    for (id, clock) in &truth {
        let p = points.get(id).map(Vec::as_slice).unwrap_or_default();
        let first_ok = p
            .iter()
            .find(|p| p.locked && p.error_ppm().abs() < MAX_ERROR_PPM);
        let final_point = p.last();
        report.push_str(&format!(
            "mote {id}: true base {:.1} Hz; {} statuses; within {MAX_ERROR_PPM} ppm and locked \
             from mote time {}; last at {}\n",
            clock.base_hz(),
            p.len(),
            first_ok.map_or("never".into(), |p| format!("{:.1} s", p.mote_s)),
            final_point.map_or("-".into(), |p| format!(
                "{:.1} s: {:.1} Hz vs true {:.1} Hz ({:+.2} ppm), std {:.2} ppm, locked {}",
                p.mote_s,
                p.rate_hz,
                p.true_hz,
                p.error_ppm(),
                p.std_ppm.unwrap_or(f64::NAN),
                p.locked
            )),
        ));
    }
    println!("{report}");

    for id in truth.keys() {
        let p = points
            .get(id)
            .unwrap_or_else(|| panic!("no status with a mote time for {id}\n{report}"));
        assert!(
            p.iter().any(|p| p.mote_s > CONVERGED_BY_S + 2.0),
            "mote {id}: the run ended before {CONVERGED_BY_S} s of mote time\n{report}"
        );
        // From the convergence time on, every status is within bounds.
        let after: Vec<&Point> = p.iter().filter(|p| p.mote_s >= CONVERGED_BY_S).collect();
        assert!(!after.is_empty(), "{report}");
        for q in after {
            assert!(q.locked, "mote {id} not locked at {q:?}\n{report}");
            let std = q.std_ppm.expect("an estimate has a std");
            assert!(
                std.is_finite() && (0.0..MAX_STD_PPM).contains(&std),
                "mote {id}: std {std} ppm at {q:?}\n{report}"
            );
            assert!(
                q.error_ppm().abs() < MAX_ERROR_PPM,
                "mote {id}: {:+.1} ppm off the true rate at {q:?}\n{report}",
                q.error_ppm()
            );
        }
        // The rest of the last status: a tracked mote with fixes and clock events.
        let json = &last[id];
        assert_eq!(json["state"], "tracking", "{json}");
        assert!(
            json["counters"]["fixes"].as_u64().unwrap_or(0) > 0,
            "{json}"
        );
        assert!(
            json["counters"]["reports"].as_u64().unwrap_or(0) > 1000,
            "{json}"
        );
        assert_eq!(json["counters"]["restarts"], 0, "{json}");
        let accepted = json["clock"]["events"]["accepted"].as_u64().unwrap_or(0);
        assert!(accepted > 1000, "{json}");
        assert_eq!(
            json["clock"]["nominal_hz"].as_f64(),
            Some(lighthoused::config::SEED_TICK_HZ)
        );
        // Issue 14: the EKF found the simulated receiver's angle noise (2 us of hit timing,
        // 0.04 deg) from the 0.5 deg prior, and says which motion model it trusts.
        let adaptation = &json["adaptation"];
        let streams = adaptation["angle_std_deg"]
            .as_array()
            .expect("angle_std_deg");
        assert_eq!(streams.len(), 2, "{json}");
        for std in streams.iter().flat_map(|l| l.as_array().unwrap()) {
            let std = std.as_f64().unwrap();
            assert!((0.01..0.15).contains(&std), "adapted {std} deg: {json}");
        }
        let models: Vec<f64> = adaptation["motion_models"]
            .as_array()
            .expect("two motion models")
            .iter()
            .map(|p| p.as_f64().unwrap())
            .collect();
        assert!((models.iter().sum::<f64>() - 1.0).abs() < 1e-5, "{json}");
    }

    // The daemon status names the tracker; the simulator gateway counts its frames.
    let mut tracker = None;
    while let Ok(Some(sample)) = daemon_statuses.try_recv() {
        let v: Value = serde_json::from_slice(&sample.payload().to_bytes()).expect("JSON");
        tracker = v["tracker"].as_str().map(str::to_owned);
    }
    assert_eq!(tracker.as_deref(), Some("ekf"));
    let mut gateway = None;
    while let Ok(Some(sample)) = gateway_statuses.try_recv() {
        let v: lighthoused::GatewayStats =
            serde_json::from_slice(&sample.payload().to_bytes()).expect("a GatewayStats");
        gateway = Some(v);
    }
    let gateway = gateway.expect("a gateway status");
    assert_eq!(gateway.name, "sim");
    assert!(gateway.frames > 0 && gateway.reports > 0, "{gateway:?}");
    assert!(gateway.frames <= final_stats.pipeline.frames, "{gateway:?}");
    assert_eq!(final_stats.tracker, "ekf");
}
