//! `lighthouse status`: the operator's one-look view of running `lighthoused` daemons over
//! Zenoh (daemon and gateway status, every mote's liveliness, state, latest pose, fix rate and
//! clock estimate from its status sample, base stations), as a table or one JSON object.
//!
//! Modules, in the order data flows: [`listen`] (the Zenoh subscribers and queries of a
//! window) -> [`samples`] (payloads as the typed samples of `lighthouse-api`) -> [`aggregate`]
//! (pure: [`Aggregator::ingest`], [`Aggregator::report`]) -> [`report`] (the rows, the `--json`
//! object) -> [`render`] (the table).

use std::io::{IsTerminal, Write as _};

use anyhow::{Context, anyhow};

use crate::connect::ConnectArgs;

pub mod aggregate;
pub mod listen;
pub mod render;
pub mod report;
pub mod samples;

pub use aggregate::{Aggregator, lost_in_sequence};
pub use listen::{Listeners, observe, unix_now_ns, window_duration};
pub use render::{duration_text, render_table, unreachable_message};
pub use report::{Report, ReportOptions};
pub use samples::{Event, Origin, is_trouble};

/// Arguments of `lighthouse status`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// How to reach the daemons.
    #[command(flatten)]
    pub connect: ConnectArgs,
    /// Seconds to listen before printing (rates are over this window).
    #[arg(long, value_name = "SECONDS", default_value_t = 2.0)]
    pub window: f64,
    /// Refresh every window until Ctrl-C.
    #[arg(long)]
    pub watch: bool,
    /// Print one JSON object (the same content as the table) instead of the table.
    #[arg(long)]
    pub json: bool,
    /// First chunk of the daemon's keys (`zenoh.key_prefix`).
    #[arg(long, default_value = "lighthouse")]
    pub prefix: String,
    /// A mote whose latest pose is older than this (seconds) is flagged stale.
    #[arg(long, value_name = "SECONDS", default_value_t = 1.0)]
    pub stale_after: f64,
    /// Nominal tick rate of the motes, Hz (the reference of the clock's ppm).
    #[arg(long, value_name = "HZ", default_value_t = lighthouse_data::angles::SEED_TICK_HZ)]
    pub nominal_hz: f64,
}

fn print(report: &Report, json: bool, clear: bool) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    let text = if json {
        let mut t = serde_json::to_string(report).context("report as JSON")?;
        t.push('\n');
        t
    } else {
        render_table(report)
    };
    if clear {
        // Clear the screen and go home (watch on a terminal).
        write!(out, "\x1b[2J\x1b[H").context("writing to stdout")?;
    }
    out.write_all(text.as_bytes())
        .context("writing to stdout")?;
    out.flush().context("writing to stdout")
}

/// Runs `lighthouse status`; exits the process with code 2 when nothing answered.
pub fn run(args: Args) -> anyhow::Result<()> {
    window_duration(args.window).context("--window")?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    let unreachable = runtime.block_on(run_async(&args))?;
    drop(runtime);
    if let Some(message) = unreachable {
        eprintln!("lighthouse status: {message}");
        std::process::exit(2);
    }
    Ok(())
}

/// Returns the unreachable message when nothing answered (one-shot mode).
async fn run_async(args: &Args) -> anyhow::Result<Option<String>> {
    let config = args.connect.session().zenoh_config()?;
    let session = match zenoh::open(config).await {
        Ok(s) => s,
        Err(e) => {
            return Ok(Some(format!(
                "{} (cannot open the zenoh session: {e})",
                unreachable_message(&args.prefix, args.window, &args.connect.connect)
            )));
        }
    };
    let options = ReportOptions {
        window_s: args.window,
        stale_after_s: args.stale_after,
        nominal_hz: args.nominal_hz,
    };
    let window = window_duration(args.window)?;
    let result = async {
        if !args.watch {
            let report = observe(&session, &args.prefix, &options).await?;
            if !report.reachable {
                return Ok(Some(unreachable_message(
                    &args.prefix,
                    args.window,
                    &args.connect.connect,
                )));
            }
            print(&report, args.json, false)?;
            return Ok(None);
        }
        let mut listeners = Listeners::declare(&session, &args.prefix).await?;
        let mut agg = Aggregator::new(&args.prefix, unix_now_ns());
        let clear = !args.json && std::io::stdout().is_terminal();
        let watch = async {
            loop {
                listeners.window(&session, &mut agg, window).await?;
                print(&agg.report(unix_now_ns(), &options), args.json, clear)?;
            }
        };
        tokio::select! {
            r = watch => r,
            r = tokio::signal::ctrl_c() => r.context("waiting for Ctrl-C").map(|()| None),
        }
    }
    .await;
    let closed = session
        .close()
        .await
        .map_err(|e| anyhow!("closing the zenoh session: {e}"));
    let outcome = result?;
    closed?;
    Ok(outcome)
}

#[cfg(test)]
#[cfg(test)]
mod tests;
