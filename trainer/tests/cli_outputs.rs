//! `nbf` leaves no half-written output: inputs and outputs are checked before the
//! work starts, and a temporary is removed on an error, on Ctrl-C and SIGTERM, and
//! by the next run when a run was killed outright.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn nbf() -> Command {
    Command::new(env!("CARGO_BIN_EXE_nbf"))
}

fn scratch(name: &str) -> nbf_tests::ScratchDir {
    nbf_tests::ScratchDir::new(&format!("cli-outputs-{name}"))
}

fn demo_mesh() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("demo/dragon_vrip_res4.ply.gz")
}

fn leftovers(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "tmp"))
        .collect()
}

#[test]
fn a_directory_as_output_is_refused_before_baking() {
    let dir = scratch("dir");
    let out = dir.join("taken");
    std::fs::create_dir(&out).unwrap();
    let run = nbf().args(["bake", "--mesh"]).arg(demo_mesh()).args(["--res", "8", "--out"]).arg(&out).output().unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(stderr.contains("is a directory"), "{stderr}");
    assert!(!stderr.contains("baked"), "it baked before refusing:\n{stderr}");
    assert!(leftovers(&dir).is_empty(), "{:?}", leftovers(&dir));
}

#[test]
fn merge_refuses_to_overwrite_one_of_its_shards() {
    let dir = scratch("merge");
    let shard = dir.join("part.bake");
    let bake = nbf()
        .args(["bake", "--mesh"])
        .arg(demo_mesh())
        .args(["--res", "4", "--rays-per-texel", "1", "--out"])
        .arg(&shard)
        .output()
        .unwrap();
    assert!(bake.status.success(), "{}", String::from_utf8_lossy(&bake.stderr));
    let before = std::fs::read(&shard).unwrap();
    let run = nbf().args(["merge", "--out"]).arg(&shard).arg(&shard).output().unwrap();
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("is one of the shards"));
    assert_eq!(std::fs::read(&shard).unwrap(), before, "the shard was touched");
}

#[cfg(unix)]
#[test]
fn ctrl_c_during_a_bake_removes_its_temporary() {
    a_signal_during_a_bake_removes_its_temporary("INT");
}

/// SIGTERM, what `timeout`, Slurm and systemd send, removes the temporary as Ctrl-C
/// does.
#[cfg(unix)]
#[test]
fn sigterm_during_a_bake_removes_its_temporary() {
    a_signal_during_a_bake_removes_its_temporary("TERM");
}

/// Sends `signal` (a name `kill` takes) to a bake once it has begun its temporary:
/// the bake exits 130 and leaves neither the temporary nor the output.
#[cfg(unix)]
fn a_signal_during_a_bake_removes_its_temporary(signal: &str) {
    let dir = scratch(&format!("sig{}", signal.to_lowercase()));
    let out = dir.join("dragon.bake");
    // A bake that cannot end while the test waits, whatever the machine: 4096 rays in
    // each of 128 x 128 texels of 100,000 vertices, over 10^12 rays.
    let mut child = nbf()
        .args(["bake", "--mesh"])
        .arg(demo_mesh())
        .args(["--floor", "--res", "128", "--rays-per-texel", "4096", "--out"])
        .arg(&out)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while leftovers(&dir).is_empty() && started.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let temporary = leftovers(&dir).pop().expect("the bake never started writing");
    let killed = Command::new("kill").args([format!("-{signal}"), child.id().to_string()]).status().unwrap();
    assert!(killed.success());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "{status:?}");
    assert!(!temporary.exists() && !out.exists(), "{:?}", std::fs::read_dir(&dir).unwrap().collect::<Vec<_>>());
}

/// A run killed outright (SIGKILL: no handler runs) leaves its temporary; the next
/// run that writes the same output removes it, and leaves alone the temporaries of
/// writers still running and of other outputs.
#[cfg(target_os = "linux")]
#[test]
fn a_killed_runs_temporary_is_removed_by_the_next_run() {
    let dir = scratch("killed");
    let out = dir.join("part.bake");
    let host: String = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .unwrap()
        .trim()
        .chars()
        .filter(|c| c.is_ascii_alphanumeric() || *c == '.')
        .collect();
    let mut gone = Command::new("true").spawn().unwrap();
    let dead = gone.id();
    gone.wait().unwrap();
    let stale = dir.join(format!(".part.bake.{host}-{dead}-AbC123.tmp"));
    let running = dir.join(format!(".part.bake.{host}-{}-XyZ789.tmp", std::process::id()));
    let other = dir.join(format!(".other.bake.{host}-{dead}-AbC123.tmp"));
    for path in [&stale, &running, &other] {
        std::fs::write(path, b"half").unwrap();
    }
    let bake = nbf()
        .args(["bake", "--mesh"])
        .arg(demo_mesh())
        .args(["--res", "4", "--rays-per-texel", "1", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&bake.stderr);
    assert!(bake.status.success(), "{stderr}");
    assert!(!stale.exists(), "the killed run's temporary is still there");
    assert!(stderr.contains("left by a run that was killed"), "{stderr}");
    assert!(running.exists() && other.exists(), "a live writer's or another output's temporary was removed");
    assert!(out.exists());
}
