//! The 3D view on the GPU: our own wgpu pipelines (WGSL in `shaders/`),
//! instanced capsules and a floor, with a depth buffer, into an offscreen
//! target of the view's own.

use wgpu::util::DeviceExt as _;

use super::scene::{CameraUniform, Capsule};

/// The colour format of the offscreen target (egui reads it as gamma-encoded).
pub const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
/// The depth format.
pub const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// The WGSL of the 3D view.
pub const SCENE_WGSL: &str = include_str!("../../shaders/scene.wgsl");
/// The WGSL that draws the view into egui's pass.
pub const BLIT_WGSL: &str = include_str!("../../shaders/blit.wgsl");

/// The entry points the pipelines name, by shader: what each WGSL must
/// define, each for its stage (`tests/suite/shaders.rs` checks them).
pub mod entry {
    /// Capsules' vertex stage, in [`super::SCENE_WGSL`].
    pub const VS_CAPSULE: &str = "vs_capsule";
    /// Capsules' fragment stage.
    pub const FS_CAPSULE: &str = "fs_capsule";
    /// The floor's vertex stage.
    pub const VS_FLOOR: &str = "vs_floor";
    /// The floor's fragment stage.
    pub const FS_FLOOR: &str = "fs_floor";
    /// The blit's vertex stage, in [`super::BLIT_WGSL`].
    pub const VS_BLIT: &str = "vs_blit";
    /// The blit's fragment stage.
    pub const FS_BLIT: &str = "fs_blit";
}

/// Background colour (sRGB-encoded, as written).
pub const BACKGROUND: wgpu::Color = wgpu::Color {
    r: 0.07,
    g: 0.075,
    b: 0.09,
    a: 1.0,
};

/// A colour and a depth texture of one size.
pub struct Target {
    /// Colour (render attachment, sampled, copied out).
    pub color: wgpu::Texture,
    /// Its view.
    pub color_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
    /// Size in pixels.
    pub size: (u32, u32),
}

impl Target {
    /// Textures of `width` × `height` (at least 1 × 1).
    pub fn new(device: &wgpu::Device, width: u32, height: u32) -> Self {
        let size = wgpu::Extent3d {
            width: width.max(1),
            height: height.max(1),
            depth_or_array_layers: 1,
        };
        let tex = |label, format, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let color = tex(
            "chorus view colour",
            COLOR_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT
                | wgpu::TextureUsages::TEXTURE_BINDING
                | wgpu::TextureUsages::COPY_SRC,
        );
        let depth = tex(
            "chorus view depth",
            DEPTH_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
        );
        Self {
            color_view: color.create_view(&wgpu::TextureViewDescriptor::default()),
            depth_view: depth.create_view(&wgpu::TextureViewDescriptor::default()),
            color,
            size: (size.width, size.height),
        }
    }
}

/// Capsules farther than this from the eye use the coarse mesh, m.
pub const COARSE_BEYOND_M: f32 = 4.0;

/// The pipelines and buffers of the 3D view.
pub struct SceneRenderer {
    capsule_pipeline: wgpu::RenderPipeline,
    floor_pipeline: wgpu::RenderPipeline,
    camera_buffer: wgpu::Buffer,
    camera_bind_group: wgpu::BindGroup,
    mesh: wgpu::Buffer,
    indices: wgpu::Buffer,
    /// The detailed capsule's indices, then the coarse one's: (first, count, base vertex).
    lods: [(u32, u32, i32); 2],
    /// Capsules, near ones first, reordered each frame.
    ordered: Vec<Capsule>,
    instances: wgpu::Buffer,
    instance_capacity: usize,
}

/// The unit sphere split at its equator into an upper half (w = 1) and a
/// lower half (w = 0), so the vertex shader stretches it into a capsule.
fn capsule_mesh(rings: usize, segments: usize) -> (Vec<[f32; 4]>, Vec<u32>) {
    let mut verts = Vec::new();
    // Ring polar angles: 0..π/2 for the top (w = 1), then π/2..π (w = 0);
    // the equator appears twice, once per half: the band between is the
    // cylinder.
    let mut ring_angles = Vec::new();
    for r in 0..=rings {
        ring_angles.push((r as f32 / rings as f32 * std::f32::consts::FRAC_PI_2, 1.0));
    }
    for r in 0..=rings {
        ring_angles.push((
            std::f32::consts::FRAC_PI_2 + r as f32 / rings as f32 * std::f32::consts::FRAC_PI_2,
            0.0,
        ));
    }
    for &(theta, w) in &ring_angles {
        for s in 0..=segments {
            let phi = s as f32 / segments as f32 * std::f32::consts::TAU;
            verts.push([theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos(), w]);
        }
    }
    let row = segments as u32 + 1;
    let mut idx = Vec::new();
    for r in 0..(ring_angles.len() as u32 - 1) {
        for s in 0..segments as u32 {
            let (a, b) = (r * row + s, (r + 1) * row + s);
            idx.extend_from_slice(&[a, b, a + 1, a + 1, b, b + 1]);
        }
    }
    (verts, idx)
}

impl SceneRenderer {
    /// Creates the pipelines (for [`COLOR_FORMAT`] and [`DEPTH_FORMAT`]).
    pub fn new(device: &wgpu::Device) -> Self {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("chorus scene"),
            source: wgpu::ShaderSource::Wgsl(SCENE_WGSL.into()),
        });
        let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("chorus camera"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: wgpu::BufferSize::new(std::mem::size_of::<CameraUniform>() as u64),
                },
                count: None,
            }],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("chorus scene"),
            bind_group_layouts: &[Some(&bgl)],
            immediate_size: 0,
        });
        let depth = || {
            Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: wgpu::StencilState::default(),
                bias: wgpu::DepthBiasState::default(),
            })
        };
        let target = [Some(wgpu::ColorTargetState {
            format: COLOR_FORMAT,
            blend: Some(wgpu::BlendState::REPLACE),
            write_mask: wgpu::ColorWrites::ALL,
        })];
        const MESH_ATTRS: [wgpu::VertexAttribute; 1] = wgpu::vertex_attr_array![0 => Float32x4];
        const INSTANCE_ATTRS: [wgpu::VertexAttribute; 4] =
            wgpu::vertex_attr_array![1 => Float32x3, 2 => Float32, 3 => Float32x3, 4 => Float32x4];
        let capsule_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("chorus capsules"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some(entry::VS_CAPSULE),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                buffers: &[
                    Some(wgpu::VertexBufferLayout {
                        array_stride: 16,
                        step_mode: wgpu::VertexStepMode::Vertex,
                        attributes: &MESH_ATTRS,
                    }),
                    Some(wgpu::VertexBufferLayout {
                        array_stride: std::mem::size_of::<Capsule>() as u64,
                        step_mode: wgpu::VertexStepMode::Instance,
                        // a @0, radius @12, b @16, pad @28, colour @32.
                        attributes: &[
                            INSTANCE_ATTRS[0],
                            INSTANCE_ATTRS[1],
                            wgpu::VertexAttribute {
                                offset: 16,
                                ..INSTANCE_ATTRS[2]
                            },
                            wgpu::VertexAttribute {
                                offset: 32,
                                ..INSTANCE_ATTRS[3]
                            },
                        ],
                    }),
                ],
            },
            primitive: wgpu::PrimitiveState {
                cull_mode: Some(wgpu::Face::Back),
                ..wgpu::PrimitiveState::default()
            },
            depth_stencil: depth(),
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &shader,
                entry_point: Some(entry::FS_CAPSULE),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                targets: &target,
            }),
            multiview_mask: None,
            cache: None,
        });
        let floor_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("chorus floor"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some(entry::VS_FLOOR),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: depth(),
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &shader,
                entry_point: Some(entry::FS_FLOOR),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                targets: &target,
            }),
            multiview_mask: None,
            cache: None,
        });
        let camera_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("chorus camera"),
            size: std::mem::size_of::<CameraUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let camera_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("chorus camera"),
            layout: &bgl,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: camera_buffer.as_entire_binding(),
            }],
        });
        // Few triangles: the software renderer's cost is per triangle (measured
        // in benches/render.rs); closed capsules let the back faces go, and
        // capsules far from the eye use a coarse mesh.
        let (mut verts, mut idx) = capsule_mesh(3, 10);
        let (coarse_v, coarse_i) = capsule_mesh(2, 6);
        let lods = [
            (0, idx.len() as u32, 0),
            (idx.len() as u32, coarse_i.len() as u32, verts.len() as i32),
        ];
        verts.extend(coarse_v);
        idx.extend(coarse_i);
        let mesh = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("chorus capsule mesh"),
            contents: bytemuck::cast_slice(&verts),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let indices = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("chorus capsule indices"),
            contents: bytemuck::cast_slice(&idx),
            usage: wgpu::BufferUsages::INDEX,
        });
        let instance_capacity = 256;
        Self {
            capsule_pipeline,
            floor_pipeline,
            camera_buffer,
            camera_bind_group,
            mesh,
            indices,
            lods,
            ordered: Vec::new(),
            instances: Self::instance_buffer(device, instance_capacity),
            instance_capacity,
        }
    }

    fn instance_buffer(device: &wgpu::Device, capacity: usize) -> wgpu::Buffer {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("chorus capsules"),
            size: (capacity * std::mem::size_of::<Capsule>()) as u64,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    /// Records one frame of the view into `target`: the floor, then every
    /// capsule in one instanced draw.
    pub fn render(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        encoder: &mut wgpu::CommandEncoder,
        target: &Target,
        camera: &CameraUniform,
        capsules: &[Capsule],
    ) {
        if capsules.len() > self.instance_capacity {
            self.instance_capacity = capsules.len().next_power_of_two();
            self.instances = Self::instance_buffer(device, self.instance_capacity);
        }
        queue.write_buffer(&self.camera_buffer, 0, bytemuck::bytes_of(camera));
        // Near capsules first (detailed mesh), far ones after (coarse).
        let eye = [camera.eye[0], camera.eye[1], camera.eye[2]];
        let far = |c: &Capsule| {
            let d2: f32 = (0..3).map(|k| (c.a[k] - eye[k]).powi(2)).sum();
            d2 > COARSE_BEYOND_M * COARSE_BEYOND_M
        };
        self.ordered.clear();
        self.ordered.extend(capsules.iter().filter(|c| !far(c)));
        let near_count = self.ordered.len() as u32;
        self.ordered.extend(capsules.iter().filter(|c| far(c)));
        if !self.ordered.is_empty() {
            queue.write_buffer(&self.instances, 0, bytemuck::cast_slice(&self.ordered));
        }
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("chorus view"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &target.color_view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(BACKGROUND),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &target.depth_view,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Discard,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_bind_group(0, &self.camera_bind_group, &[]);
        pass.set_pipeline(&self.floor_pipeline);
        pass.draw(0..6, 0..1);
        if !capsules.is_empty() {
            pass.set_pipeline(&self.capsule_pipeline);
            pass.set_vertex_buffer(0, self.mesh.slice(..));
            pass.set_vertex_buffer(1, self.instances.slice(..));
            pass.set_index_buffer(self.indices.slice(..), wgpu::IndexFormat::Uint32);
            let total = self.ordered.len() as u32;
            for ((first, count, base), range) in self.lods.iter().zip([0..near_count, near_count..total]) {
                if !range.is_empty() {
                    pass.draw_indexed(*first..first + count, *base, range);
                }
            }
        }
    }
}

/// Why the GPU could not be used.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    /// No adapter at all.
    #[error("no GPU adapter (install Mesa's software drivers: mesa-vulkan-drivers): {0}")]
    NoAdapter(String),
    /// The device could not be created.
    #[error("creating the GPU device: {0}")]
    Device(String),
    /// Reading the frame back failed.
    #[error("reading the frame back: {0}")]
    Readback(String),
}

/// A device for offscreen work, with its adapter's description.
pub struct Headless {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// "name (backend, type)".
    pub adapter: String,
}

/// The backends to try, in order: `WGPU_BACKEND` where it is set, else
/// Vulkan, and OpenGL only where Vulkan has no adapter (asking EGL for one
/// without a display logs an error even when it then finds llvmpipe).
fn backend_order() -> Vec<wgpu::Backends> {
    match wgpu::Backends::from_env() {
        Some(b) => vec![b],
        None => vec![wgpu::Backends::VULKAN, wgpu::Backends::GL],
    }
}

fn instance(backends: wgpu::Backends) -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = backends;
    wgpu::Instance::new(desc)
}

/// Every adapter wgpu finds, described (for CI logs and `chorus adapters`):
/// those of the first backend in [`backend_order`] that has any.
pub fn adapters() -> Vec<String> {
    for backends in backend_order() {
        let found = pollster::block_on(instance(backends).enumerate_adapters(backends));
        if !found.is_empty() {
            return found
                .iter()
                .map(|a| {
                    let i = a.get_info();
                    format!(
                        "{} ({:?}, {:?}, driver {} {})",
                        i.name, i.backend, i.device_type, i.driver, i.driver_info
                    )
                })
                .collect();
        }
    }
    Vec::new()
}

impl Headless {
    /// Opens the first adapter (software ones included) of the first
    /// backend in [`backend_order`] that has one.
    pub fn new() -> Result<Self, GpuError> {
        let mut tried = Vec::new();
        let mut found = None;
        for backends in backend_order() {
            let options = wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::None,
                force_fallback_adapter: false,
                compatible_surface: None,
                apply_limit_buckets: false,
            };
            match pollster::block_on(instance(backends).request_adapter(&options)) {
                Ok(a) => {
                    found = Some(a);
                    break;
                }
                Err(e) => tried.push(format!("{backends:?}: {e}")),
            }
        }
        let adapter = found.ok_or_else(|| GpuError::NoAdapter(tried.join("; ")))?;
        let info = adapter.get_info();
        let limits = if info.backend == wgpu::Backend::Gl {
            wgpu::Limits::downlevel_webgl2_defaults()
        } else {
            wgpu::Limits::default()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("chorus headless"),
            required_limits: limits.using_resolution(adapter.limits()),
            ..Default::default()
        }))
        .map_err(|e| GpuError::Device(e.to_string()))?;
        Ok(Self {
            device,
            queue,
            adapter: format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type),
        })
    }

    /// Submits `encoder` and waits until the GPU has finished it.
    pub fn submit_and_wait(&self, encoder: wgpu::CommandEncoder) -> Result<(), GpuError> {
        let index = self.queue.submit(Some(encoder.finish()));
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(index),
                timeout: Some(std::time::Duration::from_secs(60)),
            })
            .map(|_| ())
            .map_err(|e| GpuError::Readback(e.to_string()))
    }

    /// Copies a target's colour out: tightly packed RGBA8 rows.
    pub fn read(&self, target: &Target, encoder: wgpu::CommandEncoder) -> Result<Vec<u8>, GpuError> {
        let (w, h) = target.size;
        let unpadded = w * 4;
        let padded = wgpu::util::align_to(unpadded, wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
        let buffer = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("chorus readback"),
            size: u64::from(padded) * u64::from(h),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = encoder;
        encoder.copy_texture_to_buffer(
            target.color.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &buffer,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(padded),
                    rows_per_image: None,
                },
            },
            wgpu::Extent3d {
                width: w,
                height: h,
                depth_or_array_layers: 1,
            },
        );
        let index = self.queue.submit(Some(encoder.finish()));
        let slice = buffer.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(index),
                timeout: Some(std::time::Duration::from_secs(60)),
            })
            .map_err(|e| GpuError::Readback(e.to_string()))?;
        rx.recv()
            .map_err(|e| GpuError::Readback(e.to_string()))?
            .map_err(|e| GpuError::Readback(e.to_string()))?;
        let mut out = Vec::with_capacity((unpadded * h) as usize);
        {
            let data = slice
                .get_mapped_range()
                .map_err(|e| GpuError::Readback(e.to_string()))?;
            for row in data.chunks_exact(padded as usize) {
                out.extend_from_slice(&row[..unpadded as usize]);
            }
        }
        buffer.unmap();
        Ok(out)
    }
}
