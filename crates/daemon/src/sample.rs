//! The JSON samples the daemon publishes: a pose per fix (`lighthouse/mote/<id>/pose`, schema
//! in `crates/daemon/schema/pose.schema.json`), a decoded measurement
//! (`lighthouse/mote/<id>/angles`) and a base station's info block
//! (`lighthouse/base/<index>/info`). Subscribers can deserialize them with these types.
use serde::{Deserialize, Serialize};

/// The JSON Schema of [`PoseSample`] (draft 2020-12), as shipped in the repository.
pub const POSE_SCHEMA: &str = include_str!("../schema/pose.schema.json");

/// The JSON Schema of [`AnglesSample`] (draft 2020-12), as shipped in the repository.
pub const ANGLES_SCHEMA: &str = include_str!("../schema/angles.schema.json");

/// The JSON Schema of [`StationInfoSample`] (draft 2020-12), as shipped in the repository.
pub const STATION_INFO_SCHEMA: &str = include_str!("../schema/station-info.schema.json");

/// When a sample was taken, on both clocks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SampleTime {
    /// Host time the bytes carrying the measurement were read, UNIX nanoseconds.
    pub host_unix_ns: u64,
    /// The mote's RF-timer ticks of the measurement's sync pulse, unwrapped (u32 wraps counted).
    pub mote_ticks: u64,
    /// The same time in seconds on the mote's clock (ticks / tick rate in use).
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
}

/// One fix of one mote: the payload of `lighthouse/mote/<mote-id>/pose`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseSample {
    /// The mote id (`<mote-id>` of the key): 16 or 4 lower-case hex digits.
    pub mote: String,
    /// Sequence number of this mote's fixes, from 0; restarts if the mote was expired.
    pub seq: u64,
    /// Time of the fix (of the measurement that produced it).
    pub time: SampleTime,
    /// Position in the world frame of the lighthouse poses, metres.
    pub position_m: [f64; 3],
    /// Uncertainty of the position.
    pub uncertainty: Uncertainty,
    /// `dlt` or `ekf`.
    pub method: lighthouse_track::Method,
    /// The tracker that produced it (`latest`, `fresh-dlt`, `ekf`).
    pub tracker: String,
    /// Quality figures.
    pub quality: Quality,
    /// Indices of the lighthouses whose angles went into the fix (0 = A), ascending.
    pub lighthouses: Vec<u8>,
    /// The gateway (or source) the measurement came through.
    pub gateway: String,
}

/// One decoded sweep measurement: the payload of `lighthouse/mote/<mote-id>/angles`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnglesSample {
    /// The mote id.
    pub mote: String,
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
    pub mote: String,
    /// The gateway (or source) the record came through.
    pub gateway: String,
    /// Host time the record was read, UNIX nanoseconds.
    pub host_unix_ns: u64,
}

impl StationInfoSample {
    /// The sample of `info` received from `mote` through `gateway` at `host_unix_ns`.
    pub fn new(
        info: &lighthouse_proto::report::StationInfoRepr,
        mote: crate::MoteId,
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
            mote: mote.to_string(),
            gateway: gateway.to_string(),
            host_unix_ns,
        }
    }
}
