//! Where a training step's pixel work runs: the rasterizer's forward and backward and the
//! pixel losses L_rgb and L_geo. Two backends behind one interface, so that `Trainer::step`,
//! densification, plane control, checkpoints and snapshots do not care which:
//! - `Gpu`: the wgpu rasterizer and loss kernels, parameters uploaded each step, gradients
//!   read back once (`pixel_losses` has the loss side);
//! - `Cpu`: `splat::CpuRasterizer` and the CPU losses (`image_loss`, `geo`) on the host's
//!   own parameters; nothing crosses to a device.
//!
//! `TrainConfig::device` picks one; `Auto` takes the GPU backend on a real GPU and the CPU
//! backend on a CPU adapter (lavapipe, llvmpipe, WARP, SwiftShader) or where none opens.

use rayon::prelude::*;

use super::config::{Device, LossDevice};
use super::geo::{geo_loss, GeoParams, GeoScratch};
use super::geo_gpu::GpuGeoLoss;
use super::image_loss_cpu::CpuRgbLoss;
use super::image_loss_gpu::GpuRgbLoss;
use super::topo::PlaneGrad;
use super::trainer::Losses;
use super::{TrainConfig, TrainError};
use crate::gpu::{GpuContext, ReadBack};
use crate::model::geometry::Plane;
use crate::scene::Camera;
use crate::splat::{
    CameraGrad, CpuRasterizer, GaussianBuffers, GaussianGrads, HostGaussians, HostGrads,
    Rasterizer, RenderImages, RenderOptions, IMAGE_CHANNELS,
};

/// The wgpu path's state, kept between steps.
pub(super) struct GpuBackend {
    pub ctx: GpuContext,
    pub raster: Rasterizer,
    pub buffers: GaussianBuffers,
    pub grads: GaussianGrads,
    pub upstream: wgpu::Buffer,
    pub rgb_loss: GpuRgbLoss,
    pub geo_loss: GpuGeoLoss,
    /// L_geo's buffers where it runs on the CPU, and its image gradient there: L_geo writes
    /// every channel after RGB of each pixel, and the RGB stay zero (L_rgb writes them on the
    /// device), so it is kept, not made zeroed each step.
    pub geo_scratch: GeoScratch,
    pub geo_upstream: Vec<f32>,
    /// Where L_geo runs (`TrainConfig::geo_device` resolved against the adapter).
    pub geo_on_gpu: bool,
    /// The last forward's image, where the losses read it.
    pub image: Option<wgpu::Buffer>,
    /// Staging kept between steps for the gradients and (CPU L_geo) the image.
    pub grads_readback: ReadBack,
    pub image_readback: ReadBack,
}

/// The CPU path's state, kept between steps (no allocation per step once sizes settle).
pub(super) struct CpuBackend {
    /// The adapter that was offered, if any: only for its name and memory counters.
    pub ctx: Option<GpuContext>,
    pub raster: CpuRasterizer,
    pub upstream: Vec<f32>,
    /// Handed to the step by `backward` and given back by `recycle`; the densification
    /// statistics in it accumulate across steps.
    pub grads: HostGrads,
    pub rgb_loss: CpuRgbLoss,
    pub geo_scratch: GeoScratch,
}

pub(super) enum Backend {
    Gpu(Box<GpuBackend>),
    Cpu(Box<CpuBackend>),
}

/// What the pixel losses of one step read.
pub(super) struct LossInput<'a> {
    pub camera: &'a Camera,
    pub target: &'a [f32],
    pub labels: &'a [i32],
    pub planes: &'a [Plane],
    pub geo: Option<GeoParams>,
    /// Per-pixel L_rgb weights (`TrainConfig::rgb_plane_pixels_only`).
    pub weights: Option<&'a [f32]>,
    pub ssim_weight: f32,
}

/// Whether `ctx`'s adapter is a processor emulating a GPU.
pub fn is_cpu_adapter(ctx: &GpuContext) -> bool {
    ctx.adapter_info.device_type == wgpu::DeviceType::Cpu
}

impl Backend {
    pub fn new(
        ctx: Option<GpuContext>,
        config: &TrainConfig,
        host: &HostGaussians,
        max_pixels: u64,
    ) -> Result<Backend, TrainError> {
        let use_gpu = match (config.device, &ctx) {
            (Device::Cpu, _) => false,
            (Device::Gpu, Some(_)) => true,
            (Device::Gpu, None) => return Err(TrainError::NoGpu),
            (Device::Auto, Some(c)) => !is_cpu_adapter(c),
            (Device::Auto, None) => false,
        };
        let ctx = match (use_gpu, ctx) {
            (true, Some(ctx)) => ctx,
            (_, ctx) => {
                return Ok(Backend::Cpu(Box::new(CpuBackend {
                    ctx,
                    raster: CpuRasterizer::new(),
                    upstream: Vec::new(),
                    grads: HostGrads::default(),
                    rgb_loss: CpuRgbLoss::new(),
                    geo_scratch: GeoScratch::default(),
                })))
            }
        };
        let upstream = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("train upstream"),
            size: (4 * IMAGE_CHANNELS as u64 * max_pixels).max(16),
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let buffers = GaussianBuffers::upload(&ctx, host);
        let grads = GaussianGrads::new(&ctx, &buffers);
        Ok(Backend::Gpu(Box::new(GpuBackend {
            raster: Rasterizer::new(&ctx),
            rgb_loss: GpuRgbLoss::new(&ctx),
            geo_loss: GpuGeoLoss::new(&ctx),
            geo_scratch: GeoScratch::default(),
            geo_upstream: Vec::new(),
            geo_on_gpu: match config.geo_device {
                LossDevice::Gpu => true,
                LossDevice::Cpu => false,
                LossDevice::Auto => !is_cpu_adapter(&ctx),
            },
            ctx,
            buffers,
            grads,
            upstream,
            image: None,
            grads_readback: ReadBack::new("grads read-back"),
            image_readback: ReadBack::new("image read-back"),
        })))
    }

    /// "cpu" or "gpu", as `--device` spells them.
    pub fn kind(&self) -> &'static str {
        match self {
            Backend::Gpu(_) => "gpu",
            Backend::Cpu(_) => "cpu",
        }
    }

    /// The backend and what it runs on, for progress lines, the status bar and reports.
    pub fn describe(&self) -> String {
        match self {
            Backend::Gpu(g) => format!("gpu ({})", g.ctx.adapter_info.name),
            Backend::Cpu(_) => format!(
                "cpu ({} threads, native rasterizer)",
                rayon::current_num_threads()
            ),
        }
    }

    pub fn context(&self) -> Option<&GpuContext> {
        match self {
            Backend::Gpu(g) => Some(&g.ctx),
            Backend::Cpu(c) => c.ctx.as_ref(),
        }
    }

    /// Renders `host` from `camera`; returns the (tile, Gaussian) pairs.
    pub fn forward(
        &mut self,
        host: &HostGaussians,
        camera: &Camera,
        opts: &RenderOptions,
    ) -> Result<u32, TrainError> {
        match self {
            Backend::Gpu(g) => {
                let out = g.raster.forward(&g.buffers, camera, opts)?;
                g.image = Some(out.image);
                Ok(out.num_intersections)
            }
            Backend::Cpu(c) => Ok(c.raster.forward(host, camera, opts)?.num_intersections),
        }
    }

    /// Renders and reads the images back.
    pub fn render(
        &mut self,
        host: &HostGaussians,
        camera: &Camera,
        opts: &RenderOptions,
    ) -> Result<RenderImages, TrainError> {
        match self {
            Backend::Gpu(g) => {
                let out = g.raster.forward(&g.buffers, camera, opts)?;
                Ok(out.read(&g.ctx)?)
            }
            Backend::Cpu(c) => Ok(c.raster.forward(host, camera, opts)?.images()),
        }
    }

    /// Waits for queued device work (profiling); the CPU backend's work is done on return.
    pub fn wait(&self) -> Result<(), TrainError> {
        if let Backend::Gpu(g) = self {
            g.ctx.wait()?;
        }
        Ok(())
    }

    /// L_rgb and (when `input.geo`) L_geo of the last forward: values into `losses`, the
    /// image gradient into the upstream the backward reads, plane gradients added.
    pub fn pixel_losses(
        &mut self,
        input: &LossInput,
        losses: &mut Losses,
        plane_grads: &mut [PlaneGrad],
    ) -> Result<(), TrainError> {
        match self {
            Backend::Gpu(g) => g.pixel_losses(input, losses, plane_grads),
            Backend::Cpu(c) => {
                c.pixel_losses(input, losses, plane_grads);
                Ok(())
            }
        }
    }

    /// The gradients of the last forward's losses with respect to every Gaussian parameter;
    /// give them back with `recycle` once used.
    pub fn backward(&mut self, host: &HostGaussians) -> Result<HostGrads, TrainError> {
        match self {
            Backend::Gpu(g) => {
                g.raster.backward(&g.buffers, &g.upstream, &g.grads)?;
                Ok(g.grads.read_with(&g.ctx, &mut g.grads_readback)?)
            }
            Backend::Cpu(c) => {
                let mut grads = std::mem::take(&mut c.grads);
                c.raster.backward(host, &c.upstream, &mut grads)?;
                Ok(grads)
            }
        }
    }

    /// The last backward's gradient with respect to the camera's pose, for training's pose
    /// refinement: L_rgb's, and L_geo's through which splats cover a pixel and the normals
    /// they composite, without L_geo's depth residual (see `train::poses` for why); None on
    /// the GPU backend, whose kernels do not sum it.
    pub fn camera_grad(&self) -> Option<CameraGrad> {
        match self {
            Backend::Gpu(_) => None,
            Backend::Cpu(c) => {
                let mut g = c.raster.camera_grad();
                g -= c.raster.camera_grad_depth();
                Some(g)
            }
        }
    }

    /// Whether the next backwards sum the camera's gradient (the CPU backend's costs a pass).
    pub fn set_camera_grad(&mut self, on: bool) {
        if let Backend::Cpu(c) = self {
            c.raster.set_camera_grad(on);
        }
    }

    pub fn recycle(&mut self, grads: HostGrads) {
        if let Backend::Cpu(c) = self {
            c.grads = grads;
        }
    }

    /// After Adam: the GPU copy follows the host's values. `rebuilt`: the Gaussians were
    /// added or removed, so every per-Gaussian buffer restarts (densification statistics
    /// included).
    pub fn sync(&mut self, host: &HostGaussians, rebuilt: bool) {
        match self {
            Backend::Gpu(g) if rebuilt => {
                g.buffers = GaussianBuffers::upload(&g.ctx, host);
                g.grads = GaussianGrads::new(&g.ctx, &g.buffers);
            }
            Backend::Gpu(g) => g.write_params(host),
            Backend::Cpu(c) if rebuilt => {
                c.grads.densify_count.clear();
                c.grads.densify_grad_norm.clear();
            }
            Backend::Cpu(_) => {}
        }
    }
}

impl GpuBackend {
    fn write_params(&self, host: &HostGaussians) {
        let q = &self.ctx.queue;
        let b = &self.buffers;
        if host.is_empty() {
            return;
        }
        q.write_buffer(&b.means, 0, bytemuck::cast_slice(&host.means));
        q.write_buffer(&b.quats, 0, bytemuck::cast_slice(&host.quats));
        q.write_buffer(&b.log_scales, 0, bytemuck::cast_slice(&host.log_scales));
        q.write_buffer(
            &b.logit_opacities,
            0,
            bytemuck::cast_slice(&host.logit_opacities),
        );
        q.write_buffer(&b.sh, 0, bytemuck::cast_slice(&host.sh));
    }
}

impl CpuBackend {
    fn pixel_losses(
        &mut self,
        input: &LossInput,
        losses: &mut Losses,
        plane_grads: &mut [PlaneGrad],
    ) {
        let k = &input.camera.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let image = self.raster.image();
        // Every channel is written below (L_geo or a clear the channels after RGB, L_rgb the
        // RGB): no fill of the whole buffer first.
        self.upstream.resize(image.len(), 0.0);
        if let Some(params) = &input.geo {
            let g = geo_loss(
                &mut self.geo_scratch,
                input.camera,
                input.labels,
                input.planes,
                image,
                params,
                1.0,
                &mut self.upstream,
                plane_grads,
            );
            losses.geo = g.loss;
            losses.geo_depth_m = g.depth;
            losses.geo_normal = g.normal;
        } else {
            self.upstream
                .par_chunks_mut(1 << 16)
                .for_each(super::geo::clear_after_rgb);
        }
        let l = self.rgb_loss.run(
            image,
            input.target,
            w,
            h,
            input.ssim_weight,
            input.weights,
            &mut self.upstream,
        );
        losses.rgb = l.loss;
        losses.l1 = l.l1;
        losses.ssim = l.ssim;
    }
}
