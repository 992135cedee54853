//! Shards of one bake (a farm's tasks, `nbf bake --shard I/N`) merged into one file,
//! each checked to start where the one before it ends.

use std::path::{Path, PathBuf};

use anyhow::{bail, ensure};

use super::{Bake, BakeInfo, bake_specs, write_mesh};
use crate::io::datafile::{DataFileWriter, Kind};

/// Joins shards of one mesh, baked with the same settings, into one file.
pub fn merge(shards: &[PathBuf], out: &Path) -> anyhow::Result<()> {
    let mut bakes: Vec<Bake> = shards.iter().map(|p| Bake::open(p)).collect::<anyhow::Result<_>>()?;
    bakes.sort_by_key(|b| b.info.first_vertex);
    let Some(first) = bakes.first() else { bail!("no shards to merge") };
    // Each shard must start where the one before it ends: a farm's lost or repeated
    // task shows here, named by its file and vertex range.
    let mut expected = 0;
    let mut previous: Option<&Bake> = None;
    for b in &bakes {
        let name = b.file.path().display();
        ensure!(b.info.mesh_crc == first.info.mesh_crc, "{name} is a bake of a different mesh");
        ensure!(b.info.settings == first.info.settings, "{name} was baked with different settings");
        let (start, end) = (b.info.first_vertex, b.info.first_vertex + b.info.vertex_count);
        match previous {
            Some(p) if start < expected => {
                let (p_start, p_end) = (p.info.first_vertex, p.info.first_vertex + p.info.vertex_count);
                let what = if (p_start, p_end) == (start, end) { "duplicates" } else { "overlaps" };
                bail!(
                    "shard {name} (vertices {start}..{end}) {what} {} (vertices {p_start}..{p_end})",
                    p.file.path().display()
                )
            }
            _ => ensure!(
                start == expected,
                "vertices {expected}..{start} are in no shard: a shard is missing before {name} (vertices {start}..{end})"
            ),
        }
        expected = end;
        previous = Some(b);
    }
    ensure!(
        expected == first.info.total_vertices,
        "vertices {expected}..{} of the mesh are in no shard: the last shard is missing",
        first.info.total_vertices
    );
    let mesh = first.mesh()?;
    let info = BakeInfo { first_vertex: 0, vertex_count: expected, ..first.info.clone() };
    ensure!(
        bakes.iter().all(|b| b.storage == first.storage),
        "the shards store their rays differently (visibility bits and images): bake them with one version of nbf"
    );
    let specs = bake_specs(&mesh, expected, first.storage, first.info.settings.resolution);
    let mut writer = DataFileWriter::create(out, Kind::Bake, &serde_json::to_value(&info)?, specs)?;
    write_mesh(&mut writer, &mesh)?;
    for b in &bakes {
        writer.write(b.stored_bytes()?.0)?;
    }
    writer.finish()?;
    Ok(())
}
