//! The JSON samples the daemon publishes on its per-mote and base-station keys: a pose per fix
//! (`lighthouse/mote/<id>/pose`, schema in `crates/api/schema/pose.schema.json`), a decoded measurement
//! (`lighthouse/mote/<id>/angles`), a mote's status with its clock estimate
//! (`lighthouse/mote/<id>/status`, schema `mote-status.schema.json`) and a base station's info
//! block (`lighthouse/base/<index>/info`) and pose (`lighthouse/base/<index>/pose`, schema
//! `station-pose.schema.json`). Subscribers can deserialize them with these types.
use serde::{Deserialize, Serialize};

use crate::MoteId;

/// The JSON Schema of [`PoseSample`] (draft 2020-12), as shipped in the repository.
pub const POSE_SCHEMA: &str = include_str!("../schema/pose.schema.json");

/// The JSON Schema of [`AnglesSample`] (draft 2020-12), as shipped in the repository.
pub const ANGLES_SCHEMA: &str = include_str!("../schema/angles.schema.json");

/// The JSON Schema of [`StationInfoSample`] (draft 2020-12), as shipped in the repository.
pub const STATION_INFO_SCHEMA: &str = include_str!("../schema/station-info.schema.json");

/// The JSON Schema of [`StationPoseSample`] (draft 2020-12), as shipped in the repository.
pub const STATION_POSE_SCHEMA: &str = include_str!("../schema/station-pose.schema.json");

/// The JSON Schema of [`MoteStatusSample`] (draft 2020-12), as shipped in the repository.
pub const MOTE_STATUS_SCHEMA: &str = include_str!("../schema/mote-status.schema.json");

/// When a sample was taken, on both clocks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SampleTime {
    /// Host time the bytes carrying the measurement were read, UNIX nanoseconds.
    pub host_unix_ns: u64,
    /// The mote's RF-timer ticks of the measurement: when the laser crossed the mote (its sync
    /// pulse's ticks plus the sweep), unwrapped (u32 wraps counted).
    pub mote_ticks: u64,
    /// The same time in seconds on the mote's clock, at the tick rate in use.
    pub mote_s: f64,
}

/// Uncertainty of a position.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Uncertainty {
    /// Per-axis standard deviation, metres: from the covariance when there is one, else (DLT)
    /// the rough isotropic figure `reprojection rms (rad) x mean range to the lighthouses`.
    pub std_m: [f64; 3],
    /// Full position covariance, m^2 (EKF), or null.
    pub covariance_m2: Option<[[f64; 3]; 3]>,
}

/// Quality figures of a fix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Quality {
    /// RMS reprojection error of the angles used (DLT) or of the last innovation (EKF), degrees.
    pub reprojection_rms_deg: Option<f64>,
    /// Closest distance between the measurement rays (two-lighthouse DLT), metres.
    pub ray_distance_m: Option<f64>,
    /// Age of the oldest angle used, seconds.
    pub max_angle_age_s: f64,
    /// For each entry of [`PoseSample::lighthouses`], the ages `[azimuth, elevation]` of that
    /// lighthouse's latest angles at the fix, seconds (null: never measured).
    pub angle_ages_s: Vec<[Option<f64>; 2]>,
    /// The fix's class. Always written by this daemon; optional for older publishers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class: Option<QualityClass>,
}

/// How far a fix can be trusted (the tracker's `Quality`): subscribers that need only precise
/// positions keep `good`; a display can show the others with their ellipsoid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum QualityClass {
    /// Two or more lighthouses fresh, 1-sigma (sqrt of the covariance trace) at most the
    /// tracker's `good_position_std_m` (default 3 cm).
    Good,
    /// Observable, but a larger 1-sigma.
    Coarse,
    /// Only one lighthouse fresh: the range along its ray comes from the motion model.
    UnobservableRange,
}

impl QualityClass {
    /// The name as written in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            QualityClass::Good => "good",
            QualityClass::Coarse => "coarse",
            QualityClass::UnobservableRange => "unobservable-range",
        }
    }
}

/// One fix of one mote: the payload of `lighthouse/mote/<mote-id>/pose`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseSample {
    /// The mote id (`<mote-id>` of the key): 16 or 4 lower-case hex digits.
    pub mote: MoteId,
    /// Sequence number of this mote's fixes, from 0; restarts if the mote was expired.
    pub seq: u64,
    /// Time of the fix (of the measurement that produced it).
    pub time: SampleTime,
    /// Position in the world frame of the lighthouse poses, metres.
    pub position_m: [f64; 3],
    /// Uncertainty of the position.
    pub uncertainty: Uncertainty,
    /// `dlt` or `ekf`.
    pub method: Method,
    /// The tracker that produced it (`latest`, `fresh-dlt`, `ekf`).
    pub tracker: String,
    /// Quality figures.
    pub quality: Quality,
    /// Indices of the lighthouses whose angles went into the fix (0 = A), ascending.
    pub lighthouses: Vec<u8>,
    /// The gateway (or source) the measurement came through.
    pub gateway: String,
    /// The tick rate that converted the fix's latest angle (and its time), with its
    /// uncertainty. Always written by this daemon; optional for older publishers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clock: Option<PoseClock>,
}

/// How a fix was computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Direct Linear Transform on a set of angles.
    Dlt,
    /// Extended Kalman filter on single angles.
    Ekf,
}

impl Method {
    /// The name as written in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Dlt => "dlt",
            Method::Ekf => "ekf",
        }
    }
}

/// The mote clock of a pose: the rate its latest angle was converted with.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseClock {
    /// Tick rate, Hz (the estimate at that report, or the fixed `tracking.tick_hz`).
    pub rate_hz: f64,
    /// 1-sigma uncertainty of the estimate, ppm; null for a fixed rate (`tracking.clock =
    /// "fixed"`).
    pub std_ppm: Option<f64>,
}

/// What a mote is doing, as its status says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MoteStateName {
    /// A fix was published within [`MoteStatusSample::recent_s`].
    Tracking,
    /// Reports arrive (within `recent_s`) but no fix came within `recent_s` (too few
    /// lighthouses seen, stale or rejected angles, the tracker still starting).
    Coasting,
    /// Nothing heard within `recent_s` (the mote stays in the table until the idle expiry).
    Lost,
    /// The last status of a mote removed after `motes.idle_expiry_s` of silence.
    Expired,
    /// The last status of a mote evicted because the table was full (`motes.max_motes`).
    Evicted,
}

impl MoteStateName {
    /// The name as written in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            MoteStateName::Tracking => "tracking",
            MoteStateName::Coasting => "coasting",
            MoteStateName::Lost => "lost",
            MoteStateName::Expired => "expired",
            MoteStateName::Evicted => "evicted",
        }
    }
}

/// Per-mote counters since the mote entered the table (each wraps at 2^32).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MoteCountersSample {
    /// Sweep reports received.
    pub reports: u64,
    /// Reports refused by validation (angle out of range, impossible ticks).
    pub rejected: u64,
    /// Fixes refused because an angle was older than `tracking.max_angle_age_ms`.
    pub refused_stale: u64,
    /// Restarts of the mote detected (its clock went back): clock estimate and tracker reset.
    pub restarts: u64,
    /// Fixes published.
    pub fixes: u64,
    /// Measurements given to the tracker.
    pub measurements: u64,
}

/// The clock estimator's event counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClockEventsSample {
    /// Sync times that updated the estimate.
    pub accepted: u64,
    /// Sync times that (re-)anchored the grid phase (first events, new lighthouses, gaps).
    pub anchored: u64,
    /// Sync times rejected as off the 120 Hz grid.
    pub rejected: u64,
}

/// `estimate` or `fixed` (`tracking.clock`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClockModeName {
    /// Estimated per mote from the lighthouse cadence.
    Estimate,
    /// The fixed `tracking.tick_hz`.
    Fixed,
}

impl ClockModeName {
    /// The name as written in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            ClockModeName::Estimate => "estimate",
            ClockModeName::Fixed => "fixed",
        }
    }
}

/// A mote's tick rate as the daemon knows it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MoteClockSample {
    /// How the rate is known.
    pub mode: ClockModeName,
    /// The nominal rate the estimate starts from (`tracking.tick_hz`), Hz.
    pub nominal_hz: f64,
    /// The rate in use now, Hz (the estimate, or the fixed rate).
    pub rate_hz: f64,
    /// 1-sigma uncertainty of the estimate, ppm; null for a fixed rate.
    pub std_ppm: Option<f64>,
    /// `(rate_hz / nominal_hz - 1) x 1e6`.
    pub ppm_from_nominal: f64,
    /// The estimate has converged: its grid is running and `std_ppm <= lock_std_ppm`. Always
    /// false for a fixed rate (nothing is estimated).
    pub locked: bool,
    /// The `std_ppm` threshold of `locked`.
    pub lock_std_ppm: f64,
    /// The estimator's event counts; null for a fixed rate.
    pub events: Option<ClockEventsSample>,
}

/// A mote's status: the payload of `lighthouse/mote/<mote-id>/status`, published for every
/// mote in the table every `log.status_interval_s`, and once more with state `expired` or
/// `evicted` when it leaves the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MoteStatusSample {
    /// The mote id (`<mote-id>` of the key).
    pub mote: MoteId,
    /// The gateway (or source) it was last heard through.
    pub gateway: String,
    /// What it is doing.
    pub state: MoteStateName,
    /// The "recent" of the state, seconds.
    pub recent_s: f64,
    /// Host time of this status, UNIX nanoseconds.
    pub host_unix_ns: u64,
    /// Seconds since its last report that the tick checks took (host time).
    pub last_heard_age_s: f64,
    /// Seconds since its last published fix was measured (host time); null: no fix yet.
    pub last_fix_age_s: Option<f64>,
    /// `seq` of its last published fix; null: none.
    pub last_fix_seq: Option<u64>,
    /// Position of its last published fix, metres; null: none.
    pub last_position_m: Option<[f64; 3]>,
    /// Mote time of its latest measurement, seconds on the clock in use (null: none since the
    /// last restart).
    pub mote_s: Option<f64>,
    /// The tracker (`tracking.tracker`).
    pub tracker: String,
    /// Counters since it entered the table.
    pub counters: MoteCountersSample,
    /// Its tick rate.
    pub clock: MoteClockSample,
    /// What its tracker has adapted to (the `ekf` trackers); absent for the others and from
    /// older publishers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptation: Option<AdaptationSample>,
}

/// What a mote's tracker has learned from its innovations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdaptationSample {
    /// The angle noise (1 sigma) in use, degrees, `[azimuth, elevation]` per lighthouse of the
    /// poses (0 = A).
    pub angle_std_deg: Vec<[f64; 2]>,
    /// The motion models' probabilities `[steady, agile]`; null with one model.
    pub motion_models: Option<[f64; 2]>,
    /// The scale of the steady model's process noise learned from the innovations (1 = as
    /// configured); absent where it does not adapt (one motion model, or noise adaptation off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steady_process_scale: Option<f64>,
}

/// One decoded sweep measurement: the payload of `lighthouse/mote/<mote-id>/angles`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnglesSample {
    /// The mote id.
    pub mote: MoteId,
    /// Sequence number of this mote's measurements, from 0.
    pub seq: u64,
    /// Time of the measurement.
    pub time: SampleTime,
    /// Lighthouse index (0 = A).
    pub lighthouse: u8,
    /// `azimuth` or `elevation`.
    pub axis: AxisName,
    /// Sweep angle, radians (pi/2 = boresight).
    pub angle_rad: f64,
    /// The sweep time from sync to laser, mote ticks.
    pub sweep_ticks: u32,
    /// The gateway (or source) it came through.
    pub gateway: String,
}

/// An axis as written in JSON.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AxisName {
    /// The azimuth sweep.
    Azimuth,
    /// The elevation sweep.
    Elevation,
}

impl From<lighthouse_proto::Axis> for AxisName {
    fn from(axis: lighthouse_proto::Axis) -> Self {
        match axis {
            lighthouse_proto::Axis::Azimuth => AxisName::Azimuth,
            lighthouse_proto::Axis::Elevation => AxisName::Elevation,
        }
    }
}

/// The factory calibration of one rotor as the base station sends it (radians and normalised
/// units, float16 on air, exact here); `null` for a value that is NaN or infinite.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RotorCalibrationSample {
    /// Phase offset.
    pub phase: Option<f64>,
    /// Tilt.
    pub tilt: Option<f64>,
    /// Curve.
    pub curve: Option<f64>,
    /// Gibbous phase.
    pub gibphase: Option<f64>,
    /// Gibbous magnitude.
    pub gibmag: Option<f64>,
}

impl From<&lighthouse_proto::ootx::RotorCalibration> for RotorCalibrationSample {
    fn from(c: &lighthouse_proto::ootx::RotorCalibration) -> Self {
        let v = |x: f32| x.is_finite().then_some(f64::from(x));
        RotorCalibrationSample {
            phase: v(c.phase),
            tilt: v(c.tilt),
            curve: v(c.curve),
            gibphase: v(c.gibphase),
            gibmag: v(c.gibmag),
        }
    }
}

/// A base station's OOTX info block as a mote decoded it: the payload of
/// `lighthouse/base/<index>/info` (published when first received or changed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StationInfoSample {
    /// Lighthouse index (0 = A), as the reporting mote attributes the station's syncs.
    pub lighthouse: u8,
    /// The base station's unique id, 8 lower-case hex digits.
    pub id: String,
    /// Firmware version (bits 15..6 of the block's `fw_version`).
    pub fw_version: u16,
    /// OOTX protocol version (bits 5..0; 6).
    pub protocol_version: u16,
    /// Selected mode: 0 = A, 1 = B, 2 = C.
    pub mode: u8,
    /// Hardware version.
    pub hw_version: u8,
    /// Gravity direction seen by the station's accelerometer (i8 per axis, station frame).
    pub accel_dir: [i8; 3],
    /// Fault flags (0 = none).
    pub sys_faults: u8,
    /// Lowest 8 bits of the rotor desynchronisation counter.
    pub sys_unlock_count: u8,
    /// Factory calibration of rotor 0 (azimuth sweep) and rotor 1 (elevation sweep).
    pub fcal: [RotorCalibrationSample; 2],
    /// The mote whose record this is (16 or 4 lower-case hex digits).
    pub mote: MoteId,
    /// The gateway (or source) the record came through.
    pub gateway: String,
    /// Host time the record was read, UNIX nanoseconds.
    pub host_unix_ns: u64,
    /// The station's pose in the daemon's world frame (the poses file's entry at this index);
    /// null when the poses file has none. Optional for older publishers.
    #[serde(default)]
    pub pose: Option<StationPoseSample>,
}

/// A base station's pose as the daemon uses it: the payload of `lighthouse/base/<index>/pose`
/// (put once at start for every lighthouse of the poses file, and answered to a `get`), and
/// the `pose` of its info samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StationPoseSample {
    /// Lighthouse index (0 = A): its position in the poses file.
    pub lighthouse: u8,
    /// Its name in the poses file (`A`, `B`, ...).
    pub name: String,
    /// The station's centre in the world frame, metres.
    pub position_m: [f64; 3],
    /// The station's orientation in the world: the unit quaternion `[x, y, z, w]` (`w >= 0`)
    /// of the lighthouse-to-world rotation (the ROS `geometry_msgs/Pose` convention).
    pub orientation_xyzw: [f64; 4],
    /// The same rotation as a matrix, rows: its columns are the station's axes (+z: the
    /// boresight) in world coordinates. The poses file's `rotation_world_to_lighthouse` is its
    /// transpose.
    pub rotation_lighthouse_to_world: [[f64; 3]; 3],
    /// The poses file's description of the world frame (`frame`), or null.
    pub frame: Option<String>,
    /// How the world frame was chosen (the poses file's `world_frame`), or null.
    pub world_frame: Option<WorldFrameSample>,
}

/// How a world frame was defined (the poses file's `world_frame.method`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FrameMethodName {
    /// Three points given on the command line.
    ThreePoints,
    /// Three points measured with a mote.
    Measured,
    /// A given rigid transform.
    Transform,
}

/// The three points of a frame, in the previous frame, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FramePointsSample {
    /// The new origin.
    pub origin: [f64; 3],
    /// A point on the new +x axis.
    pub on_x: [f64; 3],
    /// A point in the new xy plane (+y side).
    pub in_xy: [f64; 3],
}

/// A rigid transform `X_new = rotation X_old + translation_m` (rotation by rows).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrameTransformSample {
    /// The rotation, rows.
    pub rotation: [[f64; 3]; 3],
    /// The translation, metres.
    pub translation_m: [f64; 3],
}

/// The record of the poses file's last world-frame change (`lighthouse frame`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldFrameSample {
    /// How the frame was defined.
    pub method: FrameMethodName,
    /// The three points (three-points, measured), or null.
    pub points_m: Option<FramePointsSample>,
    /// Free text, or null.
    pub note: Option<String>,
    /// Previous frame -> this frame.
    pub transform: FrameTransformSample,
    /// The poses' frame before the first recorded change -> this frame.
    pub from_original: FrameTransformSample,
    /// When the change was made, UTC, RFC 3339.
    pub applied_utc: String,
}

impl StationInfoSample {
    /// The sample of `info` received from `mote` through `gateway` at `host_unix_ns`.
    pub fn new(
        info: &lighthouse_proto::report::StationInfoRepr,
        mote: MoteId,
        gateway: &str,
        host_unix_ns: u64,
    ) -> StationInfoSample {
        let i = &info.info;
        StationInfoSample {
            lighthouse: info.lighthouse,
            id: format!("{:08x}", i.id),
            fw_version: i.firmware_version(),
            protocol_version: i.protocol_version(),
            mode: i.mode_current,
            hw_version: i.hw_version,
            accel_dir: i.accel_dir,
            sys_faults: i.sys_faults,
            sys_unlock_count: i.sys_unlock_count,
            fcal: [(&i.fcal[0]).into(), (&i.fcal[1]).into()],
            mote,
            gateway: gateway.to_string(),
            host_unix_ns,
            pose: None,
        }
    }
}
