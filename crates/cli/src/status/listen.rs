//! The Zenoh side of `lighthouse status`: the subscribers (status, poses, base info, the motes'
//! liveliness tokens) and the queries of one window, feeding the aggregation.
use std::time::Duration;

use anyhow::anyhow;

use super::aggregate::Aggregator;
use super::report::{Report, ReportOptions};
use super::samples::{Event, Origin};

/// Unix time now, nanoseconds.
pub fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn event_of(sample: &zenoh::sample::Sample, origin: Origin) -> Event {
    Event {
        key: sample.key_expr().as_str().to_owned(),
        origin,
        delete: sample.kind() == zenoh::sample::SampleKind::Delete,
        payload: sample.payload().to_bytes().into_owned(),
        received_unix_ns: unix_now_ns(),
    }
}

enum Incoming {
    Sample(Event),
    ErrorReply(String),
}

/// The subscribers of `lighthouse status` (daemon and gateway status, poses, mote status, base
/// info, the motes' liveliness tokens with their history), kept across windows.
pub struct Listeners {
    prefix: String,
    tx: tokio::sync::mpsc::UnboundedSender<Incoming>,
    rx: tokio::sync::mpsc::UnboundedReceiver<Incoming>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Listeners {
    /// Declares the subscribers on `session` for keys under `prefix`.
    pub async fn declare(session: &zenoh::Session, prefix: &str) -> anyhow::Result<Listeners> {
        let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
        let mut subscribers = Vec::new();
        for leaf in [
            "daemon/*/status",
            "gateway/*/status",
            "mote/*/pose",
            "mote/*/status",
            "base/*/info",
        ] {
            let key = format!("{prefix}/{leaf}");
            let tx = tx.clone();
            subscribers.push(
                session
                    .declare_subscriber(&key)
                    .callback(move |s| {
                        let _ = tx.send(Incoming::Sample(event_of(&s, Origin::Live)));
                    })
                    .await
                    .map_err(|e| anyhow!("subscribing to {key}: {e}"))?,
            );
        }
        let key = format!("{prefix}/alive/*");
        let alive_tx = tx.clone();
        subscribers.push(
            session
                .liveliness()
                .declare_subscriber(&key)
                .history(true)
                .callback(move |s| {
                    let _ = alive_tx.send(Incoming::Sample(event_of(&s, Origin::Liveliness)));
                })
                .await
                .map_err(|e| anyhow!("subscribing to the liveliness tokens {key}: {e}"))?,
        );
        Ok(Listeners {
            prefix: prefix.to_owned(),
            tx,
            rx,
            _subscribers: subscribers,
        })
    }

    /// Listens for `window`: asks the latest-pose and base-info queryables once, feeds every sample to `agg`
    /// (after [`Aggregator::begin_window`]).
    pub async fn window(
        &mut self,
        session: &zenoh::Session,
        agg: &mut Aggregator,
        window: Duration,
    ) -> anyhow::Result<()> {
        agg.begin_window(unix_now_ns());
        let deadline = tokio::time::Instant::now() + window;
        // The latest pose of every mote and the latest info of every base station (published
        // only when new or changed, so a late joiner asks).
        for leaf in ["mote/*/pose", "base/*/info"] {
            let key = format!("{}/{leaf}", self.prefix);
            let tx = self.tx.clone();
            session
                .get(&key)
                .timeout(window)
                .callback(move |reply| {
                    let _ = tx.send(match reply.result() {
                        Ok(sample) => Incoming::Sample(event_of(sample, Origin::Query)),
                        Err(err) => Incoming::ErrorReply(
                            String::from_utf8_lossy(&err.payload().to_bytes()).into(),
                        ),
                    });
                })
                .await
                .map_err(|e| anyhow!("querying {key}: {e}"))?;
        }
        while let Ok(Some(incoming)) = tokio::time::timeout_at(deadline, self.rx.recv()).await {
            match incoming {
                Incoming::Sample(event) => agg.ingest(event),
                Incoming::ErrorReply(what) => agg.error_reply(&what),
            }
        }
        Ok(())
    }
}

/// The window as a duration: a positive number of seconds, at most a day.
pub fn window_duration(seconds: f64) -> anyhow::Result<Duration> {
    if !(seconds > 0.0 && seconds <= 86_400.0) {
        anyhow::bail!(
            "the window must be a positive number of seconds (at most 86400), not {seconds}"
        );
    }
    Ok(Duration::from_secs_f64(seconds))
}

/// Listens one window on an open `session` and returns the report (the one-shot mode, and what
/// the end-to-end test calls).
pub async fn observe(
    session: &zenoh::Session,
    prefix: &str,
    options: &ReportOptions,
) -> anyhow::Result<Report> {
    let mut listeners = Listeners::declare(session, prefix).await?;
    let mut agg = Aggregator::new(prefix, unix_now_ns());
    listeners
        .window(session, &mut agg, window_duration(options.window_s)?)
        .await?;
    Ok(agg.report(unix_now_ns(), options))
}
