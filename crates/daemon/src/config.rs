//! The daemon's configuration: TOML (`config/lighthoused.toml`, every key documented in
//! `docs/config.md`), strict about unknown keys, with defaults that run the built-in simulator.
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use lighthouse_api::MoteId;
use lighthouse_track::TrackerKind;
use serde::{Deserialize, Serialize};

/// Errors of loading or checking a configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The TOML did not parse or had an unknown / mistyped key.
    #[error("invalid config{}: {message}", path.as_ref().map(|p| format!(" {}", p.display())).unwrap_or_default())]
    Toml {
        /// The file, when read from one.
        path: Option<PathBuf>,
        /// The TOML parser's message (names the key and line).
        message: String,
    },
    /// A value is out of its allowed range or inconsistent with another.
    #[error("invalid config value `{key}`: {message}")]
    Value {
        /// The dotted key.
        key: &'static str,
        /// What is wrong.
        message: String,
    },
}

/// The whole daemon configuration. See `docs/config.md` for every key.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// What this process does: `both` (default: sources in, poses out), `forwarder` (sources
    /// in, checked radio frames out on `lighthouse/gateway/<id>/frames`) or `tracker`
    /// (forwarders' frames in, poses out).
    pub role: Role,
    /// The forwarder role's batching and buffering.
    pub forwarder: ForwarderConfig,
    /// The tracker role's forwarders.
    pub tracker: TrackerRoleConfig,
    /// Which source feeds the daemon (`auto` = serial gateways if any are configured, else a
    /// replay if one is configured, else the built-in simulator).
    pub source: SourceKind,
    /// Lighthouse poses file (`lighthouse calibrate` output, the JSON of
    /// `shared/data/take5/lighthouses.json`). Required for serial and replay sources; the
    /// simulator uses its own scenario's poses when this is unset.
    pub poses: Option<PathBuf>,
    /// Serial gateways (OpenMote running the OpenWSN sniffer), one `[[gateway]]` table each.
    #[serde(rename = "gateway")]
    pub gateways: Vec<GatewayConfig>,
    /// The built-in simulator.
    pub simulator: SimulatorConfig,
    /// Replay of a recording.
    pub replay: ReplayConfig,
    /// Tracking.
    pub tracking: TrackingConfig,
    /// The mote table's bounds.
    pub motes: MotesConfig,
    /// Measurement validation.
    pub validation: ValidationConfig,
    /// Zenoh session and keys.
    pub zenoh: ZenohConfig,
    /// Logging, summary line, status period, systemd.
    pub log: LogConfig,
    /// Trust in the base stations' factory calibration that the motes radio.
    pub calibration: CalibrationConfig,
    /// 802.15.4 frame security: the motes' keys.
    pub security: SecurityConfig,
    /// ROS 2 poses through rmw_zenoh: on when the section is given (or `--ros2-domain`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ros2: Option<Ros2Config>,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            role: Role::Both,
            forwarder: ForwarderConfig::default(),
            tracker: TrackerRoleConfig::default(),
            source: SourceKind::Auto,
            poses: None,
            gateways: Vec::new(),
            simulator: SimulatorConfig::default(),
            replay: ReplayConfig::default(),
            tracking: TrackingConfig::default(),
            motes: MotesConfig::default(),
            validation: ValidationConfig::default(),
            zenoh: ZenohConfig::default(),
            log: LogConfig::default(),
            calibration: CalibrationConfig::default(),
            security: SecurityConfig::default(),
            ros2: None,
        }
    }
}

/// What a `lighthoused` process does (`role`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Role {
    /// Sources in, tracking, poses out: one process (the default).
    #[default]
    Both,
    /// A gateway host: serial (or simulator / replay) in, the decoded and checked radio frames
    /// out on `<prefix>/gateway/<gateway-id>/frames`, plus each gateway's status. No tracking,
    /// no poses file.
    Forwarder,
    /// The tracker: the forwarders' frames in (`tracker.forwarders`), duplicates of a radio
    /// frame heard by several gateways dropped, poses out. No local source.
    Tracker,
}

impl Role {
    /// `both`, `forwarder` or `tracker`.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Both => "both",
            Role::Forwarder => "forwarder",
            Role::Tracker => "tracker",
        }
    }
}

/// `[forwarder]`: how a forwarder batches its frames and what it holds while no tracker
/// listens.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ForwarderConfig {
    /// A batch is put when it holds this many frames ...
    pub batch_max_frames: usize,
    /// ... or when its first frame is this old, milliseconds.
    pub batch_max_delay_ms: u64,
    /// Frames held per gateway while no tracker subscribes (Zenoh not connected, the tracker
    /// down): beyond this the oldest are dropped and counted (`frames_dropped`).
    pub buffer_frames: usize,
}

impl Default for ForwarderConfig {
    fn default() -> Self {
        ForwarderConfig {
            batch_max_frames: 64,
            batch_max_delay_ms: 5,
            buffer_frames: 100_000,
        }
    }
}

/// `[tracker]`: the tracker role's inputs.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerRoleConfig {
    /// The gateway ids of the forwarders to track (each is `<prefix>/gateway/<id>/frames`);
    /// required with `role = "tracker"`.
    pub forwarders: Vec<String>,
}

/// Which source feeds the daemon.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SourceKind {
    /// Serial gateways if any, else a replay if configured, else the simulator.
    Auto,
    /// The `[[gateway]]` serial ports.
    Serial,
    /// The built-in simulator.
    Simulator,
    /// The `[replay]` recording.
    Replay,
}

/// One serial gateway.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GatewayConfig {
    /// Name used in logs and in the key `lighthouse/gateway/<name>/status`; defaults to
    /// `gw<index>`. Must be a valid single Zenoh key chunk (no `/`, `*`, `$`, `?`, `#`).
    pub name: Option<String>,
    /// The serial device, e.g. `/dev/serial/by-id/usb-...-if00` or `/dev/ttyUSB0`.
    pub path: PathBuf,
    /// Baud rate (8N1, no flow control; XON/XOFF bytes are handled by the decoder).
    pub baud: u32,
    /// Mote id given to the paper's legacy 9-byte frames, which carry no address: 16 or 4
    /// lower-case hex digits.
    pub legacy_mote_id: MoteId,
    /// Check the 802.15.4 FCS of sniffed frames (`false` for the OpenWSN sniffer, whose two
    /// trailing bytes are stale; `true` for a gateway that forwards the real FCS).
    pub check_fcs: bool,
    /// Append every raw byte read from this gateway to this file (for replay and bug reports).
    /// A file that cannot be opened is a startup error unless `record_best_effort`.
    pub record: Option<PathBuf>,
    /// Run without the recording (a warning) when `record` cannot be opened.
    pub record_best_effort: bool,
    /// First reconnect delay after the port is lost or cannot be opened, milliseconds.
    pub retry_initial_ms: u64,
    /// Largest reconnect delay (the delay doubles up to it), milliseconds.
    pub retry_max_ms: u64,
}

impl Default for GatewayConfig {
    fn default() -> Self {
        GatewayConfig {
            name: None,
            path: PathBuf::new(),
            baud: 115_200,
            legacy_mote_id: DEFAULT_LEGACY_MOTE_ID,
            check_fcs: false,
            record: None,
            record_best_effort: false,
            retry_initial_ms: 250,
            retry_max_ms: 5_000,
        }
    }
}

/// Mote id given to legacy frames unless configured.
pub const DEFAULT_LEGACY_MOTE_ID: MoteId = MoteId::Extended(1);

/// The built-in simulator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimulatorConfig {
    /// A scenario TOML file (`lighthouse-sim` format); unset = the built-in demo scenario.
    pub scenario: Option<PathBuf>,
    /// Random seed.
    pub seed: u64,
    /// Simulated seconds per wall-clock second (1.0 = real time; 0 = as fast as possible).
    pub speed: f64,
    /// Length of one chunk of gateway bytes, simulated milliseconds.
    pub chunk_ms: u64,
    /// Stop after this many simulated seconds (unset = run until shut down).
    pub duration_s: Option<f64>,
    /// Append the simulated gateway bytes to this file (a capture for `[replay] capture`).
    /// A file that cannot be opened is a startup error unless `record_best_effort`.
    pub record: Option<PathBuf>,
    /// Run without the recording (a warning) when `record` cannot be opened.
    pub record_best_effort: bool,
}

impl Default for SimulatorConfig {
    fn default() -> Self {
        SimulatorConfig {
            scenario: None,
            seed: 1,
            speed: 1.0,
            chunk_ms: 10,
            duration_s: None,
            record: None,
            record_best_effort: false,
        }
    }
}

/// Replay of a recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReplayConfig {
    /// A recorded angle log (5-column CSV of `shared/data/*/angles.csv`), replayed as legacy
    /// frames through the same gateway decode path.
    pub angle_log: Option<PathBuf>,
    /// A raw gateway byte capture (as written by `[[gateway]] record`).
    pub capture: Option<PathBuf>,
    /// Replay speed: 1.0 = the recording's own pace (angle logs are paced by their mote ticks;
    /// captures, which carry no times, at 115200 baud / 10 bits per byte); 0 = as fast as
    /// possible.
    pub speed: f64,
    /// Mote id of the replayed legacy frames (16 or 4 lower-case hex digits).
    pub legacy_mote_id: MoteId,
    /// Tick rate used to turn the angle log's degrees back into ticks, Hz (the seed's 10.82 MHz).
    pub tick_hz: f64,
    /// Stop the daemon (drain, undeclare, close) when the replay ends; `false` keeps it running.
    pub exit_at_end: bool,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        ReplayConfig {
            angle_log: None,
            capture: None,
            speed: 1.0,
            legacy_mote_id: DEFAULT_LEGACY_MOTE_ID,
            tick_hz: SEED_TICK_HZ,
            exit_at_end: true,
        }
    }
}

pub use lighthouse_data::angles::SEED_TICK_HZ;

/// How each mote's tick rate is known (`fixed` or `estimate`).
pub use lighthouse_track::clock::ClockMode;

/// Tracking.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackingConfig {
    /// Tracker per mote: `ekf` (default: the most accurate, docs/accuracy.md), `fresh-dlt` (DLT
    /// only on angles younger than `max_angle_age_ms`), `latest` (the paper's DLT on the latest
    /// angles), `ekf-smooth`.
    pub tracker: TrackerKind,
    /// `estimate` (default) or `fixed` (see [`ClockMode`]). An angle-log replay always decodes
    /// at the fixed `replay.tick_hz` its angles were encoded with.
    pub clock: ClockMode,
    /// Nominal (fixed) tick rate of the motes, Hz.
    pub tick_hz: f64,
    /// A fix whose oldest angle is older than this is refused (counted as stale), milliseconds;
    /// 0 disables the check. Default 100 ms: each angle is measured every 33 ms, so this
    /// tolerates two missed reports (FACTS.md section 5: stale angles are most of the paper's error).
    pub max_angle_age_ms: f64,
    /// Apply each base station's factory calibration (phase, tilt, curve, gibbous phase and
    /// magnitude per rotor, from the OOTX info block the motes decode and radio) to every
    /// mote's tracker for that lighthouse, as soon as it is first received or changes.
    /// Default true. The info is published on `lighthouse/base/<index>/info` either way.
    pub factory_calibration: bool,
    /// `[tracking.ekf]`: the EKF's model (angle noise per lighthouse and axis, process noise,
    /// gates; `lighthouse_track::EkfConfig`, units in its field names). Defaults: see
    /// `docs/config.md`.
    pub ekf: lighthouse_track::EkfConfig,
}

impl Default for TrackingConfig {
    fn default() -> Self {
        TrackingConfig {
            tracker: TrackerKind::Ekf,
            clock: ClockMode::Estimate,
            tick_hz: SEED_TICK_HZ,
            max_angle_age_ms: 100.0,
            factory_calibration: true,
            ekf: lighthouse_track::EkfConfig::default(),
        }
    }
}

/// The mote table's bounds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotesConfig {
    /// At most this many motes are tracked; a new mote beyond it evicts the longest-idle one.
    pub max_motes: usize,
    /// A mote silent for this long is expired (its liveliness token undeclared), seconds.
    pub idle_expiry_s: f64,
    /// A new address is tracked (and gets a liveliness token) only after this many of its
    /// reports were consistent with the lighthouses' 120 Hz cadence (see `docs/config.md`,
    /// "Admission"); its reports until then are kept and replayed into its tracker. 0 admits
    /// on the first report (every address trusted: closed networks and tests).
    pub admission_reports: u32,
    /// At most this many new motes are admitted per second and gateway (a token bucket)...
    pub admission_rate_per_s: f64,
    /// ... with bursts of up to this many.
    pub admission_burst: u32,
    /// Slots of the candidate table (addresses not admitted yet), rounded up to a multiple of
    /// 4: fixed memory, O(1) per report whatever the flood.
    pub candidate_slots: usize,
}

impl Default for MotesConfig {
    fn default() -> Self {
        MotesConfig {
            max_motes: 4096,
            idle_expiry_s: 10.0,
            admission_reports: 3,
            admission_rate_per_s: 100.0,
            admission_burst: 200,
            candidate_slots: 4096,
        }
    }
}

/// Measurement validation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ValidationConfig {
    /// Smallest valid sweep angle, degrees (the sweep covers 0..180; 90 = boresight).
    pub min_angle_deg: f64,
    /// Largest valid sweep angle, degrees.
    pub max_angle_deg: f64,
    /// A report whose sync time is earlier than the mote's latest by more than this is a mote
    /// restart (clock and tracker reset); smaller backward steps are impossible ticks (dropped,
    /// counted), milliseconds.
    pub restart_backstep_ms: f64,
    /// A report more than this far ahead of the mote's latest (mote time) is a jump: like a
    /// restart, it is taken only once confirmed, milliseconds; 0 (default) takes every forward
    /// step (a wrong one is undone by the mote's next reports: a rewind). Set it where motes
    /// report densely: a forged report ahead then costs nothing, but a mote that was silent
    /// that long comes back ~25 ms later, and sparse reports (farther apart than this) are
    /// lost.
    pub jump_confirm_ms: f64,
    /// A restart, a jump or a step back (a report behind the mote's latest) is taken only after
    /// this many consistent reports on the new timeline with none on the current one meanwhile
    /// (1 = at once; a step back is then never taken).
    pub timeline_confirm_reports: u32,
    /// A frame whose (mote, 802.15.4 sequence number) was seen less than this long ago is a
    /// duplicate (another gateway's copy, or a replay): dropped and counted, milliseconds;
    /// 0 disables the check.
    pub dedupe_window_ms: f64,
}

impl Default for ValidationConfig {
    fn default() -> Self {
        ValidationConfig {
            min_angle_deg: 0.0,
            max_angle_deg: 180.0,
            restart_backstep_ms: 1000.0,
            jump_confirm_ms: 0.0,
            timeline_confirm_reports: 3,
            dedupe_window_ms: 1000.0,
        }
    }
}

/// 802.15.4 frame security (`[security]`): secured frames are checked with their mote's key
/// (AES-128 CCM*, a key per mote), and frames with a bad MIC, an unknown key or a frame counter
/// not above the last accepted one are dropped and counted.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SecurityConfig {
    /// The key file (TOML `[keys]`, mote EUI-64 -> 32 hex digits; refused if its group or others
    /// can access it). Unset: no keys (secured frames are refused as of an unknown key).
    pub keys_file: Option<PathBuf>,
    /// Take unsecured frames from a mote that has a key (legacy firmware that cannot secure its
    /// frames). Default false: a keyed mote's unsecured frames are refused, so nobody can speak
    /// for it without its key.
    pub accept_unsecured: bool,
}

/// Trust in the base-station info blocks the motes decode and radio.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationConfig {
    /// A base station's (new or changed) info block is stored, published and applied only
    /// once this many distinct tracked motes sent the identical block within
    /// `vote_window_s`. Use 1 for a single-mote deployment.
    pub quorum: u32,
    /// How long a mote's report of a block counts as its vote, seconds.
    pub vote_window_s: f64,
    /// Calibrations fixed in the config: for these lighthouse indices the motes' blocks are
    /// published and compared (a difference is a conflict) but never applied.
    #[serde(rename = "pin")]
    pub pins: Vec<PinnedCalibration>,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        CalibrationConfig {
            quorum: 2,
            vote_window_s: 60.0,
            pins: Vec::new(),
        }
    }
}

/// One pinned base-station calibration (`[[calibration.pin]]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PinnedCalibration {
    /// Lighthouse index (0 = A).
    pub lighthouse: u8,
    /// Rotor 0 (azimuth) then rotor 1 (elevation).
    pub rotors: [lighthouse_geometry::AxisCalibration; 2],
}

/// Zenoh session mode (`peer` or `client`).
pub use lighthouse_api::Mode as ZenohMode;

/// What the daemon's publishers do when Zenoh cannot send a sample yet (a slow subscriber or
/// link fills the transmission queue).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Congestion {
    /// `block` when the source is a replay (offline: every pose should arrive), else `drop`.
    #[default]
    Auto,
    /// Drop the sample: a slow subscriber never stalls the serial reader (live sources).
    Drop,
    /// Wait until it can be sent: nothing is lost, and a slow subscriber slows the daemon down.
    Block,
}

impl Congestion {
    /// Whether publishers block, for the daemon's (effective) `source`.
    pub fn blocks(self, source: SourceKind) -> bool {
        match self {
            Congestion::Auto => source == SourceKind::Replay,
            Congestion::Drop => false,
            Congestion::Block => true,
        }
    }
}

/// Zenoh session and keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ZenohConfig {
    /// A zenoh json5 config file; when set it is the base and the keys below override it only
    /// when given explicitly (`listen`/`connect` non-empty, `mode`/`multicast_scouting` set).
    pub config_file: Option<PathBuf>,
    /// `peer` or `client` (default peer when no file is given).
    pub mode: Option<ZenohMode>,
    /// Endpoints to listen on, e.g. `["tcp/0.0.0.0:7447"]`.
    pub listen: Vec<String>,
    /// Endpoints to connect to, e.g. `["tcp/router.example:7447"]`.
    pub connect: Vec<String>,
    /// Multicast scouting (default on when no file is given).
    pub multicast_scouting: Option<bool>,
    /// First key chunk of every key (`lighthouse`).
    pub key_prefix: String,
    /// Publish `lighthouse/mote/<id>/angles` for every decoded measurement.
    pub publish_angles: bool,
    /// Declare a liveliness token `lighthouse/alive/<id>` per active mote.
    pub liveliness: bool,
    /// Tokens are declared for at most this many distinct motes over the process's life (Zenoh
    /// 1.10 keeps a per-peer mapping for every distinct token key and has 65,535 of them; see
    /// `docs/config.md`). A mote that comes back reuses its key.
    pub liveliness_max_keys: usize,
    /// Daemon id in `lighthouse/daemon/<id>/status` (default: the host name).
    pub daemon_id: Option<String>,
    /// Publishers' congestion control: `auto` (block for a replay, drop otherwise), `drop`,
    /// `block`.
    pub congestion: Congestion,
    /// TLS: the CA certificate (PEM) of the router's certificate.
    pub tls_ca: Option<PathBuf>,
    /// TLS: this daemon's certificate (PEM), for mutual TLS (with `tls_key`).
    pub tls_cert: Option<PathBuf>,
    /// TLS: this daemon's private key (PEM).
    pub tls_key: Option<PathBuf>,
    /// Client mode: the first wait before opening the session again when no router answers,
    /// milliseconds (doubled after each failure up to `connect_retry_max_ms`).
    pub connect_retry_initial_ms: u64,
    /// Client mode: the longest wait between two attempts, milliseconds.
    pub connect_retry_max_ms: u64,
}

impl From<checks::OutOfRange> for ConfigError {
    fn from(e: checks::OutOfRange) -> ConfigError {
        ConfigError::Value {
            key: e.key,
            message: e.message,
        }
    }
}

impl ZenohConfig {
    /// The session options of this section (the one Zenoh config builder is
    /// [`lighthouse_api::SessionOptions::zenoh_config`]).
    pub fn session(&self) -> lighthouse_api::SessionOptions {
        lighthouse_api::SessionOptions {
            config_file: self.config_file.clone(),
            mode: self.mode,
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            multicast_scouting: self.multicast_scouting,
            tls_ca: self.tls_ca.clone(),
            tls_cert: self.tls_cert.clone(),
            tls_key: self.tls_key.clone(),
        }
    }
}

impl Default for ZenohConfig {
    fn default() -> Self {
        ZenohConfig {
            config_file: None,
            mode: None,
            listen: Vec::new(),
            connect: Vec::new(),
            multicast_scouting: None,
            key_prefix: "lighthouse".to_string(),
            publish_angles: true,
            liveliness: true,
            liveliness_max_keys: 16_384,
            daemon_id: None,
            congestion: Congestion::Auto,
            tls_ca: None,
            tls_cert: None,
            tls_key: None,
            connect_retry_initial_ms: 250,
            connect_retry_max_ms: 8_000,
        }
    }
}

/// Log output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LogFormat {
    /// Human-readable lines.
    Human,
    /// One JSON object per line (for journald / log shippers).
    Json,
}

/// Logging, summary line, status period, systemd.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LogConfig {
    /// `human` or `json`.
    pub format: LogFormat,
    /// Filter in `RUST_LOG` syntax (`RUST_LOG` overrides it).
    pub level: String,
    /// Period of the one-line summary (motes, fixes/s, a sample position), seconds; 0 = off.
    pub summary_interval_s: f64,
    /// Period of the status samples (daemon and gateways), seconds.
    pub status_interval_s: f64,
    /// On shutdown, bytes already read are processed for at most this long; the rest is
    /// dropped, counted and logged (so SIGTERM is honoured within 5 s), seconds.
    pub shutdown_drain_s: f64,
}

impl Default for LogConfig {
    fn default() -> Self {
        LogConfig {
            format: LogFormat::Human,
            level: "info".to_string(),
            summary_interval_s: 1.0,
            status_interval_s: 1.0,
            shutdown_drain_s: 2.0,
        }
    }
}

impl Config {
    /// Parses and checks a TOML configuration.
    pub fn from_toml_str(text: &str) -> Result<Config, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| ConfigError::Toml {
            path: None,
            message: e.to_string(),
        })?;
        config.validate()?;
        Ok(config)
    }

    /// Reads, parses and checks a TOML configuration file. Relative paths inside it stay
    /// relative to the working directory.
    pub fn load(path: impl AsRef<Path>) -> Result<Config, ConfigError> {
        let config = Config::load_unchecked(path)?;
        config.validate()?;
        Ok(config)
    }

    /// Reads and parses a TOML configuration file (unknown keys are still errors) without the
    /// consistency checks of [`Config::validate`], for callers that apply overrides first (the
    /// command line) and validate after.
    pub fn load_unchecked(path: impl AsRef<Path>) -> Result<Config, ConfigError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        toml::from_str(&text).map_err(|e| ConfigError::Toml {
            path: Some(path.to_path_buf()),
            message: e.to_string(),
        })
    }

    /// The source that will run, with `auto` resolved.
    pub fn effective_source(&self) -> SourceKind {
        match self.source {
            SourceKind::Auto if !self.gateways.is_empty() => SourceKind::Serial,
            SourceKind::Auto
                if self.replay.angle_log.is_some() || self.replay.capture.is_some() =>
            {
                SourceKind::Replay
            }
            SourceKind::Auto => SourceKind::Simulator,
            other => other,
        }
    }

    /// The name of gateway `index` (its `name` or `gw<index>`).
    pub fn gateway_name(&self, index: usize) -> String {
        self.gateways
            .get(index)
            .and_then(|g| g.name.clone())
            .unwrap_or_else(|| format!("gw{index}"))
    }

    /// Checks values and their consistency (ranges, ids, required files for the source).
    /// Does not open files: a missing poses file is reported by [`crate::Daemon::start`].
    // `!(x >= 0.0)` on purpose: NaN must fail every range check.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    pub fn validate(&self) -> Result<(), ConfigError> {
        let value = |key: &'static str, message: String| Err(ConfigError::Value { key, message });
        let source = self.effective_source();
        match source {
            SourceKind::Serial => {
                if self.gateways.is_empty() {
                    return value("source", "`serial` needs at least one [[gateway]]".into());
                }
                if self.poses.is_none() && self.role != Role::Forwarder {
                    return value(
                        "poses",
                        "a poses file is required for serial gateways".into(),
                    );
                }
            }
            SourceKind::Replay => {
                match (&self.replay.angle_log, &self.replay.capture) {
                    (None, None) => {
                        return value(
                            "replay",
                            "`replay` needs `replay.angle_log` or `replay.capture`".into(),
                        );
                    }
                    (Some(_), Some(_)) => {
                        return value(
                            "replay",
                            "set only one of `replay.angle_log` and `replay.capture`".into(),
                        );
                    }
                    _ => {}
                }
                if self.poses.is_none() && self.role != Role::Forwarder {
                    return value("poses", "a poses file is required for a replay".into());
                }
            }
            // their numbers are checked below, whatever the source
            SourceKind::Simulator | SourceKind::Auto => {}
        }
        // Every number is checked finite and in range (the range says what makes sense, and
        // keeps every conversion the daemon makes from it, e.g. to a `Duration`, panic-free).
        let s = &self.simulator;
        range_f("simulator.speed", s.speed, 0.0, 1e6)?;
        range_u("simulator.chunk_ms", s.chunk_ms, 1, 10_000)?;
        if let Some(d) = s.duration_s {
            range_f("simulator.duration_s", d, 0.0, 1e9)?;
        }
        let r = &self.replay;
        range_f("replay.speed", r.speed, 0.0, 1e6)?;
        range_f("replay.tick_hz", r.tick_hz, 1e3, 1e10)?;
        for (i, gateway) in self.gateways.iter().enumerate() {
            if gateway.path.as_os_str().is_empty() {
                return value("gateway.path", format!("gateway {i} has no `path`"));
            }
            range_u("gateway.baud", u64::from(gateway.baud), 50, 100_000_000)?;
            if !is_key_chunk(&self.gateway_name(i)) {
                return value(
                    "gateway.name",
                    format!("{:?} is not a valid key chunk", self.gateway_name(i)),
                );
            }
            range_u(
                "gateway.retry_initial_ms",
                gateway.retry_initial_ms,
                1,
                3_600_000,
            )?;
            range_u("gateway.retry_max_ms", gateway.retry_max_ms, 1, 3_600_000)?;
            if gateway.retry_max_ms < gateway.retry_initial_ms {
                return value(
                    "gateway.retry_initial_ms",
                    format!("gateway {i}: need 0 < retry_initial_ms <= retry_max_ms"),
                );
            }
        }
        let t = &self.tracking;
        range_f("tracking.tick_hz", t.tick_hz, 1e3, 1e10)?;
        range_f(
            "tracking.max_angle_age_ms",
            t.max_angle_age_ms,
            0.0,
            3_600_000.0,
        )?;
        let m = &self.motes;
        range_u("motes.max_motes", m.max_motes as u64, 1, 10_000_000)?;
        range_f("motes.idle_expiry_s", m.idle_expiry_s, 0.01, 86_400.0)?;
        range_u(
            "motes.admission_reports",
            u64::from(m.admission_reports),
            0,
            64,
        )?;
        range_f(
            "motes.admission_rate_per_s",
            m.admission_rate_per_s,
            0.001,
            1e6,
        )?;
        range_u(
            "motes.admission_burst",
            u64::from(m.admission_burst),
            1,
            1_000_000,
        )?;
        range_u(
            "motes.candidate_slots",
            m.candidate_slots as u64,
            4,
            10_000_000,
        )?;
        let v = &self.validation;
        range_f("validation.min_angle_deg", v.min_angle_deg, 0.0, 180.0)?;
        range_f("validation.max_angle_deg", v.max_angle_deg, 0.0, 180.0)?;
        if !(v.min_angle_deg < v.max_angle_deg) {
            return value(
                "validation.min_angle_deg",
                "must be < validation.max_angle_deg".into(),
            );
        }
        range_f(
            "validation.restart_backstep_ms",
            v.restart_backstep_ms,
            0.0,
            3_600_000.0,
        )?;
        range_f(
            "validation.jump_confirm_ms",
            v.jump_confirm_ms,
            0.0,
            3_600_000.0,
        )?;
        range_u(
            "validation.timeline_confirm_reports",
            u64::from(v.timeline_confirm_reports),
            1,
            crate::table::MAX_PENDING_REPORTS as u64,
        )?;
        range_f(
            "validation.dedupe_window_ms",
            v.dedupe_window_ms,
            0.0,
            60_000.0,
        )?;
        range_u(
            "zenoh.liveliness_max_keys",
            self.zenoh.liveliness_max_keys as u64,
            0,
            60_000,
        )?;
        let c = &self.calibration;
        range_u("calibration.quorum", u64::from(c.quorum), 1, 1000)?;
        range_f(
            "calibration.vote_window_s",
            c.vote_window_s,
            0.001,
            86_400.0,
        )?;
        for pin in &c.pins {
            if usize::from(pin.lighthouse) >= lighthouse_track::MAX_LIGHTHOUSES {
                return value(
                    "calibration.pin.lighthouse",
                    format!("{} is not a lighthouse index (0..4)", pin.lighthouse),
                );
            }
            let pinned = lighthouse_geometry::FactoryCalibration { axes: pin.rotors };
            if let Err(why) = pinned.check_plausible() {
                return value("calibration.pin.rotors", why);
            }
        }
        range_f(
            "log.status_interval_s",
            self.log.status_interval_s,
            0.01,
            86_400.0,
        )?;
        if self.log.summary_interval_s != 0.0 {
            range_f(
                "log.summary_interval_s",
                self.log.summary_interval_s,
                0.01,
                86_400.0,
            )
            .map_err(|_| ConfigError::Value {
                key: "log.summary_interval_s",
                message: format!(
                    "{} is not 0 (off) or in [0.01, 86400]",
                    self.log.summary_interval_s
                ),
            })?;
        }
        range_f("log.shutdown_drain_s", self.log.shutdown_drain_s, 0.0, 4.0)?;
        if !is_key_chunk(&self.zenoh.key_prefix) {
            return value(
                "zenoh.key_prefix",
                format!("{:?} is not a valid key chunk", self.zenoh.key_prefix),
            );
        }
        if let Some(id) = &self.zenoh.daemon_id
            && !is_key_chunk(id)
        {
            return value(
                "zenoh.daemon_id",
                format!("{id:?} is not a valid key chunk"),
            );
        }
        if let Some(ros2) = &self.ros2 {
            ros2.validate(self.zenoh.liveliness_max_keys)?;
        }
        let f = &self.forwarder;
        range_u(
            "forwarder.batch_max_frames",
            f.batch_max_frames as u64,
            1,
            lighthouse_proto::forward::MAX_BATCH_FRAMES as u64,
        )?;
        range_u(
            "forwarder.batch_max_delay_ms",
            f.batch_max_delay_ms,
            0,
            10_000,
        )?;
        range_u(
            "forwarder.buffer_frames",
            f.buffer_frames as u64,
            1,
            100_000_000,
        )?;
        let z = &self.zenoh;
        range_u(
            "zenoh.connect_retry_initial_ms",
            z.connect_retry_initial_ms,
            1,
            3_600_000,
        )?;
        range_u(
            "zenoh.connect_retry_max_ms",
            z.connect_retry_max_ms,
            1,
            3_600_000,
        )?;
        if z.connect_retry_max_ms < z.connect_retry_initial_ms {
            return value(
                "zenoh.connect_retry_initial_ms",
                "need connect_retry_initial_ms <= connect_retry_max_ms".into(),
            );
        }
        if z.tls_cert.is_some() != z.tls_key.is_some() {
            return value(
                "zenoh.tls_cert",
                "set both `tls_cert` and `tls_key`, or neither".into(),
            );
        }
        match self.role {
            Role::Tracker => {
                if self.tracker.forwarders.is_empty() {
                    return value(
                        "tracker.forwarders",
                        "`role = \"tracker\"` needs the gateway ids of its forwarders".into(),
                    );
                }
                if self.poses.is_none() {
                    return value("poses", "a poses file is required for the tracker".into());
                }
                if !self.gateways.is_empty() {
                    return value(
                        "role",
                        "a tracker reads its forwarders, not [[gateway]] ports".into(),
                    );
                }
            }
            Role::Forwarder | Role::Both => {
                if !self.tracker.forwarders.is_empty() {
                    return value(
                        "tracker.forwarders",
                        format!(
                            "only read with `role = \"tracker\"` (role is {})",
                            self.role.as_str()
                        ),
                    );
                }
            }
        }
        let mut seen = std::collections::HashSet::new();
        for id in &self.tracker.forwarders {
            if !is_key_chunk(id) {
                return value(
                    "tracker.forwarders",
                    format!("{id:?} is not a valid key chunk"),
                );
            }
            if !seen.insert(id) {
                return value("tracker.forwarders", format!("{id:?} is listed twice"));
            }
        }
        Ok(())
    }
}

/// A TCP endpoint as Zenoh writes it (`tcp/host:port`).
pub fn tcp_endpoint(addr: SocketAddr) -> String {
    format!("tcp/{addr}")
}

mod checks;
use checks::{is_key_chunk, range_f, range_u};
mod ros2;
pub use ros2::Ros2Config;

#[cfg(test)]
mod tests;
