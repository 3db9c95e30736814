//! Tests of the running daemon with a real Zenoh session on loopback (multicast scouting off):
//! poses published live, the latest-pose queryable, liveliness tokens, status samples, clean
//! shutdown with the final counters. The source is a paced replay of a capture written by the
//! test, so the same decode path as a serial gateway runs.
#![allow(clippy::field_reassign_with_default)]
use std::time::Duration;

use zenoh::Wait;

use crate::config::{Config, SourceKind};
use crate::pipeline::tests::{POINT_1, POINT_2, POSES_JSON, SLOT_TICKS, dist, round};
use crate::sample::PoseSample;
use crate::{Daemon, StatsSnapshot};

/// A fresh temporary directory for one test.
fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("lighthoused-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Three motes (two at POINT_1, one at POINT_2), `rounds` rounds of four reports each.
fn capture(rounds: u32) -> Vec<u8> {
    capture_rounds(0..rounds)
}

fn capture_rounds(rounds: std::ops::Range<u32>) -> Vec<u8> {
    let mut bytes = Vec::new();
    for r in rounds {
        let sync0 = 2_000_000 + r * 4 * SLOT_TICKS;
        bytes.extend(round(0x11, r as u8, sync0, POINT_1));
        bytes.extend(round(0x22, r as u8, sync0 + 3, POINT_1));
        bytes.extend(round(0x33, r as u8, sync0 + 9, POINT_2));
    }
    bytes
}

/// A capture replay at `speed` that keeps the daemon up at the end, `latest` tracker at a fixed
/// rate, listening on `port` with scouting off.
fn replay_config(
    capture: std::path::PathBuf,
    poses: std::path::PathBuf,
    port: u16,
    daemon_id: &str,
    speed: f64,
) -> Config {
    let mut config = Config::default();
    config.source = SourceKind::Replay;
    config.poses = Some(poses);
    config.replay.capture = Some(capture);
    config.replay.speed = speed;
    config.replay.exit_at_end = false;
    config.tracking.tracker = lighthouse_track::TrackerKind::Latest;
    config.tracking.clock = crate::config::ClockMode::Fixed;
    config.zenoh.listen = vec![format!("tcp/127.0.0.1:{port}")];
    config.zenoh.multicast_scouting = Some(false);
    config.zenoh.daemon_id = Some(daemon_id.into());
    config
}

fn subscriber_session(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .unwrap();
    c.insert_json5("listen/endpoints", "[]").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    zenoh::open(c).wait().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn publishes_poses_answers_queries_and_declares_liveliness() {
    let dir = temp_dir("zenoh");
    let capture_path = dir.join("capture.raw");
    // ~140 bytes a round of three frames; at 11.5 kB/s (115200 baud) 400 rounds last ~5 s.
    std::fs::write(&capture_path, capture(400)).unwrap();
    let poses_path = dir.join("poses.json");
    std::fs::write(&poses_path, POSES_JSON).unwrap();
    let port = free_port();
    let mut config = replay_config(capture_path, poses_path, port, "test", 1.0);
    config.log.status_interval_s = 0.2;

    let daemon = Daemon::start(config).await.unwrap();
    let session = subscriber_session(port);
    let poses = session
        .declare_subscriber("lighthouse/mote/*/pose")
        .wait()
        .unwrap();
    let status = session
        .declare_subscriber("lighthouse/daemon/test/status")
        .wait()
        .unwrap();

    // Live poses: wait for samples of all three motes.
    let mut seen = std::collections::BTreeSet::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    while seen.len() < 3 {
        let sample = tokio::time::timeout_at(deadline, poses.recv_async())
            .await
            .expect("poses of three motes within 20 s")
            .unwrap();
        let pose: PoseSample = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
        assert_eq!(
            sample.key_expr().as_str(),
            format!("lighthouse/mote/{}/pose", pose.mote)
        );
        assert_eq!(sample.encoding(), &zenoh::bytes::Encoding::APPLICATION_JSON);
        let truth = if pose.mote.to_string().ends_with("33") {
            POINT_2
        } else {
            POINT_1
        };
        assert!(dist(pose.position_m, truth) < 1e-3, "{pose:?}");
        seen.insert(pose.mote);
    }

    // A late query gets the latest pose of every matching mote at once.
    let replies = session.get("lighthouse/mote/*/pose").wait().unwrap();
    let mut answered = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        let sample = reply.result().unwrap();
        let pose: PoseSample = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
        answered.push(pose.mote.to_string());
    }
    answered.sort();
    assert_eq!(
        answered,
        vec!["0000000000000011", "0000000000000022", "0000000000000033"]
    );
    // A narrower key expression matches one mote only.
    let replies = session
        .get("lighthouse/mote/0000000000000022/pose")
        .wait()
        .unwrap();
    let mut count = 0;
    while let Ok(reply) = replies.recv_async().await {
        assert!(reply.result().is_ok());
        count += 1;
    }
    assert_eq!(count, 1);

    // One liveliness token per active mote.
    let tokens = session
        .liveliness()
        .get("lighthouse/alive/*")
        .wait()
        .unwrap();
    let mut alive = Vec::new();
    while let Ok(reply) = tokens.recv_async().await {
        alive.push(reply.result().unwrap().key_expr().to_string());
    }
    alive.sort();
    assert_eq!(alive.len(), 3, "{alive:?}");
    assert_eq!(alive[0], "lighthouse/alive/0000000000000011");

    // Status samples carry the counters. (The subscriber's queue may still hold one sent
    // before the first report was decoded: take the samples in order until a later one.)
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    let snapshot = loop {
        let sample = tokio::time::timeout_at(deadline, status.recv_async())
            .await
            .expect("a status sample with decoded reports within 5 s")
            .unwrap();
        let snapshot: StatsSnapshot = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
        assert_eq!(snapshot.gateways.len(), 1);
        if snapshot.pipeline.decoded_reports > 0 {
            break snapshot;
        }
    };
    assert!(snapshot.pipeline.decoded_reports > 0);

    let live = daemon.stats();
    assert_eq!(live.motes, 3);
    let stats = daemon.shutdown().await.unwrap();
    assert!(stats.pipeline.fixes >= live.pipeline.fixes);
    assert_eq!(stats.pipeline.crc_errors, 0);
    assert!(stats.published > 0);
    assert!(stats.queries >= 2);

    // After shutdown the tokens are gone.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let tokens = session
        .liveliness()
        .get("lighthouse/alive/*")
        .wait()
        .unwrap();
    let mut left = 0;
    while tokens.recv_async().await.is_ok() {
        left += 1;
    }
    assert_eq!(left, 0);
    session.close().wait().unwrap();
    let _ = std::fs::remove_dir_all(dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fast_replay_runs_to_the_end_and_exits() {
    let dir = temp_dir("fast");
    let capture_path = dir.join("capture.raw");
    // Garbage between two frames and a bit flip inside the next one: counted, then
    // resynchronised; exactly one frame (four reports) is lost.
    let mut bytes = capture_rounds(0..25);
    bytes.extend_from_slice(&[0x7e, 0x01, 0x02, 0x7e, 0xff, 0x00]);
    let flip_at = bytes.len() + 20;
    bytes.extend(capture_rounds(25..50));
    bytes[flip_at] ^= 0x01;
    std::fs::write(&capture_path, &bytes).unwrap();
    let poses_path = dir.join("poses.json");
    std::fs::write(&poses_path, POSES_JSON).unwrap();
    let mut config = Config::default();
    config.poses = Some(poses_path);
    config.replay.capture = Some(capture_path);
    config.replay.speed = 0.0;
    config.tracking.tracker = lighthouse_track::TrackerKind::Latest;
    config.tracking.clock = crate::config::ClockMode::Fixed;
    config.zenoh.listen = vec![format!("tcp/127.0.0.1:{}", free_port())];
    config.zenoh.multicast_scouting = Some(false);
    // `run` returns by itself at the end of the replay (exit_at_end).
    let stats = tokio::time::timeout(
        Duration::from_secs(30),
        crate::run(config, std::future::pending::<()>()),
    )
    .await
    .expect("the replay ends")
    .unwrap();
    assert!(stats.sources_done);
    assert_eq!(stats.pipeline.decoded_reports, 3 * 50 * 4 - 4);
    assert!(stats.pipeline.crc_errors + stats.pipeline.framing_errors >= 1);
    assert_eq!(stats.pipeline.bytes, bytes.len() as u64);
    let _ = std::fs::remove_dir_all(dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn startup_errors_name_the_problem() {
    let mut config = Config::default();
    config.source = SourceKind::Replay;
    config.poses = Some("/nonexistent/lighthouses.json".into());
    config.replay.capture = Some("/nonexistent/capture.raw".into());
    let err = Daemon::start(config)
        .await
        .err()
        .expect("a missing poses file fails");
    assert!(
        format!("{err:#}").contains("/nonexistent/lighthouses.json"),
        "{err:#}"
    );
}

/// 1 M mote appearances (a liveliness token declared, a pose, angles and status put, the token
/// undeclared) through the daemon's own outlets on its real session, with a subscriber peer
/// connected. The daemon once declared publishers per mote, and Zenoh 1.10's 16-bit
/// key-expression ids wrapped after ~65 k declarations: publishing died after ~24 k
/// appearances (issue 10). Here: a 2,000-mote population churning 500 times over, plus 1,000
/// addresses beyond `zenoh.liveliness_max_keys` (tracked without a token). After the churn the
/// genuine motes' poses, angles and status still arrive, the queryable answers, and liveliness
/// shows exactly the tracked motes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_million_mote_appearances_leave_publishing_working() {
    const POPULATION: u64 = 2_000;
    const APPEARANCES: u64 = 1_000_000;
    const KEYS: usize = 2_003;
    let dir = temp_dir("soak");
    let capture_path = dir.join("capture.raw");
    std::fs::write(&capture_path, capture(40)).unwrap();
    let poses_path = dir.join("poses.json");
    std::fs::write(&poses_path, POSES_JSON).unwrap();
    let port = free_port();
    let mut config = replay_config(capture_path, poses_path, port, "soak", 0.0);
    // the 3 genuine motes and the population
    config.zenoh.liveliness_max_keys = KEYS;
    let daemon = Daemon::start(config).await.unwrap();
    let session = subscriber_session(port);
    // Counts what arrives during the churn without ever blocking the session.
    let counted = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let count = counted.clone();
    let counter = session
        .declare_subscriber("lighthouse/**")
        .callback(move |_| {
            count.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        })
        .wait()
        .unwrap();
    tokio::time::timeout(Duration::from_secs(20), daemon.sources_finished())
        .await
        .expect("the replay ends");
    assert_eq!(daemon.stats().motes, 3);

    let outlets = daemon.connection.outlets().unwrap();
    let started = std::time::Instant::now();
    let churn = tokio::task::spawn_blocking(move || {
        let mote = |i: u64| crate::MoteId::Extended(0x7000_0000_0000_0000 | i);
        for i in 0..APPEARANCES {
            let id = mote(i % POPULATION);
            outlets.add_mote(id).unwrap();
            assert!(outlets.pose(id, b"{}"));
            assert!(outlets.angles(id, b"{}"));
            assert!(outlets.mote_status(id, b"{}"));
            outlets.remove_mote(id);
        }
        // New addresses beyond the token budget: published, no token.
        for i in 0..1_000 {
            let id = mote(POPULATION + i);
            outlets.add_mote(id).unwrap();
            assert!(outlets.pose(id, b"{}"));
            outlets.remove_mote(id);
        }
        outlets
            .tokens_refused
            .load(std::sync::atomic::Ordering::Relaxed)
    });
    let refused = churn.await.unwrap();
    let received = counted.load(std::sync::atomic::Ordering::Relaxed);
    eprintln!(
        "{APPEARANCES} appearances of {POPULATION} motes + 1000 beyond the token budget in \
         {:.1} s, {received} samples and token events received meanwhile",
        started.elapsed().as_secs_f64()
    );
    assert_eq!(refused, 1_000);
    assert!(received > 0);

    // The genuine motes again, through the engine's own path: poses, angles, status arrive.
    counter.undeclare().wait().unwrap();
    let all = session.declare_subscriber("lighthouse/**").wait().unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    {
        let mut collected = crate::collect::Collected::new(true);
        let mut p = daemon.shared.pipeline();
        let bytes = capture_rounds(40..45);
        p.push(0, &bytes, super::sources::unix_ns(), &mut collected);
        p.mote_statuses(super::sources::unix_ns(), &mut collected);
        drop(p);
        collected.publish(&daemon.connection.outlets().unwrap(), &daemon.shared);
    }
    let mut kinds = std::collections::BTreeSet::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while kinds.len() < 3 {
        let sample = tokio::time::timeout_at(deadline, all.recv_async())
            .await
            .expect("pose, angles and status of the genuine motes after the churn")
            .unwrap();
        let key = sample.key_expr().as_str().to_string();
        if key.starts_with("lighthouse/mote/00000000000000") {
            kinds.insert(key.rsplit('/').next().unwrap().to_string());
        }
    }
    assert_eq!(
        kinds.into_iter().collect::<Vec<_>>(),
        ["angles", "pose", "status"]
    );
    let replies = session.get("lighthouse/mote/*/pose").wait().unwrap();
    let mut answered = 0;
    while let Ok(reply) = replies.recv_async().await {
        let _: PoseSample =
            serde_json::from_slice(&reply.result().unwrap().payload().to_bytes()).unwrap();
        answered += 1;
    }
    assert_eq!(answered, 3);
    let tokens = session
        .liveliness()
        .get("lighthouse/alive/*")
        .wait()
        .unwrap();
    let mut alive = 0;
    while tokens.recv_async().await.is_ok() {
        alive += 1;
    }
    assert_eq!(alive, 3, "only the tracked motes' tokens are left");
    let stats = daemon.shutdown().await.unwrap();
    assert_eq!(stats.publish_errors, 0);
    assert_eq!(stats.liveliness_refused, 1_000);
    session.close().wait().unwrap();
    let _ = std::fs::remove_dir_all(dir);
}

/// Issue 14: a poses file's `angle_noise` gives the trackers both parts of the calibration's
/// noise, the residuals (start and floor) and their sample-to-sample part (which decides whether
/// the steady motion model may adapt).
#[test]
fn the_poses_files_noise_reaches_the_trackers_with_its_jitter() {
    let dir = temp_dir("poses-noise");
    let path = dir.join("poses.json");
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/reference/take5_lighthouses_noise.json"),
    )
    .unwrap();
    std::fs::write(&path, text).unwrap();
    let (poses, _, (noise, jitter)) = super::load_poses(&path).unwrap();
    assert_eq!(poses.len(), 2);
    assert_eq!(noise.len(), 2);
    let (noise_a, jitter_a) = (noise[0].unwrap(), jitter[0].unwrap());
    assert!((noise_a[0] - 0.5546).abs() < 1e-3, "{noise_a:?}");
    assert!((jitter_a[0] - 0.0667).abs() < 1e-3, "{jitter_a:?}");
    let mut ekf = lighthouse_track::EkfConfig::default();
    ekf.apply_file_noise(&noise);
    ekf.apply_file_jitter(&jitter);
    assert_eq!(ekf.noise_floor_deg.unwrap()[0], noise_a);
    assert_eq!(ekf.noise_jitter_deg.unwrap()[0], jitter_a);
    let _ = std::fs::remove_dir_all(&dir);
}
