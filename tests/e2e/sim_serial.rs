//! Simulator bytes (several motes) written into a pty -> lighthoused reading it as a serial
//! gateway -> a Zenoh subscriber in this process receiving `lighthouse/mote/*/pose` for every
//! mote; every sample validates against the schema and lies near the simulated truth.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

use lighthouse_sim::{Scenario, Simulation};

use crate::support::{self, daemon, rig::Rig};

/// Every pose lies within this distance of the simulated truth at its measurement: the motes
/// random-walk at up to 0.2 m/s and `fresh-dlt` combines angles up to 100 ms old (2 cm of
/// motion at worst, ~7 mm typically at 33 ms per angle); the receiver's jitter (+-5 us =
/// +-0.1 deg, ~1 mm at 0.65 m) and the motes' clock spread (20 kHz std of 10.82 MHz: the
/// daemon assumes 10.82 MHz) add a few mm.
pub const MAX_ERROR_M: f64 = 0.03;
/// ... and the median error is within this.
pub const MEDIAN_ERROR_M: f64 = 0.01;

/// Truth of one mote: (laser tick, position at the laser hit) of every simulated sweep, sorted
/// by tick.
pub type TruthTrack = Vec<(u32, [f64; 3])>;

/// The truth position of the sweep nearest to `tick` (a pose's measurement tick, the laser
/// hit; within one 1/120 s slot).
pub fn truth_at(track: &TruthTrack, tick: u32, tick_hz: f64) -> Option<[f64; 3]> {
    let slot_ticks = (tick_hz / 120.0) as u32;
    let i = track.partition_point(|(t, _)| *t < tick);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|j| track.get(j))
        .map(|(t, p)| (t.abs_diff(tick), *p))
        .filter(|(d, _)| *d <= slot_ticks)
        .min_by_key(|(d, _)| *d)
        .map(|(_, p)| p)
}

/// A scenario of `motes` motes without injected outliers (the bound is about the pipeline,
/// not the outlier rejection), run at max rate.
pub fn scenario(motes: usize) -> Scenario {
    let mut scenario = Scenario::swarm(motes);
    scenario.receiver.outlier_prob = 0.0;
    scenario
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn simulated_motes_through_a_pty_arrive_as_valid_poses_near_the_truth() {
    const MOTES: usize = 4;
    const SIM_S: f64 = 3.0;
    let mut sim = Simulation::new(scenario(MOTES), 7).expect("scenario");
    let addresses: BTreeSet<String> = sim.motes().map(|m| format!("{:016x}", m.address)).collect();
    assert_eq!(addresses.len(), MOTES);

    let mut rig = Rig::new("sim", &sim).await;
    let tick_hz = rig.setup.tick_hz;
    let daemon = rig.start().await;

    // The simulator at max rate: chunks of 50 ms of simulated time, written as they come, the
    // poses collected in between (Zenoh may drop samples of a burst on a loaded machine, by
    // design: feeding on until every mote has enough keeps the test robust to that).
    let enough = |poses: &[support::Pose]| {
        let mut per: BTreeMap<&str, usize> = BTreeMap::new();
        for p in poses {
            *per.entry(p.mote.as_str()).or_default() += 1;
        }
        per.len() == MOTES && per.values().all(|n| *n >= 30)
    };
    let mut truth: BTreeMap<String, TruthTrack> = BTreeMap::new();
    let mut written = 0usize;
    let mut poses = Vec::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    while !enough(&poses) && tokio::time::Instant::now() < deadline {
        let chunk = sim.next_chunk(0.05);
        for t in &chunk.truth {
            truth
                .entry(format!("{:016x}", t.address))
                .or_default()
                .push((t.laser_tick, t.position_m));
        }
        written += chunk.gateway_bytes.len();
        rig.pty.write_bounded(&chunk.gateway_bytes).await;
        let wait = if sim.sim_time_s() < SIM_S { 1 } else { 50 };
        let more = support::collect_poses(
            &rig.subscriber,
            &rig.schema,
            Duration::from_millis(wait),
            |_| false,
        )
        .await;
        poses.extend(more);
    }
    for track in truth.values_mut() {
        track.sort_by_key(|(t, _)| *t);
    }
    let stats = daemon.stats();
    assert!(stats.pipeline.bytes as usize <= written, "{stats:?}");
    assert_eq!(
        support::motes(&poses),
        addresses,
        "poses for every simulated mote (got {} poses; daemon stats {stats:?})",
        poses.len()
    );

    let mut errors = Vec::new();
    let mut classes = std::collections::BTreeMap::<&str, usize>::new();
    for pose in &poses {
        let sample: lighthoused::PoseSample =
            serde_json::from_value(pose.json.clone()).expect("schema-valid pose deserializes");
        // Every pose says how far it can be trusted (issue 14).
        let class = sample
            .quality
            .class
            .expect("lighthoused writes quality.class");
        *classes.entry(class.as_str()).or_default() += 1;
        assert_eq!(
            sample.mote.to_string(),
            pose.mote,
            "the payload names the key's mote"
        );
        let track = &truth[&pose.mote];
        let tick = sample.time.mote_ticks as u32;
        let truth_pos = truth_at(track, tick, tick_hz)
            .unwrap_or_else(|| panic!("no simulated sweep near tick {tick} for {}", pose.mote));
        let error = support::distance(pose.position_m, truth_pos);
        assert!(
            error <= MAX_ERROR_M,
            "pose of {} seq {} at {:?} is {error:.3} m from the truth {truth_pos:?}",
            pose.mote,
            sample.seq,
            pose.position_m
        );
        errors.push(error);
    }
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    println!(
        "sim -> pty -> daemon -> zenoh: {} poses of {MOTES} motes, error median {:.1} mm, max {:.1} mm",
        errors.len(),
        median * 1e3,
        errors[errors.len() - 1] * 1e3
    );
    assert!(median <= MEDIAN_ERROR_M, "median error {median:.4} m");
    println!("quality classes: {classes:?}");
    assert!(
        classes.get("good").copied().unwrap_or(0) * 2 > poses.len(),
        "most poses of the demo's motes are good: {classes:?}"
    );

    let stats = daemon.stats();
    assert_eq!(stats.pipeline.crc_errors, 0, "clean stream: {stats:?}");
    assert!(stats.pipeline.fixes as usize >= poses.len(), "{stats:?}");
    daemon::shutdown(daemon).await;
    drop(rig);
}
