//! The seed paper's take 5 (`shared/data/take5/angles.csv`) replayed as legacy 9-byte frames
//! in `'P'` frames through a pty: the daemon's poses match the `latest` tracker run directly
//! over the same log, the way `lighthouse eval --tracker latest` runs it.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use lighthouse_track::{TrackerConfig, trackers::tracker_by_name};

use crate::support::daemon::{self, ReplayInput, Setup};
use crate::support::{self, pty::PtyGateway, schema::PoseSchema, zenoh};

/// The daemon turns the log's degrees into ticks and back (1 tick = 0.002 deg at 10.82 MHz):
/// its positions may differ from the direct run by this much.
pub const MATCH_M: f64 = 0.001;

/// The seed's tick rate.
const TICK_HZ: f64 = 10.82e6;

/// Take 5 of `shared/data` and what eval's `latest` gives on it: every valid row in time order
/// through the tracker.
struct Take5 {
    /// `take5/angles.csv`.
    angles: PathBuf,
    /// `take5/lighthouses.json`.
    poses_path: PathBuf,
    /// The rows of the angle log.
    rows: Vec<lighthouse_data::AngleRow>,
    /// How many measurements the valid rows give.
    measurements: usize,
    /// The `latest` tracker's fixes by the tick of the measurement that gave them as the daemon
    /// publishes it: the laser hit, the row's ticks (the legacy frame's sync) plus the sweep.
    expected: BTreeMap<u64, [f64; 3]>,
    /// The rows' ticks (legacy sync ticks) of those measurements.
    expected_rows: std::collections::BTreeSet<u64>,
}

impl Take5 {
    /// Reads take 5 from `shared/data` and runs the `latest` tracker over it; `None` (and says
    /// that `test` is skipped) when `../shared/data` is absent.
    fn load(test: &str) -> Option<Take5> {
        let Some(data) = support::shared_data() else {
            println!("skipping {test}: ../shared/data is absent");
            return None;
        };
        let angles = data.join("take5/angles.csv");
        let rows = lighthouse_data::read_angle_log(&angles).expect("angles.csv");
        let poses_path = data.join("take5/lighthouses.json");
        let named = lighthouse_data::read_poses(&poses_path).expect("lighthouses.json");
        let poses = lighthouse_eval::to_geometry_poses(&named).expect("poses");
        let measurements = lighthouse_eval::measurements_from_log(&rows, TICK_HZ);
        let mut tracker =
            tracker_by_name("latest", poses, &TrackerConfig::default()).expect("latest");
        let mut expected = BTreeMap::new();
        let mut expected_rows = std::collections::BTreeSet::new();
        for m in &measurements {
            let Some(fix) = tracker.update(&m.measurement) else {
                continue;
            };
            let row_ticks = (m.measurement.time_s * TICK_HZ).round() as u64;
            let sweep =
                lighthouse_proto::pulse::angle_rad_to_sweep_ticks(m.measurement.angle_rad, TICK_HZ);
            expected.insert(row_ticks + u64::from(sweep), fix.position_m);
            expected_rows.insert(row_ticks);
        }
        Some(Take5 {
            angles,
            poses_path,
            rows,
            measurements: measurements.len(),
            expected,
            expected_rows,
        })
    }

    /// The tick of `pose`, the `latest` tracker's fix at that tick and its distance from the
    /// pose; panics if the tracker gave no fix there.
    fn compare(&self, pose: &support::Pose) -> (u64, [f64; 3], f64) {
        let ticks = pose.json["time"]["mote_ticks"]
            .as_u64()
            .expect("mote_ticks");
        let want = *self.expected.get(&ticks).unwrap_or_else(|| {
            panic!("a pose at tick {ticks} that the latest tracker did not give")
        });
        (ticks, want, support::distance(pose.position_m, want))
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn take5_replayed_through_the_serial_path_matches_the_latest_tracker() {
    let Some(take5) = Take5::load("take5 replay") else {
        return;
    };
    assert!(
        take5.expected.len() > 4000,
        "the latest tracker gives {} fixes",
        take5.expected.len()
    );

    // The daemon: the same log as gateway bytes into a pty.
    let (encoded, skipped) =
        lighthouse_data::encode_angle_log(&take5.rows, TICK_HZ).expect("encode");
    let mut pty = PtyGateway::new("take5").expect("pty");
    let port = zenoh::free_port();
    let session = zenoh::listening_session(port).await;
    let subscriber = zenoh::pose_subscriber(&session).await;
    let mut setup = Setup::serial(pty.path(), &take5.poses_path, port);
    setup.tracker = "latest".into();
    setup.max_angle_age_ms = 0.0;
    setup.tick_hz = TICK_HZ;
    setup.legacy_mote_id = "00000000000000c5".into();
    let daemon = daemon::start(setup.config()).await;

    let schema = PoseSchema::load();
    // Self-clocked by the subscriber: after each burst of frames, wait (bounded) for the poses
    // it should give. Zenoh's `CongestionControl::Drop` (the daemon never blocks on a slow
    // subscriber) may otherwise drop samples when a debug build on a busy machine lags.
    let mut bytes = 0;
    let mut due = 0usize;
    let mut got = Vec::new();
    for group in encoded.chunks(32) {
        let chunk: Vec<u8> = group.iter().flat_map(|r| r.bytes.iter().copied()).collect();
        bytes += chunk.len();
        due += group
            .iter()
            .filter(|r| take5.expected_rows.contains(&u64::from(r.mote_ticks)))
            .count();
        pty.write_bounded(&chunk).await;
        let more = support::collect_poses(&subscriber, &schema, Duration::from_secs(2), |p| {
            got.len() + p.len() >= due
        })
        .await;
        got.extend(more);
    }
    let want = take5.expected.len();
    let rest = support::collect_poses(&subscriber, &schema, Duration::from_secs(10), |p| {
        got.len() + p.len() >= want
    })
    .await;
    got.extend(rest);
    // Anything beyond the expected count would be a wrong extra fix: wait briefly for it.
    let extra =
        support::collect_poses(&subscriber, &schema, Duration::from_millis(300), |_| false).await;
    let stats = daemon.stats();
    println!(
        "take5: {} rows, {} frames ({skipped} rows not encodable, {bytes} bytes), {} measurements, \
         {want} latest fixes; daemon: {} poses, {stats:?}",
        take5.rows.len(),
        encoded.len(),
        take5.measurements,
        got.len() + extra.len()
    );
    assert!(
        extra.is_empty(),
        "{} poses beyond the {want} expected",
        extra.len()
    );
    assert_eq!(
        stats.pipeline.measurements as usize, take5.measurements,
        "the daemon keeps exactly the valid rows"
    );
    assert_eq!(got.len(), want, "one pose per fix of the latest tracker");

    let mut worst = 0.0f64;
    for pose in &got {
        assert_eq!(
            pose.mote, "00000000000000c5",
            "legacy frames map to the gateway's mote id"
        );
        assert_eq!(pose.json["tracker"], "latest");
        let (ticks, want, d) = take5.compare(pose);
        worst = worst.max(d);
        assert!(
            d <= MATCH_M,
            "pose at tick {ticks}: {:?} vs latest {want:?} ({d:.6} m)",
            pose.position_m
        );
    }
    println!(
        "take5: every pose within {:.3} mm of the latest tracker",
        worst * 1e3
    );
    daemon::shutdown(daemon).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_daemons_own_replay_source_gives_the_latest_trackers_fixes() {
    let Some(take5) = Take5::load("take5 replay source") else {
        return;
    };

    let port = zenoh::free_port();
    let session = zenoh::listening_session(port).await;
    let subscriber = zenoh::pose_subscriber(&session).await;
    let input = ReplayInput::AngleLog {
        path: &take5.angles,
        legacy_mote_id: "00000000000000c5",
        tick_hz: TICK_HZ,
    };
    let config = daemon::replay_config(&take5.poses_path, input, "latest", port);
    let daemon = daemon::start(config).await;
    let schema = PoseSchema::load();
    let got = support::collect_until_quiet(
        &subscriber,
        &schema,
        Duration::from_millis(1500),
        Duration::from_secs(30),
    )
    .await;
    let stats = daemon.stats();
    assert!(stats.sources_done, "the replay finished: {stats:?}");
    assert_eq!(
        stats.pipeline.measurements as usize, take5.measurements,
        "{stats:?}"
    );
    assert_eq!(
        stats.pipeline.fixes as usize,
        take5.expected.len(),
        "the daemon computes one fix per fix of the latest tracker: {stats:?}"
    );
    // A replay publishes with `CongestionControl::Block` (`zenoh.congestion = "auto"`): even at
    // max speed every fix reaches the subscriber, and each is one of the latest tracker's.
    assert_eq!(
        got.len(),
        take5.expected.len(),
        "every fix of a replay arrives: {stats:?}"
    );
    for pose in &got {
        let (ticks, _, d) = take5.compare(pose);
        assert!(d <= MATCH_M, "pose at tick {ticks}: {d:.6} m from latest");
    }
    println!(
        "take5 via [replay]: {} fixes (latest: {}), {} poses arrived at max speed",
        stats.pipeline.fixes,
        take5.expected.len(),
        got.len()
    );
    daemon::shutdown(daemon).await;
}
