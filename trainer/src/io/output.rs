//! Output files appear whole or not at all: written beside the target, then renamed.
//! A temporary is removed when the work fails, when it panics, on Ctrl-C and on
//! SIGTERM (what `timeout`, Slurm and systemd send), and by the next run that writes
//! the same output when a run was killed outright (SIGKILL, a lost node).

use std::fs::File;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::Context as _;
use tempfile::TempPath;

/// Temporaries being written, for the interrupt handler.
static LIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// Makes an interrupt (SIGINT, SIGTERM or SIGHUP: ctrlc's `termination` feature)
/// remove every temporary being written, then exit with status 130. Called once by
/// the `nbf` command.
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
    /// Removes the file when dropped, unless persisted.
    path: TempPath,
    /// Takes it off the interrupt handler's list when dropped, after `path`.
    _listed: Listed,
}

/// A temporary on the interrupt handler's list while this lives.
#[derive(Debug)]
struct Listed(PathBuf);

impl Listed {
    fn new(path: &Path) -> Self {
        if let Ok(mut live) = LIVE.lock() {
            live.push(path.to_path_buf());
        }
        Self(path.to_path_buf())
    }
}

impl Drop for Listed {
    fn drop(&mut self) {
        if let Ok(mut live) = LIVE.lock() {
            live.retain(|p| p != &self.0);
        }
    }
}

impl Temporary {
    /// A new file beside `target` that no other writer uses (tempfile's
    /// `.NAME.HOST-PID-RANDOM.tmp`, created exclusively: two runs writing one path,
    /// such as a requeued farm task beside a slow one, each get their own),
    /// registered for removal, and the file open for writing. Temporaries of `target`
    /// that a killed run of this host left are removed first.
    pub fn create(target: &Path) -> anyhow::Result<(Self, File)> {
        remove_stale_temporaries(target);
        let dir = target.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let file = tempfile::Builder::new()
            .prefix(&temporary_prefix(target, std::process::id()))
            .suffix(".tmp")
            .tempfile_in(dir)
            .with_context(|| format!("cannot create a temporary for {} in {}", target.display(), dir.display()))?;
        let (file, path) = file.into_parts();
        let _listed = Listed::new(&path);
        Ok((Self { path, _listed }, file))
    }

    /// Where it is written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Renames it to `target`, which it becomes (the caller has synced it).
    pub fn persist(self, target: &Path) -> anyhow::Result<()> {
        let from = self.path.to_path_buf();
        self.path.persist(target).map_err(|e| {
            let error = anyhow::Error::new(e.error);
            error.context(format!("cannot move {} into place", from.display()))
        })
    }
}

/// This host's name, as temporaries carry it: a farm's nodes may share a folder, and
/// only a temporary of this host can be known to belong to a dead process.
fn host_name() -> String {
    let name = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_default();
    let name: String = name.trim().chars().filter(|c| c.is_ascii_alphanumeric() || *c == '.').collect();
    if name.is_empty() { "host".into() } else { name }
}

/// The start of the name of a temporary for `target` written by process `pid` of this
/// host: hidden, in the target's folder (so that the rename stays on one file
/// system).
fn temporary_prefix(target: &Path, pid: u32) -> String {
    format!(".{}.{}-{pid}-", target.file_name().unwrap_or_default().to_string_lossy(), host_name())
}

/// Removes the temporaries of `target` whose writer, a process of this host, is no
/// longer running: a run killed before it could clean up (SIGKILL, the OOM killer).
/// Only Linux says whether a process runs (`/proc`); elsewhere nothing is removed.
fn remove_stale_temporaries(target: &Path) {
    if !cfg!(target_os = "linux") {
        return;
    }
    let dir = target.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let ours = format!(".{}.{}-", target.file_name().unwrap_or_default().to_string_lossy(), host_name());
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix(&ours).and_then(|r| r.strip_suffix(".tmp")) else { continue };
        let Some(pid) = rest.split_once('-').and_then(|(pid, _)| pid.parse::<u32>().ok()) else { continue };
        let dead = pid != std::process::id() && !Path::new("/proc").join(pid.to_string()).exists();
        if dead && std::fs::remove_file(entry.path()).is_ok() {
            eprintln!("removed {}, left by a run that was killed (process {pid})", entry.path().display());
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

    fn scratch(name: &str) -> nbf_tests::ScratchDir {
        nbf_tests::ScratchDir::new(&format!("output-{name}"))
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
