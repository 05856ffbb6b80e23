//! The viewport's GPU side: an `egui_wgpu` paint callback that renders the Gaussians with the
//! project's rasterizer into its own buffer and presents that buffer in the viewport rect with a
//! small blit pipeline (no texture upload per frame). Re-renders only when the camera, the
//! Gaussians or the mode changed; otherwise the last image is presented again. In the window
//! the render runs on its own thread (`viewport_render`), so a frame never waits for the
//! splats: it presents the newest finished image; headless, it renders in the frame, so that
//! a screenshot shows the frame's own camera.

use std::sync::Arc;

use egui_wgpu::wgpu;
use wgpu::util::DeviceExt;

use crate::gpu::layout::{bindings, gpu_struct, Wgsl};
use crate::gpu::GpuContext;
use crate::scene::Camera;
use crate::splat::{HostGaussians, SH_C0};

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RenderMode {
    #[default]
    Colour,
    Depth,
    Normal,
    PlaneId,
}

impl RenderMode {
    pub const ALL: [RenderMode; 4] = [
        RenderMode::Colour,
        RenderMode::Depth,
        RenderMode::Normal,
        RenderMode::PlaneId,
    ];

    pub fn label(self) -> &'static str {
        match self {
            RenderMode::Colour => "Colour",
            RenderMode::Depth => "Depth",
            RenderMode::Normal => "Normal",
            RenderMode::PlaneId => "Plane id",
        }
    }
}

/// The Gaussians a viewport shows, versioned so the GPU copy is refreshed only on change.
pub struct SplatScene {
    pub generation: u64,
    pub gaussians: HostGaussians,
    /// The same Gaussians coloured by plane, for the plane-id mode.
    pub by_plane: HostGaussians,
    /// Each Gaussian's plane id (-1 for free ones), as the PLY export writes it.
    pub plane_ids: Vec<f32>,
}

impl SplatScene {
    /// The scene of `gaussians` with their plane ids (-1 for free ones): the plane-id copy
    /// gets one flat colour per plane (grey for free Gaussians). Cheap enough for the trainer
    /// thread, which builds it so that the UI thread only swaps a pointer.
    pub fn new(gaussians: HostGaussians, plane_ids: &[i32], generation: u64) -> Self {
        let mut by_plane = gaussians.clone();
        let k = by_plane.coeffs() * 3;
        for (g, &p) in plane_ids.iter().enumerate().take(by_plane.len()) {
            let c = if p >= 0 {
                super::plane_colour(p as usize)
            } else {
                egui::Color32::GRAY
            };
            let sh = &mut by_plane.sh[g * k..(g + 1) * k];
            sh.fill(0.0);
            for ch in 0..3 {
                sh[ch] = (c[ch] as f32 / 255.0 - 0.5) / SH_C0;
            }
        }
        SplatScene {
            generation,
            gaussians,
            by_plane,
            plane_ids: plane_ids.iter().map(|&p| p as f32).collect(),
        }
    }
}

const BLIT_WGSL: &str = include_str!("../../shaders/viewport_blit.wgsl");
const BLIT: Wgsl = Wgsl::Verbatim {
    name: "viewport_blit",
    source: BLIT_WGSL,
};

gpu_struct! {
    #[derive(Debug)]
    struct BlitUniform {
        width: u32,
        height: u32,
        mode: u32,
        srgb_target: u32,
        depth_near: f32,
        depth_far: f32,
        _pad0: f32,
        _pad1: f32,
    }
    mirrors Blit in BLIT
}

bindings! {
    /// `shaders/viewport_blit.wgsl`.
    mod blit {
        PARAMS: u = 0,
        IMAGE: img = 1,
    }
}

/// Lives in egui-wgpu's callback resources: one per app.
pub struct ViewportGpu {
    ctx: GpuContext,
    raster: super::viewport_render::ViewportRaster,
    pipeline: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    uniform: wgpu::Buffer,
    srgb_target: bool,
    /// The image presented: what it shows, its size, whether it is packed RGBA8 (the CPU
    /// path) and the blit's bind group.
    last: Option<(RenderKey, (u32, u32), bool, wgpu::BindGroup)>,
    /// Set for the window: renders run there, and `requested` is the newest thing asked of
    /// it. A frame asks for its own camera even while an earlier render runs: the thread
    /// takes the newest request as soon as it is free, so that rendering and the frame's own
    /// drawing overlap instead of taking turns.
    thread: Option<super::viewport_render::RenderThread>,
    requested: Option<RenderKey>,
    failed: Option<RenderKey>,
    pub last_error: Option<String>,
    pub frames_rendered: u64,
    /// When each image since the last `take_image_log` was first presented, with its size
    /// and render time (`topogs gui --frame-stats`).
    image_log: Vec<ImageShown>,
    /// Time a threaded CPU render may take before its resolution drops.
    pub render_budget: std::time::Duration,
}

/// One image the viewport presented.
#[derive(Clone, Copy, Debug)]
pub struct ImageShown {
    pub at: std::time::Instant,
    pub size: (u32, u32),
    pub reduced: bool,
    pub took: std::time::Duration,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct RenderKey {
    generation: u64,
    mode: RenderMode,
    depth_range: (f32, f32),
    view: [f32; 16],
    size: (u32, u32),
    fx: f32,
}

impl ViewportGpu {
    pub fn new(ctx: GpuContext, target_format: wgpu::TextureFormat) -> Self {
        let device = &ctx.device;
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("viewport blit"),
            source: wgpu::ShaderSource::Wgsl(BLIT_WGSL.into()),
        });
        let entry = |binding, ty| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty,
            count: None,
        };
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("viewport blit"),
            entries: &[
                entry(
                    blit::PARAMS.index,
                    wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                ),
                entry(
                    blit::IMAGE.index,
                    wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Storage { read_only: true },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                ),
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("viewport blit"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("viewport blit"),
            layout: Some(&pipeline_layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            fragment: Some(wgpu::FragmentState {
                module: &shader,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: target_format,
                    blend: None,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: None,
            multisample: wgpu::MultisampleState::default(),
            multiview_mask: None,
            cache: None,
        });
        let uniform = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("viewport blit"),
            contents: bytemuck::bytes_of(&BlitUniform::zeroed()),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        });
        let raster = super::viewport_render::ViewportRaster::for_adapter(&ctx, false);
        ViewportGpu {
            raster,
            pipeline,
            layout,
            uniform,
            srgb_target: target_format.is_srgb(),
            ctx,
            last: None,
            thread: None,
            requested: None,
            failed: None,
            last_error: None,
            frames_rendered: 0,
            image_log: Vec::new(),
            render_budget: super::viewport_render::DEFAULT_RENDER_BUDGET,
        }
    }

    /// Renders on a thread from now on (the window), waking `repaint` when an image is done.
    /// Its rasterizer time-slices its tile passes, so that frames wait behind one chunk of
    /// them on the shared queue rather than a whole render.
    pub fn render_on_thread(&mut self, repaint: egui::Context) {
        self.thread = Some(super::viewport_render::RenderThread::spawn(
            self.ctx.clone(),
            repaint,
        ));
    }

    fn key(scene: &SplatScene, camera: &Camera, mode: RenderMode, depth: (f32, f32)) -> RenderKey {
        let k = camera.intrinsics;
        RenderKey {
            generation: scene.generation,
            mode,
            depth_range: depth,
            view: camera.world_to_camera().as_mat4().to_cols_array(),
            size: (k.width, k.height),
            fx: k.fx as f32,
        }
    }

    /// The images presented since the last call (and the log restarted).
    pub fn take_image_log(&mut self) -> Vec<ImageShown> {
        std::mem::take(&mut self.image_log)
    }

    fn show(&mut self, key: RenderKey, image: super::viewport_render::Image, shown: ImageShown) {
        let bind = self
            .ctx
            .device
            .create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("viewport blit"),
                layout: &self.layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: blit::PARAMS.index,
                        resource: self.uniform.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: blit::IMAGE.index,
                        resource: image.buffer.as_entire_binding(),
                    },
                ],
            });
        self.last = Some((key, image.size, image.packed, bind));
        self.last_error = None;
        self.frames_rendered += 1;
        // Bounded: nothing may read it in a window without --frame-stats.
        if self.image_log.len() < 10_000 {
            self.image_log.push(shown);
        }
    }

    /// Makes the newest image of `scene` from `camera` the one presented: rendered now
    /// (headless), or asked of the render thread, presenting the last finished one meanwhile.
    fn render(
        &mut self,
        scene: &Arc<SplatScene>,
        camera: &Camera,
        mode: RenderMode,
        depth_range: (f32, f32),
    ) {
        let key = Self::key(scene, camera, mode, depth_range);
        if self.thread.is_some() {
            if let Some(done) = self.thread.as_ref().and_then(|t| t.take()) {
                match done.image {
                    Ok(image) => {
                        let shown = ImageShown {
                            at: std::time::Instant::now(),
                            size: image.rendered,
                            reduced: done.reduced,
                            took: done.took,
                        };
                        self.show(done.key, image, shown)
                    }
                    Err(e) => {
                        self.last_error = Some(e);
                        self.failed = Some(done.key);
                    }
                }
            }
            // A render that failed is not asked for again until something changes.
            let shown = self.last.as_ref().is_some_and(|l| l.0 == key) || self.failed == Some(key);
            let asked = self.requested == Some(key);
            if let (false, false, Some(t)) = (shown, asked, &self.thread) {
                t.request(super::viewport_render::Request {
                    key,
                    scene: scene.clone(),
                    camera: *camera,
                    mode,
                    depth_range,
                    budget: self.render_budget,
                });
                self.requested = Some(key);
            }
            return;
        }
        if self.last.as_ref().is_some_and(|l| l.0 == key) {
            return;
        }
        let started = std::time::Instant::now();
        match super::viewport_render::upload_and_render(
            &self.ctx,
            &mut self.raster,
            scene,
            camera,
            mode,
            depth_range,
            None,
        ) {
            Ok(image) => {
                let shown = ImageShown {
                    at: std::time::Instant::now(),
                    size: image.size,
                    reduced: false,
                    took: started.elapsed(),
                };
                self.show(key, image, shown)
            }
            Err(e) => self.last_error = Some(e),
        }
    }
}

use bytemuck::Zeroable;

/// One frame's request: what to draw and from where.
pub struct SplatCallback {
    pub scene: Arc<SplatScene>,
    pub camera: Camera,
    pub mode: RenderMode,
    pub depth_range: (f32, f32),
    pub render_budget: std::time::Duration,
}

impl egui_wgpu::CallbackTrait for SplatCallback {
    fn prepare(
        &self,
        _device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen: &egui_wgpu::ScreenDescriptor,
        _encoder: &mut wgpu::CommandEncoder,
        resources: &mut egui_wgpu::CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        let Some(gpu) = resources.get_mut::<ViewportGpu>() else {
            return Vec::new();
        };
        gpu.render_budget = self.render_budget;
        gpu.render(&self.scene, &self.camera, self.mode, self.depth_range);
        // The presented image may be an earlier, differently sized one (threaded renders).
        let Some((_, (width, height), packed, _)) = gpu.last else {
            return Vec::new();
        };
        let mode = match self.mode {
            _ if packed => 3,
            RenderMode::Colour | RenderMode::PlaneId => 0,
            RenderMode::Depth => 1,
            RenderMode::Normal => 2,
        };
        let u = BlitUniform {
            width,
            height,
            mode,
            srgb_target: gpu.srgb_target as u32,
            depth_near: self.depth_range.0,
            depth_far: self.depth_range.1,
            _pad0: 0.0,
            _pad1: 0.0,
        };
        queue.write_buffer(&gpu.uniform, 0, bytemuck::bytes_of(&u));
        Vec::new()
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        render_pass: &mut wgpu::RenderPass<'static>,
        resources: &egui_wgpu::CallbackResources,
    ) {
        let Some(gpu) = resources.get::<ViewportGpu>() else {
            return;
        };
        let Some((_, _, _, bind)) = &gpu.last else {
            return;
        };
        render_pass.set_pipeline(&gpu.pipeline);
        render_pass.set_bind_group(0, bind, &[]);
        render_pass.draw(0..3, 0..1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::layout::check::{assert_bindings, assert_struct};

    #[test]
    fn blit_uniform_matches_wgsl() {
        assert_struct::<BlitUniform>();
    }

    #[test]
    fn blit_bindings_match_wgsl() {
        assert_bindings(BLIT, &[blit::ALL]);
    }
}
