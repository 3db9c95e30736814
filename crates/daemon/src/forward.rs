//! The forwarder role (`role = "forwarder"`): a gateway host's daemon. Its sources (serial
//! gateways, or the simulator / a replay) are decoded up to the radio frame (HDLC, CRC-16,
//! the `'P'` sniffer frame, the 802.15.4 frame parsed and its FCS checked when the gateway says
//! so); each good frame is put, in batches ([`lighthouse_proto::forward`]), on
//! `<prefix>/gateway/<name>/frames` for the tracker, and the gateway's status on
//! `<prefix>/gateway/<name>/status`. It tracks nothing and needs no poses file.
//!
//! QoS: frames are put `Reliable` (the default) with `CongestionControl::Block` (a slow tracker
//! slows the forwarder; its serial reader then backs up into the port's own buffer). Until a
//! tracker has subscribed once (a matching listener tells; the tracker not started yet, client
//! mode waiting for its router) the frames are held, at most `forwarder.buffer_frames` per
//! gateway, the oldest dropped and counted beyond that; from then on every batch is put on the
//! session, whatever the matching status says (under load the router stopped declaring the
//! tracker's subscriber to the forwarders for good while it still subscribed; see [`flush`]).
//! Every frame gets an index in the gateway's stream when it is read, so the tracker counts
//! every frame it never got (dropped here, or put while the tracker or the router was down).
use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{anyhow, bail};
use lighthouse_proto::forward::{self, BatchRepr, FrameRepr};
use lighthouse_proto::gateway::{GatewayFrame, StreamDecoder};
use lighthouse_proto::radio::{FcsMode, RadioFrame};
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use tracing::{info, warn};
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;

use crate::config::Role;
use crate::connection::{self, Connection};
use crate::launch::Prepared;
use crate::settings::Settings;
use crate::sources::Chunk;
use crate::state::GatewaySlot;
use crate::stats::{GatewayCounters, GatewayStats};

/// A running forwarder (see the module docs).
pub struct Forwarder {
    slots: Arc<Vec<Slot>>,
    stop: watch::Sender<bool>,
    tasks: Vec<JoinHandle<()>>,
    sim_thread: Option<std::thread::JoinHandle<()>>,
    session: watch::Receiver<Option<zenoh::Session>>,
    exit_at_end: bool,
    done: watch::Receiver<bool>,
}

/// One gateway of the forwarder: its link counters and decode counters.
struct Slot {
    gateway: GatewaySlot,
    counters: std::sync::Mutex<GatewayCounters>,
}

impl Slot {
    fn stats(&self) -> GatewayStats {
        let decoded = *self.counters.lock().unwrap_or_else(|p| p.into_inner());
        self.gateway
            .link
            .snapshot(&self.gateway.name, &self.gateway.path, decoded)
    }
}

impl Forwarder {
    /// Checks the config (`role` must be `forwarder`), starts the sources, opens the session
    /// (client mode: retried in the background while no router answers) and the engine.
    pub async fn start(config: crate::Config) -> anyhow::Result<Forwarder> {
        let settings = Settings::resolve(config)?;
        if settings.role != Role::Forwarder {
            bail!("a Forwarder needs `role = \"forwarder\"`");
        }
        let prepared = Prepared::new(&settings.source)?;
        let specs = prepared.slots();
        let slots: Arc<Vec<Slot>> = Arc::new(
            specs
                .iter()
                .map(|s| Slot {
                    gateway: GatewaySlot {
                        name: s.name.clone(),
                        path: s.path.clone(),
                        link: Arc::default(),
                    },
                    counters: Default::default(),
                })
                .collect(),
        );
        let (stop, stop_rx) = watch::channel(false);
        let connection = Arc::new(Connection::new());
        let options = settings.zenoh.session();
        let mut tasks = Vec::new();
        let client = connection::is_client(&options);
        let first = if client {
            connection::open_bounded(&options).await
        } else {
            options.open().await
        };
        let (session_tx, session) = watch::channel(None);
        let session_tx = Arc::new(session_tx);
        match first {
            Ok(s) => {
                session_tx.send_replace(Some(s));
            }
            Err(err) if client => {
                warn!(cause = %err, "no zenoh router reachable: reading the gateways, holding their frames, retrying the router");
                let z = &settings.zenoh;
                let (initial, max) = (
                    Duration::from_millis(z.connect_retry_initial_ms),
                    Duration::from_millis(z.connect_retry_max_ms),
                );
                let (tx, mut stop) = (session_tx.clone(), stop_rx.clone());
                tasks.push(tokio::spawn(async move {
                    if let Some(s) =
                        connection::open_with_retry(&options, initial, max, &mut stop).await
                    {
                        tx.send_replace(Some(s));
                    }
                }));
            }
            Err(err) => return Err(err.into()),
        }
        drop(connection);

        let gateway_slots: Vec<GatewaySlot> = slots.iter().map(|s| s.gateway.clone()).collect();
        let (senders, receivers): (Vec<_>, Vec<_>) = gateway_slots
            .iter()
            .map(|_| mpsc::channel::<Chunk>(crate::daemon::SOURCE_QUEUE_CHUNKS))
            .unzip();
        // The sources never see the session (a forwarder's sources are local).
        let unused = Connection::new();
        let running = prepared.spawn(
            &gateway_slots,
            senders,
            &stop_rx,
            &unused,
            &settings.zenoh.key_prefix,
        )?;
        tasks.extend(running.tasks);

        let (done_tx, done) = watch::channel(false);
        let epoch = epoch_nonce();
        let gateways: Vec<GatewayOut> = specs
            .iter()
            .zip(slots.iter())
            .map(|(spec, slot)| GatewayOut {
                decoder: StreamDecoder::new(),
                fcs: if spec.check_fcs {
                    FcsMode::Check
                } else {
                    FcsMode::Ignore
                },
                held: VecDeque::new(),
                next_index: 0,
                key: lighthouse_api::keys::gateway_frames(
                    &settings.zenoh.key_prefix,
                    &slot.gateway.name,
                ),
                status_key: lighthouse_api::keys::gateway_status(
                    &settings.zenoh.key_prefix,
                    &slot.gateway.name,
                ),
                oldest_ns: None,
            })
            .collect();
        tasks.push(tokio::spawn(engine(Engine {
            slots: slots.clone(),
            gateways,
            receivers,
            session: session.clone(),
            stop: stop_rx,
            done: done_tx,
            epoch,
            batch_max: settings.forwarder.batch_max_frames,
            batch_delay: Duration::from_millis(settings.forwarder.batch_max_delay_ms),
            buffer_frames: settings.forwarder.buffer_frames,
            status_every: settings.times.status,
        })));
        info!(
            source = settings.source.kind(),
            role = "forwarder",
            gateways = slots.len(),
            epoch,
            "lighthoused started"
        );
        Ok(Forwarder {
            slots,
            stop,
            tasks,
            sim_thread: running.thread,
            session,
            exit_at_end: settings.exit_at_end,
            done,
        })
    }

    /// Each gateway's status now (what `<prefix>/gateway/<name>/status` says).
    pub fn stats(&self) -> Vec<GatewayStats> {
        self.slots.iter().map(Slot::stats).collect()
    }

    /// Whether the Zenoh session is open.
    pub fn connected(&self) -> bool {
        self.session.borrow().is_some()
    }

    /// Resolves once every source has ended and what it read was forwarded or held.
    pub async fn sources_finished(&self) {
        let mut done = self.done.clone();
        let _ = done.wait_for(|d| *d).await;
    }

    /// Stops the sources and the engine (which puts what it holds if a tracker listens), closes
    /// the session and returns the final status.
    pub async fn shutdown(mut self) -> anyhow::Result<Vec<GatewayStats>> {
        let _ = self.stop.send(true);
        for task in self.tasks.drain(..) {
            let _ = task.await;
        }
        if let Some(thread) = self.sim_thread.take() {
            let _ = tokio::task::spawn_blocking(move || thread.join()).await;
        }
        let session = self.session.borrow().clone();
        if let Some(session) = session {
            session
                .close()
                .await
                .map_err(|e| anyhow!("closing the zenoh session: {e}"))?;
        }
        Ok(self.stats())
    }
}

impl Drop for Forwarder {
    fn drop(&mut self) {
        let _ = self.stop.send(true);
    }
}

/// Runs a forwarder until `shutdown` resolves (or its sources end, with `exit_at_end`), with
/// systemd notification.
pub(crate) async fn run(
    config: crate::Config,
    shutdown: impl std::future::Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    let forwarder = Forwarder::start(config).await?;
    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Ready]);
    let mut watchdog_usec = 0u64;
    let watchdog = sd_notify::watchdog_enabled(false, &mut watchdog_usec);
    let mut tick = tokio::time::interval(Duration::from_micros((watchdog_usec / 2).max(100_000)));
    let mut done = forwarder.done.clone();
    let finished = async move {
        let _ = done.wait_for(|d| *d).await;
    };
    tokio::pin!(finished, shutdown);
    loop {
        tokio::select! {
            () = &mut shutdown => { info!("shutdown requested"); break }
            () = &mut finished, if forwarder.exit_at_end => { info!("sources finished"); break }
            _ = tick.tick(), if watchdog => {
                let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Watchdog]);
            }
        }
    }
    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Stopping]);
    let stats = forwarder.shutdown().await?;
    for g in &stats {
        info!(
            gateway = %g.name,
            frames = g.frames,
            forwarded = g.forwarded,
            dropped = g.forward_dropped,
            "lighthoused stopped"
        );
    }
    Ok(())
}

/// A start nonce for the batches' `epoch` (a restarted forwarder starts its frame index
/// again; the tracker must not count that as frames lost).
fn epoch_nonce() -> u32 {
    let ns = crate::sources::unix_ns();
    (ns as u32) ^ ((ns >> 32) as u32) ^ std::process::id().rotate_left(16)
}

/// One gateway's decoder, held frames and keys.
struct GatewayOut {
    decoder: StreamDecoder,
    fcs: FcsMode,
    /// Encoded frame records not put yet, with their frame index.
    held: VecDeque<(u32, Vec<u8>)>,
    next_index: u32,
    key: String,
    status_key: String,
    /// When the oldest held frame was read (the batch delay runs from it).
    oldest_ns: Option<std::time::Instant>,
}

struct Engine {
    slots: Arc<Vec<Slot>>,
    gateways: Vec<GatewayOut>,
    receivers: Vec<mpsc::Receiver<Chunk>>,
    session: watch::Receiver<Option<zenoh::Session>>,
    stop: watch::Receiver<bool>,
    done: watch::Sender<bool>,
    epoch: u32,
    batch_max: usize,
    batch_delay: Duration,
    buffer_frames: usize,
    status_every: Duration,
}

/// One gateway's Zenoh side: the frames publisher with its matching flag, the status
/// publisher.
struct Outlet {
    frames: zenoh::pubsub::Publisher<'static>,
    /// The session the batches are put on (see [`flush`]).
    session: zenoh::Session,
    matching: Arc<AtomicBool>,
    /// A tracker has subscribed at least once (the hold-until-subscribed rule is done).
    ever_matched: Arc<AtomicBool>,
    _listener: zenoh::matching::MatchingListener<()>,
    status: zenoh::pubsub::Publisher<'static>,
}

async fn declare_outlet(session: &zenoh::Session, g: &GatewayOut) -> anyhow::Result<Outlet> {
    let frames = session
        .declare_publisher(g.key.clone())
        .encoding(Encoding::APPLICATION_OCTET_STREAM)
        // Reliable is a publisher's default (its setter is `unstable` in Zenoh 1.10).
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(|e| anyhow!("declaring the frames publisher {}: {e}", g.key))?;
    let matching = Arc::new(AtomicBool::new(false));
    let ever_matched = Arc::new(AtomicBool::new(false));
    let flag = matching.clone();
    let ever = ever_matched.clone();
    let key = g.key.clone();
    let listener = frames
        .matching_listener()
        .callback(move |status| {
            let on = status.matching();
            flag.store(on, Ordering::Release);
            if on {
                ever.store(true, Ordering::Release);
            }
            info!(key = %key, tracker = on, "frames subscriber {}", if on { "present: forwarding" } else { "gone: holding frames" });
        })
        .await
        .map_err(|e| anyhow!("declaring the matching listener of {}: {e}", g.key))?;
    if let Ok(status) = frames.matching_status().await {
        matching.store(status.matching(), Ordering::Release);
        if status.matching() {
            ever_matched.store(true, Ordering::Release);
        }
    }
    let status = session
        .declare_publisher(g.status_key.clone())
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Drop)
        .await
        .map_err(|e| anyhow!("declaring the status publisher {}: {e}", g.status_key))?;
    Ok(Outlet {
        frames,
        session: session.clone(),
        matching,
        ever_matched,
        _listener: listener,
        status,
    })
}

/// Decodes `bytes` of gateway `k` and holds its good radio frames.
fn take_bytes(engine: &mut Engine, k: usize, bytes: &[u8], host_ns: u64) {
    let (Some(g), Some(slot)) = (engine.gateways.get_mut(k), engine.slots.get(k)) else {
        return;
    };
    let mut c = slot.counters.lock().unwrap_or_else(|p| p.into_inner());
    let fcs = g.fcs;
    let mut fresh: Vec<(u32, Vec<u8>)> = Vec::new();
    let next_index = &mut g.next_index;
    g.decoder.push(bytes, |frame| match frame {
        Ok(GatewayFrame::Sniffer(sniffed)) => {
            c.frames += 1;
            match RadioFrame::parse(sniffed.psdu, fcs) {
                Ok(_) if !sniffed.psdu.is_empty() && sniffed.psdu.len() <= forward::MAX_PSDU => {
                    let record = FrameRepr {
                        host_ns,
                        channel: sniffed.channel,
                        gateway_addr: sniffed.gateway_addr,
                        psdu: sniffed.psdu,
                    };
                    let mut out = vec![0u8; record.buffer_len()];
                    if record.emit(&mut out).is_ok() {
                        fresh.push((*next_index, out));
                        *next_index = next_index.wrapping_add(1);
                    }
                }
                _ => c.radio_errors += 1,
            }
        }
        Ok(_) => c.frames += 1,
        Err(lighthouse_proto::Error::BadChecksum) => c.crc_errors += 1,
        Err(_) => c.framing_errors += 1,
    });
    drop(c);
    if g.held.is_empty() && !fresh.is_empty() {
        g.oldest_ns = Some(std::time::Instant::now());
    }
    g.held.extend(fresh);
    let over = g.held.len().saturating_sub(engine.buffer_frames);
    if over > 0 {
        g.held.drain(..over);
        slot.gateway
            .link
            .forward_dropped
            .fetch_add(over as u64, Ordering::Relaxed);
    }
    slot.gateway
        .link
        .forward_buffered
        .store(g.held.len() as u64, Ordering::Relaxed);
}

/// Puts the held frames of gateway `k` in batches while a tracker listens: all of them
/// (`force`), or only full batches and a partial one older than the batch delay.
async fn flush(engine: &mut Engine, outlets: &[Outlet], k: usize, force: bool) {
    let (Some(g), Some(slot), Some(outlet)) = (
        engine.gateways.get_mut(k),
        engine.slots.get(k),
        outlets.get(k),
    ) else {
        return;
    };
    // Held until a tracker has subscribed once; from then on every batch goes to the router,
    // whatever the (writer-side) matching status says: under load a router was seen to stop
    // declaring the tracker's subscriber to the forwarders for good while the tracker still
    // subscribed (netns tests), and frames held on that would never leave. A batch put while
    // no tracker listens is lost at the router and counted lost by the tracker (indices).
    while !g.held.is_empty() && outlet.ever_matched.load(Ordering::Acquire) {
        let due = force
            || g.held.len() >= engine.batch_max
            || g.oldest_ns
                .is_some_and(|t| t.elapsed() >= engine.batch_delay);
        if !due {
            break;
        }
        let n = g.held.len().min(engine.batch_max);
        // A batch holds consecutive indices only (a gap is counted by the tracker).
        let first = g.held[0].0;
        let mut count = 0usize;
        while count < n && g.held[count].0 == first.wrapping_add(count as u32) {
            count += 1;
        }
        let mut header = [0u8; forward::HEADER_LEN];
        BatchRepr {
            epoch: engine.epoch,
            first_frame: first,
            count: count as u16,
        }
        .emit(&mut header);
        let len = forward::HEADER_LEN
            + g.held
                .iter()
                .take(count)
                .map(|(_, r)| r.len())
                .sum::<usize>();
        let mut batch = Vec::with_capacity(len);
        batch.extend_from_slice(&header);
        for (_, record) in g.held.drain(..count) {
            batch.extend_from_slice(&record);
        }
        let put = outlet
            .session
            .put(outlet.frames.key_expr().clone(), batch)
            .encoding(Encoding::APPLICATION_OCTET_STREAM)
            .congestion_control(CongestionControl::Block);
        match put.await {
            Ok(()) => {
                slot.gateway
                    .link
                    .forwarded
                    .fetch_add(count as u64, Ordering::Relaxed);
            }
            Err(err) => {
                // Not held again: the tracker counts them lost by their indices.
                warn!(key = %g.key, cause = %err, frames = count, "putting a batch failed");
            }
        }
        g.oldest_ns = (!g.held.is_empty()).then(std::time::Instant::now);
    }
    slot.gateway
        .link
        .forward_buffered
        .store(g.held.len() as u64, Ordering::Relaxed);
}

async fn engine(mut e: Engine) {
    let mut outlets: Vec<Outlet> = Vec::new();
    let mut status = tokio::time::interval(e.status_every);
    status.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut flush_tick = tokio::time::interval(e.batch_delay.max(Duration::from_millis(1)));
    flush_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    // The matching listener's events are checked against the publisher's matching status
    // twice a second: under load Zenoh 1.10's listener was seen to flap (false for ~8 ms each
    // time another client came or went) and once to stay false while a tracker subscribed.
    let mut matching_poll = tokio::time::interval(Duration::from_millis(500));
    matching_poll.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut next = 0usize;
    let mut sources_open = !e.receivers.is_empty();
    let mut session = e.session.clone();
    let mut receivers = std::mem::take(&mut e.receivers);
    if !sources_open {
        let _ = e.done.send(true);
    }
    loop {
        if outlets.is_empty() {
            let current = session.borrow().clone();
            if let Some(s) = current {
                let mut declared = Vec::new();
                for g in &e.gateways {
                    match declare_outlet(&s, g).await {
                        Ok(o) => declared.push(o),
                        Err(err) => {
                            warn!(cause = %format!("{err:#}"), "cannot declare the forwarder's publishers");
                            break;
                        }
                    }
                }
                if declared.len() == e.gateways.len() {
                    info!("zenoh session open: forwarding once a tracker subscribes");
                    outlets = declared;
                }
            }
        }
        tokio::select! {
            biased;
            _ = e.stop.changed() => break,
            _ = session.changed(), if outlets.is_empty() => {}
            chunk = std::future::poll_fn(|cx| crate::daemon::poll_sources(&mut receivers, &mut next, cx)), if sources_open => {
                match chunk {
                    Some(chunk) => {
                        take_bytes(&mut e, chunk.gateway, &chunk.bytes, chunk.host_ns);
                        if !outlets.is_empty() {
                            flush(&mut e, &outlets, chunk.gateway, false).await;
                        }
                    }
                    None => {
                        sources_open = false;
                        for k in 0..e.gateways.len() {
                            flush(&mut e, &outlets, k, true).await;
                        }
                        let _ = e.done.send(true);
                    }
                }
            }
            _ = flush_tick.tick() => {
                for k in 0..e.gateways.len() {
                    flush(&mut e, &outlets, k, false).await;
                }
            }
            _ = matching_poll.tick(), if !outlets.is_empty() => {
                for (g, outlet) in e.gateways.iter().zip(&outlets) {
                    if let Ok(status) = outlet.frames.matching_status().await {
                        let on = status.matching();
                        if on {
                            outlet.ever_matched.store(true, Ordering::Release);
                        }
                        if outlet.matching.swap(on, Ordering::AcqRel) != on {
                            info!(key = %g.key, tracker = on, "frames subscriber (polled) {}", if on { "present: forwarding" } else { "gone: holding frames" });
                        }
                    }
                }
            }
            _ = status.tick() => {
                for (slot, outlet) in e.slots.iter().zip(&outlets) {
                    let json = serde_json::to_vec(&slot.stats()).unwrap_or_default();
                    let _ = outlet.status.put(json).wait();
                }
            }
        }
    }
    // Stopping: what was read and is held goes out if a tracker listens.
    for rx in &mut receivers {
        rx.close();
        while let Ok(chunk) = rx.try_recv() {
            take_bytes(&mut e, chunk.gateway, &chunk.bytes, chunk.host_ns);
        }
    }
    for k in 0..e.gateways.len() {
        flush(&mut e, &outlets, k, true).await;
    }
    for (slot, outlet) in e.slots.iter().zip(&outlets) {
        let json = serde_json::to_vec(&slot.stats()).unwrap_or_default();
        let _ = outlet.status.put(json).wait();
    }
    let _ = e.done.send(true);
}
