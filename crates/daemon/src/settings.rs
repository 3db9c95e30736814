//! Settings resolved once (ripgrep's `LowArgs -> HiArgs`): the raw file ([`crate::Config`],
//! what the TOML and the command line's overrides say) checked and turned into what the
//! daemon runs: one [`Source`] with only its own settings, durations as [`Duration`], gateway
//! names resolved, the angle-log replay's fixed tick rate applied to the tracking settings.
use std::path::PathBuf;
use std::time::Duration;

use lighthouse_api::MoteId;

use crate::config::{
    CalibrationConfig, ClockMode, Config, ConfigError, GatewayConfig, MotesConfig, SourceKind,
    TrackingConfig, ValidationConfig, ZenohConfig,
};

/// What feeds the daemon, with its settings.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// Serial gateways (at least one).
    Serial(Vec<SerialGateway>),
    /// The built-in simulator.
    Simulator(SimulatorSettings),
    /// A recording replayed.
    Replay(ReplaySettings),
    /// The tracker role: the batches of these forwarders (gateway ids), from Zenoh.
    Forwarded(Vec<String>),
}

impl Source {
    /// `serial`, `simulator` or `replay`.
    pub fn kind(&self) -> &'static str {
        match self {
            Source::Serial(_) => "serial",
            Source::Simulator(_) => "simulator",
            Source::Replay(_) => "replay",
            Source::Forwarded(_) => "forwarded",
        }
    }
}

/// One serial gateway with its resolved name.
#[derive(Debug, Clone, PartialEq)]
pub struct SerialGateway {
    /// `gateway.name`, or `gw<index>`.
    pub name: String,
    /// Its `[[gateway]]` table.
    pub port: GatewayConfig,
}

/// The built-in simulator's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulatorSettings {
    /// Its scenario file (the built-in demo when unset).
    pub scenario: Option<PathBuf>,
    /// Its seed.
    pub seed: u64,
    /// Simulated seconds per second (0 = as fast as the engine takes it).
    pub speed: f64,
    /// Simulated time per chunk of gateway bytes.
    pub chunk: Duration,
    /// Stop after this much simulated time (and, then, exit).
    pub duration: Option<Duration>,
    /// Write the gateway bytes to this file.
    pub record: Option<PathBuf>,
    /// A failing record write is logged, not fatal.
    pub record_best_effort: bool,
}

/// What a replay reads.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ReplayInput {
    /// An angle log, re-encoded as the paper's legacy frames.
    AngleLog(PathBuf),
    /// A capture of raw gateway bytes.
    Capture(PathBuf),
}

/// A replay's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplaySettings {
    /// The file.
    pub input: ReplayInput,
    /// x real time (0 = as fast as possible).
    pub speed: f64,
    /// The mote the legacy frames belong to.
    pub legacy_mote: MoteId,
    /// The tick rate the angle log is re-encoded (and decoded) at, Hz.
    pub tick_hz: f64,
    /// Stop the daemon when the replay ends.
    pub exit_at_end: bool,
}

/// What the I/O-free pipeline is built from.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PipelineSettings {
    /// `[tracking]` (with `[tracking.ekf]`).
    pub tracking: TrackingConfig,
    /// `[motes]`.
    pub motes: MotesConfig,
    /// `[validation]`.
    pub validation: ValidationConfig,
    /// `[calibration]`.
    pub calibration: CalibrationConfig,
    /// `[security]`, its key file read.
    pub security: SecuritySettings,
}

/// Frame security as the pipeline runs it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SecuritySettings {
    /// The motes' keys (`security.keys_file`; empty without one).
    pub keyring: std::sync::Arc<crate::mote_keys::Keyring>,
    /// `security.accept_unsecured`.
    pub accept_unsecured: bool,
}

/// The housekeeping periods and the shutdown bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Times {
    /// Status samples (`log.status_interval_s`).
    pub status: Duration,
    /// The summary line (`log.summary_interval_s`; none = off).
    pub summary: Option<Duration>,
    /// Mote expiry checks (a quarter of `motes.idle_expiry_s`, 50 ms to 1 s).
    pub expire: Duration,
    /// At most this long to drain the bytes read at shutdown (`log.shutdown_drain_s`).
    pub shutdown_drain: Duration,
}

/// Everything the daemon runs with.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// `role`.
    pub role: crate::config::Role,
    /// `[forwarder]` (the forwarder role).
    pub forwarder: crate::config::ForwarderConfig,
    /// The source.
    pub source: Source,
    /// The poses file (the simulator's own stations when unset).
    pub poses: Option<PathBuf>,
    /// The pipeline's settings.
    pub pipeline: PipelineSettings,
    /// `[zenoh]`.
    pub zenoh: ZenohConfig,
    /// The daemon id of the status key (`zenoh.daemon_id`, default the host name).
    pub daemon_id: String,
    /// Publishers block instead of dropping (`zenoh.congestion`).
    pub block: bool,
    /// `[ros2]`: poses also as ROS 2 messages through rmw_zenoh's format.
    pub ros2: Option<crate::config::Ros2Config>,
    /// Housekeeping periods.
    pub times: Times,
    /// Stop when the sources end (a replay with `exit_at_end`, a simulator with a duration).
    pub exit_at_end: bool,
}

impl Config {
    /// The pipeline's part of the configuration.
    pub fn pipeline(&self) -> PipelineSettings {
        PipelineSettings {
            tracking: self.tracking.clone(),
            motes: self.motes.clone(),
            validation: self.validation.clone(),
            calibration: self.calibration.clone(),
            // the key file is read by `Settings::resolve`
            security: SecuritySettings {
                keyring: Default::default(),
                accept_unsecured: self.security.accept_unsecured,
            },
        }
    }
}

impl Settings {
    /// Checks `config` ([`Config::validate`]) and resolves it.
    pub fn resolve(config: Config) -> Result<Settings, ConfigError> {
        config.validate()?;
        let kind = config.effective_source();
        let mut pipeline = config.pipeline();
        if let Some(path) = &config.security.keys_file {
            let keyring =
                crate::mote_keys::Keyring::load(path).map_err(|e| ConfigError::Value {
                    key: "security.keys_file",
                    message: e.to_string(),
                })?;
            tracing::info!(motes = keyring.len(), file = %path.display(), "mote keys loaded");
            pipeline.security.keyring = std::sync::Arc::new(keyring);
        }
        let source = match kind {
            _ if config.role == crate::config::Role::Tracker => {
                Source::Forwarded(config.tracker.forwarders.clone())
            }
            SourceKind::Serial => Source::Serial(
                config
                    .gateways
                    .iter()
                    .enumerate()
                    .map(|(i, port)| SerialGateway {
                        name: config.gateway_name(i),
                        port: port.clone(),
                    })
                    .collect(),
            ),
            SourceKind::Replay => {
                let r = &config.replay;
                let input = match (&r.angle_log, &r.capture) {
                    (Some(log), _) => ReplayInput::AngleLog(log.clone()),
                    (None, Some(capture)) => ReplayInput::Capture(capture.clone()),
                    (None, None) => {
                        return Err(ConfigError::Value {
                            key: "replay",
                            message: "set `replay.angle_log` or `replay.capture`".into(),
                        });
                    }
                };
                // An angle log holds angles, re-encoded as ticks at `replay.tick_hz`: decode
                // them at that same fixed rate (an estimate of the recording's clock would
                // distort them).
                if matches!(input, ReplayInput::AngleLog(_)) {
                    if pipeline.tracking.clock != ClockMode::Fixed
                        || pipeline.tracking.tick_hz != r.tick_hz
                    {
                        tracing::info!(tick_hz = r.tick_hz, "angle-log replay: fixed tick rate");
                    }
                    pipeline.tracking.clock = ClockMode::Fixed;
                    pipeline.tracking.tick_hz = r.tick_hz;
                }
                Source::Replay(ReplaySettings {
                    input,
                    speed: r.speed,
                    legacy_mote: r.legacy_mote_id,
                    tick_hz: r.tick_hz,
                    exit_at_end: r.exit_at_end,
                })
            }
            SourceKind::Simulator | SourceKind::Auto => {
                let s = &config.simulator;
                Source::Simulator(SimulatorSettings {
                    scenario: s.scenario.clone(),
                    seed: s.seed,
                    speed: s.speed,
                    chunk: Duration::from_millis(s.chunk_ms),
                    duration: s.duration_s.map(Duration::from_secs_f64),
                    record: s.record.clone(),
                    record_best_effort: s.record_best_effort,
                })
            }
        };
        let exit_at_end = match &source {
            Source::Replay(r) => r.exit_at_end,
            Source::Simulator(s) => s.duration.is_some(),
            Source::Serial(_) | Source::Forwarded(_) => false,
        };
        Ok(Settings {
            role: config.role,
            forwarder: config.forwarder.clone(),
            block: config.zenoh.congestion.blocks(kind),
            daemon_id: config.zenoh.daemon_id.clone().unwrap_or_else(host_name),
            times: Times::of(&config),
            poses: config.poses,
            ros2: config.ros2,
            zenoh: config.zenoh,
            pipeline,
            source,
            exit_at_end,
        })
    }
}

impl Times {
    /// The periods of `config` (its ranges are checked: every conversion here is exact).
    pub fn of(config: &Config) -> Times {
        let secs = |s: f64, lo: f64, hi: f64| {
            Duration::try_from_secs_f64(s.clamp(lo, hi)).unwrap_or(Duration::from_secs(1))
        };
        let summary = config.log.summary_interval_s;
        Times {
            status: secs(config.log.status_interval_s, 0.01, 86_400.0),
            summary: (summary > 0.0).then(|| secs(summary, 0.01, 86_400.0)),
            expire: secs(config.motes.idle_expiry_s / 4.0, 0.05, 1.0),
            shutdown_drain: secs(config.log.shutdown_drain_s, 0.0, 4.0),
        }
    }
}

/// The host name (the default daemon id), reduced to key-safe characters.
fn host_name() -> String {
    let name = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_default();
    let name: String = name
        .trim()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if name.is_empty() {
        "lighthoused".to_string()
    } else {
        name
    }
}
