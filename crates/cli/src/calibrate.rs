//! `lighthouse calibrate`: not written yet (placeholder owned by the issue that builds it).

/// Arguments of `lighthouse calibrate`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `lighthouse calibrate`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`lighthouse calibrate` is not implemented yet")
}
