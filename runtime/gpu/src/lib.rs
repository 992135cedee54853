#![doc = include_str!("../README.md")]
// Every public item documented, with `# Errors` where it returns one.
#![deny(missing_docs)]
#![warn(clippy::missing_errors_doc)]

use std::fmt;

use nbf_runtime::format::{DpiHead, Latents, MatrixData, QuantAxis};
use nbf_runtime::{GpuLight, Model};
use wgpu::util::DeviceExt as _;

pub mod contract;
mod layers;
mod light;

use contract::{LATENT_CODED, LATENT_F32, LATENT_INT8, LAYER_WORDS, Params};
pub use contract::{light_shader_source, shader_source};
use layers::Layers;
pub use light::LightUpdate;

/// Invocations per workgroup (`@workgroup_size` in the shader).
const WORKGROUP: u32 = 64;
/// Vertices per dispatch: 16,384 workgroups, within every adapter's 65,535.
const VERTICES_PER_DISPATCH: u32 = 1 << 20;

/// Why the GPU path cannot run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum GpuError {
    /// No adapter, or no device from it.
    NoDevice(String),
    /// The blob holds something the shader does not evaluate.
    Unsupported(&'static str),
    /// Vertices past the model's.
    VertexRange {
        /// The first vertex asked for.
        first: u32,
        /// How many.
        count: u32,
        /// The model's vertices.
        vertices: u32,
    },
    /// The device failed while shading or reading back.
    Device(String),
    /// An input that is not what the model takes (a map of another size, storage
    /// that is not a prepared map's).
    BadInput(String),
}

impl fmt::Display for GpuError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GpuError::NoDevice(why) => write!(f, "no GPU to shade on: {why}"),
            GpuError::Unsupported(what) => write!(f, "the GPU path does not support {what}"),
            GpuError::VertexRange { first, count, vertices } => {
                write!(f, "vertices {first} .. {first} + {count} run past the model's {vertices}")
            }
            GpuError::Device(why) => write!(f, "the GPU failed: {why}"),
            GpuError::BadInput(why) => write!(f, "bad input for the GPU: {why}"),
        }
    }
}

impl std::error::Error for GpuError {}

/// A device and the compiled shader.
pub struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipeline: wgpu::ComputePipeline,
    /// The adapter's name and driver, for logs.
    pub adapter: String,
}

impl Gpu {
    /// The first adapter wgpu finds (a software one too: Mesa's lavapipe in CI),
    /// headless.
    ///
    /// # Errors
    ///
    /// [`GpuError::NoDevice`] when wgpu finds no adapter or the adapter gives no
    /// device.
    pub fn new() -> Result<Self, GpuError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
            .map_err(|e| GpuError::NoDevice(e.to_string()))?;
        let info = adapter.get_info();
        let descriptor =
            wgpu::DeviceDescriptor { label: Some("nbf"), required_limits: adapter.limits(), ..Default::default() };
        let (device, queue) =
            pollster::block_on(adapter.request_device(&descriptor)).map_err(|e| GpuError::NoDevice(e.to_string()))?;
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("shade.wgsl"),
            source: wgpu::ShaderSource::Wgsl(shader_source().into()),
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("nbf shade"),
            layout: None,
            module: &module,
            entry_point: Some("shade"),
            compilation_options: Default::default(),
            cache: None,
        });
        Ok(Self {
            device,
            queue,
            pipeline,
            adapter: format!("{} ({}, {:?})", info.name, info.driver_info, info.backend),
        })
    }

    /// The device, for the rest of an engine's frame (`examples/engine` draws with it).
    pub fn device(&self) -> &wgpu::Device {
        &self.device
    }

    /// The device's queue.
    pub fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }

    /// Per lighting change: uploads the block `Model::gpu_light` filled (15,376
    /// bytes, through the queue: it takes effect at the next submit).
    pub fn set_light(&self, model: &GpuModel, light: &GpuLight) {
        self.queue.write_buffer(&model.light, 0, bytemuck::bytes_of(light));
    }

    /// Records into `encoder` the shading of vertices `first .. first + count` of
    /// `model` for `albedo` under the light last set: their radiance lands in
    /// [`GpuModel::radiance`], on the device. The dispatch parameters go through the
    /// queue, so one call per model per submit.
    ///
    /// # Errors
    ///
    /// [`GpuError::VertexRange`] when the range runs past the model's vertices.
    pub fn encode_shade(
        &self,
        model: &GpuModel,
        first: u32,
        count: u32,
        albedo: [f32; 3],
        encoder: &mut wgpu::CommandEncoder,
    ) -> Result<(), GpuError> {
        if first.checked_add(count).is_none_or(|end| end > model.vertex_count) {
            return Err(GpuError::VertexRange { first, count, vertices: model.vertex_count });
        }
        let mut pass = encoder
            .begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("nbf shade"), timestamp_writes: None });
        pass.set_pipeline(&self.pipeline);
        let mut done = 0;
        for (slot, bind_group) in model.bind_groups.iter().enumerate() {
            if done == count {
                break;
            }
            let n = (count - done).min(VERTICES_PER_DISPATCH);
            let mut params = model.params;
            params.albedo = [albedo[0], albedo[1], albedo[2], 0.0];
            params.first_vertex = first + done;
            params.vertex_count = n;
            self.queue.write_buffer(
                &model.dispatches,
                slot as u64 * model.dispatch_stride,
                bytemuck::bytes_of(&params),
            );
            pass.set_bind_group(0, bind_group, &[]);
            pass.dispatch_workgroups(n.div_ceil(WORKGROUP), 1, 1);
            done += n;
        }
        Ok(())
    }

    /// Radiance of vertices `first .. first + count` of `model` under `light` for
    /// `albedo`, read back: what `Model::shade` returns, computed by the shader. An
    /// engine keeps it on the device instead ([`Gpu::encode_shade`]).
    ///
    /// # Errors
    ///
    /// [`GpuError::VertexRange`] when the range runs past the model's vertices;
    /// [`GpuError::Device`] when the device fails while shading or reading back.
    pub fn shade(
        &self,
        model: &GpuModel,
        light: &GpuLight,
        first: u32,
        count: u32,
        albedo: [f32; 3],
    ) -> Result<Vec<[f32; 3]>, GpuError> {
        self.set_light(model, light);
        let mut encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        self.encode_shade(model, first, count, albedo, &mut encoder)?;
        if count == 0 {
            return Ok(Vec::new());
        }
        let bytes = u64::from(count) * 12;
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("radiance read back"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        encoder.copy_buffer_to_buffer(&model.radiance, u64::from(first) * 12, &staging, 0, bytes);
        self.queue.submit([encoder.finish()]);
        let floats: Vec<f32> = bytemuck::cast_slice(&self.read_back(&staging)?).to_vec();
        Ok(floats.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
    }

    /// The bytes of a `MAP_READ` buffer once the work submitted before is done.
    ///
    /// # Errors
    ///
    /// [`GpuError::Device`] when the device fails before the buffer maps.
    pub fn read_back(&self, staging: &wgpu::Buffer) -> Result<Vec<u8>, GpuError> {
        let slice = staging.slice(..);
        let (sender, receiver) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |result| {
            let _ = sender.send(result);
        });
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| GpuError::Device(e.to_string()))?;
        receiver.recv().map_err(|e| GpuError::Device(e.to_string()))?.map_err(|e| GpuError::Device(e.to_string()))?;
        let bytes = slice.get_mapped_range().map_err(|e| GpuError::Device(e.to_string()))?.to_vec();
        staging.unmap();
        Ok(bytes)
    }

    /// `size` bytes of `buffer` from `offset`, once the work submitted before is
    /// done: copied to a staging buffer and read back.
    ///
    /// # Errors
    ///
    /// [`GpuError::Device`] when the device fails before the copy maps.
    pub fn read_buffer(&self, buffer: &wgpu::Buffer, offset: u64, size: u64) -> Result<Vec<u8>, GpuError> {
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("read back"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        encoder.copy_buffer_to_buffer(buffer, offset, &staging, 0, size);
        self.queue.submit([encoder.finish()]);
        self.read_back(&staging)
    }

    /// A buffer holding `bytes` (at least 16, zero-padded: bindings are never empty).
    ///
    /// # Errors
    ///
    /// [`GpuError::Unsupported`] past the device's limits on a buffer and a binding.
    fn buffer(&self, label: &str, bytes: &[u8], usage: wgpu::BufferUsages) -> Result<wgpu::Buffer, GpuError> {
        self.check_size(bytes.len() as u64)?;
        let mut padded = bytes.to_vec();
        padded.resize(bytes.len().max(16).next_multiple_of(4), 0);
        Ok(self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: &padded,
            usage,
        }))
    }

    /// `Ok` for a buffer of `bytes` that the device can make and bind whole; wgpu
    /// would panic on a larger one.
    fn check_size(&self, bytes: u64) -> Result<(), GpuError> {
        let limits = self.device.limits();
        if bytes > limits.max_buffer_size.min(limits.max_storage_buffer_binding_size) {
            return Err(GpuError::Unsupported(
                "a buffer larger than the device binds (its max_storage_buffer_binding_size)",
            ));
        }
        Ok(())
    }
}

/// A model's buffers and bindings on the device, made once from the parsed blob.
pub struct GpuModel {
    light: wgpu::Buffer,
    radiance: wgpu::Buffer,
    /// One `Params` per dispatch slot, `dispatch_stride` bytes apart.
    dispatches: wgpu::Buffer,
    dispatch_stride: u64,
    /// Per dispatch slot: every buffer, with that slot's `Params`.
    bind_groups: Vec<wgpu::BindGroup>,
    params: Params,
    vertex_count: u32,
}

impl GpuModel {
    /// Every vertex's RGB radiance, 3 f32 per vertex (vertex v at byte 12 v), as the
    /// last [`Gpu::encode_shade`] left it: a `VERTEX` buffer too, for a draw to read
    /// as a `Float32x3` attribute.
    pub fn radiance(&self) -> &wgpu::Buffer {
        &self.radiance
    }

    /// The model's vertices.
    pub fn vertex_count(&self) -> u32 {
        self.vertex_count
    }
}

impl GpuModel {
    /// Uploads `model`: its latents as stored (int8 packed, coded records as words;
    /// f16 widened to f32) and its DPI network in f32.
    ///
    /// # Errors
    ///
    /// [`GpuError::Unsupported`] for what the shader does not evaluate: latents
    /// quantized per row, or tables and layers of another shape than the blob's header
    /// says; or a buffer larger than the device binds.
    pub fn new(gpu: &Gpu, model: &Model<'_>) -> Result<Self, GpuError> {
        Self::build(gpu, model, None)
    }

    /// [`GpuModel::new`] with the latents from the engine's own copy instead of the
    /// blob's: for int8 and coded latents, `row_words` little-endian words per vertex
    /// (int8 codes 4 to a word, or a coded record's bytes, zero-padded), which are the
    /// bytes of the `.glb`'s `_NBF_LATENT_k` or `_NBF_RECORD_k` attributes of a vertex,
    /// k in order (docs/GLTF.md). The tables and the network still come from the blob.
    ///
    /// # Errors
    ///
    /// As [`GpuModel::new`], and [`GpuError::Unsupported`] for float latents or
    /// `latents` of another length than the blob's.
    pub fn with_latents(gpu: &Gpu, model: &Model<'_>, latents: &[u32]) -> Result<Self, GpuError> {
        Self::build(gpu, model, Some(latents))
    }

    fn build(gpu: &Gpu, model: &Model<'_>, external: Option<&[u32]>) -> Result<Self, GpuError> {
        let dim = model.latent_dim();
        let (dot_product, feature_head) = head_words(model.head());
        let mut params = Params {
            kind: LATENT_F32,
            dim: dim as u32,
            dot_product: u32::from(dot_product),
            feature_head: u32::from(feature_head),
            ..Params::default()
        };
        let (latents, latent_table, code_table) = latent_words(model, &mut params)?;
        let latents = match external {
            None => latents,
            Some(_) if params.kind == LATENT_F32 => {
                return Err(GpuError::Unsupported("float latents from outside the blob"));
            }
            Some(words) if words.len() != latents.len() => {
                return Err(GpuError::Unsupported("latents of another length than the blob's"));
            }
            Some(words) => words.to_vec(),
        };
        let (layers, weights) = network(model, dim)?;
        params.layer_count = (layers.len() / LAYER_WORDS as usize) as u32;
        let storage = wgpu::BufferUsages::STORAGE;
        let latents = gpu.buffer("latents", bytemuck::cast_slice(&latents), storage)?;
        let latent_table = gpu.buffer("latent table", bytemuck::cast_slice(&latent_table), storage)?;
        let code_table = gpu.buffer("code table", bytemuck::cast_slice(&code_table), storage)?;
        let layers = gpu.buffer("layers", bytemuck::cast_slice(&layers), storage)?;
        let weights = gpu.buffer("weights", bytemuck::cast_slice(&weights), storage)?;
        let vertex_count = model.vertex_count();
        let light = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("light"),
            size: GpuLight::SIZE as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let radiance = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("radiance"),
            size: (u64::from(vertex_count) * 12).max(16),
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let slots = vertex_count.div_ceil(VERTICES_PER_DISPATCH).max(1);
        let alignment = u64::from(gpu.device.limits().min_uniform_buffer_offset_alignment);
        let params_size = std::mem::size_of::<Params>() as u64;
        let dispatch_stride = params_size.next_multiple_of(alignment);
        let dispatches = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("dispatch parameters"),
            size: dispatch_stride * u64::from(slots),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let window = |slot: u64| wgpu::BufferBinding {
            buffer: &dispatches,
            offset: slot * dispatch_stride,
            size: std::num::NonZeroU64::new(params_size),
        };
        let layout = gpu.pipeline.get_bind_group_layout(0);
        let bind_groups = (0..u64::from(slots))
            .map(|slot| {
                bind_group(
                    gpu,
                    &layout,
                    [
                        light.as_entire_binding(),
                        wgpu::BindingResource::Buffer(window(slot)),
                        latents.as_entire_binding(),
                        latent_table.as_entire_binding(),
                        code_table.as_entire_binding(),
                        layers.as_entire_binding(),
                        weights.as_entire_binding(),
                        radiance.as_entire_binding(),
                    ],
                )
            })
            .collect();
        Ok(Self { light, radiance, dispatches, dispatch_stride, bind_groups, params, vertex_count })
    }
}

/// Latent words, their table, the coded field table (see [`latent_words`]).
type LatentWords = (Vec<u32>, Vec<f32>, Vec<u32>);

/// The latents as the shader reads them (`row_words` words per vertex), the table of
/// their dequantization or of the codebook's levels, and a coded record's field
/// table; `params` gets the latent kind and the row layout.
fn latent_words(model: &Model<'_>, params: &mut Params) -> Result<LatentWords, GpuError> {
    let blob = model.blob();
    let dim = model.latent_dim();
    let rows = blob.latents().rows();
    Ok(match blob.latents() {
        Latents::Matrix(m) => match m.data {
            MatrixData::I8(q) if q.axis == QuantAxis::Cols => {
                params.kind = LATENT_INT8;
                params.row_words = dim.div_ceil(4) as u32;
                let mut words = vec![0u32; rows * dim.div_ceil(4)];
                for (v, row) in q.values.chunks_exact(dim.max(1)).enumerate() {
                    for (k, &code) in row.iter().enumerate() {
                        words[v * dim.div_ceil(4) + k / 4] |= u32::from(code as u8) << (8 * (k % 4));
                    }
                }
                let table: Vec<f32> =
                    q.scale.iter().copied().chain(q.zero_point.iter().map(|&z| f32::from(z))).collect();
                (words, table, Vec::new())
            }
            MatrixData::I8(_) => return Err(GpuError::Unsupported("latents quantized per row")),
            _ => {
                let mut values = vec![0f32; rows * dim];
                for (v, row) in values.chunks_exact_mut(dim.max(1)).enumerate() {
                    m.row_into(v, row).ok_or(GpuError::Unsupported("a latent matrix of another shape"))?;
                }
                (values.iter().map(|x| x.to_bits()).collect(), Vec::new(), Vec::new())
            }
        },
        Latents::Coded { codes, .. } => {
            params.kind = LATENT_CODED;
            let row_words = codes.record_len.div_ceil(4);
            params.row_words = row_words as u32;
            params.cluster_bits = u32::from(codes.cluster_bits());
            params.block = codes.block as u32;
            let mut words = vec![0u32; rows * row_words];
            for v in 0..rows {
                let record = codes.record(v).ok_or(GpuError::Unsupported("a record past the latents"))?;
                for (i, &byte) in record.iter().enumerate() {
                    words[v * row_words + i / 4] |= u32::from(byte) << (8 * (i % 4));
                }
            }
            let mut table = Vec::with_capacity(codes.widths.len());
            for c in 0..codes.clusters {
                let mut base = codes.cluster_base[c];
                for &width in &codes.widths[c * codes.block..(c + 1) * codes.block] {
                    table.push(u32::from(width) | (base as u32) << 8);
                    base += 1 << width;
                }
            }
            (words, codes.codebook.to_vec(), table)
        }
    })
}

/// The bind group of one dispatch: the shader's bindings 0 to 7, in order.
fn bind_group(gpu: &Gpu, layout: &wgpu::BindGroupLayout, resources: [wgpu::BindingResource<'_>; 8]) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry<'_>> = resources
        .into_iter()
        .enumerate()
        .map(|(i, resource)| wgpu::BindGroupEntry { binding: i as u32, resource })
        .collect();
    gpu.device.create_bind_group(&wgpu::BindGroupDescriptor { label: Some("nbf shade"), layout, entries: &entries })
}

/// The shader's two words of the head: whether `y` holds `z_L . z_T`, and whether the
/// network is a feature head.
fn head_words(head: DpiHead<()>) -> (bool, bool) {
    match head {
        DpiHead::Network(()) => (false, false),
        DpiHead::NetworkPlusDotProduct(()) | DpiHead::DotProduct => (true, false),
        DpiHead::FeatureHead(()) => (false, true),
    }
}

/// The DPI network as the shader reads it: the transfer half of the first layer
/// (columns D..2D; a feature head's whole first layer), then every other layer,
/// weights dequantized to f32.
fn network(model: &Model<'_>, dim: usize) -> Result<(Vec<u32>, Vec<f32>), GpuError> {
    let mut layers = Layers::default();
    let (feature_head, dpi) = match model.blob().dpi_head() {
        DpiHead::DotProduct => return Ok((layers.words, layers.weights)),
        DpiHead::FeatureHead(dpi) => (true, dpi),
        DpiHead::Network(dpi) | DpiHead::NetworkPlusDotProduct(dpi) => (false, dpi),
    };
    for (i, layer) in dpi.iter().enumerate() {
        if i == 0 && !feature_head {
            layers.push(dim, &layer.weight, dim, None, layer.desc.activation)?;
        } else {
            layers.push(layer.weight.cols, &layer.weight, 0, Some(layer.bias), layer.desc.activation)?;
        }
    }
    Ok((layers.words, layers.weights))
}

#[cfg(test)]
mod tests {
    /// A buffer past the device's limits is an error, not wgpu's panic.
    #[test]
    #[cfg_attr(nbf_no_vulkan, ignore = "needs a Vulkan driver (Debian: mesa-vulkan-drivers)")]
    fn a_buffer_past_the_limits_is_an_error() {
        let Ok(gpu) = super::Gpu::new() else {
            assert!(std::env::var_os("NBF_REQUIRE_GPU").is_none(), "a GPU is required here");
            return;
        };
        let limit = gpu.device.limits().max_storage_buffer_binding_size;
        assert!(gpu.check_size(16).is_ok());
        assert!(gpu.check_size(limit).is_ok());
        assert!(matches!(gpu.check_size(limit + 1), Err(super::GpuError::Unsupported(_))));
    }
}
