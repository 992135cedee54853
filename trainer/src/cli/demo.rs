//! `nbf demo`: the whole pipeline on built-in data.

use std::path::PathBuf;

#[derive(clap::Args)]
pub(super) struct Args {
    /// Output folder.
    #[arg(long, default_value = "nbf-demo")]
    out: PathBuf,
}

pub(super) fn run(Args { out }: Args) -> anyhow::Result<()> {
    crate::demo::run(&out)?;
    Ok(())
}
