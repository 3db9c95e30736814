//! `lighthouse eval`: not written yet (placeholder owned by the issue that builds it).

/// Arguments of `lighthouse eval`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `lighthouse eval`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`lighthouse eval` is not implemented yet")
}
