//! `nbf inspect`: what a file nbf writes holds (a blob, a bake, an environment set, a
//! checkpoint), for people or as one JSON object.

use std::fmt::Write as _;
use std::io::Read as _;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use nbf_format::{AlignedBytes, Blob, DpiHead, Latents, NetworkDesc};
use serde_json::{Value, json};

use crate::io::datafile::{self, DataFile, Kind};
use crate::light::envs::EnvSet;
use crate::scene::bake::{Bake, BakeStorage};
use crate::scene::list::SceneList;
use crate::train::checkpoint::Checkpoint;

/// Reads and validates the file at `path`, whichever nbf file it is (by its magic),
/// and describes it: text for people, or JSON (`json`) for scripts.
pub fn inspect_file(path: &Path, json: bool) -> anyhow::Result<String> {
    let name = path.display();
    anyhow::ensure!(!path.is_dir(), "{name} is a directory, not a file nbf writes");
    let mut magic = [0u8; 8];
    let mut file = std::fs::File::open(path).with_context(|| format!("cannot open {name}"))?;
    let read = file.read(&mut magic).with_context(|| format!("cannot read {name}"))?;
    if read == magic.len() && magic == nbf_format::container::MAGIC {
        let bytes = AlignedBytes::read(path).with_context(|| format!("cannot read {name}"))?;
        let blob = Blob::parse(&bytes).with_context(|| format!("{name} is not a valid nbf blob"))?;
        return Ok(if json { pretty(&blob_json(path, &blob)) } else { describe(&blob) });
    }
    if read == magic.len() && magic == datafile::MAGIC {
        let file = DataFile::open(path)?;
        // The typed loader too: it checks what the kind's arrays must agree on.
        let summary = match file.kind() {
            Some(Kind::Bake) => bake_summary(&Bake::open(path)?),
            Some(Kind::Envs) => envs_summary(&EnvSet::open(path)?),
            Some(Kind::Checkpoint) => checkpoint_summary(&Checkpoint::load(path)?),
            None => bail!("{name} is an nbf data file of a kind this build does not know"),
        };
        return Ok(if json { pretty(&data_file_json(path, &file)) } else { describe_data_file(&file, &summary) });
    }
    if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("toml")) {
        let list = SceneList::load(path)?;
        return Ok(if json { pretty(&scene_list_json(&list)) } else { describe_scene_list(&list) });
    }
    bail!(
        "{name} is not a file nbf writes or reads as a whole (an .nbf blob, a .bake, an .envs, a .ckpt or a scene list .toml)"
    )
}

/// A scene list: one line per part (`part I NAME: ...`, what the farm's scripts count).
fn describe_scene_list(list: &SceneList) -> String {
    let mut s = format!(
        "scene list {}: {} objects{}\n",
        list.path.display(),
        list.objects.len(),
        list.floor.map_or(String::new(), |f| format!(
            " and a floor ({} times their larger horizontal extent, {} x {} vertices)",
            f.size, f.resolution, f.resolution
        ))
    );
    for (k, o) in list.objects.iter().enumerate() {
        let t = o.transform;
        let _ = writeln!(
            s,
            "part {k} {}: {} (up {}), scale {}, rotation {:?} (quaternion), translation {:?}",
            o.name,
            o.mesh.display(),
            format!("{:?}", o.up).to_lowercase(),
            t.scale,
            t.rotation.to_array(),
            t.translation.to_array()
        );
    }
    if list.floor.is_some() {
        let _ = writeln!(s, "part {} {}: the floor", list.objects.len(), crate::scene::list::FLOOR);
    }
    s
}

fn scene_list_json(list: &SceneList) -> Value {
    let objects: Vec<Value> = list
        .objects
        .iter()
        .map(|o| {
            json!({
                "name": o.name,
                "mesh": o.mesh.display().to_string(),
                "up": o.up,
                "scale": o.transform.scale,
                "rotation_quaternion": o.transform.rotation.to_array(),
                "translation": o.transform.translation.to_array(),
            })
        })
        .collect();
    json!({
        "scene_list": list.path.display().to_string(),
        "objects": objects,
        "floor": list.floor.map(|f| json!({ "size": f.size, "resolution": f.resolution })),
        "parts": list.part_names(),
    })
}

fn pretty(value: &Value) -> String {
    serde_json::to_string_pretty(value).unwrap_or_default() + "\n"
}

/// A blob as JSON: header, metadata, how the latents are stored, and every section.
fn blob_json(path: &Path, blob: &Blob<'_>) -> Value {
    let h = blob.container().header();
    let sections: Vec<Value> = blob
        .container()
        .sections()
        .map(|s| {
            let i = s.info;
            json!({
                "key": i.key.to_string(),
                "dtype": i.dtype.name(),
                "shape": &i.shape[..usize::from(i.rank)],
                "offset": i.offset,
                "bytes": i.len,
            })
        })
        .collect();
    json!({
        "file": path.display().to_string(),
        "kind": "blob",
        "version": format!("{}.{}", h.major, h.minor),
        "bytes": h.total_len,
        "flags": h.flags,
        "metadata": serde_json::to_value(blob.metadata()).unwrap_or(Value::Null),
        "latents": latents_json(blob.latents()),
        "sections": sections,
    })
}

fn latents_json(latents: &Latents<'_>) -> Value {
    match latents {
        Latents::Coded { codes, .. } => json!({
            "storage": "coded",
            "bytes_per_vertex": codes.record_len,
            "clusters": codes.clusters,
            "block": codes.block,
        }),
        Latents::Matrix(m) => json!({
            "storage": m.dtype().name(),
            "bytes_per_vertex": m.cols * m.dtype().size(),
        }),
    }
}

/// A data file as JSON: kind, version, its metadata record as stored, and its arrays.
fn data_file_json(path: &Path, file: &DataFile) -> Value {
    let arrays: Vec<Value> = file
        .arrays()
        .map(|(a, offset)| {
            json!({
                "name": a.name,
                "dtype": a.dtype.name(),
                "rows": a.rows,
                "cols": a.cols,
                "offset": offset,
                "bytes": a.byte_len().unwrap_or(0),
            })
        })
        .collect();
    json!({
        "file": path.display().to_string(),
        "kind": file.kind().map_or("unknown", Kind::name),
        "version": file.major(),
        "bytes": file.len(),
        "metadata": file.metadata(),
        "arrays": arrays,
    })
}

fn describe_data_file(file: &DataFile, summary: &str) -> String {
    let count = file.arrays().count();
    let mut out = format!(
        "nbf {} file (data format {}), {}, {count} array{}\n{summary}",
        file.kind().map_or("unknown", Kind::name),
        file.major(),
        plural_bytes(file.len() as usize),
        if count == 1 { "" } else { "s" }
    );
    let _ =
        writeln!(out, "{:<24} {:>5} {:>12} {:>8} {:>10} {:>12}", "array", "dtype", "rows", "cols", "offset", "bytes");
    for (a, offset) in file.arrays() {
        let bytes = a.byte_len().unwrap_or(0);
        let _ = writeln!(
            out,
            "{:<24} {:>5} {:>12} {:>8} {:>10} {:>12}",
            a.name,
            a.dtype.name(),
            a.rows,
            a.cols,
            offset,
            bytes
        );
    }
    out
}

fn bake_summary(bake: &Bake) -> String {
    let i = bake.info();
    let floor = i.floor_first_vertex.map_or(String::new(), |f| format!(", floor from vertex {f}"));
    let s = &i.settings;
    let stored = match bake.storage() {
        BakeStorage::Images => "transfer images (f16)",
        BakeStorage::Visibility => "visibility bits (one ray per texel; the cosine follows from the normal)",
    };
    let from = i.downsampled_from.map_or(String::new(), |f| format!(", averaged down from {f}x{f}"));
    format!(
        "source: {}\nvertices {}..{} of {}{floor}\noctahedral {}x{}{from}, settings {}\nstores {stored}: {} bytes per vertex\n",
        i.source,
        i.first_vertex,
        i.first_vertex + i.vertex_count,
        i.total_vertices,
        s.resolution,
        s.resolution,
        serde_json::to_string(s).unwrap_or_default(),
        bake.storage().bytes_per_vertex(s.resolution),
    )
}

fn envs_summary(set: &EnvSet) -> String {
    let info = set.info();
    let mut sources: Vec<&str> = info.maps.iter().map(|m| m.source.as_str()).collect();
    sources.dedup();
    let n = info.settings.resolution;
    format!(
        "{} map{} at {n}x{n} from {} file{}: {}\nsettings {}\n",
        info.maps.len(),
        if info.maps.len() == 1 { "" } else { "s" },
        sources.len(),
        if sources.len() == 1 { "" } else { "s" },
        sources.join(", "),
        serde_json::to_string(&info.settings).unwrap_or_default()
    )
}

fn checkpoint_summary(c: &Checkpoint) -> String {
    let stage = if c.progress.is_finished() {
        "complete".into()
    } else {
        format!("stage {}, {} epochs done", c.progress.stage, c.progress.epochs_done)
    };
    let recipe = &c.config.recipe;
    let mut out = format!(
        "{} recipe, {:?}, octahedral {}x{}, latent D = {}; training {stage}\n",
        recipe.kind(),
        recipe.mode(),
        c.resolution,
        c.resolution,
        recipe.latent_dim()
    );
    for (name, net) in &c.networks {
        let mut widths = net.layers.first().map(|l| l.inputs.to_string()).unwrap_or_default();
        for l in &net.layers {
            let _ = write!(widths, " -> {} ({:?})", l.outputs, l.activation);
        }
        let _ = writeln!(out, "{name}: {widths}");
    }
    if let Some(code) = c.codes() {
        let _ = writeln!(out, "coded basis: {} clusters, {} bytes per vertex", code.clusters.len(), code.record_len);
    }
    if let Some(last) = c.history.last() {
        let _ = writeln!(
            out,
            "last epoch: stage {} epoch {}, training loss {:.4e}, validation loss {:.4e}",
            last.stage, last.epoch, last.train_loss, last.val_loss
        );
    }
    out
}

fn network(desc: &NetworkDesc) -> String {
    let mut widths = desc.first().map(|l| l.inputs.to_string()).unwrap_or_default();
    for layer in desc {
        let _ = write!(widths, " -> {} ({:?})", layer.outputs, layer.activation);
    }
    widths
}

/// What the DPI network is and how `y` comes of it.
fn dpi_summary(blob: &Blob<'_>) -> String {
    let dpi = &blob.metadata().dpi;
    match blob.dpi_head() {
        DpiHead::DotProduct => "none, y = z_L . z_T (format 1.2)".into(),
        DpiHead::FeatureHead(_) => {
            format!("feature head {} (the features f of z_T; y = z_L . [z_T; f; 1], format 1.3)", network(dpi))
        }
        DpiHead::NetworkPlusDotProduct(_) => format!("{} + z_L . z_T (format 1.1)", network(dpi)),
        DpiHead::Network(_) => network(dpi),
    }
}

/// A human-readable summary: header, networks, sections, bytes per vertex.
pub fn describe(blob: &Blob<'_>) -> String {
    let m = blob.metadata();
    let h = blob.container().header();
    let mut out = String::new();
    let _ = writeln!(out, "nbf blob {}.{}, {} bytes, {} sections", h.major, h.minor, h.total_len, h.section_count);
    let _ = writeln!(out, "producer: {}  description: {}", m.producer, m.description);
    let _ = writeln!(
        out,
        "model: {:?}, octahedral {}x{}, latent D = {}, {} vertices",
        m.model_kind, m.resolution, m.resolution, m.latent_dim, m.vertex_count
    );
    let _ = writeln!(out, "light encoder: {}", network(&m.light_encoder));
    if let Some(support) = blob.light_support() {
        let _ = writeln!(
            out,
            "light encoder's first layer: on tiled Haar coefficients (format 1.4), {} blocks of {} of the {} coefficients",
            support.blocks,
            support.per_block,
            m.resolution * m.resolution
        );
    }
    let _ = writeln!(out, "dpi: {}", dpi_summary(blob));
    if let Some(t) = &m.transfer_encoder {
        let _ = writeln!(out, "transfer encoder: {}", network(t));
    }
    let latents = blob.latents();
    match latents {
        nbf_format::Latents::Coded { codes, .. } => {
            let bits: Vec<u32> = codes
                .widths
                .chunks(codes.block.max(1))
                .map(|c| c.iter().map(|&w| u32::from(w)).sum::<u32>() + u32::from(codes.cluster_bits()))
                .collect();
            let coded = |c: &[u8]| c.iter().filter(|&&w| w > 0).count();
            let dims: Vec<usize> = codes.widths.chunks(codes.block.max(1)).map(coded).collect();
            let _ = writeln!(
                out,
                "transfer latents: coded, {} per vertex; {} clusters of {} dimensions, coded dimensions {dims:?}, bits used {bits:?}",
                plural_bytes(codes.record_len),
                codes.clusters,
                codes.block
            );
            let entries = nbf_runtime::table::table_len(codes);
            let _ = writeln!(
                out,
                "light table (Model::light_table, per lighting change): {entries} entries, {:.0} KB",
                (entries * size_of::<nbf_runtime::TableEntry>()) as f64 / 1024.0
            );
        }
        nbf_format::Latents::Matrix(_) => {
            let per_vertex = latents.cols() * latents.dtype().size();
            let _ = writeln!(
                out,
                "transfer latents: {} per vertex ({} x {})",
                plural_bytes(per_vertex),
                latents.cols(),
                latents.dtype().name()
            );
        }
    }
    let _ = writeln!(out, "{:<40} {:>5} {:>14} {:>10} {:>10}", "section", "dtype", "shape", "offset", "bytes");
    for s in blob.container().sections() {
        let i = s.info;
        let shape = format!("{:?}", &i.shape[..usize::from(i.rank)]);
        let _ = writeln!(
            out,
            "{:<40} {:>5} {:>14} {:>10} {:>10}",
            i.key.to_string(),
            i.dtype.name(),
            shape,
            i.offset,
            i.len
        );
    }
    out
}

fn plural_bytes(n: usize) -> String {
    if n == 1 { "1 byte".into() } else { format!("{n} bytes") }
}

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
    print!("{}", inspect_file(&file, json)?);
    Ok(())
}
