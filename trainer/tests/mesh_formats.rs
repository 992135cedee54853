//! Mesh loading: every format and variant, the repairs it reports, and clear errors.

use std::io::Write;
use std::path::{Path, PathBuf};

use glam::Vec3;
use nbf_trainer::io::mesh::{UpAxis, load};

/// `bytes` as file `name` in a test's scratch folder.
fn temp(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

fn gz(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

/// A unit square as a quad plus a degenerate triangle, in each format.
const OBJ: &str = "# square\nv 0 0 0\nv 1 0 0\nv 1 0 1\nv 0 0 1\nf 1 4 3 2\nf 1 1 2\n";
const OFF: &str = "OFF\n# square\n4 2 0\n0 0 0\n1 0 0\n1 0 1\n0 0 1\n4 0 3 2 1 255 0 0\n3 0 0 1\n";
const PLY: &str = "ply\nformat ascii 1.0\ncomment square\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 0 1\n0 0 1\n4 0 3 2 1\n3 0 0 1\n";

fn binary_ply(big_endian: bool) -> Vec<u8> {
    let format = if big_endian { "binary_big_endian" } else { "binary_little_endian" };
    let mut out = format!(
        "ply\nformat {format} 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\nproperty uchar red\nelement face 2\nproperty list uchar uint vertex_indices\nend_header\n"
    )
    .into_bytes();
    let f = |v: f32| if big_endian { v.to_be_bytes() } else { v.to_le_bytes() };
    let u = |v: u32| if big_endian { v.to_be_bytes() } else { v.to_le_bytes() };
    for p in [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 1.0], [0.0, 0.0, 1.0]] {
        for c in p {
            out.extend(f(c));
        }
        for c in [0.0, 1.0, 0.0] {
            out.extend(f(c));
        }
        out.push(200);
    }
    out.push(4);
    for i in [0, 3, 2, 1] {
        out.extend(u(i));
    }
    out.push(3);
    for i in [0, 0, 1] {
        out.extend(u(i));
    }
    out
}

#[test]
fn every_format_loads_the_same_square() {
    let dir = nbf_tests::ScratchDir::new("mesh-formats");
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("square.obj", OBJ.into()),
        ("square.off", OFF.into()),
        ("square.ply", PLY.into()),
        ("square_le.ply", binary_ply(false)),
        ("square_be.ply", binary_ply(true)),
        ("square.obj.gz", gz(OBJ.as_bytes())),
        ("square.off.gz", gz(OFF.as_bytes())),
        // The OFF variants: a colour per vertex (dino.off.gz of the extra meshes is
        // COFF), normals, homogeneous coordinates, a dimension line, all together.
        ("colour.off", b"COFF\n4 2 0\n0 0 0 192 192 192 255\n1 0 0 1 2 3 4\n1 0 1 0 0 0 0\n0 0 1 9 9 9 9\n4 0 3 2 1\n3 0 0 1\n".to_vec()),
        ("normals.off", b"NOFF 4 2 0\n0 0 0 0 1 0\n1 0 0 0 1 0\n1 0 1 0 1 0\n0 0 1 0 1 0\n4 0 3 2 1\n3 0 0 1\n".to_vec()),
        ("homogeneous.off", b"4OFF\n4 2 0\n0 0 0 2\n2 0 0 2\n2 0 2 2\n0 0 2 2\n4 0 3 2 1\n3 0 0 1\n".to_vec()),
        ("all.off", b"STCN4nOFF\n3\n4 2 0\n0 0 0 1 0 1 0 0.1 0.2 0.3 1 0.5 0.5\n1 0 0 1 0 1 0 0 0 0 1 0 0\n1 0 1 1 0 1 0 0 0 0 1 0 0\n0 0 1 1 0 1 0 0 0 0 1 0 0\n4 0 3 2 1\n3 0 0 1\n".to_vec()),
        ("square.ply.gz", gz(&binary_ply(false))),
    ];
    for (name, bytes) in cases {
        let (mesh, report) = load(&temp(&dir, name, &bytes), UpAxis::Y).unwrap_or_else(|e| panic!("{name}: {e:#}"));
        assert_eq!(mesh.positions.len(), 4, "{name}");
        assert_eq!(mesh.triangles.len(), 2, "{name}: the quad becomes two triangles");
        assert_eq!(report.polygons_triangulated, 1, "{name}");
        assert_eq!(report.degenerate_triangles_skipped, 1, "{name}");
        for n in &mesh.normals {
            assert!(n.abs_diff_eq(Vec3::Y, 1e-6), "{name}: normal {n}");
        }
        let with_normals = ["square.ply.gz", "normals.off", "all.off"].contains(&name);
        assert_eq!(report.normals_from_file, name.contains("_le") || name.contains("_be") || with_normals, "{name}");
        let extent = mesh.positions.iter().fold(Vec3::ZERO, |m, p| m.max(*p));
        assert!(extent.abs_diff_eq(Vec3::new(1.0, 0.0, 1.0), 1e-6), "{name}: the unit square, not {extent}");
    }
}

#[test]
fn z_up_files_are_turned_y_up() {
    let dir = nbf_tests::ScratchDir::new("mesh-zup");
    let obj = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
    let (mesh, _) = load(&temp(&dir, "zup.obj", obj.as_bytes()), UpAxis::Z).unwrap();
    assert!(mesh.normals[0].abs_diff_eq(Vec3::Y, 1e-6), "a +Z facing triangle faces +Y: {}", mesh.normals[0]);
}

#[test]
fn obj_negative_indices_and_slashes() {
    let dir = nbf_tests::ScratchDir::new("mesh-negative");
    let obj = "v 0 0 0\nv 1 0 0\nv 1 0 1\nvt 0 0\nvn 0 1 0\nf -3/1/1 -1/1/1 -2/1/1\n";
    let (mesh, report) = load(&temp(&dir, "neg.obj", obj.as_bytes()), UpAxis::Y).unwrap();
    assert_eq!(mesh.triangles, vec![[0, 2, 1]]);
    assert!(report.normals_from_file);
}

#[test]
fn bad_meshes_are_clear_errors() {
    let dir = nbf_tests::ScratchDir::new("mesh-bad");
    let cases: Vec<(&str, &[u8], &str)> = vec![
        ("nan.obj", b"v 0 0 0\nv nan 0 0\nv 0 0 1\nf 1 2 3\n", "vertex 1 has a NaN"),
        ("range.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 0 1\n3 0 1 7\n", "uses vertex 7"),
        ("empty.obj", b"# nothing\n", "no vertices"),
        ("flat.obj", b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "no non-degenerate triangles"),
        ("short.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n\0\0\0\0", "ends early"),
        ("counts.off", b"OFF\n99999999 99999999 0\n", "exceed what the file can hold"),
        ("model.stl", b"solid", "unknown mesh format"),
        ("bad.obj.gz", b"not gzip", "not a valid gzip"),
        ("two.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 0 1\n2 0 1\n", "needs at least 3"),
        ("binary.off", b"OFF BINARY\n", "binary OFF is not supported"),
        ("keyword.off", b"FOO\n3 1 0\n", "does not start with an OFF keyword"),
        ("dim4.off", b"nOFF 4\n3 1 0\n", "a dimension of 4"),
        ("w0.off", b"4OFF\n3 1 0\n0 0 0 0\n1 0 0 1\n0 0 1 1\n3 0 1 2\n", "homogeneous coordinate 0"),
        ("nonormal.off", b"NOFF\n3 1 0\n0 0 0\n1 0 0\n0 0 1\n3 0 1 2\n", "needs 3 normal components"),
        // The ray caster's bounds would overflow: refused, not a panic in the BVH builder.
        ("far.obj", b"v 0 0 0\nv 1e20 0 0\nv 0 0 1\nf 1 2 3\n", "beyond 1e15"),
    ];
    for (name, bytes, expected) in cases {
        let path = temp(&dir, name, bytes);
        let message = format!("{:#}", load(&path, UpAxis::Y).unwrap_err());
        assert!(message.contains(expected) && message.contains(name), "{name}: {message}");
    }
    // 64 MiB of zeros in 64 KB of gzip: refused at its first bytes, not inflated whole.
    let bomb = temp(&dir, "bomb.ply.gz", &gz(&vec![0u8; 64 << 20]));
    let message = format!("{:#}", load(&bomb, UpAxis::Y).unwrap_err());
    assert!(message.contains("not a PLY file") && message.contains("bomb.ply.gz"), "{message}");
    let message = format!("{:#}", load(&dir, UpAxis::Y).unwrap_err());
    assert!(message.contains("is a directory"), "{message}");
    let missing = format!("{:#}", load(&PathBuf::from("/nonexistent/mesh.ply"), UpAxis::Y).unwrap_err());
    assert!(missing.contains("/nonexistent/mesh.ply"), "{missing}");
}

#[test]
fn the_floor_lies_under_the_mesh_facing_up() {
    let dir = nbf_tests::ScratchDir::new("mesh-floor");
    let (mut mesh, _) = load(&temp(&dir, "floor.obj", b"v 0 1 0\nv 1 2 0\nv 0 2 1\nf 1 2 3\n"), UpAxis::Y).unwrap();
    let first = mesh.add_floor(3.0, 8);
    assert_eq!(first, 3);
    assert_eq!(mesh.positions.len(), 3 + 64);
    assert_eq!(mesh.triangles.len(), 1 + 2 * 49);
    for &p in &mesh.positions[3..] {
        assert!(p.y < 1.0 && p.y > 0.99, "floor at {p}");
    }
    for t in &mesh.triangles[1..] {
        let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
        assert!((b - a).cross(c - a).y > 0.0, "floor triangles face up");
    }
}

#[test]
#[cfg_attr(nbf_no_assets, ignore = "needs ../shared/assets, which a fresh clone lacks")]
fn real_meshes_load() {
    let Some(assets) = nbf_tests::shared_assets() else { return };
    for (name, vertices) in [("bunny.obj.gz", 34_835), ("bull.off.gz", 6_200), ("dragon_vrip_res4.ply.gz", 5_205)] {
        let (mesh, report) = load(&assets.join("meshes").join(name), UpAxis::Y).unwrap();
        assert_eq!(mesh.positions.len(), vertices, "{name}: {report}");
    }
}
