//! `nbf downsample`: a bake averaged down to a coarser side, from the same rays.

use std::path::PathBuf;

use crate::scene::downsample::downsample;

#[derive(clap::Args)]
pub(super) struct Args {
    /// The bake to average down.
    #[arg(long)]
    bake: PathBuf,
    /// The coarser octahedral side, a divisor of the bake's (32 or 64 of a bake at 128).
    #[arg(long, visible_alias = "resolution", value_parser = clap::value_parser!(u32).range(1..=1024))]
    res: u32,
    /// Output bake file (f16 images).
    #[arg(long)]
    out: PathBuf,
}

pub(super) fn run(Args { bake, res, out }: Args) -> anyhow::Result<()> {
    downsample(&bake, res, &out)?;
    eprintln!("averaged {} down to {res}x{res} into {}", bake.display(), out.display());
    Ok(())
}
