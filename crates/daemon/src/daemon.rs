//! The running daemon: [`Daemon::start`] loads the poses, opens Zenoh, starts the sources and
//! the engine task; [`Daemon::stats`] reads the counters; [`Daemon::shutdown`] drains, undeclares
//! and closes. [`run`] is what `main` calls: start, notify systemd, wait for the shutdown future
//! (or the end of a replay), stop.
use std::future::Future;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail};
use lighthouse_geometry::LighthousePose;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use tracing::{debug, info, warn};

use crate::MoteId;
use crate::collect::Collected;
use crate::config::Config;
use crate::connection::Connection;
use crate::launch::Prepared;
use crate::pipeline::Pipeline;
use crate::publish::Outlets;
use crate::settings::{Settings, Source, Times};
use crate::sources::{self, Chunk};
use crate::state::{GatewaySlot, State};
use crate::stats::StatsSnapshot;

/// A running daemon (see the crate docs). Dropping it without [`Daemon::shutdown`] stops the
/// sources and the engine but does not wait for them.
pub struct Daemon {
    shared: Arc<State>,
    stop: watch::Sender<bool>,
    engine: Option<JoinHandle<anyhow::Result<()>>>,
    housekeeping: Option<JoinHandle<()>>,
    /// The Zenoh session's outlets (closed by [`Daemon::shutdown`] once the engine and the
    /// housekeeping have ended).
    connection: Arc<Connection>,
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

/// The poses of a pose file, its stations' names and world frame, and each station's calibrated
/// angle noise (`angle_noise`: residuals and their sample-to-sample part, `[az, el]` degrees)
/// where it has one.
type LoadedPoses = (
    Vec<LighthousePose>,
    crate::StationDescriptions,
    (Vec<Option<[f64; 2]>>, Vec<Option<[f64; 2]>>),
);

/// Loads the lighthouse poses of a pose file, with the stations' names and its world frame.
fn load_poses(path: &std::path::Path) -> anyhow::Result<LoadedPoses> {
    let file = lighthouse_data::read_poses_file(path)
        .map_err(|e| anyhow!("cannot load the lighthouse poses file: {e}"))?;
    let poses = file
        .lighthouses
        .iter()
        .map(|p| {
            LighthousePose::new(p.rotation_world_to_lighthouse, p.center_world_m)
                .map_err(|e| anyhow!("poses file {}: lighthouse {}: {e}", path.display(), p.name))
        })
        .collect::<anyhow::Result<_>>()?;
    Ok((
        poses,
        crate::StationDescriptions::of_file(&file),
        (file.angle_noise_deg(), file.angle_jitter_deg()),
    ))
}

impl Daemon {
    /// Checks the config, loads the poses, opens the Zenoh session, declares the queryable and
    /// status publishers, and starts the sources and the engine. Every startup problem (missing
    /// poses file, bad port list, zenoh endpoint in use...) is an error naming it.
    pub async fn start(config: Config) -> anyhow::Result<Daemon> {
        let mut settings = Settings::resolve(config)?;
        if settings.role == crate::config::Role::Forwarder {
            bail!(
                "`role = \"forwarder\"` runs as `lighthoused::Forwarder` (or `lighthoused::run`)"
            );
        }
        // What can fail before anything runs (the simulator is built first: without a poses
        // file its stations' poses are used).
        let prepared = Prepared::new(&settings.source)?;
        let (poses, descriptions, (file_noise, file_jitter)) =
            match (&settings.poses, prepared.station_poses()) {
                (Some(path), _) => load_poses(path)?,
                (None, Some(stations)) => {
                    (stations.to_vec(), Default::default(), Default::default())
                }
                (None, None) => bail!("no lighthouse poses: set `poses` in the config"),
            };
        // The trackers start from the calibration's measured angle noise unless the config
        // sets one; the EKF adapts from there.
        let ekf = &mut settings.pipeline.tracking.ekf;
        let noise_source = ekf.apply_file_noise(&file_noise);
        ekf.apply_file_jitter(&file_jitter);
        let starting = ekf.starting_angle_std_deg();
        let starting = &starting[..poses.len().min(lighthouse_track::MAX_LIGHTHOUSES)];
        match noise_source {
            lighthouse_track::NoiseSource::Prior
            | lighthouse_track::NoiseSource::PosesFileAndPrior
                if settings.poses.is_some() =>
            {
                tracing::warn!(
                    source = ?noise_source,
                    angle_std_deg = ?starting,
                    "the poses file has no angle_noise for every station: the trackers start from \
                     the 0.5 deg prior and adapt to the jitter, and their covariance misses slowly \
                     varying station errors (run `lighthouse calibrate`, or `lighthouse noise` for \
                     poses calibrated elsewhere)"
                );
            }
            _ => {
                tracing::info!(source = ?noise_source, angle_std_deg = ?starting, "starting angle noise")
            }
        }
        let mut pipeline = Pipeline::new(&settings.pipeline, poses)?;
        pipeline.describe_stations(&descriptions);
        let mut gateways = Vec::new();
        for slot in prepared.slots() {
            pipeline.add_gateway(&slot.name, slot.legacy_mote, slot.check_fcs);
            gateways.push(GatewaySlot {
                name: slot.name,
                path: slot.path,
                link: Arc::default(),
            });
        }
        let shared = Arc::new(State::new(pipeline, gateways, settings.role));

        // The session: at once, or in client mode (no router yet) from a task that retries
        // while the sources run.
        let (stop, stop_rx) = watch::channel(false);
        let connection = Arc::new(Connection::new());
        let options = settings.zenoh.session();
        // The tracker does not put its forwarders' gateway status (their own keys).
        let gateway_names: Vec<String> = match settings.source {
            Source::Forwarded(_) => Vec::new(),
            _ => shared.gateways().iter().map(|g| g.name.clone()).collect(),
        };
        let outlet_spec = OutletSpec {
            settings: settings.clone(),
            gateway_names,
        };
        let client = crate::connection::is_client(&options);
        let first = if client {
            crate::connection::open_bounded(&options).await
        } else {
            options.open().await
        };
        let connector = match first {
            Ok(session) => {
                outlet_spec.install(session, &shared, &connection).await?;
                None
            }
            Err(err) if client => {
                warn!(
                    cause = %err,
                    "no zenoh router reachable: starting the sources, retrying the router in the background"
                );
                let (shared, connection, mut stop) =
                    (shared.clone(), connection.clone(), stop_rx.clone());
                let z = &settings.zenoh;
                let (initial, max) = (
                    Duration::from_millis(z.connect_retry_initial_ms),
                    Duration::from_millis(z.connect_retry_max_ms),
                );
                Some(tokio::spawn(async move {
                    loop {
                        let Some(session) =
                            crate::connection::open_with_retry(&options, initial, max, &mut stop)
                                .await
                        else {
                            return;
                        };
                        match outlet_spec.install(session, &shared, &connection).await {
                            Ok(()) => return,
                            Err(err) => {
                                warn!(cause = %format!("{err:#}"), "declaring on the new zenoh session failed, retrying")
                            }
                        }
                    }
                }))
            }
            Err(err) => return Err(err.into()),
        };

        // One bounded queue per source: a flood on one gateway fills its own queue (and then
        // its serial buffer), never another's; the engine takes from them in turn.
        let (senders, receivers): (Vec<_>, Vec<_>) = shared
            .gateways()
            .iter()
            .map(|_| mpsc::channel::<Chunk>(SOURCE_QUEUE_CHUNKS))
            .unzip();
        let running = prepared.spawn(
            shared.gateways(),
            senders,
            &stop_rx,
            &connection,
            &settings.zenoh.key_prefix,
        )?;

        let (done_tx, done) = watch::channel(false);
        let times = settings.times;
        let collect = CollectSpec {
            angles: settings.zenoh.publish_angles,
            ros2_frame: settings.ros2.as_ref().map(|r| r.frame_id.clone()),
        };
        let housekeeping = tokio::spawn(housekeeping(
            shared.clone(),
            connection.clone(),
            collect.clone(),
            stop_rx.clone(),
            times,
        ));
        let engine = tokio::spawn(engine(
            shared.clone(),
            connection.clone(),
            collect,
            receivers,
            stop_rx,
            done_tx,
            times.shutdown_drain,
        ));
        info!(
            source = settings.source.kind(),
            role = settings.role.as_str(),
            tracker = %settings.pipeline.tracking.tracker,
            daemon = %settings.daemon_id,
            "lighthoused started"
        );
        let mut sources = running.tasks;
        sources.extend(connector);
        Ok(Daemon {
            shared,
            stop,
            engine: Some(engine),
            housekeeping: Some(housekeeping),
            connection,
            sources,
            sim_thread: running.thread,
            done,
            exit_at_end: settings.exit_at_end,
        })
    }

    /// A snapshot of every counter.
    pub fn stats(&self) -> StatsSnapshot {
        self.shared.snapshot()
    }

    /// The ids of the motes in the table now.
    pub fn motes(&self) -> Vec<MoteId> {
        self.shared.pipeline().motes().collect()
    }

    /// Resolves once every source has ended and its bytes went through the pipeline (a replay
    /// or a simulation with a duration; serial gateways never end by themselves).
    pub async fn sources_finished(&self) {
        let mut done = self.done.clone();
        let _ = done.wait_for(|d| *d).await;
    }

    /// Resolves when the engine or the housekeeping task has ended on its own (an error or a
    /// panic): the daemon cannot go on, and [`run`] returns the error.
    async fn failed(&mut self) -> anyhow::Error {
        let (Some(engine), Some(housekeeping)) = (&mut self.engine, &mut self.housekeeping) else {
            return std::future::pending().await;
        };
        tokio::select! {
            r = engine => {
                self.engine = None;
                match r {
                    Ok(Ok(())) => anyhow!("the engine task ended"),
                    Ok(Err(e)) => e.context("the engine task failed"),
                    Err(e) => anyhow!("the engine task panicked: {e}"),
                }
            }
            r = housekeeping => {
                self.housekeeping = None;
                match r {
                    Ok(()) => anyhow!("the housekeeping task ended"),
                    Err(e) => anyhow!("the housekeeping task panicked: {e}"),
                }
            }
        }
    }

    /// Stops the sources, drains the bytes already read through the pipeline and onto Zenoh
    /// (for at most `log.shutdown_drain_s`; what is left is counted and logged), undeclares
    /// every token, publisher and the queryables, closes the session, and returns the final
    /// counters.
    pub async fn shutdown(mut self) -> anyhow::Result<StatsSnapshot> {
        let _ = self.stop.send(true);
        if let Some(h) = self.housekeeping.take() {
            let _ = h.await;
        }
        let result = match self.engine.take() {
            Some(engine) => engine
                .await
                .map_err(|e| anyhow!("engine task failed: {e}"))?,
            None => Ok(()),
        };
        for task in self.sources.drain(..) {
            let _ = task.await;
        }
        if let Some(thread) = self.sim_thread.take() {
            let _ = tokio::task::spawn_blocking(move || thread.join()).await;
        }
        let closed = match self.connection.take().map(Arc::try_unwrap) {
            Some(Ok(outlets)) => outlets.close().await,
            Some(Err(_)) => Err(anyhow!("the zenoh outlets are still in use at shutdown")),
            None => Ok(()),
        };
        let stats = self.shared.snapshot();
        result.and(closed).map(|()| stats)
    }
}

/// Runs the daemon until `shutdown` resolves (or, for a replay with `exit_at_end`, until the
/// replay ended), with systemd notification (READY, WATCHDOG, STOPPING) when run under
/// systemd. Returns the final counters, or an error when a task of the daemon failed or
/// panicked (the binary then exits non-zero and systemd restarts it).
pub async fn run(
    config: Config,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<StatsSnapshot> {
    let mut daemon = Daemon::start(config).await?;
    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Ready]);
    let exit_at_end = daemon.exit_at_end;
    let done = daemon.done.clone();
    let sources_finished = async move {
        let mut done = done;
        let _ = done.wait_for(|d| *d).await;
    };
    tokio::select! {
        () = shutdown => info!("shutdown requested"),
        () = sources_finished, if exit_at_end => info!("sources finished"),
        err = daemon.failed() => {
            let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Stopping]);
            return Err(err);
        }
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

/// Chunks each source may queue ahead of the engine. A serial read is at most 4 KiB, so a
/// gateway queues at most 16 KiB (1.4 s of a 115200-baud line); beyond it the reader waits
/// and the port's own buffer fills: a flood holds up only its own gateway, and what it queued
/// ahead of a genuine frame stays small.
pub(crate) const SOURCE_QUEUE_CHUNKS: usize = 4;

/// Takes the next chunk from the sources in turn, starting after the one served last: each
/// ready source gets one chunk per round, so a flooded gateway cannot delay another's motes.
/// `Ready(None)` when every source has ended.
pub(crate) fn poll_sources(
    receivers: &mut Vec<mpsc::Receiver<Chunk>>,
    next: &mut usize,
    cx: &mut std::task::Context<'_>,
) -> std::task::Poll<Option<Chunk>> {
    use std::task::Poll;
    let mut i = 0;
    while i < receivers.len() {
        let k = (*next + i) % receivers.len();
        match receivers[k].poll_recv(cx) {
            Poll::Ready(Some(chunk)) => {
                *next = (k + 1) % receivers.len();
                return Poll::Ready(Some(chunk));
            }
            Poll::Ready(None) => {
                receivers.remove(k);
                if receivers.is_empty() {
                    return Poll::Ready(None);
                }
                *next %= receivers.len();
                // the same position now holds the next source
            }
            Poll::Pending => i += 1,
        }
    }
    if receivers.is_empty() {
        Poll::Ready(None)
    } else {
        Poll::Pending
    }
}

/// Chunks the engine takes (one per ready source, in turn) before it publishes what they gave.
const ROUND_CHUNKS: usize = 8;

/// The engine: takes chunks from the sources in turn, runs them through the pipeline and
/// publishes; on stop drains what was read for at most `drain` (the rest is counted and
/// logged, so SIGTERM is honoured whatever the backlog). Timers live in [`housekeeping`].
async fn engine(
    shared: Arc<State>,
    connection: Arc<Connection>,
    collect: CollectSpec,
    mut receivers: Vec<mpsc::Receiver<Chunk>>,
    mut stop: watch::Receiver<bool>,
    done: watch::Sender<bool>,
    drain: Duration,
) -> anyhow::Result<()> {
    let mut collected = collect.sink();
    let mut next = 0usize;
    let mut sources_open = !receivers.is_empty();
    if !sources_open {
        shared.set_sources_done();
        let _ = done.send(true);
    }
    let process = |chunk: Chunk, collected: &mut Collected| {
        let mut p = shared.pipeline();
        if chunk.forwarded {
            p.push_forwarded(chunk.gateway, &chunk.bytes, collected);
        } else {
            p.push(chunk.gateway, &chunk.bytes, chunk.host_ns, collected);
        }
    };
    loop {
        shared.set_engine_idle(true);
        tokio::select! {
            biased;
            _ = stop.changed() => break,
            chunk = std::future::poll_fn(|cx| poll_sources(&mut receivers, &mut next, cx)), if sources_open => {
                shared.set_engine_idle(false);
                match chunk {
                    Some(chunk) => {
                        process(chunk, &mut collected);
                        // A round: what else is ready, one chunk per source in turn.
                        for _ in 1..ROUND_CHUNKS {
                            let more = std::future::poll_fn(|cx| {
                                std::task::Poll::Ready(match poll_sources(&mut receivers, &mut next, cx) {
                                    std::task::Poll::Ready(c) => c,
                                    std::task::Poll::Pending => None,
                                })
                            })
                            .await;
                            match more {
                                Some(chunk) => process(chunk, &mut collected),
                                None => break,
                            }
                        }
                        collected.publish_or_drop(&connection, &shared);
                        shared.engine_round();
                        // Let the housekeeping and Zenoh tasks in between rounds.
                        tokio::task::yield_now().await;
                    }
                    None => {
                        sources_open = false;
                        shared.set_sources_done();
                        let _ = done.send(true);
                        debug!("all sources ended");
                    }
                }
            }
        }
    }
    shared.set_engine_idle(false);
    // Drain what the sources already read (they are stopping; no more is accepted), within
    // the drain time.
    let deadline = Instant::now() + drain;
    for rx in &mut receivers {
        rx.close();
    }
    let (mut dropped_chunks, mut dropped_bytes) = (0u64, 0u64);
    for rx in &mut receivers {
        while let Ok(chunk) = rx.try_recv() {
            if Instant::now() < deadline {
                process(chunk, &mut collected);
                collected.publish_or_drop(&connection, &shared);
            } else {
                dropped_chunks += 1;
                dropped_bytes += chunk.bytes.len() as u64;
            }
        }
    }
    if dropped_chunks > 0 {
        warn!(
            chunks = dropped_chunks,
            bytes = dropped_bytes,
            drain_s = drain.as_secs_f64(),
            "shutdown: bytes read but not processed in the drain time, dropped"
        );
    }
    shared.count_shutdown_dropped(dropped_bytes);
    shared.set_sources_done();
    let _ = done.send(true);
    {
        let mut p = shared.pipeline();
        p.mote_statuses(sources::unix_ns(), &mut collected);
    }
    collected.publish_or_drop(&connection, &shared);
    publish_status(&shared, &connection);
    Ok(())
}

/// The timers, off the engine's path: mote expiry, the status samples, the summary line and
/// the systemd watchdog. The watchdog is pinged only while the engine makes progress (it
/// finished a round since the last ping, or it is idle waiting for input): a stalled engine
/// stops the pings and systemd restarts the daemon; a flood does not.
async fn housekeeping(
    shared: Arc<State>,
    connection: Arc<Connection>,
    collect: CollectSpec,
    mut stop: watch::Receiver<bool>,
    times: Times,
) {
    let mut collected = collect.sink();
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
    let mut last_rounds = u64::MAX;
    let mut last_fixes = (Instant::now(), 0u64);
    loop {
        tokio::select! {
            biased;
            _ = stop.changed() => break,
            _ = watchdog_tick.tick(), if watchdog => {
                let (rounds, idle) = shared.engine_progress();
                if rounds != last_rounds || idle {
                    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Watchdog]);
                } else {
                    warn!("engine made no progress since the last watchdog period: not pinging");
                }
                last_rounds = rounds;
            }
            _ = status.tick() => {
                {
                    let mut p = shared.pipeline();
                    p.mote_statuses(sources::unix_ns(), &mut collected);
                }
                collected.publish_or_drop(&connection, &shared);
                publish_status(&shared, &connection);
            }
            _ = expire.tick() => {
                {
                    let mut p = shared.pipeline();
                    p.expire(sources::unix_ns(), &mut collected);
                }
                collected.publish_or_drop(&connection, &shared);
            }
            _ = summary.tick(), if times.summary.is_some() => {
                last_fixes = log_summary(&shared, last_fixes);
            }
        }
    }
}

/// What the engine's and the housekeeping's sinks encode.
#[derive(Clone)]
struct CollectSpec {
    /// `zenoh.publish_angles`.
    angles: bool,
    /// `[ros2]`'s frame id.
    ros2_frame: Option<String>,
}

impl CollectSpec {
    fn sink(&self) -> Collected {
        Collected::new(self.angles).ros2(self.ros2_frame.as_deref())
    }
}

/// What declaring the outlets on a new session takes.
struct OutletSpec {
    settings: Settings,
    /// The gateways whose status this daemon puts.
    gateway_names: Vec<String>,
}

impl OutletSpec {
    /// Declares the outlets on `session`, installs them in `connection`, puts the stations'
    /// poses and declares the tokens of the motes already tracked.
    async fn install(
        &self,
        session: zenoh::Session,
        shared: &Arc<State>,
        connection: &Connection,
    ) -> anyhow::Result<()> {
        let s = &self.settings;
        let outlets = Outlets::declare(
            session.clone(),
            &s.zenoh,
            &s.daemon_id,
            &self.gateway_names,
            shared.clone(),
            s.block,
            s.ros2.as_ref(),
        )
        .await?;
        let outlets = Arc::new(outlets);
        publish_station_poses(shared, &outlets);
        let motes: Vec<MoteId> = shared.pipeline().motes().collect();
        for mote in motes {
            if let Err(err) = outlets.add_mote(mote) {
                warn!(mote = %mote, cause = %err, "cannot declare the mote's liveliness token");
            }
        }
        connection.set(session, outlets);
        shared.set_zenoh_connected(true);
        Ok(())
    }
}

/// Puts every station's pose once (late joiners ask the queryable).
fn publish_station_poses(shared: &State, outlets: &Outlets) {
    let samples = shared.pipeline().station_poses().to_vec();
    let (mut ok, mut failed) = (0, 0);
    for sample in &samples {
        let json = serde_json::to_vec(sample).unwrap_or_default();
        if outlets.station_pose(sample.lighthouse, &json) {
            ok += 1;
        } else {
            failed += 1;
        }
    }
    shared.count_published(ok, failed);
}

fn publish_status(shared: &State, connection: &Connection) {
    let Some(outlets) = connection.outlets() else {
        return;
    };
    let snapshot = shared.snapshot();
    let daemon = serde_json::to_vec(&snapshot).unwrap_or_default();
    let gateways: Vec<Vec<u8>> = snapshot
        .gateways
        .iter()
        .map(|g| serde_json::to_vec(g).unwrap_or_default())
        .collect();
    let (ok, failed) = outlets.status(&daemon, &gateways);
    shared.count_published(ok, failed);
}

/// Logs the one-line summary; returns the time and fix count it was computed at.
fn log_summary(shared: &State, (then, fixes_then): (Instant, u64)) -> (Instant, u64) {
    let (counters, motes, sample) = {
        let p = shared.pipeline();
        (p.counters(), p.mote_count(), p.sample_position())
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
        "{motes} motes, {rate:.1} fixes/s, {sample} ({} reports, {} CRC errors, {} stale refused, {} candidates refused)",
        counters.decoded_reports,
        counters.crc_errors,
        counters.refused_stale,
        counters.candidates_discarded
    );
    (now, counters.fixes)
}

#[cfg(test)]
mod ros2_tests;
#[cfg(test)]
mod tests;
