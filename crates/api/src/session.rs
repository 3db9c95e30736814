//! The one builder of a Zenoh session configuration, shared by `lighthoused` and the
//! `lighthouse` CLI (`sub`, `status`): a json5 file as the base (or Zenoh's defaults) and the
//! options given explicitly on top.
use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// Zenoh session mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Peer (default): talks to other peers directly, found by scouting or `connect`.
    Peer,
    /// Client of a `zenohd` router given in `connect` (multi-host deployments).
    Client,
}

impl Mode {
    /// The name Zenoh's configuration uses.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
        }
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Mode {
    type Err = String;

    fn from_str(text: &str) -> Result<Mode, String> {
        match text {
            "peer" => Ok(Mode::Peer),
            "client" => Ok(Mode::Client),
            _ => Err(format!("{text:?} is not a zenoh mode (peer or client)")),
        }
    }
}

/// How to open a Zenoh session.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SessionOptions {
    /// A zenoh json5 config file: when set it is the base and the fields below override it
    /// only when given explicitly (`listen`/`connect` non-empty, `mode`/`multicast_scouting`
    /// set); without a file the base is Zenoh's default with mode peer and multicast scouting
    /// on.
    pub config_file: Option<PathBuf>,
    /// `peer` or `client`.
    pub mode: Option<Mode>,
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to, e.g. `tcp/router.example:7447`.
    pub connect: Vec<String>,
    /// Multicast scouting.
    pub multicast_scouting: Option<bool>,
    /// TLS: the CA certificate (PEM) that signed the router's certificate
    /// (`transport/link/tls/root_ca_certificate`), for `tls/...` endpoints.
    pub tls_ca: Option<PathBuf>,
    /// TLS: this client's certificate (PEM) for mutual TLS (`connect_certificate`; with
    /// `tls_key` it also sets `enable_mtls`).
    pub tls_cert: Option<PathBuf>,
    /// TLS: this client's private key (PEM, `connect_private_key`).
    pub tls_key: Option<PathBuf>,
}

/// A configuration Zenoh refused (a file that does not load, an endpoint that does not parse).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SessionConfigError(String);

impl fmt::Display for SessionConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for SessionConfigError {}

impl SessionConfigError {
    /// An error with this message.
    pub fn new(message: impl Into<String>) -> SessionConfigError {
        SessionConfigError(message.into())
    }
}

impl SessionOptions {
    /// The Zenoh configuration.
    pub fn zenoh_config(&self) -> Result<zenoh::Config, SessionConfigError> {
        let mut zc = match &self.config_file {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| {
                SessionConfigError(format!("zenoh config file {}: {e}", path.display()))
            })?,
            None => zenoh::Config::default(),
        };
        let mut set = |key: &str, value: String| {
            zc.insert_json5(key, &value)
                .map_err(|e| SessionConfigError(format!("zenoh config `{key}` = {value}: {e}")))
        };
        let defaults = self.config_file.is_none();
        if let Some(mode) = self.mode.or(defaults.then_some(Mode::Peer)) {
            set("mode", format!("{:?}", mode.as_str()))?;
        }
        let list = |endpoints: &[String]| serde_json::to_string(endpoints).expect("strings");
        if !self.listen.is_empty() {
            set("listen/endpoints", list(&self.listen))?;
        }
        if !self.connect.is_empty() {
            set("connect/endpoints", list(&self.connect))?;
        }
        if let Some(on) = self.multicast_scouting.or(defaults.then_some(true)) {
            set("scouting/multicast/enabled", on.to_string())?;
        }
        let path = |p: &PathBuf| serde_json::to_string(&p.to_string_lossy()).expect("a string");
        if let Some(ca) = &self.tls_ca {
            set("transport/link/tls/root_ca_certificate", path(ca))?;
        }
        match (&self.tls_cert, &self.tls_key) {
            (Some(cert), Some(key)) => {
                set("transport/link/tls/connect_certificate", path(cert))?;
                set("transport/link/tls/connect_private_key", path(key))?;
                set("transport/link/tls/enable_mtls", "true".into())?;
            }
            (None, None) => {}
            _ => {
                return Err(SessionConfigError(
                    "a TLS client certificate needs both its certificate and its key".into(),
                ));
            }
        }
        Ok(zc)
    }

    /// Opens the session.
    pub async fn open(&self) -> Result<zenoh::Session, SessionConfigError> {
        zenoh::open(self.zenoh_config()?)
            .await
            .map_err(|e| SessionConfigError(format!("cannot open the zenoh session: {e}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn explicit_options_override_the_defaults() {
        let zc = SessionOptions::default().zenoh_config().unwrap();
        assert!(zc.get_json("mode").unwrap().contains("peer"));
        assert_eq!(zc.get_json("scouting/multicast/enabled").unwrap(), "true");
        let zc = SessionOptions {
            mode: Some(Mode::Client),
            connect: vec!["tcp/127.0.0.1:7447".into()],
            listen: vec!["tcp/127.0.0.1:0".into()],
            multicast_scouting: Some(false),
            ..SessionOptions::default()
        }
        .zenoh_config()
        .unwrap();
        assert!(zc.get_json("mode").unwrap().contains("client"));
        assert!(
            zc.get_json("connect/endpoints")
                .unwrap()
                .contains("tcp/127.0.0.1:7447")
        );
        assert!(
            zc.get_json("listen/endpoints")
                .unwrap()
                .contains("tcp/127.0.0.1:0")
        );
        assert_eq!(zc.get_json("scouting/multicast/enabled").unwrap(), "false");
        let zc = SessionOptions {
            tls_ca: Some("/etc/lighthouse/ca.pem".into()),
            tls_cert: Some("/etc/lighthouse/viewer.pem".into()),
            tls_key: Some("/etc/lighthouse/viewer.key".into()),
            ..SessionOptions::default()
        }
        .zenoh_config()
        .unwrap();
        let tls = zc.get_json("transport/link/tls").unwrap();
        assert!(tls.contains("/etc/lighthouse/ca.pem"), "{tls}");
        assert!(tls.contains("/etc/lighthouse/viewer.key"), "{tls}");
        assert_eq!(
            zc.get_json("transport/link/tls/enable_mtls").unwrap(),
            "true"
        );
    }

    #[test]
    fn bad_endpoints_and_files_are_errors() {
        let bad = SessionOptions {
            connect: vec!["nonsense".into()],
            ..SessionOptions::default()
        };
        assert!(bad.zenoh_config().is_err());
        let half = SessionOptions {
            tls_cert: Some("c.pem".into()),
            ..SessionOptions::default()
        };
        assert!(half.zenoh_config().unwrap_err().to_string().contains("key"));
        let missing = SessionOptions {
            config_file: Some("/nonexistent/zenoh.json5".into()),
            ..SessionOptions::default()
        };
        let err = missing.zenoh_config().unwrap_err();
        assert!(
            err.to_string().contains("/nonexistent/zenoh.json5"),
            "{err}"
        );
    }

    #[test]
    fn modes_parse_and_print() {
        for mode in [Mode::Peer, Mode::Client] {
            assert_eq!(mode.to_string().parse::<Mode>().unwrap(), mode);
        }
        assert!("router".parse::<Mode>().is_err());
    }
}
