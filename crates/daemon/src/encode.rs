//! The JSON encoder of the daemon's hot-path samples: the pipeline's [`PoseEvent`] and
//! [`AnglesEvent`] written as the `lighthouse-api` [`crate::PoseSample`] and
//! [`crate::AnglesSample`] (same fields, same order), with the fixed-decimal number writer of
//! `json.rs` (several times faster than serde's shortest float form; measured by the
//! `pipeline` bench). The other samples (status, station info) go through serde.
use std::f64::consts::PI;

use lighthouse_geometry::LighthousePose;
use lighthouse_proto::Axis;
use lighthouse_track::{Fix, MAX_LIGHTHOUSES};

use crate::MoteId;
use crate::events::{AnglesEvent, PoseEvent};
use crate::json::{fixed, fixed3, opt_fixed, uint};
use crate::sample::{SampleTime, Uncertainty};

/// `event` as its JSON sample.
pub fn pose_json(event: &PoseEvent<'_>) -> Vec<u8> {
    let mut out = Vec::with_capacity(512);
    pose(&mut out, event);
    out
}

/// `event` as its JSON sample.
pub fn angles_json(event: &AnglesEvent<'_>) -> Vec<u8> {
    let mut out = Vec::with_capacity(256);
    angles(&mut out, event);
    out
}

/// The mote id's text (`Address::text`, the one formatting of ids).
fn mote_id(out: &mut Vec<u8>, mote: MoteId) {
    out.extend_from_slice(lighthouse_proto::mac::Address::from(mote).text().as_bytes());
}

/// Appends `event` as an [`crate::AnglesSample`] to `out`.
pub fn angles(out: &mut Vec<u8>, event: &AnglesEvent<'_>) {
    let AnglesEvent {
        mote,
        seq,
        time,
        lighthouse,
        axis,
        angle_rad,
        sweep_ticks,
        gateway,
    } = *event;
    out.extend_from_slice(b"{\"mote\":\"");
    mote_id(out, mote);
    out.extend_from_slice(b"\",\"seq\":");
    uint(out, seq);
    out.push(b',');
    write_time(out, &time);
    out.extend_from_slice(b",\"lighthouse\":");
    uint(out, u64::from(lighthouse));
    out.extend_from_slice(b",\"axis\":");
    out.extend_from_slice(match axis {
        Axis::Azimuth => b"\"azimuth\"".as_slice(),
        Axis::Elevation => b"\"elevation\"".as_slice(),
    });
    out.extend_from_slice(b",\"angle_rad\":");
    fixed(out, angle_rad, 9);
    out.extend_from_slice(b",\"sweep_ticks\":");
    uint(out, u64::from(sweep_ticks));
    out.extend_from_slice(b",\"gateway\":");
    out.extend_from_slice(gateway.json());
    out.push(b'}');
}

/// `"time":{...}` of a sample: ns and ticks as integers, mote seconds to the nanosecond.
fn write_time(out: &mut Vec<u8>, time: &SampleTime) {
    out.extend_from_slice(b"\"time\":{\"host_unix_ns\":");
    uint(out, time.host_unix_ns);
    out.extend_from_slice(b",\"mote_ticks\":");
    uint(out, time.mote_ticks);
    out.extend_from_slice(b",\"mote_s\":");
    fixed(out, time.mote_s, 9);
    out.push(b'}');
}

/// Appends `event` as a [`crate::PoseSample`] to `out`: positions and uncertainties to the
/// micrometre, ages to the microsecond, rms to 1e-6 deg.
pub fn pose(out: &mut Vec<u8>, event: &PoseEvent<'_>) {
    let PoseEvent {
        mote,
        last,
        tracker,
        gateway,
        poses,
    } = *event;
    let fix: &Fix = &last.fix.fix();
    let mut lighthouses = [0u8; MAX_LIGHTHOUSES];
    let mut n = 0;
    for l in fix.lighthouses.iter().filter(|l| *l < MAX_LIGHTHOUSES) {
        lighthouses[n] = l as u8;
        n += 1;
    }
    let lighthouses = &lighthouses[..n];
    out.extend_from_slice(b"{\"mote\":\"");
    mote_id(out, mote);
    out.extend_from_slice(b"\",\"seq\":");
    uint(out, last.seq);
    out.push(b',');
    let time = SampleTime {
        host_unix_ns: last.host_ns,
        mote_ticks: last.mote_ticks,
        mote_s: fix.time_s,
    };
    write_time(out, &time);
    out.extend_from_slice(b",\"position_m\":");
    fixed3(out, fix.position_m, 6);
    out.push(b',');
    let u = uncertainty(fix, lighthouses, poses);
    out.extend_from_slice(b"\"uncertainty\":{\"std_m\":");
    fixed3(out, u.std_m, 6);
    out.extend_from_slice(b",\"covariance_m2\":");
    match &u.covariance_m2 {
        Some(c) => {
            // To 1e-12 m^2: a 1 um standard deviation still has six digits. Symmetric: an
            // entry below the diagonal equal to its mirror copies the mirror's text.
            let mut text = [[(0usize, 0usize); 3]; 3];
            out.push(b'[');
            for (i, row) in c.iter().enumerate() {
                out.extend_from_slice(if i == 0 { b"[" } else { b",[" });
                for (j, &v) in row.iter().enumerate() {
                    if j > 0 {
                        out.push(b',');
                    }
                    let start = out.len();
                    if j < i && v == c[j][i] {
                        let (from, to) = text[j][i];
                        out.extend_from_within(from..to);
                    } else {
                        fixed(out, v, 12);
                    }
                    text[i][j] = (start, out.len());
                }
                out.push(b']');
            }
            out.push(b']');
        }
        None => out.extend_from_slice(b"null"),
    }
    out.extend_from_slice(b"},\"method\":");
    out.extend_from_slice(match fix.method {
        lighthouse_track::Method::Dlt => b"\"dlt\"".as_slice(),
        lighthouse_track::Method::Ekf => b"\"ekf\"".as_slice(),
    });
    out.extend_from_slice(b",\"tracker\":");
    out.extend_from_slice(tracker.json());
    // A figure that is not finite is written as null, a negative one as 0.
    let figure = |v: Option<f64>| v.filter(|v| v.is_finite()).map(|v| v.max(0.0));
    out.extend_from_slice(b",\"quality\":{\"reprojection_rms_deg\":");
    opt_fixed(out, figure(fix.reprojection_rms_deg), 6);
    out.extend_from_slice(b",\"ray_distance_m\":");
    opt_fixed(out, figure(fix.ray_distance_m), 6);
    out.extend_from_slice(b",\"max_angle_age_s\":");
    fixed(
        out,
        if fix.max_age_s.is_finite() {
            fix.max_age_s.max(0.0)
        } else {
            0.0
        },
        6,
    );
    out.extend_from_slice(b",\"angle_ages_s\":");
    out.push(b'[');
    for (i, &l) in lighthouses.iter().enumerate() {
        if i > 0 {
            out.push(b',');
        }
        let ages = last.ages_s[usize::from(l)];
        out.push(b'[');
        opt_fixed(out, (!ages[0].is_nan()).then_some(f64::from(ages[0])), 6);
        out.push(b',');
        opt_fixed(out, (!ages[1].is_nan()).then_some(f64::from(ages[1])), 6);
        out.push(b']');
    }
    out.extend_from_slice(b"],\"class\":\"");
    out.extend_from_slice(fix.quality.name().as_bytes());
    out.extend_from_slice(b"\"},\"lighthouses\":");
    out.push(b'[');
    for (i, &l) in lighthouses.iter().enumerate() {
        if i > 0 {
            out.push(b',');
        }
        uint(out, u64::from(l));
    }
    out.extend_from_slice(b"],\"gateway\":");
    out.extend_from_slice(gateway.json());
    // The rate to the mHz (1e-10 relative), its std to 1e-4 ppm.
    out.extend_from_slice(b",\"clock\":{\"rate_hz\":");
    fixed(out, last.clock_rate_hz, 3);
    out.extend_from_slice(b",\"std_ppm\":");
    opt_fixed(
        out,
        (last.clock_std_ppm.is_finite()).then_some(f64::from(last.clock_std_ppm).max(0.0)),
        4,
    );
    out.extend_from_slice(b"}}");
}

/// `event` as a ROS 2 pose message (`[ros2]`): the host time, the position, and the position
/// covariance of the JSON sample's `uncertainty` (its `covariance_m2`, else `std_m` squared on
/// the diagonal).
pub fn ros2_message<'a>(event: &PoseEvent<'_>, frame_id: &'a str) -> crate::ros2::PoseMessage<'a> {
    let fix: &Fix = &event.last.fix.fix();
    let mut lighthouses = [0u8; MAX_LIGHTHOUSES];
    let mut n = 0;
    for l in fix.lighthouses.iter().filter(|l| *l < MAX_LIGHTHOUSES) {
        lighthouses[n] = l as u8;
        n += 1;
    }
    let u = uncertainty(fix, &lighthouses[..n], event.poses);
    let position_covariance_m2 = u.covariance_m2.unwrap_or_else(|| {
        let mut c = [[0.0; 3]; 3];
        for (i, s) in u.std_m.iter().enumerate() {
            c[i][i] = s * s;
        }
        c
    });
    crate::ros2::PoseMessage {
        stamp_unix_ns: event.last.host_ns,
        frame_id,
        position_m: fix.position_m,
        position_covariance_m2,
    }
}

/// Per-axis std of a fix: from the covariance, else (DLT) the reprojection RMS in radians
/// times the mean range to the lighthouses used (a rough isotropic figure).
fn uncertainty(fix: &Fix, lighthouses: &[u8], poses: &[LighthousePose]) -> Uncertainty {
    if let Some(cov) = fix
        .covariance_m2
        .filter(|c| c.iter().flatten().all(|v| v.is_finite()))
    {
        return Uncertainty {
            std_m: [
                cov[0][0].max(0.0).sqrt(),
                cov[1][1].max(0.0).sqrt(),
                cov[2][2].max(0.0).sqrt(),
            ],
            covariance_m2: Some(cov),
        };
    }
    let rms_rad = fix
        .reprojection_rms_deg
        .filter(|v| v.is_finite())
        .unwrap_or(0.0)
        * PI
        / 180.0;
    let p = fix.position_m;
    let (sum, count) = lighthouses
        .iter()
        .filter_map(|l| poses.get(usize::from(*l)))
        .map(|pose| {
            let c = pose.center_world_m();
            ((p[0] - c.x).powi(2) + (p[1] - c.y).powi(2) + (p[2] - c.z).powi(2)).sqrt()
        })
        .fold((0.0, 0usize), |(s, n), r| (s + r, n + 1));
    let mean_range = if count == 0 { 0.0 } else { sum / count as f64 };
    let std = (rms_rad * mean_range).max(0.0);
    Uncertainty {
        std_m: [std; 3],
        covariance_m2: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::table::{LastPose, StoredFix};
    use lighthouse_track::{LighthouseSet, Method};

    #[test]
    fn a_pose_with_a_covariance_is_its_typed_sample() {
        let fix = Fix {
            time_s: 12.5,
            position_m: [0.1, 0.6, 0.9],
            covariance_m2: Some([
                [4e-6, 1e-7, -2e-7],
                [1e-7, 9e-6, 3e-7],
                [-2e-7, 3e-7, 1.6e-5],
            ]),
            method: Method::Ekf,
            reprojection_rms_deg: Some(0.02),
            ray_distance_m: None,
            max_age_s: 0.01,
            lighthouses: LighthouseSet(0b11),
            quality: lighthouse_track::Quality::Good,
        };
        let last = LastPose {
            fix: StoredFix::new(&fix),
            seq: 7,
            mote_ticks: 135_250_000,
            host_ns: 1_800_000_000_000_000_000,
            gateway: 0,
            ages_s: [
                [0.0, 0.004],
                [0.008, f32::NAN],
                [f32::NAN; 2],
                [f32::NAN; 2],
            ],
            clock_rate_hz: 10.82e6,
            clock_std_ppm: 2.5,
        };
        let poses = lighthouse_data::poses::take5();
        let (tracker, gateway) = (
            crate::events::Name::new("ekf"),
            crate::events::Name::new("gw0"),
        );
        let event = PoseEvent {
            mote: MoteId::Short(0xbeef),
            last: &last,
            tracker: &tracker,
            gateway: &gateway,
            poses: &poses,
        };
        let json = pose_json(&event);
        let text = std::str::from_utf8(&json).unwrap();
        let sample: crate::PoseSample = serde_json::from_slice(&json).unwrap();
        assert_eq!(sample.mote, MoteId::Short(0xbeef));
        assert_eq!(sample.seq, 7);
        assert_eq!(sample.tracker, "ekf");
        assert_eq!(sample.gateway, "gw0");
        assert_eq!(sample.lighthouses, vec![0, 1]);
        assert_eq!(
            sample.quality.angle_ages_s,
            vec![[Some(0.0), Some(0.004)], [Some(0.008), None]]
        );
        let c = sample.uncertainty.covariance_m2.unwrap();
        let input = fix.covariance_m2.unwrap();
        for (i, row) in input.iter().enumerate() {
            for (j, &want) in row.iter().enumerate() {
                assert!(
                    (c[i][j] - want).abs() < 1e-12,
                    "{i}{j}: {} vs {want}\n{text}",
                    c[i][j]
                );
                assert_eq!(c[i][j], c[j][i]);
            }
        }
        // Lower entries copy their mirror's text.
        assert!(
            text.contains(
                "\"covariance_m2\":[[0.000004,0.0000001,-0.0000002],[0.0000001,0.000009,0.0000003],\
                 [-0.0000002,0.0000003,0.000016]]"
            ),
            "{text}"
        );
    }

    #[test]
    fn the_ros2_message_carries_the_json_samples_position_and_covariance() {
        let poses = lighthouse_data::poses::take5();
        let (tracker, gateway) = (
            crate::events::Name::new("latest"),
            crate::events::Name::new("gw0"),
        );
        for covariance_m2 in [
            None,
            Some([[4e-6, 1e-7, 0.0], [1e-7, 9e-6, 0.0], [0.0, 0.0, 1.6e-5]]),
        ] {
            let fix = Fix {
                time_s: 1.0,
                position_m: [0.1, 0.6, 0.9],
                covariance_m2,
                method: Method::Dlt,
                reprojection_rms_deg: Some(0.05),
                ray_distance_m: Some(0.001),
                max_age_s: 0.01,
                lighthouses: LighthouseSet(0b11),
                quality: lighthouse_track::Quality::Coarse,
            };
            let last = LastPose {
                fix: StoredFix::new(&fix),
                seq: 1,
                mote_ticks: 10,
                host_ns: 1_800_000_000_123_456_789,
                gateway: 0,
                ages_s: [[0.0; 2]; 4],
                clock_rate_hz: 10.82e6,
                clock_std_ppm: f32::NAN,
            };
            let event = PoseEvent {
                mote: MoteId::Short(0xbeef),
                last: &last,
                tracker: &tracker,
                gateway: &gateway,
                poses: &poses,
            };
            let sample: crate::PoseSample = serde_json::from_slice(&pose_json(&event)).unwrap();
            let m = ros2_message(&event, "map");
            assert_eq!(
                (m.frame_id, m.stamp_unix_ns),
                ("map", sample.time.host_unix_ns)
            );
            assert_eq!(m.stamp(), (1_800_000_000, 123_456_789));
            for i in 0..3 {
                assert!((m.position_m[i] - sample.position_m[i]).abs() < 1e-6);
                for j in 0..3 {
                    let want = match sample.uncertainty.covariance_m2 {
                        Some(c) => c[i][j],
                        None if i == j => sample.uncertainty.std_m[i].powi(2),
                        None => 0.0,
                    };
                    let got = m.position_covariance_m2[i][j];
                    assert!(
                        (got - want).abs() <= 1e-12 + 2e-6 * want.abs().sqrt(),
                        "{i}{j}: {got} vs {want}"
                    );
                }
            }
            // no covariance: a DLT fix's isotropic std, not zero
            assert!(m.position_covariance_m2[0][0] > 0.0);
            assert_eq!(
                sample.uncertainty.covariance_m2.is_none(),
                covariance_m2.is_none()
            );
        }
    }
}
