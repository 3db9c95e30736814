//! Zenoh sessions for the tests: peer mode, multicast scouting off, explicit loopback TCP
//! endpoints on ports picked free per test.

use std::time::Duration;

/// A TCP port on 127.0.0.1 that was free a moment ago (bound to port 0, then released).
pub fn free_port() -> u16 {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind 127.0.0.1:0");
    listener.local_addr().expect("local addr").port()
}

/// The Zenoh endpoint `tcp/127.0.0.1:<port>`.
pub fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// A peer-mode config with multicast scouting off and only the given endpoints.
pub fn config(listen: &[String], connect: &[String]) -> zenoh::Config {
    let mut config = zenoh::Config::default();
    let mut set = |key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .unwrap_or_else(|e| panic!("zenoh config {key} = {value}: {e}"));
    };
    set("mode", "\"peer\"".into());
    set("scouting/multicast/enabled", "false".into());
    set("scouting/gossip/enabled", "false".into());
    set(
        "listen/endpoints",
        serde_json::to_string(listen).expect("json"),
    );
    set(
        "connect/endpoints",
        serde_json::to_string(connect).expect("json"),
    );
    config
}

/// Opens the test's own session, listening on `tcp/127.0.0.1:<port>` (the daemon connects
/// to it).
pub async fn listening_session(port: u16) -> zenoh::Session {
    let config = config(&[endpoint(port)], &[]);
    tokio::time::timeout(Duration::from_secs(10), zenoh::open(config))
        .await
        .expect("zenoh::open timed out")
        .unwrap_or_else(|e| panic!("zenoh::open on port {port}: {e}"))
}

/// Opens a listening session on `port` again after the previous one closed (retries while
/// the port is still being released).
pub async fn reopen_listening_session(port: u16) -> zenoh::Session {
    let mut last_error = String::new();
    for _ in 0..50 {
        match zenoh::open(config(&[endpoint(port)], &[])).await {
            Ok(session) => return session,
            Err(e) => last_error = e.to_string(),
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("could not listen on port {port} again: {last_error}");
}

/// A subscriber on `lighthouse/mote/*/pose` with a deep FIFO (2^16 samples), so a burst is
/// kept until the test reads it.
pub async fn pose_subscriber(session: &zenoh::Session) -> super::PoseSubscriber {
    session
        .declare_subscriber("lighthouse/mote/*/pose")
        .with(zenoh::handlers::FifoChannel::new(1 << 16))
        .await
        .expect("subscriber")
}
