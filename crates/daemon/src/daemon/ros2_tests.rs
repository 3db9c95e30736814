//! Tests of the ROS 2 outlet in a running daemon (`[ros2]` on, a real Zenoh session on
//! loopback): the data keys, the attachments (sequence from 1, the GID of the publisher's
//! token), the CDR poses, the node and publisher liveliness tokens, the token cap and a mote
//! that comes back.
#![allow(clippy::field_reassign_with_default)]
use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

use zenoh::Wait;
use zenoh::sample::SampleKind;

use crate::config::{ClockMode, Config, Ros2Config, SourceKind};
use crate::pipeline::tests::{POINT_1, POINT_2, POSES_JSON, SLOT_TICKS, dist, round};
use crate::{Daemon, MoteId, ros2};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A received ROS 2 sample: key, payload, attachment.
type Received = (String, Vec<u8>, Vec<u8>);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ros2_poses_carry_rmw_zenoh_keys_attachments_and_tokens() {
    let dir = std::env::temp_dir().join(format!("lighthoused-ros2-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut bytes = Vec::new();
    for r in 0..150u32 {
        let sync0 = 2_000_000 + r * 4 * SLOT_TICKS;
        bytes.extend(round(0x11, r as u8, sync0, POINT_1));
        bytes.extend(round(0x33, r as u8, sync0 + 9, POINT_2));
    }
    std::fs::write(dir.join("capture.raw"), bytes).unwrap();
    std::fs::write(dir.join("poses.json"), POSES_JSON).unwrap();
    let port = free_port();
    let mut config = Config::default();
    config.source = SourceKind::Replay;
    config.poses = Some(dir.join("poses.json"));
    config.replay.capture = Some(dir.join("capture.raw"));
    config.replay.speed = 1.0;
    config.replay.exit_at_end = false;
    config.tracking.tracker = lighthouse_track::TrackerKind::Latest;
    config.tracking.clock = ClockMode::Fixed;
    config.zenoh.listen = vec![format!("tcp/127.0.0.1:{port}")];
    config.zenoh.multicast_scouting = Some(false);
    // two genuine motes, then two added by hand: the third distinct one gets no token
    config.zenoh.liveliness_max_keys = 3;
    config.ros2 = Some(Ros2Config {
        domain_id: 7,
        frame_id: "lighthouse_world".into(),
        ..Ros2Config::default()
    });

    // Subscribe before the daemon starts: every sample from the first.
    let listener = free_port();
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5(
        "listen/endpoints",
        &format!("[\"tcp/127.0.0.1:{listener}\"]"),
    )
    .unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    let session = zenoh::open(c).wait().unwrap();
    config.zenoh.connect = vec![format!("tcp/127.0.0.1:{listener}")];
    let data = session.declare_subscriber("7/**").wait().unwrap();
    let tokens = session
        .liveliness()
        .declare_subscriber("@ros2_lv/7/**")
        .history(true)
        .wait()
        .unwrap();

    let daemon = Daemon::start(config).await.unwrap();
    let mut received: Vec<Received> = Vec::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    let count = |r: &[Received], mote: &str| r.iter().filter(|s| s.0.contains(mote)).count();
    while count(&received, "mote_0000000000000011") < 10
        || count(&received, "mote_0000000000000033") < 10
    {
        let sample = tokio::time::timeout_at(deadline, data.recv_async())
            .await
            .expect("ROS 2 poses of both motes within 30 s")
            .unwrap();
        received.push((
            sample.key_expr().to_string(),
            sample.payload().to_bytes().to_vec(),
            sample
                .attachment()
                .expect("an attachment")
                .to_bytes()
                .to_vec(),
        ));
    }
    let mut token_keys = BTreeSet::new();
    while let Ok(Some(t)) = tokens.try_recv() {
        assert_eq!(t.kind(), SampleKind::Put);
        token_keys.insert(t.key_expr().to_string());
    }
    let zid = daemon.connection.outlets().unwrap().session_zid();
    let node = ros2::NodeIdentity {
        domain: 7,
        zid,
        node_id: 0,
        name: "lighthoused".into(),
    };
    assert!(token_keys.contains(&node.node_token()), "{token_keys:?}");
    assert_eq!(
        token_keys.len(),
        3,
        "the node and two publishers: {token_keys:?}"
    );

    // Per key: the attachment's sequence counts from 1, its GID is the token's.
    let mut sequences: BTreeMap<String, Vec<i64>> = BTreeMap::new();
    for (key, payload, attachment) in &received {
        let mote: MoteId = key
            .split('/')
            .nth(2)
            .and_then(|t| t.strip_prefix("mote_"))
            .unwrap()
            .parse()
            .unwrap();
        let topic = ros2::topic("lighthouse", mote);
        assert_eq!(key, &ros2::data_key(7, &topic));
        assert_eq!(attachment.len(), ros2::ATTACHMENT_LEN);
        assert_eq!(attachment[16], 16);
        let token = token_keys
            .iter()
            .find(|t| t.contains(&ros2::mangle(&topic)))
            .unwrap_or_else(|| panic!("a publisher token for {topic}: {token_keys:?}"));
        // a replay blocks: advertised keep-all
        assert!(token.ends_with("/::2,:,:,:,,"), "{token}");
        assert_eq!(attachment[17..], ros2::gid(token));
        let seq = i64::from_le_bytes(attachment[..8].try_into().unwrap());
        sequences.entry(key.clone()).or_default().push(seq);
        // The CDR: header, the frame id, the position where the rules put it.
        assert_eq!(payload[..4], ros2::CDR_LE_HEADER);
        assert_eq!(payload.len(), 4 + 32 + 8 * (3 + 4 + 36));
        assert_eq!(&payload[12..16], &17u32.to_le_bytes());
        assert_eq!(&payload[16..33], b"lighthouse_world\0");
        let f = |at: usize| f64::from_le_bytes(payload[at..at + 8].try_into().unwrap());
        let position = [f(36), f(44), f(52)];
        let truth = if key.contains("33/") {
            POINT_2
        } else {
            POINT_1
        };
        assert!(dist(position, truth) < 1e-3, "{position:?}");
        assert_eq!([f(60), f(68), f(76), f(84)], [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(f(92 + 8 * (3 * 6 + 3)), ros2::ROTATION_VARIANCE_RAD2);
    }
    assert_eq!(sequences.len(), 2);
    for (key, seqs) in &sequences {
        let want: Vec<i64> = (1..=seqs.len() as i64).collect();
        assert_eq!(seqs, &want, "{key}");
    }
    // The daemon counts a sample once its put returns, which can be after the subscriber got
    // it: wait (bounded) for the counter to catch up with what was received.
    let mut stats = daemon.stats();
    for _ in 0..50 {
        if stats
            .ros2
            .as_ref()
            .is_some_and(|r| r.published >= received.len() as u64)
        {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
        stats = daemon.stats();
    }
    let r = stats.ros2.expect("ros2 counters");
    assert!(
        r.published >= received.len() as u64,
        "{} published, {} received",
        r.published,
        received.len()
    );
    assert_eq!(
        (r.publish_errors, r.publisher_tokens, r.tokens_refused),
        (0, 2, 0)
    );

    // By hand: a mote that leaves and comes back keeps its GID and its sequence; one more new
    // mote than the cap allows is published without a token.
    let outlets = daemon.connection.outlets().unwrap();
    let (back, beyond) = (MoteId::Extended(0x77), MoteId::Extended(0x78));
    let sent = tokio::task::spawn_blocking(move || {
        outlets.add_mote(back).unwrap();
        outlets.ros2_pose(back, b"a");
        outlets.remove_mote(back);
        outlets.add_mote(back).unwrap();
        outlets.ros2_pose(back, b"b");
        outlets.add_mote(beyond).unwrap();
        outlets.ros2_pose(beyond, b"c");
        outlets.ros2_stats().unwrap()
    })
    .await
    .unwrap();
    assert_eq!((sent.tokens_refused, sent.publisher_tokens), (1, 3));
    let mut by_payload = BTreeMap::new();
    while by_payload.len() < 3 {
        let sample = tokio::time::timeout_at(deadline, data.recv_async())
            .await
            .expect("the hand-made samples")
            .unwrap();
        let payload = sample.payload().to_bytes().to_vec();
        if payload.len() == 1 {
            let a = sample.attachment().unwrap().to_bytes().to_vec();
            by_payload.insert(payload[0], a);
        }
    }
    let seq = |a: &[u8]| i64::from_le_bytes(a[..8].try_into().unwrap());
    assert_eq!((seq(&by_payload[&b'a']), seq(&by_payload[&b'b'])), (1, 2));
    assert_eq!(by_payload[&b'a'][17..], by_payload[&b'b'][17..]);
    assert_eq!(seq(&by_payload[&b'c']), 1);
    assert_ne!(by_payload[&b'c'][17..], by_payload[&b'a'][17..]);

    // Shutdown undeclares every token.
    let _ = daemon.shutdown().await.unwrap();
    let mut gone = BTreeSet::new();
    while let Ok(Some(t)) = tokens.try_recv() {
        match t.kind() {
            SampleKind::Put => token_keys.insert(t.key_expr().to_string()),
            SampleKind::Delete => gone.insert(t.key_expr().to_string()),
        };
    }
    let expected = token_keys;
    assert_eq!(
        expected.len(),
        4,
        "the node and three publishers: {expected:?}"
    );
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while gone != expected {
        let t = tokio::time::timeout_at(deadline, tokens.recv_async())
            .await
            .unwrap_or_else(|_| panic!("tokens undeclared: {gone:?} of {expected:?}"))
            .unwrap();
        if t.kind() == SampleKind::Delete {
            gone.insert(t.key_expr().to_string());
        }
    }
    session.close().wait().unwrap();
    let _ = std::fs::remove_dir_all(dir);
}
