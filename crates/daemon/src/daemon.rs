//! The running daemon: [`Daemon::start`] loads the poses, opens Zenoh, starts the sources and
//! the engine task; [`Daemon::stats`] reads the counters; [`Daemon::shutdown`] drains, undeclares
//! and closes. [`run`] is what `main` calls: start, notify systemd, wait for the shutdown future
//! (or the end of a replay), stop.
use std::future::Future;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow, bail};
use lighthouse_geometry::LighthousePose;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use tracing::{debug, info, warn};

use crate::MoteId;
use crate::config::{ClockMode, Config, SourceKind};
use crate::pipeline::{Pipeline, Sink};
use crate::publish::Outlets;
use crate::sources::{self, Chunk, SimRun};
use crate::stats::{GatewayLink, StatsSnapshot};
use crate::table::Removal;

/// State shared by the engine, the queryable and [`Daemon::stats`].
pub(crate) struct Shared {
    pub pipeline: Mutex<Pipeline>,
    pub links: Vec<(String, String, Arc<GatewayLink>)>,
    pub published: AtomicU64,
    pub publish_errors: AtomicU64,
    pub queries: AtomicU64,
    pub sources_done: AtomicBool,
    pub started: Instant,
}

impl Shared {
    fn snapshot(&self) -> StatsSnapshot {
        let (pipeline, motes, mote_table_bytes, tracker, decoded) = {
            let p = match self.pipeline.lock() {
                Ok(p) => p,
                Err(poisoned) => poisoned.into_inner(),
            };
            let decoded: Vec<_> = (0..self.links.len())
                .map(|i| p.gateway_counters(i).unwrap_or_default())
                .collect();
            (
                p.counters(),
                p.mote_count(),
                p.table_bytes(),
                p.tracker_name().to_string(),
                decoded,
            )
        };
        StatsSnapshot {
            uptime_s: self.started.elapsed().as_secs_f64(),
            tracker,
            motes,
            mote_table_bytes,
            pipeline,
            published: self.published.load(Ordering::Relaxed),
            publish_errors: self.publish_errors.load(Ordering::Relaxed),
            queries: self.queries.load(Ordering::Relaxed),
            gateways: self
                .links
                .iter()
                .zip(decoded)
                .map(|((n, p, l), d)| l.snapshot(n, p, d))
                .collect(),
            sources_done: self.sources_done.load(Ordering::Relaxed),
        }
    }
}

/// A running daemon (see the crate docs). Dropping it without [`Daemon::shutdown`] stops the
/// sources and the engine but does not wait for them.
pub struct Daemon {
    shared: Arc<Shared>,
    stop: watch::Sender<bool>,
    engine: Option<JoinHandle<anyhow::Result<()>>>,
    sources: Vec<JoinHandle<()>>,
    sim_thread: Option<std::thread::JoinHandle<()>>,
    done: watch::Receiver<bool>,
    exit_at_end: bool,
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.stop.send(true);
    }
}

/// Loads the lighthouse poses of a pose file.
fn load_poses(path: &std::path::Path) -> anyhow::Result<Vec<LighthousePose>> {
    let named = lighthouse_data::read_poses(path)
        .map_err(|e| anyhow!("cannot load the lighthouse poses file: {e}"))?;
    named
        .iter()
        .map(|p| {
            LighthousePose::new(p.rotation_world_to_lighthouse, p.center_world_m)
                .map_err(|e| anyhow!("poses file {}: lighthouse {}: {e}", path.display(), p.name))
        })
        .collect()
}

impl Daemon {
    /// Checks the config, loads the poses, opens the Zenoh session, declares the queryable and
    /// status publishers, and starts the sources and the engine. Every startup problem (missing
    /// poses file, bad port list, zenoh endpoint in use...) is an error naming it.
    pub async fn start(config: Config) -> anyhow::Result<Daemon> {
        config.validate()?;
        let source = config.effective_source();

        // The simulator is built first: without a poses file its stations' poses are used.
        let mut sim = None;
        if source == SourceKind::Simulator {
            let scenario = match &config.simulator.scenario {
                Some(path) => lighthouse_sim::Scenario::load(path)
                    .map_err(|e| anyhow!("simulator scenario {}: {e}", path.display()))?,
                None => lighthouse_sim::Scenario::default_demo(),
            };
            let options = lighthouse_sim::SimOptions {
                record_truth: false,
                threads: 1,
            };
            sim = Some(
                lighthouse_sim::Simulation::with_options(scenario, config.simulator.seed, options)
                    .map_err(|e| anyhow!("simulator: {e}"))?,
            );
        }
        let poses = match (&config.poses, &sim) {
            (Some(path), _) => load_poses(path)?,
            (None, Some(sim)) => sim.station_poses().to_vec(),
            (None, None) => bail!("no lighthouse poses: set `poses` in the config"),
        };
        // An angle log holds angles, re-encoded as ticks at `replay.tick_hz`: decode them at
        // that same fixed rate (an estimate of the recording's clock would distort them).
        let mut config = config;
        if source == SourceKind::Replay && config.replay.angle_log.is_some() {
            if config.tracking.clock != ClockMode::Fixed
                || config.tracking.tick_hz != config.replay.tick_hz
            {
                info!(
                    tick_hz = config.replay.tick_hz,
                    "angle-log replay: fixed tick rate"
                );
            }
            config.tracking.clock = ClockMode::Fixed;
            config.tracking.tick_hz = config.replay.tick_hz;
        }
        let mut pipeline = Pipeline::new(&config, poses)?;

        // Sources -> gateway slots of the pipeline.
        let mut links = Vec::new();
        match source {
            SourceKind::Serial => {
                for (i, g) in config.gateways.iter().enumerate() {
                    let id = MoteId::parse_hex(&g.legacy_mote_id).map_err(|e| anyhow!(e))?;
                    let name = config.gateway_name(i);
                    pipeline.add_gateway(&name, id, g.check_fcs);
                    links.push((name, g.path.display().to_string(), Arc::default()));
                }
            }
            SourceKind::Simulator | SourceKind::Auto => {
                pipeline.add_gateway("sim", MoteId::Extended(1), false);
                links.push(("sim".to_string(), "simulator".to_string(), Arc::default()));
            }
            SourceKind::Replay => {
                let id =
                    MoteId::parse_hex(&config.replay.legacy_mote_id).map_err(|e| anyhow!(e))?;
                pipeline.add_gateway("replay", id, false);
                let path = config
                    .replay
                    .angle_log
                    .as_ref()
                    .or(config.replay.capture.as_ref());
                let path = path.map(|p| p.display().to_string()).unwrap_or_default();
                links.push(("replay".to_string(), path, Arc::default()));
            }
        }
        // An angle log is read now so a bad file is a startup error.
        let angle_rows = match (&source, &config.replay.angle_log) {
            (SourceKind::Replay, Some(path)) => {
                let rows = lighthouse_data::read_angle_log(path)
                    .with_context(|| format!("cannot read the angle log {}", path.display()))?;
                let (encoded, skipped) = sources::encode_angle_log(&rows, config.replay.tick_hz)?;
                info!(
                    rows = rows.len(),
                    replayed = encoded.len(),
                    skipped,
                    "angle log loaded"
                );
                Some(encoded)
            }
            _ => None,
        };

        let shared = Arc::new(Shared {
            pipeline: Mutex::new(pipeline),
            links,
            published: AtomicU64::new(0),
            publish_errors: AtomicU64::new(0),
            queries: AtomicU64::new(0),
            sources_done: AtomicBool::new(false),
            started: Instant::now(),
        });

        let session = crate::publish::open(&config.zenoh).await?;
        let daemon_id = config.zenoh.daemon_id.clone().unwrap_or_else(host_name);
        let gateway_names: Vec<String> = shared.links.iter().map(|(n, _, _)| n.clone()).collect();
        let outlets = Outlets::declare(
            session,
            &config.zenoh,
            &daemon_id,
            &gateway_names,
            shared.clone(),
            config.zenoh.congestion.blocks(source),
        )
        .await?;

        let (stop, stop_rx) = watch::channel(false);
        let (tx, rx) = mpsc::channel::<Chunk>(1024);
        let mut tasks = Vec::new();
        let mut sim_thread = None;
        match source {
            SourceKind::Serial => {
                for (i, g) in config.gateways.iter().enumerate() {
                    let link = shared.links[i].2.clone();
                    tasks.push(tokio::spawn(sources::serial_gateway(
                        i,
                        config.gateway_name(i),
                        g.clone(),
                        link,
                        tx.clone(),
                        stop_rx.clone(),
                    )));
                }
            }
            SourceKind::Simulator | SourceKind::Auto => {
                let run = SimRun {
                    sim: sim.take().ok_or_else(|| anyhow!("simulator not built"))?,
                    speed: config.simulator.speed,
                    chunk_s: config.simulator.chunk_ms as f64 / 1000.0,
                    duration_s: config.simulator.duration_s,
                    record: config.simulator.record.clone(),
                };
                let link = shared.links[0].2.clone();
                sim_thread = Some(
                    sources::simulator(0, run, link, tx.clone(), stop_rx.clone())
                        .context("cannot start the simulator thread")?,
                );
            }
            SourceKind::Replay => {
                let link = shared.links[0].2.clone();
                let speed = config.replay.speed;
                if let Some(rows) = angle_rows {
                    let tick_hz = config.replay.tick_hz;
                    tasks.push(tokio::spawn(sources::replay_angle_log(
                        0,
                        rows,
                        tick_hz,
                        speed,
                        link,
                        tx.clone(),
                        stop_rx.clone(),
                    )));
                } else if let Some(path) = config.replay.capture.clone() {
                    let (tx, stop_rx) = (tx.clone(), stop_rx.clone());
                    tasks.push(tokio::spawn(async move {
                        if let Err(err) =
                            sources::replay_capture(0, path, speed, link, tx, stop_rx).await
                        {
                            warn!(cause = %format!("{err:#}"), "capture replay failed");
                        }
                    }));
                }
            }
        }
        drop(tx);

        let (done_tx, done) = watch::channel(false);
        let engine = tokio::spawn(engine(
            shared.clone(),
            outlets,
            rx,
            stop_rx,
            done_tx,
            EngineTimes::from(&config),
        ));
        info!(
            source = ?source,
            tracker = %config.tracking.tracker,
            daemon = %daemon_id,
            "lighthoused started"
        );
        Ok(Daemon {
            shared,
            stop,
            engine: Some(engine),
            sources: tasks,
            sim_thread,
            done,
            exit_at_end: source == SourceKind::Replay && config.replay.exit_at_end
                || source == SourceKind::Simulator && config.simulator.duration_s.is_some(),
        })
    }

    /// A snapshot of every counter.
    pub fn stats(&self) -> StatsSnapshot {
        self.shared.snapshot()
    }

    /// The ids of the motes in the table now.
    pub fn motes(&self) -> Vec<MoteId> {
        match self.shared.pipeline.lock() {
            Ok(p) => p.motes().collect(),
            Err(_) => Vec::new(),
        }
    }

    /// Resolves once every source has ended and its bytes went through the pipeline (a replay
    /// or a simulation with a duration; serial gateways never end by themselves).
    pub async fn sources_finished(&self) {
        let mut done = self.done.clone();
        let _ = done.wait_for(|d| *d).await;
    }

    /// Stops the sources, drains the bytes already read through the pipeline and onto Zenoh,
    /// undeclares every token, publisher and the queryable, closes the session, and returns
    /// the final counters.
    pub async fn shutdown(mut self) -> anyhow::Result<StatsSnapshot> {
        let _ = self.stop.send(true);
        for task in self.sources.drain(..) {
            let _ = task.await;
        }
        if let Some(thread) = self.sim_thread.take() {
            let _ = tokio::task::spawn_blocking(move || thread.join()).await;
        }
        let result = match self.engine.take() {
            Some(engine) => engine
                .await
                .map_err(|e| anyhow!("engine task failed: {e}"))?,
            None => Ok(()),
        };
        let stats = self.shared.snapshot();
        result.map(|()| stats)
    }
}

/// Runs the daemon until `shutdown` resolves (or, for a replay with `exit_at_end`, until the
/// replay ended), with systemd notification (READY, WATCHDOG, STOPPING) when run under
/// systemd. Returns the final counters.
pub async fn run(
    config: Config,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<StatsSnapshot> {
    let daemon = Daemon::start(config).await?;
    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Ready]);
    let exit_at_end = daemon.exit_at_end;
    tokio::select! {
        () = shutdown => info!("shutdown requested"),
        () = daemon.sources_finished(), if exit_at_end => info!("sources finished"),
    }
    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Stopping]);
    let stats = daemon.shutdown().await?;
    info!(
        bytes = stats.pipeline.bytes,
        reports = stats.pipeline.decoded_reports,
        fixes = stats.pipeline.fixes,
        published = stats.published,
        "lighthoused stopped"
    );
    Ok(stats)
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

/// Periods of the engine's housekeeping.
struct EngineTimes {
    status: Duration,
    summary: Option<Duration>,
    expire: Duration,
}

impl From<&Config> for EngineTimes {
    fn from(config: &Config) -> Self {
        let summary = config.log.summary_interval_s;
        EngineTimes {
            status: Duration::from_secs_f64(config.log.status_interval_s),
            summary: (summary > 0.0).then(|| Duration::from_secs_f64(summary)),
            expire: Duration::from_secs_f64((config.motes.idle_expiry_s / 4.0).clamp(0.05, 1.0)),
        }
    }
}

/// What the pipeline produced for one chunk, published after the pipeline lock is released.
#[derive(Default)]
struct Collected {
    arena: Vec<u8>,
    items: Vec<(MoteId, Item)>,
}

enum Item {
    Pose(std::ops::Range<usize>),
    Angles(std::ops::Range<usize>),
    StationInfo(u8, std::ops::Range<usize>),
    Status(std::ops::Range<usize>),
    Added,
    Removed(Removal),
}

impl Sink for Collected {
    fn pose(&mut self, mote: MoteId, json: &[u8]) {
        let start = self.arena.len();
        self.arena.extend_from_slice(json);
        self.items.push((mote, Item::Pose(start..self.arena.len())));
    }
    fn angles(&mut self, mote: MoteId, json: &[u8]) {
        let start = self.arena.len();
        self.arena.extend_from_slice(json);
        self.items
            .push((mote, Item::Angles(start..self.arena.len())));
    }
    fn mote_added(&mut self, mote: MoteId) {
        self.items.push((mote, Item::Added));
    }
    fn station_info(&mut self, mote: MoteId, lighthouse: u8, json: &[u8]) {
        let start = self.arena.len();
        self.arena.extend_from_slice(json);
        self.items
            .push((mote, Item::StationInfo(lighthouse, start..self.arena.len())));
    }
    fn mote_removed(&mut self, mote: MoteId, why: Removal) {
        self.items.push((mote, Item::Removed(why)));
    }
    fn mote_status(&mut self, mote: MoteId, json: &[u8]) {
        let start = self.arena.len();
        self.arena.extend_from_slice(json);
        self.items
            .push((mote, Item::Status(start..self.arena.len())));
    }
}

impl Collected {
    fn publish(&mut self, outlets: &mut Outlets, shared: &Shared) {
        let (mut ok, mut failed) = (0u64, 0u64);
        for (mote, item) in self.items.drain(..) {
            match item {
                Item::Pose(r) => {
                    if outlets.pose(mote, &self.arena[r]) {
                        ok += 1
                    } else {
                        failed += 1
                    }
                }
                Item::Angles(r) => {
                    if outlets.angles(mote, &self.arena[r]) {
                        ok += 1
                    } else {
                        failed += 1
                    }
                }
                Item::Status(r) => {
                    if outlets.mote_status(mote, &self.arena[r]) {
                        ok += 1
                    } else {
                        failed += 1
                    }
                }
                Item::StationInfo(lighthouse, r) => {
                    if outlets.station_info(lighthouse, &self.arena[r]) {
                        ok += 1
                    } else {
                        failed += 1
                    }
                }
                Item::Added => {
                    info!(mote = %mote, "new mote");
                    if let Err(err) = outlets.add_mote(mote) {
                        warn!(mote = %mote, cause = %err, "cannot declare the mote's outlets");
                    }
                }
                Item::Removed(why) => {
                    if why == Removal::Evicted {
                        warn!(mote = %mote, "mote evicted: table full (motes.max_motes)");
                    }
                    outlets.remove_mote(mote);
                }
            }
        }
        self.arena.clear();
        shared.published.fetch_add(ok, Ordering::Relaxed);
        shared.publish_errors.fetch_add(failed, Ordering::Relaxed);
    }
}

/// The engine: runs chunks through the pipeline and publishes; on stop drains what was read.
async fn engine(
    shared: Arc<Shared>,
    mut outlets: Outlets,
    mut rx: mpsc::Receiver<Chunk>,
    mut stop: watch::Receiver<bool>,
    done: watch::Sender<bool>,
    times: EngineTimes,
) -> anyhow::Result<()> {
    let mut collected = Collected::default();
    let mut status = tokio::time::interval(times.status);
    let mut expire = tokio::time::interval(times.expire);
    let mut summary = tokio::time::interval(times.summary.unwrap_or(Duration::from_secs(3600)));
    for t in [&mut status, &mut expire, &mut summary] {
        t.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    }
    let mut watchdog_usec = 0u64;
    let watchdog = sd_notify::watchdog_enabled(false, &mut watchdog_usec);
    let mut watchdog_tick =
        tokio::time::interval(Duration::from_micros((watchdog_usec / 2).max(100_000)));
    let mut sources_open = true;
    let mut last_fixes = (Instant::now(), 0u64);

    let process = |chunk: Chunk, collected: &mut Collected| {
        if let Ok(mut p) = shared.pipeline.lock() {
            p.push(chunk.gateway, &chunk.bytes, chunk.host_ns, collected);
        }
    };
    loop {
        tokio::select! {
            biased;
            _ = stop.changed() => break,
            chunk = rx.recv(), if sources_open => match chunk {
                Some(chunk) => {
                    process(chunk, &mut collected);
                    // Take what else is queued before publishing: fewer lock round trips.
                    while let Ok(chunk) = rx.try_recv() {
                        process(chunk, &mut collected);
                        if collected.items.len() > 4096 { break; }
                    }
                    collected.publish(&mut outlets, &shared);
                }
                None => {
                    sources_open = false;
                    shared.sources_done.store(true, Ordering::Relaxed);
                    let _ = done.send(true);
                    debug!("all sources ended");
                }
            },
            _ = expire.tick() => {
                if let Ok(mut p) = shared.pipeline.lock() {
                    p.expire(sources::unix_ns(), &mut collected);
                }
                collected.publish(&mut outlets, &shared);
            }
            _ = status.tick() => {
                if let Ok(mut p) = shared.pipeline.lock() {
                    p.mote_statuses(sources::unix_ns(), &mut collected);
                }
                collected.publish(&mut outlets, &shared);
                publish_status(&shared, &outlets);
            }
            _ = summary.tick(), if times.summary.is_some() => {
                last_fixes = log_summary(&shared, last_fixes);
            }
            _ = watchdog_tick.tick(), if watchdog => {
                let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Watchdog]);
            }
        }
    }
    // Drain what the sources already read (they are stopping; the channel is closed).
    rx.close();
    while let Some(chunk) = rx.recv().await {
        process(chunk, &mut collected);
        collected.publish(&mut outlets, &shared);
    }
    shared.sources_done.store(true, Ordering::Relaxed);
    let _ = done.send(true);
    if let Ok(mut p) = shared.pipeline.lock() {
        p.mote_statuses(sources::unix_ns(), &mut collected);
    }
    collected.publish(&mut outlets, &shared);
    publish_status(&shared, &outlets);
    outlets.close().await
}

fn publish_status(shared: &Shared, outlets: &Outlets) {
    let snapshot = shared.snapshot();
    let daemon = serde_json::to_vec(&snapshot).unwrap_or_default();
    let gateways: Vec<Vec<u8>> = snapshot
        .gateways
        .iter()
        .map(|g| serde_json::to_vec(g).unwrap_or_default())
        .collect();
    let (ok, failed) = outlets.status(&daemon, &gateways);
    shared.published.fetch_add(ok, Ordering::Relaxed);
    shared.publish_errors.fetch_add(failed, Ordering::Relaxed);
}

/// Logs the one-line summary; returns the time and fix count it was computed at.
fn log_summary(shared: &Shared, (then, fixes_then): (Instant, u64)) -> (Instant, u64) {
    let (counters, motes, sample) = match shared.pipeline.lock() {
        Ok(p) => (p.counters(), p.mote_count(), p.sample_position()),
        Err(_) => return (then, fixes_then),
    };
    let now = Instant::now();
    let dt = now.duration_since(then).as_secs_f64().max(1e-9);
    let rate = (counters.fixes - fixes_then) as f64 / dt;
    let sample = match sample {
        Some((id, p)) => format!("{id} at [{:.3}, {:.3}, {:.3}] m", p[0], p[1], p[2]),
        None => "no pose yet".to_string(),
    };
    info!(
        target: "lighthoused::summary",
        "{motes} motes, {rate:.1} fixes/s, {sample} ({} reports, {} CRC errors, {} stale refused)",
        counters.decoded_reports,
        counters.crc_errors,
        counters.refused_stale
    );
    (now, counters.fixes)
}

#[cfg(test)]
#[path = "daemon_tests.rs"]
mod tests;
