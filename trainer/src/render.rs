//! Pictures of a baked scene: a camera framed on the object, one primary ray per
//! pixel, per-vertex radiance interpolated with barycentrics, then one tone mapping
//! shared by every method of a comparison (the paper's figure 3).

use std::path::Path;

use anyhow::Context as _;
use glam::Vec3;
use rayon::prelude::*;

use crate::mesh::Mesh;
use crate::output::write_atomically;
use crate::raycast::{Hit, Scene};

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
}

impl Default for CameraSettings {
    fn default() -> Self {
        Self { azimuth: 35.0, elevation: 25.0, fov: 30.0, width: 512, height: 512 }
    }
}

/// Background of every picture: neutral grey, 8-bit sRGB.
pub const BACKGROUND: [u8; 3] = [110, 110, 110];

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

impl Coverage {
    /// Casts the primary rays. The camera frames the object's bounding box
    /// (`object_vertices`: the vertices before the floor) so that it fills the view.
    pub fn new(mesh: &Mesh, object_vertices: usize, camera: &CameraSettings) -> Self {
        let object = &mesh.positions[..object_vertices.min(mesh.positions.len())];
        let (lo, hi) =
            object.iter().fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(lo, hi), &p| (lo.min(p), hi.max(p)));
        let center = (lo + hi) * 0.5;
        let radius = ((hi - lo) * 0.5).length().max(1e-6);
        let (az, el) = (camera.azimuth.to_radians(), camera.elevation.to_radians());
        let back = Vec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos());
        let half_fov = (camera.fov.to_radians() * 0.5).max(1e-3);
        let distance = radius / half_fov.sin() * 1.05;
        let eye = center + back * distance;
        let forward = -back;
        let right = forward.cross(Vec3::Y).normalize_or(Vec3::X);
        let up = right.cross(forward);
        let scene = Scene::new(&mesh.positions, &mesh.triangles);
        let (w, h) = (camera.width, camera.height);
        let tan = half_fov.tan();
        let aspect = w as f32 / h.max(1) as f32;
        let pixels = (0..w * h)
            .into_par_iter()
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let sx = ((x as f32 + 0.5) / w as f32 * 2.0 - 1.0) * tan * aspect;
                let sy = (1.0 - (y as f32 + 0.5) / h as f32 * 2.0) * tan;
                scene.closest_hit(eye, (forward + right * sx + up * sy).normalize())
            })
            .collect();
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

/// Rec. 709 luminance.
fn luminance(c: [f32; 3]) -> f32 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

/// The exposure that maps the 99th-percentile luminance of `reference`'s covered
/// pixels to 1.0; used unchanged for every method of the comparison.
pub fn exposure(reference: &[Option<[f32; 3]>]) -> f32 {
    let mut l: Vec<f32> = reference.iter().flatten().map(|&c| luminance(c)).filter(|l| l.is_finite()).collect();
    if l.is_empty() {
        return 1.0;
    }
    let k = ((l.len() as f64 * 0.99) as usize).min(l.len() - 1);
    let (_, p99, _) = l.select_nth_unstable_by(k, f32::total_cmp);
    if *p99 > 0.0 { 1.0 / *p99 } else { 1.0 }
}

/// The sRGB transfer curve of a linear value in [0, 1].
fn srgb(x: f32) -> f32 {
    if x <= 0.003_130_8 { 12.92 * x } else { 1.055 * x.powf(1.0 / 2.4) - 0.055 }
}

/// An 8-bit sRGB picture; `covered` marks the pixels that see the scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Picture {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// RGB, row-major from the top.
    pub rgb: Vec<[u8; 3]>,
    /// Pixels that see the scene.
    pub covered: Vec<bool>,
}

impl Picture {
    /// Linear radiance, times `exposure`, through the sRGB curve, clamped, 8 bits.
    pub fn tone_map(linear: &[Option<[f32; 3]>], exposure: f32, width: u32, height: u32) -> Self {
        let rgb = linear
            .iter()
            .map(|p| match p {
                Some(c) => c.map(|x| (srgb((x * exposure).clamp(0.0, 1.0)) * 255.0 + 0.5) as u8),
                None => BACKGROUND,
            })
            .collect();
        Self { width, height, rgb, covered: linear.iter().map(Option::is_some).collect() }
    }

    /// `|self - reference| * 5` per channel on covered pixels (the paper's error
    /// image), background elsewhere.
    pub fn error_x5(&self, reference: &Picture) -> Picture {
        let rgb = self
            .rgb
            .iter()
            .zip(&reference.rgb)
            .zip(&self.covered)
            .map(|((a, b), &covered)| {
                if covered {
                    std::array::from_fn(|c| (a[c].abs_diff(b[c]) as u32 * 5).min(255) as u8)
                } else {
                    BACKGROUND
                }
            })
            .collect();
        Picture { rgb, ..self.clone() }
    }

    /// Writes a PNG, atomically.
    pub fn save_png(&self, path: &Path) -> anyhow::Result<()> {
        let mut bytes = Vec::new();
        let flat: Vec<u8> = self.rgb.iter().flatten().copied().collect();
        image::ImageEncoder::write_image(
            image::codecs::png::PngEncoder::new(&mut bytes),
            &flat,
            self.width,
            self.height,
            image::ExtendedColorType::Rgb8,
        )
        .with_context(|| format!("encoding {}", path.display()))?;
        write_atomically(path, &bytes)
    }

    /// Pictures side by side (a row), then rows stacked: a contact sheet. Every
    /// picture must have the same size.
    pub fn sheet(rows: &[Vec<&Picture>]) -> Picture {
        let (w, h) = rows.first().and_then(|r| r.first()).map_or((0, 0), |p| (p.width, p.height));
        let cols = rows.iter().map(Vec::len).max().unwrap_or(0) as u32;
        let (sw, sh) = (w * cols, h * rows.len() as u32);
        let mut rgb = vec![BACKGROUND; (sw * sh) as usize];
        for (r, row) in rows.iter().enumerate() {
            for (c, p) in row.iter().enumerate() {
                for y in 0..h {
                    let src = &p.rgb[(y * w) as usize..((y + 1) * w) as usize];
                    let at = ((r as u32 * h + y) * sw + c as u32 * w) as usize;
                    rgb[at..at + w as usize].copy_from_slice(src);
                }
            }
        }
        Picture { width: sw, height: sh, rgb, covered: vec![false; (sw * sh) as usize] }
    }
}
