//! The light update on the device (`light.wgsl`): a sky or a turned map into the
//! octahedral map, and the light encoder on it, into the uniform block the shading
//! pass reads. What `Sky::octahedral_into`, `PreparedMap::resample_into`,
//! `Model::encode_light` and `Model::gpu_light` do on the CPU, without a byte of the
//! light crossing the bus per frame.

use nbf_runtime::format::{Activation, DpiHead, Network};
use nbf_runtime::octahedral::Octahedral;
use nbf_runtime::resample::PreparedMap;
use nbf_runtime::sky::Sky;
use nbf_runtime::{GpuLight, GpuSky, MAX_ENCODER_WIDTH, MAX_HIDDEN, MAX_LATENT, Model, haar};

use crate::contract::{LightParams, WORKGROUP, light_input_code, light_shader_source};
use crate::layers::Layers;
use crate::{Gpu, GpuError, GpuModel};

/// Workgroups per dispatch dimension (every adapter allows 65,535).
const MAX_GROUPS: u32 = 65_535;

/// Inputs of the encoder's first layer that one invocation sums: a pass of some
/// thousands of invocations without a barrier (a reference-shaped wavelet encoder at
/// N = 128: 366 outputs by 23 chunks of its 5,667 coefficients): on lavapipe faster
/// than a workgroup per output reducing in shared memory (docs/results/gpu.md, "The
/// light update on the device").
const FIRST_LAYER_CHUNK: usize = 256;

/// The light update of one model on the device: its encoder's weights, the map it
/// encodes and the passes that fill the model's light block. Made once per model.
///
/// Per lighting change, into one command encoder: [`LightUpdate::encode_sky`] or
/// [`LightUpdate::encode_turned_map`] (or the engine's own map in
/// [`LightUpdate::environment`]), then [`LightUpdate::encode_light`], then
/// `Gpu::encode_shade`. Parameters go through the queue, so one of each per submit.
pub struct LightUpdate {
    n: u32,
    params: LightParams,
    params_buffer: wgpu::Buffer,
    sky: wgpu::Buffer,
    environment: wgpu::Buffer,
    work: wgpu::Buffer,
    /// Bytes of `work` before the block.
    block_offset: u64,
    layout: wgpu::BindGroupLayout,
    /// Every buffer but the prepared map, for rebinding with a new one.
    fixed: [wgpu::Buffer; 4],
    bind_group: wgpu::BindGroup,
    passes: Passes,
}

/// The shader's entry points.
struct Passes {
    sky: wgpu::ComputePipeline,
    splat: wgpu::ComputePipeline,
    splat_finish: wgpu::ComputePipeline,
    energy: wgpu::ComputePipeline,
    inputs: wgpu::ComputePipeline,
    gather: wgpu::ComputePipeline,
    first_layer: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
}

impl LightUpdate {
    /// Uploads `model`'s light encoder (weights widened to f32), its wavelet support,
    /// the light half of its first DPI layer and the map's solid angles and texel
    /// directions.
    ///
    /// # Errors
    ///
    /// [`GpuError::Unsupported`] for an encoder without layers, wider than
    /// `MAX_ENCODER_WIDTH`, or of layers of another shape than its header says, or a
    /// latent or DPI layer wider than the light block holds, or weights or work larger
    /// than the device binds (a dense encoder at a large N).
    pub fn new(gpu: &Gpu, model: &Model<'_>) -> Result<Self, GpuError> {
        let n = model.resolution();
        let map = Octahedral::new(n);
        let texels = map.texel_count();
        let mut layers = Layers::default();
        let params = encoder_layers(model, &mut layers)?;
        let (rows, cols, blocks) = (params.first_rows as usize, params.first_cols as usize, params.blocks as usize);
        let chunks = params.chunks as usize;
        let wavelet = params.wavelet;
        let mut tables = vec![0f32; texels];
        map.solid_angles_into(&mut tables);
        tables.extend(texel_centres(n).flat_map(|d| [d.x, d.y, d.z, 0.0]));
        let storage = wgpu::BufferUsages::STORAGE;
        let copy = wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC;
        let weights = gpu.buffer("light encoder weights", bytemuck::cast_slice(&layers.weights), storage)?;
        let words = gpu.buffer("light encoder layers", bytemuck::cast_slice(&layers.words), storage)?;
        let tables = gpu.buffer("solid angles and directions", bytemuck::cast_slice(&tables), storage)?;
        let zeroed = |label: &str, floats: usize, usage: wgpu::BufferUsages| {
            gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: (4 * floats as u64).max(16),
                usage,
                mapped_at_creation: false,
            })
        };
        let environment = zeroed("environment", 3 * texels, storage | copy);
        let gathered = if wavelet == 1 { 3 * blocks * cols } else { 0 };
        let work_floats = 3 * texels + 6 * MAX_ENCODER_WIDTH + 4 + GpuLight::SIZE / 4 + 3 * chunks * rows + gathered;
        gpu.check_size(4 * work_floats as u64)?;
        let work = zeroed("light work", work_floats, storage | copy);
        let accumulator = zeroed("splat accumulator", 3 * texels, storage);
        let uniform = wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST;
        let params_buffer = gpu.buffer("light parameters", bytemuck::bytes_of(&params), uniform)?;
        let sky = zeroed("sky", GpuSky::SIZE / 4, uniform);
        let prepared = zeroed("prepared map", 4, storage | copy);
        let layout = bind_group_layout(gpu);
        let fixed = [weights, words, tables, accumulator];
        let bind_group = bind(gpu, &layout, [&params_buffer, &sky], &fixed, [&environment, &work], &prepared);
        let passes = Passes::new(gpu, &layout);
        let block_offset = 4 * (3 * texels + 6 * MAX_ENCODER_WIDTH + 4) as u64;
        Ok(Self { n, params, params_buffer, sky, environment, work, block_offset, layout, fixed, bind_group, passes })
    }

    /// The map the encoder reads: N x N texels, RGB f32 each (texel `j N + i` at
    /// byte 12 (j N + i)), as the sky and splat passes leave it. An engine with a map
    /// of its own (a probe it renders) writes it here, or copies into it.
    pub fn environment(&self) -> &wgpu::Buffer {
        &self.environment
    }

    /// The octahedral map's side N.
    pub fn n(&self) -> u32 {
        self.n
    }

    /// Writes `texels` (N x N, as [`LightUpdate::environment`] holds them) through
    /// the queue: a map made on the CPU, to be encoded on the device.
    ///
    /// # Errors
    ///
    /// [`GpuError::BadInput`] when `texels` is not N x N.
    pub fn write_environment(&self, gpu: &Gpu, texels: &[[f32; 3]]) -> Result<(), GpuError> {
        let expected = (self.n * self.n) as usize;
        if texels.len() != expected {
            return Err(GpuError::BadInput(format!("{} texels for a map of {expected}", texels.len())));
        }
        gpu.queue.write_buffer(&self.environment, 0, bytemuck::cast_slice(texels));
        Ok(())
    }

    /// Uploads a prepared map's storage (`PreparedMap::from_equirect` or
    /// `from_cubemap` filled it, at this model's N), once per map: what
    /// [`LightUpdate::encode_turned_map`] turns.
    ///
    /// # Errors
    ///
    /// [`GpuError::BadInput`] when `storage` is not a prepared map's storage, or
    /// one prepared for another N; [`GpuError::Unsupported`] when it is larger than
    /// the device binds.
    pub fn set_prepared_map(&mut self, gpu: &Gpu, storage: &[f32]) -> Result<(), GpuError> {
        let map = PreparedMap::from_storage(storage)
            .map_err(|e| GpuError::BadInput(format!("not a prepared map's storage: {e}")))?;
        if map.n() != self.n {
            return Err(GpuError::BadInput(format!("a map prepared for N = {}, not {}", map.n(), self.n)));
        }
        let used = &storage[..map.storage_len()];
        let prepared = gpu.buffer("prepared map", bytemuck::cast_slice(used), wgpu::BufferUsages::STORAGE)?;
        self.params.pixel_count = map.pixel_count() as u32;
        self.write_params(gpu, &self.params);
        self.bind_group = bind(
            gpu,
            &self.layout,
            [&self.params_buffer, &self.sky],
            &self.fixed,
            [&self.environment, &self.work],
            &prepared,
        );
        Ok(())
    }

    /// Records the sky into the map: `Sky::octahedral_into` with one sample per texel,
    /// the sky at each texel's centre and the sun's energy in its texel.
    ///
    /// # Errors
    ///
    /// As `Sky::gpu_sky` (N = 0).
    pub fn encode_sky(&self, gpu: &Gpu, sky: &Sky, encoder: &mut wgpu::CommandEncoder) -> Result<(), GpuError> {
        let block = sky.gpu_sky(self.n).map_err(|_| GpuError::Unsupported("a sky at N = 0"))?;
        gpu.queue.write_buffer(&self.sky, 0, bytemuck::bytes_of(&block));
        let mut pass = self.pass(encoder, "nbf sky");
        dispatch(&mut pass, &self.passes.sky, self.params.texels.div_ceil(WORKGROUP));
        Ok(())
    }

    /// Records the prepared map turned by `rotation` (world direction = rotation *
    /// source direction) into the map: `PreparedMap::resample_into` on the device.
    ///
    /// # Errors
    ///
    /// [`GpuError::Unsupported`] before [`LightUpdate::set_prepared_map`].
    pub fn encode_turned_map(
        &self,
        gpu: &Gpu,
        rotation: glam::Quat,
        encoder: &mut wgpu::CommandEncoder,
    ) -> Result<(), GpuError> {
        if self.params.pixel_count == 0 {
            return Err(GpuError::Unsupported("turning a map before set_prepared_map"));
        }
        let turn = glam::Mat3::from_quat(rotation);
        let column = |c: glam::Vec3| [c.x, c.y, c.z, 0.0];
        let params = LightParams {
            rotation_x: column(turn.x_axis),
            rotation_y: column(turn.y_axis),
            rotation_z: column(turn.z_axis),
            ..self.params
        };
        self.write_params(gpu, &params);
        let mut pass = self.pass(encoder, "nbf turned map");
        dispatch(&mut pass, &self.passes.splat, params.pixel_count.div_ceil(WORKGROUP));
        dispatch(&mut pass, &self.passes.splat_finish, params.texels.div_ceil(WORKGROUP));
        Ok(())
    }

    /// Records the encoding of the map into `model`'s light block: what
    /// `Model::encode_light` then `Model::gpu_light` give on the CPU, for the next
    /// `Gpu::encode_shade` of `model` (the [`GpuModel`] of the model this update was
    /// made for). A map with a NaN or infinite texel, which the CPU's `encode_light`
    /// refuses, gives a block of no meaning: a map the engine makes itself is the
    /// engine's to check.
    pub fn encode_light(&self, model: &GpuModel, encoder: &mut wgpu::CommandEncoder) {
        {
            let mut pass = self.pass(encoder, "nbf light encoder");
            dispatch(&mut pass, &self.passes.energy, 1);
            let tiles = (self.n / self.params.tile_side).pow(2);
            dispatch(&mut pass, &self.passes.inputs, tiles);
            if self.params.wavelet == 1 {
                dispatch(
                    &mut pass,
                    &self.passes.gather,
                    (self.params.blocks * self.params.first_cols).div_ceil(WORKGROUP),
                );
            }
            let rows = self.params.first_rows.div_ceil(WORKGROUP);
            pass.set_pipeline(&self.passes.first_layer);
            pass.dispatch_workgroups(rows, self.params.chunks, 1);
            dispatch(&mut pass, &self.passes.finish, 1);
        }
        encoder.copy_buffer_to_buffer(&self.work, self.block_offset, &model.light, 0, GpuLight::SIZE as u64);
    }

    /// The light block the last [`LightUpdate::encode_light`] made, read back (for
    /// tests: an engine leaves it on the device).
    ///
    /// # Errors
    ///
    /// [`GpuError::Device`] when the device fails while reading back.
    pub fn read_light(&self, gpu: &Gpu) -> Result<GpuLight, GpuError> {
        let bytes = gpu.read_buffer(&self.work, self.block_offset, GpuLight::SIZE as u64)?;
        Ok(bytemuck::pod_read_unaligned(&bytes))
    }

    /// The map as the last pass left it, read back (for tests).
    ///
    /// # Errors
    ///
    /// [`GpuError::Device`] when the device fails while reading back.
    pub fn read_environment(&self, gpu: &Gpu) -> Result<Vec<[f32; 3]>, GpuError> {
        let bytes = gpu.read_buffer(&self.environment, 0, 12 * u64::from(self.n * self.n))?;
        Ok(bytemuck::cast_slice(&bytes).to_vec())
    }

    fn write_params(&self, gpu: &Gpu, params: &LightParams) {
        gpu.queue.write_buffer(&self.params_buffer, 0, bytemuck::bytes_of(params));
    }

    fn pass<'e>(&self, encoder: &'e mut wgpu::CommandEncoder, label: &str) -> wgpu::ComputePass<'e> {
        let mut pass =
            encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(label), timestamp_writes: None });
        pass.set_bind_group(0, &self.bind_group, &[]);
        pass
    }
}

/// `model`'s light encoder into `layers` (its first layer column-major, then the
/// others, then the light half of the first DPI layer, then a wavelet support), and
/// the parameters that describe them.
fn encoder_layers(model: &Model<'_>, layers: &mut Layers) -> Result<LightParams, GpuError> {
    let blob = model.blob();
    let n = model.resolution();
    let encoder: &Network<'_> = blob.light_encoder();
    let first = encoder.first().ok_or(GpuError::Unsupported("a light encoder without layers"))?;
    if encoder.iter().any(|l| l.weight.rows > MAX_ENCODER_WIDTH) {
        return Err(GpuError::Unsupported("a light encoder wider than MAX_ENCODER_WIDTH"));
    }
    layers.push_transposed(&first.weight, Some(first.bias), first.desc.activation)?;
    for layer in encoder.iter().skip(1) {
        layers.push(layer.weight.cols, &layer.weight, 0, Some(layer.bias), layer.desc.activation)?;
    }
    let latent_dim = blob.light_latent_dim();
    let dpi_width = match blob.dpi_head() {
        DpiHead::DotProduct | DpiHead::FeatureHead(_) => 0,
        DpiHead::Network(dpi) | DpiHead::NetworkPlusDotProduct(dpi) => dpi.first().map_or(0, |l| l.weight.rows),
    };
    if latent_dim > MAX_LATENT || dpi_width > MAX_HIDDEN {
        return Err(GpuError::Unsupported("a light latent or DPI layer wider than the light block"));
    }
    if let Some(dpi0) = blob.dpi().first().filter(|_| dpi_width > 0) {
        layers.push(latent_dim, &dpi0.weight, 0, Some(dpi0.bias), Activation::Identity)?;
    }
    let index_offset = layers.words.len() as u32;
    let (wavelet, blocks) = match blob.light_support() {
        Some(support) => {
            layers.words.extend(support.indices.iter().map(|&i| u32::from(i)));
            (1, support.blocks.max(1))
        }
        None => (0, 1),
    };
    // Tiles of the Haar transform for a wavelet encoder; a dense one goes tile by tile
    // too, in tiles that divide N.
    let tile_side = if wavelet == 1 { haar::tile_side(n as usize) as u32 } else { dense_tile_side(n) };
    let (rows, cols) = (first.weight.rows, first.weight.cols);
    Ok(LightParams {
        n,
        texels: n * n,
        tile_side,
        wavelet,
        first_rows: rows as u32,
        first_cols: cols as u32,
        chunk: FIRST_LAYER_CHUNK as u32,
        chunks: cols.div_ceil(FIRST_LAYER_CHUNK).max(1) as u32,
        rows_per_block: (rows / blocks).max(1) as u32,
        blocks: blocks as u32,
        index_offset,
        light_input: light_input_code(blob.metadata().light_input),
        layer_count: encoder.len() as u32,
        latent_dim: latent_dim as u32,
        dpi_width: dpi_width as u32,
        ..LightParams::default()
    })
}

/// Dispatches `groups` workgroups of `pipeline`, in rows of at most 65,535 (the
/// shader's `flat` gives each invocation its index).
fn dispatch(pass: &mut wgpu::ComputePass<'_>, pipeline: &wgpu::ComputePipeline, groups: u32) {
    if groups == 0 {
        return;
    }
    pass.set_pipeline(pipeline);
    let x = groups.min(MAX_GROUPS);
    pass.dispatch_workgroups(x, groups.div_ceil(x), 1);
}

/// The largest power of two up to 32 that divides `n`: a dense encoder's inputs
/// are made tile by tile, in tiles that cover the map.
fn dense_tile_side(n: u32) -> u32 {
    (0..=5).rev().map(|k| 1u32 << k).find(|side| n.is_multiple_of(*side)).unwrap_or(1)
}

/// Each texel centre's direction, as `Sky::octahedral_into` computes it with one
/// sample per texel.
fn texel_centres(n: u32) -> impl Iterator<Item = glam::Vec3> {
    let nf = n as f32;
    (0..n * n).map(move |t| {
        let (i, j) = ((t % n) as f32, (t / n) as f32);
        Octahedral::decode(glam::Vec2::new((i + 0.5) / nf * 2.0 - 1.0, (j + 0.5) / nf * 2.0 - 1.0))
    })
}

impl Passes {
    fn new(gpu: &Gpu, layout: &wgpu::BindGroupLayout) -> Self {
        let module = gpu.device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("light.wgsl"),
            source: wgpu::ShaderSource::Wgsl(light_shader_source().into()),
        });
        let pipeline_layout = gpu.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("nbf light"),
            bind_group_layouts: &[Some(layout)],
            immediate_size: 0,
        });
        let pipeline = |entry: &str| {
            gpu.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&pipeline_layout),
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        Self {
            sky: pipeline("sky"),
            splat: pipeline("splat"),
            splat_finish: pipeline("splat_finish"),
            energy: pipeline("energy"),
            inputs: pipeline("inputs"),
            gather: pipeline("gather"),
            first_layer: pipeline("first_layer"),
            finish: pipeline("finish"),
        }
    }
}

/// The shader's bindings 0 to 8: two uniforms, three read-only buffers, three
/// read-write ones, the prepared map.
fn bind_group_layout(gpu: &Gpu) -> wgpu::BindGroupLayout {
    let entry = |binding: u32, ty: wgpu::BufferBindingType| wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer { ty, has_dynamic_offset: false, min_binding_size: None },
        count: None,
    };
    let uniform = wgpu::BufferBindingType::Uniform;
    let read = wgpu::BufferBindingType::Storage { read_only: true };
    let write = wgpu::BufferBindingType::Storage { read_only: false };
    let entries = [uniform, uniform, read, read, read, write, write, write, read]
        .into_iter()
        .enumerate()
        .map(|(i, ty)| entry(i as u32, ty))
        .collect::<Vec<_>>();
    gpu.device
        .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some("nbf light"), entries: &entries })
}

/// The bind group: the uniforms, the encoder's weights, words and tables, the map
/// and the work, the accumulator, the prepared map.
fn bind(
    gpu: &Gpu,
    layout: &wgpu::BindGroupLayout,
    [params, sky]: [&wgpu::Buffer; 2],
    [weights, words, tables, accumulator]: &[wgpu::Buffer; 4],
    [environment, work]: [&wgpu::Buffer; 2],
    prepared: &wgpu::Buffer,
) -> wgpu::BindGroup {
    let buffers = [params, sky, weights, words, tables, environment, work, accumulator, prepared];
    let entries: Vec<wgpu::BindGroupEntry<'_>> = buffers
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() })
        .collect();
    gpu.device.create_bind_group(&wgpu::BindGroupDescriptor { label: Some("nbf light"), layout, entries: &entries })
}
