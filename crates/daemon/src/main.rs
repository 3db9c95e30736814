//! The `lighthoused` binary: parse the command line, install logging, run the daemon until
//! SIGINT or SIGTERM (or the end of a replay).
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use lighthoused::Config;
use lighthoused::config::{GatewayConfig, LogFormat, SourceKind, ZenohMode};

/// lighthoused: OpenMote gateway bytes (serial, simulator or replay) in, mote poses on Zenoh
/// out. With no config and no flags it runs the built-in simulator.
///
/// Every flag overrides the config file; each also reads an environment variable.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    /// Config file (TOML, see config/lighthoused.toml and docs/config.md).
    #[arg(short, long, env = "LIGHTHOUSED_CONFIG")]
    config: Option<PathBuf>,
    /// Source: auto, serial, simulator or replay.
    #[arg(long, env = "LIGHTHOUSED_SOURCE", value_parser = parse_source)]
    source: Option<SourceKind>,
    /// Lighthouse poses file (JSON, `lighthouse calibrate` output).
    #[arg(long, env = "LIGHTHOUSED_POSES")]
    poses: Option<PathBuf>,
    /// Serial gateway device (repeatable; replaces the config's gateways).
    #[arg(long = "gateway", env = "LIGHTHOUSED_GATEWAY", value_delimiter = ',')]
    gateways: Vec<PathBuf>,
    /// Baud rate of the --gateway ports.
    #[arg(long, env = "LIGHTHOUSED_BAUD")]
    baud: Option<u32>,
    /// Record the raw bytes of the (first) --gateway, or of the simulator, to this file.
    #[arg(long, env = "LIGHTHOUSED_RECORD")]
    record: Option<PathBuf>,
    /// Replay an angle log (5-column CSV) as legacy frames.
    #[arg(
        long,
        env = "LIGHTHOUSED_REPLAY_ANGLES",
        conflicts_with = "replay_capture"
    )]
    replay_angles: Option<PathBuf>,
    /// Replay a raw gateway byte capture.
    #[arg(long, env = "LIGHTHOUSED_REPLAY_CAPTURE")]
    replay_capture: Option<PathBuf>,
    /// Replay / simulator speed (1 = real time, 0 = as fast as possible).
    #[arg(long, env = "LIGHTHOUSED_SPEED")]
    speed: Option<f64>,
    /// Tracker: ekf (default), fresh-dlt or latest.
    #[arg(long, env = "LIGHTHOUSED_TRACKER")]
    tracker: Option<lighthouse_track::TrackerKind>,
    /// Refuse fixes with an angle older than this, ms (0 = off).
    #[arg(long, env = "LIGHTHOUSED_MAX_ANGLE_AGE_MS")]
    max_angle_age_ms: Option<f64>,
    /// Zenoh mode: peer or client.
    #[arg(long, env = "LIGHTHOUSED_ZENOH_MODE", value_parser = parse_mode)]
    mode: Option<ZenohMode>,
    /// Zenoh json5 config file.
    #[arg(long, env = "LIGHTHOUSED_ZENOH_CONFIG")]
    zenoh_config: Option<PathBuf>,
    /// Zenoh listen endpoint (repeatable), e.g. tcp/0.0.0.0:7447.
    #[arg(long, env = "LIGHTHOUSED_LISTEN", value_delimiter = ',')]
    listen: Vec<String>,
    /// Zenoh connect endpoint (repeatable), e.g. tcp/router:7447.
    #[arg(long, env = "LIGHTHOUSED_CONNECT", value_delimiter = ',')]
    connect: Vec<String>,
    /// Turn multicast scouting off.
    #[arg(long, env = "LIGHTHOUSED_NO_SCOUTING")]
    no_multicast_scouting: bool,
    /// Also publish every pose to ROS 2 (rmw_zenoh) on this ROS_DOMAIN_ID (turns `[ros2]` on).
    #[arg(long, env = "LIGHTHOUSED_ROS2_DOMAIN")]
    ros2_domain: Option<u32>,
    /// Log format: human or json.
    #[arg(long, env = "LIGHTHOUSED_LOG_FORMAT", value_parser = parse_format)]
    log_format: Option<LogFormat>,
    /// Log filter (RUST_LOG syntax; RUST_LOG itself wins).
    #[arg(long, env = "LIGHTHOUSED_LOG")]
    log: Option<String>,
    /// Print the effective configuration as TOML and exit.
    /// `both` (default), `forwarder` or `tracker` (the `role` key).
    #[arg(long, env = "LIGHTHOUSED_ROLE", value_parser = parse_role)]
    role: Option<lighthoused::config::Role>,
    /// The tracker role: the forwarders' gateway ids (`tracker.forwarders`).
    #[arg(
        long = "forwarder",
        env = "LIGHTHOUSED_FORWARDERS",
        value_delimiter = ','
    )]
    forwarders: Vec<String>,
    /// Names of the `--gateway` ports, in order (`gateway.name`; the forwarder's gateway ids).
    #[arg(
        long = "gateway-name",
        env = "LIGHTHOUSED_GATEWAY_NAMES",
        value_delimiter = ','
    )]
    gateway_names: Vec<String>,
    /// TLS: the CA certificate of the router (`zenoh.tls_ca`).
    #[arg(long, env = "LIGHTHOUSED_TLS_CA")]
    tls_ca: Option<PathBuf>,
    /// TLS: this daemon's certificate (`zenoh.tls_cert`).
    #[arg(long, env = "LIGHTHOUSED_TLS_CERT", requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// TLS: this daemon's private key (`zenoh.tls_key`).
    #[arg(long, env = "LIGHTHOUSED_TLS_KEY", requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    #[arg(long)]
    print_config: bool,
}

fn parse_source(s: &str) -> Result<SourceKind, String> {
    toml_enum(s)
}
fn parse_mode(s: &str) -> Result<ZenohMode, String> {
    toml_enum(s)
}
fn parse_role(s: &str) -> Result<lighthoused::config::Role, String> {
    toml_enum(s)
}
fn parse_format(s: &str) -> Result<LogFormat, String> {
    toml_enum(s)
}
/// Parses a kebab-case enum value the way the config file does.
fn toml_enum<T: serde::de::DeserializeOwned>(s: &str) -> Result<T, String> {
    T::deserialize(serde::de::value::StrDeserializer::<serde::de::value::Error>::new(s))
        .map_err(|e| e.to_string())
}

impl Cli {
    /// The config file (or the defaults) with the flags applied.
    fn config(&self) -> anyhow::Result<Config> {
        let mut config = match &self.config {
            Some(path) => Config::load_unchecked(path)?,
            None => Config::default(),
        };
        if let Some(s) = self.source {
            config.source = s;
        }
        if let Some(p) = &self.poses {
            config.poses = Some(p.clone());
        }
        if !self.gateways.is_empty() {
            config.gateways = self
                .gateways
                .iter()
                .map(|path| GatewayConfig {
                    path: path.clone(),
                    ..GatewayConfig::default()
                })
                .collect();
        }
        for (g, name) in config.gateways.iter_mut().zip(&self.gateway_names) {
            g.name = Some(name.clone());
        }
        if let Some(role) = self.role {
            config.role = role;
        }
        if !self.forwarders.is_empty() {
            config.tracker.forwarders = self.forwarders.clone();
        }
        if let Some(p) = &self.tls_ca {
            config.zenoh.tls_ca = Some(p.clone());
        }
        if let Some(p) = &self.tls_cert {
            config.zenoh.tls_cert = Some(p.clone());
        }
        if let Some(p) = &self.tls_key {
            config.zenoh.tls_key = Some(p.clone());
        }
        if let Some(baud) = self.baud {
            config.gateways.iter_mut().for_each(|g| g.baud = baud);
        }
        if let Some(record) = &self.record {
            match config.gateways.first_mut() {
                Some(g) => g.record = Some(record.clone()),
                None => config.simulator.record = Some(record.clone()),
            }
        }
        if let Some(p) = &self.replay_angles {
            config.replay.angle_log = Some(p.clone());
            config.replay.capture = None;
        }
        if let Some(p) = &self.replay_capture {
            config.replay.capture = Some(p.clone());
            config.replay.angle_log = None;
        }
        if let Some(speed) = self.speed {
            config.replay.speed = speed;
            config.simulator.speed = speed;
        }
        if let Some(t) = &self.tracker {
            config.tracking.tracker = *t;
        }
        if let Some(age) = self.max_angle_age_ms {
            config.tracking.max_angle_age_ms = age;
        }
        if let Some(mode) = self.mode {
            config.zenoh.mode = Some(mode);
        }
        if let Some(p) = &self.zenoh_config {
            config.zenoh.config_file = Some(p.clone());
        }
        if !self.listen.is_empty() {
            config.zenoh.listen = self.listen.clone();
        }
        if !self.connect.is_empty() {
            config.zenoh.connect = self.connect.clone();
        }
        if self.no_multicast_scouting {
            config.zenoh.multicast_scouting = Some(false);
        }
        if let Some(domain) = self.ros2_domain {
            config.ros2.get_or_insert_with(Default::default).domain_id = domain;
        }
        if let Some(f) = self.log_format {
            config.log.format = f;
        }
        if let Some(l) = &self.log {
            config.log.level = l.clone();
        }
        config.validate()?;
        Ok(config)
    }
}

fn init_tracing(config: &lighthoused::config::LogConfig) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env()
        .or_else(|_| EnvFilter::try_new(&config.level))
        .unwrap_or_else(|_| EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    match config.format {
        LogFormat::Human => builder.init(),
        LogFormat::Json => builder.json().init(),
    }
}

/// Resolves on SIGINT or SIGTERM.
async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = ctrl_c => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = ctrl_c.await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
}

fn main() -> ExitCode {
    // A panic in any thread or task ends the process with 101 (systemd restarts it), never a
    // process that stays up with a dead task and publishes nothing.
    let report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        report(info);
        eprintln!("lighthoused: a task panicked: exiting");
        std::process::exit(101);
    }));
    let cli = Cli::parse();
    let config = match cli.config() {
        Ok(c) => c,
        Err(err) => {
            eprintln!("lighthoused: {err:#}");
            return ExitCode::from(2);
        }
    };
    if cli.print_config {
        match toml::to_string_pretty(&config) {
            Ok(text) => {
                print!("{text}");
                return ExitCode::SUCCESS;
            }
            Err(err) => {
                eprintln!("lighthoused: {err}");
                return ExitCode::FAILURE;
            }
        }
    }
    init_tracing(&config.log);
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(err) => {
            eprintln!("lighthoused: cannot start the runtime: {err}");
            return ExitCode::FAILURE;
        }
    };
    let result = if config.role == lighthoused::config::Role::Forwarder {
        runtime.block_on(lighthoused::run_forwarder(config, shutdown_signal()))
    } else {
        runtime
            .block_on(lighthoused::run(config, shutdown_signal()))
            .map(drop)
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("lighthoused: {err:#}");
            ExitCode::FAILURE
        }
    }
}
