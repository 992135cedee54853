//! Binary glTF 2.0 (`.glb`) of a baked scene, for engines whose own glTF loader
//! should get nbf's per-vertex latents: the mesh (positions, normals, u32 indices),
//! each vertex's stored latents as VEC4 vertex attributes, and the blob itself in the
//! binary chunk, found from the root's `extras.nbf` (layout: `docs/GLTF.md`).

use serde_json::{Value, json};

use crate::io::mesh::Mesh;

/// glTF `componentType` codes.
const BYTE: u32 = 5120;
const UNSIGNED_BYTE: u32 = 5121;
const UNSIGNED_INT: u32 = 5125;
const FLOAT: u32 = 5126;
/// glTF buffer view targets.
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;

/// Per-vertex data to carry as vertex attributes `_NBF_<NAME>_<k>`, four bytes each.
pub struct VertexBytes<'a> {
    /// `LATENT` (int8 latents, BYTE) or `RECORD` (coded records, UNSIGNED_BYTE).
    pub name: &'a str,
    /// Bytes per vertex, a multiple of 4 (zero-padded by the caller).
    pub stride: usize,
    /// `vertex_count * stride` bytes.
    pub bytes: &'a [u8],
    /// Signed (int8 latent codes) or unsigned (record bytes); never normalized, since a
    /// normalized BYTE reads code -128 as -127.
    pub signed: bool,
}

/// Accessors, buffer views and the binary chunk as they are added.
#[derive(Default)]
struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    /// A buffer view of `bytes`, 4-byte aligned in the binary chunk.
    fn view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let mut view = json!({ "buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len() });
        if let Some(target) = target {
            view["target"] = json!(target);
        }
        self.bin.extend_from_slice(bytes);
        self.views.push(view);
        self.views.len() - 1
    }

    /// An accessor over a whole view.
    fn accessor(&mut self, view: usize, component: u32, kind: &str, count: usize, extra: Value) -> usize {
        let mut accessor = json!({ "bufferView": view, "componentType": component, "type": kind, "count": count });
        if let (Some(a), Value::Object(extra)) = (accessor.as_object_mut(), extra) {
            a.extend(extra);
        }
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }
}

/// The `.glb` bytes of `mesh` with `attributes` per vertex, the `blob`, and `nbf`
/// (the blob's description, merged into the root's `extras.nbf`).
pub fn write(mesh: &Mesh, attributes: &[VertexBytes<'_>], blob: &[u8], nbf: Value) -> anyhow::Result<Vec<u8>> {
    let count = mesh.positions.len();
    anyhow::ensure!(count > 0 && mesh.normals.len() == count, "a glTF mesh needs vertices with one normal each");
    let mut b = Builder::default();
    let positions: Vec<f32> = mesh.positions.iter().flat_map(|p| p.to_array()).collect();
    let (lo, hi) = mesh.bounds();
    let view = b.view(bytemuck::cast_slice(&positions), Some(ARRAY_BUFFER));
    let position = b.accessor(view, FLOAT, "VEC3", count, json!({ "min": lo.to_array(), "max": hi.to_array() }));
    let normals: Vec<f32> = mesh.normals.iter().flat_map(|n| n.normalize_or(glam::Vec3::Y).to_array()).collect();
    let view = b.view(bytemuck::cast_slice(&normals), Some(ARRAY_BUFFER));
    let normal = b.accessor(view, FLOAT, "VEC3", count, json!({}));
    let indices: Vec<u32> = mesh.triangles.iter().flatten().copied().collect();
    let view = b.view(bytemuck::cast_slice(&indices), Some(ELEMENT_ARRAY_BUFFER));
    let index = b.accessor(view, UNSIGNED_INT, "SCALAR", indices.len(), json!({}));
    let mut semantic = serde_json::Map::new();
    semantic.insert("POSITION".into(), json!(position));
    semantic.insert("NORMAL".into(), json!(normal));
    for a in attributes {
        anyhow::ensure!(
            a.stride.is_multiple_of(4) && a.bytes.len() == a.stride * count,
            "attribute {}: {} bytes for {count} vertices of {} bytes",
            a.name,
            a.bytes.len(),
            a.stride
        );
        let groups = a.stride / 4;
        for k in 0..groups {
            // One view per VEC4, de-interleaved: engines bind attributes one by one.
            let column: Vec<u8> = a.bytes.chunks_exact(a.stride).flat_map(|v| v[4 * k..4 * k + 4].to_vec()).collect();
            let view = b.view(&column, Some(ARRAY_BUFFER));
            let accessor = b.accessor(view, if a.signed { BYTE } else { UNSIGNED_BYTE }, "VEC4", count, json!({}));
            semantic.insert(format!("_NBF_{}_{k}", a.name), json!(accessor));
        }
    }
    let blob_view = b.view(blob, None);
    let mut extras = json!({ "nbf": { "blob": { "bufferView": blob_view, "byteLength": blob.len() } } });
    if let (Some(target), Value::Object(nbf)) = (extras["nbf"].as_object_mut(), nbf) {
        target.extend(nbf);
    }
    while !b.bin.len().is_multiple_of(4) {
        b.bin.push(0);
    }
    let document = json!({
        "asset": { "version": "2.0", "generator": concat!("nbf ", env!("CARGO_PKG_VERSION")) },
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": [{ "mesh": 0, "name": "nbf scene" }],
        "meshes": [{ "primitives": [{ "attributes": semantic, "indices": index, "mode": 4 }] }],
        "buffers": [{ "byteLength": b.bin.len() }],
        "bufferViews": b.views,
        "accessors": b.accessors,
        "extras": extras,
    });
    let mut json_bytes = serde_json::to_vec(&document)?;
    while !json_bytes.len().is_multiple_of(4) {
        json_bytes.push(b' ');
    }
    let total = 12 + 8 + json_bytes.len() + 8 + b.bin.len();
    let total = u32::try_from(total)
        .map_err(|_| anyhow::anyhow!("a .glb holds at most 4 GiB; this scene needs {total} bytes"))?;
    let mut out = Vec::with_capacity(total as usize);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&total.to_le_bytes());
    out.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json_bytes);
    out.extend_from_slice(&(b.bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&b.bin);
    Ok(out)
}
