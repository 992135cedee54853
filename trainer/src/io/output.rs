//! Output files appear whole or not at all: written beside the target, then renamed.
//! A temporary is removed when the work fails, when it panics, and on Ctrl-C.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::Context as _;

/// Temporaries being written, for the Ctrl-C handler.
static LIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// Makes Ctrl-C (SIGINT, SIGTERM) remove every temporary being written, then exit
/// with status 130. Called once by the `nbf` command.
pub fn remove_temporaries_on_interrupt() {
    let _ = ctrlc::set_handler(|| {
        if let Ok(live) = LIVE.lock() {
            for path in live.iter() {
                let _ = std::fs::remove_file(path);
            }
        }
        eprintln!("interrupted: temporary files removed");
        std::process::exit(130);
    });
}

/// A temporary output file, removed when dropped unless moved into place.
#[derive(Debug)]
pub struct Temporary {
    path: PathBuf,
    persisted: bool,
}

impl Temporary {
    /// The temporary of `target` (`target.tmp`), registered for removal.
    pub fn for_target(target: &Path) -> Self {
        let path = temporary_path(target);
        if let Ok(mut live) = LIVE.lock() {
            live.push(path.clone());
        }
        Self { path, persisted: false }
    }

    /// Where to write.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Renames it to `target`, which it becomes.
    pub fn persist(mut self, target: &Path) -> anyhow::Result<()> {
        std::fs::rename(&self.path, target)
            .with_context(|| format!("cannot move {} into place", self.path.display()))?;
        self.persisted = true;
        Ok(())
    }
}

impl Drop for Temporary {
    fn drop(&mut self) {
        if let Ok(mut live) = LIVE.lock() {
            live.retain(|p| p != &self.path);
        }
        if !self.persisted {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// Refuses an output path that cannot become a file (an existing directory), before
/// any work starts.
pub fn check_output_file(path: &Path) -> anyhow::Result<()> {
    anyhow::ensure!(!path.is_dir(), "{} is a directory; give the output file's name", path.display());
    anyhow::ensure!(path.file_name().is_some(), "{} names no file", path.display());
    Ok(())
}

/// The temporary name `path` is written under.
pub fn temporary_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Writes `bytes` to `path` atomically.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    check_output_file(path)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let temporary = Temporary::for_target(path);
    std::fs::write(temporary.path(), bytes).with_context(|| format!("cannot write {}", temporary.path().display()))?;
    temporary.persist(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_temporary_is_removed_unless_persisted() {
        let dir = std::env::temp_dir().join(format!("nbf-output-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let target = dir.join("out.bin");
        let temporary = Temporary::for_target(&target);
        std::fs::write(temporary.path(), b"half").unwrap();
        let path = temporary.path().to_path_buf();
        drop(temporary); // the error path: the work failed before the rename
        assert!(!path.exists() && !target.exists());
        write_atomically(&target, b"whole").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"whole");
        assert!(!path.exists());
        assert!(write_atomically(&dir, b"x").is_err(), "a directory is not an output file");
        std::fs::remove_dir_all(&dir).ok();
    }
}
