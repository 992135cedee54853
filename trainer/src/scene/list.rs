//! Scene lists: a level as one TOML file, its objects (meshes placed by transforms)
//! and an optional floor under them all. `nbf bake --scene-list` bakes every object
//! against the whole scene (objects shadow each other) into one bake per object;
//! `nbf export` and `nbf eval` then take the same file. The format is in
//! docs/SCENES.md.

use std::ops::Range;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail, ensure};
use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::io::mesh::{self, Mesh, UpAxis};

/// The name of the floor's part: its bake is `floor.bake`, its blob `floor.nbf`.
pub const FLOOR: &str = "floor";

/// The most objects a scene list may hold.
const MAX_OBJECTS: usize = 65_536;

/// A scene list, validated, its mesh paths resolved against the file's folder.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneList {
    /// The file it was read from.
    pub path: PathBuf,
    /// The objects, in the file's order.
    pub objects: Vec<Object>,
    /// The floor under every object, if any.
    pub floor: Option<Floor>,
}

/// One object: a mesh placed in the scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    /// Its name, unique in the list: its files are `NAME.bake` and `NAME.nbf`.
    pub name: String,
    /// The mesh file.
    pub mesh: PathBuf,
    /// The mesh file's up axis.
    pub up: UpAxis,
    /// Where it stands.
    pub transform: Transform,
}

/// Scale, then rotation, then translation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    /// Uniform scale, > 0 (so that normals only rotate).
    pub scale: f32,
    /// Rotation about the world's X, then Y, then Z axis.
    pub rotation: Quat,
    /// Translation.
    pub translation: Vec3,
}

impl Transform {
    /// The point in the scene.
    pub fn point(&self, p: Vec3) -> Vec3 {
        self.translation + self.rotation * (p * self.scale)
    }

    /// The normal in the scene.
    pub fn normal(&self, n: Vec3) -> Vec3 {
        (self.rotation * n).normalize_or(Vec3::Y)
    }
}

/// The floor: as `nbf bake --floor`, but under the whole scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Floor {
    /// Side as a multiple of the scene's larger horizontal extent.
    pub size: f32,
    /// Vertices per side.
    pub resolution: u32,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileToml {
    floor: Option<FloorToml>,
    #[serde(default)]
    object: Vec<ObjectToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FloorToml {
    #[serde(default = "default_floor_size")]
    size: f32,
    #[serde(default = "default_floor_resolution")]
    resolution: u32,
}

fn default_floor_size() -> f32 {
    3.0
}

fn default_floor_resolution() -> u32 {
    64
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ObjectToml {
    name: String,
    mesh: PathBuf,
    #[serde(default)]
    up: UpAxis,
    #[serde(default)]
    translation: [f32; 3],
    /// Degrees.
    #[serde(default)]
    rotation: [f32; 3],
    #[serde(default = "default_scale")]
    scale: f32,
}

fn default_scale() -> f32 {
    1.0
}

impl SceneList {
    /// Reads and validates a scene list; errors name the file, the object and what
    /// is wrong. Meshes are not opened yet (`assemble` does).
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let name = path.display();
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read scene list {name}"))?;
        Self::parse(&text, path).with_context(|| format!("{name} is not a valid scene list"))
    }

    /// A scene list from its text; `path` is where relative mesh paths start from.
    pub fn parse(text: &str, path: &Path) -> anyhow::Result<Self> {
        let file: FileToml = toml::from_str(text)?;
        ensure!(!file.object.is_empty(), "it lists no object ([[object]] with a name and a mesh)");
        ensure!(file.object.len() <= MAX_OBJECTS, "{} objects, at most {MAX_OBJECTS}", file.object.len());
        let base = path.parent().unwrap_or(Path::new(""));
        let mut objects: Vec<Object> = Vec::with_capacity(file.object.len());
        for (k, o) in file.object.into_iter().enumerate() {
            let what = format!("object {k} ({})", o.name);
            check_name(&o.name).with_context(|| what.clone())?;
            if let Some(j) = objects.iter().position(|p| p.name == o.name) {
                bail!("{what}: the name is already object {j}'s (names name the output files)");
            }
            ensure!(
                o.translation.iter().chain(&o.rotation).all(|v| v.is_finite()),
                "{what}: translation and rotation must be finite"
            );
            ensure!(o.scale.is_finite() && o.scale > 0.0, "{what}: scale {} must be a positive number", o.scale);
            let [x, y, z] = o.rotation.map(f32::to_radians);
            let rotation = Quat::from_rotation_z(z) * Quat::from_rotation_y(y) * Quat::from_rotation_x(x);
            let transform = Transform { scale: o.scale, rotation, translation: Vec3::from_array(o.translation) };
            objects.push(Object { name: o.name, mesh: base.join(o.mesh), up: o.up, transform });
        }
        let floor = file
            .floor
            .map(|f| {
                ensure!(f.size > 0.0 && f.size <= 100.0, "floor: size {} must be in (0, 100]", f.size);
                ensure!((2..=1024).contains(&f.resolution), "floor: resolution {} must be 2 to 1024", f.resolution);
                Ok(Floor { size: f.size, resolution: f.resolution })
            })
            .transpose()?;
        Ok(Self { path: path.to_path_buf(), objects, floor })
    }

    /// The parts a bake writes, in order: every object, then the floor.
    pub fn part_names(&self) -> Vec<&str> {
        let mut names: Vec<&str> = self.objects.iter().map(|o| o.name.as_str()).collect();
        if self.floor.is_some() {
            names.push(FLOOR);
        }
        names
    }

    /// The part named `name`, or the `name`-th (from 0) when it is a number.
    pub fn find_part(&self, name: &str) -> anyhow::Result<&str> {
        let names = self.part_names();
        if let Some(&found) = names.iter().find(|&&n| n == name) {
            return Ok(found);
        }
        if let Ok(k) = name.parse::<usize>() {
            return names.get(k).copied().with_context(|| {
                format!(
                    "{}: part {k} does not exist, it has {} (objects, then the floor)",
                    self.path.display(),
                    names.len()
                )
            });
        }
        bail!("{}: no object is named {name:?} (it has {})", self.path.display(), names.join(", "))
    }

    /// Loads every mesh, places it and adds the floor: the scene the bake casts rays in.
    pub fn assemble(&self) -> anyhow::Result<Assembled> {
        let mut mesh = Mesh::default();
        let mut parts = Vec::with_capacity(self.objects.len() + 1);
        for o in &self.objects {
            let (m, report) =
                mesh::load(&o.mesh, o.up).with_context(|| format!("{}: object {}", self.path.display(), o.name))?;
            eprintln!(
                "{}: {} vertices, {} triangles; {report}",
                o.mesh.display(),
                m.positions.len(),
                m.triangles.len()
            );
            let first = mesh.positions.len() as u32;
            let triangles = mesh.triangles.len();
            ensure!(
                u64::from(first) + m.positions.len() as u64 <= u64::from(u32::MAX),
                "{}: more than 2^32 vertices in all",
                self.path.display()
            );
            mesh.positions.extend(m.positions.iter().map(|&p| o.transform.point(p)));
            mesh.normals.extend(m.normals.iter().map(|&n| o.transform.normal(n)));
            mesh.triangles.extend(m.triangles.iter().map(|t| t.map(|i| i + first)));
            parts.push(Part {
                name: o.name.clone(),
                source: o.mesh.display().to_string(),
                vertices: first..mesh.positions.len() as u32,
                triangles: triangles..mesh.triangles.len(),
                floor: false,
            });
        }
        if let Some(floor) = self.floor {
            let triangles = mesh.triangles.len();
            let first = mesh.add_floor(floor.size, floor.resolution);
            parts.push(Part {
                name: FLOOR.into(),
                source: format!("the floor of {}", self.path.display()),
                vertices: first..mesh.positions.len() as u32,
                triangles: triangles..mesh.triangles.len(),
                floor: true,
            });
        }
        Ok(Assembled { mesh, parts })
    }
}

/// Names become file names: letters, digits, `_`, `-` and `.`, not first.
fn check_name(name: &str) -> anyhow::Result<()> {
    ensure!(
        !name.is_empty()
            && name.len() <= 64
            && !name.starts_with('.')
            && name.chars().all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c)),
        "a name is 1 to 64 letters, digits, '_', '-' or '.' (not first), as it names files"
    );
    ensure!(name != FLOOR, "\"{FLOOR}\" is the floor's name (add a [floor] table for one)");
    Ok(())
}

/// A scene list's meshes in one mesh, and where each part lies in it.
#[derive(Debug, Clone)]
pub struct Assembled {
    /// Every object placed, then the floor.
    pub mesh: Mesh,
    /// The parts, in `SceneList::part_names` order.
    pub parts: Vec<Part>,
}

/// One object, or the floor, inside `Assembled::mesh`.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// Its name.
    pub name: String,
    /// Where it came from (a bake's `source`).
    pub source: String,
    /// Its vertices.
    pub vertices: Range<u32>,
    /// Its triangles.
    pub triangles: Range<usize>,
    /// Whether it is the floor.
    pub floor: bool,
}

impl Assembled {
    /// The part named `name`.
    pub fn part(&self, name: &str) -> anyhow::Result<&Part> {
        self.parts.iter().find(|p| p.name == name).with_context(|| format!("no part is named {name}"))
    }

    /// The part's own mesh, in scene coordinates, its vertices numbered from 0.
    pub fn part_mesh(&self, part: &Part) -> Mesh {
        let (v, t) = (part.vertices.start as usize..part.vertices.end as usize, part.triangles.clone());
        Mesh {
            positions: self.mesh.positions[v.clone()].to_vec(),
            normals: self.mesh.normals[v].to_vec(),
            triangles: self.mesh.triangles[t].iter().map(|t| t.map(|i| i - part.vertices.start)).collect(),
        }
    }
}

/// `scene.json`, beside the one blob `nbf export --scene-list --pretrained` writes for
/// a whole scene list: where each part's vertices are in it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneBlobManifest {
    /// The blob's file name, in the same folder.
    pub blob: String,
    /// The scene list it was exported from.
    pub scene_list: String,
    /// Every part, in order.
    pub parts: Vec<PartRange>,
}

/// A part's vertices in a scene blob.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartRange {
    /// The part's name.
    pub name: String,
    /// Its first vertex in the blob.
    pub first_vertex: u32,
    /// Its vertices.
    pub vertex_count: u32,
}

impl SceneBlobManifest {
    /// The manifest's file name.
    pub const FILE: &str = "scene.json";

    /// Reads `dir`/scene.json.
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        let path = dir.join(Self::FILE);
        let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{} is not a scene blob's manifest", path.display()))
    }

    /// Where part `name` is.
    pub fn part(&self, name: &str) -> anyhow::Result<&PartRange> {
        self.parts.iter().find(|p| p.name == name).with_context(|| format!("{} has no part {name}", Self::FILE))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> anyhow::Result<SceneList> {
        SceneList::parse(text, Path::new("levels/level.toml"))
    }

    #[test]
    fn reads_objects_transforms_and_the_floor() {
        let list = parse(
            r#"
            [floor]
            size = 2.0

            [[object]]
            name = "rock"
            mesh = "meshes/rock.obj"
            translation = [1.0, 0.0, -2.0]
            rotation = [0.0, 90.0, 0.0]
            scale = 2.0

            [[object]]
            name = "tree-1"
            mesh = "/abs/tree.ply.gz"
            up = "z"
            "#,
        )
        .unwrap();
        assert_eq!(list.part_names(), ["rock", "tree-1", FLOOR]);
        assert_eq!(list.objects[0].mesh, Path::new("levels/meshes/rock.obj"));
        assert_eq!(list.objects[1].mesh, Path::new("/abs/tree.ply.gz"));
        assert_eq!(list.objects[1].up, UpAxis::Z);
        assert_eq!(list.floor, Some(Floor { size: 2.0, resolution: 64 }));
        // Scale 2, a quarter turn about Y (+X goes to -Z), then the translation.
        let p = list.objects[0].transform.point(Vec3::X);
        assert!((p - Vec3::new(1.0, 0.0, -4.0)).length() < 1e-5, "{p}");
        let n = list.objects[0].transform.normal(Vec3::X);
        assert!((n - Vec3::NEG_Z).length() < 1e-5, "{n}");
        assert_eq!(list.find_part("1").unwrap(), "tree-1");
        assert_eq!(list.find_part("floor").unwrap(), FLOOR);
        assert!(list.find_part("3").unwrap_err().to_string().contains("part 3 does not exist"));
        assert!(list.find_part("bush").unwrap_err().to_string().contains("rock, tree-1, floor"));
    }

    #[test]
    fn bad_lists_say_what_is_wrong() {
        let object = |extra: &str| format!("[[object]]\nname = \"a\"\nmesh = \"a.obj\"\n{extra}\n");
        for (text, expected) in [
            (String::new(), "lists no object"),
            (object("") + &object(""), "already object 0's"),
            (object("scale = 0.0"), "positive"),
            (object("scale = -1.0"), "positive"),
            (object("colour = 1"), "unknown field"),
            (object("up = \"x\""), "unknown variant"),
            (object("translation = [1.0, 2.0]"), "expected an array of length 3"),
            ("[[object]]\nname = \"floor\"\nmesh = \"a.obj\"".into(), "the floor's name"),
            ("[[object]]\nname = \"../a\"\nmesh = \"a.obj\"".into(), "names files"),
            ("[[object]]\nmesh = \"a.obj\"".into(), "missing field `name`"),
            (object("") + "[floor]\nsize = 0.0", "size 0 must be"),
            (object("") + "[floor]\nresolution = 1", "resolution 1 must be"),
        ] {
            let e = format!("{:#}", parse(&text).unwrap_err());
            assert!(e.contains(expected), "{text:?}: {e}");
        }
    }
}
