//! Fault tests: garbage and bit flips in the byte stream, the pty closed and reopened, SIGTERM
//! to the real binary under load, the mote cap, bad configurations, the late-joiner query.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

use lighthouse_sim::Simulation;

use crate::sim_serial::scenario;
use crate::support::daemon::{self, ReplayInput, shutdown};
use crate::support::{self, rig::Rig, zenoh};

/// Feeds `sim` until every one of its motes (by its EUI-64) has `n` poses, any pose counting,
/// at most 20 s (see [`Rig::feed_until`]).
async fn feed_until_every_mote(
    rig: &mut Rig,
    sim: &mut Simulation,
    n: usize,
) -> (Vec<support::Pose>, BTreeMap<String, u32>) {
    let motes = sim
        .motes()
        .map(|m| (format!("{:016x}", m.address), None))
        .collect();
    rig.feed_until(sim, &motes, n, Duration::from_secs(20))
        .await
}

/// Every mote of `fed`, with the tick after which its poses count.
fn after_ticks(fed: &BTreeMap<String, u32>) -> BTreeMap<String, Option<u32>> {
    fed.iter().map(|(k, v)| (k.clone(), Some(*v))).collect()
}

/// Every mote of `fed`, any pose counting.
fn any_pose(fed: &BTreeMap<String, u32>) -> BTreeMap<String, Option<u32>> {
    fed.keys().map(|k| (k.clone(), None)).collect()
}

/// A simulation of `motes` motes (seed `seed`), its rig named `name`, and the daemon started
/// on the rig's default setup.
async fn started(name: &str, motes: usize, seed: u64) -> (Simulation, Rig, lighthoused::Daemon) {
    let sim = Simulation::new(scenario(motes), seed).expect("scenario");
    let rig = Rig::new(name, &sim).await;
    let daemon = rig.start().await;
    (sim, rig, daemon)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn garbage_and_bit_flips_are_counted_then_the_stream_resynchronises() {
    let (mut sim, mut rig, daemon) = started("garbage", 2, 11).await;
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
    let (mut sim, mut rig, daemon) = started("reopen", 2, 12).await;
    let (before, first) = feed_until_every_mote(&mut rig, &mut sim, 5).await;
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
    let (mut sim, mut rig, daemon) = started("late", MOTES, 14).await;
    let (live, fed) = feed_until_every_mote(&mut rig, &mut sim, 5).await;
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
            .get("lighthouse/alive/*")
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
            key.strip_prefix("lighthouse/alive/")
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
    let (mut sim, mut rig, daemon) = started("zenoh-back", 2, 15).await;
    let (before, _) = feed_until_every_mote(&mut rig, &mut sim, 3).await;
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
    rig.subscriber = zenoh::pose_subscriber(&rig.session).await;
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
    rig.pty.write_bounded(&bad).await;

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
    let config = daemon::replay_config(
        &rig.setup.poses,
        ReplayInput::Capture(&capture),
        "fresh-dlt",
        rig.setup.zenoh_port,
    );
    let replay = daemon::start(config).await;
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
