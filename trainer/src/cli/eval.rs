//! `nbf eval`: SH, PCA, CPCA and blobs compared on a baked scene.

use std::path::PathBuf;

use super::{ViewArgs, name_and_path, print_rows, read_blob};
use crate::bake::Bake;
use crate::envmap::collect_files;
use crate::eval::{Baselines, Environment, Method, evaluate};

#[derive(clap::Args)]
pub(super) struct Args {
    /// Bake of the scene.
    #[arg(long)]
    scene: PathBuf,
    /// Environment maps: equirectangular .hdr or .exr files, or folders of them
    /// (not .envs sets, which `train` and `export` take as --envs).
    #[arg(long, required = true, num_args = 1..)]
    maps: Vec<PathBuf>,
    /// Blobs exported for this scene, as NAME=FILE.
    #[arg(long, num_args = 1..)]
    blob: Vec<String>,
    /// SH orders, 1 to 32 (order n stores n^2 coefficients, at most the map's
    /// N^2 texels); the flag alone: none.
    #[arg(long, value_delimiter = ',', num_args = 0.., default_value = "2,3,4,5,6,7,8",
          value_parser = parse_sh_order)]
    sh_orders: Vec<usize>,
    /// PCA component counts, f32 coefficients; the flag alone: none.
    #[arg(long, value_delimiter = ',', num_args = 0.., default_value = "16,32,64")]
    pca_k: Vec<usize>,
    /// PCA component counts, int8 coefficients quantized as nbf quantizes latents
    /// (k bytes per vertex, f16 basis); the flag alone: none.
    #[arg(long, value_delimiter = ',', num_args = 0.., default_value = "64")]
    pca_int8_k: Vec<usize>,
    /// Clustered PCA (Sloan et al. 2003) as CLUSTERSxK: a cluster index byte and K
    /// int8 coefficients per vertex, f16 bases.
    #[arg(long, value_delimiter = ',', value_parser = parse_cpca)]
    cpca: Vec<(usize, usize)>,
    /// Bakes PCA and CPCA are fitted on (the training objects); default: the scene.
    #[arg(long, num_args = 1..)]
    pca_train: Vec<PathBuf>,
    /// PCA component counts, int8, fitted on the scene itself (beside --pca-train).
    #[arg(long, value_delimiter = ',')]
    scene_pca_int8_k: Vec<usize>,
    /// CPCA as CLUSTERSxK fitted on the scene itself (beside --pca-train).
    #[arg(long, value_delimiter = ',', value_parser = parse_cpca)]
    scene_cpca: Vec<(usize, usize)>,
    /// Other bakes of the scene's mesh as NAME=FILE, shaded exactly: how far the
    /// reference is from converged (another seed) or what a cheaper bake loses.
    #[arg(long, num_args = 1..)]
    bake: Vec<String>,
    #[command(flatten)]
    view: ViewArgs,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let Args {
        scene,
        maps,
        blob,
        sh_orders,
        pca_k,
        pca_int8_k,
        cpca,
        pca_train,
        scene_pca_int8_k,
        scene_cpca,
        bake,
        view,
        out,
    } = args;
    let scene_bake = Bake::open(&scene)?;
    let n = scene_bake.info().settings.resolution;
    let files = collect_files(&maps)?;
    let environments: Vec<Environment> =
        files.iter().map(|f| Environment::load(f, n)).collect::<anyhow::Result<_>>()?;
    // Every input is read before anything is fitted: a bad one fails at once.
    let mut inputs = Vec::new();
    for value in &blob {
        let (name, path) = name_and_path(value, "--blob")?;
        inputs.push(Method::Blob { name: name.to_string(), bytes: read_blob(&path)?.0 });
    }
    for value in &bake {
        let (name, path) = name_and_path(value, "--bake")?;
        inputs.push(Method::Bake { name: name.to_string(), bake: Box::new(Bake::open(&path)?) });
    }
    let baselines = Baselines { sh_orders, pca_k, pca_int8_k, cpca, train: pca_train, scene_pca_int8_k, scene_cpca };
    let mut methods = baselines.methods(&scene_bake)?;
    methods.extend(inputs);
    let rows = evaluate(&scene_bake, &environments, &methods, &view.settings(&out))?;
    print_rows(&rows);
    for w in crate::eval::worst::worst_maps(&rows, &methods) {
        eprintln!(
            "worst map: {} / {}: {:.2} on {} (loses on {} of {} maps)",
            w.method, w.baseline, w.ratio, w.map, w.lost, w.maps
        );
    }
    eprintln!("table: {}", out.join("results.md").display());
    Ok(())
}

fn parse_sh_order(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if (1..=32).contains(&n) => Ok(n),
        _ => Err("an SH order is a whole number from 1 to 32".into()),
    }
}

fn parse_cpca(s: &str) -> Result<(usize, usize), String> {
    let (c, k) = s.split_once('x').ok_or("expected CLUSTERSxK, e.g. 16x63")?;
    let (c, k) = (c.parse::<usize>().map_err(|e| e.to_string())?, k.parse::<usize>().map_err(|e| e.to_string())?);
    if (1..=256).contains(&c) && k >= 1 {
        Ok((c, k))
    } else {
        Err(format!("{c} clusters of k = {k}: clusters must be 1..=256, k >= 1"))
    }
}
