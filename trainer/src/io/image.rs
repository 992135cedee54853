//! Equirectangular images: reading Radiance .hdr and OpenEXR files (sizes checked
//! from the header before anything is allocated), writing .hdr, and finding the maps
//! in named folders.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail, ensure};
use glam::Vec3;
use nbf_runtime::resample::Equirect;

/// A decoded equirectangular image, linear RGB, negatives clamped to 0.
#[derive(Debug, Clone)]
pub struct EquirectImage {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// Row-major pixels, row 0 at the top (+Y).
    pub pixels: Vec<[f32; 3]>,
}

impl EquirectImage {
    /// The view the runtime's resampler takes.
    pub fn view(&self) -> Equirect<'_> {
        Equirect { width: self.width, height: self.height, pixels: &self.pixels }
    }

    /// Radiance in direction `d` (nearest pixel), as the Monte Carlo check reads it.
    pub fn lookup(&self, d: Vec3) -> [f32; 3] {
        let theta = d.y.clamp(-1.0, 1.0).acos();
        let phi = d.z.atan2(d.x).rem_euclid(std::f32::consts::TAU);
        let x = ((phi / std::f32::consts::TAU * self.width as f32) as u32).min(self.width - 1);
        let y = ((theta / std::f32::consts::PI * self.height as f32) as u32).min(self.height - 1);
        self.pixels[(y * self.width + x) as usize]
    }

    /// The exact solid angle of a pixel of row `y`.
    pub fn pixel_solid_angle(&self, y: usize) -> f64 {
        let h = f64::from(self.height);
        let (t0, t1) = (std::f64::consts::PI * y as f64 / h, std::f64::consts::PI * (y + 1) as f64 / h);
        std::f64::consts::TAU / f64::from(self.width) * (t0.cos() - t1.cos())
    }

    /// Each channel's integral over the sphere, `sum L dw`, from the pixels' exact
    /// solid angles.
    pub fn energy(&self) -> [f64; 3] {
        let mut e = [0.0f64; 3];
        for (y, row) in self.pixels.chunks_exact(self.width as usize).enumerate() {
            let dw = self.pixel_solid_angle(y);
            for p in row {
                for c in 0..3 {
                    e[c] += f64::from(p[c]) * dw;
                }
            }
        }
        e
    }
}

/// The largest environment image read: 16384 x 8192 pixels (1.5 GB as f32 RGB).
const MAX_PIXELS: usize = 16384 * 8192;

/// Reads an .hdr (Radiance RGBE) or .exr file. Negative values (left by lossy DWA
/// compression) are clamped to 0; NaN or infinity is an error.
pub fn load_equirect(path: &Path) -> anyhow::Result<EquirectImage> {
    let name = path.display();
    let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    ensure!(!path.is_dir(), "{name} is a directory, not an environment map");
    let len = std::fs::metadata(path).with_context(|| format!("cannot open {name}"))?.len();
    ensure!(len > 0, "{name} is empty (0 bytes)");
    // The size from the header, before any pixel is allocated.
    let check_size = |w: usize, h: usize| {
        ensure!(
            w.saturating_mul(h) <= MAX_PIXELS,
            "{name}: {w}x{h} pixels is larger than nbf reads ({} megapixels at most)",
            MAX_PIXELS >> 20
        );
        Ok(())
    };
    let (width, height, mut pixels) = match ext.as_str() {
        "exr" => {
            use exr::prelude::*;
            let meta = exr::meta::MetaData::read_from_file(path, false)
                .with_context(|| format!("cannot read the header of OpenEXR file {name}"))?;
            let header = meta.headers.first().with_context(|| format!("{name}: an OpenEXR file without layers"))?;
            check_size(header.layer_size.width(), header.layer_size.height())?;
            let image = read_first_rgba_layer_from_file(
                path,
                |resolution, _| (resolution.width(), vec![[0.0f32; 3]; resolution.width() * resolution.height()]),
                |(w, pixels), position, (r, g, b, _a): (f32, f32, f32, f32)| {
                    pixels[position.y() * *w + position.x()] = [r, g, b];
                },
            )
            .with_context(|| format!("cannot read OpenEXR file {name}"))?;
            let size = image.layer_data.size;
            (size.width() as u32, size.height() as u32, image.layer_data.channel_data.pixels.1)
        }
        "hdr" => {
            let (w, h) = image::image_dimensions(path)
                .with_context(|| format!("cannot read the header of Radiance HDR file {name}"))?;
            check_size(w as usize, h as usize)?;
            let image =
                image::open(path).with_context(|| format!("cannot read Radiance HDR file {name}"))?.into_rgb32f();
            let (w, h) = image.dimensions();
            (w, h, image.pixels().map(|p| p.0).collect())
        }
        _ => bail!("{name}: unknown environment format (expected .hdr or .exr)"),
    };
    ensure!(width >= 2 && height >= 1, "{name}: image of {width}x{height} pixels is too small");
    if width != 2 * height {
        eprintln!("warning: {name} is {width}x{height}, not 2:1; reading it as latitude-longitude anyway");
    }
    if let Some(i) = pixels.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        bail!("{name}: pixel ({}, {}) is NaN or infinite", i as u32 % width, i as u32 / width);
    }
    for p in &mut pixels {
        *p = p.map(|c| c.max(0.0));
    }
    Ok(EquirectImage { width, height, pixels })
}

/// Files named directly, and the .hdr / .exr files inside named folders, sorted.
pub fn collect_files(inputs: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(input)
                .with_context(|| format!("cannot list {}", input.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.extension().is_some_and(|e| e.eq_ignore_ascii_case("hdr") || e.eq_ignore_ascii_case("exr"))
                })
                .collect();
            found.sort();
            files.extend(found);
        } else {
            files.push(input.clone());
        }
    }
    ensure!(!files.is_empty(), "no .hdr or .exr files in {inputs:?}");
    Ok(files)
}

/// Writes `image` as a Radiance .hdr, atomically.
pub fn write_hdr(image: &EquirectImage, path: &Path) -> anyhow::Result<()> {
    let rgb: Vec<image::Rgb<f32>> = image.pixels.iter().map(|&p| image::Rgb(p)).collect();
    let mut bytes = Vec::new();
    image::codecs::hdr::HdrEncoder::new(&mut bytes)
        .encode(&rgb, image.width as usize, image.height as usize)
        .with_context(|| format!("cannot encode {}", path.display()))?;
    crate::io::output::write_atomically(path, &bytes)
}
