//! The status samples the daemon publishes: its own (`lighthouse/daemon/<id>/status`, with
//! every counter of the pipeline) and each gateway's (`lighthouse/gateway/<name>/status`).
//! Schemas: `crates/api/schema/daemon-status.schema.json`, `gateway-status.schema.json`.
use serde::{Deserialize, Serialize};

/// The JSON Schema of [`StatsSnapshot`] (draft 2020-12), as shipped in the repository.
pub const DAEMON_STATUS_SCHEMA: &str = include_str!("../schema/daemon-status.schema.json");

/// The JSON Schema of [`GatewayStats`] (draft 2020-12), as shipped in the repository.
pub const GATEWAY_STATUS_SCHEMA: &str = include_str!("../schema/gateway-status.schema.json");

/// The decode and tracking counters of the pipeline (all since start).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct PipelineCounters {
    /// Gateway bytes fed to the decoder.
    pub bytes: u64,
    /// Gateway (HDLC) frames with a good CRC.
    pub frames: u64,
    /// Gateway frames with a bad CRC-16/X-25.
    pub crc_errors: u64,
    /// Other gateway framing errors (too long, truncated, bad escape).
    pub framing_errors: u64,
    /// Gateway frames of a type other than `'P'` (status, data, logs, unknown kinds).
    pub unknown_frames: u64,
    /// Sniffed 802.15.4 frames that did not parse (bad MAC header, bad FCS, unknown payload
    /// version, truncated records).
    pub radio_errors: u64,
    /// Unknown TLV records inside a framed payload (skipped).
    pub unknown_records: u64,
    /// Sweep reports decoded (framed and legacy).
    pub decoded_reports: u64,
    /// IMU records / packets decoded (not used by the trackers yet).
    pub imu_records: u64,
    /// Reports refused for a NaN or out-of-range angle.
    pub invalid_angles: u64,
    /// Reports refused for an impossible tick value (time running backwards a little).
    pub bad_ticks: u64,
    /// Reports refused for a lighthouse index without a pose.
    pub bad_lighthouse: u64,
    /// Mote restarts detected (time running backwards a lot): clock and tracker reset.
    pub clock_resets: u64,
    /// Measurements given to the trackers.
    pub measurements: u64,
    /// Fixes published.
    pub fixes: u64,
    /// Fixes refused because an angle was older than `tracking.max_angle_age_ms`.
    pub refused_stale: u64,
    /// Motes seen for the first time (or again after expiry).
    pub motes_added: u64,
    /// Motes evicted because the table was full (`motes.max_motes`).
    pub evictions: u64,
    /// Motes expired after `motes.idle_expiry_s` of silence.
    pub expired: u64,
    /// Base-station info records (OOTX blocks decoded by the motes) received.
    pub station_info_received: u64,
    /// Of those, the ones that were new for their lighthouse index or differed from the block
    /// stored for it (each one is logged and published on `lighthouse/base/<index>/info`).
    pub station_info_changed: u64,
    /// Valid station-info records that differ from the block in use for their lighthouse
    /// index (a station replaced, two motes disagreeing on which station is A and which B, or
    /// a forged block), whether or not a quorum then took them.
    pub station_info_conflicts: u64,
    /// Station-info records refused for a non-finite or implausible calibration value.
    pub station_info_invalid: u64,
    /// Station-info records from addresses not tracked (not admitted yet): ignored.
    pub station_info_unadmitted: u64,
    /// Votes for a new or changed block still short of `calibration.quorum`.
    pub station_info_pending: u64,
    /// Framed frames dropped as duplicates: their (mote, sequence number) was seen within
    /// `validation.dedupe_window_ms` (a second gateway's copy, or a replay).
    pub duplicate_frames: u64,
    /// Secured frames from a mote without a key in `security.keys_file`: dropped.
    pub security_unknown_key: u64,
    /// Secured frames whose MIC did not check out (forged, corrupted, another key): dropped.
    pub security_bad_mic: u64,
    /// Secured frames with a good MIC whose frame counter was not above the last accepted from
    /// that mote (a replay): dropped.
    pub security_replayed: u64,
    /// Unsecured frames from a mote that has a key (refused unless
    /// `security.accept_unsecured`): dropped.
    pub security_unsecured_refused: u64,
    /// Reports of addresses not tracked, offered for admission.
    pub candidate_reports: u64,
    /// Reports of candidates off the lighthouse cadence (the candidate's count started over).
    pub candidates_discarded: u64,
    /// Candidates pushed out of the candidate table by newer addresses.
    pub candidates_replaced: u64,
    /// Reports of new addresses not held: their candidate set was full of consistent ones.
    pub candidates_no_slot: u64,
    /// Admissions deferred by the per-gateway admission rate.
    pub admissions_throttled: u64,
    /// Reports held as evidence for a restart or a jump of a tracked mote's time.
    pub timeline_held: u64,
    /// Pending restarts or jumps dropped because the current timeline went on (or another
    /// report contradicted them): what one forged report ahead or behind gets.
    pub timeline_rejected: u64,
    /// Confirmed jumps ahead of a mote's time (a long silence; restarts are `clock_resets`).
    pub timeline_jumps: u64,
    /// Confirmed rewinds: a mote's reports went on behind a report that had been taken
    /// (one report ahead of the mote's real time); its track restarted from them.
    pub timeline_rewinds: u64,
    /// The tracker role: batches received from the forwarders
    /// (`lighthouse/gateway/<id>/frames`).
    pub forwarded_batches: u64,
    /// The tracker role: radio frames in those batches (each then decoded as a gateway's).
    pub forwarded_frames: u64,
    /// The tracker role: frames a forwarder sent that never arrived (gaps in its frame index,
    /// e.g. while the router was down and the forwarder's buffer overflowed).
    pub forwarded_lost: u64,
    /// The tracker role: batches that did not parse (bad magic, version, lengths): dropped.
    pub forwarded_malformed: u64,
    /// The tracker role: forwarded frames read more than 250 ms before their mote's newest
    /// tracked report (a forwarder's late backlog): dropped.
    pub forwarded_late: u64,
}

/// Status of one gateway (the `lighthouse/gateway/<id>/status` sample).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct GatewayStats {
    /// The gateway's name.
    pub name: String,
    /// Its serial device (or `simulator` / the replayed file).
    pub path: String,
    /// Whether the port is open now.
    pub connected: bool,
    /// Bytes read from it.
    pub bytes_read: u64,
    /// Successful opens.
    pub opens: u64,
    /// Failed opens and lost connections.
    pub failures: u64,
    /// Gateway (HDLC) frames with a good CRC decoded from its bytes.
    #[serde(default)]
    pub frames: u64,
    /// Its gateway frames with a bad CRC-16/X-25.
    #[serde(default)]
    pub crc_errors: u64,
    /// Its other gateway framing errors (too long, truncated, bad escape).
    #[serde(default)]
    pub framing_errors: u64,
    /// Its sniffed 802.15.4 frames that did not parse.
    #[serde(default)]
    pub radio_errors: u64,
    /// Sweep reports decoded from its bytes.
    #[serde(default)]
    pub reports: u64,
    /// The forwarder role: radio frames put on `lighthouse/gateway/<name>/frames`.
    #[serde(default)]
    pub forwarded: u64,
    /// The forwarder role: frames dropped because the buffer held while no tracker
    /// subscribed was full (`forwarder.buffer_frames`).
    #[serde(default)]
    pub forward_dropped: u64,
    /// The forwarder role: frames held now, waiting for a tracker.
    #[serde(default)]
    pub forward_buffered: u64,
}

/// A snapshot of all counters (the `lighthouse/daemon/<id>/status` sample and
/// `lighthoused::Daemon::stats`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatsSnapshot {
    /// Seconds since the daemon started.
    pub uptime_s: f64,
    /// The configured tracker (`tracking.tracker`).
    #[serde(default)]
    pub tracker: String,
    /// Motes in the table now.
    pub motes: usize,
    /// Bytes the mote table's entries, trackers and clock estimators take (inline sizes).
    pub mote_table_bytes: usize,
    /// Decode and tracking counters.
    pub pipeline: PipelineCounters,
    /// Samples put on Zenoh (poses, angles, status).
    pub published: u64,
    /// Puts that failed (the session reported an error).
    pub publish_errors: u64,
    /// Queries answered.
    pub queries: u64,
    /// Per gateway (or source) link status.
    pub gateways: Vec<GatewayStats>,
    /// Whether every source has finished (a replay or a simulator with a duration ended).
    pub sources_done: bool,
    /// Liveliness tokens declared now (the daemon's only per-mote Zenoh entities).
    #[serde(default)]
    pub liveliness_tokens: u64,
    /// New motes left without a token: `zenoh.liveliness_max_keys` distinct motes had one.
    #[serde(default)]
    pub liveliness_refused: u64,
    /// Bytes read but dropped at shutdown because the drain ran out of time.
    #[serde(default)]
    pub shutdown_dropped_bytes: u64,
    /// The ROS 2 outlet's counters; absent when `[ros2]` is off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ros2: Option<Ros2Stats>,
    /// `both`, `forwarder` or `tracker` (empty from an older daemon).
    #[serde(default)]
    pub role: String,
    /// Whether the Zenoh session is open (client mode: false while no router answered yet).
    #[serde(default)]
    pub zenoh_connected: bool,
    /// Samples not put because the Zenoh session was not open yet (client mode waiting for
    /// its router).
    #[serde(default)]
    pub unconnected_dropped: u64,
}

/// Counters of the ROS 2 poses (`[ros2]`), apart from [`StatsSnapshot::published`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Ros2Stats {
    /// `PoseWithCovarianceStamped` messages put.
    pub published: u64,
    /// Their puts that failed.
    pub publish_errors: u64,
    /// Publisher liveliness tokens declared now (one per mote that has one).
    pub publisher_tokens: u64,
    /// New motes published without a publisher token: `zenoh.liveliness_max_keys` distinct
    /// motes had one.
    pub tokens_refused: u64,
}
