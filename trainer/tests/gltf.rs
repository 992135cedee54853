//! glTF 2.0 in: a real mesh written as `.gltf` (external buffer, node hierarchy with
//! transforms, 8/16/32-bit indices, normals) and as `.glb`, loaded and baked like
//! its source; bad files are clear errors naming the file.

use std::path::{Path, PathBuf};

use glam::{Mat4, Quat, Vec3};
use nbf_trainer::io::mesh::{Mesh, UpAxis, load};
use nbf_trainer::scene::bake::rays::bake_to_file;
use nbf_trainer::scene::bake::{Bake, BakeSettings};
use serde_json::json;

fn scratch(name: &str) -> nbf_tests::ScratchDir {
    nbf_tests::ScratchDir::new(&format!("gltf-{name}"))
}

/// The demo's dragon (a real scan, 5,205 vertices), as nbf loads it.
fn dragon() -> Mesh {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("demo/dragon_vrip_res4.ply.gz");
    load(&path, UpAxis::Y).unwrap().0
}

/// Little-endian bytes, padded to 4.
fn padded(mut bytes: Vec<u8>) -> Vec<u8> {
    while !bytes.len().is_multiple_of(4) {
        bytes.push(0);
    }
    bytes
}

/// `mesh` as a `.gltf` with its buffer in `name.bin`: the triangles split into three
/// primitives with u8, u16 and u32 indices (each over its own vertices), placed by a
/// parent node (translation, uniform scale) and a child (rotation). Returns the path
/// and the transform the nodes apply.
fn write_gltf(dir: &Path, name: &str, mesh: &Mesh) -> (PathBuf, Mat4) {
    let mut bin = Vec::new();
    let (mut views, mut accessors, mut primitives) = (Vec::new(), Vec::new(), Vec::new());
    let mut view = |bin: &mut Vec<u8>, bytes: Vec<u8>, target: u32| {
        let offset = bin.len();
        bin.extend(padded(bytes.clone()));
        views.push(json!({ "buffer": 0, "byteOffset": offset, "byteLength": bytes.len(), "target": target }));
        views.len() - 1
    };
    // Three parts of the triangles: 40 (u8 indices over at most 120 vertices), then
    // half the rest as u16, the rest as u32.
    let t = &mesh.triangles;
    let parts = [(&t[..40], 5121u32), (&t[40..t.len() / 2], 5123), (&t[t.len() / 2..], 5125)];
    for (triangles, component) in parts {
        // Each part gets its own vertices, renumbered in order of first use.
        let mut map = std::collections::HashMap::new();
        let mut order = Vec::new();
        let local: Vec<u32> = triangles
            .iter()
            .flatten()
            .map(|&v| {
                *map.entry(v).or_insert_with(|| {
                    order.push(v);
                    order.len() as u32 - 1
                })
            })
            .collect();
        let positions: Vec<u8> =
            order.iter().flat_map(|&v| mesh.positions[v as usize].to_array()).flat_map(f32::to_le_bytes).collect();
        let normals: Vec<u8> =
            order.iter().flat_map(|&v| mesh.normals[v as usize].to_array()).flat_map(f32::to_le_bytes).collect();
        let indices: Vec<u8> = match component {
            5121 => local.iter().map(|&i| u8::try_from(i).unwrap()).collect(),
            5123 => local.iter().flat_map(|&i| u16::try_from(i).unwrap().to_le_bytes()).collect(),
            _ => local.iter().flat_map(|&i| i.to_le_bytes()).collect(),
        };
        let (lo, hi) = order.iter().fold((Vec3::MAX, Vec3::MIN), |(lo, hi), &v| {
            (lo.min(mesh.positions[v as usize]), hi.max(mesh.positions[v as usize]))
        });
        let p = view(&mut bin, positions, 34962);
        let n = view(&mut bin, normals, 34962);
        let i = view(&mut bin, indices, 34963);
        let count = order.len();
        accessors.push(json!({ "bufferView": p, "componentType": 5126, "type": "VEC3", "count": count, "min": lo.to_array(), "max": hi.to_array() }));
        accessors.push(json!({ "bufferView": n, "componentType": 5126, "type": "VEC3", "count": count }));
        accessors.push(json!({ "bufferView": i, "componentType": component, "type": "SCALAR", "count": local.len() }));
        let a = accessors.len();
        primitives.push(json!({ "attributes": { "POSITION": a - 3, "NORMAL": a - 2 }, "indices": a - 1 }));
    }
    let (translation, scale, rotation) = (Vec3::new(0.5, -0.25, 2.0), 3.0f32, Quat::from_rotation_y(0.7));
    let document = json!({
        "asset": { "version": "2.0" },
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": [
            { "children": [1], "translation": translation.to_array(), "scale": [scale, scale, scale] },
            { "mesh": 0, "rotation": rotation.to_array() },
        ],
        "meshes": [{ "primitives": primitives }],
        "buffers": [{ "uri": format!("{name} data.bin").replace(' ', "%20"), "byteLength": bin.len() }],
        "bufferViews": views,
        "accessors": accessors,
    });
    std::fs::write(dir.join(format!("{name} data.bin")), &bin).unwrap();
    let path = dir.join(format!("{name}.gltf"));
    std::fs::write(&path, serde_json::to_vec_pretty(&document).unwrap()).unwrap();
    let transform = Mat4::from_scale_rotation_translation(Vec3::splat(scale), Quat::IDENTITY, translation)
        * Mat4::from_quat(rotation);
    (path, transform)
}

/// Positions of `mesh` sorted, so that meshes with their vertices in another order
/// compare equal.
fn sorted_positions(mesh: &Mesh) -> Vec<[f32; 3]> {
    let mut p: Vec<[f32; 3]> = mesh.positions.iter().map(|v| v.to_array()).collect();
    p.sort_by(|a, b| a.partial_cmp(b).unwrap());
    p
}

#[test]
fn a_gltf_with_nodes_and_every_index_width_loads_as_its_source_transformed() {
    let dir = scratch("nodes");
    let source = dragon();
    let (path, transform) = write_gltf(&dir, "dragon", &source);
    let (mesh, report) = load(&path, UpAxis::Y).unwrap();
    assert!(report.normals_from_file, "{report}");
    assert_eq!(mesh.triangles.len(), source.triangles.len());
    // The vertices the triangles use (a glTF primitive holds no others), transformed.
    let mut used: Vec<u32> = source.triangles.iter().flatten().copied().collect();
    used.sort_unstable();
    used.dedup();
    let expected = Mesh {
        positions: used.iter().map(|&v| transform.transform_point3(source.positions[v as usize])).collect(),
        ..Mesh::default()
    };
    // Vertices are duplicated where two primitives share them: compare the sets.
    let (mut got, mut want) = (sorted_positions(&mesh), sorted_positions(&expected));
    got.dedup();
    want.dedup();
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(&want) {
        assert!(Vec3::from(*g).distance(Vec3::from(*w)) < 1e-4, "{g:?} against {w:?}");
    }
    // Normals turn with the rotation (the scale is uniform).
    let rotation = Quat::from_rotation_y(0.7);
    let n0 = source.normals[source.triangles[0][0] as usize];
    let first = mesh.triangles[0][0] as usize;
    assert!(mesh.normals[first].distance(rotation * n0) < 1e-5, "{} against {}", mesh.normals[first], rotation * n0);
}

#[test]
fn a_glb_bakes_like_the_mesh_it_was_written_from() {
    let dir = scratch("bake");
    let source = dragon();
    let glb = nbf_trainer::io::mesh::gltf::write(&source, &[], &[0u8; 64], json!({})).unwrap();
    let path = dir.join("dragon.glb");
    std::fs::write(&path, &glb).unwrap();
    let (mesh, _) = load(&path, UpAxis::Y).unwrap();
    assert_eq!(
        (&mesh.positions, &mesh.triangles),
        (&source.positions, &source.triangles),
        "a .glb nbf wrote loads back"
    );
    assert!(mesh.normals.iter().zip(&source.normals).all(|(a, b)| a.distance(*b) < 1e-6), "normals round-trip");
    let settings = BakeSettings { resolution: 8, rays_per_texel: 1, ..BakeSettings::default() };
    let bake = |mesh: &Mesh, name: &str| {
        let out = dir.join(name);
        bake_to_file(mesh, None, name, &settings, Some(0..300), &out).unwrap();
        // The stored rays (visibility bits at one ray per texel), which the normals'
        // last bit does not change.
        Bake::open(&out).unwrap().stored_bytes().unwrap().0.to_vec()
    };
    let (glb, ply) = (bake(&mesh, "glb.bake"), bake(&source, "ply.bake"));
    assert!(glb.iter().any(|&b| b != 0) && glb == ply, "the same mesh bakes the same");
}

#[test]
fn bad_gltf_files_are_clear_errors() {
    let dir = scratch("bad");
    let source = dragon();
    let (path, _) = write_gltf(&dir, "dragon", &source);
    let document: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let error = |name: &str, edit: &dyn Fn(&mut serde_json::Value)| {
        let mut d = document.clone();
        edit(&mut d);
        let path = dir.join(name);
        std::fs::write(&path, serde_json::to_vec(&d).unwrap()).unwrap();
        let e = format!("{:#}", load(&path, UpAxis::Y).unwrap_err());
        assert!(e.contains(name), "the error names the file: {e}");
        e
    };
    let e = error("past.gltf", &|d| d["accessors"][0]["count"] = json!(1_000_000));
    assert!(e.contains("run past"), "{e}");
    let e = error("type.gltf", &|d| d["accessors"][0]["type"] = json!("VEC2"));
    assert!(e.contains("not VEC3 of FLOAT"), "{e}");
    let e = error("missing.gltf", &|d| d["buffers"][0]["uri"] = json!("nowhere.bin"));
    assert!(e.contains("nowhere.bin"), "{e}");
    let e = error("cycle.gltf", &|d| d["nodes"][1]["children"] = json!([0]));
    assert!(e.contains("levels") || e.contains("valid glTF"), "{e}");
    let e = error("lines.gltf", &|d| {
        for p in d["meshes"][0]["primitives"].as_array_mut().unwrap() {
            p["mode"] = json!(1);
        }
    });
    assert!(e.contains("no triangles"), "{e}");
    let truncated = dir.join("truncated.glb");
    let glb = nbf_trainer::io::mesh::gltf::write(&source, &[], &[], json!({})).unwrap();
    std::fs::write(&truncated, &glb[..glb.len() / 2]).unwrap();
    let e = format!("{:#}", load(&truncated, UpAxis::Y).unwrap_err());
    assert!(e.contains("truncated.glb"), "{e}");
}
