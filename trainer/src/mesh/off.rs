//! Object File Format (OFF, as CGAL writes it): `OFF`, the counts `V F E`, one vertex
//! per line, then one polygon per line `n i0 .. i(n-1)` (anything after, such as a
//! colour, is ignored).

use anyhow::{Context as _, bail};
use glam::Vec3;

use super::RawMesh;

pub(crate) fn parse(bytes: &[u8]) -> anyhow::Result<RawMesh> {
    let text = std::str::from_utf8(bytes).context("not UTF-8 text")?;
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(n, l)| (n + 1, l.split('#').next().unwrap_or("").trim()))
        .filter(|(_, l)| !l.is_empty());
    let (_, first) = lines.next().context("the file is empty")?;
    let Some(after_magic) = first.strip_prefix("OFF") else {
        bail!("the file does not start with OFF (only plain OFF is supported, not {first:?})");
    };
    let counts_line =
        if after_magic.trim().is_empty() { lines.next().context("no counts line")?.1 } else { after_magic };
    let counts: Vec<usize> = counts_line
        .split_whitespace()
        .take(2)
        .map(|t| t.parse().with_context(|| format!("bad count {t:?} in {counts_line:?}")))
        .collect::<anyhow::Result<_>>()?;
    let [vertices, faces] = counts[..] else { bail!("the counts line {counts_line:?} needs vertex and face counts") };
    // Each item takes at least two bytes of text: reject counts that cannot fit
    // before allocating for them.
    if vertices.saturating_add(faces) > bytes.len() / 2 {
        bail!("counts ({vertices} vertices, {faces} faces) exceed what the file can hold");
    }
    let mut mesh =
        RawMesh { positions: Vec::with_capacity(vertices), polygons: Vec::with_capacity(faces), ..RawMesh::default() };
    for v in 0..vertices {
        let (line_no, line) = lines.next().with_context(|| format!("the file ends before vertex {v}"))?;
        let mut p = [0.0f32; 3];
        let mut tokens = line.split_whitespace();
        for c in &mut p {
            let t = tokens.next().with_context(|| format!("line {line_no}: vertex {v} needs 3 coordinates"))?;
            *c = t.parse().with_context(|| format!("line {line_no}: bad coordinate {t:?}"))?;
        }
        mesh.positions.push(Vec3::from_array(p));
    }
    for f in 0..faces {
        let (line_no, line) = lines.next().with_context(|| format!("the file ends before face {f}"))?;
        let mut tokens = line.split_whitespace();
        let n_token = tokens.next().unwrap_or("");
        let n: usize = n_token.parse().with_context(|| format!("line {line_no}: bad vertex count {n_token:?}"))?;
        let polygon: Vec<u32> = tokens
            .take(n)
            .map(|t| t.parse::<u32>().with_context(|| format!("line {line_no}: bad index {t:?}")))
            .collect::<anyhow::Result<_>>()?;
        if polygon.len() != n {
            bail!("line {line_no}: face {f} lists {} of its {n} vertices", polygon.len());
        }
        mesh.polygons.push(polygon);
    }
    Ok(mesh)
}
