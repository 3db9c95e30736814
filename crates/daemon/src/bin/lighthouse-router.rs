//! `lighthouse-router`: a Zenoh router in its own process, from the same json5 file `zenohd -c`
//! takes (mode, listen endpoints, TLS, `access_control`), for the multi-host tests and for sites
//! without a `zenohd` install. It is the `zenoh` crate's router-mode session (the engine inside
//! `zenohd`) without zenohd's plugins (REST, storages); it runs until SIGINT or SIGTERM.
//!
//! `lighthouse-router -c deploy/secure/router.json5`
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// A Zenoh router from a zenohd-style json5 config file.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    /// The zenohd json5 config file (its `mode` must be `router`).
    #[arg(short, long)]
    config: PathBuf,
    /// Endpoints to listen on instead of the file's `listen.endpoints` (repeatable).
    #[arg(long)]
    listen: Vec<String>,
}

async fn run(cli: Cli) -> anyhow::Result<()> {
    let mut config = zenoh::Config::from_file(&cli.config)
        .map_err(|e| anyhow::anyhow!("zenoh config {}: {e}", cli.config.display()))?;
    let mode = config.get_json("mode").unwrap_or_default();
    if !mode.contains("router") {
        anyhow::bail!(
            "{}: `mode` is {mode}, a router needs \"router\"",
            cli.config.display()
        );
    }
    if !cli.listen.is_empty() {
        let list = serde_json::to_string(&cli.listen)?;
        config
            .insert_json5("listen/endpoints", &list)
            .map_err(|e| anyhow::anyhow!("--listen: {e}"))?;
    }
    let session = zenoh::open(config)
        .await
        .map_err(|e| anyhow::anyhow!("cannot start the router: {e}"))?;
    tracing::info!(zid = %session.zid(), "lighthouse-router up");
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
    }
    tracing::info!("lighthouse-router stopping");
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("closing: {e}"))?;
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(err) => {
            eprintln!("lighthouse-router: {err}");
            return ExitCode::FAILURE;
        }
    };
    match runtime.block_on(run(cli)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("lighthouse-router: {err:#}");
            ExitCode::FAILURE
        }
    }
}
