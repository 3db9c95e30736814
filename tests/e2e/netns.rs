//! Across hosts on one machine (issue 16): network namespaces joined by veth pairs as a router
//! host, two gateway hosts (ptys fed by the simulator, overlapping motes), a tracker host and a
//! viewer host; the router is `lighthouse-router` (the zenoh crate's router-mode session in its
//! own process) on `deploy/secure/router.json5` (QUIC with TLS 1.3, mTLS, access control), every client on
//! the `deploy/secure/` configs with certificates from `deploy/secure/make-certs.sh`.
//!
//! Skipped with a message where namespaces cannot be made (not root, no iproute2), failed
//! instead with `LIGHTHOUSE_REQUIRE_NETNS=1` (CI). `-- --nocapture` prints the figures:
//! pose latency from the laser hit to the viewer's sample through the router vs one process,
//! frames lost while the router restarts, time from the router back to poses flowing.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use lighthouse_proto::host::{Decoder, Event};
use lighthouse_proto::mac::Address;
use lighthouse_proto::radio::FcsMode;
use lighthouse_sim::Simulation;
use serde_json::{Value, json};

use crate::support::netns::Site;
use crate::support::pty::PtyGateway;
use crate::support::{daemon, scratch_dir};

const LIGHTHOUSED: &str = env!("CARGO_BIN_EXE_lighthoused");
const ROUTER: &str = env!("CARGO_BIN_EXE_lighthouse-router");

fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// The mote address (low 16 hex digits) of one HDLC frame of the simulator's stream.
fn frame_mote(frame: &[u8]) -> Option<(u64, Option<u8>)> {
    let mut found = None;
    Decoder::new(FcsMode::Ignore).push(frame, |event| {
        if let Event::Frame { sender, .. } = event
            && let Address::Extended(a) = sender.address
        {
            found = Some((a, sender.seq));
        }
    });
    found
}

/// Splits a gateway byte stream into whole HDLC frames (flag .. flag; the simulator writes both
/// flags of every frame).
fn hdlc_frames(bytes: &[u8]) -> Vec<&[u8]> {
    let mut frames = Vec::new();
    let mut start = None;
    for (i, &b) in bytes.iter().enumerate() {
        if b != 0x7e {
            continue;
        }
        match start {
            Some(s) if i > s + 1 => {
                frames.push(&bytes[s..=i]);
                start = None;
            }
            _ => start = Some(i),
        }
    }
    frames
}

/// Which gateways hear a frame of mote `index` (0-based, in address order) with sequence
/// number `seq`: mote 0 only gateway 1, the last mote only gateway 2, the others both, each
/// of those missing a different quarter of the frames (so only the union is complete).
fn heard_by(index: usize, motes: usize, seq: u8) -> [bool; 2] {
    match index {
        0 => [true, false],
        i if i + 1 == motes => [false, true],
        _ => [!seq.is_multiple_of(4), seq % 4 != 2],
    }
}

/// A laser hit of the simulation: the mote, its tick (low 32 bits) and its wall time.
#[derive(Debug, Clone, Copy)]
struct Hit {
    mote: u64,
    tick: u32,
    wall_ns: u64,
}

/// The simulator feeding two ptys in real time (10 ms chunks) until stopped, each gateway
/// hearing the frames [`heard_by`] gives it. Returns the laser hits with their wall times and
/// how many frames each gateway was given.
struct Feed {
    stop: Arc<AtomicBool>,
    task: tokio::task::JoinHandle<(Vec<Hit>, [u64; 2])>,
}

impl Feed {
    /// With one pty, it gets every frame.
    fn start(mut sim: Simulation, mut ptys: Vec<PtyGateway>) -> (Feed, Vec<PathBuf>) {
        let paths = ptys.iter().map(|p| p.path().to_path_buf()).collect();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let addresses: Vec<u64> = {
            let mut a: Vec<u64> = sim.motes().map(|m| m.address).collect();
            a.sort();
            a
        };
        let task = tokio::spawn(async move {
            let mut hits = Vec::new();
            let mut given = [0u64; 2];
            let start_wall = unix_ns();
            let start = Instant::now();
            let sim0 = sim.sim_time_s();
            while !flag.load(Ordering::Relaxed) {
                let chunk = sim.next_chunk(0.01);
                let due = Duration::from_secs_f64((chunk.sim_time_s - sim0).max(0.0));
                if let Some(wait) = due.checked_sub(start.elapsed()) {
                    tokio::time::sleep(wait).await;
                }
                for t in &chunk.truth {
                    hits.push(Hit {
                        mote: t.address,
                        tick: t.laser_tick,
                        wall_ns: start_wall + ((t.time_s - sim0) * 1e9) as u64,
                    });
                }
                let mut out = [Vec::new(), Vec::new()];
                for frame in hdlc_frames(&chunk.gateway_bytes) {
                    let hear = match frame_mote(frame) {
                        _ if ptys.len() == 1 => [true, false],
                        Some((a, seq)) => match addresses.iter().position(|&x| x == a) {
                            Some(i) => heard_by(i, addresses.len(), seq.unwrap_or(0)),
                            None => [true, true],
                        },
                        None => [true, true],
                    };
                    for g in 0..ptys.len() {
                        if hear[g] {
                            out[g].extend_from_slice(frame);
                            given[g] += 1;
                        }
                    }
                }
                for g in 0..ptys.len() {
                    // A gateway host cut off stops reading for a while: never stall the other.
                    let _ = tokio::time::timeout(
                        Duration::from_millis(200),
                        ptys[g].write_all(&out[g]),
                    )
                    .await;
                }
            }
            drop(ptys);
            (hits, given)
        });
        (Feed { stop, task }, paths)
    }

    async fn finish(self) -> (Vec<Hit>, [u64; 2]) {
        self.stop.store(true, Ordering::Relaxed);
        self.task.await.expect("feed task")
    }
}

/// The site of every test: router, gateway hosts g1 and g2, tracker t, viewer v; the configs.
struct Secured {
    site: Site,
    pki: PathBuf,
    poses: PathBuf,
    router_config: PathBuf,
    viewer: PathBuf,
}

impl Secured {
    fn new(name: &str, sim: &Simulation) -> Option<Secured> {
        let site = Site::new(name, &["g1", "g2", "t", "v"])?;
        let pki = site.make_certs(&["gw1", "gw2"]);
        let poses = site.dir.join("poses.json");
        daemon::write_poses(&poses, sim.station_poses());
        let router_config = site.config_from("router.json5", "router.json5", &pki, "", &[]);
        let viewer = site.config_from(
            "viewer.json5",
            "viewer.json5",
            &pki,
            &site.router_ip("v"),
            &[],
        );
        Some(Secured {
            site,
            pki,
            poses,
            router_config,
            viewer,
        })
    }

    fn start_router(&mut self) {
        let config = self.router_config.display().to_string();
        self.site
            .spawn("r", "router", Path::new(ROUTER), &["-c", &config], &[]);
    }

    fn start_tracker(&mut self) {
        let config = self.site.config_from(
            "tracker.json5",
            "tracker.json5",
            &self.pki,
            &self.site.router_ip("t"),
            &[],
        );
        let (poses, config) = (
            self.poses.display().to_string(),
            config.display().to_string(),
        );
        self.site.spawn(
            "t",
            "tracker",
            Path::new(LIGHTHOUSED),
            &[
                "--role",
                "tracker",
                "--forwarder",
                "gw1,gw2",
                "--poses",
                &poses,
                "--zenoh-config",
                &config,
            ],
            &[],
        );
    }

    fn start_forwarder(&mut self, k: usize, pty: &Path) {
        let (host, id) = (format!("g{k}"), format!("gw{k}"));
        let cert = format!("forwarder-{id}");
        let config = self.site.config_from(
            "forwarder.json5",
            &format!("forwarder-{id}.json5"),
            &self.pki,
            &self.site.router_ip(&host),
            &[("forwarder-gw1", &cert)],
        );
        let (pty, config) = (pty.display().to_string(), config.display().to_string());
        self.site.spawn(
            &host,
            &format!("forwarder-{id}"),
            Path::new(LIGHTHOUSED),
            &[
                "--role",
                "forwarder",
                "--gateway",
                &pty,
                "--gateway-name",
                &id,
                "--zenoh-config",
                &config,
            ],
            &[],
        );
    }

    /// A probe in the viewer host with the viewer's certificate.
    fn view(&self, spec: Value) -> Probe {
        let mut spec = spec;
        spec["config"] = json!(self.viewer.display().to_string());
        Probe::of(self.site.probe("v", &spec))
    }

    /// The latest status of the tracker (its `lighthouse/daemon/*/status`), asked again until
    /// one comes (a loaded machine can be slow to route the first).
    fn tracker_status(&self) -> Value {
        for _ in 0..5 {
            let probe = self.view(json!({"watch": ["lighthouse/daemon/*/status"], "secs": 2.5}));
            if let Some(status) = probe.last.values().next() {
                return status.clone();
            }
        }
        panic!(
            "no tracker status reached the viewer: {:#?}",
            self.site.logs()
        );
    }

    /// The latest status of gateway `id` as its forwarder puts it.
    fn gateway_status(&self, id: &str) -> Value {
        for _ in 0..5 {
            let key = format!("lighthouse/gateway/{id}/status");
            let probe = self.view(json!({"watch": [key.clone()], "secs": 2.5}));
            if let Some(status) = probe.last.get(&key) {
                return status.clone();
            }
        }
        panic!(
            "no status of {id} reached the viewer: {:#?}",
            self.site.logs()
        );
    }
}

/// What a probe process saw.
#[derive(Debug, Default)]
struct Probe {
    /// Samples per key.
    counts: BTreeMap<String, u64>,
    /// The last JSON payload per status key.
    last: BTreeMap<String, Value>,
    /// Every pose: (mote, mote_ticks low 32 bits, seq, received UNIX ns).
    poses: Vec<(String, u32, u64, u64)>,
    /// Why a session did not open, if one did not.
    open_errors: Vec<String>,
}

impl Probe {
    fn of(lines: Vec<Value>) -> Probe {
        let mut p = Probe::default();
        for line in lines {
            if let Some(pose) = line.get("pose") {
                p.poses.push((
                    pose[0].as_str().unwrap_or_default().to_string(),
                    pose[1].as_u64().unwrap_or(0) as u32,
                    pose[2].as_u64().unwrap_or(0),
                    pose[3].as_u64().unwrap_or(0),
                ));
            }
            if let Some(e) = line.get("open_error").and_then(Value::as_str) {
                p.open_errors.push(e.to_string());
            }
            for e in line["open_retried"].as_array().into_iter().flatten() {
                let e = e.as_str().unwrap_or_default();
                eprintln!("netns: a probe's session opened at a later try, after: {e}");
            }
            if let Some(c) = line.get("counts").and_then(Value::as_object) {
                for (k, v) in c {
                    p.counts.insert(k.clone(), v.as_u64().unwrap_or(0));
                }
            }
            if let Some(l) = line.get("last").and_then(Value::as_object) {
                for (k, v) in l {
                    p.last.insert(k.clone(), v.clone());
                }
            }
        }
        p
    }

    fn count(&self, prefix: &str) -> u64 {
        self.counts
            .iter()
            .filter(|(k, _)| k.starts_with(prefix))
            .map(|(_, v)| v)
            .sum()
    }
}

/// The helper process of [`Site::probe`] (not a test on its own: ignored, run by the tests in a
/// namespace with `LIGHTHOUSE_NETNS_PROBE` set). One session on `config` subscribes to every
/// key of `watch` for `secs` (or until the first pose, with `until_pose`); with `put_config`
/// another session puts `put_count` samples on each key of `put` meanwhile. Prints `PROBE`
/// lines: every pose, then the counts per key and the last payload per status key.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "a helper process of the netns tests"]
async fn netns_probe_process() {
    let Ok(spec) = std::env::var("LIGHTHOUSE_NETNS_PROBE") else {
        return;
    };
    let spec: Value = serde_json::from_str(&spec).expect("probe spec");
    // Zenoh's warnings (why a connection failed) on stderr, which the test prints when a
    // session did not open at the first try.
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::new("zenoh=warn"))
        .with_writer(std::io::stderr)
        .with_ansi(false)
        .init();
    // Three tries, a second apart, as a client that retries does; a session that cannot open at
    // all reports each try's error (refusals seen over TLS were the router crashing, see
    // deploy/README.md section 6: the errors say so rather than being retried away). A session
    // that is meant to be refused tries once (`tries`, `put_tries`: 1).
    let open = |config: &str, tries: u64| {
        let config = config.to_string();
        async move {
            let mut errors = Vec::new();
            for attempt in 0..tries {
                if attempt > 0 {
                    tokio::time::sleep(Duration::from_secs(1)).await;
                }
                let c = zenoh::Config::from_file(&config).expect("probe config");
                match tokio::time::timeout(Duration::from_secs(5), zenoh::open(c)).await {
                    Ok(Ok(s)) => {
                        if !errors.is_empty() {
                            println!("PROBE {}", json!({"open_retried": errors}));
                        }
                        return Some(s);
                    }
                    Ok(Err(e)) => errors.push(e.to_string()),
                    Err(_) => errors.push("timed out".to_string()),
                }
            }
            for e in errors {
                println!("PROBE {}", json!({"open_error": e}));
            }
            None
        }
    };
    let secs = spec["secs"].as_f64().unwrap_or(3.0);
    let until_pose = spec["until_pose"].as_bool().unwrap_or(false);
    let watcher = match spec["config"].as_str() {
        Some(c) => open(c, spec["tries"].as_u64().unwrap_or(3)).await,
        None => None,
    };
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<(String, Vec<u8>, u64)>();
    let mut subscribers = Vec::new();
    if let Some(s) = &watcher {
        for key in spec["watch"].as_array().into_iter().flatten() {
            let tx = tx.clone();
            let sub = s
                .declare_subscriber(key.as_str().expect("key"))
                .callback(move |sample| {
                    let _ = tx.send((
                        sample.key_expr().as_str().to_string(),
                        sample.payload().to_bytes().into_owned(),
                        unix_ns(),
                    ));
                })
                .await
                .expect("subscribe");
            subscribers.push(sub);
        }
    }
    let putter = match spec["put_config"].as_str() {
        Some(c) => open(c, spec["put_tries"].as_u64().unwrap_or(3)).await,
        None => None,
    };
    let put_keys: Vec<String> = spec["put"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|k| k.as_str().map(str::to_string))
        .collect();
    let put_count = spec["put_count"].as_u64().unwrap_or(20);
    let deadline = Instant::now() + Duration::from_secs_f64(secs);
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut last: BTreeMap<String, Value> = BTreeMap::new();
    let mut puts = 0u64;
    let mut put_tick = tokio::time::interval(Duration::from_millis(100));
    loop {
        tokio::select! {
            _ = tokio::time::sleep_until(deadline.into()) => break,
            _ = put_tick.tick(), if putter.is_some() && puts < put_count => {
                puts += 1;
                for key in &put_keys {
                    let _ = putter.as_ref().expect("putter").put(key.as_str(), b"{\"forged\":true}".to_vec()).await;
                }
            }
            got = rx.recv() => {
                let Some((key, payload, at)) = got else { break };
                *counts.entry(key.clone()).or_default() += 1;
                if key.ends_with("/pose") && key.contains("/mote/") {
                    if let Ok(v) = serde_json::from_slice::<Value>(&payload) {
                        let mote = key.split('/').nth(2).unwrap_or_default().to_string();
                        let ticks = v["time"]["mote_ticks"].as_u64().unwrap_or(0) & 0xffff_ffff;
                        println!("PROBE {}", json!({"pose": [mote, ticks, v["seq"], at]}));
                        if until_pose {
                            break;
                        }
                    }
                } else if key.ends_with("/status")
                    && let Ok(v) = serde_json::from_slice::<Value>(&payload)
                {
                    last.insert(key, v);
                }
            }
        }
    }
    println!(
        "PROBE {}",
        json!({"counts": counts, "last": last, "puts": puts})
    );
    drop(subscribers);
    if let Some(s) = watcher {
        let _ = s.close().await;
    }
    if let Some(s) = putter {
        let _ = s.close().await;
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Latency of each pose from the laser hit it was computed from (matched by mote and tick) to
/// its arrival at the probe, milliseconds, sorted.
fn latencies(hits: &[Hit], poses: &[(String, u32, u64, u64)]) -> Vec<f64> {
    let by: BTreeMap<(String, u32), u64> = hits
        .iter()
        .map(|h| ((format!("{:016x}", h.mote), h.tick), h.wall_ns))
        .collect();
    let mut out: Vec<f64> = poses
        .iter()
        .filter_map(|(m, tick, _, at)| {
            by.get(&(m.clone(), *tick))
                .map(|hit| (*at as f64 - *hit as f64) / 1e6)
        })
        .collect();
    out.sort_by(f64::total_cmp);
    out
}

fn scenario_sim() -> Simulation {
    Simulation::new(crate::sim_serial::scenario(3), 11).expect("scenario")
}

fn u(v: &Value, path: &[&str]) -> u64 {
    let mut v = v;
    for p in path {
        v = &v[*p];
    }
    v.as_u64().unwrap_or(0)
}

/// Poses reach the viewer through the secured router; the mote both gateways hear is tracked
/// once (duplicates counted, no measurement published twice, its frames complete from the two
/// halves); a viewer's put on a pose key is denied, a forwarder's put for another gateway id is
/// denied, a client without a certificate gets nothing and puts nothing. Prints the latency
/// through the router and of one process on the same pty.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn netns_secured_site_poses_once_and_access_control() {
    let sim = scenario_sim();
    let Some(mut s) = Secured::new("netns-secured", &sim) else {
        return;
    };
    let ptys = vec![
        PtyGateway::new("netns-g1").expect("pty"),
        PtyGateway::new("netns-g2").expect("pty"),
    ];
    let (feed, paths) = Feed::start(sim, ptys);
    s.start_router();
    s.start_tracker();
    s.start_forwarder(1, &paths[0]);
    s.start_forwarder(2, &paths[1]);

    // Poses at the viewer (asked again while the site starts).
    let mut seen = Probe::default();
    for _ in 0..8 {
        seen = s.view(json!({"watch": ["lighthouse/mote/*/pose"], "secs": 4.0}));
        let motes: BTreeSet<&String> = seen.poses.iter().map(|p| &p.0).collect();
        if motes.len() == 3 && seen.poses.len() > 300 {
            break;
        }
    }
    let motes: BTreeSet<String> = seen.poses.iter().map(|p| p.0.clone()).collect();
    assert_eq!(
        motes.len(),
        3,
        "poses of every mote at the viewer: {:#?}",
        s.site.logs()
    );
    // No measurement twice: a duplicate frame tracked again would repeat a laser tick.
    let mut per_mote: BTreeMap<&str, Vec<u32>> = BTreeMap::new();
    for (m, tick, _, _) in &seen.poses {
        per_mote.entry(m).or_default().push(*tick);
    }
    for (m, ticks) in &per_mote {
        let unique: BTreeSet<&u32> = ticks.iter().collect();
        assert_eq!(
            unique.len(),
            ticks.len(),
            "mote {m}: a laser tick published twice"
        );
    }

    // Access control. A viewer's put on a pose key reaches no one (another viewer session
    // watches it, and meanwhile gets the tracker's poses).
    let forged = "lighthouse/mote/ffffffffffffffff/pose";
    let probe = s.view(json!({
        "watch": ["lighthouse/mote/*/pose"],
        "put_config": s.viewer.display().to_string(),
        "put": [forged],
        "secs": 3.0,
    }));
    assert_eq!(probe.count(forged), 0, "a viewer's put was routed");
    assert!(
        probe.count("lighthouse/mote/") > 0,
        "the positive control got no pose"
    );
    // A forwarder puts under its own gateway id only.
    let gw1 = s.site.config_from(
        "forwarder.json5",
        "probe-gw1.json5",
        &s.pki,
        &s.site.router_ip("v"),
        &[],
    );
    let probe = s.view(json!({
        "watch": ["lighthouse/gateway/*/probe", "lighthouse/mote/ffffffffffffffff/pose"],
        "put_config": gw1.display().to_string(),
        "put": ["lighthouse/gateway/gw1/probe", "lighthouse/gateway/gw2/probe", "lighthouse/gateway/gw2/frames", forged],
        "secs": 3.0,
    }));
    assert!(
        probe.count("lighthouse/gateway/gw1/probe") > 0,
        "gw1's own key: {probe:?}\n{:#?}",
        s.site.logs()
    );
    assert_eq!(
        probe.count("lighthouse/gateway/gw2/probe"),
        0,
        "gw1 put for gw2"
    );
    assert_eq!(probe.count(forged), 0, "a forwarder put a pose");
    // A client without a certificate: no session (mTLS), so nothing in and nothing out.
    let no_cert = s.site.config_from(
        "viewer.json5",
        "no-cert.json5",
        &s.pki,
        &s.site.router_ip("v"),
        &[
            (
                "connect_certificate",
                "// no certificate: connect_certificate",
            ),
            ("connect_private_key", "// connect_private_key"),
            ("enable_mtls: true", "enable_mtls: false"),
        ],
    );
    let anonymous = Probe::of(s.site.probe(
        "v",
        &json!({"config": no_cert.display().to_string(), "watch": ["lighthouse/**"], "secs": 3.0, "tries": 1}),
    ));
    assert_eq!(
        anonymous.count("lighthouse/"),
        0,
        "a client without a certificate got samples"
    );
    let probe = s.view(json!({
        "watch": [forged],
        "put_config": no_cert.display().to_string(),
        "put": [forged],
        "secs": 3.0,
        "put_tries": 1,
    }));
    assert_eq!(
        probe.count(forged),
        0,
        "a client without a certificate put a pose"
    );
    println!(
        "netns: client without certificate: {}",
        anonymous
            .open_errors
            .first()
            .map_or("opened, got nothing".to_string(), |e| format!(
                "refused ({e})"
            ))
    );

    // The tracker's counters: duplicates dropped, nothing malformed (gw1's forged frames for
    // gw2 were denied before the tracker), the middle mote's halves joined.
    let status = s.tracker_status();
    let dups = u(&status, &["pipeline", "duplicate_frames"]);
    assert!(dups > 0, "no duplicate counted: {status}");
    assert_eq!(
        u(&status, &["pipeline", "forwarded_malformed"]),
        0,
        "{status}"
    );
    assert_eq!(status["role"], "tracker");

    // Latency through the router, then of one process on the same pty.
    let through = s.view(json!({"watch": ["lighthouse/mote/*/pose"], "secs": 5.0}));
    let (hits, given) = feed.finish().await;
    let routed = latencies(&hits, &through.poses);
    assert!(!routed.is_empty(), "no pose matched a laser hit");
    println!(
        "netns: pose latency laser hit -> viewer through the router (QUIC, 2 forwarders, tracker): p50 {:.1} ms, p99 {:.1} ms ({} poses); {} duplicate frames dropped, {} late, of {} + {} given to the gateways",
        percentile(&routed, 0.5),
        percentile(&routed, 0.99),
        routed.len(),
        dups,
        u(&status, &["pipeline", "forwarded_late"]),
        given[0],
        given[1]
    );
    single_process_latency(&mut s).await;
}

/// The same measure on the single-process path: one `lighthoused` (role both) reading a pty,
/// a subscriber in the same host.
async fn single_process_latency(s: &mut Secured) {
    let sim = scenario_sim();
    let ptys = vec![PtyGateway::new("netns-single").expect("pty")];
    let (feed, paths) = Feed::start(sim, ptys);
    let port = "7450";
    let dir = scratch_dir("netns-single").expect("dir");
    let client = dir.join("client.json5");
    std::fs::write(
        &client,
        format!(
            "{{ mode: \"peer\", connect: {{ endpoints: [\"tcp/127.0.0.1:{port}\"] }}, scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }} }}"
        ),
    )
    .expect("write");
    let (pty, poses) = (
        paths[0].display().to_string(),
        s.poses.display().to_string(),
    );
    let listen = format!("tcp/127.0.0.1:{port}");
    s.site.spawn(
        "t",
        "single",
        Path::new(LIGHTHOUSED),
        &[
            "--gateway",
            &pty,
            "--poses",
            &poses,
            "--listen",
            &listen,
            "--no-multicast-scouting",
        ],
        &[],
    );
    let spec = json!({"config": client.display().to_string(), "watch": ["lighthouse/mote/*/pose"], "secs": 5.0});
    // Until it runs (the pty's backlog from before it opened the port goes first), then the
    // measure.
    for _ in 0..6 {
        if Probe::of(s.site.probe("t", &spec)).poses.len() > 300 {
            break;
        }
    }
    let probe = Probe::of(s.site.probe("t", &spec));
    let (hits, _) = feed.finish().await;
    let single = latencies(&hits, &probe.poses);
    assert!(
        !single.is_empty(),
        "single process: no pose: {:#?}",
        s.site.logs()
    );
    println!(
        "netns: pose latency laser hit -> subscriber, one process (same host, no router): p50 {:.1} ms, p99 {:.1} ms ({} poses)",
        percentile(&single, 0.5),
        percentile(&single, 0.99),
        single.len()
    );
    s.site.stop("single", "TERM");
}

/// The tracker and the forwarders start before the router: they wait (client mode, retrying),
/// and poses flow once it is up. The router is then killed and restarted: everything resumes
/// without restarting a daemon, and the frames lost meanwhile are counted (the tracker's count
/// of frames it got plus those it lost equals what the forwarders put or dropped). Prints the
/// time from each router start to the first pose at the viewer, and the frames lost.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn netns_router_late_and_restarted_daemons_carry_on() {
    let sim = scenario_sim();
    let Some(mut s) = Secured::new("netns-restart", &sim) else {
        return;
    };
    let ptys = vec![
        PtyGateway::new("netns-r1").expect("pty"),
        PtyGateway::new("netns-r2").expect("pty"),
    ];
    let (feed, paths) = Feed::start(sim, ptys);
    s.start_tracker();
    s.start_forwarder(1, &paths[0]);
    s.start_forwarder(2, &paths[1]);
    // Each reports it once its first attempt has failed: at once over TCP, after the open
    // bound (5 s) over QUIC, whose handshake to a port nobody listens on is not refused.
    let daemons = ["tracker", "forwarder-gw1", "forwarder-gw2"];
    let reported = |s: &Secured| {
        daemons
            .iter()
            .all(|l| s.site.log(l).contains("no zenoh router reachable"))
    };
    let deadline = Instant::now() + Duration::from_secs(20);
    while !reported(&s) && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    for label in daemons {
        let log = s.site.log(label);
        assert!(
            log.contains("no zenoh router reachable"),
            "{label} did not report the missing router: {log}"
        );
    }
    let first_pose_after = |s: &mut Secured, label: &str| -> f64 {
        let started = unix_ns();
        s.start_router();
        let _ = label;
        for _ in 0..10 {
            let probe = s.view(
                json!({"watch": ["lighthouse/mote/*/pose"], "secs": 4.0, "until_pose": true}),
            );
            if let Some(p) = probe.poses.first() {
                return (p.3 as f64 - started as f64) / 1e9;
            }
        }
        panic!("no pose after the router started: {:#?}", s.site.logs());
    };
    let late = first_pose_after(&mut s, "late");
    let before = s.tracker_status();
    s.site.stop("router", "KILL");
    tokio::time::sleep(Duration::from_secs(3)).await;
    let back = first_pose_after(&mut s, "restart");
    // Every daemon is the one started at first.
    for label in ["tracker", "forwarder-gw1", "forwarder-gw2"] {
        assert!(
            s.site.log(label).matches("lighthoused started").count() == 1,
            "{label} restarted"
        );
    }
    // Quiescent: stop feeding, let the held frames go out.
    let (_, given) = feed.finish().await;
    tokio::time::sleep(Duration::from_secs(3)).await;
    let after = s.tracker_status();
    let (g1, g2) = (s.gateway_status("gw1"), s.gateway_status("gw2"));
    let got = u(&after, &["pipeline", "forwarded_frames"]);
    let lost = u(&after, &["pipeline", "forwarded_lost"]);
    let sent: u64 = [&g1, &g2]
        .iter()
        .map(|g| u(g, &["forwarded"]) + u(g, &["forward_dropped"]))
        .sum();
    assert_eq!(
        got + lost,
        sent,
        "tracker got {got} + lost {lost} != forwarders' put + dropped {sent} ({g1} {g2})"
    );
    assert!(
        got > u(&before, &["pipeline", "forwarded_frames"]),
        "no frames after the restart"
    );
    println!(
        "netns: router started after the daemons: first pose at the viewer {late:.2} s after the router's start; \
         router killed (SIGKILL) for 3 s and restarted: first pose {back:.2} s after its start; \
         frames lost {lost} (before the kill {}), dropped from forwarder buffers {}, of {} given to the gateways",
        u(&before, &["pipeline", "forwarded_lost"]),
        u(&g1, &["forward_dropped"]) + u(&g2, &["forward_dropped"]),
        given[0] + given[1],
    );
}

/// A gateway host cut off (its veth down for 5 s, under Zenoh's 10 s lease) and back: the
/// mote only it hears comes back at the viewer, no daemon restarted; what was lost is printed.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn netns_gateway_host_cut_off_and_back() {
    let sim = scenario_sim();
    let only_gw1 = {
        let mut a: Vec<u64> = sim.motes().map(|m| m.address).collect();
        a.sort();
        format!("{:016x}", a[0])
    };
    let Some(mut s) = Secured::new("netns-cut", &sim) else {
        return;
    };
    let ptys = vec![
        PtyGateway::new("netns-c1").expect("pty"),
        PtyGateway::new("netns-c2").expect("pty"),
    ];
    let (feed, paths) = Feed::start(sim, ptys);
    s.start_router();
    s.start_tracker();
    s.start_forwarder(1, &paths[0]);
    s.start_forwarder(2, &paths[1]);
    let gw1_poses = |s: &Secured| {
        for _ in 0..8 {
            let probe = s.view(json!({"watch": ["lighthouse/mote/*/pose"], "secs": 3.0}));
            let n = probe.poses.iter().filter(|p| p.0 == only_gw1).count();
            if n > 0 {
                return n;
            }
        }
        0
    };
    assert!(
        gw1_poses(&s) > 0,
        "gw1's mote before the cut: {:#?}",
        s.site.logs()
    );
    s.site.link("g1", false);
    let probe = s.view(json!({"watch": ["lighthouse/mote/*/pose"], "secs": 3.0}));
    let during_gw1 = probe.poses.iter().filter(|p| p.0 == only_gw1).count();
    let during_others = probe.poses.len() - during_gw1;
    tokio::time::sleep(Duration::from_secs(2)).await;
    s.site.link("g1", true);
    let cut_at = Instant::now();
    assert!(
        gw1_poses(&s) > 0,
        "gw1's mote after the cut: {:#?}",
        s.site.logs()
    );
    let back_s = cut_at.elapsed().as_secs_f64();
    assert!(
        during_others > 0,
        "the other gateway's motes stopped during the cut"
    );
    assert_eq!(
        s.site
            .log("forwarder-gw1")
            .matches("lighthoused started")
            .count(),
        1
    );
    let _ = feed.finish().await;
    let status = s.tracker_status();
    println!(
        "netns: gateway host g1 cut off 5 s: its mote's poses during the cut {during_gw1} (others {during_others}); back at the viewer within {back_s:.1} s of the link up; frames lost {}",
        u(&status, &["pipeline", "forwarded_lost"])
    );
}
