//! Wavefront OBJ: `v`, `vn` and `f` records (other records are ignored).

use anyhow::{Context as _, bail};
use glam::Vec3;

use super::RawMesh;

fn index(token: &str, count: usize, line: usize) -> anyhow::Result<u32> {
    let i: i64 = token.parse().with_context(|| format!("line {line}: bad index {token:?}"))?;
    // OBJ indices are 1-based; negative ones count back from the last vertex.
    let resolved = if i < 0 { count as i64 + i } else { i - 1 };
    if resolved < 0 || resolved > u32::MAX as i64 {
        bail!("line {line}: index {i} does not name a vertex");
    }
    Ok(resolved as u32)
}

fn vec3(tokens: &mut std::str::SplitWhitespace<'_>, line: usize) -> anyhow::Result<Vec3> {
    let mut v = [0.0f32; 3];
    for c in &mut v {
        let t = tokens.next().with_context(|| format!("line {line}: expected 3 coordinates"))?;
        *c = t.parse().with_context(|| format!("line {line}: bad number {t:?}"))?;
    }
    Ok(Vec3::from_array(v))
}

pub(crate) fn parse(bytes: &[u8]) -> anyhow::Result<RawMesh> {
    let text = std::str::from_utf8(bytes).context("not UTF-8 text")?;
    let mut mesh = RawMesh::default();
    let mut normals = Vec::new();
    // The normal index each position is used with; None once it is used with two.
    let mut normal_of: Vec<Option<Option<u32>>> = Vec::new();
    let mut consistent = true;
    for (n, line) in text.lines().enumerate() {
        let line_no = n + 1;
        let mut tokens = line.split_whitespace();
        match tokens.next() {
            Some("v") => {
                mesh.positions.push(vec3(&mut tokens, line_no)?);
                normal_of.push(None);
            }
            Some("vn") => normals.push(vec3(&mut tokens, line_no)?),
            Some("f") => {
                let mut polygon = Vec::new();
                for corner in tokens {
                    let mut parts = corner.split('/');
                    let v = index(parts.next().unwrap_or(""), mesh.positions.len(), line_no)?;
                    let vn = match parts.nth(1) {
                        Some(t) if !t.is_empty() => Some(index(t, normals.len(), line_no)?),
                        _ => None,
                    };
                    if let Some(slot) = normal_of.get_mut(v as usize) {
                        match slot {
                            None => *slot = Some(vn),
                            Some(seen) if *seen != vn => consistent = false,
                            _ => {}
                        }
                    }
                    polygon.push(v);
                }
                mesh.polygons.push(polygon);
            }
            _ => {}
        }
    }
    // Per-corner normals become vertex normals only where each vertex has one.
    if consistent && !normals.is_empty() {
        let per_vertex: Option<Vec<Vec3>> =
            normal_of.iter().map(|n| n.flatten().and_then(|i| normals.get(i as usize).copied())).collect();
        mesh.normals = per_vertex;
    }
    Ok(mesh)
}
