//! `nbf merge`: bake shards of one mesh joined into one bake.

use std::path::PathBuf;

use crate::io::progress::count;
use crate::scene::bake::merge::merge;

#[derive(clap::Args)]
pub(super) struct Args {
    /// Output bake file.
    #[arg(long)]
    out: PathBuf,
    /// Shards, in any order.
    shards: Vec<PathBuf>,
}

pub(super) fn run(Args { out, shards }: Args) -> anyhow::Result<()> {
    let same = |a: &std::path::Path| a.canonicalize().ok().zip(out.canonicalize().ok()).is_some_and(|(a, b)| a == b);
    if let Some(input) = shards.iter().find(|s| same(s)) {
        anyhow::bail!("--out {} is one of the shards ({}): merge into a new file", out.display(), input.display());
    }
    merge(&shards, &out)?;
    eprintln!("merged {} into {}", count(shards.len(), "shard", "shards"), out.display());
    Ok(())
}
