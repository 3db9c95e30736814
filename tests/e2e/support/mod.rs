//! Test support shared by the end-to-end tests: pty gateways, Zenoh sessions, the pose schema,
//! the recorded data, and collecting published poses with a deadline.

pub use lighthouse_testkit::daemon;
pub mod browser;
pub mod netns;
pub mod pty;
pub mod rig;
pub mod schema;
pub mod zenoh;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use serde_json::Value;

/// A fresh scratch directory under the system temp dir, unique per process and call.
pub fn scratch_dir(name: &str) -> std::io::Result<PathBuf> {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!(
        "lighthouse-e2e-{}-{}-{}",
        std::process::id(),
        name,
        n
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}

/// `shared/data` beside the project (`../shared/data` from the workspace root), if present.
pub fn shared_data() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    dir.is_dir().then_some(dir)
}

/// One published pose sample, already validated against the schema.
#[derive(Debug, Clone)]
pub struct Pose {
    /// `<mote-id>` from the key `lighthouse/mote/<mote-id>/pose`.
    pub mote: String,
    /// `position_m`.
    pub position_m: [f64; 3],
    /// The whole JSON object.
    pub json: Value,
}

/// The mote id of a key `lighthouse/mote/<id>/pose` (or `/angles`).
pub fn mote_of_key(key: &str) -> Option<&str> {
    let mut parts = key.split('/');
    match (parts.next(), parts.next(), parts.next()) {
        (Some("lighthouse"), Some("mote"), Some(id)) => Some(id),
        _ => None,
    }
}

/// Reads `position_m` of a pose object.
pub fn position_of(json: &Value) -> Option<[f64; 3]> {
    let p = json.get("position_m")?.as_array()?;
    if p.len() != 3 {
        return None;
    }
    Some([p[0].as_f64()?, p[1].as_f64()?, p[2].as_f64()?])
}

/// Turns one received sample into a [`Pose`], panicking with a clear message if it does not
/// validate against the schema (every published sample must).
pub fn pose_of_sample(sample: &::zenoh::sample::Sample, schema: &schema::PoseSchema) -> Pose {
    let key = sample.key_expr().as_str().to_owned();
    let payload = sample.payload().to_bytes();
    let json = schema
        .check(&payload)
        .unwrap_or_else(|e| panic!("sample on {key} violates the pose schema: {e}"));
    let mote = mote_of_key(&key)
        .unwrap_or_else(|| panic!("pose on an unexpected key {key}"))
        .to_owned();
    let position_m =
        position_of(&json).unwrap_or_else(|| panic!("pose on {key} has no position_m: {json}"));
    Pose {
        mote,
        position_m,
        json,
    }
}

/// The subscriber type the tests use (FIFO channel of samples).
pub type PoseSubscriber =
    ::zenoh::pubsub::Subscriber<::zenoh::handlers::FifoChannelHandler<::zenoh::sample::Sample>>;

/// Receives poses until `done(&poses)` holds or `within` has passed; every sample is validated.
/// Returns what arrived (the caller asserts; a timeout is not a panic here so the assertion can
/// say what was missing).
pub async fn collect_poses(
    subscriber: &PoseSubscriber,
    schema: &schema::PoseSchema,
    within: Duration,
    mut done: impl FnMut(&[Pose]) -> bool,
) -> Vec<Pose> {
    let deadline = tokio::time::Instant::now() + within;
    let mut poses = Vec::new();
    while !done(&poses) {
        match tokio::time::timeout_at(deadline, subscriber.recv_async()).await {
            Ok(Ok(sample)) => poses.push(pose_of_sample(&sample, schema)),
            Ok(Err(e)) => panic!("subscriber closed: {e}"),
            Err(_) => break,
        }
    }
    poses
}

/// The distinct mote ids among `poses`.
pub fn motes(poses: &[Pose]) -> std::collections::BTreeSet<String> {
    poses.iter().map(|p| p.mote.clone()).collect()
}

/// Euclidean distance in metres.
pub fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// A tiny seeded xorshift64* generator for fault injection (the daemon package has no `rand`).
#[derive(Debug, Clone)]
pub struct Xorshift(u64);

impl Xorshift {
    /// A generator from a non-zero seed.
    pub fn new(seed: u64) -> Self {
        Xorshift(seed.max(1))
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// A random byte.
    pub fn byte(&mut self) -> u8 {
        (self.next_u64() >> 56) as u8
    }
    /// A number in `0..n` (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

/// Receives poses until none has arrived for `quiet` (the publisher drained), at most `within`.
pub async fn collect_until_quiet(
    subscriber: &PoseSubscriber,
    schema: &schema::PoseSchema,
    quiet: Duration,
    within: Duration,
) -> Vec<Pose> {
    let deadline = tokio::time::Instant::now() + within;
    let mut poses = Vec::new();
    loop {
        let wait = (tokio::time::Instant::now() + quiet).min(deadline);
        match tokio::time::timeout_at(wait, subscriber.recv_async()).await {
            Ok(Ok(sample)) => poses.push(pose_of_sample(&sample, schema)),
            Ok(Err(e)) => panic!("subscriber closed: {e}"),
            Err(_) => return poses,
        }
    }
}
