//! Fitted baselines kept between runs of `nbf eval` (`--fits DIR`): at N = 128 the
//! PCA and CPCA fits of a scene and its training bakes take minutes, an evaluation
//! under another set of maps or from another view seconds. A fit is kept with what
//! it was fitted from (each input file's path, length and modification time) and
//! how (its settings), and used again only when both are the same.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use anyhow::Context as _;
use serde::{Deserialize, Serialize};

use crate::io::output::write_atomically;
use crate::scene::bake::Bake;

/// The first bytes of a saved fit, with its layout's version.
const MAGIC: &[u8; 8] = b"nbffit01";

/// A folder of saved fits of one scene and one set of training bakes.
pub struct SavedFits {
    dir: PathBuf,
    sources: String,
}

/// What a saved fit says of itself, before its arrays.
#[derive(Serialize, Deserialize, PartialEq)]
struct Header {
    sources: String,
    settings: String,
    lengths: Vec<usize>,
}

impl SavedFits {
    /// The fits in `dir` of `scene`'s vertices in bases fitted on `bakes` (the
    /// scene itself when empty).
    pub fn new(dir: &Path, scene: &Bake, bakes: &[PathBuf]) -> anyhow::Result<Self> {
        let mut sources = String::new();
        for path in std::iter::once(scene.path()).chain(bakes.iter().map(PathBuf::as_path)) {
            let meta = std::fs::metadata(path).with_context(|| format!("cannot read {}", path.display()))?;
            let modified =
                meta.modified().ok().and_then(|t| t.duration_since(UNIX_EPOCH).ok()).map_or(0, |d| d.as_nanos());
            let _ = writeln!(sources, "{} {} {modified}", path.display(), meta.len());
        }
        Ok(Self { dir: dir.to_path_buf(), sources })
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.join(format!("{name}.fit"))
    }

    /// The arrays saved as `name`, if they were fitted from these sources with
    /// these `settings` (a fit of other inputs, or a file that does not read, is
    /// no fit).
    pub fn load(&self, name: &str, settings: &str) -> Option<Vec<Vec<f32>>> {
        let bytes = std::fs::read(self.path(name)).ok()?;
        let rest = bytes.strip_prefix(MAGIC)?;
        let (length, rest) = rest.split_first_chunk::<8>()?;
        let (header, mut data) = rest.split_at_checked(usize::try_from(u64::from_le_bytes(*length)).ok()?)?;
        let header: Header = serde_json::from_slice(header).ok()?;
        if header.sources != self.sources || header.settings != settings {
            return None;
        }
        let mut arrays = Vec::with_capacity(header.lengths.len());
        for &len in &header.lengths {
            let (array, after) = data.split_at_checked(len.checked_mul(4)?)?;
            arrays.push(array.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect());
            data = after;
        }
        data.is_empty().then(|| {
            eprintln!("{}: the fit is kept", self.path(name).display());
            arrays
        })
    }

    /// Saves `arrays` as `name`, fitted with `settings`.
    pub fn save(&self, name: &str, settings: &str, arrays: &[&[f32]]) -> anyhow::Result<()> {
        let header = Header {
            sources: self.sources.clone(),
            settings: settings.to_string(),
            lengths: arrays.iter().map(|a| a.len()).collect(),
        };
        let header = serde_json::to_vec(&header)?;
        let mut bytes = Vec::with_capacity(16 + header.len() + 4 * arrays.iter().map(|a| a.len()).sum::<usize>());
        bytes.extend_from_slice(MAGIC);
        bytes.extend_from_slice(&(header.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&header);
        for array in arrays {
            bytes.extend(array.iter().flat_map(|v| v.to_le_bytes()));
        }
        write_atomically(&self.path(name), &bytes)
    }
}
