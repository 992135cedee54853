//! `nbf render`: pictures of a baked scene, exact and from a blob.

use std::path::PathBuf;

use super::{ViewArgs, print_rows, read_blob};
use crate::eval::blob::BlobMethod;
use crate::eval::environment::Environment;
use crate::eval::method::Method;
use crate::eval::{EvalSettings, evaluate};
use crate::scene::bake::Bake;

#[derive(clap::Args)]
pub(super) struct Args {
    /// Bake of the scene.
    #[arg(long)]
    scene: PathBuf,
    /// Equirectangular .hdr or .exr.
    #[arg(long)]
    env: PathBuf,
    /// BlobMethod exported for this scene.
    #[arg(long)]
    blob: Option<PathBuf>,
    #[command(flatten)]
    view: ViewArgs,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

pub(super) fn run(Args { scene, env, blob, view, out }: Args) -> anyhow::Result<()> {
    let bake = Bake::open(&scene)?;
    let environment = Environment::load(&env, bake.info().settings.resolution)?;
    let methods: Vec<Box<dyn Method>> = match blob {
        Some(path) => {
            // Pictures are named after the model kind: separate.png, shared.png.
            let (bytes, kind) = read_blob(&path)?;
            vec![Box::new(BlobMethod::from_file(format!("{kind:?}").to_lowercase(), bytes, &path))]
        }
        None => Vec::new(),
    };
    let settings = EvalSettings { folder_per_environment: false, ..view.settings(&out) };
    let rows = evaluate(&bake, &[environment], &methods, &settings)?;
    print_rows(&rows);
    eprintln!("images in {}", out.display());
    Ok(())
}
