//! The tiled Haar transform a wavelet light encoder reads (format 1.4, FORMAT.md
//! "Wavelet light encoder"): the octahedral map cut into tiles of `tile_side(N)`
//! texels a side, each tile taken through the orthonormal non-standard 2D Haar
//! transform. Orthonormal, so `w . x = H(w) . H(x)`: the trainer transforms the
//! encoder's weight rows with it once, the runtime the light per change, tile by
//! tile, in a tile's worth of memory.
//!
//! Coefficient `tile * T^2 + r * T + c` is row `r`, column `c` of tile `tile`'s
//! transform (tiles numbered row-major over the map, `N / T` a side). A tile's
//! transform works level by level on its top-left `s x s` square (`s = T, T/2, .. 2`):
//! each 2 x 2 block `p q / r s'` at rows `2y, 2y+1`, columns `2x, 2x+1` gives the
//! average `(p + q + r + s') / 2` at `(y, x)`, the horizontal detail `(p - q + r - s') / 2`
//! at `(y, x + s/2)`, the vertical `(p + q - r - s') / 2` at `(y + s/2, x)` and the
//! diagonal `(p - q - r + s') / 2` at `(y + s/2, x + s/2)`.

/// The largest tile side: a tile of one channel is 1,024 floats.
pub const MAX_TILE_SIDE: usize = 32;

/// The tile side for an octahedral side `n` (a power of two): `min(n, 32)`.
pub const fn tile_side(n: usize) -> usize {
    if n < MAX_TILE_SIDE { n } else { MAX_TILE_SIDE }
}

/// Transforms one `side x side` tile (row-major, `side` a power of two) in place;
/// `tmp` holds at least `side * side` floats. Does nothing when the lengths are off.
pub fn forward_tile(tile: &mut [f32], side: usize, tmp: &mut [f32]) {
    let len = side * side;
    let (Some(tile), Some(tmp)) = (tile.get_mut(..len), tmp.get_mut(..len)) else { return };
    let mut s = side;
    while s >= 2 {
        let h = s / 2;
        for y in 0..h {
            for x in 0..h {
                let (top, bottom) = ((2 * y) * side + 2 * x, (2 * y + 1) * side + 2 * x);
                let (p, q, r, t) = (tile[top], tile[top + 1], tile[bottom], tile[bottom + 1]);
                tmp[y * side + x] = 0.5 * (p + q + r + t);
                tmp[y * side + x + h] = 0.5 * (p - q + r - t);
                tmp[(y + h) * side + x] = 0.5 * (p + q - r - t);
                tmp[(y + h) * side + x + h] = 0.5 * (p - q - r + t);
            }
        }
        for row in 0..s {
            tile[row * side..row * side + s].copy_from_slice(&tmp[row * side..row * side + s]);
        }
        s = h;
    }
}

/// Copies tile `tile` of the `n x n` map `map` (row-major, index `j * n + i`) into
/// `out` (`tile_side(n)^2` floats, row-major in the tile). Does nothing when the
/// lengths are off.
pub fn read_tile<T: Copy>(map: &[T], n: usize, tile: usize, out: &mut [T]) {
    let side = tile_side(n);
    let per_row = n / side.max(1);
    let (ty, tx) = (tile / per_row.max(1), tile % per_row.max(1));
    for r in 0..side {
        let start = (ty * side + r) * n + tx * side;
        if let (Some(src), Some(dst)) = (map.get(start..start + side), out.get_mut(r * side..(r + 1) * side)) {
            dst.copy_from_slice(src);
        }
    }
}

/// The whole `n x n` map's coefficients into `out` (`n * n` floats), tile after tile;
/// `tmp` holds at least `tile_side(n)^2` floats. What the trainer applies to each
/// weight row.
pub fn forward_map(map: &[f32], n: usize, out: &mut [f32], tmp: &mut [f32]) {
    let side = tile_side(n);
    let per_tile = side * side;
    for (tile, chunk) in out.chunks_exact_mut(per_tile.max(1)).enumerate().take((n / side.max(1)).pow(2)) {
        read_tile(map, n, tile, chunk);
        forward_tile(chunk, side, tmp);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(n: usize) -> [f32; 64 * 64] {
        let mut m = [0.0f32; 64 * 64];
        for (i, v) in m.iter_mut().take(n * n).enumerate() {
            *v = libm::sinf(i as f32 * 0.37) + (i % 7) as f32 * 0.1;
        }
        m
    }

    #[test]
    fn the_transform_is_orthonormal() {
        // Dot products survive: w . x = H(w) . H(x), for maps of one tile and of many.
        for n in [1usize, 2, 8, 32, 64] {
            let (w, mut x) = (map(n), map(n));
            x.reverse();
            let x = &x[64 * 64 - n * n..];
            let (mut hw, mut hx, mut tmp) = ([0.0; 64 * 64], [0.0; 64 * 64], [0.0; 1024]);
            forward_map(&w[..n * n], n, &mut hw[..n * n], &mut tmp);
            forward_map(x, n, &mut hx[..n * n], &mut tmp);
            let direct: f64 = w.iter().zip(x).map(|(a, b)| f64::from(a * b)).sum();
            let wavelet: f64 = hw.iter().zip(&hx).take(n * n).map(|(a, b)| f64::from(a * b)).sum();
            assert!((direct - wavelet).abs() <= 1e-3 * direct.abs().max(1.0), "n = {n}: {direct} vs {wavelet}");
        }
    }

    #[test]
    fn a_constant_tile_is_one_coefficient() {
        let (mut tile, mut tmp) = ([2.0f32; 16], [0.0; 16]);
        forward_tile(&mut tile, 4, &mut tmp);
        // The average of 16 texels of 2, orthonormal: 2 * sqrt(16) = 8.
        assert!((tile[0] - 8.0).abs() < 1e-6);
        assert!(tile[1..].iter().all(|v| v.abs() < 1e-6), "{tile:?}");
    }

    #[test]
    fn the_documented_layout() {
        // One 2 x 2 tile p q / r s: average, horizontal, vertical, diagonal.
        let (mut tile, mut tmp) = ([1.0f32, 2.0, 3.0, 4.0], [0.0; 4]);
        forward_tile(&mut tile, 2, &mut tmp);
        assert_eq!(tile, [5.0, -1.0, -2.0, 0.0]);
        // Tiles run row-major over the map: tile 1 of a 64 x 64 map starts at column 32.
        let m = map(64);
        let mut out = [0.0f32; 1024];
        read_tile(&m[..], 64, 1, &mut out);
        assert_eq!(out[0], m[32]);
        assert_eq!(out[32], m[64 + 32]);
    }
}
