//! What a run holds at once at its resolution, checked before any work starts: the
//! arrays that grow with N^2 times something (the light metric, the fits' blocks of
//! columns, the sample images), so that a resolution this machine cannot afford is
//! refused with what it would need, not killed by the kernel an hour in.

use anyhow::bail;

/// One thing a run holds, and its bytes.
pub type HeldBytes = (&'static str, f64);

/// The parts every recipe holds at `texels` with `channels` training light channels:
/// a chunk of decoded rows and its centred copy, and the lights gathered for their
/// metric or their projection.
pub fn common(texels: usize, channels: usize) -> Vec<HeldBytes> {
    let t = texels as f64;
    vec![
        ("rows read at a time (2,048, twice)", 2.0 * 2048.0 * t * 4.0),
        ("the training lights", channels as f64 * t * 4.0),
    ]
}

/// The light metric's working set (`fit::metric::LightMetric::of_lights`): the lights
/// in f64 and its eigenvectors of nonzero eigenvalue in f64 and f32, or the dense
/// moment and its eigendecomposition where there are more channels than texels.
pub fn light_metric(texels: usize, channels: usize) -> HeldBytes {
    let (t, c) = (texels as f64, channels as f64);
    let bytes = if texels <= channels { 3.0 * t * t * 8.0 } else { c * t * 8.0 + t * c * 12.0 + c * c * 16.0 };
    ("the light metric", bytes)
}

/// Refuses a run whose `parts` need more than the memory available now.
///
/// # Errors
/// When they do, naming each part's share at side `n` and what is available.
pub fn check(parts: &[HeldBytes], n: u32) -> anyhow::Result<()> {
    let Some(available) = available_bytes() else { return Ok(()) };
    let needed: f64 = parts.iter().map(|(_, b)| b).sum();
    if needed <= available {
        return Ok(());
    }
    let gib = |b: f64| b / (1u64 << 30) as f64;
    let list: Vec<String> = parts.iter().map(|(what, b)| format!("{what} {:.1} GiB", gib(*b))).collect();
    bail!(
        "training at N = {n} would need about {:.1} GiB ({}); this machine has {:.1} GiB available: \
         train at a lower resolution (--res of `nbf bake` and `nbf envs`) or on a machine with more memory",
        gib(needed),
        list.join(", "),
        gib(available)
    )
}

/// `MemAvailable` of `/proc/meminfo`, where there is one, or less where this
/// process's cgroup (a container, a Slurm task) allows less.
fn available_bytes() -> Option<f64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    let read = |name: &str| -> Option<f64> {
        std::fs::read_to_string(format!("/sys/fs/cgroup/{name}")).ok()?.trim().parse().ok()
    };
    let cgroup = read("memory.max").map(|max| max - read("memory.current").unwrap_or(0.0));
    Some(cgroup.map_or(kib * 1024.0, |left| left.min(kib * 1024.0)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_that_fits_passes_and_one_that_does_not_says_what_it_needs() {
        assert!(check(&[("small", 1e6)], 32).is_ok());
        if available_bytes().is_some() {
            let e = check(&[("the light metric", 1e15), ("rows", 1e14)], 2048).unwrap_err().to_string();
            assert!(e.contains("N = 2048 would need about") && e.contains("the light metric 931322.6 GiB"), "{e}");
        }
    }

    #[test]
    fn the_metric_grows_with_the_texels_times_the_channels() {
        let (at_128, at_256) = (light_metric(16_384, 3_072).1, light_metric(65_536, 3_072).1);
        // Four times the texels: nearly four times the bytes (the Gram matrix stays).
        assert!((3.5..=4.0).contains(&(at_256 / at_128)), "{at_128} -> {at_256}");
    }
}
