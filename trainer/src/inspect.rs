//! `nbf inspect`: what a blob holds, for people.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context as _;
use nbf_format::{AlignedBytes, Blob, NetworkDesc};

/// Reads and validates the blob at `path` and describes it.
pub fn inspect_file(path: &Path) -> anyhow::Result<String> {
    let bytes = AlignedBytes::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let blob = Blob::parse(&bytes).with_context(|| format!("{} is not a valid nbf blob", path.display()))?;
    Ok(describe(&blob))
}

fn network(desc: &NetworkDesc) -> String {
    let mut widths = desc.first().map(|l| l.inputs.to_string()).unwrap_or_default();
    for layer in desc {
        let _ = write!(widths, " -> {} ({:?})", layer.outputs, layer.activation);
    }
    widths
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
    let head = if blob.dpi_adds_dot_product() { " + z_L . z_T (format 1.1)" } else { "" };
    let _ = writeln!(out, "dpi: {}{head}", network(&m.dpi));
    if let Some(t) = &m.transfer_encoder {
        let _ = writeln!(out, "transfer encoder: {}", network(t));
    }
    let latents = blob.latents();
    let per_vertex = latents.cols * latents.dtype().size();
    let _ = writeln!(
        out,
        "transfer latents: {} per vertex ({} x {})",
        plural_bytes(per_vertex),
        latents.cols,
        latents.dtype().name()
    );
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
