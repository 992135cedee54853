//! The view of a picture: a pinhole camera framed on the object, and which surface
//! point every pixel sees (one primary ray per pixel, barycentric weights), computed
//! once per scene and camera.

use glam::Vec3;
use rayon::prelude::*;

use crate::io::mesh::Mesh;
use crate::scene::raycast::{Hit, RayScene};

/// Where the camera looks from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraSettings {
    /// Degrees about the up axis (Y), from +Z towards +X.
    pub azimuth: f32,
    /// Degrees above the horizon.
    pub elevation: f32,
    /// Vertical field of view, degrees.
    pub fov: f32,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// What the view is fitted to.
    pub frame: Frame,
}

/// What the camera fits into its view.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Frame {
    /// Every vertex: the object and its whole floor.
    #[default]
    Scene,
    /// The object alone (the vertices before the floor): larger, the floor's edges cut.
    Object,
    /// The object and the part of the floor it shades under each environment (floor
    /// vertices darker than [`SHADOW_LEVEL`] of the lit floor): a time of day's
    /// shadow, long or short, in view.
    Shadow,
}

/// A floor vertex is in the object's shadow below this fraction of the lit floor's
/// luminance (its 95th percentile).
pub const SHADOW_LEVEL: f32 = 0.8;

impl Default for CameraSettings {
    fn default() -> Self {
        Self { azimuth: 35.0, elevation: 25.0, fov: 30.0, width: 512, height: 512, frame: Frame::Scene }
    }
}

/// Which surface point every pixel sees, computed once per scene and camera.
pub struct Coverage {
    /// Per pixel, row-major from the top: the hit, if the pixel sees the scene.
    pub pixels: Vec<Option<Hit>>,
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    triangles: Vec<[u32; 3]>,
}

/// A pinhole camera framed on a scene: the rays `Coverage` casts, and the same view
/// as a projection matrix, for a GPU rasterizer to draw what the rays see.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Where the camera is.
    pub eye: Vec3,
    /// Unit view direction.
    pub forward: Vec3,
    /// Unit, to the image's right.
    pub right: Vec3,
    /// Unit, to the image's top.
    pub up: Vec3,
    /// `tan` of half the vertical field of view.
    pub tan_half_fov: f32,
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// Nearest and farthest depth of the scene's vertices along `forward`.
    pub depth_range: (f32, f32),
}

impl Camera {
    /// For the scene the camera frames every vertex: it looks at the middle of their
    /// extent across the view, from the closest distance at which all of them are in
    /// it. For the object (`object_vertices`: those before the floor) it looks at the
    /// centre of their bounding box from where its bounding sphere fills the view
    /// (the framing of docs/RESULTS.md); so it does for the shadow, which needs the
    /// radiance ([`Camera::lit`]).
    pub fn new(mesh: &Mesh, object_vertices: usize, camera: &CameraSettings) -> Self {
        let object = &mesh.positions[..object_vertices.min(mesh.positions.len())];
        match camera.frame {
            Frame::Scene => Self::fitting(mesh, &mesh.positions, camera),
            Frame::Object | Frame::Shadow => Self::around(mesh, object, camera),
        }
    }

    /// The camera of `camera.frame` under the radiance `vertex_radiance`: for
    /// [`Frame::Shadow`] it fits the object and the floor vertices in its shadow
    /// (the object alone when the floor has none, the scene when there is neither);
    /// otherwise as [`Camera::new`].
    pub fn lit(mesh: &Mesh, object_vertices: usize, vertex_radiance: &[[f32; 3]], camera: &CameraSettings) -> Self {
        if camera.frame != Frame::Shadow || object_vertices >= mesh.positions.len() {
            return Self::new(mesh, object_vertices, camera);
        }
        let floor: Vec<f32> = vertex_radiance[object_vertices.min(vertex_radiance.len())..]
            .iter()
            .map(|&c| super::picture::luminance(c))
            .filter(|l| l.is_finite())
            .collect();
        let mut sorted = floor.clone();
        sorted.sort_by(f32::total_cmp);
        let lit = sorted.get(sorted.len() * 95 / 100).copied().unwrap_or(0.0);
        let mut framed = mesh.positions[..object_vertices].to_vec();
        framed.extend(
            mesh.positions[object_vertices..]
                .iter()
                .zip(&floor)
                .filter(|&(_, &l)| l < SHADOW_LEVEL * lit)
                .map(|(&p, _)| p),
        );
        // A floor alone, unshaded: there is nothing to frame but the scene.
        if framed.is_empty() {
            return Self::fitting(mesh, &mesh.positions, camera);
        }
        Self::fitting(mesh, &framed, camera)
    }

    /// Looks at the centre of `framed`'s bounding box from where its bounding sphere
    /// fills the view.
    fn around(mesh: &Mesh, framed: &[Vec3], camera: &CameraSettings) -> Self {
        let view = View::of(camera);
        let (lo, hi) = bounds(framed);
        let radius = ((hi - lo) * 0.5).length().max(1e-6);
        view.camera(mesh, (lo + hi) * 0.5, radius / view.half_fov.sin() * 1.05)
    }

    /// Looks at the middle of `framed`'s extent across the view from the closest
    /// distance at which all of it is in view.
    fn fitting(mesh: &Mesh, framed: &[Vec3], camera: &CameraSettings) -> Self {
        let view = View::of(camera);
        let (right, up, forward, tan) = (view.right, view.up, view.forward, view.half_fov.tan());
        let (lo, hi) = bounds(framed);
        let radius = ((hi - lo) * 0.5).length().max(1e-6);
        let aspect = camera.width as f32 / camera.height.max(1) as f32;
        let extent =
            |axis: Vec3| framed.iter().fold((f32::MAX, f32::MIN), |(a, b), p| (a.min(p.dot(axis)), b.max(p.dot(axis))));
        let ((x0, x1), (y0, y1), (z0, z1)) = (extent(right), extent(up), extent(forward));
        let center = right * (x0 + x1) * 0.5 + up * (y0 + y1) * 0.5 + forward * (z0 + z1) * 0.5;
        // A point at depth z (along `forward`, from the centre) and offsets x, y is
        // in view from distance d when |x| <= (d + z) tan aspect and |y| <= (d + z) tan.
        let fit = framed
            .iter()
            .map(|&p| {
                let d = p - center;
                (d.dot(right).abs() / (tan * aspect)).max(d.dot(up).abs() / tan) - d.dot(forward)
            })
            .fold(radius * 1e-3, f32::max);
        view.camera(mesh, center, fit * 1.05)
    }

    /// The primary ray's direction through the centre of pixel `(x, y)` (row 0 at
    /// the top), unit length.
    pub fn ray(&self, x: u32, y: u32) -> Vec3 {
        let aspect = self.width as f32 / self.height.max(1) as f32;
        let sx = ((x as f32 + 0.5) / self.width as f32 * 2.0 - 1.0) * self.tan_half_fov * aspect;
        let sy = (1.0 - (y as f32 + 0.5) / self.height as f32 * 2.0) * self.tan_half_fov;
        (self.forward + self.right * sx + self.up * sy).normalize()
    }

    /// World to clip space for a rasterizer with y up and depth in [0, 1] (WebGPU,
    /// D3D, Metal): pixel centres see along [`Camera::ray`]. The near and far planes
    /// bracket every vertex (a tenth of the nearest depth closer, 1% farther).
    pub fn view_projection(&self) -> glam::Mat4 {
        let aspect = self.width as f32 / self.height.max(1) as f32;
        let far = self.depth_range.1.max(1e-6) * 1.01;
        let near = (self.depth_range.0 * 0.9).max(far * 1e-4);
        use glam::camera::rh::{proj::directx, view::look_to_mat4};
        directx::perspective(2.0 * self.tan_half_fov.atan(), aspect, near, far)
            * look_to_mat4(self.eye, self.forward, self.up)
    }
}

/// A view's orientation, before it is placed.
struct View {
    forward: Vec3,
    right: Vec3,
    up: Vec3,
    half_fov: f32,
    width: u32,
    height: u32,
}

impl View {
    fn of(camera: &CameraSettings) -> Self {
        let (az, el) = (camera.azimuth.to_radians(), camera.elevation.to_radians());
        let forward = -Vec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos());
        let right = forward.cross(Vec3::Y).normalize_or(Vec3::X);
        let up = right.cross(forward);
        let half_fov = (camera.fov.to_radians() * 0.5).max(1e-3);
        Self { forward, right, up, half_fov, width: camera.width, height: camera.height }
    }

    /// The camera `distance` back from `center`; its depth range brackets every vertex.
    fn camera(&self, mesh: &Mesh, center: Vec3, distance: f32) -> Camera {
        let eye = center - self.forward * distance;
        let depth_range = mesh
            .positions
            .iter()
            .map(|&p| (p - eye).dot(self.forward))
            .fold((f32::MAX, f32::MIN), |(a, b), z| (a.min(z), b.max(z)));
        Camera {
            eye,
            forward: self.forward,
            right: self.right,
            up: self.up,
            tan_half_fov: self.half_fov.tan(),
            width: self.width,
            height: self.height,
            depth_range,
        }
    }
}

fn bounds(points: &[Vec3]) -> (Vec3, Vec3) {
    points.iter().fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(lo, hi), &p| (lo.min(p), hi.max(p)))
}

impl Coverage {
    /// Casts one primary ray per pixel from the camera [`Camera::new`] frames.
    pub fn new(mesh: &Mesh, object_vertices: usize, camera: &CameraSettings) -> Self {
        Self::from_camera(mesh, &Camera::new(mesh, object_vertices, camera))
    }

    /// Casts one primary ray per pixel from `camera`.
    pub fn from_camera(mesh: &Mesh, camera: &Camera) -> Self {
        let (w, h) = (camera.width, camera.height);
        let scene = RayScene::new(&mesh.positions, &mesh.triangles);
        let pixels =
            (0..w * h).into_par_iter().map(|i| scene.closest_hit(camera.eye, camera.ray(i % w, i / w))).collect();
        Self { pixels, width: w, height: h, triangles: mesh.triangles.clone() }
    }

    /// Linear radiance per pixel (`None`: background) from per-vertex radiance.
    pub fn shade(&self, vertex_radiance: &[[f32; 3]]) -> Vec<Option<[f32; 3]>> {
        self.pixels
            .iter()
            .map(|hit| {
                hit.map(|h| {
                    let tri = self.triangles[h.triangle as usize];
                    let mut out = [0.0; 3];
                    for (k, &v) in tri.iter().enumerate() {
                        for c in 0..3 {
                            out[c] += h.weights[k] * vertex_radiance[v as usize][c];
                        }
                    }
                    out
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_projection_sees_along_the_rays() {
        let positions = vec![Vec3::ZERO, Vec3::new(1.0, 0.5, 0.0), Vec3::new(0.0, 1.0, 1.0)];
        let mesh = Mesh { normals: vec![Vec3::Y; 3], positions, triangles: vec![[0, 1, 2]] };
        let settings = CameraSettings { width: 64, height: 48, ..CameraSettings::default() };
        let camera = Camera::new(&mesh, 3, &settings);
        let clip = camera.view_projection();
        for (x, y) in [(0, 0), (63, 0), (10, 47), (32, 24)] {
            let (near, far) = camera.depth_range;
            let depth = 0.5 * (near + far);
            let point = camera.eye + camera.ray(x, y) * depth / camera.ray(x, y).dot(camera.forward);
            let ndc = clip.project_point3(point);
            let pixel = ((ndc.x + 1.0) * 0.5 * 64.0, (1.0 - ndc.y) * 0.5 * 48.0);
            assert!(
                (pixel.0 - (x as f32 + 0.5)).abs() < 1e-3 && (pixel.1 - (y as f32 + 0.5)).abs() < 1e-3,
                "{pixel:?}"
            );
            assert!(ndc.z > 0.0 && ndc.z < 1.0);
        }
        // Every vertex is between the planes.
        assert!(mesh.positions.iter().all(|&p| (0.0..1.0).contains(&clip.project_point3(p).z)));
    }

    #[test]
    fn the_shadow_frame_holds_the_object_and_its_shadow_not_the_whole_floor() {
        // A small object at the origin, a 10 x 10 floor, and a shadow on it at x in [2, 3].
        let mut positions: Vec<Vec3> = (0..8)
            .map(|i| Vec3::new(0.1 * (i & 1) as f32, 0.2 * (i >> 2) as f32, 0.1 * ((i >> 1) & 1) as f32))
            .collect();
        let object = positions.len();
        positions
            .extend((0..21 * 21).map(|i| Vec3::new((i % 21) as f32 * 0.5 - 5.0, 0.0, (i / 21) as f32 * 0.5 - 5.0)));
        let radiance: Vec<[f32; 3]> = positions
            .iter()
            .enumerate()
            .map(
                |(i, p)| {
                    if i >= object && (2.0..=3.0).contains(&p.x) && p.z.abs() <= 0.5 { [0.3; 3] } else { [1.0; 3] }
                },
            )
            .collect();
        let mesh = Mesh { normals: vec![Vec3::Y; positions.len()], positions, triangles: vec![[0, 1, 2]] };
        let in_view = |camera: &Camera, p: Vec3| {
            let ndc = camera.view_projection().project_point3(p);
            (p - camera.eye).dot(camera.forward) > 0.0 && ndc.x.abs() <= 1.0 && ndc.y.abs() <= 1.0
        };
        let settings = CameraSettings { frame: Frame::Shadow, ..CameraSettings::default() };
        let shadow = Camera::lit(&mesh, object, &radiance, &settings);
        let object_only = Camera::new(&mesh, object, &CameraSettings { frame: Frame::Object, ..settings });
        let dark: Vec<Vec3> =
            mesh.positions.iter().zip(&radiance).filter(|(_, c)| c[0] < 1.0).map(|(&p, _)| p).collect();
        assert!(dark.len() >= 6);
        assert!(dark.iter().chain(&mesh.positions[..object]).all(|&p| in_view(&shadow, p)));
        for corner in [Vec3::new(5.0, 0.0, 5.0), Vec3::new(-5.0, 0.0, 5.0), Vec3::new(5.0, 0.0, -5.0)] {
            let ndc = shadow.view_projection().project_point3(corner);
            assert!(!in_view(&shadow, corner), "the lit floor's corner {corner} is in view at {ndc}");
        }
        assert!(dark.iter().any(|&p| !in_view(&object_only, p)));
        // Without a shadow on the floor the frame is the object's.
        let lit = vec![[1.0; 3]; mesh.positions.len()];
        let bare = Camera::lit(&mesh, object, &lit, &settings);
        assert!(!in_view(&bare, Vec3::new(2.5, 0.0, 0.0)));
        // A floor alone and unshaded frames the scene.
        let floor_only = Camera::lit(&mesh, 0, &lit, &settings);
        assert!(floor_only.eye.is_finite() && mesh.positions.iter().all(|&p| in_view(&floor_only, p)));
    }
}
