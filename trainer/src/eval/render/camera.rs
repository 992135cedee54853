//! The view of a picture: a pinhole camera framed on the object, and which surface
//! point every pixel sees (one primary ray per pixel, barycentric weights), computed
//! once per scene and camera.

use glam::Vec3;
use rayon::prelude::*;

use crate::io::mesh::Mesh;
use crate::scene::raycast::{Hit, Scene};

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
}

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
    /// (the framing of docs/RESULTS.md).
    pub fn new(mesh: &Mesh, object_vertices: usize, camera: &CameraSettings) -> Self {
        let framed = match camera.frame {
            Frame::Scene => &mesh.positions[..],
            Frame::Object => &mesh.positions[..object_vertices.min(mesh.positions.len())],
        };
        let (lo, hi) =
            framed.iter().fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(lo, hi), &p| (lo.min(p), hi.max(p)));
        let (az, el) = (camera.azimuth.to_radians(), camera.elevation.to_radians());
        let back = Vec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos());
        let half_fov = (camera.fov.to_radians() * 0.5).max(1e-3);
        let forward = -back;
        let right = forward.cross(Vec3::Y).normalize_or(Vec3::X);
        let up = right.cross(forward);
        let tan = half_fov.tan();
        let aspect = camera.width as f32 / camera.height.max(1) as f32;
        let radius = ((hi - lo) * 0.5).length().max(1e-6);
        let (center, distance) = match camera.frame {
            Frame::Object => ((lo + hi) * 0.5, radius / half_fov.sin() * 1.05),
            Frame::Scene => {
                let extent = |axis: Vec3| {
                    framed.iter().fold((f32::MAX, f32::MIN), |(a, b), p| (a.min(p.dot(axis)), b.max(p.dot(axis))))
                };
                let ((x0, x1), (y0, y1), (z0, z1)) = (extent(right), extent(up), extent(forward));
                let center = right * (x0 + x1) * 0.5 + up * (y0 + y1) * 0.5 + forward * (z0 + z1) * 0.5;
                // A point at depth z (along `forward`, from the centre) and offsets x,
                // y is in view from distance d when |x| <= (d + z) tan aspect and
                // |y| <= (d + z) tan.
                let fit = framed
                    .iter()
                    .map(|&p| {
                        let d = p - center;
                        (d.dot(right).abs() / (tan * aspect)).max(d.dot(up).abs() / tan) - d.dot(forward)
                    })
                    .fold(radius * 1e-3, f32::max);
                (center, fit * 1.05)
            }
        };
        let eye = center + back * distance;
        let depth_range = mesh
            .positions
            .iter()
            .map(|&p| (p - eye).dot(forward))
            .fold((f32::MAX, f32::MIN), |(a, b), z| (a.min(z), b.max(z)));
        Self { eye, forward, right, up, tan_half_fov: tan, width: camera.width, height: camera.height, depth_range }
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

impl Coverage {
    /// Casts one primary ray per pixel from the camera [`Camera::new`] frames.
    pub fn new(mesh: &Mesh, object_vertices: usize, camera: &CameraSettings) -> Self {
        Self::from_camera(mesh, &Camera::new(mesh, object_vertices, camera))
    }

    /// Casts one primary ray per pixel from `camera`.
    pub fn from_camera(mesh: &Mesh, camera: &Camera) -> Self {
        let (w, h) = (camera.width, camera.height);
        let scene = Scene::new(&mesh.positions, &mesh.triangles);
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
}
