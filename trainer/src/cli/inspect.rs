//! `nbf inspect`: any file nbf writes, validated and described.

use std::path::PathBuf;

#[derive(clap::Args)]
pub(super) struct Args {
    /// Any file nbf writes: a blob (.nbf), a bake, an environment set (.envs) or a
    /// checkpoint (.ckpt); or a scene list (.toml), one line per part.
    file: PathBuf,
    /// One JSON object instead of text: the header or metadata, and every section or
    /// array with its shape, offset and bytes.
    #[arg(long)]
    json: bool,
}

pub(super) fn run(Args { file, json }: Args) -> anyhow::Result<()> {
    print!("{}", crate::inspect::inspect_file(&file, json)?);
    Ok(())
}
