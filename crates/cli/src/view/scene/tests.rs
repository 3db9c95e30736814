//! Tests of the view's scene model: ellipsoids, states, station visibility, why-lines, refusals.
use super::*;
use lighthouse_api::Method;
use lighthouse_api::sample::{Quality, SampleTime, Uncertainty};
use nalgebra::Matrix3;
use nalgebra::Vector3;

const MOTE: &str = "1415920000000001";

fn pose_json(position: [f64; 3], cov: Option<[[f64; 3]; 3]>, lighthouses: Vec<u8>) -> Vec<u8> {
    let pose = PoseSample {
        mote: MOTE.parse().unwrap(),
        seq: 0,
        time: SampleTime {
            host_unix_ns: 1,
            mote_ticks: 2,
            mote_s: 0.0,
        },
        position_m: position,
        uncertainty: Uncertainty {
            std_m: [0.002, 0.003, 0.004],
            covariance_m2: cov,
        },
        method: Method::Ekf,
        tracker: "ekf".into(),
        quality: Quality {
            reprojection_rms_deg: None,
            ray_distance_m: None,
            max_angle_age_s: 0.0,
            angle_ages_s: vec![],
            class: None,
        },
        lighthouses,
        gateway: "gw0".into(),
        clock: None,
    };
    serde_json::to_vec(&pose).unwrap()
}

fn angles_json(lighthouse: u8, axis: &str) -> Vec<u8> {
    format!(
        r#"{{"mote":"{MOTE}","seq":0,"time":{{"host_unix_ns":1,"mote_ticks":2,"mote_s":0.0}},
        "lighthouse":{lighthouse},"axis":"{axis}","angle_rad":1.5,"sweep_ticks":100,"gateway":"gw0"}}"#
    )
    .into_bytes()
}

fn key(leaf: &str) -> String {
    format!("lighthouse/mote/{MOTE}/{leaf}")
}

fn status_json(state: &str, rejected: u64, stale: u64, measurements: u64) -> Vec<u8> {
    format!(
        r#"{{"mote":"{MOTE}","gateway":"gw1","state":"{state}","recent_s":1.0,
        "host_unix_ns":5,"last_heard_age_s":0.01,"last_fix_age_s":null,"last_fix_seq":null,
        "last_position_m":null,"mote_s":1.0,"tracker":"ekf",
        "counters":{{"reports":10,"rejected":{rejected},"refused_stale":{stale},
        "restarts":0,"fixes":0,"measurements":{measurements}}},
        "clock":{{"mode":"estimate","nominal_hz":1e7,"rate_hz":1.0001e7,"std_ppm":40.0,
        "ppm_from_nominal":100.0,"locked":false,"lock_std_ppm":5.0,"events":null}}}}"#
    )
    .into_bytes()
}

#[test]
fn the_ellipsoid_reproduces_the_covariance() {
    let rot = *Rotation3::from_euler_angles(0.3, -0.7, 1.1).matrix();
    let diag = Matrix3::from_diagonal(&Vector3::new(1e-6, 4e-6, 9e-6));
    let cov = rot * diag * rot.transpose();
    let c = [
        [cov[(0, 0)], cov[(0, 1)], cov[(0, 2)]],
        [cov[(1, 0)], cov[(1, 1)], cov[(1, 2)]],
        [cov[(2, 0)], cov[(2, 1)], cov[(2, 2)]],
    ];
    let e = Ellipsoid::from_covariance(&c).unwrap();
    let q =
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(e.q[3], e.q[0], e.q[1], e.q[2]));
    let axes = q.to_rotation_matrix();
    let back = axes.matrix()
        * Matrix3::from_diagonal(&Vector3::from(e.r.map(|r| r * r / CHI2_3_95)))
        * axes.matrix().transpose();
    assert!((back - cov).abs().max() < 1e-15, "{back} vs {cov}");
    let mut radii = e.r;
    radii.sort_by(f64::total_cmp);
    for (r, var) in radii.iter().zip([1e-6, 4e-6, 9e-6]) {
        assert!((r - (CHI2_3_95 * var).sqrt()).abs() < 1e-12);
    }
    assert!(Ellipsoid::from_covariance(&[[f64::NAN; 3]; 3]).is_none());
    let from_std = Ellipsoid::from_std(&[0.001, 0.002, f64::NAN]);
    assert!((from_std.r[1] - 0.002 * CHI2_3_95.sqrt()).abs() < 1e-12);
    assert_eq!(from_std.r[2], 0.0);
}

#[test]
fn a_pose_makes_a_tracking_mote_and_seen_stations() {
    let mut scene = Scene::new(SceneConfig::default());
    scene.set_station_pose(
        0,
        Some("A".into()),
        StationPose {
            center_m: [1.0, 2.0, 3.0],
            rotation_world_to_lighthouse: *Rotation3::from_euler_angles(0.0, 0.0, 0.5).matrix(),
        },
    );
    scene.set_station_pose(
        1,
        Some("B".into()),
        StationPose {
            center_m: [-1.0, 2.0, 3.0],
            rotation_world_to_lighthouse: Matrix3::identity(),
        },
    );
    let cov = [[4e-6, 0.0, 0.0], [0.0, 9e-6, 0.0], [0.0, 0.0, 16e-6]];
    scene
        .ingest(
            &key("pose"),
            &pose_json([0.1, 0.2, 0.3], Some(cov), vec![0]),
            10.0,
        )
        .unwrap();
    let msg = scene.scene_message(10.1);
    assert_eq!(msg.motes.len(), 1);
    let m = &msg.motes[0];
    assert_eq!(m.id, MOTE);
    assert_eq!(m.state, "tracking");
    assert_eq!(m.p, Some([0.1, 0.2, 0.3]));
    let mut r = m.e.unwrap().r;
    r.sort_by(f64::total_cmp);
    assert!((r[2] - (CHI2_3_95 * 16e-6).sqrt()).abs() < 1e-4);
    assert!(msg.stations[0].seen, "A is in the fix");
    assert!(!msg.stations[1].seen, "B is not");
    // The lighthouse-to-world quaternion is the inverse of the file's rotation (z by 0.5 rad).
    let q = msg.stations[0].q.unwrap();
    assert!((q[2] - (-0.25f64).sin()).abs() < 1e-4, "{q:?}");
    // Two seconds later the fix is old: the mote is lost, nothing is seen.
    let later = scene.scene_message(12.5);
    assert_eq!(later.motes[0].state, "lost");
    assert!(!later.stations[0].seen);
    let table = scene.table_message(12.5);
    let why = table.rows[0].why.as_deref().unwrap();
    assert!(
        why.contains("nothing heard for 2.5 s (last through gw0)"),
        "{why}"
    );
}

#[test]
fn the_why_line_names_missing_and_stale_streams() {
    let mut scene = Scene::new(SceneConfig::default());
    let angles = |scene: &mut Scene, lh, axis, t| {
        scene
            .ingest(&key("angles"), &angles_json(lh, axis), t)
            .unwrap()
    };
    assert!(scene.needs_station_poses(), "no station known yet");
    angles(&mut scene, 0, "azimuth", 1.0);
    angles(&mut scene, 0, "elevation", 1.0);
    angles(&mut scene, 1, "azimuth", 0.2);
    let table = scene.table_message(1.1);
    let row = &table.rows[0];
    assert_eq!(row.state, "coasting");
    assert_eq!(row.stations_seen, ["A"]);
    let why = row.why.as_deref().unwrap();
    assert!(why.contains("B az stale 0.9 s"), "{why}");
    assert!(why.contains("B el never received"), "{why}");
    assert!(!why.contains("A az"), "{why}");
    assert!(
        scene.needs_station_poses(),
        "stations known from angles, without poses"
    );
    for index in [0, 1] {
        let pose = StationPose {
            center_m: [0.0; 3],
            rotation_world_to_lighthouse: Matrix3::identity(),
        };
        scene.set_station_pose(index, None, pose);
    }
    assert!(!scene.needs_station_poses());
    let scene_msg = scene.scene_message(1.1);
    assert!(scene_msg.stations[0].seen);
    assert!(!scene_msg.stations[1].seen);
}

#[test]
fn status_deltas_explain_refusals() {
    let mut scene = Scene::new(SceneConfig::default());
    scene
        .ingest(&key("status"), &status_json("coasting", 1, 2, 3), 1.0)
        .unwrap();
    scene
        .ingest(&key("status"), &status_json("coasting", 6, 9, 13), 2.0)
        .unwrap();
    let table = scene.table_message(2.0);
    let row = &table.rows[0];
    assert_eq!(row.state, "coasting");
    assert_eq!(row.gateway, "gw1");
    assert_eq!(row.clock_ppm, Some(100.0));
    assert_eq!(
        row.last_errors,
        Some(ErrorDeltas {
            rejected: 5,
            refused_stale: 7,
            measurements: 10,
            fixes: 0,
            restarts: 0
        })
    );
    let why = row.why.as_deref().unwrap();
    for part in [
        "5 reports rejected by validation",
        "7 fixes refused for stale angles",
        "10 measurements without a fix",
        "clock not locked (std 40 ppm)",
    ] {
        assert!(why.contains(part), "{part}: {why}");
    }
}

#[test]
fn a_token_alone_and_a_departure_are_told() {
    let mut scene = Scene::new(SceneConfig::default());
    scene.liveliness(&format!("lighthouse/alive/{MOTE}"), true, 0.0);
    let table = scene.table_message(0.1);
    let why = table.rows[0].why.clone().unwrap();
    assert!(why.starts_with("only its liveliness token"), "{why}");
    scene
        .ingest(&key("status"), &status_json("expired", 0, 0, 0), 1.0)
        .unwrap();
    assert_eq!(scene.scene_message(2.0).motes[0].state, "expired");
    assert_eq!(
        scene.scene_message(11.5).motes.len(),
        0,
        "pruned after 10 s"
    );
}

#[test]
fn bad_samples_are_counted_not_taken() {
    let mut scene = Scene::new(SceneConfig::default());
    let err = scene.ingest(&key("pose"), b"{not json", 0.0).unwrap_err();
    assert!(err.to_string().contains("/pose"), "{err}");
    scene.ingest("other/mote/x/pose", b"{}", 0.0).unwrap();
    scene
        .ingest(&key("angles"), &angles_json(200, "azimuth"), 0.0)
        .unwrap();
    let c = scene.counters();
    assert_eq!((c.samples, c.malformed, c.other_keys), (3, 2, 1));
    assert_eq!(scene.mote_count(), 0);
}

#[test]
fn the_mote_count_is_bounded() {
    let mut scene = Scene::new(SceneConfig::default());
    for i in 0..(MAX_MOTES as u64 + 5) {
        scene.liveliness(&format!("lighthouse/alive/{:016x}", i + 1), true, 0.0);
    }
    assert_eq!(scene.mote_count(), MAX_MOTES);
    assert_eq!(scene.counters().motes_refused, 5);
}

#[test]
fn a_station_pose_sample_places_the_station() {
    let mut scene = Scene::new(SceneConfig::default());
    let sample = lighthouse_api::StationPoseSample {
        lighthouse: 1,
        name: "B".into(),
        position_m: [1.0, 2.0, 3.0],
        orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        rotation_lighthouse_to_world: [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
        frame: None,
        world_frame: None,
    };
    let json = serde_json::to_vec(&sample).unwrap();
    scene.ingest("lighthouse/base/1/pose", &json, 1.0).unwrap();
    let msg = scene.scene_message(1.0);
    let station = msg.stations.iter().find(|s| s.index == 1).unwrap();
    assert_eq!(station.name, "B");
    assert_eq!(station.center_m, Some([1.0, 2.0, 3.0]));
    assert!(station.q.is_some());
    assert!(scene.ingest("lighthouse/base/1/pose", b"{}", 1.0).is_err());
}
