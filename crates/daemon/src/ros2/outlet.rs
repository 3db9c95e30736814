//! The Zenoh side of the ROS 2 poses (`[ros2]`): the node's liveliness token, one rmw_zenoh
//! publisher per mote in the table (its data key, GID, sequence number and liveliness token)
//! and the put of each encoded pose with its attachment.
use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::anyhow;
use zenoh::Wait;
use zenoh::key_expr::KeyExpr;
use zenoh::liveliness::LivelinessToken;
use zenoh::qos::CongestionControl;

use super::{Gid, NodeIdentity};
use crate::MoteId;
use crate::config::Ros2Config;

/// The node's id in the session; the publishers' entity ids count up from 1.
const NODE_ID: u64 = 0;

/// The ROS 2 outlet of [`crate::publish::Outlets`].
///
/// Per-mote state lives only while the mote is in the table (added with the mote, removed
/// with it), so it is bounded like the table. The publisher tokens are capped like the mote
/// tokens (`zenoh.liveliness_max_keys` distinct motes over the process's life, see
/// `publish.rs`): a mote that had one keeps its entity id (so its token key, its GID) and its
/// sequence number when it comes back, and a subscriber sees one publisher that went quiet;
/// a mote beyond the cap is published without a token under a fresh entity id each time it
/// appears (a new publisher, sequence from 1), counted in `tokens_refused`.
pub(crate) struct Ros2Outlet {
    session: zenoh::Session,
    /// `<domain>/<topic_prefix>`, declared once: every data key is a suffix of it.
    prefix_ke: KeyExpr<'static>,
    topic_prefix: String,
    node: NodeIdentity,
    node_token: Mutex<Option<LivelinessToken>>,
    qos: &'static str,
    congestion: CongestionControl,
    liveliness: bool,
    max_token_keys: usize,
    publishers: Mutex<Publishers>,
    /// Poses put, puts that failed, motes left without a publisher token.
    pub(crate) published: AtomicU64,
    pub(crate) publish_errors: AtomicU64,
    pub(crate) tokens_refused: AtomicU64,
    /// Publisher tokens declared now.
    tokens: AtomicU64,
}

#[derive(Default)]
struct Publishers {
    active: HashMap<MoteId, MotePublisher>,
    /// The motes that were given a token: their entity id and next sequence number while
    /// away (at most `max_token_keys` entries).
    known: HashMap<MoteId, Known>,
    next_entity_id: u64,
}

#[derive(Clone, Copy)]
struct Known {
    entity_id: u64,
    next_sequence: i64,
}

struct MotePublisher {
    key: KeyExpr<'static>,
    gid: Gid,
    next_sequence: i64,
    token: Option<LivelinessToken>,
    /// Its entity id, when it is one of the `known` (it has a token).
    known_as: Option<u64>,
}

impl Ros2Outlet {
    /// Declares the data key prefix and the node's liveliness token. `keep_all`: the puts
    /// block (`CongestionControl::Block`), advertised as KEEP_ALL; else they drop, KEEP_LAST.
    pub(crate) async fn declare(
        session: zenoh::Session,
        config: &Ros2Config,
        liveliness: bool,
        max_token_keys: usize,
        congestion: CongestionControl,
    ) -> anyhow::Result<Ros2Outlet> {
        let topic_prefix = config.topic_prefix.trim_matches('/').to_string();
        let prefix_ke = session
            .declare_keyexpr(format!("{}/{topic_prefix}", config.domain_id))
            .await
            .map_err(|e| anyhow!("declaring the ROS 2 key prefix: {e}"))?;
        let node = NodeIdentity {
            domain: config.domain_id,
            zid: session.zid().to_string(),
            node_id: NODE_ID,
            name: config.node_name.clone(),
        };
        let node_token = session
            .liveliness()
            .declare_token(node.node_token())
            .await
            .map_err(|e| anyhow!("declaring the ROS 2 node's liveliness token: {e}"))?;
        tracing::info!(
            domain = config.domain_id,
            node = %config.node_name,
            topics = %format!("/{topic_prefix}/mote_<id>/pose"),
            "ROS 2 poses through rmw_zenoh"
        );
        Ok(Ros2Outlet {
            session,
            prefix_ke,
            topic_prefix,
            node,
            node_token: Mutex::new(Some(node_token)),
            qos: super::qos(congestion == CongestionControl::Block),

            congestion,
            liveliness,
            max_token_keys,
            publishers: Mutex::new(Publishers {
                next_entity_id: NODE_ID + 1,
                ..Publishers::default()
            }),
            published: AtomicU64::new(0),
            publish_errors: AtomicU64::new(0),
            tokens_refused: AtomicU64::new(0),
            tokens: AtomicU64::new(0),
        })
    }

    /// Makes `mote`'s publisher (and its token, within the cap) if it has none.
    pub(crate) fn add_mote(&self, mote: MoteId) -> anyhow::Result<()> {
        let mut publishers = lock(&self.publishers);
        if publishers.active.contains_key(&mote) {
            return Ok(());
        }
        let publisher = self.new_publisher(&mut publishers, mote)?;
        publishers.active.insert(mote, publisher);
        Ok(())
    }

    fn new_publisher(&self, p: &mut Publishers, mote: MoteId) -> anyhow::Result<MotePublisher> {
        let topic = super::topic(&self.topic_prefix, mote);
        let key = self
            .prefix_ke
            .join(&format!(
                "mote_{mote}/pose/{}/{}",
                super::TYPE_NAME,
                super::TYPE_HASH
            ))
            .map_err(|e| anyhow!("the ROS 2 key of mote {mote}: {e}"))?;
        let known = p.known.get(&mote).copied();
        let tokened = self.liveliness && (known.is_some() || p.known.len() < self.max_token_keys);
        let (entity_id, next_sequence) = match known {
            Some(k) => (k.entity_id, k.next_sequence),
            None => {
                let id = p.next_entity_id;
                p.next_entity_id += 1;
                (id, 1)
            }
        };
        let token_key = self.node.publisher_token(entity_id, &topic, self.qos);
        let gid = super::gid(&token_key);
        let token = if tokened {
            let token = self
                .session
                .liveliness()
                .declare_token(token_key)
                .wait()
                .map_err(|e| anyhow!("declaring the ROS 2 publisher token of mote {mote}: {e}"))?;
            p.known.insert(
                mote,
                Known {
                    entity_id,
                    next_sequence,
                },
            );
            self.tokens.fetch_add(1, Ordering::Relaxed);
            Some(token)
        } else {
            if self.liveliness {
                let refused = self.tokens_refused.fetch_add(1, Ordering::Relaxed) + 1;
                if refused.is_power_of_two() {
                    tracing::warn!(
                        mote = %mote,
                        refused,
                        max = self.max_token_keys,
                        "zenoh.liveliness_max_keys motes had a ROS 2 publisher token: none for new ones"
                    );
                }
            }
            None
        };
        Ok(MotePublisher {
            key,
            gid,
            next_sequence,
            known_as: token.is_some().then_some(entity_id),
            token,
        })
    }

    /// Drops `mote`'s publisher (undeclaring its token), keeping its entity id and sequence
    /// number if it had a token.
    pub(crate) fn remove_mote(&self, mote: MoteId) {
        let removed = {
            let mut p = lock(&self.publishers);
            let removed = p.active.remove(&mote);
            if let Some(MotePublisher {
                known_as: Some(entity_id),
                next_sequence,
                ..
            }) = &removed
            {
                p.known.insert(
                    mote,
                    Known {
                        entity_id: *entity_id,
                        next_sequence: *next_sequence,
                    },
                );
            }
            removed
        };
        if let Some(token) = removed.and_then(|r| r.token) {
            self.tokens.fetch_sub(1, Ordering::Relaxed);
            let _ = token.undeclare().wait();
        }
    }

    /// Puts `cdr` (an encoded pose of `mote`) with its attachment; false when it failed.
    pub(crate) fn pose(&self, mote: MoteId, cdr: &[u8]) -> bool {
        let next = {
            let mut p = lock(&self.publishers);
            if !p.active.contains_key(&mote) {
                // Poses follow the mote's addition; a publisher made here is a fallback.
                match self.new_publisher(&mut p, mote) {
                    Ok(publisher) => {
                        p.active.insert(mote, publisher);
                    }
                    Err(err) => {
                        tracing::debug!(mote = %mote, cause = %err, "no ROS 2 publisher");
                    }
                }
            }
            p.active.get_mut(&mote).map(|publisher| {
                let sequence = publisher.next_sequence;
                publisher.next_sequence = sequence.saturating_add(1);
                (publisher.key.clone(), publisher.gid, sequence)
            })
        };
        let put = next.is_some_and(|(key, gid, sequence)| {
            let attachment = super::attachment(sequence, unix_ns(), &gid);
            self.session
                .put(key, cdr.to_vec())
                .attachment(attachment)
                .congestion_control(self.congestion)
                .wait()
                .is_ok()
        });
        let counter = if put {
            &self.published
        } else {
            &self.publish_errors
        };
        counter.fetch_add(1, Ordering::Relaxed);
        put
    }

    /// Publisher tokens declared now.
    pub(crate) fn token_count(&self) -> u64 {
        self.tokens.load(Ordering::Relaxed)
    }

    /// Undeclares every token and the key prefix (the session is closed by the caller).
    pub(crate) async fn close(self) {
        let tokens: Vec<_> = lock(&self.publishers)
            .active
            .drain()
            .filter_map(|(_, p)| p.token)
            .collect();
        for token in tokens {
            let _ = token.undeclare().await;
        }
        let node = lock(&self.node_token).take();
        if let Some(token) = node {
            let _ = token.undeclare().await;
        }
        let _ = self.session.undeclare(self.prefix_ke).await;
    }
}

/// The source timestamp of a put: now, UNIX ns (what rmw_zenoh sends: the publish time).
fn unix_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
        .unwrap_or(0)
}

/// Locks `m`, recovering the data if a holder panicked.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}
