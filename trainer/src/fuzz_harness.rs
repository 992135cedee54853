//! The bodies of the fuzz targets for the trainer's readers (`fuzz/`): each puts the
//! input in a file, loads it as the command would, and reads what the loader returns.
//! Data files get a fresh checksum first. An error is the expected outcome; a panic, an abort or an allocation past the
//! fuzzer's memory limit is a finding. `tests/fuzz_replay.rs` replays the committed
//! inputs through these same functions.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::io::datafile::seal;
use crate::io::image::load_equirect;
use crate::io::mesh::{UpAxis, load};
use crate::light::envs::EnvSet;
use crate::scene::bake::Bake;
use crate::train::checkpoint::Checkpoint;

/// A fresh file named `input.EXT` holding `data`, removed when dropped: the loaders
/// take paths (they memory-map, and check sizes before reading).
struct InputFile(PathBuf);

impl InputFile {
    fn new(extension: &str, data: &[u8]) -> Option<Self> {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("nbf-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).ok()?;
        let path = dir.join(format!("input{n}.{extension}"));
        std::fs::write(&path, data).ok()?;
        Some(Self(path))
    }
}

impl Drop for InputFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// A mesh file (`ply`, `obj`, `off`, `glb`, optionally `.gz`): loaded, then measured.
pub fn mesh(extension: &str, data: &[u8]) {
    let Some(file) = InputFile::new(extension, data) else { return };
    if let Ok((mesh, _report)) = load(&file.0, UpAxis::Y) {
        std::hint::black_box((mesh.vertex_areas(), mesh.bounds(), mesh.scale()));
    }
}

/// An environment map (`hdr` or `exr`): loaded, then its energy.
pub fn environment_map(extension: &str, data: &[u8]) {
    let Some(file) = InputFile::new(extension, data) else { return };
    if let Ok(image) = load_equirect(&file.0) {
        std::hint::black_box(image.energy());
    }
}

/// A data file's bytes with the checksum its header should hold, so that mutations
/// reach the checks behind the checksum (which every mutation would fail).
fn resealed(data: &[u8]) -> Vec<u8> {
    let mut bytes = data.to_vec();
    seal(&mut bytes);
    bytes
}

/// A `.bake`: opened, then its mesh and transfer rows read as training does.
pub fn bake(data: &[u8]) {
    let Some(file) = InputFile::new("bake", &resealed(data)) else { return };
    let Ok(bake) = Bake::open(&file.0) else { return };
    if let Ok(mesh) = bake.mesh() {
        std::hint::black_box((mesh.vertex_areas(), mesh.bounds()));
    }
    if let Ok(rows) = bake.rows()
        && !rows.is_empty()
    {
        std::hint::black_box((rows.row(0), rows.row(rows.len() - 1)));
    }
}

/// An `.envs` set: opened, then its first maps read as training does.
pub fn environment_set(data: &[u8]) {
    let Some(file) = InputFile::new("envs", &resealed(data)) else { return };
    let Ok(set) = EnvSet::open(&file.0) else { return };
    for m in 0..set.len().min(4) {
        let _ = std::hint::black_box(set.radiance_rgb(m));
    }
}

/// A training checkpoint (`.ckpt`): loaded, with its networks.
pub fn checkpoint(data: &[u8]) {
    let Some(file) = InputFile::new("ckpt", &resealed(data)) else { return };
    if let Ok(checkpoint) = Checkpoint::load(&file.0) {
        std::hint::black_box(checkpoint);
    }
}
