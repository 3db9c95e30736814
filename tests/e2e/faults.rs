//! Fault tests: garbage and bit flips in the byte stream, the pty closed and reopened, SIGTERM
//! to the real binary under load, the mote cap, bad configurations, the late-joiner query.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

use lighthouse_sim::Simulation;

use crate::sim_serial::scenario;
use crate::support::{self, daemon::Setup, pty::PtyGateway, schema::PoseSchema, zenoh};

/// A pty gateway, a listening test session with a pose subscriber, and the poses file of
/// `sim`'s stations: what every serial fault test starts from.
pub struct Rig {
    /// The simulated gateway.
    pub pty: PtyGateway,
    /// The test's Zenoh session (the daemon connects to it).
    pub session: ::zenoh::Session,
    /// Subscriber on `lighthouse/mote/*/pose`.
    pub subscriber: support::PoseSubscriber,
    /// The daemon's configuration.
    pub setup: Setup,
    /// The pose schema.
    pub schema: PoseSchema,
}

impl Rig {
    /// Builds the rig for `sim`, named `name`.
    pub async fn new(name: &str, sim: &Simulation) -> Rig {
        let pty = PtyGateway::new(name).expect("pty");
        let poses = pty.dir().join("poses.json");
        support::daemon::write_poses(&poses, sim.station_poses());
        let port = zenoh::free_port();
        let session = zenoh::listening_session(port).await;
        let subscriber = session
            .declare_subscriber("lighthouse/mote/*/pose")
            .with(::zenoh::handlers::FifoChannel::new(1 << 16))
            .await
            .expect("subscriber");
        let setup = Setup::serial(pty.path(), &poses, port);
        Rig {
            pty,
            session,
            subscriber,
            setup,
            schema: PoseSchema::load(),
        }
    }

    /// Starts the daemon in this process.
    pub async fn start(&self) -> lighthoused::Daemon {
        tokio::time::timeout(
            Duration::from_secs(10),
            lighthoused::Daemon::start(self.setup.config()),
        )
        .await
        .expect("daemon start timed out")
        .expect("daemon start")
    }

    /// Writes `seconds` of simulation into the pty, `mutate` may alter each chunk's bytes.
    /// Returns the largest sync tick of the truth per mote (the stream's position).
    pub async fn feed(
        &mut self,
        sim: &mut Simulation,
        seconds: f64,
        mut mutate: impl FnMut(&mut Vec<u8>),
    ) -> BTreeMap<String, u32> {
        let mut last = BTreeMap::new();
        let end = sim.sim_time_s() + seconds;
        while sim.sim_time_s() < end - 1e-9 {
            let mut chunk = sim.next_chunk(0.05);
            for t in &chunk.truth {
                last.insert(format!("{:016x}", t.address), t.sync_tick);
            }
            mutate(&mut chunk.gateway_bytes);
            tokio::time::timeout(
                Duration::from_secs(10),
                self.pty.write_all(&chunk.gateway_bytes),
            )
            .await
            .expect("pty write timed out (is the daemon reading?)")
            .expect("pty write");
        }
        last
    }

    /// Waits until every mote in `after` has at least `n` poses whose measurement is later than
    /// the tick given for it (any pose for `None`); returns those poses.
    pub async fn poses_after(
        &self,
        after: &BTreeMap<String, Option<u32>>,
        n: usize,
        within: Duration,
    ) -> Vec<support::Pose> {
        let later = |p: &support::Pose| {
            let tick = p.json["time"]["mote_ticks"].as_u64().unwrap_or(0) as u32;
            match after.get(&p.mote) {
                Some(Some(b)) => (tick.wrapping_sub(*b) as i32) > 0,
                Some(None) => true,
                None => false,
            }
        };
        let poses = support::collect_poses(&self.subscriber, &self.schema, within, |poses| {
            after
                .keys()
                .all(|m| poses.iter().filter(|p| &p.mote == m && later(p)).count() >= n)
        })
        .await;
        poses.into_iter().filter(|p| later(p)).collect()
    }

    /// Feeds the simulation 0.1 s at a time, collecting poses in between, until every mote in
    /// `after` has `n` poses later than its tick (see [`Rig::poses_after`]) or `within` passed.
    /// Feeding while waiting keeps the test robust to samples that Zenoh drops by design
    /// (`CongestionControl::Drop`) when a loaded machine lags. Returns the later poses and the
    /// stream's position per mote.
    pub async fn feed_until(
        &mut self,
        sim: &mut Simulation,
        after: &BTreeMap<String, Option<u32>>,
        n: usize,
        within: Duration,
    ) -> (Vec<support::Pose>, BTreeMap<String, u32>) {
        let deadline = tokio::time::Instant::now() + within;
        let mut poses: Vec<support::Pose> = Vec::new();
        let mut position = BTreeMap::new();
        loop {
            let enough = after
                .keys()
                .all(|m| poses.iter().filter(|p| &p.mote == m).count() >= n);
            if enough || tokio::time::Instant::now() >= deadline {
                return (poses, position);
            }
            position.extend(self.feed(sim, 0.1, |_| {}).await);
            poses.extend(
                self.poses_after(after, usize::MAX, Duration::from_millis(50))
                    .await,
            );
        }
    }
}

/// Every mote of the simulation (by its EUI-64), any pose counting.
fn sim_motes(sim: &Simulation) -> BTreeMap<String, Option<u32>> {
    sim.motes()
        .map(|m| (format!("{:016x}", m.address), None))
        .collect()
}

/// Every mote of `fed`, with the tick after which its poses count.
fn after_ticks(fed: &BTreeMap<String, u32>) -> BTreeMap<String, Option<u32>> {
    fed.iter().map(|(k, v)| (k.clone(), Some(*v))).collect()
}

/// Every mote of `fed`, any pose counting.
fn any_pose(fed: &BTreeMap<String, u32>) -> BTreeMap<String, Option<u32>> {
    fed.keys().map(|k| (k.clone(), None)).collect()
}

async fn shutdown(daemon: lighthoused::Daemon) -> lighthoused::StatsSnapshot {
    tokio::time::timeout(Duration::from_secs(10), daemon.shutdown())
        .await
        .expect("shutdown timed out")
        .expect("clean shutdown")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn garbage_and_bit_flips_are_counted_then_the_stream_resynchronises() {
    let mut sim = Simulation::new(scenario(2), 11).expect("scenario");
    let mut rig = Rig::new("garbage", &sim).await;
    let daemon = rig.start().await;
    let mut rng = support::Xorshift::new(5);

    // A clean second, then garbage (with frame flags in it) and bit flips, then clean again.
    let _clean = rig.feed(&mut sim, 1.0, |_| {}).await;
    let mut flipped = 0u64;
    let dirty = rig
        .feed(&mut sim, 1.0, |bytes| {
            let mut garbage: Vec<u8> = (0..300).map(|_| rng.byte()).collect();
            garbage[17] = 0x7e;
            garbage[150] = 0x7e;
            garbage[151] = 0x50; // 'P' after a flag: a frame start that fails its CRC
            bytes.splice(0..0, garbage);
            for _ in 0..4 {
                if bytes.is_empty() {
                    break;
                }
                let i = rng.below(bytes.len());
                bytes[i] ^= 1 << rng.below(8);
                flipped += 1;
            }
        })
        .await;
    assert!(flipped > 50, "the dirty second flipped {flipped} bits");
    let (later, _) = rig
        .feed_until(&mut sim, &after_ticks(&dirty), 10, Duration::from_secs(20))
        .await;
    let stats = daemon.stats();
    let motes = support::motes(&later);
    assert_eq!(
        motes.len(),
        2,
        "poses of both motes after the garbage (got {}): {stats:?}",
        later.len()
    );
    let p = &stats.pipeline;
    assert!(
        p.crc_errors > 0,
        "bit flips are counted as CRC errors: {p:?}"
    );
    assert!(
        p.crc_errors + p.framing_errors + p.radio_errors + p.unknown_frames >= 20,
        "every dirty chunk leaves a counted error: {p:?}"
    );
    println!(
        "garbage: crc_errors={} framing_errors={} radio_errors={} unknown_frames={}, {} poses after",
        p.crc_errors,
        p.framing_errors,
        p.radio_errors,
        p.unknown_frames,
        later.len()
    );
    shutdown(daemon).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_closed_and_reopened_pty_is_reconnected() {
    let mut sim = Simulation::new(scenario(2), 12).expect("scenario");
    let mut rig = Rig::new("reopen", &sim).await;
    let daemon = rig.start().await;
    let motes = sim_motes(&sim);
    let (before, first) = rig
        .feed_until(&mut sim, &motes, 5, Duration::from_secs(20))
        .await;
    assert!(!before.is_empty(), "poses before the close");

    rig.pty.close();
    // The daemon notices the hang-up.
    let lost = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            let s = daemon.stats();
            if s.gateways.iter().any(|g| !g.connected && g.failures >= 1) {
                return s;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await
    .expect("the daemon did not notice the closed pty within 10 s");
    // Time passes on the motes while the gateway is unplugged.
    let mut skipped = lighthouse_sim::SimOutput::default();
    sim.run_until(sim.sim_time_s() + 0.5, &mut skipped);

    rig.pty.reopen().expect("reopen");
    let (resumed, _) = rig
        .feed_until(&mut sim, &after_ticks(&first), 10, Duration::from_secs(20))
        .await;
    let stats = daemon.stats();
    assert_eq!(
        support::motes(&resumed).len(),
        2,
        "poses of both motes after the reopen: {stats:?}"
    );
    let gw = &stats.gateways[0];
    assert!(
        gw.opens >= 2,
        "reopened: {gw:?} (when lost: {:?})",
        lost.gateways
    );
    assert!(gw.connected, "{gw:?}");
    shutdown(daemon).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_mote_cap_evicts_and_bounds_the_table() {
    const CAP: usize = 3;
    let mut sim = Simulation::new(scenario(10), 13).expect("scenario");
    let mut rig = Rig::new("cap", &sim).await;
    rig.setup.max_motes = CAP;
    let daemon = rig.start().await;
    let mut peak = 0usize;
    let end = sim.sim_time_s() + 2.0;
    while sim.sim_time_s() < end {
        rig.feed(&mut sim, 0.1, |_| {}).await;
        peak = peak.max(daemon.stats().motes);
    }
    let stats = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            let s = daemon.stats();
            peak = peak.max(s.motes);
            if s.pipeline.evictions > 0 && s.pipeline.bytes as usize > 0 {
                return s;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await
    .expect("no eviction within 10 s with 10 motes and a cap of 3");
    assert!(peak <= CAP, "the table held {peak} motes, cap {CAP}");
    assert!(stats.motes <= CAP, "{stats:?}");
    assert!(
        stats.pipeline.motes_added >= 10,
        "every mote was seen: {stats:?}"
    );
    assert!(
        stats.pipeline.evictions >= stats.pipeline.motes_added - CAP as u64,
        "each mote beyond the cap evicted one: {stats:?}"
    );
    println!(
        "mote cap {CAP}: {} motes added, {} evictions, peak table {peak}",
        stats.pipeline.motes_added, stats.pipeline.evictions
    );
    shutdown(daemon).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_queryable_gives_a_late_joiner_every_motes_current_pose() {
    const MOTES: usize = 3;
    let mut sim = Simulation::new(scenario(MOTES), 14).expect("scenario");
    let mut rig = Rig::new("late", &sim).await;
    let daemon = rig.start().await;
    let motes = sim_motes(&sim);
    let (live, fed) = rig
        .feed_until(&mut sim, &motes, 5, Duration::from_secs(20))
        .await;
    let expected: BTreeSet<String> = fed.keys().cloned().collect();
    assert_eq!(support::motes(&live), expected);
    // Let the daemon drain: the latest pose it holds is then the last one published.
    let mut live = live;
    live.extend(
        support::collect_until_quiet(
            &rig.subscriber,
            &rig.schema,
            Duration::from_millis(500),
            Duration::from_secs(15),
        )
        .await,
    );

    let replies = tokio::time::timeout(Duration::from_secs(10), async {
        rig.session
            .get("lighthouse/mote/*/pose")
            .timeout(Duration::from_secs(5))
            .await
            .expect("get")
    })
    .await
    .expect("get timed out");
    let mut answered = Vec::new();
    while let Ok(Ok(reply)) =
        tokio::time::timeout(Duration::from_secs(6), replies.recv_async()).await
    {
        let sample = reply.result().expect("an ok reply");
        answered.push(support::pose_of_sample(sample, &rig.schema));
    }
    assert_eq!(
        support::motes(&answered),
        expected,
        "the query answers one current pose per mote"
    );
    assert_eq!(answered.len(), MOTES, "exactly one reply per mote");
    // The liveliness tokens tell a late joiner which motes are active.
    let tokens = tokio::time::timeout(
        Duration::from_secs(10),
        rig.session
            .liveliness()
            .get("lighthouse/mote/*/alive")
            .timeout(Duration::from_secs(3)),
    )
    .await
    .expect("liveliness get timed out")
    .expect("liveliness get");
    let mut alive = BTreeSet::new();
    while let Ok(Ok(reply)) =
        tokio::time::timeout(Duration::from_secs(4), tokens.recv_async()).await
    {
        let sample = reply.result().expect("a token");
        let key = sample.key_expr().as_str();
        alive.insert(
            support::mote_of_key(key)
                .unwrap_or_else(|| panic!("token on {key}"))
                .to_owned(),
        );
    }
    assert_eq!(alive, expected, "one liveliness token per active mote");

    // Each answer is that mote's latest published pose.
    let all = live;
    // Each answer is the mote's current pose: never older than any pose this subscriber saw
    // (Zenoh may have dropped later ones on the way, by design), and the same when asked again
    // now that the stream is quiet.
    let again = tokio::time::timeout(Duration::from_secs(10), async {
        let replies = rig
            .session
            .get("lighthouse/mote/*/pose")
            .timeout(Duration::from_secs(5))
            .await
            .expect("get");
        let mut seqs = BTreeMap::new();
        while let Ok(reply) = replies.recv_async().await {
            let sample = reply.result().expect("an ok reply");
            let pose = support::pose_of_sample(sample, &rig.schema);
            seqs.insert(pose.mote, pose.json["seq"].as_u64());
        }
        seqs
    })
    .await
    .expect("second get timed out");
    for reply in &answered {
        let newest = all
            .iter()
            .filter(|p| p.mote == reply.mote)
            .map(|p| p.json["seq"].as_u64().unwrap_or(0))
            .max()
            .expect("published poses of the mote");
        let seq = reply.json["seq"].as_u64().expect("seq");
        assert!(
            seq >= newest,
            "the reply for {} (seq {seq}) is older than a published pose (seq {newest})",
            reply.mote
        );
        assert_eq!(
            again.get(&reply.mote),
            Some(&Some(seq)),
            "the current pose of {} is stable once the stream is quiet",
            reply.mote
        );
    }
    shutdown(daemon).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn publishing_resumes_when_the_zenoh_peer_goes_away_and_comes_back() {
    let mut sim = Simulation::new(scenario(2), 15).expect("scenario");
    let mut rig = Rig::new("zenoh-back", &sim).await;
    let daemon = rig.start().await;
    let motes = sim_motes(&sim);
    let (before, _) = rig
        .feed_until(&mut sim, &motes, 3, Duration::from_secs(20))
        .await;
    assert_eq!(
        support::motes(&before).len(),
        2,
        "poses before the peer leaves"
    );

    // The subscriber's peer (the daemon's only connection) goes away ...
    rig.session.close().await.expect("close the test session");
    // ... the gateway keeps talking: the daemon must keep reading (nothing stalls on Zenoh).
    let gone = rig.feed(&mut sim, 1.0, |_| {}).await;
    let read_while_gone = daemon.stats().pipeline.decoded_reports;

    // ... and comes back on the same endpoint.
    rig.session = tokio::time::timeout(
        Duration::from_secs(10),
        zenoh::reopen_listening_session(rig.setup.zenoh_port),
    )
    .await
    .expect("reopening the test session timed out");
    rig.subscriber = rig
        .session
        .declare_subscriber("lighthouse/mote/*/pose")
        .with(::zenoh::handlers::FifoChannel::new(1 << 16))
        .await
        .expect("subscriber");
    // Zenoh retries the connect endpoint with a backoff of a few seconds: feed until it did.
    let (after, _) = rig
        .feed_until(&mut sim, &after_ticks(&gone), 1, Duration::from_secs(20))
        .await;
    let stats = daemon.stats();
    assert!(read_while_gone > 0, "{stats:?}");
    assert_eq!(
        support::motes(&after).len(),
        2,
        "poses of both motes once the peer is back (got {}): {stats:?}",
        after.len()
    );
    println!(
        "zenoh peer back: {} poses after reconnecting; publish errors {}",
        after.len(),
        stats.publish_errors
    );
    shutdown(daemon).await;
}

/// One legacy report as a whole `'P'` gateway frame (9-byte PSDU plus two FCS slots).
fn legacy_frame(lighthouse: u8, sync_ticks: u32, laser_ticks: u32) -> Vec<u8> {
    use lighthouse_proto::legacy::{LegacyPacket, LegacyRepr, PACKET_LEN};
    let repr = LegacyRepr {
        lighthouse,
        axis: lighthouse_proto::Axis::Azimuth,
        sync_ticks,
        laser_ticks,
    };
    let mut psdu = [0u8; PACKET_LEN + 2];
    repr.emit(&mut LegacyPacket::new_unchecked(&mut psdu[..PACKET_LEN]));
    let mut out = [0u8; 64];
    let n = lighthouse_proto::gateway::encode_sniffer(0x0001, &psdu, 11, &mut out).expect("encode");
    out[..n].to_vec()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn bad_reports_are_counted_and_good_ones_go_on() {
    let mut scenario = scenario(1);
    scenario.firmware.legacy_frames = true;
    let mut sim = Simulation::new(scenario, 16).expect("scenario");
    let mut rig = Rig::new("bad-reports", &sim).await;
    rig.setup.legacy_mote_id = "00000000000000b1".into();
    let daemon = rig.start().await;
    let fed = rig.feed(&mut sim, 1.0, |_| {}).await;
    let tick = *fed.values().next().expect("a mote's tick");
    let hz = rig.setup.tick_hz;
    let deg = |d: f64| (d / 360.0 / 60.0 * hz) as u32;

    let before = daemon.stats().pipeline;
    let mut bad = Vec::new();
    // A framed report (a real 802.15.4 data frame) from a lighthouse without a pose (3 of 2).
    let mac = lighthouse_proto::mac::Repr::broadcast_data(0xCAFE, 0x00000000000000b2, 7);
    let report = lighthouse_proto::report::Record::Report(lighthouse_proto::report::ReportRepr {
        lighthouse: 3,
        axis: lighthouse_proto::Axis::Azimuth,
        sync_ticks: tick,
        sweep_ticks: deg(90.0),
        ootx_bit: None,
    });
    let mut psdu = [0u8; 127];
    let (len, written) =
        lighthouse_proto::radio::framed::emit_batch(&mac, &[report], &mut psdu).expect("emit");
    assert_eq!(written, 1);
    let mut out = [0u8; 300];
    let n = lighthouse_proto::gateway::encode_sniffer(0x0001, &psdu[..len], 11, &mut out)
        .expect("encode");
    bad.extend_from_slice(&out[..n]);
    // A sweep of 200 degrees: no such angle.
    bad.extend(legacy_frame(0, tick + 20, tick + 20 + deg(200.0)));
    // A laser before its sync: the sweep wraps to an impossible value.
    bad.extend(legacy_frame(1, tick + 30, tick + 29));
    // A 'P' frame whose PSDU is no radio frame we know (5 bytes).
    let mut out = [0u8; 64];
    let n = lighthouse_proto::gateway::encode_sniffer(0x0001, &[1, 2, 3, 4, 5], 11, &mut out)
        .expect("encode");
    bad.extend_from_slice(&out[..n]);
    // A status frame: counted as not a sniffed frame.
    let n = lighthouse_proto::gateway::encode_frame(b'S', &[&[0, 1, 2]], true, &mut out)
        .expect("encode");
    bad.extend_from_slice(&out[..n]);
    tokio::time::timeout(Duration::from_secs(10), rig.pty.write_all(&bad))
        .await
        .expect("pty write timed out")
        .expect("pty write");

    let legacy_mote = BTreeMap::from([("00000000000000b1".to_string(), Some(tick + 30))]);
    let (later, _) = rig
        .feed_until(&mut sim, &legacy_mote, 5, Duration::from_secs(20))
        .await;
    let p = daemon.stats().pipeline;
    assert!(
        later.len() >= 5,
        "good reports after the bad ones still give poses: {p:?}"
    );
    assert!(
        p.invalid_angles >= before.invalid_angles + 2,
        "200 deg and the wrapped sweep: {p:?}"
    );
    assert!(p.radio_errors > before.radio_errors, "a 5-byte PSDU: {p:?}");
    assert!(
        p.bad_lighthouse > before.bad_lighthouse,
        "lighthouse index 3: {p:?}"
    );
    assert!(
        p.unknown_frames > before.unknown_frames,
        "a status frame: {p:?}"
    );
    shutdown(daemon).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_recorded_capture_replays_to_the_same_fixes() {
    let mut sim = Simulation::new(scenario(2), 18).expect("scenario");
    let mut rig = Rig::new("record", &sim).await;
    let capture = rig.pty.dir().join("capture.bin");
    rig.setup.record = Some(capture.clone());
    rig.setup.max_angle_age_ms = 0.0;
    let daemon = rig.start().await;
    let fed = rig.feed(&mut sim, 1.0, |_| {}).await;
    let _ = rig
        .poses_after(&any_pose(&fed), 5, Duration::from_secs(10))
        .await;
    let _ = support::collect_until_quiet(
        &rig.subscriber,
        &rig.schema,
        Duration::from_millis(300),
        Duration::from_secs(10),
    )
    .await;
    let live = shutdown(daemon).await;
    let recorded = std::fs::read(&capture).expect("the capture file");
    assert_eq!(
        recorded.len() as u64,
        live.pipeline.bytes,
        "every byte read is recorded"
    );

    // The capture through the daemon's own [replay] source, as fast as possible.
    let q = |p: &std::path::Path| serde_json::to_string(&p.display().to_string()).expect("json");
    let config = lighthoused::Config::from_toml_str(&format!(
        r#"source = "replay"
poses = {poses}
[replay]
capture = {capture}
speed = 0.0
exit_at_end = false
[tracking]
tracker = "fresh-dlt"
max_angle_age_ms = 0.0
[zenoh]
mode = "peer"
connect = ["tcp/127.0.0.1:{port}"]
multicast_scouting = false
[log]
summary_interval_s = 0.0
"#,
        poses = q(&rig.setup.poses),
        capture = q(&capture),
        port = rig.setup.zenoh_port,
    ))
    .expect("replay config");
    let replay = tokio::time::timeout(Duration::from_secs(10), lighthoused::Daemon::start(config))
        .await
        .expect("daemon start timed out")
        .expect("daemon start");
    let done = tokio::time::timeout(Duration::from_secs(15), async {
        loop {
            let s = replay.stats();
            if s.sources_done && s.pipeline.bytes == live.pipeline.bytes {
                return s;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await
    .expect("the capture replay did not finish within 15 s");
    let (a, b) = (&live.pipeline, &done.pipeline);
    assert_eq!(
        (a.frames, a.decoded_reports, a.measurements, a.fixes),
        (b.frames, b.decoded_reports, b.measurements, b.fixes),
        "the replayed capture decodes and tracks exactly as the live stream"
    );
    println!(
        "capture: {} bytes, {} frames, {} fixes live and replayed",
        recorded.len(),
        b.frames,
        b.fixes
    );
    shutdown(replay).await;
}
