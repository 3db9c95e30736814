//! The daemon's roles in one process each, without namespaces (what runs anywhere): a
//! forwarder on the built-in simulator and a tracker on its frames give poses; a daemon in
//! client mode with no router starts, runs its simulator, drops and counts what it cannot put,
//! and publishes once a router comes up (the Zenoh router-mode session of this process).

use std::time::Duration;

use lighthoused::config::Role;

use crate::support::schema::PoseSchema;
use crate::support::{collect_poses, daemon, motes, scratch_dir, zenoh};

fn peer(config: &mut lighthoused::Config, listen: &[String], connect: &[String]) {
    config.zenoh.mode = Some(lighthoused::config::ZenohMode::Peer);
    config.zenoh.multicast_scouting = Some(false);
    config.zenoh.listen = listen.to_vec();
    config.zenoh.connect = connect.to_vec();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_forwarder_and_a_tracker_in_two_daemons_give_poses() {
    let dir = scratch_dir("roles").expect("dir");
    let (p_fwd, p_test) = (zenoh::free_port(), zenoh::free_port());
    let session = zenoh::listening_session(p_test).await;
    let subscriber = zenoh::pose_subscriber(&session).await;

    // The tracker first: it waits for the forwarder's frames.
    let mut forwarder = lighthoused::Config {
        role: Role::Forwarder,
        ..Default::default()
    };
    peer(&mut forwarder, &[zenoh::endpoint(p_fwd)], &[]);
    let sim =
        lighthouse_sim::Simulation::new(lighthouse_sim::Scenario::default_demo(), 1).expect("demo");
    let poses = dir.join("poses.json");
    daemon::write_poses(&poses, sim.station_poses());
    let mut tracker = lighthoused::Config {
        role: Role::Tracker,
        poses: Some(poses),
        ..Default::default()
    };
    tracker.tracker.forwarders = vec!["sim".into()];
    peer(
        &mut tracker,
        &[],
        &[zenoh::endpoint(p_fwd), zenoh::endpoint(p_test)],
    );
    let fwd = lighthoused::Forwarder::start(forwarder)
        .await
        .expect("forwarder");
    let trk = daemon::start(tracker).await;
    let got = collect_poses(
        &subscriber,
        &PoseSchema::load(),
        Duration::from_secs(20),
        |p| motes(p).len() >= 3 && p.len() >= 100,
    )
    .await;
    assert!(motes(&got).len() >= 3, "poses of {:?}", motes(&got));
    let stats = trk.stats();
    assert_eq!(stats.role, "tracker");
    assert!(stats.pipeline.forwarded_frames > 0);
    assert_eq!(stats.pipeline.forwarded_malformed, 0);
    let gateways = fwd.stats();
    assert_eq!(gateways[0].name, "sim");
    assert!(gateways[0].forwarded > 0, "{gateways:?}");
    let _ = daemon::shutdown(trk).await;
    let end = fwd.shutdown().await.expect("forwarder shutdown");
    assert_eq!(end[0].forward_dropped, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn client_mode_without_a_router_runs_and_publishes_once_one_is_up() {
    let port = zenoh::free_port();
    let mut config = lighthoused::Config::default();
    config.zenoh.mode = Some(lighthoused::config::ZenohMode::Client);
    config.zenoh.connect = vec![zenoh::endpoint(port)];
    config.zenoh.multicast_scouting = Some(false);
    config.zenoh.connect_retry_initial_ms = 100;
    config.zenoh.connect_retry_max_ms = 400;
    let daemon = daemon::start(config).await;
    // Its simulator runs: motes tracked, samples dropped and counted, not connected.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    while daemon.stats().unconnected_dropped == 0 && tokio::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let before = daemon.stats();
    assert!(!before.zenoh_connected);
    assert!(before.unconnected_dropped > 0, "{before:?}");
    assert!(before.pipeline.fixes > 0);

    // A router on its port (a router-mode session of this process), a subscriber on it.
    let mut rc = ::zenoh::Config::default();
    rc.insert_json5("mode", "\"router\"").unwrap();
    rc.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    rc.insert_json5(
        "listen/endpoints",
        &serde_json::to_string(&[zenoh::endpoint(port)]).unwrap(),
    )
    .unwrap();
    let router = ::zenoh::open(rc).await.expect("router");
    let subscriber = zenoh::pose_subscriber(&router).await;
    let got = collect_poses(
        &subscriber,
        &PoseSchema::load(),
        Duration::from_secs(20),
        |p| !p.is_empty(),
    )
    .await;
    assert!(!got.is_empty(), "no pose after the router came up");
    assert!(daemon.stats().zenoh_connected);
    let _ = daemon::shutdown(daemon).await;
    let _ = router.close().await;
}
