//! Starting a source: [`Prepared::new`] does what can fail before anything runs (reads the
//! angle log, builds the simulator, opens the recording files), then [`Prepared::spawn`]
//! starts its tasks. `Daemon::start` uses both and never matches on the source itself.
use std::path::PathBuf;

use anyhow::{Context, anyhow};
use lighthouse_api::MoteId;
use lighthouse_geometry::LighthousePose;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use tracing::{info, warn};

use crate::settings::{ReplayInput, ReplaySettings, SerialGateway, Source};
use crate::sources::{self, Chunk, SimRun};
use crate::state::GatewaySlot;

/// One gateway slot of the pipeline as a source defines it.
#[derive(Debug, Clone)]
pub(crate) struct SlotSpec {
    /// The gateway's name.
    pub name: String,
    /// Its device, `simulator` or the replayed file.
    pub path: String,
    /// The mote its legacy frames belong to.
    pub legacy_mote: MoteId,
    /// Whether the two trailing MAC bytes are a real FCS.
    pub check_fcs: bool,
}

/// A source ready to run.
pub(crate) enum Prepared {
    /// Serial gateways, each with its recording file.
    Serial(Vec<(SerialGateway, Option<std::fs::File>)>),
    /// The simulator, built.
    Simulator(Box<SimRun>),
    /// An angle log, read and re-encoded.
    AngleLog {
        /// The replay's settings.
        replay: ReplaySettings,
        /// The file.
        path: PathBuf,
        /// Its rows as gateway bytes.
        rows: Vec<lighthouse_data::EncodedRow>,
    },
    /// The tracker role: its forwarders' gateway ids.
    Forwarded(Vec<String>),
    /// A capture of gateway bytes (opened when it runs).
    Capture {
        /// The replay's settings.
        replay: ReplaySettings,
        /// The file.
        path: PathBuf,
    },
}

/// The tasks of a running source.
pub(crate) struct Running {
    /// Its async tasks.
    pub tasks: Vec<JoinHandle<()>>,
    /// The simulator's thread.
    pub thread: Option<std::thread::JoinHandle<()>>,
}

impl Prepared {
    /// Makes `source` ready: every startup problem of a source (an unreadable angle log or
    /// scenario, a recording file that cannot be opened) is an error here.
    pub(crate) fn new(source: &Source) -> anyhow::Result<Prepared> {
        match source {
            Source::Serial(gateways) => gateways
                .iter()
                .map(|g| {
                    let record = sources::open_record_for(
                        g.port.record.as_deref(),
                        g.port.record_best_effort,
                    )?;
                    Ok((g.clone(), record))
                })
                .collect::<anyhow::Result<_>>()
                .map(Prepared::Serial),
            Source::Simulator(s) => {
                let scenario = match &s.scenario {
                    Some(path) => lighthouse_sim::Scenario::load(path)
                        .map_err(|e| anyhow!("simulator scenario {}: {e}", path.display()))?,
                    None => lighthouse_sim::Scenario::default_demo(),
                };
                let options = lighthouse_sim::SimOptions {
                    record_truth: false,
                    threads: 1,
                };
                let sim = lighthouse_sim::Simulation::with_options(scenario, s.seed, options)
                    .map_err(|e| anyhow!("simulator: {e}"))?;
                Ok(Prepared::Simulator(Box::new(SimRun {
                    sim,
                    speed: s.speed,
                    chunk_s: s.chunk.as_secs_f64(),
                    duration_s: s.duration.map(|d| d.as_secs_f64()),
                    record: sources::open_record_for(s.record.as_deref(), s.record_best_effort)?,
                })))
            }
            Source::Forwarded(ids) => Ok(Prepared::Forwarded(ids.clone())),
            Source::Replay(r) => match &r.input {
                ReplayInput::AngleLog(path) => {
                    let log = lighthouse_data::read_angle_log(path)
                        .with_context(|| format!("cannot read the angle log {}", path.display()))?;
                    let (rows, skipped) = lighthouse_data::encode_angle_log(&log, r.tick_hz)?;
                    info!(
                        rows = log.len(),
                        replayed = rows.len(),
                        skipped,
                        "angle log loaded"
                    );
                    Ok(Prepared::AngleLog {
                        replay: r.clone(),
                        path: path.clone(),
                        rows,
                    })
                }
                ReplayInput::Capture(path) => Ok(Prepared::Capture {
                    replay: r.clone(),
                    path: path.clone(),
                }),
            },
        }
    }

    /// The simulator's station poses (used when no poses file is configured).
    pub(crate) fn station_poses(&self) -> Option<&[LighthousePose]> {
        match self {
            Prepared::Simulator(run) => Some(run.sim.station_poses()),
            _ => None,
        }
    }

    /// The pipeline's gateway slots of this source, in order.
    pub(crate) fn slots(&self) -> Vec<SlotSpec> {
        match self {
            Prepared::Serial(gateways) => gateways
                .iter()
                .map(|(g, _)| SlotSpec {
                    name: g.name.clone(),
                    path: g.port.path.display().to_string(),
                    legacy_mote: g.port.legacy_mote_id,
                    check_fcs: g.port.check_fcs,
                })
                .collect(),
            // One slot per simulated channel (each is a virtual OpenMote of its own): `sim`
            // for the first, `sim-ch<channel>` for the others.
            Prepared::Simulator(run) => {
                let channels = run.sim.scenario().radio.channel_list();
                (0..run.sim.gateway_count().max(1))
                    .map(|k| SlotSpec {
                        name: match (k, channels.get(k)) {
                            (0, _) => "sim".into(),
                            (_, Some(ch)) => format!("sim-ch{ch}"),
                            (_, None) => format!("sim-{k}"),
                        },
                        path: "simulator".into(),
                        legacy_mote: MoteId::Extended(1),
                        check_fcs: false,
                    })
                    .collect()
            }
            // One slot per forwarder: each its own decoder, so its frame index and counters
            // are its own; duplicates across them are dropped by the mote table.
            Prepared::Forwarded(ids) => ids
                .iter()
                .map(|id| SlotSpec {
                    name: id.clone(),
                    path: format!("forwarder {id}"),
                    legacy_mote: crate::config::GatewayConfig::default().legacy_mote_id,
                    check_fcs: false,
                })
                .collect(),
            Prepared::AngleLog { replay, path, .. } | Prepared::Capture { replay, path } => {
                vec![SlotSpec {
                    name: "replay".into(),
                    path: path.display().to_string(),
                    legacy_mote: replay.legacy_mote,
                    check_fcs: false,
                }]
            }
        }
    }

    /// Starts the source's tasks: slot `i` reads into `slots[i]`'s link and sends on
    /// `senders[i]` (one bounded queue per slot), until `stop`.
    pub(crate) fn spawn(
        self,
        slots: &[GatewaySlot],
        senders: Vec<mpsc::Sender<Chunk>>,
        stop: &watch::Receiver<bool>,
        connection: &crate::connection::Connection,
        key_prefix: &str,
    ) -> anyhow::Result<Running> {
        let mut running = Running {
            tasks: Vec::new(),
            thread: None,
        };
        let mut senders = senders.into_iter();
        let mut next = || {
            senders
                .next()
                .ok_or_else(|| anyhow!("a source has more tasks than gateway slots"))
        };
        match self {
            Prepared::Serial(gateways) => {
                for (i, (g, record)) in gateways.into_iter().enumerate() {
                    running.tasks.push(tokio::spawn(sources::serial_gateway(
                        i,
                        g.name,
                        g.port,
                        record,
                        slots[i].link.clone(),
                        next()?,
                        stop.clone(),
                    )));
                }
            }
            Prepared::Simulator(run) => {
                let outlets = slots
                    .iter()
                    .map(|slot| Ok((slot.link.clone(), next()?)))
                    .collect::<anyhow::Result<Vec<_>>>()?;
                running.thread = Some(
                    sources::simulator(*run, outlets, stop.clone())
                        .context("cannot start the simulator thread")?,
                );
            }
            Prepared::Forwarded(ids) => {
                for (i, id) in ids.into_iter().enumerate() {
                    running.tasks.push(tokio::spawn(sources::forwarded(
                        i,
                        lighthouse_api::keys::gateway_frames(key_prefix, &id),
                        slots[i].link.clone(),
                        next()?,
                        connection.session(),
                        stop.clone(),
                    )));
                }
            }
            Prepared::AngleLog { replay, rows, .. } => {
                running.tasks.push(tokio::spawn(sources::replay_angle_log(
                    0,
                    rows,
                    replay.tick_hz,
                    replay.speed,
                    slots[0].link.clone(),
                    next()?,
                    stop.clone(),
                )));
            }
            Prepared::Capture { replay, path } => {
                let (link, tx, stop) = (slots[0].link.clone(), next()?, stop.clone());
                running.tasks.push(tokio::spawn(async move {
                    if let Err(err) =
                        sources::replay_capture(0, path, replay.speed, link, tx, stop).await
                    {
                        warn!(cause = %format!("{err:#}"), "capture replay failed");
                    }
                }));
            }
        }
        Ok(running)
    }
}
