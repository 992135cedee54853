// nbf: every vertex's radiance on the GPU, from the latents the blob stores and the
// per-lighting-change block `Model::gpu_light` fills (runtime/src/gpu.rs documents it
// byte by byte). One invocation per vertex; what it computes is what
// `nbf_runtime::Model::shade` computes (`nbf-gpu`'s tests hold it to 1e-3):
//
//   y_c = z_L,c . z_T                                  (blobs without DPI layers)
//   y_c = DPI([z_L,c; z_T]) (+ z_L,c . z_T)            (with a DPI network)
//   y_c = z_L,c[..D] . z_T + z_L,c[D..D+H] . f(z_T) + z_L,c[D+H]
//                                                      (a feature head, 1.3: the
//                                                      network f of z_T alone)
//   B_c = albedo_c * E_c / pi * y_c
//
// The constants, `Params` and `activate` (common.wgsl) come first, from the host's
// one copy of them (runtime/gpu/src/contract.rs, `shader_source`); this file is the
// shader's body.
//
// Buffers (`nbf-gpu` builds them from the blob once):
//   latents   the transfer latents, per `params.kind`:
//             LATENT_F32: rows of `dim` words; LATENT_INT8: int8 codes packed 4 to
//             a word, rows of `row_words` words (dequantized with `latent_table`:
//             scale[k], then zero_point[k] as f32 at dim + k); LATENT_CODED: coded
//             records, `row_words` words each (FORMAT.md, "Coded latents": bit i of
//             the record is bit i % 32 of word i / 32), decoded with `code_table`
//             (width | codebook base << 8 per cluster and column) and `latent_table`
//             (the codebook)
//   layers    the DPI network after the light half of its first layer: per layer
//             LAYER_WORDS words (inputs, outputs, weight offset, bias offset or
//             NO_BIAS, activation code, leaky slope as f32 bits); layer 0 is the
//             transfer half of the first layer (its bias is in the light block), or
//             for a feature head the whole first layer
//   weights   their weights (row-major [outputs, inputs]) and biases, f32
//   radiance  the output: RGB f32 of vertex v at 3 v, for the whole model (a
//             dispatch writes vertices first_vertex .. first_vertex + vertex_count),
//             so that a vertex stage can read it as a float32x3 attribute

struct Light {
    energy_over_pi: vec4<f32>,
    latent: array<vec4<f32>, 768>,      // 3 * MAX_LATENT / 4
    first_layer: array<vec4<f32>, 192>, // 3 * MAX_HIDDEN / 4
}

@group(0) @binding(0) var<uniform> light: Light;
@group(0) @binding(1) var<uniform> params: Params;
@group(0) @binding(2) var<storage, read> latents: array<u32>;
@group(0) @binding(3) var<storage, read> latent_table: array<f32>;
@group(0) @binding(4) var<storage, read> code_table: array<u32>;
@group(0) @binding(5) var<storage, read> layers: array<u32>;
@group(0) @binding(6) var<storage, read> weights: array<f32>;
@group(0) @binding(7) var<storage, read_write> radiance: array<f32>;

fn light_latent(c: u32, k: u32) -> f32 {
    let i = c * MAX_LATENT + k;
    return light.latent[i / 4u][i % 4u];
}

fn light_first_layer(c: u32, h: u32) -> f32 {
    let i = c * MAX_HIDDEN + h;
    return light.first_layer[i / 4u][i % 4u];
}

// `width` bits (0..=8) of the record starting at word `base`, from bit `offset`.
fn record_bits(base: u32, offset: u32, width: u32) -> u32 {
    if (width == 0u) {
        return 0u;
    }
    let word = base + offset / 32u;
    let shift = offset % 32u;
    var value = latents[word] >> shift;
    if (shift + width > 32u) {
        value = value | (latents[word + 1u] << (32u - shift));
    }
    return value & ((1u << width) - 1u);
}

// The int8 code of dimension k of row v, sign-extended.
fn int8_code(v: u32, k: u32) -> i32 {
    let word = latents[v * params.row_words + k / 4u];
    return bitcast<i32>(word << (24u - 8u * (k % 4u))) >> 24u;
}

// Coefficient k of `cluster`'s block in the coded record at word `base`; its bits
// start at `*bit`, which moves past them.
fn coded_latent(base: u32, cluster: u32, k: u32, bit: ptr<function, u32>) -> f32 {
    let entry = code_table[cluster * params.block + k];
    let width = entry & 0xffu;
    let value = latent_table[(entry >> 8u) + record_bits(base, *bit, width)];
    *bit += width;
    return value;
}

// z_T of vertex v, dimension k (LATENT_F32 and LATENT_INT8).
fn matrix_latent(v: u32, k: u32) -> f32 {
    if (params.kind == LATENT_F32) {
        return bitcast<f32>(latents[v * params.dim + k]);
    }
    return latent_table[k] * (f32(int8_code(v, k)) - latent_table[params.dim + k]);
}

var<private> z: array<f32, MAX_DPI_LATENT>;
var<private> t: array<f32, MAX_HIDDEN>;
var<private> a: array<f32, MAX_HIDDEN>;
var<private> b: array<f32, MAX_HIDDEN>;

// Layers `first..` of the network on a (filled with their input), leaving the
// output in a; returns its width.
fn layers_from(first: u32, width: u32) -> u32 {
    var outputs = width;
    for (var l = first; l < params.layer_count; l++) {
        let at = l * LAYER_WORDS;
        let inputs = layers[at];
        outputs = layers[at + 1u];
        let w = layers[at + 2u];
        let bias = layers[at + 3u];
        for (var o = 0u; o < outputs; o++) {
            var sum = 0.0;
            if (bias != NO_BIAS) {
                sum = weights[bias + o];
            }
            for (var i = 0u; i < inputs; i++) {
                sum += weights[w + o * inputs + i] * a[i];
            }
            b[o] = activate(sum, layers[at + 4u], bitcast<f32>(layers[at + 5u]));
        }
        for (var o = 0u; o < outputs; o++) {
            a[o] = b[o];
        }
    }
    return outputs;
}

// y_c of the DPI network for channel c, from z (filled) and t (its first layer's
// transfer half).
fn dpi(c: u32) -> f32 {
    let width = layers[1];
    let first_activation = layers[4];
    let first_slope = bitcast<f32>(layers[5]);
    for (var h = 0u; h < width; h++) {
        a[h] = activate(light_first_layer(c, h) + t[h], first_activation, first_slope);
    }
    layers_from(1u, width);
    return a[0];
}

// y of the three channels for an MLP on [z_L; z_T], from z (filled): the transfer
// half of its first layer once, the rest per channel (and the dot product).
fn mlp_head() -> vec3<f32> {
    let width = layers[1];
    let w = layers[2];
    for (var h = 0u; h < width; h++) {
        var sum = 0.0;
        for (var k = 0u; k < params.dim; k++) {
            sum += weights[w + h * params.dim + k] * z[k];
        }
        t[h] = sum;
    }
    var y = vec3<f32>(dpi(0u), dpi(1u), dpi(2u));
    if (params.dot_product != 0u) {
        for (var k = 0u; k < params.dim; k++) {
            y += z[k] * vec3<f32>(light_latent(0u, k), light_latent(1u, k), light_latent(2u, k));
        }
    }
    return y;
}

// y of the three channels for a feature head, from z (filled): the network of z
// once, then each channel's weights of z, of the features and its constant.
fn feature_head() -> vec3<f32> {
    for (var k = 0u; k < params.dim; k++) {
        a[k] = z[k];
    }
    let features = layers_from(0u, params.dim);
    var y = vec3<f32>(0.0);
    for (var k = 0u; k < params.dim; k++) {
        y += z[k] * vec3<f32>(light_latent(0u, k), light_latent(1u, k), light_latent(2u, k));
    }
    for (var j = 0u; j < features; j++) {
        let k = params.dim + j;
        y += a[j] * vec3<f32>(light_latent(0u, k), light_latent(1u, k), light_latent(2u, k));
    }
    let k = params.dim + features;
    return y + vec3<f32>(light_latent(0u, k), light_latent(1u, k), light_latent(2u, k));
}

@compute @workgroup_size(64)
fn shade(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= params.vertex_count) {
        return;
    }
    let v = params.first_vertex + id.x;
    var y = vec3<f32>(0.0);
    if (params.layer_count == 0u) {
        // The dot product alone, streamed.
        if (params.kind == LATENT_CODED) {
            let base = v * params.row_words;
            let cluster = record_bits(base, 0u, params.cluster_bits);
            var bit = params.cluster_bits;
            for (var k = 0u; k < params.block; k++) {
                let value = coded_latent(base, cluster, k, &bit);
                let j = cluster * params.block + k;
                y += value * vec3<f32>(light_latent(0u, j), light_latent(1u, j), light_latent(2u, j));
            }
        } else {
            for (var k = 0u; k < params.dim; k++) {
                let value = matrix_latent(v, k);
                y += value * vec3<f32>(light_latent(0u, k), light_latent(1u, k), light_latent(2u, k));
            }
        }
    } else {
        // z_T in full, then the network's transfer half of the first layer once.
        for (var k = 0u; k < params.dim; k++) {
            z[k] = 0.0;
        }
        if (params.kind == LATENT_CODED) {
            let base = v * params.row_words;
            let cluster = record_bits(base, 0u, params.cluster_bits);
            var bit = params.cluster_bits;
            for (var k = 0u; k < params.block; k++) {
                z[cluster * params.block + k] = coded_latent(base, cluster, k, &bit);
            }
        } else {
            for (var k = 0u; k < params.dim; k++) {
                z[k] = matrix_latent(v, k);
            }
        }
        if (params.feature_head != 0u) {
            y = feature_head();
        } else {
            y = mlp_head();
        }
    }
    let out = params.albedo.xyz * light.energy_over_pi.xyz * y;
    radiance[3u * v] = out.x;
    radiance[3u * v + 1u] = out.y;
    radiance[3u * v + 2u] = out.z;
}
