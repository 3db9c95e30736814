//! `lighthouse decode`: not written yet (placeholder owned by the issue that builds it).

/// Arguments of `lighthouse decode`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `lighthouse decode`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`lighthouse decode` is not implemented yet")
}
