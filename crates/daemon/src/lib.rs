//! lighthoused: reads OpenMote gateway bytes (serial, simulator or replay), tracks every mote and publishes poses on Zenoh.
//!
//! The same code runs in `main` and in the tests:
//!
//! ```no_run
//! # async fn demo() -> anyhow::Result<()> {
//! let config = lighthoused::Config::load("config/lighthoused.toml")?;
//! // Either run until a shutdown future resolves (what `main` does, with SIGINT/SIGTERM) ...
//! let stats = lighthoused::run(config.clone(), async { /* a signal */ }).await?;
//! println!("{} fixes", stats.pipeline.fixes);
//! // ... or drive a handle.
//! let daemon = lighthoused::Daemon::start(config).await?;
//! println!("{:?}", daemon.stats());
//! let final_stats = daemon.shutdown().await?;
//! # let _ = final_stats; Ok(()) }
//! ```
//!
//! Data flow: source tasks (one per serial gateway, or the simulator, or a replay) send byte
//! chunks over a bounded channel to one engine task, which runs the synchronous [`Pipeline`]
//! (gateway decoder -> 802.15.4 frames -> reports -> mote table -> tracker -> JSON) and puts
//! the samples on Zenoh with `CongestionControl::Drop`, so a slow subscriber never stalls the
//! serial reader (`Block` for a replay, where every pose should arrive: `[zenoh] congestion`).
//!
//! Zenoh keys (`<prefix>` = `zenoh.key_prefix`, default `lighthouse`; see [`keys`]):
//! - `<prefix>/mote/<mote-id>/pose`: a [`PoseSample`] per fix (schema [`sample::POSE_SCHEMA`]);
//! - `<prefix>/mote/<mote-id>/angles`: an [`AnglesSample`] per decoded measurement;
//! - `<prefix>/mote/<mote-id>/status`: a [`MoteStatusSample`] (state, counters, the tick-rate
//!   estimate and its uncertainty; schema [`sample::MOTE_STATUS_SCHEMA`]) for every mote in the
//!   table every `log.status_interval_s`, and a last one (state `expired` / `evicted`) when it
//!   leaves the table;
//! - liveliness token `<prefix>/alive/<mote-id>` while the mote is in the table (for at most
//!   `zenoh.liveliness_max_keys` distinct motes over the process's life, see [`keys::alive`]);
//! - a queryable on `<prefix>/mote/*/pose` answering every matching mote's latest pose;
//! - `<prefix>/base/<index>/info`: a [`sample::StationInfoSample`] when a base station's OOTX
//!   info block (decoded by the motes) is first received or changes, and a queryable on
//!   `<prefix>/base/*/info` answering the latest blocks;
//! - `<prefix>/base/<index>/pose`: a [`sample::StationPoseSample`] per lighthouse of the poses
//!   file (position, orientation, the file's world-frame record), put at start, and a
//!   queryable on `<prefix>/base/*/pose`; every info sample carries its station's `pose`;
//! - `<prefix>/gateway/<name>/status` ([`GatewayStats`]) and `<prefix>/daemon/<id>/status`
//!   ([`StatsSnapshot`]) every `log.status_interval_s`.
//!
//! With `[ros2]` ([`config::Ros2Config`], `--ros2-domain N`) every pose is also put as a ROS 2
//! `geometry_msgs/msg/PoseWithCovarianceStamped` in rmw_zenoh's format (the keys, CDR and
//! attachment of [`ros2`]), with rmw_zenoh liveliness tokens for the node and each mote's
//! publisher.
#![deny(missing_docs)]

mod admission;
mod collect;
pub mod config;
mod connection;
mod daemon;
mod decode;
pub mod encode;
pub mod events;
mod forward;
mod json;
mod launch;
pub mod mote_keys;
mod mote_view;
pub mod pipeline;
mod publish;
pub mod ros2;
pub mod settings;
mod sources;
mod state;
mod station_pose;
mod stations;
pub mod stats;
mod table;

pub use config::{Config, ConfigError};
pub use daemon::{Daemon, run};
pub use forward::Forwarder;

/// Runs a forwarder (`role = "forwarder"`, see [`Forwarder`]) until `shutdown` resolves, with
/// systemd notification; `main` calls it for that role, [`run`] for the others.
pub async fn run_forwarder(
    config: Config,
    shutdown: impl std::future::Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    forward::run(config, shutdown).await
}
pub use events::{AnglesEvent, Name, PoseEvent};
pub use lighthouse_api::Ros2Stats;
pub use lighthouse_api::{AnglesSample, MoteStatusSample, PoseSample, StationInfoSample};
pub use lighthouse_api::{MoteId, keys, sample};
pub use pipeline::{Pipeline, PipelineError, Sink};
pub use settings::{Settings, Source};
pub use station_pose::StationDescriptions;
pub use stats::{GatewayCounters, GatewayStats, PipelineCounters, StatsSnapshot};
pub use table::{MOTE_BYTES_ESTIMATE, Removal};
