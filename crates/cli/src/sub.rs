//! `lighthouse sub`: a Zenoh subscriber (or one-shot query) that prints every sample on one line.

use std::io::Write;
use std::time::Duration;

use anyhow::Context;

/// Arguments of `lighthouse sub`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Key expression to subscribe to, e.g. `lighthouse/mote/*/pose`.
    pub keyexpr: String,
    /// How to reach the daemons.
    #[command(flatten)]
    pub connect: crate::connect::ConnectArgs,
    /// Print each sample as one JSON object (key, kind, encoding, timestamp, payload).
    #[arg(long)]
    pub json: bool,
    /// Ask the queryables once (the daemon answers with the latest pose of every mote) instead
    /// of subscribing; prints every reply and exits.
    #[arg(long)]
    pub query: bool,
    /// Exit after this many samples.
    #[arg(long, value_name = "N")]
    pub count: Option<u64>,
    /// Exit after this many seconds (also the query timeout).
    #[arg(long, value_name = "SECONDS")]
    pub timeout: Option<f64>,
}

/// Builds the Zenoh configuration of `lighthouse sub` from its arguments (the connection
/// flags it shares with `lighthouse status`).
fn zenoh_config(args: &Args) -> anyhow::Result<zenoh::Config> {
    Ok(args.connect.session().zenoh_config()?)
}

/// One sample as printed: the key, the kind (`put`/`delete`), the encoding, the timestamp and
/// the payload bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Line<'a> {
    /// The sample's key.
    pub key: &'a str,
    /// `put` or `delete`.
    pub kind: &'a str,
    /// The Zenoh encoding, e.g. `application/json`.
    pub encoding: String,
    /// The Zenoh timestamp, if the sample carries one.
    pub timestamp: Option<String>,
    /// The payload bytes.
    pub payload: &'a [u8],
}

impl Line<'_> {
    /// Formats the sample on one line: `key payload` (payload as text; hex if not UTF-8), or a
    /// JSON object whose `payload` is the parsed JSON value when the payload is JSON.
    pub fn format(&self, json: bool) -> String {
        let text = std::str::from_utf8(self.payload).ok();
        if json {
            let payload = match text {
                Some(t) => serde_json::from_str::<serde_json::Value>(t)
                    .unwrap_or_else(|_| serde_json::Value::String(t.to_owned())),
                None => serde_json::Value::String(hex(self.payload)),
            };
            serde_json::json!({
                "key": self.key,
                "kind": self.kind,
                "encoding": self.encoding,
                "timestamp": self.timestamp,
                "payload": payload,
            })
            .to_string()
        } else {
            let body = match text {
                // A payload with newlines (pretty JSON, logs) is folded onto one line.
                Some(t) => t.replace(['\n', '\r'], " "),
                None => format!("0x{}", hex(self.payload)),
            };
            if self.kind == "put" {
                format!("{} {}", self.key, body)
            } else {
                format!("{} [{}] {}", self.key, self.kind, body)
            }
        }
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn print_sample(sample: &zenoh::sample::Sample, json: bool) -> anyhow::Result<()> {
    let payload = sample.payload().to_bytes();
    let kind = match sample.kind() {
        zenoh::sample::SampleKind::Put => "put",
        zenoh::sample::SampleKind::Delete => "delete",
    };
    let line = Line {
        key: sample.key_expr().as_str(),
        kind,
        encoding: sample.encoding().to_string(),
        timestamp: sample.timestamp().map(|t| t.to_string()),
        payload: &payload,
    };
    let mut out = std::io::stdout().lock();
    // A closed pipe (`| head`) ends the program quietly.
    writeln!(out, "{}", line.format(json)).context("writing to stdout")?;
    out.flush().context("writing to stdout")?;
    Ok(())
}

/// Runs `lighthouse sub`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    runtime.block_on(run_async(args))
}

async fn run_async(args: Args) -> anyhow::Result<()> {
    let config = zenoh_config(&args)?;
    let keyexpr = zenoh::key_expr::KeyExpr::try_from(args.keyexpr.clone())
        .map_err(|e| anyhow::anyhow!("bad key expression {:?}: {e}", args.keyexpr))?;
    let session = zenoh::open(config)
        .await
        .map_err(|e| anyhow::anyhow!("opening the zenoh session: {e}"))?;
    let deadline = args.timeout.map(Duration::from_secs_f64);
    let limit = args.count.unwrap_or(u64::MAX);
    let mut printed = 0u64;

    let result = if args.query {
        let mut get = session.get(&keyexpr);
        if let Some(d) = deadline {
            get = get.timeout(d);
        }
        let replies = get
            .await
            .map_err(|e| anyhow::anyhow!("querying {keyexpr}: {e}"))?;
        let mut result = Ok(());
        while printed < limit {
            let Ok(reply) = replies.recv_async().await else {
                break;
            };
            match reply.result() {
                Ok(sample) => {
                    if let Err(e) = print_sample(sample, args.json) {
                        result = Err(e);
                        break;
                    }
                    printed += 1;
                }
                Err(err) => eprintln!(
                    "lighthouse sub: error reply: {}",
                    String::from_utf8_lossy(&err.payload().to_bytes())
                ),
            }
        }
        result
    } else {
        let subscriber = session
            .declare_subscriber(&keyexpr)
            .await
            .map_err(|e| anyhow::anyhow!("subscribing to {keyexpr}: {e}"))?;
        let receive = async {
            while printed < limit {
                let sample = subscriber
                    .recv_async()
                    .await
                    .map_err(|e| anyhow::anyhow!("subscriber closed: {e}"))?;
                print_sample(&sample, args.json)?;
                printed += 1;
            }
            anyhow::Ok(())
        };
        let stop = async {
            match deadline {
                Some(d) => tokio::time::sleep(d).await,
                None => std::future::pending::<()>().await,
            }
        };
        tokio::select! {
            r = receive => r,
            () = stop => Ok(()),
            r = tokio::signal::ctrl_c() => r.context("waiting for Ctrl-C"),
        }
    };
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("closing the zenoh session: {e}"))?;
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(payload: &[u8]) -> Line<'_> {
        Line {
            key: "lighthouse/mote/0011223344556677/pose",
            kind: "put",
            encoding: "application/json".into(),
            timestamp: None,
            payload,
        }
    }

    #[test]
    fn text_line_is_key_then_payload_on_one_line() {
        let l = line(b"{\n \"seq\": 3\n}");
        assert_eq!(
            l.format(false),
            "lighthouse/mote/0011223344556677/pose {  \"seq\": 3 }"
        );
    }

    #[test]
    fn json_line_embeds_the_parsed_payload() {
        let l = line(br#"{"seq":3,"position_m":[1.0,2.0,3.0]}"#);
        let v: serde_json::Value = serde_json::from_str(&l.format(true)).unwrap();
        assert_eq!(v["key"], "lighthouse/mote/0011223344556677/pose");
        assert_eq!(v["kind"], "put");
        assert_eq!(v["payload"]["seq"], 3);
        assert_eq!(v["payload"]["position_m"][2], 3.0);
    }

    #[test]
    fn binary_payload_is_hex_and_delete_is_marked() {
        let mut l = line(&[0xff, 0x00, 0x7e]);
        assert!(l.format(false).ends_with(" 0xff007e"));
        l.kind = "delete";
        assert!(l.format(false).contains("[delete]"));
        let v: serde_json::Value = serde_json::from_str(&l.format(true)).unwrap();
        assert_eq!(v["payload"], "ff007e");
    }

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn parse(argv: &[&str]) -> Result<Args, clap::Error> {
        use clap::Parser;
        Cli::try_parse_from(std::iter::once("sub").chain(argv.iter().copied())).map(|c| c.args)
    }

    #[test]
    fn connect_turns_multicast_scouting_off() {
        let args = parse(&["a/b", "--connect", "tcp/127.0.0.1:7447"]).unwrap();
        let config = zenoh_config(&args).unwrap();
        let scouting = config.get_json("scouting/multicast/enabled").unwrap();
        assert_eq!(scouting, "false");
        let connect = config.get_json("connect/endpoints").unwrap();
        assert!(connect.contains("tcp/127.0.0.1:7447"), "{connect}");
    }

    #[test]
    fn bad_mode_is_a_clear_error() {
        let err = parse(&["a/b", "--mode", "sideways"])
            .unwrap_err()
            .to_string();
        assert!(err.contains("mode") && err.contains("sideways"), "{err}");
    }
}
