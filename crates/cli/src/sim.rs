//! `lighthouse sim`: not written yet (placeholder owned by the issue that builds it).

/// Arguments of `lighthouse sim`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `lighthouse sim`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`lighthouse sim` is not implemented yet")
}
