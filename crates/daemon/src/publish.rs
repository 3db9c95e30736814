//! Zenoh side of the daemon: the session (peer with scouting by default, or a json5 file,
//! listen/connect endpoints), keyed puts of every mote's poses, angles and status on one
//! declared prefix
//! (`CongestionControl::Drop` for live sources, so a slow subscriber never stalls the reader;
//! `Block` for replays, so none is lost: `[zenoh] congestion`), liveliness tokens, the
//! latest-pose queryable, the base-station info publishers and their latest-info queryable,
//! the base-station poses and their queryable, the status publishers, and with `[ros2]` the
//! ROS 2 outlet (`ros2/outlet.rs`).
use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};

use anyhow::{Context, anyhow};
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::key_expr::KeyExpr;
use zenoh::liveliness::LivelinessToken;
use zenoh::qos::CongestionControl;
use zenoh::query::Queryable;

use crate::config::{Ros2Config, ZenohConfig};
use crate::ros2::outlet::Ros2Outlet;
use crate::state::State;
use crate::{MoteId, keys};

/// What the engine and the housekeeping task publish with (shared behind an `Arc`).
///
/// Per-mote samples are keyed puts on two key expressions declared once at start
/// (`<prefix>/mote` and `<prefix>/base`), never per-mote publishers: Zenoh 1.10 gives every
/// declared key expression (each `declare_publisher` declares one) an id from a 16-bit counter
/// that is never reused (`zenoh/src/api/session.rs`: `expr_id_counter: AtomicExprId`, "@TODO:
/// manage rollover and uniqueness"; `ExprId = u16` in `zenoh-protocol`), and it looks up an
/// existing declaration by a linear scan of all of them (`declare_prefix`). After ~65 k
/// declarations the ids wrap, collide with live ones and the subscribers drop the samples
/// ("Received Data for unknown expr_id"); before that, each new mote costs time that grows with
/// the table. A put on `prefix.join("<id>/pose")` carries the declared prefix's id and the
/// suffix, so it costs no declaration at all.
///
/// The only per-mote Zenoh entity is the liveliness token (a 32-bit entity id). But Zenoh 1.10
/// routes a token to a remote face with a per-face key mapping (`Resource::decl_key` in
/// `net/routing/dispatcher/resource.rs`) that is never released when the token goes, picked by
/// a linear scan for a free 16-bit id (`FaceState::get_next_local_id`): each *distinct* token
/// key costs memory for the process's life, time linear in the keys before it, and past 65,535
/// the ids run out. A mote that leaves and comes back reuses its key (measured: 6,000
/// appearances of 100 addresses 0.5 s, of 6,000 addresses 16.6 s). So tokens are declared for
/// at most `zenoh.liveliness_max_keys` distinct motes; later new ones are tracked and
/// published without a token (counted, logged once).
pub(crate) struct Outlets {
    session: zenoh::Session,
    /// `<prefix>/mote`, declared once.
    motes_ke: KeyExpr<'static>,
    /// `<prefix>/base`, declared once.
    base_ke: KeyExpr<'static>,
    prefix: String,
    liveliness: bool,
    tokens: Mutex<HashMap<MoteId, LivelinessToken>>,
    /// Every mote a token was ever declared for, and how many may be.
    token_keys: Mutex<std::collections::HashSet<MoteId>>,
    max_token_keys: usize,
    /// New motes left without a token because of `max_token_keys`.
    pub(crate) tokens_refused: std::sync::atomic::AtomicU64,
    daemon_status: KeyExpr<'static>,
    gateway_status: Vec<KeyExpr<'static>>,
    queryables: Mutex<Vec<Queryable<()>>>,
    /// Congestion control of every put ([`crate::config::Congestion`]).
    congestion: CongestionControl,
    /// `[ros2]`: the poses also as ROS 2 messages.
    ros2: Option<Ros2Outlet>,
}

impl Outlets {
    /// Declares the two key prefixes, the status publishers and the queryables.
    pub(crate) async fn declare(
        session: zenoh::Session,
        config: &ZenohConfig,
        daemon_id: &str,
        gateway_names: &[String],
        shared: Arc<State>,
        block: bool,
        ros2: Option<&Ros2Config>,
    ) -> anyhow::Result<Outlets> {
        let prefix = config.key_prefix.clone();
        let congestion = if block {
            CongestionControl::Block
        } else {
            CongestionControl::Drop
        };
        let motes_ke = session
            .declare_keyexpr(format!("{prefix}/mote"))
            .await
            .map_err(|e| anyhow!("declaring the mote key prefix: {e}"))?;
        let base_ke = session
            .declare_keyexpr(format!("{prefix}/base"))
            .await
            .map_err(|e| anyhow!("declaring the base key prefix: {e}"))?;
        // Status keys are declared as key expressions, not publishers: see [`Outlets::status`].
        let status = |key: String| session.declare_keyexpr(key);
        let daemon_status = status(keys::daemon_status(&prefix, daemon_id))
            .await
            .map_err(|e| anyhow!("declaring the daemon status key: {e}"))?;
        let mut gateway_status = Vec::new();
        for name in gateway_names {
            gateway_status.push(
                status(keys::gateway_status(&prefix, name))
                    .await
                    .map_err(|e| anyhow!("declaring a gateway status key: {e}"))?,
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
        let info_shared = shared.clone();
        let base_queryable = session
            .declare_queryable(keys::all_base_infos(&prefix))
            .callback(move |query| answer_base_query(&info_shared, &query_prefix, &query))
            .await
            .map_err(|e| anyhow!("declaring the base-station info queryable: {e}"))?;
        let station_pose_queryable = declare_station_pose_queryable(&session, &prefix, shared)
            .await
            .map_err(|e| anyhow!("declaring the base-station pose queryable: {e}"))?;
        let ros2 = match ros2 {
            Some(r) => Some(
                Ros2Outlet::declare(
                    session.clone(),
                    r,
                    config.liveliness,
                    config.liveliness_max_keys,
                    congestion,
                )
                .await?,
            ),
            None => None,
        };
        Ok(Outlets {
            session,
            motes_ke,
            base_ke,
            prefix,
            liveliness: config.liveliness,
            tokens: Mutex::new(HashMap::new()),
            token_keys: Mutex::new(std::collections::HashSet::new()),
            max_token_keys: config.liveliness_max_keys,
            tokens_refused: std::sync::atomic::AtomicU64::new(0),
            daemon_status,
            gateway_status,
            queryables: Mutex::new(vec![queryable, base_queryable, station_pose_queryable]),
            congestion,
            ros2,
        })
    }

    /// Declares a new mote's liveliness token (its samples need no declaration), and with
    /// `[ros2]` makes its ROS 2 publisher.
    pub(crate) fn add_mote(&self, mote: MoteId) -> anyhow::Result<()> {
        let ros2 = self.ros2.as_ref().map_or(Ok(()), |r| r.add_mote(mote));
        self.add_mote_token(mote)?;
        ros2
    }

    fn add_mote_token(&self, mote: MoteId) -> anyhow::Result<()> {
        if !self.liveliness {
            return Ok(());
        }
        {
            let mut keys = lock(&self.token_keys);
            if !keys.contains(&mote) {
                if keys.len() >= self.max_token_keys {
                    let refused = self.tokens_refused.fetch_add(1, Ordering::Relaxed) + 1;
                    if refused.is_power_of_two() {
                        tracing::warn!(
                            mote = %mote,
                            refused,
                            max = self.max_token_keys,
                            "zenoh.liveliness_max_keys distinct motes had a token: no token for new ones"
                        );
                    }
                    return Ok(());
                }
                keys.insert(mote);
            }
        }
        let token = self
            .session
            .liveliness()
            .declare_token(keys::alive(&self.prefix, mote))
            .wait()
            .map_err(|e| anyhow!("declaring the liveliness token of mote {mote}: {e}"))?;
        if let Some(old) = lock(&self.tokens).insert(mote, token) {
            let _ = old.undeclare().wait();
        }
        Ok(())
    }

    /// Undeclares a mote's liveliness token (and drops its ROS 2 publisher).
    pub(crate) fn remove_mote(&self, mote: MoteId) {
        if let Some(r) = &self.ros2 {
            r.remove_mote(mote);
        }
        let token = lock(&self.tokens).remove(&mote);
        if let Some(token) = token {
            let _ = token.undeclare().wait();
        }
    }

    /// How many liveliness tokens are declared now.
    pub(crate) fn token_count(&self) -> usize {
        lock(&self.tokens).len()
    }

    /// Puts `json` on `<prefix>/<under>/<suffix>` (a keyed put on a declared prefix).
    fn put(&self, under: &KeyExpr<'static>, suffix: std::fmt::Arguments<'_>, json: &[u8]) -> bool {
        let mut text = String::with_capacity(24);
        let _ = std::fmt::Write::write_fmt(&mut text, suffix);
        let Ok(key) = under.join(&text) else {
            return false;
        };
        self.session
            .put(key, json.to_vec())
            .encoding(Encoding::APPLICATION_JSON)
            .congestion_control(self.congestion)
            .wait()
            .is_ok()
    }

    /// Puts a pose sample; false when the put failed.
    pub(crate) fn pose(&self, mote: MoteId, json: &[u8]) -> bool {
        self.put(&self.motes_ke, format_args!("{mote}/pose"), json)
    }

    /// Puts an encoded ROS 2 pose ([`crate::ros2::encode_pose`]) of `mote` with its attachment
    /// (counted in [`Outlets::ros2_stats`]); nothing when `[ros2]` is off.
    pub(crate) fn ros2_pose(&self, mote: MoteId, cdr: &[u8]) {
        if let Some(r) = &self.ros2 {
            r.pose(mote, cdr);
        }
    }

    /// The session's id as rmw_zenoh writes it in tokens.
    #[cfg(test)]
    pub(crate) fn session_zid(&self) -> String {
        self.session.zid().to_string()
    }

    /// The ROS 2 outlet's counters; `None` when `[ros2]` is off.
    pub(crate) fn ros2_stats(&self) -> Option<lighthouse_api::Ros2Stats> {
        self.ros2.as_ref().map(|r| lighthouse_api::Ros2Stats {
            published: r.published.load(Ordering::Relaxed),
            publish_errors: r.publish_errors.load(Ordering::Relaxed),
            publisher_tokens: r.token_count(),
            tokens_refused: r.tokens_refused.load(Ordering::Relaxed),
        })
    }

    /// Puts a mote status sample; false when the put failed.
    pub(crate) fn mote_status(&self, mote: MoteId, json: &[u8]) -> bool {
        self.put(&self.motes_ke, format_args!("{mote}/status"), json)
    }

    /// Puts a measurement (the engine's sink encodes one only when [`Self::publishes_angles`]);
    /// false when the put failed.
    pub(crate) fn angles(&self, mote: MoteId, json: &[u8]) -> bool {
        self.put(&self.motes_ke, format_args!("{mote}/angles"), json)
    }

    /// Puts a base station's info sample; false when the put failed.
    pub(crate) fn station_info(&self, lighthouse: u8, json: &[u8]) -> bool {
        self.put(&self.base_ke, format_args!("{lighthouse}/info"), json)
    }

    /// Puts a base station's pose sample; false when the put failed.
    pub(crate) fn station_pose(&self, lighthouse: u8, json: &[u8]) -> bool {
        self.put(&self.base_ke, format_args!("{lighthouse}/pose"), json)
    }

    /// Puts the status samples. On the session, not through declared publishers: a declared
    /// publisher in a client filters on the writer's side by the subscribers the router
    /// declared to it, and under load a router was seen to stop declaring late joiners (a
    /// viewer host's subscriber), so the statuses never left the tracker (netns tests). A
    /// session put always goes to the router, which routes by its own table.
    pub(crate) fn status(&self, daemon: &[u8], gateways: &[Vec<u8>]) -> (u64, u64) {
        let (mut ok, mut failed) = (0, 0);
        let mut count = |r: zenoh::Result<()>| if r.is_ok() { ok += 1 } else { failed += 1 };
        let put = |key: &KeyExpr<'static>, json: &[u8]| {
            self.session
                .put(key, json.to_vec())
                .encoding(Encoding::APPLICATION_JSON)
                .congestion_control(self.congestion)
                .wait()
        };
        count(put(&self.daemon_status, daemon));
        for (p, json) in self.gateway_status.iter().zip(gateways) {
            count(put(p, json));
        }
        (ok, failed)
    }

    /// Undeclares everything and closes the session.
    pub(crate) async fn close(self) -> anyhow::Result<()> {
        let tokens: Vec<_> = lock(&self.tokens).drain().map(|(_, t)| t).collect();
        for token in tokens {
            let _ = token.undeclare().await;
        }
        let queryables: Vec<_> = lock(&self.queryables).drain(..).collect();
        for q in queryables {
            let _ = q.undeclare().await;
        }
        let _ = self.session.undeclare(self.daemon_status).await;
        for key in self.gateway_status {
            let _ = self.session.undeclare(key).await;
        }
        if let Some(r) = self.ros2 {
            r.close().await;
        }
        let _ = self.session.undeclare(self.motes_ke).await;
        let _ = self.session.undeclare(self.base_ke).await;
        self.session
            .close()
            .await
            .map_err(|e| anyhow!("closing the zenoh session: {e}"))
            .context("shutdown")
    }
}

/// Locks `m`, recovering the data if a holder panicked.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Answers a query with the latest pose of every mote whose pose key it matches.
fn answer_query(shared: &State, prefix: &str, query: &zenoh::query::Query) {
    answer(shared, query, |pipeline, wanted| {
        pipeline
            .motes()
            .filter_map(|mote| {
                let key = keys::pose(prefix, mote);
                wanted(&key).then_some(())?;
                Some((key, crate::encode::pose_json(&pipeline.latest_pose(mote)?)))
            })
            .collect()
    });
}

/// Answers a query with the latest info block of every base station whose info key it
/// matches.
fn answer_base_query(shared: &State, prefix: &str, query: &zenoh::query::Query) {
    answer(shared, query, |pipeline, wanted| {
        pipeline
            .station_lighthouses()
            .filter_map(|lighthouse| {
                let key = keys::base_info(prefix, lighthouse);
                wanted(&key).then_some(())?;
                Some((
                    key,
                    serde_json::to_vec(&pipeline.station_info(lighthouse)?).ok()?,
                ))
            })
            .collect()
    });
}

/// The queryable on `<prefix>/base/*/pose`: every matching station's pose.
async fn declare_station_pose_queryable(
    session: &zenoh::Session,
    prefix: &str,
    shared: Arc<State>,
) -> zenoh::Result<Queryable<()>> {
    let query_prefix = prefix.to_string();
    session
        .declare_queryable(keys::all_base_poses(prefix))
        .callback(move |query| {
            answer(&shared, &query, |pipeline, wanted| {
                pipeline
                    .station_poses()
                    .iter()
                    .filter_map(|sample| {
                        let key = keys::base_pose(&query_prefix, sample.lighthouse);
                        wanted(&key).then_some(())?;
                        Some((key, serde_json::to_vec(sample).ok()?))
                    })
                    .collect()
            })
        })
        .await
}

/// Counts `query` and answers it with the `(key, JSON)` replies `build` makes under the
/// pipeline lock (given a test of whether the query wants a key); the replies are sent after the
/// lock is released.
fn answer(
    shared: &State,
    query: &zenoh::query::Query,
    build: impl FnOnce(&crate::Pipeline, &dyn Fn(&str) -> bool) -> Vec<(String, Vec<u8>)>,
) {
    shared.count_query();
    let wanted = query.key_expr().clone();
    let wants = |key: &str| KeyExpr::try_from(key).is_ok_and(|ke| wanted.intersects(&ke));
    let replies = { build(&shared.pipeline(), &wants) };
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
    use crate::config::ZenohMode;

    #[test]
    fn the_shipped_zenoh_files_and_the_toml_keys_make_valid_configs() {
        let deploy = concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/");
        for file in ["lighthoused-client.json5", "zenohd.json5"] {
            let config = ZenohConfig {
                config_file: Some(format!("{deploy}{file}").into()),
                ..ZenohConfig::default()
            };
            let zc = config
                .session()
                .zenoh_config()
                .unwrap_or_else(|e| panic!("{file}: {e:#}"));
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
        let zc = config.session().zenoh_config().unwrap();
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
        assert!(bad.session().zenoh_config().is_err());
    }
}
