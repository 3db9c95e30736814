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
    /// Zenoh mode: `peer` or `client` (client needs a router in `--connect`).
    #[arg(long, default_value = "peer")]
    pub mode: Mode,
}

impl ConnectArgs {
    /// The session options: connecting to explicit endpoints turns multicast scouting off.
    pub fn session(&self) -> SessionOptions {
        SessionOptions {
            config_file: self.config.clone(),
            mode: Some(self.mode),
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            multicast_scouting: (!self.connect.is_empty()).then_some(false),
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
    }
}
