//! The 3D viewport in egui: an egui-wgpu paint callback that renders the
//! scene into the view's own offscreen target (with depth) in `prepare`,
//! then draws that target into egui's pass in `paint`.

use std::sync::Arc;

use crate::render::scene::CameraUniform;
use crate::render::{gpu, Capsule, SceneRenderer, Target};

/// GPU state of the viewport, kept in egui-wgpu's callback resources.
pub struct ViewResources {
    scene: SceneRenderer,
    target: Option<Target>,
    blit: wgpu::RenderPipeline,
    blit_layout: wgpu::BindGroupLayout,
    sampler: wgpu::Sampler,
    bind_group: Option<wgpu::BindGroup>,
}

impl ViewResources {
    /// Creates the pipelines; `target_format` is egui's.
    pub fn new(device: &wgpu::Device, target_format: wgpu::TextureFormat) -> Self {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("chorus blit"),
            source: wgpu::ShaderSource::Wgsl(gpu::BLIT_WGSL.into()),
        });
        let blit_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("chorus blit"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: true },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
            ],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("chorus blit"),
            bind_group_layouts: &[Some(&blit_layout)],
            immediate_size: 0,
        });
        let blit = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("chorus blit"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some(gpu::entry::VS_BLIT),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: None,
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &shader,
                entry_point: Some(gpu::entry::FS_BLIT),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: target_format,
                    blend: None,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("chorus blit"),
            mag_filter: wgpu::FilterMode::Nearest,
            min_filter: wgpu::FilterMode::Nearest,
            ..Default::default()
        });
        Self {
            scene: SceneRenderer::new(device),
            target: None,
            blit,
            blit_layout,
            sampler,
            bind_group: None,
        }
    }
}

/// One frame of the viewport.
pub struct ViewCallback {
    /// What to draw.
    pub capsules: Arc<Vec<Capsule>>,
    /// The camera.
    pub camera: CameraUniform,
    /// The view's size in pixels.
    pub size_px: (u32, u32),
}

impl egui_wgpu::CallbackTrait for ViewCallback {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen: &egui_wgpu::ScreenDescriptor,
        encoder: &mut wgpu::CommandEncoder,
        resources: &mut egui_wgpu::CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        let Some(r) = resources.get_mut::<ViewResources>() else {
            return Vec::new();
        };
        let (w, h) = (self.size_px.0.max(1), self.size_px.1.max(1));
        if r.target.as_ref().is_none_or(|t| t.size != (w, h)) {
            let target = Target::new(device, w, h);
            r.bind_group = Some(device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("chorus blit"),
                layout: &r.blit_layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: wgpu::BindingResource::TextureView(&target.color_view),
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: wgpu::BindingResource::Sampler(&r.sampler),
                    },
                ],
            }));
            r.target = Some(target);
        }
        if let Some(target) = &r.target {
            r.scene
                .render(device, queue, encoder, target, &self.camera, &self.capsules);
        }
        Vec::new()
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        resources: &egui_wgpu::CallbackResources,
    ) {
        let Some(r) = resources.get::<ViewResources>() else {
            return;
        };
        let Some(bind_group) = &r.bind_group else { return };
        pass.set_pipeline(&r.blit);
        pass.set_bind_group(0, bind_group, &[]);
        pass.draw(0..3, 0..1);
    }
}
