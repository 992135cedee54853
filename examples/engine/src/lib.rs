#![doc = include_str!("../README.md")]

use std::path::Path;

use anyhow::{Context as _, bail, ensure};
use nbf_format::AlignedBytes;
use nbf_gpu::{Gpu, GpuError, GpuModel, LightUpdate};
use wgpu::util::DeviceExt as _;

/// The draw shader: `examples/engine/src/draw.wgsl`.
pub const DRAW_SHADER: &str = include_str!("draw.wgsl");

/// What an engine keeps of an `nbf export --gltf` file: the mesh, as its glTF loader
/// reads it, and the blob from `extras.nbf.blob`, 64-byte aligned for the runtime.
pub struct Scene {
    /// Vertex positions, in the blob's vertex order.
    pub positions: Vec<[f32; 3]>,
    /// Triangle list.
    pub indices: Vec<u32>,
    /// The blob: `nbf_runtime::Model::parse(scene.blob.as_slice())`.
    pub blob: AlignedBytes,
    /// Every vertex's latents from its `_NBF_LATENT_k` or `_NBF_RECORD_k` attributes,
    /// k in order, as the shade pass reads them (`GpuModel::with_latents`); `None`
    /// when the file has neither.
    pub latents: Option<Vec<u32>>,
}

impl Scene {
    /// Reads the `.glb` that `nbf export --gltf` wrote: its one mesh through the
    /// `gltf` crate's accessor readers, its blob from the binary chunk.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let what = path.display();
        let bytes = std::fs::read(path).with_context(|| format!("cannot read {what}"))?;
        let gltf = gltf::Gltf::from_slice(&bytes).with_context(|| format!("{what} is not glTF"))?;
        let bin = gltf.blob.as_deref().with_context(|| format!("{what}: no binary chunk (not a .glb?)"))?;
        let (mut positions, mut indices, mut latents) = (Vec::new(), Vec::new(), Vec::new());
        for mesh in gltf.document.meshes() {
            for primitive in mesh.primitives() {
                ensure!(primitive.mode() == gltf::mesh::Mode::Triangles, "{what}: a primitive is not a triangle list");
                let reader = primitive.reader(|buffer| match buffer.source() {
                    gltf::buffer::Source::Bin => Some(bin),
                    gltf::buffer::Source::Uri(_) => None,
                });
                let base = positions.len() as u32;
                positions
                    .extend(reader.read_positions().with_context(|| format!("{what}: a primitive has no POSITION"))?);
                let end = positions.len() as u32;
                match reader.read_indices() {
                    Some(read) => indices.extend(read.into_u32().map(|i| base + i)),
                    None => indices.extend(base..end),
                }
                ensure!(indices.iter().all(|&i| i < end), "{what}: an index past its primitive's vertices");
                latents
                    .extend(latent_words(&primitive, bin, (end - base) as usize).with_context(|| format!("{what}"))?);
            }
        }
        // The blob: `extras.nbf.blob.bufferView` of the root (docs/GLTF.md).
        let extras: serde_json::Value = match &gltf.document.as_json().extras {
            Some(raw) => serde_json::from_str(raw.get()).with_context(|| format!("{what}: extras are not JSON"))?,
            None => bail!("{what}: no extras.nbf (not written by `nbf export --gltf`?)"),
        };
        let view =
            extras["nbf"]["blob"]["bufferView"].as_u64().with_context(|| format!("{what}: no extras.nbf.blob"))?;
        let view =
            gltf.document.views().nth(view as usize).with_context(|| format!("{what}: no buffer view {view}"))?;
        let blob = bin
            .get(view.offset()..view.offset() + view.length())
            .with_context(|| format!("{what}: the blob's view runs past the binary chunk"))?;
        let latents = (!latents.is_empty()).then_some(latents);
        Ok(Self { positions, indices, blob: AlignedBytes::from_slice(blob), latents })
    }
}

/// A primitive's `_NBF_LATENT_k` (or `_NBF_RECORD_k`) VEC4s of bytes, interleaved per
/// vertex into words: the layout of the shade pass's latents buffer.
fn latent_words(primitive: &gltf::Primitive<'_>, bin: &[u8], vertices: usize) -> anyhow::Result<Vec<u32>> {
    let mut columns: Vec<(usize, gltf::Accessor<'_>)> = primitive
        .attributes()
        .filter_map(|(semantic, accessor)| match semantic {
            gltf::Semantic::Extras(name) => {
                let k = name.strip_prefix("NBF_LATENT_").or_else(|| name.strip_prefix("NBF_RECORD_"))?;
                Some((k.parse().ok()?, accessor))
            }
            _ => None,
        })
        .collect();
    columns.sort_by_key(|(k, _)| *k);
    ensure!(columns.iter().enumerate().all(|(i, (k, _))| i == *k), "the _NBF_ attributes are not numbered 0, 1, ...");
    let mut words = vec![0u32; vertices * columns.len()];
    for (k, accessor) in &columns {
        use gltf::accessor::{DataType, Dimensions};
        ensure!(
            accessor.dimensions() == Dimensions::Vec4
                && matches!(accessor.data_type(), DataType::I8 | DataType::U8)
                && accessor.count() == vertices,
            "_NBF_ attribute {k} is not a VEC4 of bytes per vertex"
        );
        let view = accessor.view().context("a sparse _NBF_ attribute")?;
        let (start, stride) = (view.offset() + accessor.offset(), view.stride().unwrap_or(4));
        for v in 0..vertices {
            let bytes = bin.get(start + v * stride..start + v * stride + 4).and_then(|b| <[u8; 4]>::try_from(b).ok());
            words[v * columns.len() + k] =
                u32::from_le_bytes(bytes.context("an _NBF_ attribute runs past the binary chunk")?);
        }
    }
    Ok(words)
}

/// `draw.wgsl`'s `View`.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct View {
    view_projection: [[f32; 4]; 4],
    exposure: [f32; 4],
}

/// The clear colour: nbf's picture background (`nbf_trainer::eval::render::BACKGROUND`).
pub const BACKGROUND: [u8; 3] = [110, 110, 110];

/// A headless draw of a scene: its mesh on the device, a colour and a depth target,
/// and the pipeline that reads each vertex's radiance from [`GpuModel::radiance`].
pub struct Renderer {
    pipeline: wgpu::RenderPipeline,
    positions: wgpu::Buffer,
    indices: wgpu::Buffer,
    index_count: u32,
    view: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    color: wgpu::Texture,
    depth: wgpu::Texture,
    read_back: wgpu::Buffer,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

const COLOR: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const DEPTH: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// The draw pipeline: positions and the shade pass's radiance per vertex in, colour
/// and depth out.
fn draw_pipeline(device: &wgpu::Device) -> wgpu::RenderPipeline {
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("draw.wgsl"),
        source: wgpu::ShaderSource::Wgsl(DRAW_SHADER.into()),
    });
    let attribute = |location, offset| wgpu::VertexAttribute {
        format: wgpu::VertexFormat::Float32x3,
        offset,
        shader_location: location,
    };
    let buffers = [
        Some(wgpu::VertexBufferLayout {
            array_stride: 12,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &[attribute(0, 0)],
        }),
        // The radiance nbf-gpu's shade pass wrote: RGB f32 per vertex.
        Some(wgpu::VertexBufferLayout {
            array_stride: 12,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &[attribute(1, 0)],
        }),
    ];
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("nbf draw"),
        layout: None,
        vertex: wgpu::VertexState {
            module: &module,
            entry_point: Some("vertex"),
            compilation_options: Default::default(),
            buffers: &buffers,
        },
        // Both faces: nbf's ray-cast pictures see back faces too.
        primitive: wgpu::PrimitiveState { cull_mode: None, ..Default::default() },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: DEPTH,
            depth_write_enabled: Some(true),
            depth_compare: Some(wgpu::CompareFunction::Less),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: &module,
            entry_point: Some("fragment"),
            compilation_options: Default::default(),
            targets: &[Some(COLOR.into())],
        }),
        multiview_mask: None,
        cache: None,
    })
}

impl Renderer {
    /// Uploads `scene`'s mesh and makes `width` x `height` targets.
    pub fn new(gpu: &Gpu, scene: &Scene, width: u32, height: u32) -> Self {
        let device = gpu.device();
        let pipeline = draw_pipeline(device);
        let positions = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("positions"),
            contents: bytemuck::cast_slice(&scene.positions),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let indices = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("indices"),
            contents: bytemuck::cast_slice(&scene.indices),
            usage: wgpu::BufferUsages::INDEX,
        });
        let view = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("view"),
            size: std::mem::size_of::<View>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("nbf draw"),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: view.as_entire_binding() }],
        });
        let target = |label, format, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let color = target("colour", COLOR, wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC);
        let depth = target("depth", DEPTH, wgpu::TextureUsages::RENDER_ATTACHMENT);
        let read_back = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("colour read back"),
            size: u64::from(padded_row(width) * height),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Self {
            pipeline,
            positions,
            indices,
            index_count: scene.indices.len() as u32,
            view,
            bind_group,
            color,
            depth,
            read_back,
            width,
            height,
        }
    }

    /// Records the draw of the scene with the radiance `model`'s last shade pass
    /// left, seen through `view_projection` (world to clip, y up, depth 0 to 1),
    /// linear radiance times `exposure` through the sRGB curve.
    pub fn encode_draw(
        &self,
        gpu: &Gpu,
        model: &GpuModel,
        view_projection: glam::Mat4,
        exposure: f32,
        encoder: &mut wgpu::CommandEncoder,
    ) {
        let view = View { view_projection: view_projection.to_cols_array_2d(), exposure: [exposure, 0.0, 0.0, 0.0] };
        gpu.queue().write_buffer(&self.view, 0, bytemuck::bytes_of(&view));
        let color = self.color.create_view(&Default::default());
        let depth = self.depth.create_view(&Default::default());
        let clear = BACKGROUND.map(|c| f64::from(c) / 255.0);
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("nbf draw"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &color,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color { r: clear[0], g: clear[1], b: clear[2], a: 1.0 }),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &depth,
                depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Discard }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, &self.bind_group, &[]);
        pass.set_vertex_buffer(0, self.positions.slice(..));
        pass.set_vertex_buffer(1, model.radiance().slice(..));
        pass.set_index_buffer(self.indices.slice(..), wgpu::IndexFormat::Uint32);
        pass.draw_indexed(0..self.index_count, 0, 0..1);
    }

    /// Records the copy of the colour target into the read-back buffer; after the
    /// submit, [`Renderer::pixels`] reads it.
    pub fn encode_read_back(&self, encoder: &mut wgpu::CommandEncoder) {
        encoder.copy_texture_to_buffer(
            self.color.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &self.read_back,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(padded_row(self.width)),
                    rows_per_image: Some(self.height),
                },
            },
            wgpu::Extent3d { width: self.width, height: self.height, depth_or_array_layers: 1 },
        );
    }

    /// The RGB pixels, row-major from the top, once the copy is done.
    pub fn pixels(&self, gpu: &Gpu) -> Result<Vec<[u8; 3]>, GpuError> {
        let bytes = gpu.read_back(&self.read_back)?;
        let row = padded_row(self.width) as usize;
        Ok(bytes
            .chunks_exact(row)
            .flat_map(|r| r[..4 * self.width as usize].chunks_exact(4).map(|p| [p[0], p[1], p[2]]))
            .collect())
    }
}

/// Bytes per row of the read-back buffer: 4 per pixel, padded to wgpu's 256.
fn padded_row(width: u32) -> u32 {
    (4 * width).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
}

/// Writes an 8-bit RGB PNG.
pub fn save_png(path: &Path, width: u32, height: u32, rgb: &[[u8; 3]]) -> anyhow::Result<()> {
    image::save_buffer(path, rgb.as_flattened(), width, height, image::ExtendedColorType::Rgb8)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Where a frame's light comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameLight {
    /// An equirectangular `.hdr` or `.exr`, turned a full circle about the up axis
    /// over the frames and resampled every frame.
    Map(std::path::PathBuf),
    /// Time of day: a clear sky ([`nbf_runtime::sky`]) whose sun rises at azimuth 0,
    /// crosses the sky and sets at azimuth 180 over the frames, evaluated straight
    /// into the model's octahedral map every frame.
    TimeOfDay {
        /// Atmospheric turbidity, 1.7 to 10.
        turbidity: f32,
    },
}

/// The sun of frame `frame` of `frames` in [`FrameLight::TimeOfDay`]: elevation 2 degrees
/// at either end of the day, 70 at noon.
pub fn sun_of_frame(frame: u32, frames: u32, turbidity: f32) -> nbf_runtime::sky::SkyParams {
    let t = (frame as f32 + 0.5) / frames.max(1) as f32;
    nbf_runtime::sky::SkyParams {
        elevation_degrees: 2.0 + 68.0 * (std::f32::consts::PI * t).sin(),
        azimuth_degrees: 180.0 * t,
        turbidity,
        ..nbf_runtime::sky::SkyParams::default()
    }
}

/// What [`run`] does: `frames` frames of `scene` under `lighting`, `width` x `height`,
/// written to `out/frame_NNN.png`.
#[derive(Debug, Clone)]
pub struct Settings {
    /// The `.glb` of `nbf export --gltf`.
    pub scene: std::path::PathBuf,
    /// The light of the frames.
    pub lighting: FrameLight,
    /// Frames to draw.
    pub frames: u32,
    /// Picture width.
    pub width: u32,
    /// Picture height.
    pub height: u32,
    /// Diffuse albedo, linear RGB.
    pub albedo: [f32; 3],
    /// Where the pictures go.
    pub out: std::path::PathBuf,
    /// Make the light on the GPU (`nbf_gpu::LightUpdate`): the sky or the turned map
    /// and the encoder as compute passes, nothing uploaded per frame. Otherwise on
    /// the CPU, the block uploaded.
    pub light_on_gpu: bool,
}

/// Milliseconds each stage of one frame took, CPU stages and GPU stages (submit to
/// done) apart.
#[derive(Debug, Clone, Copy, Default)]
pub struct FrameTimes {
    /// CPU: the model's octahedral map of the frame's light: the map turned and
    /// resampled, or the sky evaluated.
    pub environment: f64,
    /// CPU: `Model::encode_light_into`, the light encoder and the first DPI layer.
    pub encode_light: f64,
    /// CPU: `Model::gpu_light`, the uniform block.
    pub gpu_light: f64,
    /// GPU, with [`Settings::light_on_gpu`]: the whole light update on the device
    /// (the sky or the turned map, the encoder), submit to done; the three CPU stages
    /// are then 0.
    pub gpu_update: f64,
    /// GPU: the shade pass, every vertex.
    pub shade: f64,
    /// GPU: the draw.
    pub draw: f64,
    /// The picture read back and written as PNG (a real engine presents it instead).
    pub read_back: f64,
    /// For scale, not part of the frame: the same shading on one CPU thread
    /// (`Model::shade`, or for coded latents `Model::light_table` and `shade_table`).
    pub cpu_shade: f64,
}

impl FrameTimes {
    /// The light update, sky or map to the GPU's light block: what a lighting
    /// change costs the CPU, or the GPU with [`Settings::light_on_gpu`].
    pub fn light_update(&self) -> f64 {
        self.environment + self.encode_light + self.gpu_light + self.gpu_update
    }
}

/// The frame loop of an engine that relights an nbf scene every frame: [`App::init`]
/// once, then [`App::update`] and [`App::render`] each frame; returns each frame's
/// stage times.
pub fn run(settings: &Settings, mut on_frame: impl FnMut(u32, &FrameTimes)) -> anyhow::Result<Vec<FrameTimes>> {
    let scene = Scene::load(&settings.scene)?;
    let mut app = App::init(&scene, settings)?;
    let mut times = Vec::with_capacity(settings.frames as usize);
    for frame in 0..settings.frames {
        let mut t = FrameTimes::default();
        let light = app.update(frame, &mut t)?;
        app.render(frame, light.as_ref(), &mut t)?;
        on_frame(frame, &t);
        times.push(t);
    }
    Ok(times)
}

/// What each frame's light is made from: the map's pixels, read once, or the sky.
enum LightSource {
    /// A map prepared once for the model's N (`PreparedMap`), its storage kept:
    /// turning it each frame then costs a splat per prepared pixel.
    Map {
        prepared: Vec<f32>,
    },
    Sky {
        turbidity: f32,
    },
}

/// An engine's state for one nbf scene, as a wgpu example holds its own: what
/// [`App::init`] creates once and every frame reuses.
pub struct App<'a> {
    settings: &'a Settings,
    model: nbf_runtime::Model<'a>,
    source: LightSource,
    gpu: Gpu,
    on_gpu: GpuModel,
    /// With [`Settings::light_on_gpu`]: the light update on the device.
    light_update: Option<LightUpdate>,
    renderer: Renderer,
    view_projection: glam::Mat4,
    // Caller-owned, reused every frame: the octahedral map, the light, its scratch.
    octahedral: Vec<[f32; 3]>,
    light: Box<nbf_runtime::Light>,
    scratch: Box<nbf_runtime::Scratch>,
    cpu_radiance: Vec<[f32; 3]>,
    table_entries: Vec<nbf_runtime::TableEntry>,
    exposure: Option<f32>,
}

fn runtime_error(settings: &Settings) -> impl Fn(nbf_runtime::Error) -> anyhow::Error + '_ {
    |e| anyhow::anyhow!("{}: {e}", settings.scene.display())
}

fn gpu_error(e: GpuError) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

/// Milliseconds since `start`.
fn ms(start: std::time::Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e3
}

impl<'a> App<'a> {
    /// Once per scene: the model from the `.glb`'s blob, the light's source, the
    /// device, the model and the draw pipeline on it, the buffers each frame reuses.
    pub fn init(scene: &'a Scene, settings: &'a Settings) -> anyhow::Result<Self> {
        let model = nbf_runtime::Model::parse(scene.blob.as_slice()).map_err(runtime_error(settings))?;
        ensure!(
            model.vertex_count() as usize == scene.positions.len(),
            "{}: the blob shades {} vertices, the mesh has {}",
            settings.scene.display(),
            model.vertex_count(),
            scene.positions.len()
        );
        let source = match &settings.lighting {
            FrameLight::Map(path) => {
                let image = image::open(path).with_context(|| format!("cannot read {}", path.display()))?.into_rgb32f();
                let (width, height) = image.dimensions();
                let pixels: Vec<[f32; 3]> = image.pixels().map(|p| p.0).collect();
                let equirect = nbf_runtime::resample::Equirect { width, height, pixels: &pixels };
                let n = model.resolution();
                // Over the runtime's limits there is no length; preparing then says why.
                let len = nbf_runtime::resample::PreparedMap::equirect_storage_len(width, height, n).unwrap_or(0);
                let mut prepared = vec![0.0f32; len];
                nbf_runtime::resample::PreparedMap::from_equirect(&equirect, n, &mut prepared)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
                LightSource::Map { prepared }
            }
            FrameLight::TimeOfDay { turbidity } => LightSource::Sky { turbidity: *turbidity },
        };
        let gpu = Gpu::new().map_err(gpu_error)?;
        // The latents from the mesh's attributes, as an engine streams them with the
        // mesh; the blob supplies the tables and the network.
        let on_gpu = match &scene.latents {
            Some(words) => GpuModel::with_latents(&gpu, &model, words),
            None => GpuModel::new(&gpu, &model),
        }
        .map_err(gpu_error)?;
        let light_update = match (&source, settings.light_on_gpu) {
            (_, false) => None,
            (LightSource::Map { prepared }, true) => {
                let mut update = LightUpdate::new(&gpu, &model).map_err(gpu_error)?;
                update.set_prepared_map(&gpu, prepared).map_err(gpu_error)?;
                Some(update)
            }
            (LightSource::Sky { .. }, true) => Some(LightUpdate::new(&gpu, &model).map_err(gpu_error)?),
        };
        let renderer = Renderer::new(&gpu, scene, settings.width, settings.height);
        let view_projection = orbit_view(&scene.positions, settings.width, settings.height);
        std::fs::create_dir_all(&settings.out).with_context(|| format!("cannot create {}", settings.out.display()))?;
        let n = model.resolution();
        Ok(Self {
            settings,
            source,
            gpu,
            on_gpu,
            light_update,
            renderer,
            view_projection,
            octahedral: vec![[0.0f32; 3]; (n * n) as usize],
            light: Box::new(nbf_runtime::Light::new()),
            scratch: Box::new(nbf_runtime::Scratch::new()),
            cpu_radiance: vec![[0.0f32; 3]; scene.positions.len()],
            table_entries: vec![nbf_runtime::TableEntry::default(); model.light_table_len()],
            exposure: None,
            model,
        })
    }

    /// The light update of frame `frame`: its light (the map turned, or the sky of
    /// the hour) made octahedral, encoded, and laid out as the GPU's light block.
    /// On the CPU it returns the block to upload; with [`Settings::light_on_gpu`] the
    /// device makes it in place and this returns `None`.
    pub fn update(&mut self, frame: u32, t: &mut FrameTimes) -> anyhow::Result<Option<nbf_runtime::GpuLight>> {
        let nbf = runtime_error(self.settings);
        let n = self.model.resolution();
        let rotation = glam::Quat::from_rotation_y(std::f32::consts::TAU * frame as f32 / self.settings.frames as f32);
        let start = std::time::Instant::now();
        if let Some(update) = &self.light_update {
            let gpu = &self.gpu;
            let mut encoder = gpu.device().create_command_encoder(&Default::default());
            match &self.source {
                LightSource::Map { .. } => update.encode_turned_map(gpu, rotation, &mut encoder),
                LightSource::Sky { turbidity } => {
                    let sun = sun_of_frame(frame, self.settings.frames, *turbidity);
                    update.encode_sky(gpu, &nbf_runtime::sky::Sky::new(sun).map_err(&nbf)?, &mut encoder)
                }
            }
            .map_err(gpu_error)?;
            update.encode_light(&self.on_gpu, &mut encoder);
            gpu.queue().submit([encoder.finish()]);
            gpu.device().poll(wgpu::PollType::wait_indefinitely()).map_err(|e| anyhow::anyhow!("{e}"))?;
            t.gpu_update = ms(start);
            return Ok(None);
        }
        match &self.source {
            LightSource::Map { prepared } => {
                let map = nbf_runtime::resample::PreparedMap::from_storage(prepared).map_err(&nbf)?;
                map.resample_into(rotation, &mut self.octahedral).map_err(&nbf)?;
            }
            LightSource::Sky { turbidity } => {
                let sun = sun_of_frame(frame, self.settings.frames, *turbidity);
                let sky = nbf_runtime::sky::Sky::new(sun).map_err(&nbf)?;
                sky.octahedral_into(n, 1, &mut self.octahedral).map_err(&nbf)?;
            }
        }
        t.environment = ms(start);
        let start = std::time::Instant::now();
        self.model.encode_light_into(&self.octahedral, &mut self.scratch, &mut self.light).map_err(&nbf)?;
        t.encode_light = ms(start);
        let start = std::time::Instant::now();
        let block = self.model.gpu_light(&self.light).map_err(&nbf)?;
        t.gpu_light = ms(start);
        Ok(Some(block))
    }

    /// The GPU's part of frame `frame` under `light` (uploaded; `None`: the block
    /// the device made): the shade pass over every vertex, the draw, and the picture
    /// read back to `out/frame_NNN.png`.
    pub fn render(
        &mut self,
        frame: u32,
        light: Option<&nbf_runtime::GpuLight>,
        t: &mut FrameTimes,
    ) -> anyhow::Result<()> {
        let (albedo, vertices) = (self.settings.albedo, self.model.vertex_count());
        let start = std::time::Instant::now();
        if let Some(light) = light {
            self.gpu.set_light(&self.on_gpu, light);
        }
        let mut encoder = self.gpu.device().create_command_encoder(&Default::default());
        self.gpu.encode_shade(&self.on_gpu, 0, vertices, albedo, &mut encoder).map_err(gpu_error)?;
        self.gpu.queue().submit([encoder.finish()]);
        self.gpu.device().poll(wgpu::PollType::wait_indefinitely()).map_err(|e| anyhow::anyhow!("{e}"))?;
        t.shade = ms(start);
        // The first frame fixes the exposure, as an engine's auto-exposure settles:
        // its 99th-percentile vertex luminance maps to 1. Under a moving sun it
        // follows the light, every frame.
        if matches!(self.source, LightSource::Sky { .. }) {
            self.exposure = None;
        }
        if self.light_update.is_none() {
            t.cpu_shade = self.shade_on_cpu()?;
            if self.exposure.is_none() {
                self.exposure = Some(auto_exposure(&self.cpu_radiance));
            }
        }
        let exposure = match self.exposure {
            Some(e) => e,
            None => {
                // The light is on the device only: the radiance it gave, read back.
                let bytes = self.gpu.read_buffer(self.on_gpu.radiance(), 0, 12 * u64::from(vertices));
                let radiance: Vec<[f32; 3]> = bytemuck::cast_slice(&bytes.map_err(gpu_error)?).to_vec();
                *self.exposure.insert(auto_exposure(&radiance))
            }
        };

        let gpu = &self.gpu;
        let start = std::time::Instant::now();
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        self.renderer.encode_draw(gpu, &self.on_gpu, self.view_projection, exposure, &mut encoder);
        gpu.queue().submit([encoder.finish()]);
        gpu.device().poll(wgpu::PollType::wait_indefinitely()).map_err(|e| anyhow::anyhow!("{e}"))?;
        t.draw = ms(start);

        let start = std::time::Instant::now();
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        self.renderer.encode_read_back(&mut encoder);
        gpu.queue().submit([encoder.finish()]);
        let pixels = self.renderer.pixels(gpu).map_err(gpu_error)?;
        let (width, height) = (self.settings.width, self.settings.height);
        save_png(&self.settings.out.join(format!("frame_{frame:03}.png")), width, height, &pixels)?;
        t.read_back = ms(start);
        Ok(())
    }

    /// For scale, and for the exposure under a moving sun: the frame's radiance on
    /// one CPU thread; its milliseconds.
    fn shade_on_cpu(&mut self) -> anyhow::Result<f64> {
        let nbf = runtime_error(self.settings);
        let albedo = self.settings.albedo;
        let start = std::time::Instant::now();
        if self.table_entries.is_empty() {
            self.model.shade(&self.light, 0, albedo, &mut self.cpu_radiance).map_err(&nbf)?;
        } else {
            // Coded latents: by the light's lookup table, built in this time too.
            let table = self.model.light_table(&self.light, &mut self.table_entries).map_err(&nbf)?;
            self.model.shade_table(&table, 0, albedo, &mut self.cpu_radiance).map_err(&nbf)?;
        }
        Ok(ms(start))
    }
}

/// The exposure that maps the 99th-percentile luminance of `radiance` to 1.
pub fn auto_exposure(radiance: &[[f32; 3]]) -> f32 {
    let mut l: Vec<f32> =
        radiance.iter().map(|c| 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]).filter(|l| l.is_finite()).collect();
    if l.is_empty() {
        return 1.0;
    }
    let k = (l.len() * 99 / 100).min(l.len() - 1);
    let (_, p99, _) = l.select_nth_unstable_by(k, f32::total_cmp);
    if *p99 > 0.0 { 1.0 / *p99 } else { 1.0 }
}

/// A camera 35 degrees round and 25 up, 30 degrees of vertical field of view, its
/// view filled by the scene's bounding sphere.
pub fn orbit_view(positions: &[[f32; 3]], width: u32, height: u32) -> glam::Mat4 {
    use glam::Vec3;
    use glam::camera::rh::{proj::directx, view::look_at_mat4};
    let (lo, hi) = positions.iter().fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(lo, hi), &p| {
        (lo.min(Vec3::from(p)), hi.max(Vec3::from(p)))
    });
    let (center, radius) = ((lo + hi) * 0.5, ((hi - lo) * 0.5).length().max(1e-6));
    let (azimuth, elevation, fov) = (35f32.to_radians(), 25f32.to_radians(), 30f32.to_radians());
    let back = Vec3::new(elevation.cos() * azimuth.sin(), elevation.sin(), elevation.cos() * azimuth.cos());
    let distance = radius / (fov * 0.5).sin();
    let aspect = width as f32 / height.max(1) as f32;
    directx::perspective(fov, aspect, (distance - radius) * 0.5, distance + radius)
        * look_at_mat4(center + back * distance, center, Vec3::Y)
}
