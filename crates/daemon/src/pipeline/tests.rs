//! Tests of the synchronous pipeline with real proto frames: a known world point projected
//! through real poses, encoded as the mote and gateway would, decoded back to fixes.
#![allow(clippy::field_reassign_with_default)]

use lighthouse_geometry::{LighthousePose, project};
use lighthouse_proto::Axis;
use lighthouse_proto::gateway::encode_sniffer;
use lighthouse_proto::legacy::LegacyRepr;
use lighthouse_proto::mac;
use lighthouse_proto::pulse::angle_rad_to_sweep_ticks;
use lighthouse_proto::radio::{emit_legacy, framed};
use lighthouse_proto::report::{Record, ReportRepr};
use nalgebra::Point3;

use super::*;
use crate::config::Config;
use crate::events::{AnglesEvent, PoseEvent};
use crate::sample::{AnglesSample, MoteStatusSample, POSE_SCHEMA, PoseSample, StationInfoSample};

pub(crate) const TICK_HZ: f64 = 10.82e6;
/// Ticks between two slots (1/120 s).
pub(crate) const SLOT_TICKS: u32 = (TICK_HZ / 120.0) as u32;

/// The take 5 poses file (shared/data/take5/lighthouses.json, as lighthouse-data ships it).
pub(crate) const POSES_JSON: &str = lighthouse_data::poses::TAKE5_JSON;

pub(crate) fn poses() -> Vec<LighthousePose> {
    lighthouse_data::poses::take5()
}

/// Sweep ticks of the four angles of `point` (A az, A el, B az, B el).
pub(crate) fn sweeps(point: [f64; 3]) -> [(u8, Axis, u32); 4] {
    let poses = poses();
    let p = Point3::from(point);
    let (az_a, el_a) = project(&poses[0], &p).unwrap();
    let (az_b, el_b) = project(&poses[1], &p).unwrap();
    [
        (0, Axis::Azimuth, angle_rad_to_sweep_ticks(az_a, TICK_HZ)),
        (0, Axis::Elevation, angle_rad_to_sweep_ticks(el_a, TICK_HZ)),
        (1, Axis::Azimuth, angle_rad_to_sweep_ticks(az_b, TICK_HZ)),
        (1, Axis::Elevation, angle_rad_to_sweep_ticks(el_b, TICK_HZ)),
    ]
}

/// A 'P' gateway frame with a framed PSDU of `records` from `src`.
pub(crate) fn framed_frame(src: u64, seq: u8, records: &[Record]) -> Vec<u8> {
    let mac = mac::Repr::broadcast_data(0xCAFE, src, seq);
    let mut psdu = [0u8; 127];
    let n = framed::emit(&mac, records, &mut psdu).unwrap();
    let mut out = [0u8; 400];
    let m = encode_sniffer(1, &psdu[..n], 11, &mut out).unwrap();
    out[..m].to_vec()
}

/// One round (four slots) of reports of `point` starting at `sync0`, as one framed frame.
pub(crate) fn round(src: u64, seq: u8, sync0: u32, point: [f64; 3]) -> Vec<u8> {
    framed_frame(src, seq, &round_records(sync0, point))
}

/// The four reports of [`round`].
pub(crate) fn round_records(sync0: u32, point: [f64; 3]) -> Vec<Record> {
    sweeps(point)
        .iter()
        .enumerate()
        .map(|(i, &(lighthouse, axis, sweep_ticks))| {
            Record::Report(ReportRepr {
                lighthouse,
                axis,
                sync_ticks: sync0.wrapping_add(i as u32 * SLOT_TICKS),
                sweep_ticks,
                ootx_bit: None,
            })
        })
        .collect()
}

fn legacy_frame(lighthouse: u8, axis: Axis, sync: u32, sweep: u32) -> Vec<u8> {
    let repr = LegacyRepr {
        lighthouse,
        axis,
        sync_ticks: sync,
        laser_ticks: sync.wrapping_add(sweep),
    };
    let mut psdu = [0u8; 16];
    let n = emit_legacy(&repr, &mut psdu).unwrap();
    let mut out = [0u8; 64];
    let m = encode_sniffer(1, &psdu[..n], 11, &mut out).unwrap();
    out[..m].to_vec()
}

#[derive(Default)]
struct Collect {
    poses: Vec<(MoteId, Vec<u8>)>,
    angles: Vec<(MoteId, Vec<u8>)>,
    added: Vec<MoteId>,
    removed: Vec<(MoteId, Removal)>,
    station_infos: Vec<(MoteId, u8, Vec<u8>)>,
    statuses: Vec<(MoteId, Vec<u8>)>,
    /// Status and removal events in the order they came.
    order: Vec<(MoteId, &'static str)>,
}

/// Encodes every event as the daemon publishes it (measurements too).
impl Sink for Collect {
    fn pose(&mut self, pose: &PoseEvent<'_>) {
        self.poses.push((pose.mote, crate::encode::pose_json(pose)));
    }
    fn angles(&mut self, angles: &AnglesEvent<'_>) {
        self.angles
            .push((angles.mote, crate::encode::angles_json(angles)));
    }
    fn mote_added(&mut self, mote: MoteId) {
        self.added.push(mote);
    }
    fn mote_removed(&mut self, mote: MoteId, why: Removal) {
        self.removed.push((mote, why));
        self.order.push((mote, "removed"));
    }
    fn mote_status(&mut self, status: &MoteStatusSample) {
        let json = serde_json::to_vec(status).unwrap();
        self.statuses.push((status.mote, json));
        self.order.push((status.mote, "status"));
    }
    fn station_info(&mut self, info: &StationInfoSample) {
        let json = serde_json::to_vec(info).unwrap();
        self.station_infos.push((info.mote, info.lighthouse, json));
    }
}

fn config(tracker: &str) -> Config {
    let mut c = Config::default();
    c.tracking.tracker = tracker.parse().expect("tracker kind");
    c.tracking.clock = ClockMode::Fixed;
    // The admission rule has tests of its own (`admission`, the default-config test below and
    // the e2e flood tests): here every address is admitted on its first report.
    c.motes.admission_reports = 0;
    c
}

fn pipeline(c: &Config) -> Pipeline {
    let mut p = Pipeline::new(&c.pipeline(), poses()).unwrap();
    p.add_gateway("gw0", MoteId::Extended(0xabc), false);
    p
}

pub(crate) const POINT_1: [f64; 3] = [0.5, 0.9, 0.4];
pub(crate) const POINT_2: [f64; 3] = [0.6, 1.1, 0.6];
/// Tick quantisation (1 tick = 0.002 deg) at ~1.2 m gives ~0.05 mm; allow 1 mm.
const POSITION_TOL_M: f64 = 1e-3;

pub(crate) fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn two_motes_get_their_own_fixes_and_every_sample_matches_the_schema() {
    let c = config("latest");
    let mut p = pipeline(&c);
    let mut sink = Collect::default();
    let schema: serde_json::Value = serde_json::from_str(POSE_SCHEMA).unwrap();
    let validator = jsonschema::validator_for(&schema).unwrap();
    for r in 0..5u32 {
        let sync0 = 1_000_000 + r * 4 * SLOT_TICKS;
        p.push(
            0,
            &round(1, r as u8, sync0, POINT_1),
            1_000 + u64::from(r),
            &mut sink,
        );
        p.push(
            0,
            &round(2, r as u8, sync0 + 7, POINT_2),
            1_000 + u64::from(r),
            &mut sink,
        );
    }
    let counters = p.counters();
    assert_eq!(counters.decoded_reports, 40);
    assert_eq!(
        counters.crc_errors + counters.radio_errors + counters.invalid_angles,
        0
    );
    assert_eq!(sink.added, vec![MoteId::Extended(1), MoteId::Extended(2)]);
    // `latest` fixes from the fourth angle on: 1 + 4 * 4 per mote.
    assert_eq!(counters.fixes, 2 * 17);
    assert_eq!(sink.poses.len(), 34);
    assert_eq!(sink.angles.len(), 40);
    let mut seqs = [0u64; 2];
    for (mote, json) in &sink.poses {
        let value: serde_json::Value = serde_json::from_slice(json).unwrap();
        let errors: Vec<String> = validator
            .iter_errors(&value)
            .map(|e| e.to_string())
            .collect();
        assert!(errors.is_empty(), "{errors:?} in {value}");
        let sample: PoseSample = serde_json::from_slice(json).unwrap();
        assert_eq!(sample.mote, *mote);
        let (k, truth) = if *mote == MoteId::Extended(1) {
            (0, POINT_1)
        } else {
            (1, POINT_2)
        };
        assert_eq!(sample.seq, seqs[k]);
        seqs[k] += 1;
        assert!(
            dist(sample.position_m, truth) < POSITION_TOL_M,
            "{:?} vs {truth:?}",
            sample.position_m
        );
        assert_eq!(sample.lighthouses, vec![0, 1]);
        assert_eq!(sample.gateway, "gw0");
        assert_eq!(sample.tracker, "latest");
        assert_eq!(sample.quality.angle_ages_s.len(), 2);
        // Three slots between the syncs of the oldest and newest angle, plus the difference of
        // their sweeps (each angle's time is its laser hit), which is under one slot.
        assert!(sample.quality.max_angle_age_s <= 4.0 / 120.0 + 1e-6);
        assert!(sample.quality.max_angle_age_s > 2.0 / 120.0);
    }
    for (_, json) in &sink.angles {
        let a: AnglesSample = serde_json::from_slice(json).unwrap();
        assert!(a.angle_rad > 0.0 && a.angle_rad < std::f64::consts::PI);
    }
    // The queryable's answer is the last pose.
    let latest: PoseSample = serde_json::from_slice(&crate::encode::pose_json(
        &p.latest_pose(MoteId::Extended(2)).unwrap(),
    ))
    .unwrap();
    assert_eq!(latest.seq, 16);
    let state = p.mote_state(MoteId::Extended(1)).unwrap();
    assert_eq!(state.angles.len(), 4);
    assert_eq!(state.reports, 20);
    assert!(state.bytes > 0);
}

#[test]
fn garbage_and_bit_flips_are_counted_and_the_stream_resynchronises() {
    let c = config("latest");
    let mut p = pipeline(&c);
    let mut sink = Collect::default();
    let mut stream = Vec::new();
    let mut flipped = 0;
    for r in 0..20u32 {
        let mut frame = round(1, r as u8, 5_000_000 + r * 4 * SLOT_TICKS, POINT_1);
        if r % 4 == 1 {
            // Flip a bit in the middle of the frame body: a CRC error.
            let i = frame.len() / 2;
            frame[i] ^= 0x04;
            flipped += 1;
        }
        stream.extend_from_slice(&frame);
        if r % 5 == 2 {
            stream.extend_from_slice(&[0x00, 0xff, 0x7e, 0x42, 0x99, 0x7e, 0x13, 0x55]);
        }
    }
    // Feed in odd-sized pieces: chunking must not matter.
    for piece in stream.chunks(7) {
        p.push(0, piece, 1, &mut sink);
    }
    let counters = p.counters();
    assert!(
        counters.crc_errors + counters.framing_errors >= flipped,
        "{counters:?}"
    );
    let good_rounds = 20 - flipped;
    assert_eq!(counters.decoded_reports, 4 * good_rounds);
    assert!(counters.fixes > 0);
    for (_, json) in &sink.poses {
        let s: PoseSample = serde_json::from_slice(json).unwrap();
        assert!(dist(s.position_m, POINT_1) < POSITION_TOL_M);
    }
}

#[test]
fn bad_values_are_counted_not_used() {
    let c = config("latest");
    let mut p = pipeline(&c);
    let mut sink = Collect::default();
    let sw = sweeps(POINT_1);
    // The mote is tracked first (one good round), then sends the bad values.
    p.push(0, &round(9, 7, 0, POINT_1), 1, &mut sink);
    let before = p.counters();
    let sync = 1_000_000u32;
    let report = |lighthouse, axis, sync_ticks, sweep_ticks| {
        Record::Report(ReportRepr {
            lighthouse,
            axis,
            sync_ticks,
            sweep_ticks,
            ootx_bit: None,
        })
    };
    let records = [
        // Lighthouse 2 has no pose.
        report(2, Axis::Azimuth, sync, sw[0].2),
        // A sweep longer than half a turn: angle > 180 deg.
        report(0, Axis::Azimuth, sync + 10, SLOT_TICKS * 2),
        // Zero sweep: angle 0, outside the open interval.
        report(0, Axis::Azimuth, sync + 20, 0),
        // A good one, then one a little back in time: impossible ticks.
        report(0, Axis::Azimuth, sync + 30, sw[0].2),
        report(0, Axis::Elevation, sync + 25, sw[1].2),
    ];
    p.push(0, &framed_frame(9, 8, &records), 1, &mut sink);
    let counters = p.counters();
    assert_eq!(counters.decoded_reports - before.decoded_reports, 5);
    assert_eq!(counters.bad_lighthouse, 1);
    assert_eq!(counters.invalid_angles, 2);
    assert_eq!(counters.bad_ticks, 1);
    assert_eq!(counters.measurements - before.measurements, 1);
    assert_eq!(
        counters.fixes - before.fixes,
        1,
        "the good one updates the latest fix"
    );
    // An unknown payload version is a radio error, not a crash.
    let mut frame_psdu = [0u8; 127];
    let mac = mac::Repr::broadcast_data(0xCAFE, 9, 1);
    let n = framed::emit(&mac, &[records[3]], &mut frame_psdu).unwrap();
    let version_at = mac.buffer_len();
    frame_psdu[version_at] = 77;
    let mut out = [0u8; 400];
    let m = encode_sniffer(1, &frame_psdu[..n], 11, &mut out).unwrap();
    p.push(0, &out[..m], 2, &mut sink);
    assert_eq!(p.counters().radio_errors, 1);
}

#[test]
fn legacy_frames_map_to_the_gateways_mote_id_and_ticks_unwrap() {
    let c = config("latest");
    let mut p = pipeline(&c);
    let mut sink = Collect::default();
    // Start just below the u32 wrap: the second round crosses it.
    let mut sync = u32::MAX - 5 * SLOT_TICKS;
    for _ in 0..3 {
        for (lighthouse, axis, sweep) in sweeps(POINT_2) {
            p.push(
                0,
                &legacy_frame(lighthouse, axis, sync, sweep),
                1,
                &mut sink,
            );
            sync = sync.wrapping_add(SLOT_TICKS);
        }
    }
    assert_eq!(sink.added, vec![MoteId::Extended(0xabc)]);
    assert_eq!(p.counters().bad_ticks + p.counters().clock_resets, 0);
    assert_eq!(p.counters().fixes, 9);
    let last: PoseSample = serde_json::from_slice(&sink.poses.last().unwrap().1).unwrap();
    assert_eq!(last.mote.to_string(), "0000000000000abc");
    assert!(
        last.time.mote_ticks > u64::from(u32::MAX),
        "{}",
        last.time.mote_ticks
    );
    assert!(dist(last.position_m, POINT_2) < POSITION_TOL_M);
    // Ages stay a few slots across the wrap (no 400 s jump).
    assert!(
        last.quality.max_angle_age_s < 0.05,
        "{}",
        last.quality.max_angle_age_s
    );
}

#[test]
fn stale_fixes_are_refused() {
    let mut c = config("latest");
    c.tracking.max_angle_age_ms = 100.0;
    let mut p = pipeline(&c);
    let mut sink = Collect::default();
    p.push(0, &round(1, 0, 0, POINT_1), 1, &mut sink);
    assert_eq!(p.counters().fixes, 1);
    // Lighthouse B disappears: only A's angles keep coming for a second.
    let sw = sweeps(POINT_1);
    let mut records = Vec::new();
    for k in 1..=15u32 {
        let sync0 = k * 8 * SLOT_TICKS;
        records.push(Record::Report(ReportRepr {
            lighthouse: 0,
            axis: Axis::Azimuth,
            sync_ticks: sync0,
            sweep_ticks: sw[0].2,
            ootx_bit: None,
        }));
    }
    for (i, chunk) in records.chunks(4).enumerate() {
        p.push(0, &framed_frame(1, 1 + i as u8, chunk), 2, &mut sink);
    }
    let counters = p.counters();
    // B's angles are 8 slots older per step: fresh for 100 ms (12 slots), refused after.
    assert!(counters.refused_stale >= 10, "{counters:?}");
    assert_eq!(counters.fixes + counters.refused_stale, 16);
    for (_, json) in &sink.poses {
        let s: PoseSample = serde_json::from_slice(json).unwrap();
        assert!(s.quality.max_angle_age_s <= 0.1);
    }
}

#[test]
fn the_table_is_bounded_by_the_cap_and_the_idle_expiry() {
    let mut c = config("fresh-dlt");
    c.motes.max_motes = 3;
    c.motes.idle_expiry_s = 5.0;
    let mut p = pipeline(&c);
    let mut sink = Collect::default();
    // Motes 1, 2, 3 at t = 1, 2, 3 s, then a flood of 10 more.
    for id in 1..=13u64 {
        p.push(0, &round(id, 0, 0, POINT_1), id * 1_000_000_000, &mut sink);
        assert!(p.mote_count() <= 3);
    }
    let counters = p.counters();
    assert_eq!(counters.motes_added, 13);
    assert_eq!(counters.evictions, 10);
    assert_eq!(sink.removed.len(), 10);
    // The longest idle went first.
    assert_eq!(sink.removed[0], (MoteId::Extended(1), Removal::Evicted));
    let mut left: Vec<MoteId> = p.motes().collect();
    left.sort();
    assert_eq!(
        left,
        vec![
            MoteId::Extended(11),
            MoteId::Extended(12),
            MoteId::Extended(13)
        ]
    );
    // At t = 17.5 s motes 11 and 12 (last heard at 11 s and 12 s) have been silent > 5 s.
    p.expire(17_500_000_000, &mut sink);
    assert_eq!(p.motes().collect::<Vec<_>>(), vec![MoteId::Extended(13)]);
    assert_eq!(p.counters().expired, 2);
    assert!(
        p.table_bytes() > 0 && p.table_bytes() < 4096,
        "{}",
        p.table_bytes()
    );
}

#[test]
fn a_bad_tracker_name_is_a_startup_error() {
    // The tracker is an enum of the config: a bad name is refused when the file is read.
    let err = Config::from_toml_str("[tracking]\ntracker = \"kalman-ish\"\n").unwrap_err();
    assert!(err.to_string().contains("kalman-ish"), "{err}");
    // [tracking.ekf] reaches the EKF: a value it refuses is a startup error naming the key.
    let mut c = config("ekf");
    c.tracking.ekf.gate_chi2 = -1.0;
    let err = Pipeline::new(&c.pipeline(), poses()).err().unwrap();
    assert!(format!("{err:#}").contains("gate_chi2"), "{err:#}");
    let c: Config = Config::from_toml_str("[tracking.ekf]\nmax_position_std_m = 0.05\n").unwrap();
    assert_eq!(c.tracking.ekf.max_position_std_m, Some(0.05));
    let err = Pipeline::new(&config("latest").pipeline(), poses()[..1].to_vec())
        .err()
        .unwrap();
    assert!(err.to_string().contains("poses"), "{err}");
}

#[test]
fn the_clock_estimate_corrects_a_mote_running_off_its_nominal_rate() {
    // The mote ticks 0.5 % fast of the configured 10.82 MHz: fixed-rate angles are 0.5 % off.
    let true_hz = TICK_HZ * 1.005;
    let slot = true_hz / 120.0;
    let poses = poses();
    let p3 = Point3::from(POINT_1);
    let (az_a, el_a) = project(&poses[0], &p3).unwrap();
    let (az_b, el_b) = project(&poses[1], &p3).unwrap();
    let angles = [
        (0u8, Axis::Azimuth, az_a),
        (0, Axis::Elevation, el_a),
        (1, Axis::Azimuth, az_b),
        (1, Axis::Elevation, el_b),
    ];
    let mut errors = Vec::new();
    for mode in [ClockMode::Fixed, ClockMode::Estimate] {
        let mut c = config("latest");
        c.tracking.clock = mode;
        let mut p = pipeline(&c);
        let mut sink = Collect::default();
        for k in 0..480u64 {
            let (lighthouse, axis, angle) = angles[(k % 4) as usize];
            // Lighthouse B's syncs sit ~417 us after A's on the slot grid.
            let offset = if lighthouse == 1 {
                417e-6 * true_hz
            } else {
                0.0
            };
            let sync = (1_000_000.0 + k as f64 * slot + offset) as u32;
            let record = Record::Report(ReportRepr {
                lighthouse,
                axis,
                sync_ticks: sync,
                sweep_ticks: angle_rad_to_sweep_ticks(angle, true_hz),
                ootx_bit: None,
            });
            p.push(0, &framed_frame(1, k as u8, &[record]), 1, &mut sink);
        }
        let last: PoseSample = serde_json::from_slice(&sink.poses.last().unwrap().1).unwrap();
        errors.push(dist(last.position_m, POINT_1));
    }
    // 0.5 % of ~90 deg is ~0.45 deg: centimetres at a metre. The estimate removes it.
    assert!(errors[0] > 0.005, "fixed-rate error {} m", errors[0]);
    assert!(
        errors[1] < 0.002,
        "estimated-rate error {} m (fixed: {} m)",
        errors[1],
        errors[0]
    );
}

#[test]
fn ekf_poses_carry_a_covariance_and_match_the_schema() {
    let c = config("ekf");
    let mut p = pipeline(&c);
    let mut sink = Collect::default();
    let schema: serde_json::Value = serde_json::from_str(POSE_SCHEMA).unwrap();
    let validator = jsonschema::validator_for(&schema).unwrap();
    for r in 0..30u32 {
        p.push(
            0,
            &round(5, r as u8, 10_000 + r * 4 * SLOT_TICKS, POINT_2),
            1,
            &mut sink,
        );
    }
    assert!(!sink.poses.is_empty());
    let mut with_covariance = 0;
    for (_, json) in &sink.poses {
        let value: serde_json::Value = serde_json::from_slice(json).unwrap();
        let errors: Vec<String> = validator
            .iter_errors(&value)
            .map(|e| e.to_string())
            .collect();
        assert!(errors.is_empty(), "{errors:?} in {value}");
        let s: PoseSample = serde_json::from_slice(json).unwrap();
        if let Some(cov) = s.uncertainty.covariance_m2 {
            with_covariance += 1;
            // The std is the root of the diagonal (to the written precision).
            assert!((s.uncertainty.std_m[0] - cov[0][0].sqrt()).abs() < 2e-6);
        }
    }
    assert!(with_covariance > 0);
    let last: PoseSample = serde_json::from_slice(&sink.poses.last().unwrap().1).unwrap();
    assert!(
        dist(last.position_m, POINT_2) < 5e-3,
        "{:?}",
        last.position_m
    );
}

#[test]
fn the_default_is_the_ekf_with_the_clock_estimate_and_a_mote_takes_at_most_1_kib() {
    let c = Config::default();
    assert_eq!(c.tracking.tracker, lighthouse_track::TrackerKind::Ekf);
    assert_eq!(c.tracking.clock, ClockMode::Estimate);
    let mut p = pipeline(&c);
    let mut sink = Collect::default();
    for r in 0..40u32 {
        let sync0 = 1_000_000 + r * 4 * SLOT_TICKS;
        p.push(
            0,
            &round(1, r as u8, sync0, POINT_1),
            1_000 + u64::from(r),
            &mut sink,
        );
    }
    let state = p.mote_state(MoteId::Extended(1)).unwrap();
    assert_eq!(state.reports, 160);
    // Everything the mote owns: table bucket and entry, angle slots, EKF, clock estimator
    // (the bench measures the same with a counting allocator). Issue 14: with two motion
    // models and the adapted noise (the models stored as f32, the tracker's angles as f32).
    eprintln!("{} B per mote", state.bytes);
    assert!(state.bytes <= 1024, "{} B per mote", state.bytes);
    assert_eq!(p.table_bytes(), state.bytes);
}

// ---- base-station info blocks ----

mod station_info {
    use super::*;
    use crate::sample::{STATION_INFO_SCHEMA, StationInfoSample};
    use lighthouse_geometry::FactoryCalibration;
    use lighthouse_proto::ootx::{BaseStationInfo, INFO_V6_LEN, RotorCalibration};
    use lighthouse_proto::report::StationInfoRepr;

    /// A v6 block with `id` and a realistic calibration (libsurvive magnitudes), rounded to
    /// float16 as it comes off the air.
    pub(crate) fn block(id: u32, scale: f32) -> BaseStationInfo {
        let rotor = |s: f32| RotorCalibration {
            phase: 0.03 * s,
            tilt: 0.01 * s,
            curve: 0.0015 * s,
            gibphase: 1.7 * s,
            gibmag: 0.009 * s,
        };
        let info = BaseStationInfo {
            fw_version: (436 << 6) | 6,
            id,
            fcal: [rotor(scale), rotor(-0.8 * scale)],
            sys_unlock_count: 0,
            hw_version: 9,
            accel_dir: [0, 127, -1],
            mode_current: 0,
            sys_faults: 0,
        };
        let mut bytes = [0u8; INFO_V6_LEN];
        info.emit(&mut bytes);
        BaseStationInfo::parse(&bytes).unwrap()
    }

    fn info_frame(src: u64, seq: u8, lighthouse: u8, info: BaseStationInfo) -> Vec<u8> {
        framed_frame(
            src,
            seq,
            &[Record::StationInfo(StationInfoRepr { lighthouse, info })],
        )
    }

    const S: u64 = 1_000_000_000;

    #[test]
    fn a_block_is_taken_from_a_quorum_of_tracked_motes_and_never_replaced_by_an_invalid_one() {
        let c = config("latest");
        assert_eq!(c.calibration.quorum, 2, "the default quorum");
        let mut p = pipeline(&c);
        let mut sink = Collect::default();
        let schema: serde_json::Value = serde_json::from_str(STATION_INFO_SCHEMA).unwrap();
        let validator = jsonschema::validator_for(&schema).unwrap();
        // motes 1, 2 and 3 are tracked
        for m in 1..=3u64 {
            p.push(0, &round(m, 0, 0, POINT_1), 9 * S, &mut sink);
        }
        let a = block(0x51B0_0000, 1.0);
        // from an address that is not tracked: ignored
        p.push(0, &info_frame(99, 0, 0, a), 10 * S, &mut sink);
        assert_eq!(p.counters().station_info_unadmitted, 1);
        // from mote 1 alone: a vote, not taken
        p.push(0, &info_frame(1, 1, 0, a), 10 * S, &mut sink);
        assert!(p.station_info(0).is_none());
        assert_eq!(p.counters().station_info_pending, 1);
        // mote 2 agrees: taken, published, applied
        p.push(0, &info_frame(2, 1, 0, a), 11 * S, &mut sink);
        let cal_a = FactoryCalibration::from_rotors(&a.fcal);
        assert_eq!(p.station_info(0).unwrap().id, "51b00000");
        assert_eq!(p.applied_calibration(0), Some(cal_a));
        // mote 3 sends it too: unchanged, not published again
        p.push(0, &info_frame(3, 1, 0, a), 12 * S, &mut sink);
        assert_eq!(sink.station_infos.len(), 1);
        assert_eq!(p.counters().station_info_changed, 1);

        // A NaN block, an absurd one (a 1 rad phase) and a plausible but wrong one (phase off by
        // 0.01 rad), each from one mote: none is taken.
        let mut nan = a;
        nan.fcal[0].phase = f32::NAN;
        let mut absurd = a;
        absurd.fcal[1].phase = 1.0;
        let mut wrong = a;
        wrong.fcal[0].phase += 0.01;
        // as it comes off the air (float16)
        let wrong = {
            let mut bytes = [0u8; INFO_V6_LEN];
            wrong.emit(&mut bytes);
            BaseStationInfo::parse(&bytes).unwrap()
        };
        p.push(0, &info_frame(1, 2, 0, nan), 13 * S, &mut sink);
        p.push(0, &info_frame(1, 3, 0, absurd), 13 * S, &mut sink);
        assert_eq!(p.counters().station_info_invalid, 2);
        p.push(0, &info_frame(1, 4, 0, wrong), 13 * S, &mut sink);
        let counters = p.counters();
        assert_eq!(counters.station_info_conflicts, 1);
        assert_eq!(p.applied_calibration(0), Some(cal_a));
        assert_eq!(sink.station_infos.len(), 1);
        // The invalid ones from every mote: still never taken.
        for m in 2..=3u64 {
            p.push(0, &info_frame(m, 2, 0, nan), 14 * S, &mut sink);
            p.push(0, &info_frame(m, 3, 0, absurd), 14 * S, &mut sink);
        }
        assert_eq!(p.counters().station_info_invalid, 6);
        assert_eq!(p.applied_calibration(0), Some(cal_a));
        // The plausible one from a second mote: a quorum, taken (a station that really was
        // re-calibrated or replaced is followed).
        p.push(0, &info_frame(2, 4, 0, wrong), 14 * S, &mut sink);
        let cal_wrong = FactoryCalibration::from_rotors(&wrong.fcal);
        assert_eq!(p.applied_calibration(0), Some(cal_wrong));
        assert_eq!(p.counters().station_info_changed, 2);
        assert_eq!(sink.station_infos.len(), 2);
        // Votes expire: a block from mote 1 now and from mote 3 after the vote window is no
        // quorum.
        let mut b = a;
        b.id = 0x0BAD_0000;
        p.push(0, &info_frame(1, 5, 1, b), 20 * S, &mut sink);
        p.push(0, &info_frame(3, 5, 1, b), 20 * S + 61 * S, &mut sink);
        assert!(p.station_info(1).is_none());

        for (_, _, json) in &sink.station_infos {
            let value: serde_json::Value = serde_json::from_slice(json).unwrap();
            let errors: Vec<String> = validator
                .iter_errors(&value)
                .map(|e| e.to_string())
                .collect();
            assert!(errors.is_empty(), "{errors:?} in {value}");
        }
        let first: StationInfoSample = serde_json::from_slice(&sink.station_infos[0].2).unwrap();
        assert_eq!(first.lighthouse, 0);
        assert_eq!(first.id, "51b00000");
        assert_eq!((first.fw_version, first.protocol_version), (436, 6));
        assert_eq!((first.mode, first.hw_version, first.sys_faults), (0, 9, 0));
        assert_eq!(first.accel_dir, [0, 127, -1]);
        assert_eq!(first.mote.to_string(), "0000000000000002");
        assert_eq!(first.gateway, "gw0");
        assert_eq!(first.host_unix_ns, 11 * S);
        // the calibration values exactly as sent (float16 -> f32 -> f64, no rounding on the way)
        assert_eq!(first.fcal[0].phase, Some(f64::from(a.fcal[0].phase)));
        assert_eq!(first.fcal[1].gibmag, Some(f64::from(a.fcal[1].gibmag)));
        assert_eq!(first.fcal[0].gibphase, Some(f64::from(a.fcal[0].gibphase)));
        assert_eq!(p.counters().radio_errors + p.counters().unknown_records, 0);
    }

    #[test]
    fn a_bad_block_from_one_mote_changes_no_pose_and_from_a_quorum_every_pose() {
        let a = block(0x51B0_0000, 1.0);
        let as_sent = |info: BaseStationInfo| {
            let mut bytes = [0u8; INFO_V6_LEN];
            info.emit(&mut bytes);
            BaseStationInfo::parse(&bytes).unwrap()
        };
        let mut nan = a;
        nan.fcal[0].tilt = f32::NAN;
        let mut absurd = a;
        absurd.fcal[0].gibmag = 0.5;
        let mut wrong = a;
        wrong.fcal[0].phase += 0.01;
        let wrong = as_sent(wrong);
        // Three motes tracked, block A taken from two of them; then `bad` from `senders`;
        // then rounds of mote 3: its poses.
        let run = |bad: &[BaseStationInfo], senders: &[u64]| -> Vec<Vec<u8>> {
            let mut p = pipeline(&config("latest"));
            let mut sink = Collect::default();
            for m in 1..=3u64 {
                p.push(0, &round(m, 0, 0, POINT_1), S, &mut sink);
            }
            for m in 1..=2u64 {
                p.push(0, &info_frame(m, 1, 0, a), S, &mut sink);
            }
            for (i, info) in bad.iter().enumerate() {
                for &m in senders {
                    p.push(0, &info_frame(m, 2 + i as u8, 0, *info), 2 * S, &mut sink);
                }
            }
            let mut poses = Collect::default();
            for r in 1..6u32 {
                p.push(
                    0,
                    &round(3, 10 + r as u8, r * 4 * SLOT_TICKS, POINT_2),
                    3 * S,
                    &mut poses,
                );
            }
            poses.poses.into_iter().map(|(_, json)| json).collect()
        };
        let clean = run(&[], &[]);
        assert!(!clean.is_empty());
        for bad in [nan, absurd, wrong] {
            assert_eq!(run(&[bad], &[1]), clean, "one mote's block changed a pose");
        }
        // invalid blocks from every mote: still no pose changes
        assert_eq!(run(&[nan, absurd], &[1, 2, 3]), clean);
        // the plausible one from two motes (the quorum) is applied: every pose moves
        let moved = run(&[wrong], &[1, 2]);
        assert_eq!(moved.len(), clean.len());
        assert!(moved.iter().zip(&clean).all(|(m, c)| m != c));
    }

    #[test]
    fn a_pinned_calibration_is_applied_from_the_start_and_never_replaced() {
        let a = block(0x51B0_0000, 1.0);
        let pin = FactoryCalibration::from_rotors(&a.fcal);
        let mut c = config("latest");
        c.calibration.quorum = 1;
        c.calibration.pins = vec![crate::config::PinnedCalibration {
            lighthouse: 0,
            rotors: pin.axes,
        }];
        c.validate().unwrap();
        let mut p = pipeline(&c);
        let mut sink = Collect::default();
        p.push(0, &round(1, 0, 0, POINT_1), S, &mut sink);
        let mut other = a;
        other.fcal[0].phase += 0.02;
        p.push(0, &info_frame(1, 1, 0, other), 2 * S, &mut sink);
        // published (what the stations say), not applied (the pin stays)
        assert_eq!(sink.station_infos.len(), 1);
        assert_eq!(p.applied_calibration(0), Some(pin));
        // an implausible pin is a config error naming the key
        let mut bad = c.clone();
        bad.calibration.pins[0].rotors[0].tilt = 0.5;
        let err = bad.validate().unwrap_err().to_string();
        assert!(err.contains("calibration.pin.rotors"), "{err}");
    }

    /// Reports of `point` as a mote would send them from stations whose rotors distort their
    /// sweeps by `calibration` (per lighthouse).
    fn distorted_round(
        src: u64,
        seq: u8,
        sync0: u32,
        point: [f64; 3],
        calibration: [FactoryCalibration; 2],
    ) -> Vec<u8> {
        let poses = poses();
        let p = Point3::from(point);
        let mut records = Vec::new();
        for (l, pose) in poses.iter().enumerate() {
            let (az, el) = project(pose, &p).unwrap();
            let measured = calibration[l].distort([az, el]);
            for (a, axis) in [Axis::Azimuth, Axis::Elevation].into_iter().enumerate() {
                records.push(Record::Report(ReportRepr {
                    lighthouse: l as u8,
                    axis,
                    sync_ticks: sync0.wrapping_add((2 * l + a) as u32 * SLOT_TICKS),
                    sweep_ticks: angle_rad_to_sweep_ticks(measured[a], TICK_HZ),
                    ootx_bit: None,
                }));
            }
        }
        framed_frame(src, seq, &records)
    }

    /// Last fix of `mote` after five rounds of `point` seen through distorting stations.
    fn last_position(
        p: &mut Pipeline,
        mote: u64,
        round0: u32,
        cal: [FactoryCalibration; 2],
    ) -> [f64; 3] {
        let mut sink = Collect::default();
        for r in round0..round0 + 5 {
            let sync0 = 1_000_000 + r * 4 * SLOT_TICKS;
            p.push(
                0,
                &distorted_round(mote, r as u8, sync0, POINT_1, cal),
                u64::from(r) * 40_000_000,
                &mut sink,
            );
        }
        let (_, json) = sink.poses.last().expect("fixes");
        serde_json::from_slice::<PoseSample>(json)
            .unwrap()
            .position_m
    }

    #[test]
    fn factory_calibration_corrects_tracked_and_new_motes() {
        let (a, b) = (block(0x51B0_0000, 1.0), block(0x51B0_0001, -0.7));
        let cal = [
            FactoryCalibration::from_rotors(&a.fcal),
            FactoryCalibration::from_rotors(&b.fcal),
        ];
        for on in [true, false] {
            let mut c = config("latest");
            c.tracking.factory_calibration = on;
            // one mote's word is enough here (the quorum has its own test)
            c.calibration.quorum = 1;
            let mut p = pipeline(&c);
            // mote 1 is tracked before the stations' blocks arrive: its angles are distorted
            let before = last_position(&mut p, 1, 0, cal);
            let off = dist(before, POINT_1);
            assert!(off > 0.01, "the calibration moves the fix by {off} m");
            eprintln!("factory calibration {on}: uncalibrated fix {off:.4} m off");
            let mut sink = Collect::default();
            // (sequence numbers just before mote 1's next rounds, as its radio would send them)
            p.push(0, &info_frame(1, 250, 0, a), 0, &mut sink);
            p.push(0, &info_frame(1, 251, 1, b), 0, &mut sink);
            assert_eq!(sink.station_infos.len(), 2, "published either way");
            // mote 1 (tracked) and mote 2 (new) after the blocks
            let tracked = last_position(&mut p, 1, 5, cal);
            let new = last_position(&mut p, 2, 10, cal);
            if on {
                assert_eq!(p.applied_calibration(0), Some(cal[0]));
                assert_eq!(p.applied_calibration(1), Some(cal[1]));
                assert!(
                    dist(tracked, POINT_1) < POSITION_TOL_M,
                    "{tracked:?} ({off} m before)"
                );
                assert!(dist(new, POINT_1) < POSITION_TOL_M, "{new:?}");
            } else {
                assert_eq!(p.applied_calibration(0), None);
                assert!((dist(tracked, POINT_1) - off).abs() < POSITION_TOL_M);
                assert!((dist(new, POINT_1) - off).abs() < POSITION_TOL_M);
            }
        }
    }

    #[test]
    fn a_bad_info_record_is_counted_and_the_frame_s_other_records_still_read() {
        let c = config("latest");
        let mut p = pipeline(&c);
        let mut sink = Collect::default();
        // a frame: an info block of protocol version 5, then a report
        let mut block5 = [0u8; INFO_V6_LEN];
        block(1, 1.0).emit(&mut block5);
        block5[0] = (block5[0] & !0x3f) | 5;
        let mac = mac::Repr::broadcast_data(0xCAFE, 7, 0);
        let mut psdu = [0u8; 127];
        let mut w = framed::FrameWriter::new(&mac, &mut psdu).unwrap();
        w.push_raw(
            lighthouse_proto::report::KIND_STATION_INFO,
            &[&[0], &block5],
        )
        .unwrap();
        let (_, axis, sweep) = sweeps(POINT_1)[0];
        w.push_report(&ReportRepr {
            lighthouse: 0,
            axis,
            sync_ticks: 5,
            sweep_ticks: sweep,
            ootx_bit: None,
        })
        .unwrap();
        let n = w.finish().unwrap();
        let mut out = [0u8; 400];
        let m = encode_sniffer(1, &psdu[..n], 11, &mut out).unwrap();
        p.push(0, &out[..m], 0, &mut sink);
        let counters = p.counters();
        assert_eq!(counters.radio_errors, 1);
        assert_eq!(counters.station_info_received, 0);
        assert_eq!(counters.decoded_reports, 1);
        assert!(sink.station_infos.is_empty());
    }
}

// ---- mote status and the clock in poses ----

mod mote_status {
    use super::*;
    use crate::sample::{ClockModeName, MOTE_STATUS_SCHEMA, MoteStateName, MoteStatusSample};
    use lighthouse_track::clock::ClockEstimator;

    fn validator() -> jsonschema::Validator {
        let schema: serde_json::Value = serde_json::from_str(MOTE_STATUS_SCHEMA).unwrap();
        jsonschema::validator_for(&schema).unwrap()
    }

    /// Parses a status and checks it against the schema.
    fn checked(validator: &jsonschema::Validator, json: &[u8]) -> MoteStatusSample {
        let value: serde_json::Value = serde_json::from_slice(json).unwrap();
        let errors: Vec<String> = validator
            .iter_errors(&value)
            .map(|e| format!("{e} at {}", e.instance_path))
            .collect();
        assert!(errors.is_empty(), "{errors:?} in {value}");
        serde_json::from_slice(json).unwrap()
    }

    /// The four angles of POINT_1 at `rate_hz`, one report per slot, lighthouse B's syncs
    /// 417 us after A's: report `k` as (lighthouse, sync ticks, frame).
    fn report(k: u64, rate_hz: f64, only_a: bool) -> (usize, u32, Vec<u8>) {
        let poses = poses();
        let p3 = Point3::from(POINT_1);
        let (az_a, el_a) = project(&poses[0], &p3).unwrap();
        let (az_b, el_b) = project(&poses[1], &p3).unwrap();
        let angles = [
            (0u8, Axis::Azimuth, az_a),
            (0, Axis::Elevation, el_a),
            (1, Axis::Azimuth, az_b),
            (1, Axis::Elevation, el_b),
        ];
        let i = if only_a {
            (k % 2) as usize
        } else {
            (k % 4) as usize
        };
        let (lighthouse, axis, angle) = angles[i];
        let offset = if lighthouse == 1 {
            417e-6 * rate_hz
        } else {
            0.0
        };
        let sync = (1_000_000.0 + k as f64 * rate_hz / 120.0 + offset) as u32;
        let record = Record::Report(ReportRepr {
            lighthouse,
            axis,
            sync_ticks: sync,
            sweep_ticks: angle_rad_to_sweep_ticks(angle, rate_hz),
            ootx_bit: None,
        });
        (
            usize::from(lighthouse),
            sync,
            framed_frame(1, k as u8, &[record]),
        )
    }

    const SLOT_NS: u64 = 1_000_000_000 / 120;
    const T0_NS: u64 = 1_000_000_000;

    #[test]
    fn the_status_clock_is_the_estimators_and_the_pose_carries_the_rate_it_used() {
        // The mote runs 0.5 % fast of the configured 10.82 MHz, for 10 s.
        let true_hz = TICK_HZ * 1.005;
        let mut c = config("latest");
        c.tracking.clock = ClockMode::Estimate;
        let mut p = pipeline(&c);
        let mut sink = Collect::default();
        // The same syncs through an estimator of our own.
        let mut reference = ClockEstimator::new(TICK_HZ);
        let mut rate_before_last = (0.0, 0.0);
        let n = 1200u64;
        for k in 0..n {
            let (lighthouse, sync, frame) = report(k, true_hz, false);
            rate_before_last = (reference.rate_hz(), reference.std_ppm());
            reference.observe_sync(lighthouse, sync);
            p.push(0, &frame, T0_NS + k * SLOT_NS, &mut sink);
        }
        let last_ns = T0_NS + (n - 1) * SLOT_NS;
        let validator = validator();
        let now = last_ns + 100_000_000;
        p.mote_statuses(now, &mut sink);
        assert_eq!(sink.statuses.len(), 1);
        let (id, json) = &sink.statuses[0];
        assert_eq!(*id, MoteId::Extended(1));
        let status = checked(&validator, json);
        assert_eq!(
            Some(&status),
            p.mote_status(MoteId::Extended(1), now).as_ref()
        );
        assert_eq!(status.mote.to_string(), "0000000000000001");
        assert_eq!(status.gateway, "gw0");
        assert_eq!(status.tracker, "latest");
        assert_eq!(status.state, MoteStateName::Tracking);
        assert_eq!(status.host_unix_ns, now);
        assert!((status.last_heard_age_s - 0.1).abs() < 1e-9);
        assert!((status.last_fix_age_s.unwrap() - 0.1).abs() < 1e-9);
        assert_eq!(status.counters.reports, n);
        assert_eq!(status.counters.measurements, n);
        assert_eq!(status.counters.fixes, sink.poses.len() as u64);
        assert_eq!(status.counters.rejected + status.counters.restarts, 0);
        assert_eq!(status.last_fix_seq, Some(sink.poses.len() as u64 - 1));
        assert!(dist(status.last_position_m.unwrap(), POINT_1) < 2e-3);
        assert!(status.mote_s.unwrap() > 9.9 && status.mote_s.unwrap() < 10.1);
        // The clock fields are the estimator's, exactly.
        let clock = status.clock;
        assert_eq!(clock.mode, ClockModeName::Estimate);
        assert_eq!(clock.nominal_hz, TICK_HZ);
        assert_eq!(clock.rate_hz, reference.rate_hz());
        assert_eq!(clock.std_ppm, Some(reference.std_ppm()));
        assert_eq!(clock.locked, reference.is_locked(CLOCK_LOCK_STD_PPM));
        assert_eq!(clock.lock_std_ppm, CLOCK_LOCK_STD_PPM);
        let events = clock.events.unwrap();
        let stats = reference.stats();
        assert_eq!(
            (events.accepted, events.anchored, events.rejected),
            (stats.accepted, stats.anchored, stats.rejected)
        );
        assert!(events.accepted > n * 9 / 10, "{events:?}");
        // ... and right: within 50 ppm of the true rate, converged, 5000 ppm from nominal.
        let error_ppm = (clock.rate_hz / true_hz - 1.0) * 1e6;
        assert!(error_ppm.abs() < 50.0, "{error_ppm} ppm");
        assert!(clock.locked, "{clock:?}");
        assert!(clock.std_ppm.unwrap() < CLOCK_LOCK_STD_PPM);
        assert!((clock.ppm_from_nominal - 5000.0).abs() < 50.0, "{clock:?}");
        // The last pose says the rate that converted its angle: the estimate before its report.
        let last: PoseSample = serde_json::from_slice(&sink.poses.last().unwrap().1).unwrap();
        let pose_clock = last.clock.expect("a pose clock");
        assert!((pose_clock.rate_hz - rate_before_last.0).abs() < 1e-3);
        assert!((pose_clock.std_ppm.unwrap() - rate_before_last.1).abs() < 1e-3);
        let schema: serde_json::Value = serde_json::from_str(POSE_SCHEMA).unwrap();
        let pose_validator = jsonschema::validator_for(&schema).unwrap();
        let value: serde_json::Value = serde_json::from_slice(&sink.poses[0].1).unwrap();
        assert!(pose_validator.is_valid(&value), "{value}");
        // The pose clock is required by the schema: a pose without it is invalid.
        let mut stripped = value.clone();
        stripped.as_object_mut().unwrap().remove("clock");
        assert!(!pose_validator.is_valid(&stripped));

        // Later: only lighthouse A for 1.5 s, so every fix is refused as stale: coasting.
        for k in n..n + 180 {
            let (_, _, frame) = report(k, true_hz, true);
            p.push(0, &frame, T0_NS + k * SLOT_NS, &mut sink);
        }
        let last_ns = T0_NS + (n + 179) * SLOT_NS;
        let status = p.mote_status(MoteId::Extended(1), last_ns).unwrap();
        assert_eq!(status.state, MoteStateName::Coasting, "{status:?}");
        assert!(status.counters.refused_stale > 0, "{status:?}");
        // Silent for 2 s: lost (still in the table).
        let status = p
            .mote_status(MoteId::Extended(1), last_ns + 2_000_000_000)
            .unwrap();
        assert_eq!(status.state, MoteStateName::Lost);
        assert!((status.last_heard_age_s - 2.0).abs() < 1e-9);

        // A restart (ticks jump far back): taken once three reports agree on the new timeline
        // (one alone is held), counted, the estimate starts over.
        let restart = |k: u32| {
            framed_frame(
                1,
                200 + k as u8,
                &[Record::Report(ReportRepr {
                    lighthouse: 0,
                    axis: Axis::Azimuth,
                    sync_ticks: 10 + k * SLOT_TICKS,
                    // About boresight (pi/2 is rate / 240 ticks).
                    sweep_ticks: 45_000,
                    ootx_bit: None,
                })],
            )
        };
        p.push(0, &restart(0), last_ns + 3_000_000_000, &mut sink);
        assert_eq!(p.counters().clock_resets, 0, "one report is no evidence");
        assert_eq!(p.counters().timeline_held, 1);
        for k in 1..3 {
            p.push(0, &restart(k), last_ns + 3_000_000_000, &mut sink);
        }
        let status = p
            .mote_status(MoteId::Extended(1), last_ns + 3_000_000_000)
            .unwrap();
        assert_eq!(status.counters.restarts, 1);
        assert_eq!(p.counters().clock_resets, 1);
        assert!(!status.clock.locked);
        // three reports since the restart: one anchors, at most two update
        assert!(status.clock.events.unwrap().accepted < 3);
    }

    #[test]
    fn a_fixed_rate_has_no_std_no_lock_and_no_events() {
        let c = config("latest");
        let mut p = pipeline(&c);
        let mut sink = Collect::default();
        for r in 0..5u32 {
            p.push(
                0,
                &round(1, r as u8, 1_000_000 + r * 4 * SLOT_TICKS, POINT_1),
                T0_NS,
                &mut sink,
            );
        }
        p.mote_statuses(T0_NS, &mut sink);
        let status = checked(&validator(), &sink.statuses[0].1);
        assert_eq!(status.clock.mode, ClockModeName::Fixed);
        assert_eq!(status.clock.rate_hz, TICK_HZ);
        assert_eq!(status.clock.std_ppm, None);
        assert_eq!(status.clock.ppm_from_nominal, 0.0);
        assert!(!status.clock.locked);
        assert_eq!(status.clock.events, None);
        let text = String::from_utf8(sink.statuses[0].1.clone()).unwrap();
        assert!(text.contains("\"std_ppm\":null"), "{text}");
        for (_, json) in &sink.poses {
            let pose: PoseSample = serde_json::from_slice(json).unwrap();
            let clock = pose.clock.unwrap();
            assert_eq!(clock.rate_hz, TICK_HZ);
            assert_eq!(clock.std_ppm, None);
        }
    }

    #[test]
    fn a_mote_leaving_the_table_sends_a_last_status_first() {
        let mut c = config("fresh-dlt");
        c.motes.max_motes = 3;
        c.motes.idle_expiry_s = 5.0;
        let mut p = pipeline(&c);
        let mut sink = Collect::default();
        for id in 1..=4u64 {
            p.push(0, &round(id, 0, 0, POINT_1), id * 1_000_000_000, &mut sink);
        }
        // Mote 1 was evicted for mote 4: its last status came just before its removal.
        let validator = validator();
        assert_eq!(
            sink.order,
            vec![
                (MoteId::Extended(1), "status"),
                (MoteId::Extended(1), "removed")
            ]
        );
        let evicted = checked(&validator, &sink.statuses[0].1);
        assert_eq!(evicted.state, MoteStateName::Evicted);
        assert_eq!(evicted.mote.to_string(), "0000000000000001");
        assert_eq!(evicted.counters.reports, 4);
        assert!((evicted.last_heard_age_s - 3.0).abs() < 1e-9);
        // At 8.5 s motes 2 and 3 have been silent > 5 s.
        sink.order.clear();
        sink.statuses.clear();
        p.expire(8_500_000_000, &mut sink);
        let mut expired: Vec<(MoteId, MoteStateName)> = sink
            .statuses
            .iter()
            .map(|(id, json)| (*id, checked(&validator, json).state))
            .collect();
        expired.sort_by_key(|(id, _)| *id);
        assert_eq!(
            expired,
            vec![
                (MoteId::Extended(2), MoteStateName::Expired),
                (MoteId::Extended(3), MoteStateName::Expired)
            ]
        );
        for pair in sink.order.chunks(2) {
            assert_eq!(pair[0].1, "status");
            assert_eq!(pair[1], (pair[0].0, "removed"));
        }
        // The periodic statuses cover exactly the motes still in the table.
        sink.statuses.clear();
        p.mote_statuses(8_500_000_000, &mut sink);
        let ids: Vec<MoteId> = sink.statuses.iter().map(|(id, _)| *id).collect();
        assert_eq!(ids, vec![MoteId::Extended(4)]);
    }

    #[test]
    fn each_gateway_counts_its_own_frames_and_errors() {
        let c = config("latest");
        let mut p = pipeline(&c);
        p.add_gateway("gw1", MoteId::Extended(0xdef), false);
        let mut sink = Collect::default();
        for r in 0..5u32 {
            p.push(
                0,
                &round(1, r as u8, r * 4 * SLOT_TICKS, POINT_1),
                1,
                &mut sink,
            );
        }
        let mut bad = round(2, 0, 0, POINT_2);
        let i = bad.len() / 2;
        bad[i] ^= 0x10;
        p.push(1, &bad, 1, &mut sink);
        p.push(1, &round(2, 1, 4 * SLOT_TICKS, POINT_2), 1, &mut sink);
        let g0 = p.gateway_counters(0).unwrap();
        let g1 = p.gateway_counters(1).unwrap();
        assert_eq!((g0.frames, g0.reports), (5, 20));
        assert_eq!(g0.crc_errors + g0.framing_errors + g0.radio_errors, 0);
        assert_eq!((g1.frames, g1.reports), (1, 4));
        assert_eq!(g1.crc_errors + g1.framing_errors, 1, "{g1:?}");
        let total = p.counters();
        assert_eq!(g0.frames + g1.frames, total.frames);
        assert_eq!(g0.crc_errors + g1.crc_errors, total.crc_errors);
        assert_eq!(g0.reports + g1.reports, total.decoded_reports);
        assert_eq!(p.gateway_counters(2), None);
        assert_eq!(p.tracker_name(), "latest");
    }
}

// ---- forged, replayed and duplicated frames ----

mod attacks {
    use super::*;

    /// `rounds` rounds of mote `src` from round `first` (seq = round), sync 4 slots a round.
    fn rounds(p: &mut Pipeline, sink: &mut Collect, src: u64, first: u32, n: u32) {
        for r in first..first + n {
            p.push(
                0,
                &round(src, r as u8, 1_000_000 + r * 4 * SLOT_TICKS, POINT_1),
                u64::from(r) * 33_000_000,
                sink,
            );
        }
    }

    fn single(src: u64, seq: u8, sync_ticks: u32) -> Vec<u8> {
        let sw = sweeps(POINT_2);
        framed_frame(
            src,
            seq,
            &[Record::Report(ReportRepr {
                lighthouse: 0,
                axis: Axis::Azimuth,
                sync_ticks,
                sweep_ticks: sw[0].2,
                ootx_bit: None,
            })],
        )
    }

    #[test]
    fn one_report_far_ahead_or_behind_does_not_lock_the_mote_out() {
        let c = config("latest");
        let mut p = pipeline(&c);
        let mut sink = Collect::default();
        rounds(&mut p, &mut sink, 1, 0, 10);
        let fixes = p.counters().fixes;
        // A forged report 0.5 s ahead (another seq): taken as time moving on...
        let ahead = 1_000_000 + 10 * 4 * SLOT_TICKS + 60 * SLOT_TICKS;
        p.push(0, &single(1, 100, ahead), 330_000_000, &mut sink);
        // ... then the genuine mote goes on: its reports are behind, and three of them rewind
        // the mote to its real timeline; the track goes on from there.
        rounds(&mut p, &mut sink, 1, 10, 10);
        let c1 = p.counters();
        assert_eq!(c1.timeline_rewinds, 1, "{c1:?}");
        assert_eq!(c1.clock_resets, 0);
        assert!(
            c1.fixes - fixes >= 30,
            "the genuine mote keeps its fixes: {c1:?}"
        );
        let (_, json) = sink.poses.last().unwrap();
        let last: PoseSample = serde_json::from_slice(json).unwrap();
        assert!(dist(last.position_m, POINT_1) < POSITION_TOL_M);
        // A report 10 s behind (a replay of an old frame): held, never a restart while the
        // mote goes on.
        let fixes = c1.fixes;
        p.push(0, &single(1, 200, 10), 660_000_000, &mut sink);
        rounds(&mut p, &mut sink, 1, 20, 5);
        let c2 = p.counters();
        assert_eq!(c2.clock_resets, 0);
        assert_eq!(c2.timeline_rewinds, 1);
        assert!(c2.timeline_rejected >= 1);
        assert_eq!(c2.fixes - fixes, 20, "{c2:?}");
    }

    #[test]
    fn with_jump_confirmation_a_report_ahead_is_held_and_a_real_jump_taken() {
        let mut c = config("latest");
        c.validation.jump_confirm_ms = 250.0;
        let mut p = pipeline(&c);
        let mut sink = Collect::default();
        rounds(&mut p, &mut sink, 1, 0, 10);
        let before = p.counters();
        let ahead = 1_000_000 + 10 * 4 * SLOT_TICKS + 60 * SLOT_TICKS;
        p.push(0, &single(1, 100, ahead), 330_000_000, &mut sink);
        rounds(&mut p, &mut sink, 1, 10, 5);
        let c1 = p.counters();
        assert_eq!(
            c1.measurements - before.measurements,
            20,
            "the forged one is not"
        );
        assert_eq!((c1.timeline_rewinds, c1.timeline_jumps), (0, 0));
        // The mote silent for 1 s, then back: taken after three reports, none lost.
        rounds(&mut p, &mut sink, 1, 45, 3);
        let c2 = p.counters();
        assert_eq!(c2.timeline_jumps, 1);
        assert_eq!(c2.measurements - c1.measurements, 12);
    }

    #[test]
    fn a_frame_heard_twice_is_tracked_once() {
        let c = config("latest");
        let mut p = pipeline(&c);
        p.add_gateway("gw1", MoteId::Extended(0xabd), false);
        let mut sink = Collect::default();
        for r in 0..5u32 {
            let frame = round(1, r as u8, 1_000_000 + r * 4 * SLOT_TICKS, POINT_1);
            // both gateways hear it
            p.push(0, &frame, u64::from(r) * 33_000_000, &mut sink);
            p.push(1, &frame, u64::from(r) * 33_000_000 + 1_000, &mut sink);
        }
        let c1 = p.counters();
        // (the frame that admits the mote marks its sequence number too)
        assert_eq!(c1.duplicate_frames, 5);
        assert_eq!(c1.measurements, 20);
        // A replay of an old frame (seen 3 frames ago) later: dropped.
        p.push(
            0,
            &round(1, 2, 1_000_000 + 2 * 4 * SLOT_TICKS, POINT_1),
            200_000_000,
            &mut sink,
        );
        assert_eq!(p.counters().duplicate_frames, 6);
        assert_eq!(p.counters().measurements, 20);
    }
}

// ---- frame security: forged, replayed, unsecured and unknown-key frames ----

mod security {
    use super::*;
    use crate::mote_keys::Keyring;
    use lighthouse_proto::security::{AuxHeader, Level, secure_psdu};

    const VICTIM: u64 = 0x0012_4b00_0000_0001;
    const KEY: [u8; 16] = *b"victim-mote-key!";

    /// A round of `point` from `src` as a secured frame under `key` with `counter`.
    fn secured_round(
        src: u64,
        seq: u8,
        sync0: u32,
        point: [f64; 3],
        key: &[u8; 16],
        counter: u32,
    ) -> Vec<u8> {
        sniff(&secured_psdu(src, seq, sync0, point, key, counter))
    }

    /// The gateway's 'P' frame of `psdu`.
    fn sniff(psdu: &[u8]) -> Vec<u8> {
        let mut out = [0u8; 400];
        let m = encode_sniffer(1, psdu, 11, &mut out).unwrap();
        out[..m].to_vec()
    }

    fn secured_psdu(
        src: u64,
        seq: u8,
        sync0: u32,
        point: [f64; 3],
        key: &[u8; 16],
        counter: u32,
    ) -> Vec<u8> {
        let records = round_records(sync0, point);
        let mac = mac::Repr::broadcast_data(0xCAFE, src, seq);
        let mut psdu = [0u8; 127];
        let n = framed::emit(&mac, &records, &mut psdu[..127 - 13]).unwrap();
        let aux = AuxHeader {
            level: Level::Mic64,
            frame_counter: counter,
        };
        let n = secure_psdu(key, &aux, &mut psdu, n).unwrap();
        psdu[..n].to_vec()
    }

    fn keyed_pipeline(accept_unsecured: bool) -> Pipeline {
        let c = config("latest");
        let mut settings = c.pipeline();
        settings.security.keyring = std::sync::Arc::new(Keyring::from_keys([(VICTIM, KEY)]));
        settings.security.accept_unsecured = accept_unsecured;
        let mut p = Pipeline::new(&settings, poses()).unwrap();
        p.add_gateway("gw0", MoteId::Extended(0xabc), false);
        p
    }

    fn positions(sink: &Collect, mote: u64) -> Vec<[f64; 3]> {
        sink.poses
            .iter()
            .filter(|(m, _)| *m == MoteId::Extended(mote))
            .map(|(_, json)| {
                let s: PoseSample = serde_json::from_slice(json).unwrap();
                s.position_m
            })
            .collect()
    }

    #[test]
    fn only_the_key_holder_s_fresh_frames_are_tracked_and_every_refusal_is_counted() {
        let mut p = keyed_pipeline(false);
        let mut sink = Collect::default();
        let t = |r: u32| u64::from(r) * 33_000_000;
        let sync = |r: u32| 1_000_000 + r * 4 * SLOT_TICKS;
        // the victim's genuine frames, counters from 7
        let genuine: Vec<Vec<u8>> = (0..6)
            .map(|r| secured_round(VICTIM, r as u8, sync(r), POINT_1, &KEY, 7 + r))
            .collect();
        for (r, f) in genuine.iter().enumerate() {
            p.push(0, f, t(r as u32), &mut sink);
        }
        let before = positions(&sink, VICTIM);
        assert!(!before.is_empty(), "the genuine frames are tracked");
        assert!(before.iter().all(|q| dist(*q, POINT_1) < POSITION_TOL_M));

        // the attacker: the victim's address with fake angles, (1) unsecured, (2) secured under
        // a key of its own, (3) the victim's captured frames replayed, (4) a genuine frame with
        // one bit of its MIC flipped
        let r = 6;
        p.push(0, &round(VICTIM, 60, sync(r), POINT_2), t(r), &mut sink);
        p.push(
            0,
            &secured_round(VICTIM, 61, sync(r + 1), POINT_2, b"attacker's guess", 1_000),
            t(r + 1),
            &mut sink,
        );
        for (k, f) in genuine.iter().enumerate() {
            p.push(0, f, t(r + 2 + k as u32), &mut sink);
        }
        // a genuine frame with one bit of its MIC flipped (and a good FCS over the change)
        let mut flipped = secured_psdu(VICTIM, 62, sync(r + 9), POINT_1, &KEY, 500);
        let fcs_at = flipped.len() - 2;
        flipped[fcs_at - 1] ^= 0x10;
        let crc = mac::fcs::kermit(&flipped[..fcs_at]).to_le_bytes();
        flipped[fcs_at..].copy_from_slice(&crc);
        p.push(0, &sniff(&flipped), t(r + 9), &mut sink);
        // a mote without a key: its secured frames are refused, its unsecured ones tracked
        p.push(
            0,
            &secured_round(0x99, 1, sync(r + 10), POINT_2, &KEY, 1),
            t(r + 10),
            &mut sink,
        );

        let after = positions(&sink, VICTIM);
        assert_eq!(after, before, "nothing forged or replayed became a pose");
        let c = p.counters();
        assert_eq!(c.security_unsecured_refused, 1);
        assert_eq!(
            c.security_bad_mic, 2,
            "the attacker's own key, the flipped MIC"
        );
        assert_eq!(c.security_replayed, 6);
        assert_eq!(c.security_unknown_key, 1);

        // and the victim goes on: a fresh genuine frame is tracked
        p.push(
            0,
            &secured_round(VICTIM, 70, sync(r + 11), POINT_1, &KEY, 13),
            t(r + 11),
            &mut sink,
        );
        assert!(positions(&sink, VICTIM).len() > before.len());
    }

    #[test]
    fn accept_unsecured_lets_a_legacy_mote_with_a_key_through() {
        let mut p = keyed_pipeline(true);
        let mut sink = Collect::default();
        for r in 0..6u32 {
            p.push(
                0,
                &round(VICTIM, r as u8, 1_000_000 + r * 4 * SLOT_TICKS, POINT_1),
                u64::from(r) * 33_000_000,
                &mut sink,
            );
        }
        assert!(!positions(&sink, VICTIM).is_empty());
        assert_eq!(p.counters().security_unsecured_refused, 0);
    }
}

// ---- forwarded batches (the tracker role) ----

mod forwarded {
    use super::*;
    use lighthouse_proto::forward::{BatchRepr, FrameRepr, HEADER_LEN};
    use lighthouse_proto::gateway::{GatewayFrame, StreamDecoder};

    /// The PSDUs of the `'P'` frames in gateway bytes.
    fn psdus(bytes: &[u8]) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        StreamDecoder::new().push(bytes, |f| {
            if let Ok(GatewayFrame::Sniffer(s)) = f {
                out.push(s.psdu.to_vec());
            }
        });
        out
    }

    /// A batch of `psdus` from index `first` of forwarder epoch `epoch`.
    fn batch(epoch: u32, first: u32, psdus: &[Vec<u8>], host_ns: u64) -> Vec<u8> {
        let mut header = [0u8; HEADER_LEN];
        BatchRepr {
            epoch,
            first_frame: first,
            count: psdus.len() as u16,
        }
        .emit(&mut header);
        let mut out = header.to_vec();
        for psdu in psdus {
            let repr = FrameRepr {
                host_ns,
                channel: 11,
                gateway_addr: 1,
                psdu,
            };
            let at = out.len();
            out.resize(at + repr.buffer_len(), 0);
            repr.emit(&mut out[at..]).unwrap();
        }
        out
    }

    #[test]
    fn two_forwarders_hearing_the_same_frames_give_each_measurement_once() {
        let c = config("latest");
        let mut p = pipeline(&c);
        p.add_gateway("gw2", MoteId::Extended(0xabd), false);
        let mut sink = Collect::default();
        for r in 0..6u32 {
            let frame = psdus(&round(1, r as u8, 1_000_000 + r * 4 * SLOT_TICKS, POINT_1));
            let t = u64::from(r) * 33_000_000;
            // gw1 misses round 2, gw2 misses round 4: the union is complete
            if r != 2 {
                p.push_forwarded(0, &batch(7, r, &frame, t), &mut sink);
            }
            if r != 4 {
                p.push_forwarded(1, &batch(9, r, &frame, t + 1_000), &mut sink);
            }
        }
        let c1 = p.counters();
        assert_eq!(c1.measurements, 24, "every round once: {c1:?}");
        assert_eq!(c1.duplicate_frames, 4, "{c1:?}");
        assert_eq!(c1.forwarded_batches, 10);
        assert_eq!(c1.forwarded_frames, 10);
        // the round each missed is a gap in its frame index
        assert_eq!(c1.forwarded_lost, 2, "{c1:?}");
        assert!(c1.fixes > 0);
        let (_, json) = sink.poses.last().unwrap();
        let last: PoseSample = serde_json::from_slice(json).unwrap();
        assert!(dist(last.position_m, POINT_1) < POSITION_TOL_M);
        // the pose's host time is the read time of the first copy (gw1's)
        assert_eq!(last.time.host_unix_ns, 5 * 33_000_000);
        // A copy of round 1 again: a duplicate by its content, wherever the window is.
        let next = psdus(&round(1, 6, 1_000_000 + 6 * 4 * SLOT_TICKS, POINT_1));
        p.push_forwarded(0, &batch(7, 6, &next, 400_000_000), &mut sink);
        let c2 = p.counters();
        let old = psdus(&round(1, 1, 1_000_000 + 4 * SLOT_TICKS, POINT_1));
        p.push_forwarded(1, &batch(9, 6, &old, 33_000_000), &mut sink);
        let c3 = p.counters();
        assert_eq!(c3.duplicate_frames, c2.duplicate_frames + 1, "{c3:?}");
        assert_eq!(c3.measurements, c2.measurements);
        // A late frame not seen before (read 367 ms before the newest report): dropped as
        // late, whatever its sequence number says.
        let stale = psdus(&round(1, 1, 1_000_000 + 4 * SLOT_TICKS + 17, POINT_1));
        p.push_forwarded(1, &batch(9, 7, &stale, 33_000_000), &mut sink);
        let c4 = p.counters();
        assert_eq!(c4.forwarded_late, 1, "{c4:?}");
        assert_eq!(c4.measurements, c2.measurements);
    }

    /// Two forwarders that both held a backlog flush it one after the other, read at the same
    /// time: the second gateway's copies arrive far more than the 32-number sequence window
    /// behind, and are still each tracked once (by content), not taken as a rewind.
    #[test]
    fn a_second_gateways_whole_backlog_after_the_first_is_tracked_once() {
        let c = config("latest");
        let mut p = pipeline(&c);
        p.add_gateway("gw2", MoteId::Extended(0xabd), false);
        let mut sink = Collect::default();
        let rounds: Vec<Vec<Vec<u8>>> = (0..80u32)
            .map(|r| psdus(&round(1, r as u8, 1_000_000 + r * 4 * SLOT_TICKS, POINT_1)))
            .collect();
        let frames: usize = rounds.iter().map(Vec::len).sum();
        let t = 2_000_000_000;
        for (r, frame) in rounds.iter().enumerate() {
            p.push_forwarded(0, &batch(7, r as u32, frame, t), &mut sink);
        }
        let first = p.counters();
        assert_eq!(first.measurements, 320, "{first:?}");
        let poses = sink.poses.len();
        for (r, frame) in rounds.iter().enumerate() {
            p.push_forwarded(1, &batch(9, r as u32, frame, t + 1_000), &mut sink);
        }
        let second = p.counters();
        assert_eq!(second.measurements, 320, "a copy tracked again: {second:?}");
        assert_eq!(second.duplicate_frames, frames as u64, "{second:?}");
        assert_eq!(second.timeline_rewinds, 0, "{second:?}");
        assert_eq!(sink.poses.len(), poses, "a pose published again");
        // both gateways' counters count what each heard
        let (g1, g2) = (
            p.gateway_counters(0).unwrap(),
            p.gateway_counters(1).unwrap(),
        );
        assert_eq!(g1.frames, g2.frames, "{g1:?} {g2:?}");
        // a new frame after the backlog is tracked
        let next = psdus(&round(1, 80, 1_000_000 + 80 * 4 * SLOT_TICKS, POINT_1));
        p.push_forwarded(1, &batch(9, 80, &next, t + 100_000_000), &mut sink);
        assert_eq!(p.counters().measurements, 324);
    }

    #[test]
    fn malformed_batches_are_counted_and_a_new_epoch_is_no_loss() {
        let c = config("latest");
        let mut p = pipeline(&c);
        let mut sink = Collect::default();
        let frame = psdus(&round(1, 0, 1_000_000, POINT_1));
        let good = batch(1, 0, &frame, 0);
        for bad in [
            Vec::new(),
            good[..good.len() - 1].to_vec(),
            [&good[..], &[0u8][..]].concat(),
            b"LF\x02\0garbage-garbage".to_vec(),
        ] {
            p.push_forwarded(0, &bad, &mut sink);
        }
        assert_eq!(p.counters().forwarded_malformed, 4);
        assert_eq!(p.gateway_counters(0).unwrap().framing_errors, 4);
        assert_eq!(p.counters().measurements, 0);
        p.push_forwarded(0, &good, &mut sink);
        // the forwarder restarted (new epoch) from index 0: nothing lost
        let again = psdus(&round(1, 1, 1_000_000 + 4 * SLOT_TICKS, POINT_1));
        p.push_forwarded(0, &batch(2, 0, &again, 33_000_000), &mut sink);
        let c1 = p.counters();
        assert_eq!(c1.forwarded_lost, 0, "{c1:?}");
        assert_eq!(c1.measurements, 8);
        // an unknown gateway slot is ignored
        p.push_forwarded(9, &good, &mut sink);
        assert_eq!(p.counters().forwarded_batches, 2);
    }
}
