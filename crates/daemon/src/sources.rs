//! The byte sources: serial gateways (tokio-serial, reconnect with backoff, optional raw
//! recording), the built-in simulator (paced in real time on its own thread) and replays (a
//! raw gateway capture, or an angle log re-encoded as legacy frames in `'P'` gateway frames).
//! Each sends [`Chunk`]s to the engine over one bounded channel.
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::Context;
use tokio::io::AsyncReadExt;
use tokio::sync::{mpsc, watch};
use tracing::{info, warn};

use crate::config::GatewayConfig;
use crate::stats::GatewayLink;

/// Bytes read from one source at one host time.
#[derive(Debug)]
pub(crate) struct Chunk {
    /// Pipeline gateway index.
    pub gateway: usize,
    /// The raw gateway bytes.
    pub bytes: Vec<u8>,
    /// Host time of the read, UNIX ns.
    pub host_ns: u64,
    /// `bytes` is a forwarder's batch ([`lighthouse_proto::forward`]), not serial bytes.
    pub forwarded: bool,
}

/// Host time now, UNIX ns.
pub(crate) fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Opens a recording file for appending.
fn open_record(path: &Path) -> anyhow::Result<std::fs::File> {
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("cannot open recording file {}", path.display()))
}

/// Opens the recording file of a source, if one is configured: a file that cannot be opened
/// is a startup error, unless `best_effort` (then a warning, and no recording).
pub(crate) fn open_record_for(
    path: Option<&Path>,
    best_effort: bool,
) -> anyhow::Result<Option<std::fs::File>> {
    match path.map(open_record).transpose() {
        Ok(file) => Ok(file),
        Err(err) if best_effort => {
            warn!(cause = %format!("{err:#}"), "recording disabled (record_best_effort)");
            Ok(None)
        }
        Err(err) => Err(err.context("set `record_best_effort = true` to run without it")),
    }
}

/// Reads one serial gateway until `stop`, reopening it with exponential backoff whenever it is
/// lost or cannot be opened (the rest of the daemon keeps running).
#[tracing::instrument(name = "serial", skip_all, fields(gateway = %name, port = %config.path.display()))]
pub(crate) async fn serial_gateway(
    index: usize,
    name: String,
    config: GatewayConfig,
    mut record: Option<std::fs::File>,
    link: Arc<GatewayLink>,
    tx: mpsc::Sender<Chunk>,
    mut stop: watch::Receiver<bool>,
) {
    let mut delay = Duration::from_millis(config.retry_initial_ms);
    let max_delay = Duration::from_millis(config.retry_max_ms);
    let mut buf = vec![0u8; 4096];
    loop {
        if *stop.borrow() {
            return;
        }
        let path = config.path.to_string_lossy().into_owned();
        let opened = tokio_serial::SerialPortBuilderExt::open_native_async(
            tokio_serial::new(&path, config.baud)
                .data_bits(tokio_serial::DataBits::Eight)
                .parity(tokio_serial::Parity::None)
                .stop_bits(tokio_serial::StopBits::One)
                .flow_control(tokio_serial::FlowControl::None),
        );
        let mut port = match opened {
            Ok(port) => port,
            Err(err) => {
                link.failures.fetch_add(1, Ordering::Relaxed);
                warn!(cause = %err, retry_ms = delay.as_millis() as u64, "cannot open serial port");
                if sleep_or_stop(delay, &mut stop).await {
                    return;
                }
                delay = (delay * 2).min(max_delay);
                continue;
            }
        };
        link.opens.fetch_add(1, Ordering::Relaxed);
        link.connected.store(true, Ordering::Relaxed);
        info!(baud = config.baud, "serial port open");
        delay = Duration::from_millis(config.retry_initial_ms);
        let lost = loop {
            tokio::select! {
                _ = stop.changed() => {
                    link.connected.store(false, Ordering::Relaxed);
                    return;
                }
                read = port.read(&mut buf) => match read {
                    Ok(0) => break "end of file".to_string(),
                    Ok(n) => {
                        let bytes = buf[..n].to_vec();
                        link.bytes_read.fetch_add(n as u64, Ordering::Relaxed);
                        if let Some(file) = record.as_mut()
                            && let Err(err) = file.write_all(&bytes)
                        {
                            warn!(cause = %err, "recording failed, disabled");
                            record = None;
                        }
                        if tx.send(Chunk { gateway: index, bytes, host_ns: unix_ns(), forwarded: false }).await.is_err() {
                            return;
                        }
                    }
                    Err(err) => break err.to_string(),
                }
            }
        };
        link.connected.store(false, Ordering::Relaxed);
        link.failures.fetch_add(1, Ordering::Relaxed);
        warn!(cause = %lost, retry_ms = delay.as_millis() as u64, "serial lost");
        drop(port);
        if sleep_or_stop(delay, &mut stop).await {
            return;
        }
        delay = (delay * 2).min(max_delay);
    }
}

/// Sleeps `delay`; true when `stop` fired meanwhile.
async fn sleep_or_stop(delay: Duration, stop: &mut watch::Receiver<bool>) -> bool {
    tokio::select! {
        _ = stop.changed() => true,
        _ = tokio::time::sleep(delay) => *stop.borrow(),
    }
}

/// Settings of the simulator thread.
pub(crate) struct SimRun {
    pub sim: lighthouse_sim::Simulation,
    pub speed: f64,
    pub chunk_s: f64,
    pub duration_s: Option<f64>,
    pub record: Option<std::fs::File>,
}

/// Runs the simulator on its own thread (its work is CPU-bound), paced at `speed` simulated
/// seconds per second (0 = as fast as the engine takes it), until `stop` or the duration.
/// Gateway `k` of the simulation (one virtual OpenMote per channel) feeds `outlets[k]` (the
/// pipeline's slot `k`); the recording, if any, holds the first gateway's bytes.
pub(crate) fn simulator(
    run: SimRun,
    outlets: Vec<(Arc<GatewayLink>, mpsc::Sender<Chunk>)>,
    stop: watch::Receiver<bool>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("lighthoused-sim".into())
        .spawn(move || {
            let SimRun {
                mut sim,
                speed,
                chunk_s,
                duration_s,
                mut record,
            } = run;
            for (link, _) in &outlets {
                link.opens.fetch_add(1, Ordering::Relaxed);
                link.connected.store(true, Ordering::Relaxed);
            }
            let start = Instant::now();
            let sim_start = sim.sim_time_s();
            'run: loop {
                if *stop.borrow() {
                    break;
                }
                let sim_t = sim.sim_time_s() - sim_start;
                if duration_s.is_some_and(|d| sim_t >= d) {
                    info!(simulated_s = sim_t, "simulation finished");
                    break;
                }
                let chunk = sim.next_chunk(chunk_s);
                if speed > 0.0 {
                    let due =
                        Duration::from_secs_f64((chunk.sim_time_s - sim_start).max(0.0) / speed);
                    if let Some(wait) = due.checked_sub(start.elapsed()) {
                        std::thread::sleep(wait);
                    }
                }
                if let Some(file) = record.as_mut()
                    && !chunk.gateway_bytes.is_empty()
                    && let Err(err) = file.write_all(&chunk.gateway_bytes)
                {
                    warn!(cause = %err, "recording failed, disabled");
                    record = None;
                }
                let host_ns = unix_ns();
                let per_gateway =
                    std::iter::once(chunk.gateway_bytes).chain(chunk.extra_gateway_bytes);
                for (gateway, bytes) in per_gateway.enumerate() {
                    let Some((link, tx)) = outlets.get(gateway) else {
                        break;
                    };
                    if bytes.is_empty() {
                        continue;
                    }
                    link.bytes_read
                        .fetch_add(bytes.len() as u64, Ordering::Relaxed);
                    let msg = Chunk {
                        gateway,
                        bytes,
                        host_ns,
                        forwarded: false,
                    };
                    if tx.blocking_send(msg).is_err() {
                        break 'run;
                    }
                }
            }
            for (link, _) in &outlets {
                link.connected.store(false, Ordering::Relaxed);
            }
        })
}

/// Bytes per second of a 115200 baud 8N1 line (10 bits per byte): the pace of a capture replay.
const CAPTURE_BYTES_PER_S: f64 = 11_520.0;

/// Replays a raw gateway capture in chunks, paced as the serial line would deliver it
/// (`speed` x 115200 baud) or as fast as possible (`speed` = 0).
pub(crate) async fn replay_capture(
    index: usize,
    path: PathBuf,
    speed: f64,
    link: Arc<GatewayLink>,
    tx: mpsc::Sender<Chunk>,
    mut stop: watch::Receiver<bool>,
) -> anyhow::Result<()> {
    let mut file = tokio::fs::File::open(&path)
        .await
        .with_context(|| format!("cannot open capture {}", path.display()))?;
    link.opens.fetch_add(1, Ordering::Relaxed);
    link.connected.store(true, Ordering::Relaxed);
    let chunk_len = if speed > 0.0 { 256 } else { 16 * 1024 };
    let start = Instant::now();
    let mut sent = 0u64;
    loop {
        let mut buf = vec![0u8; chunk_len];
        let n = file.read(&mut buf).await.context("reading the capture")?;
        if n == 0 {
            break;
        }
        buf.truncate(n);
        sent += n as u64;
        if speed > 0.0 {
            let due = Duration::from_secs_f64(sent as f64 / (CAPTURE_BYTES_PER_S * speed));
            if let Some(wait) = due.checked_sub(start.elapsed())
                && sleep_or_stop(wait, &mut stop).await
            {
                break;
            }
        } else if *stop.borrow() {
            break;
        }
        link.bytes_read.fetch_add(n as u64, Ordering::Relaxed);
        if tx
            .send(Chunk {
                gateway: index,
                bytes: buf,
                host_ns: unix_ns(),
                forwarded: false,
            })
            .await
            .is_err()
        {
            break;
        }
    }
    link.connected.store(false, Ordering::Relaxed);
    info!(bytes = sent, "capture replay finished");
    Ok(())
}

/// Replays an angle log as legacy frames, paced by the rows' mote ticks at `tick_hz`
/// (`speed` x real time) or as fast as possible (`speed` = 0).
#[allow(clippy::too_many_arguments)]
pub(crate) async fn replay_angle_log(
    index: usize,
    rows: Vec<lighthouse_data::EncodedRow>,
    tick_hz: f64,
    speed: f64,
    link: Arc<GatewayLink>,
    tx: mpsc::Sender<Chunk>,
    mut stop: watch::Receiver<bool>,
) {
    link.opens.fetch_add(1, Ordering::Relaxed);
    link.connected.store(true, Ordering::Relaxed);
    let start = Instant::now();
    // Paced by the rows' ticks, ignoring corrupt values (take 5 has rows with ticks 0, which
    // `ticks - first` would put ~6 minutes ahead).
    let mut pacer = lighthouse_data::TickPacer::new();
    let batch = if speed > 0.0 { 1 } else { 64 };
    for group in rows.chunks(batch) {
        if speed > 0.0 {
            let offset_s = pacer.offset_s(group[0].mote_ticks, tick_hz);
            let due = Duration::try_from_secs_f64(offset_s / speed).unwrap_or(Duration::ZERO);
            if let Some(wait) = due.checked_sub(start.elapsed())
                && sleep_or_stop(wait, &mut stop).await
            {
                break;
            }
        } else if *stop.borrow() {
            break;
        }
        let bytes: Vec<u8> = group.iter().flat_map(|r| r.bytes.iter().copied()).collect();
        link.bytes_read
            .fetch_add(bytes.len() as u64, Ordering::Relaxed);
        if tx
            .send(Chunk {
                gateway: index,
                bytes,
                host_ns: unix_ns(),
                forwarded: false,
            })
            .await
            .is_err()
        {
            break;
        }
    }
    link.connected.store(false, Ordering::Relaxed);
    info!(rows = rows.len(), "angle log replay finished");
}

/// The tracker role's source for one forwarder: once the Zenoh session is open, subscribes to
/// `key` (`<prefix>/gateway/<id>/frames`) and sends each batch to the engine, until `stop`.
/// Zenoh's subscriber queue holds what arrives while the engine is busy; when it is full the
/// router's reliable link applies back-pressure to the forwarder (which puts with `Block`).
#[tracing::instrument(name = "forwarded", skip_all, fields(key = %key))]
pub(crate) async fn forwarded(
    index: usize,
    key: String,
    link: Arc<GatewayLink>,
    tx: mpsc::Sender<Chunk>,
    mut session: watch::Receiver<Option<zenoh::Session>>,
    mut stop: watch::Receiver<bool>,
) {
    let session = tokio::select! {
        _ = stop.changed() => return,
        s = session.wait_for(Option::is_some) => match s {
            Ok(s) => s.clone(),
            Err(_) => return,
        },
    };
    let Some(session) = session else {
        return;
    };
    let subscriber = match session.declare_subscriber(key.as_str()).await {
        Ok(s) => s,
        Err(err) => {
            link.failures.fetch_add(1, Ordering::Relaxed);
            warn!(cause = %err, "cannot subscribe to the forwarder's frames");
            return;
        }
    };
    link.opens.fetch_add(1, Ordering::Relaxed);
    link.connected.store(true, Ordering::Relaxed);
    info!("subscribed to the forwarder's frames");
    loop {
        tokio::select! {
            _ = stop.changed() => break,
            sample = subscriber.recv_async() => match sample {
                Ok(sample) => {
                    let bytes = sample.payload().to_bytes().into_owned();
                    link.bytes_read.fetch_add(bytes.len() as u64, Ordering::Relaxed);
                    let chunk = Chunk { gateway: index, bytes, host_ns: unix_ns(), forwarded: true };
                    if tx.send(chunk).await.is_err() {
                        break;
                    }
                }
                Err(_) => break,
            },
        }
    }
    link.connected.store(false, Ordering::Relaxed);
    let _ = subscriber.undeclare().await;
}
