//! `lighthouse replay`: not written yet (placeholder owned by the issue that builds it).

/// Arguments of `lighthouse replay`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `lighthouse replay`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`lighthouse replay` is not implemented yet")
}
