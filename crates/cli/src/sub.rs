//! `lighthouse sub`: not written yet (placeholder owned by the issue that builds it).

/// Arguments of `lighthouse sub`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `lighthouse sub`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`lighthouse sub` is not implemented yet")
}
