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
    if m.dpi.is_empty() {
        let _ = writeln!(out, "dpi: none, y = z_L . z_T (format 1.2)");
    } else {
        let head = if blob.dpi_adds_dot_product() { " + z_L . z_T (format 1.1)" } else { "" };
        let _ = writeln!(out, "dpi: {}{head}", network(&m.dpi));
    }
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
