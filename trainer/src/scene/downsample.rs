//! A bake at a coarser octahedral resolution, from the same rays: what a perfect code
//! at that resolution would reach (the reference's rows "the truth at N = 32" and
//! "N = 64", scored against the truth they come from).
//!
//! A texel of side `n` is the union of `f x f` texels of side `N = f n` (the map is a
//! square grid on the unfolded octahedron), so its transfer is the solid-angle-weighted
//! mean of theirs, `T_I = sum_{t in I} T_t dw_t / dw_I`: with a light averaged over
//! the same texel, `sum_I L_I T_I dw_I` is the integral at side `n` exactly.

use std::path::Path;

use anyhow::ensure;
use half::f16;
use nbf_runtime::octahedral::Octahedral;
use rayon::prelude::*;

use super::bake::{Bake, BakeInfo, BakeSettings, BakeStorage, bake_specs, write_mesh};
use super::truth::solid_angles;
use crate::io::datafile::{DataFileWriter, Kind};

/// Rows per chunk of the pass (4,096 rows of N = 128 images are 256 MiB of f32).
const ROWS: usize = 4096;

/// Writes `input` averaged down to side `n` (which must divide its side) as a bake of
/// f16 images into `out`; the file appears only when complete.
pub fn downsample(input: &Path, n: u32, out: &Path) -> anyhow::Result<()> {
    let bake = Bake::open(input)?;
    let info = bake.info();
    let fine = info.settings.resolution;
    ensure!(
        n >= 1 && n <= fine && fine % n == 0,
        "{}: its side {fine} is not a multiple of --res {n} (the coarse texels must be unions of its texels)",
        input.display()
    );
    let weights = Weights::new(fine, n);
    let settings = BakeSettings { resolution: n, ..info.settings };
    let coarse = BakeInfo { settings, downsampled_from: Some(info.downsampled_from.unwrap_or(fine)), ..info.clone() };
    let mesh = bake.mesh()?;
    let specs = bake_specs(&mesh, coarse.vertex_count, BakeStorage::Images, n);
    let mut writer = DataFileWriter::create(out, Kind::Bake, &serde_json::to_value(&coarse)?, specs)?;
    write_mesh(&mut writer, &mesh)?;
    let rows = bake.rows()?;
    let progress = crate::io::progress::bar(rows.len() as u64, "downsampling");
    for at in (0..rows.len()).step_by(ROWS) {
        let end = (at + ROWS).min(rows.len());
        let block: Vec<f16> = (at..end)
            .into_par_iter()
            .map_init(
                || vec![0.0; rows.texels()],
                |row, r| {
                    rows.row_into(r, row);
                    weights.apply(row)
                },
            )
            .flatten_iter()
            .collect();
        writer.write(bytemuck::cast_slice(&block))?;
        bake.release(at..end);
        progress.inc((end - at) as u64);
    }
    progress.finish_and_clear();
    writer.finish()?;
    Ok(())
}

/// Each fine texel's coarse texel and the share of its solid angle in it.
struct Weights {
    fine: u32,
    factor: u32,
    coarse_texels: usize,
    /// `dw_t / dw_I` of every fine texel `t`, in texel order.
    share: Vec<f64>,
}

impl Weights {
    fn new(fine: u32, n: u32) -> Self {
        let factor = fine / n;
        let fine_angles = solid_angles(fine);
        let map = Octahedral::new(n);
        let share = (0..fine * fine)
            .map(|t| {
                let (i, j) = (t % fine, t / fine);
                f64::from(fine_angles[t as usize]) / map.solid_angle(i / factor, j / factor)
            })
            .collect();
        Self { fine, factor, coarse_texels: (n * n) as usize, share }
    }

    /// One fine image averaged into the coarse texels.
    fn apply(&self, image: &[f32]) -> Vec<f16> {
        let n = self.fine / self.factor;
        let mut sums = vec![0.0f64; self.coarse_texels];
        for (t, (&v, &w)) in image.iter().zip(&self.share).enumerate() {
            let (i, j) = (t as u32 % self.fine, t as u32 / self.fine);
            sums[((j / self.factor) * n + i / self.factor) as usize] += f64::from(v) * w;
        }
        sums.into_iter().map(f16::from_f64).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::bake::rays::bake_to_file;
    use crate::scene::truth::y;

    /// The coarse bake integrates any light that is constant on its texels as the fine
    /// bake does, within f16 rounding: the same rays, integrated exactly at side n.
    #[test]
    fn a_downsampled_bake_integrates_coarse_lights_as_the_fine_one() {
        let dir = std::env::temp_dir().join(format!("nbf-downsample-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mesh = crate::scene::bake::rays::tests::shaded_floor();
        let settings = BakeSettings { resolution: 16, rays_per_texel: 2, seed: 3, ..BakeSettings::default() };
        let (fine_path, coarse_path) = (dir.join("fine.bake"), dir.join("coarse.bake"));
        bake_to_file(&mesh, None, "floor", &settings, None, &fine_path).unwrap();
        downsample(&fine_path, 4, &coarse_path).unwrap();
        let (fine, coarse) = (Bake::open(&fine_path).unwrap(), Bake::open(&coarse_path).unwrap());
        assert_eq!(coarse.info().settings.resolution, 4);
        assert_eq!(coarse.info().downsampled_from, Some(16));
        // A light of a value per coarse texel, seen at both sides.
        let light4: Vec<f32> = (0..16).map(|t| 1.0 + (t * 7 % 5) as f32).collect();
        let light16: Vec<f32> = (0..256).map(|t| light4[((t / 16) / 4 * 4 + (t % 16) / 4) as usize]).collect();
        let (fine_rows, coarse_rows) = (fine.rows().unwrap(), coarse.rows().unwrap());
        let mut lit = 0;
        for r in 0..fine_rows.len() {
            let a = y(&light16, &fine_rows.row(r), &solid_angles(16));
            let b = y(&light4, &coarse_rows.row(r), &solid_angles(4));
            assert!((a - b).abs() <= 2e-3 * a.abs().max(1e-3), "row {r}: {a} at 16, {b} at 4");
            lit += usize::from(a > 0.1);
        }
        assert!(lit > 0, "no row saw the light");
        let err = downsample(&fine_path, 5, &dir.join("x.bake")).unwrap_err().to_string();
        assert!(err.contains("fine.bake") && err.contains("multiple of --res 5"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
