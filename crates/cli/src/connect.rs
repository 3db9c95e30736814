//! The connection flags `lighthouse sub` and `lighthouse status` share, turned into the one
//! Zenoh session builder of `lighthouse-api`.
use std::path::PathBuf;

use lighthouse_api::{Mode, SessionOptions};

/// How to reach the daemons over Zenoh.
#[derive(clap::Args, Debug, Clone)]
pub struct ConnectArgs {
    /// Zenoh endpoint to connect to (repeatable), e.g. `tcp/127.0.0.1:7447` for a daemon or a
    /// `zenohd` router. When given, multicast scouting is turned off.
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable), e.g. `tcp/127.0.0.1:7448`.
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh configuration file (JSON5); `--connect`/`--listen` are applied on top of it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Zenoh mode: `peer` or `client` (client needs a router in `--connect`). Default: the
    /// `--config` file's, or peer without one.
    #[arg(long)]
    pub mode: Option<Mode>,
    /// TLS client options.
    #[command(flatten)]
    pub tls: TlsArgs,
}

/// The TLS client options (for `quic/HOST:PORT` or `tls/HOST:PORT` endpoints of a router with
/// mutual TLS; see `deploy/secure/`). Each overrides the same key of a `--config` file.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct TlsArgs {
    /// CA certificate (PEM) that signed the router's certificate.
    #[arg(long = "tls-ca", value_name = "PEM")]
    pub ca: Option<PathBuf>,
    /// This client's certificate (PEM), for mutual TLS; needs `--tls-key`.
    #[arg(long = "tls-cert", value_name = "PEM", requires = "key")]
    pub cert: Option<PathBuf>,
    /// This client's private key (PEM); needs `--tls-cert`.
    #[arg(long = "tls-key", value_name = "PEM", requires = "cert")]
    pub key: Option<PathBuf>,
}

impl ConnectArgs {
    /// The session options: connecting to explicit endpoints turns multicast scouting off.
    pub fn session(&self) -> SessionOptions {
        SessionOptions {
            config_file: self.config.clone(),
            mode: self.mode.or(self.config.is_none().then_some(Mode::Peer)),
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            multicast_scouting: (!self.connect.is_empty()).then_some(false),
            tls_ca: self.tls.ca.clone(),
            tls_cert: self.tls.cert.clone(),
            tls_key: self.tls.key.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        connect: ConnectArgs,
    }

    #[test]
    fn connection_flags_build_the_zenoh_config() {
        let cli = Cli::parse_from(["x", "--connect", "tcp/127.0.0.1:7447", "--mode", "client"]);
        let c = cli.connect.session().zenoh_config().unwrap();
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert!(c.get_json("mode").unwrap().contains("client"));
        assert!(Cli::try_parse_from(["x", "--mode", "sideways"]).is_err());
        let peer = Cli::parse_from(["x"]).connect.session();
        assert_eq!(peer.mode, Some(Mode::Peer));
        assert_eq!(peer.multicast_scouting, None);
        let tls = Cli::parse_from([
            "x",
            "--connect",
            "tls/router:7447",
            "--tls-ca",
            "ca.pem",
            "--tls-cert",
            "v.pem",
            "--tls-key",
            "v.key",
        ])
        .connect
        .session();
        let c = tls.zenoh_config().unwrap();
        assert_eq!(
            c.get_json("transport/link/tls/enable_mtls").unwrap(),
            "true"
        );
        assert!(Cli::try_parse_from(["x", "--tls-cert", "v.pem"]).is_err());
        // a file's mode is kept unless --mode is given
        let file = Cli::parse_from(["x", "--config", "z.json5"])
            .connect
            .session();
        assert_eq!(file.mode, None);
    }
}
