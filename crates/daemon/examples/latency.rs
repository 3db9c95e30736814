//! End-to-end latency of lighthoused: from a gateway frame written into a pty to the sample
//! arriving at a loopback Zenoh subscriber, p50/p99 printed (goal: p99 <= 1 ms).
//!
//! `cargo run --release -p lighthoused --example latency [-- FRAMES]` (CI runs a short
//! debug-build run, which fails if no sample matches its frame)
//!
//! A simulated mote sends the paper's legacy 9-byte frames (one report each); the frames are
//! written one at a time into the master end of a pty that the daemon reads through
//! tokio-serial, and each `lighthouse/mote/<id>/angles` sample (every measurement) and
//! `.../pose` sample (every fix) is matched to its frame by the laser-hit tick it carries
//! (`time.mote_ticks`: the report's sync tick plus its sweep, low 32 bits).

use std::collections::HashMap;
use std::time::{Duration, Instant};

use anyhow::Context;
use lighthouse_proto::host::{Decoder, Event};
use lighthouse_proto::radio::FcsMode;
use lighthouse_sim::{Scenario, Simulation};
use tokio::io::AsyncWriteExt;

// The e2e tests' daemon configuration helpers (poses file, `[zenoh]` table, TOML paths).
use lighthouse_testkit::daemon;

/// Splits a gateway byte stream into whole HDLC frames (flag ... flag) and keeps the legacy
/// ones with their laser-hit tick.
fn legacy_frames(bytes: &[u8]) -> Vec<(u32, Vec<u8>)> {
    let mut frames = Vec::new();
    let mut start = None;
    for (i, &b) in bytes.iter().enumerate() {
        if b != 0x7e {
            continue;
        }
        match start {
            Some(s) if i > s + 1 => {
                let raw = &bytes[s..=i];
                let mut tick = None;
                Decoder::new(FcsMode::Ignore).push(raw, |event| {
                    if let Event::Legacy { report, .. } = event {
                        tick = Some(report.laser_ticks);
                    }
                });
                if let Some(tick) = tick {
                    frames.push((tick, raw.to_vec()));
                }
                start = None;
            }
            _ => start = Some(i),
        }
    }
    frames
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn report(name: &str, mut v: Vec<Duration>) {
    if v.is_empty() {
        println!("{name}: no samples");
        return;
    }
    v.sort();
    println!(
        "{name}: n={} p50={:.1} us p99={:.1} us max={:.1} us",
        v.len(),
        percentile(&v, 0.5).as_secs_f64() * 1e6,
        percentile(&v, 0.99).as_secs_f64() * 1e6,
        v[v.len() - 1].as_secs_f64() * 1e6
    );
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> anyhow::Result<()> {
    let frames_wanted: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()
        .context("FRAMES must be a number")?
        .unwrap_or(2000);

    // One mote, legacy frames, no radio loss: every frame carries one report.
    let mut scenario = Scenario::swarm(1);
    scenario.firmware.legacy_frames = true;
    scenario.radio.loss_prob = 0.0;
    scenario.receiver.outlier_prob = 0.0;
    let mut sim = Simulation::new(scenario, 3).context("scenario")?;
    let mut frames = Vec::new();
    while frames.len() < frames_wanted && sim.sim_time_s() < 600.0 {
        let chunk = sim.next_chunk(1.0);
        frames.extend(legacy_frames(&chunk.gateway_bytes));
    }
    frames.truncate(frames_wanted);
    anyhow::ensure!(!frames.is_empty(), "the simulator produced no legacy frame");

    let dir = std::env::temp_dir().join(format!("lighthoused-latency-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let poses_path = dir.join("poses.json");
    daemon::write_poses(&poses_path, sim.station_poses());

    // The pty (close-on-exec duplicates of both ends; the slave is held so nothing is lost
    // before the daemon opens it).
    let (master, slave) = serialport::TTYPort::pair().context("pty")?;
    let slave_path = serialport::SerialPort::name(&slave).context("pty name")?;
    let mut master = tokio_serial::SerialStream::try_from(master.try_clone_native()?)?;
    let _slave = tokio_serial::SerialStream::try_from(slave.try_clone_native()?)?;

    // The subscriber's session listens on a free loopback port; the daemon connects to it.
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let mut zconfig = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"peer\"".to_string()),
        ("scouting/multicast/enabled", "false".into()),
        ("listen/endpoints", format!("[\"tcp/127.0.0.1:{port}\"]")),
    ] {
        zconfig
            .insert_json5(k, &v)
            .map_err(|e| anyhow::anyhow!("{k}: {e}"))?;
    }
    let session = zenoh::open(zconfig)
        .await
        .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
    // (is_pose, low 32 bits of the laser-hit tick, arrival time) of every sample.
    let (sink, mut arrivals) = tokio::sync::mpsc::unbounded_channel::<(bool, u32, Instant)>();
    let _subscriber = session
        .declare_subscriber("lighthouse/mote/*/*")
        .callback(move |sample| {
            let now = Instant::now();
            let key = sample.key_expr().as_str();
            let is_pose = key.ends_with("/pose");
            if !(is_pose || key.ends_with("/angles")) {
                return;
            }
            let Ok(json) =
                serde_json::from_slice::<serde_json::Value>(&sample.payload().to_bytes())
            else {
                return;
            };
            if let Some(t) = json["time"]["mote_ticks"].as_u64() {
                let _ = sink.send((is_pose, t as u32, now));
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscriber: {e}"))?;

    let config = lighthoused::Config::from_toml_str(&format!(
        r#"source = "serial"
poses = {poses}
[[gateway]]
path = {gateway}
[tracking]
tracker = "latest"
max_angle_age_ms = 0.0
{zenoh}[log]
summary_interval_s = 0.0
"#,
        poses = daemon::toml_path(&poses_path),
        gateway = serde_json::to_string(&slave_path)?,
        zenoh = daemon::zenoh_table(port),
    ))?;
    let daemon = lighthoused::Daemon::start(config).await?;

    // Warm up: until the first samples arrive the session and the port are still settling.
    let warmup = frames.len().min(100);
    let mut angles = Vec::new();
    let mut poses = Vec::new();
    let mut lost = 0usize;
    let mut seen: HashMap<(bool, u32), Instant> = HashMap::new();
    for (i, (tick, bytes)) in frames.iter().enumerate() {
        let written = Instant::now();
        master.write_all(bytes).await?;
        master.flush().await?;
        // Wait for this frame's angles sample; a fix, when the measurement gives one, is
        // published with it, so give the pose a little longer.
        let patience = Duration::from_millis(if i < warmup { 2000 } else { 100 });
        let angles_deadline = tokio::time::Instant::from_std(written + patience);
        let mut pose_deadline = None;
        loop {
            let angles_at = seen.get(&(false, *tick)).copied();
            if angles_at.is_some() && seen.contains_key(&(true, *tick)) {
                break;
            }
            let deadline = match (angles_at, pose_deadline) {
                (None, _) => angles_deadline,
                (Some(at), None) => {
                    let d = tokio::time::Instant::from_std(at + Duration::from_millis(5));
                    pose_deadline = Some(d);
                    d
                }
                (Some(_), Some(d)) => d,
            };
            match tokio::time::timeout_at(deadline, arrivals.recv()).await {
                Ok(Some((is_pose, got, at))) => {
                    seen.entry((is_pose, got)).or_insert(at);
                }
                Ok(None) => anyhow::bail!("the subscriber stopped"),
                Err(_) => break,
            }
        }
        let Some(angles_at) = seen.remove(&(false, *tick)) else {
            lost += 1;
            continue;
        };
        let pose_at = seen.remove(&(true, *tick));
        if i >= warmup {
            angles.push(angles_at - written);
            if let Some(p) = pose_at {
                poses.push(p - written);
            }
        }
    }
    let stats = daemon.shutdown().await?;
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "latency, pty write -> loopback zenoh subscriber ({} frames after {warmup} warm-up, {lost} without a sample; daemon: {} reports, {} fixes)",
        frames.len() - warmup,
        stats.pipeline.decoded_reports,
        stats.pipeline.fixes
    );
    // CI runs this example: a matching that finds nothing (as when the published time
    // changed and the frames were still matched by their sync tick) is a failure, not a figure.
    anyhow::ensure!(
        !angles.is_empty() && !poses.is_empty(),
        "no sample matched its frame: {} angles, {} poses",
        angles.len(),
        poses.len()
    );
    report("angles sample", angles);
    report("pose sample", poses);
    Ok(())
}
