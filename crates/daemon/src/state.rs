//! The daemon's shared state behind one handle (mini-redis `Db` style): the pipeline under its
//! lock, the gateways' link counters and the publishing counters. The engine, the housekeeping
//! task, the Zenoh queryables and [`crate::Daemon::stats`] hold an `Arc<State>` and use its
//! methods; this is the one place that decides what a poisoned lock means.
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

use crate::pipeline::Pipeline;
use crate::stats::{GatewayLink, StatsSnapshot};

/// One gateway (serial port, simulator or replay) as the status names it.
#[derive(Debug, Clone)]
pub(crate) struct GatewaySlot {
    /// Its name (`<name>` of `lighthouse/gateway/<name>/status`).
    pub name: String,
    /// Its device, `simulator` or the replayed file.
    pub path: String,
    /// Its reader's link counters.
    pub link: Arc<GatewayLink>,
}

/// The shared state (see the module docs).
pub(crate) struct State {
    pipeline: Mutex<Pipeline>,
    gateways: Vec<GatewaySlot>,
    started: Instant,
    published: AtomicU64,
    publish_errors: AtomicU64,
    queries: AtomicU64,
    sources_done: AtomicBool,
    /// Rounds the engine finished (the watchdog's proof of progress).
    engine_rounds: AtomicU64,
    /// Whether the engine is waiting for input (idle is not a stall).
    engine_idle: AtomicBool,
    /// Bytes read but not processed because the shutdown drain ran out of time.
    shutdown_dropped_bytes: AtomicU64,
    /// Liveliness tokens declared now, and new motes refused one.
    tokens: AtomicU64,
    tokens_refused: AtomicU64,
    /// The ROS 2 outlet's counters as of the last publishing round (`[ros2]` on).
    ros2: Mutex<Option<lighthouse_api::Ros2Stats>>,
    /// `role` as the status says it.
    role: &'static str,
    /// Whether the Zenoh session is open.
    zenoh_connected: AtomicBool,
    /// Samples dropped because it was not.
    unconnected_dropped: AtomicU64,
}

impl State {
    /// The state of a daemon starting now.
    pub(crate) fn new(
        pipeline: Pipeline,
        gateways: Vec<GatewaySlot>,
        role: crate::config::Role,
    ) -> State {
        State {
            pipeline: Mutex::new(pipeline),
            gateways,
            started: Instant::now(),
            published: AtomicU64::new(0),
            publish_errors: AtomicU64::new(0),
            queries: AtomicU64::new(0),
            sources_done: AtomicBool::new(false),
            engine_rounds: AtomicU64::new(0),
            engine_idle: AtomicBool::new(true),
            shutdown_dropped_bytes: AtomicU64::new(0),
            tokens: AtomicU64::new(0),
            tokens_refused: AtomicU64::new(0),
            ros2: Mutex::new(None),
            role: role.as_str(),
            zenoh_connected: AtomicBool::new(false),
            unconnected_dropped: AtomicU64::new(0),
        }
    }

    /// The Zenoh session is open (`true`) or not yet.
    pub(crate) fn set_zenoh_connected(&self, connected: bool) {
        self.zenoh_connected.store(connected, Ordering::Relaxed);
    }

    /// Counts samples dropped because the Zenoh session was not open.
    pub(crate) fn count_unconnected_dropped(&self, samples: u64) {
        self.unconnected_dropped
            .fetch_add(samples, Ordering::Relaxed);
    }

    /// The pipeline, locked. A holder that panicked left it as it was between two calls of
    /// the pipeline's methods (each keeps its own invariants); the engine task ending ends the
    /// daemon anyway, so the others (queries, status) read on rather than fail.
    pub(crate) fn pipeline(&self) -> MutexGuard<'_, Pipeline> {
        self.pipeline.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The gateways, in the order of the pipeline's gateway slots.
    pub(crate) fn gateways(&self) -> &[GatewaySlot] {
        &self.gateways
    }

    /// Counts samples put (`ok`) and puts that failed.
    pub(crate) fn count_published(&self, ok: u64, failed: u64) {
        self.published.fetch_add(ok, Ordering::Relaxed);
        self.publish_errors.fetch_add(failed, Ordering::Relaxed);
    }

    /// Counts a query answered.
    pub(crate) fn count_query(&self) {
        self.queries.fetch_add(1, Ordering::Relaxed);
    }

    /// The liveliness tokens declared now and the motes refused one so far.
    pub(crate) fn set_tokens(&self, declared: u64, refused: u64) {
        self.tokens.store(declared, Ordering::Relaxed);
        self.tokens_refused.store(refused, Ordering::Relaxed);
    }

    /// The ROS 2 outlet's counters now.
    pub(crate) fn set_ros2(&self, stats: Option<lighthouse_api::Ros2Stats>) {
        *self.ros2.lock().unwrap_or_else(|p| p.into_inner()) = stats;
    }

    /// Every source has ended.
    pub(crate) fn set_sources_done(&self) {
        self.sources_done.store(true, Ordering::Relaxed);
    }

    /// Whether the engine waits for input (`true`) or works (`false`).
    pub(crate) fn set_engine_idle(&self, idle: bool) {
        self.engine_idle.store(idle, Ordering::Relaxed);
    }

    /// The engine finished a round.
    pub(crate) fn engine_round(&self) {
        self.engine_rounds.fetch_add(1, Ordering::Relaxed);
    }

    /// (rounds the engine finished, whether it is idle now): the watchdog's view.
    pub(crate) fn engine_progress(&self) -> (u64, bool) {
        (
            self.engine_rounds.load(Ordering::Relaxed),
            self.engine_idle.load(Ordering::Relaxed),
        )
    }

    /// Counts bytes dropped at shutdown.
    pub(crate) fn count_shutdown_dropped(&self, bytes: u64) {
        self.shutdown_dropped_bytes
            .fetch_add(bytes, Ordering::Relaxed);
    }

    /// A snapshot of every counter.
    pub(crate) fn snapshot(&self) -> StatsSnapshot {
        let (pipeline, motes, mote_table_bytes, tracker, decoded) = {
            let p = self.pipeline();
            let decoded: Vec<_> = (0..self.gateways.len())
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
                .gateways
                .iter()
                .zip(decoded)
                .map(|(g, d)| g.link.snapshot(&g.name, &g.path, d))
                .collect(),
            sources_done: self.sources_done.load(Ordering::Relaxed),
            liveliness_tokens: self.tokens.load(Ordering::Relaxed),
            liveliness_refused: self.tokens_refused.load(Ordering::Relaxed),
            shutdown_dropped_bytes: self.shutdown_dropped_bytes.load(Ordering::Relaxed),
            ros2: *self.ros2.lock().unwrap_or_else(|p| p.into_inner()),
            role: self.role.to_string(),
            zenoh_connected: self.zenoh_connected.load(Ordering::Relaxed),
            unconnected_dropped: self.unconnected_dropped.load(Ordering::Relaxed),
        }
    }
}
