//! Base-station info end to end: the simulated stations (with realistic factory calibrations
//! that distort their sweeps) send their OOTX info blocks through the sync pulses' data bits,
//! the simulated motes' firmware decodes them and radios station-info records, the daemon
//! (reading the pty) publishes each station's block on `lighthouse/base/<index>/info`, answers
//! the latest-info query, and corrects the trackers with the calibration: the poses after it
//! are as near the truth as with ideal stations.

use std::collections::BTreeMap;
use std::time::Duration;

use lighthouse_proto::ootx::{BaseStationInfo, INFO_V6_LEN};
use lighthouse_sim::Simulation;
use lighthoused::sample::{STATION_INFO_SCHEMA, StationInfoSample};

use lighthouse_geometry::FactoryCalibration;

use crate::sim_serial::{MAX_ERROR_M, MEDIAN_ERROR_M, TruthTrack, scenario, truth_at};
use crate::support::{self, daemon, rig::Rig};

/// Simulated seconds within which both stations' blocks must arrive: a v6 OOTX frame takes
/// 358 slots (3.0 s); a mote that starts inside a frame needs the next whole one, so two frames
/// (6 s) plus the mote's lock-on; 15 s is generous.
const SIM_LIMIT_S: f64 = 15.0;

/// Realistic calibrations (one real v1 station's magnitudes, as docs/accuracy/sim_factory_cal.toml):
/// distortions of up to ~2.5 degrees.
fn calibrations() -> [FactoryCalibration; 2] {
    lighthouse_geometry::EXAMPLE_CALIBRATIONS
}

/// What the simulator's station `index` sends, as it is on air (float16).
fn expected(sim: &Simulation, index: usize) -> BaseStationInfo {
    let scenario = sim.scenario();
    let info = lighthouse_sim::ootx::station_info(
        &scenario.stations[index],
        index,
        &sim.station_poses()[index],
        scenario.world_up,
    );
    let mut bytes = [0u8; INFO_V6_LEN];
    info.emit(&mut bytes);
    BaseStationInfo::parse(&bytes).expect("the simulator sends a v6 block")
}

fn check(sample: &StationInfoSample, want: &BaseStationInfo) {
    assert_eq!(sample.id, format!("{:08x}", want.id));
    assert_eq!(sample.fw_version, want.firmware_version());
    assert_eq!(sample.protocol_version, 6);
    assert_eq!(sample.mode, want.mode_current);
    assert_eq!(sample.accel_dir, want.accel_dir);
    assert_eq!(sample.hw_version, want.hw_version);
    for (got, want) in sample.fcal.iter().zip(&want.fcal) {
        assert_eq!(got.phase, Some(f64::from(want.phase)));
        assert_eq!(got.tilt, Some(f64::from(want.tilt)));
        assert_eq!(got.curve, Some(f64::from(want.curve)));
        assert_eq!(got.gibphase, Some(f64::from(want.gibphase)));
        assert_eq!(got.gibmag, Some(f64::from(want.gibmag)));
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn base_info_of_both_stations_reaches_a_subscriber_and_the_query() {
    let mut scenario = scenario(2);
    for (station, cal) in scenario.stations.iter_mut().zip(calibrations()) {
        station.factory_calibration = Some(cal);
    }
    let mut sim = Simulation::new(scenario, 11).expect("scenario");
    let want = [expected(&sim, 0), expected(&sim, 1)];
    assert!(want.iter().all(|w| w.fcal[0].phase != 0.0));
    // the ids the simulator's stations send (id = cfg.id or 0x51B0_0000 | index)
    for (i, w) in want.iter().enumerate() {
        let id = sim.scenario().stations[i]
            .id
            .unwrap_or(0x51B0_0000 | i as u32);
        assert_eq!(w.id, id);
    }
    let schema: serde_json::Value = serde_json::from_str(STATION_INFO_SCHEMA).expect("schema");
    let validator = jsonschema::validator_for(&schema).expect("schema compiles");

    let mut rig = Rig::new("base", &sim).await;
    let infos = rig
        .session
        .declare_subscriber("lighthouse/base/*/info")
        .with(::zenoh::handlers::FifoChannel::new(256))
        .await
        .expect("subscriber");
    let daemon = rig.start().await;

    let mut got: BTreeMap<u8, StationInfoSample> = BTreeMap::new();
    while got.len() < 2 && sim.sim_time_s() < SIM_LIMIT_S {
        rig.feed(&mut sim, 0.1, |_| {}).await;
        // the poses of the distorted angles before the calibration came: not checked
        while tokio::time::timeout(Duration::from_millis(1), rig.subscriber.recv_async())
            .await
            .is_ok()
        {}
        while let Ok(Ok(sample)) =
            tokio::time::timeout(Duration::from_millis(5), infos.recv_async()).await
        {
            let key = sample.key_expr().as_str().to_owned();
            let json: serde_json::Value =
                serde_json::from_slice(&sample.payload().to_bytes()).expect("json");
            let errors: Vec<String> = validator
                .iter_errors(&json)
                .map(|e| e.to_string())
                .collect();
            assert!(errors.is_empty(), "{key}: {errors:?} in {json}");
            let info: StationInfoSample = serde_json::from_value(json).expect("sample");
            assert_eq!(key, format!("lighthouse/base/{}/info", info.lighthouse));
            got.insert(info.lighthouse, info);
        }
    }
    let stats = daemon.stats();
    assert_eq!(
        got.keys().copied().collect::<Vec<_>>(),
        [0, 1],
        "both stations' info within {SIM_LIMIT_S} s of simulated time (at {:.1} s); {:?}",
        sim.sim_time_s(),
        stats.pipeline
    );
    println!(
        "base info of both stations after {:.1} s of simulated time; {} records, {} changes",
        sim.sim_time_s(),
        stats.pipeline.station_info_received,
        stats.pipeline.station_info_changed
    );
    let motes: Vec<String> = sim.motes().map(|m| format!("{:016x}", m.address)).collect();
    for (index, sample) in &got {
        check(sample, &want[usize::from(*index)]);
        assert!(motes.contains(&sample.mote.to_string()), "{}", sample.mote);
        assert_eq!(sample.gateway, "gw0");
    }
    assert_eq!(
        stats.pipeline.station_info_changed, 2,
        "{:?}",
        stats.pipeline
    );
    assert_eq!(stats.pipeline.station_info_conflicts, 0);

    // a late joiner asks for the latest blocks
    let replies = rig
        .session
        .get("lighthouse/base/*/info")
        .timeout(Duration::from_secs(5))
        .await
        .expect("get");
    let mut answered = BTreeMap::new();
    while let Ok(Ok(reply)) =
        tokio::time::timeout(Duration::from_secs(5), replies.recv_async()).await
    {
        if let Ok(sample) = reply.result() {
            let info: StationInfoSample =
                serde_json::from_slice(&sample.payload().to_bytes()).expect("sample");
            answered.insert(info.lighthouse, info.id);
        }
    }
    let ids: BTreeMap<u8, String> = got.iter().map(|(i, s)| (*i, s.id.clone())).collect();
    assert_eq!(answered, ids);

    // from now on the trackers correct the stations' distortion: one more second of poses,
    // compared with the truth as for ideal stations (crate::sim_serial's bounds)
    let tick_hz = rig.setup.tick_hz;
    let mut truth: BTreeMap<String, TruthTrack> = BTreeMap::new();
    let mut poses = Vec::new();
    let end = sim.sim_time_s() + 1.0;
    while sim.sim_time_s() < end {
        let chunk = sim.next_chunk(0.05);
        for t in &chunk.truth {
            truth
                .entry(format!("{:016x}", t.address))
                .or_default()
                .push((t.laser_tick, t.position_m));
        }
        rig.pty.write_bounded(&chunk.gateway_bytes).await;
        poses.extend(
            support::collect_poses(
                &rig.subscriber,
                &rig.schema,
                Duration::from_millis(5),
                |_| false,
            )
            .await,
        );
    }
    poses.extend(
        support::collect_until_quiet(
            &rig.subscriber,
            &rig.schema,
            Duration::from_millis(300),
            Duration::from_secs(10),
        )
        .await,
    );
    for track in truth.values_mut() {
        track.sort_by_key(|(t, _)| *t);
    }
    let mut errors: Vec<f64> = poses
        .iter()
        .filter_map(|pose| {
            let tick = pose.json["time"]["mote_ticks"].as_u64()? as u32;
            let truth_pos = truth_at(truth.get(&pose.mote)?, tick, tick_hz)?;
            Some(support::distance(pose.position_m, truth_pos))
        })
        .collect();
    assert!(errors.len() >= 30, "{} poses with a truth", errors.len());
    errors.sort_by(f64::total_cmp);
    let (median, max) = (errors[errors.len() / 2], errors[errors.len() - 1]);
    println!(
        "calibrated stations, {} poses after the info: error median {:.1} mm, max {:.1} mm",
        errors.len(),
        median * 1e3,
        max * 1e3
    );
    assert!(median <= MEDIAN_ERROR_M, "median error {median:.4} m");
    assert!(max <= MAX_ERROR_M, "max error {max:.4} m");
    daemon::shutdown(daemon).await;
    drop(rig);
}
