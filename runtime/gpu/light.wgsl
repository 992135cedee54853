// nbf: the light update on the GPU. What `nbf_runtime` does on the CPU per lighting
// change, here as compute passes that end in the uniform block `shade.wgsl` reads
// (`nbf_runtime::GpuLight`), so that a frame's light never leaves the device:
//
//   sky          `Sky::octahedral_into` with one sample per texel: the sky at each
//                texel's centre (`tables` holds the directions, made on the CPU by
//                `Octahedral::decode`), the sun's energy added to its texel
//   splat,       `PreparedMap::resample_into`: every prepared pixel turned by
//   splat_finish `params.rotation_*` and splatted into `accumulator` (float adds by
//                compare-exchange), then each texel over its solid angle into `env`
//   energy       each channel's energy `E_c = sum_t L_c,t dw_t` (one workgroup), and
//                `E_c / pi` into the block
//   inputs       the encoder's inputs `x_t = N^2 L_t dw_t / E` (`light_encoder_input`),
//                one tile per workgroup, through the tiled Haar transform
//                (`nbf_runtime::haar`) for a wavelet encoder
//   gather       a wavelet encoder's coefficients at each block's support, in the
//                support's order (every output of a block reads the same ones)
//   first_layer  the encoder's first layer, split along its inputs: invocation
//                (o, s) sums output o over the s-th `params.chunk` of its inputs (a
//                dense encoder's texels, or its block's gathered coefficients), no
//                barrier, no reduction in the workgroup
//   finish       the first layer's partial sums with its bias and activation, the
//                encoder's other layers, the latent `z_L` and the light half of the
//                first DPI layer into the block (one workgroup)
//
// Each pass is a dispatch of its own; the host records them in this order. The
// constants, `LightParams`, `MAX_*` and `activate` (common.wgsl) come first, from the
// host's contract (runtime/gpu/src/contract.rs, `light_shader_source`).
//
// Buffers (`nbf-gpu`'s `LightUpdate` builds them once per model):
//   weights      the encoder's layers, then the light half of the first DPI layer:
//                f32 weights and biases, row-major [outputs, inputs] but for the
//                encoder's first layer, column-major [inputs, outputs] (the
//                invocations of a first_layer workgroup read neighbouring weights)
//   words        per layer LAYER_WORDS words as in `shade.wgsl` (the encoder's
//                `params.layer_count` layers, then the DPI half's record if
//                `params.dpi_width` > 0), then from `params.index_offset` a wavelet
//                encoder's support, `[blocks, first_cols]` coefficient indices
//   tables       every texel's solid angle, then every texel centre's direction as
//                4 floats (x, y, z, 0) from `params.texels`
//   env          the octahedral map, RGB f32 per texel (texel t at 3 t): the sky and
//                splat passes write it, an engine may write it itself
//   work         the encoder's inputs (channel c, coefficient k at c * texels + k),
//                two sets of activations (3 * MAX_ENCODER_WIDTH each), each
//                channel's scale `N^2 / E_c` (4 floats), the block (`GpuLight`,
//                3,844 floats) that the host copies to the uniform, then the first
//                layer's partial sums (`params.chunks` x 3 x its outputs), then a
//                wavelet encoder's gathered coefficients (channel c, block b,
//                coefficient k at c * blocks * first_cols + b * first_cols + k)
//   accumulator  the splat's sums, RGB per texel, as f32 bits; left at 0
//   prepared     a `PreparedMap`'s storage as it is (its header, 1 / dw per texel,
//                energies, centroids' x, y, z, sides)

struct Sky {
    channels: array<vec4<f32>, 6>,
    sun_direction: vec4<f32>,
    ground: vec4<f32>,
    sun_texel: vec4<f32>,
}

@group(0) @binding(0) var<uniform> params: LightParams;
@group(0) @binding(1) var<uniform> sky_block: Sky;
@group(0) @binding(2) var<storage, read> weights: array<f32>;
@group(0) @binding(3) var<storage, read> words: array<u32>;
@group(0) @binding(4) var<storage, read> tables: array<f32>;
@group(0) @binding(5) var<storage, read_write> env: array<f32>;
@group(0) @binding(6) var<storage, read_write> work: array<f32>;
@group(0) @binding(7) var<storage, read_write> accumulator: array<atomic<u32>>;
@group(0) @binding(8) var<storage, read> prepared: array<f32>;

const PI: f32 = 3.14159265358979;
// Directions within this of the horizon see half sky, half ground (`sky.rs`).
const HORIZON: f32 = 1e-5;
// Floats of the block: 4 + 3 MAX_LATENT + 3 MAX_HIDDEN.
const BLOCK_FLOATS: u32 = 4u + 3u * MAX_LATENT + 3u * MAX_HIDDEN;

fn activations(which: u32) -> u32 {
    return 3u * params.texels + which * 3u * MAX_ENCODER_WIDTH;
}

fn scale_at() -> u32 {
    return 3u * params.texels + 6u * MAX_ENCODER_WIDTH;
}

fn block_at() -> u32 {
    return scale_at() + 4u;
}

fn partials_at() -> u32 {
    return block_at() + BLOCK_FLOATS;
}

fn gathered_at() -> u32 {
    return partials_at() + 3u * params.chunks * params.first_rows;
}

// The invocation's index in a dispatch of `groups` workgroups of WORKGROUP, laid out
// two-dimensionally past 65,535 workgroups.
fn flat(id: vec3<u32>, groups: vec3<u32>) -> u32 {
    return id.x + id.y * groups.x * WORKGROUP;
}

// ---- sky ----

// Channel c of the sky (luminance, then chromaticity x and y): Perez's F scaled so
// that the zenith has the zenith's value.
fn perez(c: u32, cos_theta: f32, gamma: f32, cos_gamma: f32) -> f32 {
    let abcd = sky_block.channels[2u * c];
    let e_scale = sky_block.channels[2u * c + 1u];
    return e_scale.y * (1.0 + abcd.x * exp(abcd.y / max(cos_theta, 0.01)))
        * (1.0 + abcd.z * exp(abcd.w * gamma) + e_scale.x * cos_gamma * cos_gamma);
}

// The sky towards unit direction d above the horizon, linear sRGB.
fn sky_radiance(d: vec3<f32>) -> vec3<f32> {
    let cos_gamma = clamp(dot(d, sky_block.sun_direction.xyz), -1.0, 1.0);
    let gamma = acos(cos_gamma);
    let luminance = max(perez(0u, d.y, gamma, cos_gamma), 0.0);
    let x = perez(1u, d.y, gamma, cos_gamma);
    let y = perez(2u, d.y, gamma, cos_gamma);
    if (!(luminance > 0.0 && y > 1e-6)) {
        return vec3<f32>(0.0);
    }
    let xyz = vec3<f32>(x * luminance / y, luminance, (1.0 - x - y) * luminance / y);
    let rgb = vec3<f32>(
        3.2406 * xyz.x - 1.5372 * xyz.y - 0.4986 * xyz.z,
        -0.9689 * xyz.x + 1.8758 * xyz.y + 0.0415 * xyz.z,
        0.0557 * xyz.x - 0.2040 * xyz.y + 1.0570 * xyz.z,
    );
    return max(rgb, vec3<f32>(0.0));
}

@compute @workgroup_size(WORKGROUP)
fn sky(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let t = flat(id, groups);
    if (t >= params.texels) {
        return;
    }
    let at = params.texels + 4u * t;
    let d = vec3<f32>(tables[at], tables[at + 1u], tables[at + 2u]);
    let ground = sky_block.ground.xyz;
    var l: vec3<f32>;
    if (d.y > HORIZON) {
        l = sky_radiance(d);
    } else if (d.y < -HORIZON) {
        l = ground;
    } else {
        let level = vec3<f32>(d.x, 0.0, d.z);
        let towards = select(vec3<f32>(0.0), normalize(level), length(level) > 0.0);
        l = 0.5 * (sky_radiance(towards) + ground);
    }
    if (t == bitcast<u32>(sky_block.sun_texel.w)) {
        l += sky_block.sun_texel.xyz;
    }
    env[3u * t] = l.x;
    env[3u * t + 1u] = l.y;
    env[3u * t + 2u] = l.z;
}

// ---- a prepared map, turned ----

fn add_to(index: u32, value: f32) {
    if (value == 0.0) {
        return;
    }
    var old = atomicLoad(&accumulator[index]);
    loop {
        let swapped = atomicCompareExchangeWeak(&accumulator[index], old, bitcast<u32>(bitcast<f32>(old) + value));
        if (swapped.exchanged) {
            break;
        }
        old = swapped.old_value;
    }
}

// The texel that column i, row j (at most one beyond an edge) is on the sphere.
fn fold(column: i32, row: i32, n: i32) -> vec2<i32> {
    var i = column;
    var j = row;
    if (i < 0 || i >= n) {
        i = clamp(i, 0, n - 1);
        j = n - 1 - j;
    }
    if (j < 0 || j >= n) {
        j = clamp(j, 0, n - 1);
        i = n - 1 - i;
    }
    return vec2<i32>(i, j);
}

@compute @workgroup_size(WORKGROUP)
fn splat(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let p = flat(id, groups);
    if (p >= params.pixel_count) {
        return;
    }
    let count = params.pixel_count;
    let energies = 2u + params.texels;
    let xs = energies + 3u * count;
    let c = vec3<f32>(prepared[xs + p], prepared[xs + count + p], prepared[xs + 2u * count + p]);
    let side = prepared[xs + 3u * count + p];
    let e = vec3<f32>(prepared[energies + 3u * p], prepared[energies + 3u * p + 1u], prepared[energies + 3u * p + 2u]);
    let d = params.rotation_x.xyz * c.x + params.rotation_y.xyz * c.y + params.rotation_z.xyz * c.z;
    // `Octahedral::encode`, as `Splats::place` (resample/prepared.rs) has it.
    let l1 = abs(d.x) + abs(d.y) + abs(d.z);
    let inv = 1.0 / l1;
    let x = d.x * inv;
    let z = d.z * inv;
    let lower_x = select(-(1.0 - abs(z)), 1.0 - abs(z), x >= 0.0);
    let lower_z = select(-(1.0 - abs(x)), 1.0 - abs(x), z >= 0.0);
    let up = d.y >= 0.0;
    let px = clamp(select(lower_x, x, up), -1.0, 1.0);
    let pz = clamp(select(lower_z, z, up), -1.0, 1.0);
    let width = clamp(side * inv * inverseSqrt(l1), 1e-3, 1.0);
    let half_n = f32(params.n) * 0.5;
    let sx = (px + 1.0) * half_n - 0.5 * width;
    let sz = (pz + 1.0) * half_n - 0.5 * width;
    let i0 = i32(floor(sx));
    let j0 = i32(floor(sz));
    let fx = min(f32(i0 + 1) - sx, width) / width;
    let fz = min(f32(j0 + 1) - sz, width) / width;
    let shares = vec4<f32>(fx * fz, (1.0 - fx) * fz, fx * (1.0 - fz), (1.0 - fx) * (1.0 - fz));
    let n = i32(params.n);
    for (var corner = 0u; corner < 4u; corner++) {
        let texel = fold(i0 + i32(corner & 1u), j0 + i32(corner >> 1u), n);
        let at = 3u * u32(texel.y * n + texel.x);
        let share = shares[corner];
        add_to(at, e.x * share);
        add_to(at + 1u, e.y * share);
        add_to(at + 2u, e.z * share);
    }
}

@compute @workgroup_size(WORKGROUP)
fn splat_finish(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let t = flat(id, groups);
    if (t >= params.texels) {
        return;
    }
    let inverse = prepared[2u + t];
    for (var c = 0u; c < 3u; c++) {
        env[3u * t + c] = bitcast<f32>(atomicLoad(&accumulator[3u * t + c])) * inverse;
        atomicStore(&accumulator[3u * t + c], 0u);
    }
}

// ---- the encoder ----

var<workgroup> partial: array<vec3<f32>, WORKGROUP>;

// The sum of every invocation's `value` of the workgroup, in partial[0].
fn reduce(lid: u32, value: vec3<f32>) {
    partial[lid] = value;
    workgroupBarrier();
    for (var stride = WORKGROUP / 2u; stride > 0u; stride /= 2u) {
        if (lid < stride) {
            partial[lid] += partial[lid + stride];
        }
        workgroupBarrier();
    }
}

@compute @workgroup_size(WORKGROUP)
fn energy(@builtin(local_invocation_index) lid: u32) {
    var sum = vec3<f32>(0.0);
    for (var t = lid; t < params.texels; t += WORKGROUP) {
        sum += max(vec3<f32>(env[3u * t], env[3u * t + 1u], env[3u * t + 2u]), vec3<f32>(0.0)) * tables[t];
    }
    reduce(lid, sum);
    if (lid == 0u) {
        let e = partial[0];
        let texels = f32(params.texels);
        let scale = select(vec3<f32>(0.0), texels / e, e > vec3<f32>(0.0));
        let s = scale_at();
        work[s] = scale.x;
        work[s + 1u] = scale.y;
        work[s + 2u] = scale.z;
        let b = block_at();
        work[b] = e.x / PI;
        work[b + 1u] = e.y / PI;
        work[b + 2u] = e.z / PI;
        work[b + 3u] = 0.0;
    }
}

fn encoder_input(share: f32) -> f32 {
    if (params.light_input == LIGHT_INPUT_LOG1P) {
        return log(1.0 + share);
    }
    return share;
}

var<workgroup> tile: array<f32, 3072>; // 3 channels of a 32 x 32 tile

@compute @workgroup_size(WORKGROUP)
fn inputs(
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) group: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
) {
    let side = params.tile_side;
    let per_tile = side * side;
    let per_row = params.n / side;
    let index = group.x + group.y * groups.x;
    let ty = index / per_row;
    let tx = index % per_row;
    let scale = vec3<f32>(work[scale_at()], work[scale_at() + 1u], work[scale_at() + 2u]);
    for (var k = lid; k < per_tile; k += WORKGROUP) {
        let texel = (ty * side + k / side) * params.n + tx * side + k % side;
        let l = max(vec3<f32>(env[3u * texel], env[3u * texel + 1u], env[3u * texel + 2u]), vec3<f32>(0.0));
        let x = l * tables[texel] * scale;
        tile[k] = encoder_input(x.x);
        tile[1024u + k] = encoder_input(x.y);
        tile[2048u + k] = encoder_input(x.z);
    }
    workgroupBarrier();
    if (params.wavelet != 0u) {
        // `haar::forward_tile`, level by level: a 2 x 2 block per invocation (a 32 x 32
        // tile has 256 at its first level).
        for (var s = side; s >= 2u; s /= 2u) {
            let h = s / 2u;
            let y = lid / h;
            let x = lid % h;
            var out: array<vec4<f32>, 3>;
            let has_block = lid < h * h;
            if (has_block) {
                for (var c = 0u; c < 3u; c++) {
                    let top = c * 1024u + 2u * y * side + 2u * x;
                    let p = tile[top];
                    let q = tile[top + 1u];
                    let r = tile[top + side];
                    let t = tile[top + side + 1u];
                    out[c] = 0.5 * vec4<f32>(p + q + r + t, p - q + r - t, p + q - r - t, p - q - r + t);
                }
            }
            workgroupBarrier();
            if (has_block) {
                for (var c = 0u; c < 3u; c++) {
                    let base = c * 1024u;
                    tile[base + y * side + x] = out[c].x;
                    tile[base + y * side + x + h] = out[c].y;
                    tile[base + (y + h) * side + x] = out[c].z;
                    tile[base + (y + h) * side + x + h] = out[c].w;
                }
            }
            workgroupBarrier();
        }
    }
    for (var k = lid; k < per_tile; k += WORKGROUP) {
        // Coefficients tile by tile (a wavelet encoder's support indexes them so); a
        // dense encoder's inputs are its texels.
        var at = (ty * side + k / side) * params.n + tx * side + k % side;
        if (params.wavelet != 0u) {
            at = index * per_tile + k;
        }
        work[at] = tile[k];
        work[params.texels + at] = tile[1024u + k];
        work[2u * params.texels + at] = tile[2048u + k];
    }
}

@compute @workgroup_size(WORKGROUP)
fn gather(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = flat(id, groups);
    let count = params.blocks * params.first_cols;
    if (i >= count) {
        return;
    }
    let at = words[params.index_offset + i];
    let g = gathered_at() + i;
    work[g] = work[at];
    work[g + count] = work[params.texels + at];
    work[g + 2u * count] = work[2u * params.texels + at];
}

@compute @workgroup_size(WORKGROUP)
fn first_layer(@builtin(global_invocation_id) id: vec3<u32>) {
    let o = id.x;
    let rows = params.first_rows;
    if (o >= rows) {
        return;
    }
    let cols = params.first_cols;
    let start = id.y * params.chunk;
    let end = min(start + params.chunk, cols);
    // Column-major: input k's weights at w + k * rows.
    let w = words[2u] + o;
    // A dense encoder reads its texels, a wavelet one its block's gathered coefficients.
    var base = 0u;
    var stride = params.texels;
    if (params.wavelet != 0u) {
        base = gathered_at() + (o / params.rows_per_block) * cols;
        stride = params.blocks * cols;
    }
    var sum = vec3<f32>(0.0);
    for (var k = start; k < end; k++) {
        let at = base + k;
        let x = vec3<f32>(work[at], work[stride + at], work[2u * stride + at]);
        sum += weights[w + k * rows] * x;
    }
    let p = partials_at() + 3u * id.y * rows + o;
    work[p] = sum.x;
    work[p + rows] = sum.y;
    work[p + 2u * rows] = sum.z;
}

// Layer `l` (its record in `words`) on the activations at `input_at`, into those at
// `output_at`, the outputs shared among the workgroup's invocations.
fn dense_layer(lid: u32, l: u32, input_at: u32, output_at: u32) {
    let at = l * LAYER_WORDS;
    let inputs = words[at];
    let outputs = words[at + 1u];
    let w = words[at + 2u];
    let bias = words[at + 3u];
    for (var o = lid; o < outputs; o += WORKGROUP) {
        var sum = vec3<f32>(0.0);
        if (bias != NO_BIAS) {
            sum = vec3<f32>(weights[bias + o]);
        }
        for (var i = 0u; i < inputs; i++) {
            let x = vec3<f32>(work[input_at + i], work[input_at + MAX_ENCODER_WIDTH + i], work[input_at + 2u * MAX_ENCODER_WIDTH + i]);
            sum += weights[w + o * inputs + i] * x;
        }
        let activation = words[at + 4u];
        let slope = bitcast<f32>(words[at + 5u]);
        work[output_at + o] = activate(sum.x, activation, slope);
        work[output_at + MAX_ENCODER_WIDTH + o] = activate(sum.y, activation, slope);
        work[output_at + 2u * MAX_ENCODER_WIDTH + o] = activate(sum.z, activation, slope);
    }
    storageBarrier();
    workgroupBarrier();
}

// The first layer's output from its partial sums, with its bias and activation.
fn first_layer_output(lid: u32) {
    let rows = params.first_rows;
    let bias = words[3u];
    let activation = words[4u];
    let slope = bitcast<f32>(words[5u]);
    let a = activations(0u);
    for (var o = lid; o < rows; o += WORKGROUP) {
        var y = vec3<f32>(0.0);
        if (bias != NO_BIAS) {
            y = vec3<f32>(weights[bias + o]);
        }
        for (var s = 0u; s < params.chunks; s++) {
            let p = partials_at() + 3u * s * rows + o;
            y += vec3<f32>(work[p], work[p + rows], work[p + 2u * rows]);
        }
        work[a + o] = activate(y.x, activation, slope);
        work[a + MAX_ENCODER_WIDTH + o] = activate(y.y, activation, slope);
        work[a + 2u * MAX_ENCODER_WIDTH + o] = activate(y.z, activation, slope);
    }
    storageBarrier();
    workgroupBarrier();
}

@compute @workgroup_size(WORKGROUP)
fn finish(@builtin(local_invocation_index) lid: u32) {
    first_layer_output(lid);
    var current = 0u;
    for (var l = 1u; l < params.layer_count; l++) {
        dense_layer(lid, l, activations(current), activations(1u - current));
        current = 1u - current;
    }
    let z = activations(current);
    let block = block_at();
    // The block past its energies: 0 where no latent or unit is.
    for (var i = 4u + lid; i < BLOCK_FLOATS; i += WORKGROUP) {
        work[block + i] = 0.0;
    }
    storageBarrier();
    workgroupBarrier();
    let d = params.latent_dim;
    for (var k = lid; k < d; k += WORKGROUP) {
        for (var c = 0u; c < 3u; c++) {
            work[block + 4u + c * MAX_LATENT + k] = work[z + c * MAX_ENCODER_WIDTH + k];
        }
    }
    if (params.dpi_width > 0u) {
        // The light half of the first DPI layer (its record after the encoder's).
        let at = params.layer_count * LAYER_WORDS;
        let w = words[at + 2u];
        let bias = words[at + 3u];
        for (var o = lid; o < params.dpi_width; o += WORKGROUP) {
            for (var c = 0u; c < 3u; c++) {
                var sum = weights[bias + o];
                for (var k = 0u; k < d; k++) {
                    sum += weights[w + o * d + k] * work[z + c * MAX_ENCODER_WIDTH + k];
                }
                work[block + 4u + 3u * MAX_LATENT + c * MAX_HIDDEN + o] = sum;
            }
        }
    }
}
