//! Output files appear whole or not at all: written beside the target, then renamed.
//! A temporary is removed when the work fails, when it panics, and on Ctrl-C.

use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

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

/// Temporaries this process has created, for their names.
static CREATED: AtomicU64 = AtomicU64::new(0);

impl Temporary {
    /// A new file beside `target` that no other writer uses (`.NAME.PID-N.tmp`,
    /// created exclusively: two runs writing one path, such as a requeued farm task
    /// beside a slow one, each get their own), registered for removal, and the file
    /// open for writing.
    pub fn create(target: &Path) -> anyhow::Result<(Self, File)> {
        loop {
            let path = temporary_path(target, CREATED.fetch_add(1, Ordering::Relaxed));
            match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(file) => {
                    if let Ok(mut live) = LIVE.lock() {
                        live.push(path.clone());
                    }
                    return Ok((Self { path, persisted: false }, file));
                }
                // Left by a process of the same id that was killed: take the next name.
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(e).with_context(|| format!("cannot create {}", path.display())),
            }
        }
    }

    /// Where it is written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Renames it to `target`, which it becomes (the caller has synced it).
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

/// The `n`-th temporary name of this process for `path`: hidden, in its folder (so
/// that the rename stays on one file system), ending in `.tmp`.
fn temporary_path(path: &Path, n: u64) -> PathBuf {
    let mut name = std::ffi::OsString::from(".");
    name.push(path.file_name().unwrap_or_default());
    name.push(format!(".{}-{n}.tmp", std::process::id()));
    path.with_file_name(name)
}

/// Writes `bytes` to `path` atomically: a temporary of its own, synced, renamed.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    check_output_file(path)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let (temporary, mut file) = Temporary::create(path)?;
    let written = file.write_all(bytes).and_then(|()| file.sync_all());
    written.with_context(|| format!("cannot write {}", temporary.path().display()))?;
    drop(file);
    temporary.persist(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> nbf_tests::Scratch {
        nbf_tests::Scratch::new(&format!("output-{name}"))
    }

    #[test]
    fn a_temporary_is_removed_unless_persisted() {
        let dir = scratch("removed");
        let target = dir.join("out.bin");
        let (temporary, mut file) = Temporary::create(&target).unwrap();
        file.write_all(b"half").unwrap();
        let path = temporary.path().to_path_buf();
        assert!(path.exists() && path.parent() == target.parent());
        drop(temporary); // the error path: the work failed before the rename
        assert!(!path.exists() && !target.exists());
        write_atomically(&target, b"whole").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"whole");
        assert!(!path.exists());
        assert!(write_atomically(&dir, b"x").is_err(), "a directory is not an output file");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "only the output is left");
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Writers of one path at once each write their own temporary; the output is one
    /// of theirs, whole.
    #[test]
    fn writers_of_one_path_at_once_do_not_mix() {
        let dir = scratch("two");
        let target = dir.join("out.bin");
        let contents: Vec<Vec<u8>> = (0..8u8).map(|w| vec![w; 1 << 20]).collect();
        let temporaries: Vec<(Temporary, File)> =
            contents.iter().map(|_| Temporary::create(&target).unwrap()).collect();
        let names: std::collections::BTreeSet<_> = temporaries.iter().map(|(t, _)| t.path().to_path_buf()).collect();
        assert_eq!(names.len(), contents.len(), "every writer has its own temporary");
        drop(temporaries);
        std::thread::scope(|s| {
            for bytes in &contents {
                s.spawn(|| write_atomically(&target, bytes).unwrap());
            }
        });
        let out = std::fs::read(&target).unwrap();
        assert!(contents.contains(&out), "the output mixes writers");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "no temporary is left");
        std::fs::remove_dir_all(&dir).ok();
    }
}
