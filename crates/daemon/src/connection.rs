//! The daemon's Zenoh session as it comes and goes at start: opened at once in peer mode, and in
//! client mode opened again with back-off while no router answers (the sources run meanwhile;
//! what they produce is dropped and counted). Once open, Zenoh itself reconnects to the router.
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::watch;
use tracing::{info, warn};

use crate::publish::Outlets;

/// The open session's outlets (none while the session is not open yet), and the session for
/// the tasks that subscribe (the tracker's forwarded sources).
pub(crate) struct Connection {
    outlets: Mutex<Option<Arc<Outlets>>>,
    session: watch::Sender<Option<zenoh::Session>>,
}

impl Connection {
    /// No session yet.
    pub(crate) fn new() -> Connection {
        Connection {
            outlets: Mutex::new(None),
            session: watch::channel(None).0,
        }
    }

    /// The outlets, once the session is open.
    pub(crate) fn outlets(&self) -> Option<Arc<Outlets>> {
        self.outlets
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// The session is open and its outlets declared.
    pub(crate) fn set(&self, session: zenoh::Session, outlets: Arc<Outlets>) {
        *self.outlets.lock().unwrap_or_else(|p| p.into_inner()) = Some(outlets);
        self.session.send_replace(Some(session));
    }

    /// Takes the outlets back (at shutdown, to close them).
    pub(crate) fn take(&self) -> Option<Arc<Outlets>> {
        self.session.send_replace(None);
        self.outlets
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()
    }

    /// Resolves with the session once it is open (`None` if the daemon stops first).
    pub(crate) fn session(&self) -> watch::Receiver<Option<zenoh::Session>> {
        self.session.subscribe()
    }
}

/// Whether these options open a client-mode session (which needs its router at open).
pub(crate) fn is_client(options: &lighthouse_api::SessionOptions) -> bool {
    options
        .zenoh_config()
        .ok()
        .and_then(|c| c.get_json("mode").ok())
        .is_some_and(|m| m.contains("client"))
}

/// The longest one attempt to open a client session may take (a router host cut off can
/// leave a TCP connect unanswered for minutes).
const OPEN_TIMEOUT: Duration = Duration::from_secs(5);

/// Opens the session once, for at most [`OPEN_TIMEOUT`].
pub(crate) async fn open_bounded(
    options: &lighthouse_api::SessionOptions,
) -> Result<zenoh::Session, lighthouse_api::SessionConfigError> {
    match tokio::time::timeout(OPEN_TIMEOUT, options.open()).await {
        Ok(opened) => opened,
        Err(_) => Err(lighthouse_api::SessionConfigError::new(format!(
            "cannot open the zenoh session: no answer in {} s",
            OPEN_TIMEOUT.as_secs()
        ))),
    }
}

/// Opens the session, retrying with exponential back-off from `initial` to `max` (each
/// failure logged) until it opens or `stop` fires (`None`).
pub(crate) async fn open_with_retry(
    options: &lighthouse_api::SessionOptions,
    initial: Duration,
    max: Duration,
    stop: &mut watch::Receiver<bool>,
) -> Option<zenoh::Session> {
    let mut delay = initial;
    let mut attempts = 1u64;
    loop {
        tokio::select! {
            _ = stop.changed() => return None,
            _ = tokio::time::sleep(delay) => {}
        }
        if *stop.borrow() {
            return None;
        }
        attempts += 1;
        let opened = tokio::select! {
            _ = stop.changed() => return None,
            opened = open_bounded(options) => opened,
        };
        match opened {
            Ok(session) => {
                info!(attempts, "zenoh session open: connected to the router");
                return Some(session);
            }
            Err(err) => {
                delay = (delay * 2).min(max);
                warn!(
                    cause = %err,
                    attempts,
                    retry_ms = delay.as_millis() as u64,
                    "no zenoh router reachable yet: the sources keep running, retrying"
                );
            }
        }
    }
}
