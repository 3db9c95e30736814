//! `lighthouse view`: a live 3D view of the scene in the browser. One more Zenoh subscriber of
//! the daemon's keys (the daemon is unchanged) feeds [`scene::Scene`]; a ticker encodes its
//! `scene` message at `--rate` and its `table` message twice a second; [`server`] serves the
//! page (three.js compiled into the binary: nothing loads from the internet) and pushes the
//! messages over a WebSocket.
pub mod http;
pub mod scene;
pub mod server;
pub mod ws;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
use lighthouse_api::{Mode, SessionOptions};
use tokio::net::TcpListener;

use scene::{Scene, SceneConfig, StationPose};
use server::{Encoded, Hub};

/// The world axis the page draws upwards.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Up {
    /// +x up.
    X,
    /// +y up (OptiTrack's frame, the paper's recordings).
    Y,
    /// +z up (the simulator's scenarios).
    Z,
}

/// Arguments of `lighthouse view`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Address the page is served on. Anyone who can reach it sees every pose: keep the
    /// default loopback address unless the network is trusted.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub listen: SocketAddr,
    /// Zenoh endpoint to connect to (repeatable), e.g. `tcp/127.0.0.1:7447`. When given,
    /// multicast scouting is turned off.
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh configuration file (JSON5); `--connect` is applied on top of it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Zenoh mode: `peer` or `client` (client needs a router in `--connect`). Default: the
    /// `--config` file's, or peer without one.
    #[arg(long)]
    pub mode: Option<Mode>,
    /// TLS client options, as `lighthouse sub`'s.
    #[command(flatten)]
    pub tls: crate::connect::TlsArgs,
    /// The daemon's key prefix (`zenoh.key_prefix`).
    #[arg(long, default_value = lighthouse_api::keys::DEFAULT_PREFIX)]
    pub prefix: String,
    /// Scene updates per second pushed to the page.
    #[arg(long, default_value_t = 30.0)]
    pub rate: f64,
    /// A poses file to draw the stations from (when the daemon does not publish their poses).
    #[arg(long, value_name = "FILE")]
    pub poses: Option<PathBuf>,
    /// The world axis drawn upwards.
    #[arg(long, value_enum, default_value = "z")]
    pub up: Up,
    /// Exit after this many seconds (default: run until Ctrl-C).
    #[arg(long, value_name = "SECONDS")]
    pub seconds: Option<f64>,
}

/// What a running view is set up with.
#[derive(Debug, Clone)]
pub struct ViewOptions {
    /// Freshness rules and the key prefix.
    pub scene: SceneConfig,
    /// `scene` messages per second.
    pub rate_hz: f64,
    /// The axis drawn upwards.
    pub up: Up,
    /// Stations known from a poses file: index, name, pose.
    pub stations: Vec<(u8, Option<String>, StationPose)>,
}

impl Default for ViewOptions {
    fn default() -> Self {
        ViewOptions {
            scene: SceneConfig::default(),
            rate_hz: 30.0,
            up: Up::Z,
            stations: Vec::new(),
        }
    }
}

/// A running view: its address, its counters, and the tasks that stop when it is dropped.
pub struct View {
    /// Where the page is served.
    pub addr: SocketAddr,
    /// The messages and the server's counts.
    pub hub: Arc<Hub>,
    /// The scene (for figures and tests).
    pub scene: Arc<Mutex<Scene>>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Drop for View {
    fn drop(&mut self) {
        self.hub.close_all();
        for task in &self.tasks {
            task.abort();
        }
    }
}

/// Locks the scene (a panicked holder leaves a usable scene: every update is one sample).
fn lock(scene: &Mutex<Scene>) -> std::sync::MutexGuard<'_, Scene> {
    scene.lock().unwrap_or_else(|e| e.into_inner())
}

impl View {
    /// Subscribes on `session`, asks the daemons' queryables for the latest poses and station
    /// infos, and serves on `listener`.
    pub async fn start(
        session: &zenoh::Session,
        listener: TcpListener,
        options: ViewOptions,
    ) -> anyhow::Result<View> {
        if !(options.rate_hz.is_finite() && (0.1..=240.0).contains(&options.rate_hz)) {
            return Err(anyhow!(
                "--rate {} is not within 0.1..=240",
                options.rate_hz
            ));
        }
        let addr = listener.local_addr()?;
        let epoch = Instant::now();
        let prefix = options.scene.prefix.clone();
        let mut model = Scene::new(options.scene.clone());
        for (index, name, pose) in &options.stations {
            model.set_station_pose(*index, name.clone(), *pose);
        }
        let scene = Arc::new(Mutex::new(model));
        let now = move || epoch.elapsed().as_secs_f64();

        let mut subscribers = Vec::new();
        let s = scene.clone();
        subscribers.push(
            session
                .declare_subscriber(format!("{prefix}/**"))
                .callback(move |sample| {
                    let payload = sample.payload().to_bytes();
                    let key = sample.key_expr().as_str();
                    if let Err(err) = lock(&s).ingest(key, &payload, now()) {
                        tracing::debug!("view: {err}");
                    }
                })
                .await
                .map_err(|e| anyhow!("subscribing to {prefix}/**: {e}"))?,
        );
        let s = scene.clone();
        subscribers.push(
            session
                .liveliness()
                .declare_subscriber(format!("{prefix}/alive/*"))
                .history(true)
                .callback(move |sample| {
                    let alive = sample.kind() == zenoh::sample::SampleKind::Put;
                    lock(&s).liveliness(sample.key_expr().as_str(), alive, now());
                })
                .await
                .map_err(|e| anyhow!("subscribing to the liveliness tokens: {e}"))?,
        );
        // Latest poses and infos: published when they change, so a late joiner asks; the
        // station poses and infos again every second while a station has no pose (a daemon that
        // was not reachable yet at the first query, or started later).
        ask(
            session,
            &scene,
            &prefix,
            &["mote/*/pose", "base/*/info", "base/*/pose"],
            now,
        )
        .await?;
        let requery = {
            let (session, scene, prefix) = (session.clone(), scene.clone(), prefix.clone());
            tokio::spawn(async move {
                let mut interval = tokio::time::interval(Duration::from_secs(1));
                interval.tick().await;
                loop {
                    interval.tick().await;
                    if lock(&scene).needs_station_poses() {
                        let leaves = ["base/*/info", "base/*/pose"];
                        if let Err(err) = ask(&session, &scene, &prefix, &leaves, now).await {
                            tracing::debug!("view: {err}");
                        }
                    }
                }
            })
        };

        let hub = Arc::new(Hub::new());
        let ticker = {
            let (scene, hub) = (scene.clone(), hub.clone());
            let period = Duration::from_secs_f64(1.0 / options.rate_hz);
            let up = options.up;
            tokio::spawn(async move {
                let mut interval = tokio::time::interval(period);
                interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
                let mut next_table = 0.0;
                loop {
                    interval.tick().await;
                    let t = now();
                    let (scene_json, table_json) = {
                        let mut model = lock(&scene);
                        let msg = model.scene_message(t);
                        let scene_json = serde_json::to_vec(&SceneEnvelope { up, msg: &msg });
                        let table = (t >= next_table).then(|| {
                            next_table = t + 0.5;
                            let mut table = model.table_message(t);
                            table.server = Some(hub.counters.snapshot());
                            (table.seq, serde_json::to_vec(&table))
                        });
                        ((msg.seq, scene_json), table)
                    };
                    if let (seq, Ok(json)) = scene_json {
                        hub.scene.send_replace(Encoded::new(seq, json));
                    }
                    if let Some((seq, Ok(json))) = table_json {
                        hub.table.send_replace(Encoded::new(seq, json));
                    }
                }
            })
        };
        let server = tokio::spawn(server::serve(listener, hub.clone()));
        Ok(View {
            addr,
            hub,
            scene,
            tasks: vec![ticker, server, requery],
            _subscribers: subscribers,
        })
    }
}

/// Queries `<prefix>/<leaf>` for each leaf (replies go into the scene as they come).
async fn ask(
    session: &zenoh::Session,
    scene: &Arc<Mutex<Scene>>,
    prefix: &str,
    leaves: &[&str],
    now: impl Fn() -> f64 + Clone + Send + Sync + 'static,
) -> anyhow::Result<()> {
    for leaf in leaves {
        let key = format!("{prefix}/{leaf}");
        let (s, now) = (scene.clone(), now.clone());
        session
            .get(&key)
            .timeout(Duration::from_secs(5))
            .callback(move |reply| {
                if let Ok(sample) = reply.result() {
                    let payload = sample.payload().to_bytes();
                    let key = sample.key_expr().as_str();
                    let _ = lock(&s).ingest(key, &payload, now());
                }
            })
            .await
            .map_err(|e| anyhow!("querying {key}: {e}"))?;
    }
    Ok(())
}

/// The `scene` message with the page's settings beside it.
#[derive(serde::Serialize)]
struct SceneEnvelope<'a> {
    up: Up,
    #[serde(flatten)]
    msg: &'a scene::SceneMsg,
}

/// The stations of a poses file.
fn stations_of(path: &std::path::Path) -> anyhow::Result<Vec<(u8, Option<String>, StationPose)>> {
    let file = lighthouse_data::poses::read_poses_file(path)
        .with_context(|| format!("reading the poses file {}", path.display()))?;
    file.lighthouses
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let index = u8::try_from(i).map_err(|_| anyhow!("more than 256 stations"))?;
            let c = p.center_world_m;
            Ok((
                index,
                Some(p.name.clone()),
                StationPose {
                    center_m: [c.x, c.y, c.z],
                    rotation_world_to_lighthouse: p.rotation_world_to_lighthouse,
                },
            ))
        })
        .collect()
}

/// Runs `lighthouse view`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let stations = match &args.poses {
        Some(path) => stations_of(path)?,
        None => Vec::new(),
    };
    let session_options = SessionOptions {
        config_file: args.config.clone(),
        mode: args.mode.or(args.config.is_none().then_some(Mode::Peer)),
        listen: Vec::new(),
        connect: args.connect.clone(),
        multicast_scouting: (!args.connect.is_empty()).then_some(false),
        tls_ca: args.tls.ca.clone(),
        tls_cert: args.tls.cert.clone(),
        tls_key: args.tls.key.clone(),
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async move {
        let config = session_options.zenoh_config()?;
        let session = zenoh::open(config)
            .await
            .map_err(|e| anyhow!("opening the Zenoh session: {e}"))?;
        let listener = TcpListener::bind(args.listen)
            .await
            .with_context(|| format!("listening on {}", args.listen))?;
        let options = ViewOptions {
            scene: SceneConfig {
                prefix: args.prefix.clone(),
                ..SceneConfig::default()
            },
            rate_hz: args.rate,
            up: args.up,
            stations,
        };
        let view = View::start(&session, listener, options).await?;
        eprintln!("lighthouse view: http://{}/", view.addr);
        match args.seconds {
            Some(s) if s.is_finite() && s >= 0.0 => {
                tokio::select! {
                    _ = tokio::time::sleep(Duration::from_secs_f64(s)) => {}
                    _ = tokio::signal::ctrl_c() => {}
                }
            }
            _ => {
                tokio::signal::ctrl_c().await?;
            }
        }
        let c = view.hub.counters.snapshot();
        let s = lock(&view.scene).counters();
        eprintln!(
            "lighthouse view: {} samples ({} malformed), {} messages sent to {} clients, {} \
             skipped for slow clients, {} bytes",
            s.samples, s.malformed, c.sent, c.accepted, c.skipped, c.bytes
        );
        drop(view);
        session
            .close()
            .await
            .map_err(|e| anyhow!("closing the Zenoh session: {e}"))
    })
}
