//! Object File Format (OFF, as CGAL and Geomview write it): a keyword, the counts `V F
//! E`, one vertex per line, then one polygon per line `n i0 .. i(n-1)` (anything
//! after, such as a colour, is ignored).
//!
//! The keyword is `[ST][C][N][4][n]OFF`: a vertex line is `x y z` (`x y z w` with 4,
//! divided by w), then a normal `nx ny nz` with N (kept as the file's normals), then a
//! colour with C and texture coordinates with ST, which are ignored. `nOFF` gives the
//! dimension before the counts (only 3 is a mesh). Binary OFF is refused by name.

use anyhow::{Context as _, bail};
use glam::Vec3;

use super::RawMesh;

/// What the keyword says a vertex line holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Header {
    normals: bool,
    homogeneous: bool,
    dimension_line: bool,
}

impl Header {
    /// `[ST][C][N][4][n]OFF`, prefixes in that order; `None` for anything else.
    fn parse(keyword: &str) -> Option<Self> {
        let mut rest = keyword;
        let mut take = |prefix: &str| match rest.strip_prefix(prefix) {
            Some(r) => {
                rest = r;
                true
            }
            None => false,
        };
        let _texture = take("ST");
        let _colour = take("C");
        let normals = take("N");
        let homogeneous = take("4");
        let dimension_line = take("n");
        (rest == "OFF").then_some(Self { normals, homogeneous, dimension_line })
    }
}

pub(crate) fn parse(bytes: &[u8]) -> anyhow::Result<RawMesh> {
    let text = std::str::from_utf8(bytes).context("not UTF-8 text")?;
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(n, l)| (n + 1, l.split('#').next().unwrap_or("").trim()))
        .filter(|(_, l)| !l.is_empty());
    let (_, first) = lines.next().context("the file is empty")?;
    let (keyword, after_magic) = first.split_at(first.find(char::is_whitespace).unwrap_or(first.len()));
    let header = Header::parse(keyword).with_context(|| {
        format!("the file does not start with an OFF keyword ([ST][C][N][4][n]OFF), but {keyword:?}")
    })?;
    let mut after_magic = after_magic.trim();
    if after_magic.starts_with("BINARY") {
        bail!("{keyword} BINARY: binary OFF is not supported; write it as text");
    }
    if header.dimension_line {
        let line = if after_magic.is_empty() { lines.next().context("no dimension line")?.1 } else { after_magic };
        let (dimension, rest) = line.split_at(line.find(char::is_whitespace).unwrap_or(line.len()));
        let dimension: usize = dimension.parse().with_context(|| format!("bad dimension {dimension:?}"))?;
        if dimension != 3 {
            bail!("{keyword}: a dimension of {dimension}; a mesh has 3");
        }
        after_magic = rest.trim();
    }
    let counts_line = if after_magic.is_empty() { lines.next().context("no counts line")?.1 } else { after_magic };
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
    let mut normals = Vec::with_capacity(if header.normals { vertices } else { 0 });
    let coordinates = if header.homogeneous { 4 } else { 3 };
    for v in 0..vertices {
        let (line_no, line) = lines.next().with_context(|| format!("the file ends before vertex {v}"))?;
        let mut tokens = line.split_whitespace();
        let mut read = |what: &str, n: usize| -> anyhow::Result<[f32; 4]> {
            let mut out = [1.0f32; 4];
            for c in &mut out[..n] {
                let t = tokens.next().with_context(|| format!("line {line_no}: vertex {v} needs {n} {what}"))?;
                *c = t.parse().with_context(|| format!("line {line_no}: bad {what} {t:?}"))?;
            }
            Ok(out)
        };
        let [x, y, z, w] = read("coordinates", coordinates)?;
        if w == 0.0 || !w.is_finite() {
            bail!("line {line_no}: vertex {v} has the homogeneous coordinate {w}");
        }
        mesh.positions.push(Vec3::new(x, y, z) / w);
        if header.normals {
            let [nx, ny, nz, _] = read("normal components", 3)?;
            normals.push(Vec3::new(nx, ny, nz));
        }
    }
    if header.normals {
        mesh.normals = Some(normals);
    }
    read_faces(&mut lines, faces, &mut mesh.polygons)?;
    Ok(mesh)
}

/// `faces` lines of a vertex count and as many indices each.
fn read_faces<'a>(
    lines: &mut impl Iterator<Item = (usize, &'a str)>,
    faces: usize,
    polygons: &mut Vec<Vec<u32>>,
) -> anyhow::Result<()> {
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
        polygons.push(polygon);
    }
    Ok(())
}
