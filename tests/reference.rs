//! The plain f32 reference forward pass (f64 sums): what the runtime's optimized
//! paths must agree with. Written for clarity, independently of the runtime's
//! kernels; only the octahedral map is shared (the one source of truth).

use nbf_format::{Activation, Blob, DpiHead, LightInput, Network, WaveletSupport};
use nbf_runtime::octahedral::Octahedral;

fn activate(a: Activation, x: f64) -> f64 {
    match a {
        Activation::Identity => x,
        Activation::Relu => x.max(0.0),
        Activation::LeakyRelu(s) => {
            if x > 0.0 {
                x
            } else {
                f64::from(s) * x
            }
        }
        Activation::Sigmoid => 1.0 / (1.0 + (-x).exp()),
        Activation::Tanh => x.tanh(),
        Activation::Softplus => x.exp().ln_1p(),
    }
}

/// Runs `input` through `net`, dequantizing each weight row with the format's accessor.
pub fn forward(net: &Network<'_>, input: &[f64]) -> Vec<f64> {
    forward_reading(net, None, input)
}

/// `forward`, the first layer reading `input`'s coefficients at `support` (a
/// wavelet light encoder, 1.4: row `o` of block `b` reads `input[support.block(b)]`).
fn forward_reading(net: &Network<'_>, support: Option<&WaveletSupport<'_>>, input: &[f64]) -> Vec<f64> {
    let mut x = input.to_vec();
    for (i, layer) in net.iter().enumerate() {
        let mut row = vec![0.0f32; layer.weight.cols];
        let support = support.filter(|_| i == 0);
        x = (0..layer.weight.rows)
            .map(|o| {
                layer.weight.row_into(o, &mut row).unwrap();
                let sum: f64 = match support {
                    Some(s) => {
                        let block = s.block(o / (layer.weight.rows / s.blocks));
                        row.iter().zip(block).map(|(&w, &k)| f64::from(w) * x[usize::from(k)]).sum()
                    }
                    None => row.iter().zip(&x).map(|(&w, &v)| f64::from(w) * v).sum(),
                };
                activate(layer.desc.activation, sum + f64::from(layer.bias[o]))
            })
            .collect();
    }
    x
}

/// The tiled Haar coefficients of an `n x n` map (FORMAT.md, "Wavelet light
/// encoder"), from the definition: tiles of `min(n, 32)` a side, row-major; in each,
/// level after level, every 2 x 2 block's average and three details.
pub fn tiled_haar(map: &[f64], n: usize) -> Vec<f64> {
    let side = n.min(32);
    let mut out = Vec::with_capacity(n * n);
    for ty in 0..n / side {
        for tx in 0..n / side {
            let mut t: Vec<f64> =
                (0..side * side).map(|k| map[(ty * side + k / side) * n + tx * side + k % side]).collect();
            let mut s = side;
            while s > 1 {
                let h = s / 2;
                let old = t.clone();
                let at = |r: usize, c: usize| old[r * side + c];
                for y in 0..h {
                    for x in 0..h {
                        let (p, q, r, u) =
                            (at(2 * y, 2 * x), at(2 * y, 2 * x + 1), at(2 * y + 1, 2 * x), at(2 * y + 1, 2 * x + 1));
                        t[y * side + x] = (p + q + r + u) / 2.0;
                        t[y * side + x + h] = (p - q + r - u) / 2.0;
                        t[(y + h) * side + x] = (p + q - r - u) / 2.0;
                        t[(y + h) * side + x + h] = (p - q - r + u) / 2.0;
                    }
                }
                s = h;
            }
            out.extend(t);
        }
    }
    out
}

/// Per-channel energy and environment latent of an octahedral RGB map.
pub fn encode_light(blob: &Blob<'_>, env: &[[f32; 3]]) -> ([f64; 3], [Vec<f64>; 3]) {
    let n = blob.metadata().resolution;
    let map = Octahedral::new(n);
    let dw: Vec<f64> = (0..map.texel_count()).map(|t| map.solid_angle(t as u32 % n, t as u32 / n)).collect();
    let energy: [f64; 3] =
        std::array::from_fn(|c| env.iter().zip(&dw).map(|(l, w)| f64::from(l[c].max(0.0)) * w).sum());
    let latents = std::array::from_fn(|c| {
        let x: Vec<f64> = env
            .iter()
            .zip(&dw)
            .map(|(l, w)| {
                let share =
                    if energy[c] > 0.0 { dw.len() as f64 * f64::from(l[c].max(0.0)) * w / energy[c] } else { 0.0 };
                match blob.metadata().light_input {
                    LightInput::Linear => share,
                    LightInput::Log1p => share.ln_1p(),
                }
            })
            .collect();
        match blob.light_support() {
            Some(support) => forward_reading(blob.light_encoder(), Some(support), &tiled_haar(&x, n as usize)),
            None => forward(blob.light_encoder(), &x),
        }
    });
    (energy, latents)
}

/// `y_c` of every vertex: the DPI network on `[z_L,c; z_T]`, plus `z_L,c . z_T` when
/// the blob says so (and that alone when the DPI has no layers); for a feature head
/// (1.3) `z_L,c . [z_T; DPI(z_T); 1]`.
pub fn transfer_y(blob: &Blob<'_>, light_latents: &[Vec<f64>; 3]) -> Vec<[f64; 3]> {
    let latents = blob.latents();
    let mut z = vec![0.0f32; latents.cols()];
    (0..latents.rows())
        .map(|v| {
            latents.row_into(v, &mut z).unwrap();
            let dot = |c: usize| -> f64 { light_latents[c].iter().zip(&z).map(|(l, &t)| l * f64::from(t)).sum() };
            let network = |c: usize, dpi: &Network<'_>| -> f64 {
                let input: Vec<f64> = light_latents[c].iter().copied().chain(z.iter().map(|&x| f64::from(x))).collect();
                forward(dpi, &input)[0]
            };
            match blob.dpi_head() {
                DpiHead::FeatureHead(dpi) => {
                    // 1.3: [z_T; f(z_T); 1] weighed by the light latent.
                    let z: Vec<f64> = z.iter().map(|&x| f64::from(x)).collect();
                    let mut features = z.clone();
                    features.extend(forward(dpi, &z));
                    features.push(1.0);
                    std::array::from_fn(|c| light_latents[c].iter().zip(&features).map(|(l, f)| l * f).sum())
                }
                // No DPI layers (1.2): the dot product alone.
                DpiHead::DotProduct => std::array::from_fn(dot),
                DpiHead::NetworkPlusDotProduct(dpi) => std::array::from_fn(|c| network(c, dpi) + dot(c)),
                DpiHead::Network(dpi) => std::array::from_fn(|c| network(c, dpi)),
            }
        })
        .collect()
}

/// Radiance `albedo / pi * E_c * y_c` of every vertex.
pub fn shade(blob: &Blob<'_>, env: &[[f32; 3]], albedo: [f32; 3]) -> Vec<[f64; 3]> {
    let (energy, light) = encode_light(blob, env);
    transfer_y(blob, &light)
        .into_iter()
        .map(|y| std::array::from_fn(|c| f64::from(albedo[c]) / std::f64::consts::PI * energy[c] * y[c]))
        .collect()
}

/// A deterministic, varied HDR environment: a sky gradient and a small bright sun.
pub fn test_environment(n: u32, seed: u64) -> Vec<[f32; 3]> {
    let map = Octahedral::new(n);
    let mut rng = crate::samples::Rng::new(seed);
    let sun = glam::Vec3::new(rng.signed(), 0.5 + 0.5 * rng.signed().abs(), rng.signed()).normalize();
    (0..map.texel_count())
        .map(|t| {
            let d = map.texel_direction(t as u32 % n, t as u32 / n);
            let sky = 0.5 + 0.5 * d.y.max(0.0);
            let boost = if d.dot(sun) > 0.97 { 50.0 } else { 0.0 };
            [sky + boost, 0.8 * sky + boost, 0.6 + 0.1 * d.x + boost * 0.9]
        })
        .collect()
}
