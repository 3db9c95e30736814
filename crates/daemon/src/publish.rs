//! Zenoh side of the daemon: the session (peer with scouting by default, or a json5 file,
//! listen/connect endpoints), per-mote publishers of poses, angles and mote status
//! (`CongestionControl::Drop` for live sources, so a slow subscriber never stalls the reader;
//! `Block` for replays, so none is lost: `[zenoh] congestion`), liveliness tokens, the
//! latest-pose queryable, the base-station info publishers and their latest-info queryable,
//! and the status publishers.
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use anyhow::{Context, anyhow};
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::key_expr::KeyExpr;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::query::Queryable;

use crate::config::{ZenohConfig, ZenohMode};
use crate::daemon::Shared;
use crate::{MoteId, keys};

/// Builds the zenoh session config from the daemon config.
pub(crate) fn zenoh_config(config: &ZenohConfig) -> anyhow::Result<zenoh::Config> {
    let mut zc = match &config.config_file {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| anyhow!("zenoh config file {}: {e}", path.display()))?,
        None => zenoh::Config::default(),
    };
    let mut set = |key: &str, value: String| {
        zc.insert_json5(key, &value)
            .map_err(|e| anyhow!("zenoh config `{key}` = {value}: {e}"))
    };
    let mode = config
        .mode
        .or(config.config_file.is_none().then_some(ZenohMode::Peer));
    if let Some(mode) = mode {
        let mode = match mode {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
        };
        set("mode", format!("{mode:?}"))?;
    }
    if !config.listen.is_empty() {
        set("listen/endpoints", serde_json::to_string(&config.listen)?)?;
    }
    if !config.connect.is_empty() {
        set("connect/endpoints", serde_json::to_string(&config.connect)?)?;
    }
    let scouting = config
        .multicast_scouting
        .or(config.config_file.is_none().then_some(true));
    if let Some(on) = scouting {
        set("scouting/multicast/enabled", on.to_string())?;
    }
    Ok(zc)
}

/// Opens the session.
pub(crate) async fn open(config: &ZenohConfig) -> anyhow::Result<zenoh::Session> {
    let zc = zenoh_config(config)?;
    zenoh::open(zc)
        .await
        .map_err(|e| anyhow!("cannot open the zenoh session: {e}"))
}

/// A mote's declared publishers and token.
struct MoteOutlets {
    pose: Publisher<'static>,
    status: Publisher<'static>,
    angles: Option<Publisher<'static>>,
    token: Option<LivelinessToken>,
}

/// What the engine publishes with.
pub(crate) struct Outlets {
    session: zenoh::Session,
    prefix: String,
    publish_angles: bool,
    liveliness: bool,
    motes: HashMap<MoteId, MoteOutlets>,
    daemon_status: Publisher<'static>,
    gateway_status: Vec<Publisher<'static>>,
    /// `<prefix>/base/<index>/info`, declared when the first block of that index comes.
    base_info: HashMap<u8, Publisher<'static>>,
    queryable: Option<Queryable<()>>,
    base_queryable: Option<Queryable<()>>,
    /// Congestion control of every publisher ([`crate::config::Congestion`]).
    congestion: CongestionControl,
}

impl Outlets {
    /// Declares the status publishers and the latest-pose queryable.
    pub(crate) async fn declare(
        session: zenoh::Session,
        config: &ZenohConfig,
        daemon_id: &str,
        gateway_names: &[String],
        shared: Arc<Shared>,
        block: bool,
    ) -> anyhow::Result<Outlets> {
        let prefix = config.key_prefix.clone();
        let congestion = if block {
            CongestionControl::Block
        } else {
            CongestionControl::Drop
        };
        let status = |key: String| {
            session
                .declare_publisher(key)
                .encoding(Encoding::APPLICATION_JSON)
                .congestion_control(congestion)
        };
        let daemon_status = status(keys::daemon_status(&prefix, daemon_id))
            .await
            .map_err(|e| anyhow!("declaring the daemon status publisher: {e}"))?;
        let mut gateway_status = Vec::new();
        for name in gateway_names {
            gateway_status.push(
                status(keys::gateway_status(&prefix, name))
                    .await
                    .map_err(|e| anyhow!("declaring a gateway status publisher: {e}"))?,
            );
        }
        let query_prefix = prefix.clone();
        let pose_shared = shared.clone();
        let queryable = session
            .declare_queryable(keys::all_poses(&prefix))
            .callback(move |query| answer_query(&pose_shared, &query_prefix, &query))
            .await
            .map_err(|e| anyhow!("declaring the pose queryable: {e}"))?;
        let query_prefix = prefix.clone();
        let base_queryable = session
            .declare_queryable(keys::all_base_infos(&prefix))
            .callback(move |query| answer_base_query(&shared, &query_prefix, &query))
            .await
            .map_err(|e| anyhow!("declaring the base-station info queryable: {e}"))?;
        Ok(Outlets {
            session,
            prefix,
            publish_angles: config.publish_angles,
            liveliness: config.liveliness,
            motes: HashMap::new(),
            daemon_status,
            gateway_status,
            base_info: HashMap::new(),
            queryable: Some(queryable),
            base_queryable: Some(base_queryable),
            congestion,
        })
    }

    /// Declares a new mote's publishers and liveliness token.
    pub(crate) fn add_mote(&mut self, mote: MoteId) -> anyhow::Result<()> {
        let declare = |key: String| {
            self.session
                .declare_publisher(key)
                .encoding(Encoding::APPLICATION_JSON)
                .congestion_control(self.congestion)
                .wait()
                .map_err(|e| anyhow!("declaring a publisher for mote {mote}: {e}"))
        };
        let pose = declare(keys::pose(&self.prefix, mote))?;
        let status = declare(keys::mote_status(&self.prefix, mote))?;
        let angles = if self.publish_angles {
            Some(declare(keys::angles(&self.prefix, mote))?)
        } else {
            None
        };
        let token = if self.liveliness {
            Some(
                self.session
                    .liveliness()
                    .declare_token(keys::alive(&self.prefix, mote))
                    .wait()
                    .map_err(|e| anyhow!("declaring the liveliness token of mote {mote}: {e}"))?,
            )
        } else {
            None
        };
        self.motes.insert(
            mote,
            MoteOutlets {
                pose,
                status,
                angles,
                token,
            },
        );
        Ok(())
    }

    /// Undeclares a mote's publishers and token.
    pub(crate) fn remove_mote(&mut self, mote: MoteId) {
        if let Some(outlets) = self.motes.remove(&mote) {
            undeclare_mote(outlets);
        }
    }

    /// Puts a pose sample; false when the put failed.
    pub(crate) fn pose(&self, mote: MoteId, json: &[u8]) -> bool {
        match self.motes.get(&mote) {
            Some(o) => o.pose.put(json.to_vec()).wait().is_ok(),
            None => false,
        }
    }

    /// Puts a mote status sample; false when the put failed.
    pub(crate) fn mote_status(&self, mote: MoteId, json: &[u8]) -> bool {
        match self.motes.get(&mote) {
            Some(o) => o.status.put(json.to_vec()).wait().is_ok(),
            None => false,
        }
    }

    /// Puts an angles sample; false when the put failed.
    pub(crate) fn angles(&self, mote: MoteId, json: &[u8]) -> bool {
        match self.motes.get(&mote).and_then(|o| o.angles.as_ref()) {
            Some(p) => p.put(json.to_vec()).wait().is_ok(),
            None => false,
        }
    }

    /// Puts a base station's info sample (declaring its publisher the first time); false when
    /// the put failed.
    pub(crate) fn station_info(&mut self, lighthouse: u8, json: &[u8]) -> bool {
        if !self.base_info.contains_key(&lighthouse) {
            match self
                .session
                .declare_publisher(keys::base_info(&self.prefix, lighthouse))
                .encoding(Encoding::APPLICATION_JSON)
                .congestion_control(self.congestion)
                .wait()
            {
                Ok(p) => {
                    self.base_info.insert(lighthouse, p);
                }
                Err(e) => {
                    tracing::warn!(lighthouse, cause = %e, "cannot declare the base info publisher");
                    return false;
                }
            }
        }
        match self.base_info.get(&lighthouse) {
            Some(p) => p.put(json.to_vec()).wait().is_ok(),
            None => false,
        }
    }

    /// Puts the status samples.
    pub(crate) fn status(&self, daemon: &[u8], gateways: &[Vec<u8>]) -> (u64, u64) {
        let (mut ok, mut failed) = (0, 0);
        let mut count = |r: zenoh::Result<()>| if r.is_ok() { ok += 1 } else { failed += 1 };
        count(self.daemon_status.put(daemon.to_vec()).wait());
        for (p, json) in self.gateway_status.iter().zip(gateways) {
            count(p.put(json.clone()).wait());
        }
        (ok, failed)
    }

    /// Undeclares everything and closes the session.
    pub(crate) async fn close(mut self) -> anyhow::Result<()> {
        for (_, outlets) in self.motes.drain() {
            undeclare_mote(outlets);
        }
        if let Some(q) = self.queryable.take() {
            let _ = q.undeclare().await;
        }
        if let Some(q) = self.base_queryable.take() {
            let _ = q.undeclare().await;
        }
        for (_, p) in self.base_info.drain() {
            let _ = p.undeclare().await;
        }
        let _ = self.daemon_status.undeclare().await;
        for p in self.gateway_status.drain(..) {
            let _ = p.undeclare().await;
        }
        self.session
            .close()
            .await
            .map_err(|e| anyhow!("closing the zenoh session: {e}"))
            .context("shutdown")
    }
}

fn undeclare_mote(outlets: MoteOutlets) {
    if let Some(token) = outlets.token {
        let _ = token.undeclare().wait();
    }
    let _ = outlets.pose.undeclare().wait();
    let _ = outlets.status.undeclare().wait();
    if let Some(a) = outlets.angles {
        let _ = a.undeclare().wait();
    }
}

/// Answers a query with the latest pose of every mote whose pose key it matches.
fn answer_query(shared: &Shared, prefix: &str, query: &zenoh::query::Query) {
    answer(shared, query, |pipeline, wanted| {
        pipeline
            .motes()
            .filter_map(|mote| {
                let key = keys::pose(prefix, mote);
                wanted(&key).then_some(())?;
                Some((key, pipeline.latest_pose_json(mote)?))
            })
            .collect()
    });
}

/// Answers a query with the latest info block of every base station whose info key it
/// matches.
fn answer_base_query(shared: &Shared, prefix: &str, query: &zenoh::query::Query) {
    answer(shared, query, |pipeline, wanted| {
        pipeline
            .station_lighthouses()
            .filter_map(|lighthouse| {
                let key = keys::base_info(prefix, lighthouse);
                wanted(&key).then_some(())?;
                Some((key, pipeline.station_info_json(lighthouse)?))
            })
            .collect()
    });
}

/// Counts `query` and answers it with the `(key, JSON)` replies `build` makes under the
/// pipeline lock (given a test of whether the query wants a key); the replies are sent after the
/// lock is released.
fn answer(
    shared: &Shared,
    query: &zenoh::query::Query,
    build: impl FnOnce(&crate::Pipeline, &dyn Fn(&str) -> bool) -> Vec<(String, Vec<u8>)>,
) {
    shared.queries.fetch_add(1, Ordering::Relaxed);
    let wanted = query.key_expr().clone();
    let wants = |key: &str| KeyExpr::try_from(key).is_ok_and(|ke| wanted.intersects(&ke));
    let replies = {
        let Ok(pipeline) = shared.pipeline.lock() else {
            return;
        };
        build(&pipeline, &wants)
    };
    for (key, json) in replies {
        let _ = query
            .reply(key, json)
            .encoding(Encoding::APPLICATION_JSON)
            .wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_zenoh_files_and_the_toml_keys_make_valid_configs() {
        let deploy = concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/");
        for file in ["lighthoused-client.json5", "zenohd.json5"] {
            let config = ZenohConfig {
                config_file: Some(format!("{deploy}{file}").into()),
                ..ZenohConfig::default()
            };
            let zc = zenoh_config(&config).unwrap_or_else(|e| panic!("{file}: {e:#}"));
            assert!(
                zc.get_json("mode")
                    .unwrap()
                    .contains(if file.starts_with("zenohd") {
                        "router"
                    } else {
                        "client"
                    })
            );
        }
        let config = ZenohConfig {
            mode: Some(ZenohMode::Client),
            connect: vec!["tcp/127.0.0.1:7447".into()],
            listen: vec!["tcp/127.0.0.1:0".into()],
            multicast_scouting: Some(false),
            ..ZenohConfig::default()
        };
        let zc = zenoh_config(&config).unwrap();
        assert!(zc.get_json("mode").unwrap().contains("client"));
        assert!(
            zc.get_json("connect/endpoints")
                .unwrap()
                .contains("tcp/127.0.0.1:7447")
        );
        assert_eq!(zc.get_json("scouting/multicast/enabled").unwrap(), "false");
        // A bad endpoint is a startup error, not a panic.
        let bad = ZenohConfig {
            connect: vec!["nonsense".into()],
            ..ZenohConfig::default()
        };
        assert!(zenoh_config(&bad).is_err());
    }
}
