//! glTF 2.0, `.gltf` (JSON, with its buffers beside it or in `data:` URIs) and `.glb`:
//! every triangle primitive of the default scene (else of the first; else every mesh
//! once), node transforms applied, the file's normals when every primitive has them.
//!
//! Accessors are read here, not through the `gltf` crate's reader: each one's type,
//! view, stride and bounds are checked first, so that a hostile file gets an error
//! naming what is wrong instead of a wrong read or a panic.

use std::path::Path;

use anyhow::{Context as _, bail, ensure};
use glam::{Mat3, Mat4, Vec3};
use gltf::accessor::{DataType, Dimensions};
use gltf::mesh::{Mode, Semantic};

use crate::io::mesh::{MAX_MESH_BYTES, RawMesh};

/// Deeper node hierarchies are refused (a cycle would otherwise never end).
const MAX_NODE_DEPTH: usize = 64;
/// Mesh instances placed by the nodes, at most: shared nodes multiply.
const MAX_INSTANCES: usize = 1 << 16;

/// The mesh of a glTF file at `path` whose bytes are `bytes`.
pub(crate) fn parse(path: &Path, bytes: &[u8]) -> anyhow::Result<RawMesh> {
    // The `gltf` crate panics on some malformed files (found by fuzzing: a GLB length
    // under 12, an attribute naming a missing accessor), so the container is split
    // and those indices checked here before it sees them.
    let (json, bin) = if bytes.starts_with(b"glTF") { split_glb(bytes)? } else { (bytes, None) };
    check_attribute_indices(json)?;
    let file = gltf::Gltf::from_slice(json).map_err(|e| anyhow::anyhow!("not a valid glTF 2.0 file: {e}"))?;
    let buffers = buffers(&file, bin, path)?;
    let mut instances: Vec<(gltf::Mesh<'_>, Mat4)> = Vec::new();
    match file.default_scene().or_else(|| file.scenes().next()) {
        Some(scene) => {
            let mut stack: Vec<(gltf::Node<'_>, Mat4, usize)> =
                scene.nodes().map(|node| (node, Mat4::IDENTITY, 1)).collect();
            while let Some((node, parent, depth)) = stack.pop() {
                ensure!(
                    depth <= MAX_NODE_DEPTH,
                    "node {} is deeper than {MAX_NODE_DEPTH} levels (a cycle?)",
                    node.index()
                );
                let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
                if let Some(mesh) = node.mesh() {
                    ensure!(instances.len() < MAX_INSTANCES, "more than {MAX_INSTANCES} mesh instances");
                    instances.push((mesh, world));
                }
                stack.extend(node.children().map(|child| (child, world, depth + 1)));
            }
        }
        None => instances.extend(file.meshes().map(|mesh| (mesh, Mat4::IDENTITY))),
    }
    let mut raw = RawMesh { normals: Some(Vec::new()), ..RawMesh::default() };
    let mut skipped = 0usize;
    for (mesh, world) in &instances {
        for primitive in mesh.primitives() {
            let what = format!("mesh {} primitive {}", mesh.index(), primitive.index());
            if !matches!(primitive.mode(), Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan) {
                skipped += 1;
                continue;
            }
            add_primitive(&mut raw, &primitive, *world, &buffers).with_context(|| what)?;
        }
    }
    ensure!(
        !raw.polygons.is_empty(),
        "no triangles: {} meshes placed, {skipped} primitives of points or lines skipped",
        instances.len()
    );
    Ok(raw)
}

/// Appends one primitive, transformed by `world`, to `raw`.
fn add_primitive(
    raw: &mut RawMesh,
    primitive: &gltf::Primitive<'_>,
    world: Mat4,
    buffers: &[Vec<u8>],
) -> anyhow::Result<()> {
    let positions = primitive.get(&Semantic::Positions).context("it has no POSITION attribute")?;
    let positions = read_vec3(&positions, buffers).context("POSITION")?;
    let normals = match primitive.get(&Semantic::Normals) {
        Some(accessor) => Some(read_vec3(&accessor, buffers).context("NORMAL")?),
        None => None,
    };
    if let Some(n) = &normals {
        ensure!(n.len() == positions.len(), "{} normals for {} positions", n.len(), positions.len());
    }
    let indices = match primitive.indices() {
        Some(accessor) => read_indices(&accessor, buffers).context("indices")?,
        None => (0..u32::try_from(positions.len()).context("too many vertices")?).collect(),
    };
    let base = u32::try_from(raw.positions.len()).ok().filter(|b| b.checked_add(positions.len() as u32).is_some());
    let base = base.context("more than 2^32 vertices in all")?;
    if let Some(&bad) = indices.iter().find(|&&i| i as usize >= positions.len()) {
        bail!("index {bad}, but the primitive has {} vertices", positions.len());
    }
    // A mirroring transform turns the winding around; flip it back.
    let mirrored = Mat3::from_mat4(world).determinant() < 0.0;
    let normal_matrix = Mat3::from_mat4(world).inverse().transpose();
    raw.positions.extend(positions.iter().map(|&p| world.transform_point3(p)));
    match (&mut raw.normals, normals) {
        (Some(all), Some(n)) => all.extend(n.iter().map(|&n| normal_matrix * n)),
        (all, _) => *all = None,
    }
    let triangle = |a: u32, b: u32, c: u32| {
        let (a, b, c) = (base + a, base + b, base + c);
        if mirrored { vec![a, c, b] } else { vec![a, b, c] }
    };
    match primitive.mode() {
        Mode::TriangleStrip => raw.polygons.extend(
            indices
                .windows(3)
                .enumerate()
                .map(|(k, w)| if k % 2 == 0 { triangle(w[0], w[1], w[2]) } else { triangle(w[1], w[0], w[2]) }),
        ),
        Mode::TriangleFan => {
            if let Some((&first, rest)) = indices.split_first() {
                raw.polygons.extend(rest.windows(2).map(|w| triangle(first, w[0], w[1])));
            }
        }
        _ => {
            ensure!(indices.len().is_multiple_of(3), "{} indices, not a multiple of 3", indices.len());
            raw.polygons.extend(indices.chunks_exact(3).map(|t| triangle(t[0], t[1], t[2])));
        }
    }
    Ok(())
}

/// The bytes of each element of `accessor`, bounds checked.
fn elements<'b>(accessor: &gltf::Accessor<'_>, buffers: &'b [Vec<u8>]) -> anyhow::Result<Vec<&'b [u8]>> {
    ensure!(accessor.sparse().is_none(), "accessor {}: sparse accessors are not supported", accessor.index());
    let view = accessor.view().with_context(|| format!("accessor {} has no buffer view", accessor.index()))?;
    let buffer = buffers.get(view.buffer().index()).context("a buffer view names a missing buffer")?;
    let size = accessor.size();
    let stride = view.stride().unwrap_or(size);
    ensure!(stride >= size, "buffer view {}: stride {stride} is shorter than an element ({size} bytes)", view.index());
    let view_bytes = view
        .offset()
        .checked_add(view.length())
        .and_then(|end| buffer.get(view.offset()..end))
        .with_context(|| format!("buffer view {} runs past its buffer ({} bytes)", view.index(), buffer.len()))?;
    let count = accessor.count();
    let end = count
        .checked_sub(1)
        .and_then(|last| last.checked_mul(stride))
        .and_then(|last| last.checked_add(accessor.offset())?.checked_add(size));
    let end = match end {
        Some(end) if end <= view_bytes.len() => end,
        None if count == 0 => return Ok(Vec::new()),
        _ => bail!("accessor {}: {count} elements run past buffer view {}", accessor.index(), view.index()),
    };
    let data = &view_bytes[accessor.offset()..end];
    Ok((0..count).map(|i| &data[i * stride..i * stride + size]).collect())
}

/// A VEC3 of f32 per element.
fn read_vec3(accessor: &gltf::Accessor<'_>, buffers: &[Vec<u8>]) -> anyhow::Result<Vec<Vec3>> {
    ensure!(
        accessor.dimensions() == Dimensions::Vec3 && accessor.data_type() == DataType::F32,
        "accessor {} is {:?} of {:?}, not VEC3 of FLOAT",
        accessor.index(),
        accessor.dimensions(),
        accessor.data_type()
    );
    let f = |b: &[u8]| f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    Ok(elements(accessor, buffers)?.into_iter().map(|e| Vec3::new(f(&e[0..4]), f(&e[4..8]), f(&e[8..12]))).collect())
}

/// Scalar unsigned indices of 8, 16 or 32 bits.
fn read_indices(accessor: &gltf::Accessor<'_>, buffers: &[Vec<u8>]) -> anyhow::Result<Vec<u32>> {
    ensure!(accessor.dimensions() == Dimensions::Scalar, "accessor {} is not SCALAR", accessor.index());
    let read: fn(&[u8]) -> u32 = match accessor.data_type() {
        DataType::U8 => |b| u32::from(b[0]),
        DataType::U16 => |b| u32::from(u16::from_le_bytes([b[0], b[1]])),
        DataType::U32 => |b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        other => bail!("accessor {}: indices of {other:?}, not unsigned bytes, shorts or ints", accessor.index()),
    };
    Ok(elements(accessor, buffers)?.into_iter().map(read).collect())
}

/// The JSON and the binary chunk of a GLB (glTF 2.0, section 4.4), every length checked.
fn split_glb(bytes: &[u8]) -> anyhow::Result<(&[u8], Option<&[u8]>)> {
    const JSON: u32 = u32::from_le_bytes(*b"JSON");
    const BIN: u32 = u32::from_le_bytes(*b"BIN\0");
    let word = |at: usize| bytes.get(at..at + 4).map(|w| u32::from_le_bytes([w[0], w[1], w[2], w[3]]));
    let version = word(4).context("a GLB shorter than its 12-byte header")?;
    ensure!(version == 2, "GLB version {version}; nbf reads glTF 2.0");
    let length = word(8).context("a GLB shorter than its 12-byte header")? as usize;
    ensure!(length <= bytes.len(), "the GLB header says {length} bytes, the file has {}", bytes.len());
    let mut chunks = Vec::new();
    let mut at = 12usize;
    while at + 8 <= length {
        let (chunk_length, kind) = (word(at).unwrap_or(0) as usize, word(at + 4).unwrap_or(0));
        let end = at.checked_add(8).and_then(|start| start.checked_add(chunk_length)).filter(|&end| end <= length);
        let data = end
            .and_then(|end| bytes.get(at + 8..end))
            .with_context(|| format!("a GLB chunk at byte {at} of {chunk_length} bytes runs past the file"))?;
        chunks.push((kind, data));
        at = at + 8 + chunk_length.next_multiple_of(4);
    }
    match chunks.as_slice() {
        [(JSON, json), rest @ ..] => Ok((json, rest.iter().find(|(kind, _)| *kind == BIN).map(|(_, data)| *data))),
        _ => bail!("a GLB whose first chunk is not its JSON"),
    }
}

/// Every primitive's attributes and indices name an accessor that exists.
fn check_attribute_indices(json: &[u8]) -> anyhow::Result<()> {
    let document: serde_json::Value =
        serde_json::from_slice(json).map_err(|e| anyhow::anyhow!("not a valid glTF 2.0 file: {e}"))?;
    fn list(v: Option<&serde_json::Value>) -> &[serde_json::Value] {
        v.and_then(|v| v.as_array()).map(Vec::as_slice).unwrap_or_default()
    }
    let accessors = list(document.get("accessors")).len() as u64;
    for (m, mesh) in list(document.get("meshes")).iter().enumerate() {
        for (p, primitive) in list(mesh.get("primitives")).iter().enumerate() {
            let attributes = primitive.get("attributes").and_then(|a| a.as_object()).into_iter().flatten();
            let named = attributes.map(|(name, i)| (name.as_str(), i));
            for (name, index) in named.chain(primitive.get("indices").map(|i| ("indices", i))) {
                if index.as_u64().is_none_or(|i| i >= accessors) {
                    bail!("mesh {m} primitive {p}: {name} names no accessor (there are {accessors})");
                }
            }
        }
    }
    Ok(())
}

/// Every buffer's bytes: the GLB's binary chunk, a `data:` URI, or a file beside `path`.
fn buffers(file: &gltf::Gltf, bin: Option<&[u8]>, path: &Path) -> anyhow::Result<Vec<Vec<u8>>> {
    let mut out = Vec::new();
    for buffer in file.buffers() {
        let bytes = match buffer.source() {
            gltf::buffer::Source::Bin => bin.context("buffer 0 is the GLB's binary chunk, which is missing")?.to_vec(),
            gltf::buffer::Source::Uri(uri) if uri.starts_with("data:") => {
                let (_, data) = uri.split_once(";base64,").context("a data: URI that is not base64")?;
                base64(data).with_context(|| format!("buffer {}: bad base64", buffer.index()))?
            }
            gltf::buffer::Source::Uri(uri) => {
                let file_path = path.parent().unwrap_or(Path::new(".")).join(percent_decoded(uri));
                let length = std::fs::metadata(&file_path)
                    .with_context(|| format!("buffer {}: cannot open {}", buffer.index(), file_path.display()))?
                    .len();
                ensure!(length < MAX_MESH_BYTES, "buffer {}: {} is over 4 GiB", buffer.index(), file_path.display());
                std::fs::read(&file_path)
                    .with_context(|| format!("buffer {}: cannot read {}", buffer.index(), file_path.display()))?
            }
        };
        ensure!(
            bytes.len() >= buffer.length(),
            "buffer {} declares {} bytes but has {}",
            buffer.index(),
            buffer.length(),
            bytes.len()
        );
        out.push(bytes);
    }
    Ok(out)
}

/// `%20` and the like in a relative URI.
fn percent_decoded(uri: &str) -> String {
    let bytes = uri.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let hex = bytes.get(i + 1..i + 3).and_then(|h| u8::from_str_radix(std::str::from_utf8(h).ok()?, 16).ok());
        match (bytes[i], hex) {
            (b'%', Some(byte)) => {
                out.push(byte);
                i += 3;
            }
            (b, _) => {
                out.push(b);
                i += 1;
            }
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Standard base64 (RFC 4648), padding optional.
fn base64(text: &str) -> anyhow::Result<Vec<u8>> {
    let value = |c: u8| match c {
        b'A'..=b'Z' => Some(c - b'A'),
        b'a'..=b'z' => Some(c - b'a' + 26),
        b'0'..=b'9' => Some(c - b'0' + 52),
        b'+' => Some(62),
        b'/' => Some(63),
        _ => None,
    };
    let text = text.trim_end_matches('=').as_bytes();
    let mut out = Vec::with_capacity(text.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0u32);
    for &c in text {
        acc = acc << 6 | u32::from(value(c).context("a character outside base64")?);
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    #[test]
    fn base64_and_percent_decoding() {
        assert_eq!(super::base64("aGVsbG8=").unwrap(), b"hello");
        assert_eq!(super::base64("aGVsbG8").unwrap(), b"hello");
        assert!(super::base64("a$").is_err());
        assert_eq!(super::percent_decoded("my%20mesh.bin"), "my mesh.bin");
        assert_eq!(super::percent_decoded("100%"), "100%");
    }
}
