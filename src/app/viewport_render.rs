//! The viewport's rasterizer (`ViewportRaster`: the wgpu one on a GPU; on a CPU adapter the
//! native CPU one, whose image is uploaded for the blit, since lavapipe draws a frame many
//! times slower: `topogs bench --speed` prints both) and the window's viewport render thread:
//! it owns a rasterizer (time-sliced, so that the UI's frames and the trainer interleave with
//! it on the one queue) and turns the newest request
//! (Gaussians, camera, mode) into an image in a buffer of its own, which the paint callback
//! presents. Requests that arrive while it renders are collapsed to the newest: a dragging user
//! sees the latest camera, not a backlog. Each image is a fresh buffer, so an image being
//! presented is never overwritten (wgpu keeps a dropped buffer alive until the GPU is done).

use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex};

use super::splat_view::{RenderKey, SplatScene};
use crate::gpu::GpuContext;
use crate::scene::Camera;
use crate::splat::{
    CpuRasterizer, DepthMode, GaussianBuffers, Rasterizer, RenderOptions, RenderOutput,
};
use wgpu::util::DeviceExt;

/// What draws the viewport's splats.
pub(super) enum ViewportRaster {
    /// The wgpu rasterizer, with the Gaussians it last uploaded (generation, by plane).
    Gpu {
        raster: Box<Rasterizer>,
        uploaded: Box<Option<(u64, bool, GaussianBuffers)>>,
    },
    /// The CPU rasterizer on the host Gaussians; its image is uploaded for the blit.
    Cpu(Box<CpuRasterizer>),
}

impl ViewportRaster {
    /// The CPU rasterizer on a CPU adapter (unless `TOPOGS_VIEWPORT_RASTER=gpu`), else wgpu's,
    /// time-sliced when `sliced` (the render thread).
    pub fn for_adapter(ctx: &GpuContext, sliced: bool) -> Self {
        let forced_gpu = std::env::var("TOPOGS_VIEWPORT_RASTER").is_ok_and(|v| v == "gpu");
        if crate::train::is_cpu_adapter(ctx) && !forced_gpu {
            return ViewportRaster::Cpu(Box::default());
        }
        let mut raster = Rasterizer::new(ctx);
        if sliced {
            // The same chunk budget as the trainer thread.
            raster.set_time_slice(Some(super::training::DEFAULT_TIME_SLICE));
        }
        ViewportRaster::Gpu {
            raster: Box::new(raster),
            uploaded: Box::new(None),
        }
    }
}

pub(super) struct Request {
    pub key: RenderKey,
    pub scene: Arc<SplatScene>,
    pub camera: Camera,
    pub by_plane: bool,
}

pub(super) struct Done {
    pub key: RenderKey,
    /// The image ([H*W][8] f32, the rasterizer's layout) and its size, or why it failed.
    pub image: Result<(wgpu::Buffer, (u32, u32)), String>,
}

pub(super) struct RenderThread {
    requests: Sender<Request>,
    /// Behind a lock only because callback resources must be `Sync`; one thread takes.
    done: Mutex<Receiver<Done>>,
}

impl RenderThread {
    pub fn spawn(ctx: GpuContext, repaint: egui::Context) -> Self {
        let (requests, rx) = mpsc::channel::<Request>();
        let (tx, done) = mpsc::channel();
        std::thread::Builder::new()
            .name("viewport render".into())
            .spawn(move || {
                let mut raster = ViewportRaster::for_adapter(&ctx, true);
                // Ends when the app (the sender) is gone.
                while let Ok(mut r) = rx.recv() {
                    while let Ok(newer) = rx.try_recv() {
                        r = newer;
                    }
                    let image = render(&ctx, &mut raster, &r);
                    if tx.send(Done { key: r.key, image }).is_err() {
                        return;
                    }
                    repaint.request_repaint();
                }
            })
            .expect("spawning the viewport render thread");
        RenderThread {
            requests,
            done: Mutex::new(done),
        }
    }

    pub fn request(&self, r: Request) {
        // A thread that ended has left its error in the last Done.
        let _ = self.requests.send(r);
    }

    /// The newest finished image, if one arrived since the last call.
    pub fn take(&self) -> Option<Done> {
        let done = self.done.lock().ok()?;
        let mut last = None;
        while let Ok(d) = done.try_recv() {
            last = Some(d);
        }
        last
    }
}

/// Renders `scene` from `camera`, uploading the Gaussians (or their plane-coloured copy) first
/// when `uploaded` holds another generation or mode. Shared by the thread and the headless
/// in-frame path.
pub(super) fn upload_and_render(
    ctx: &GpuContext,
    raster: &mut ViewportRaster,
    scene: &SplatScene,
    camera: &Camera,
    by_plane: bool,
) -> Result<RenderOutput, String> {
    // Plane depth, as the trainer renders it: the depth mode then shows what L_geo sees.
    let opts = RenderOptions {
        depth: DepthMode::Plane,
        ..Default::default()
    };
    let host = if by_plane {
        &scene.by_plane
    } else {
        &scene.gaussians
    };
    let (raster, uploaded) = match raster {
        ViewportRaster::Gpu { raster, uploaded } => (raster, uploaded),
        ViewportRaster::Cpu(cpu) => {
            let out = cpu
                .forward(host, camera, &opts)
                .map_err(|e| e.to_string())?;
            let image = ctx
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("viewport image (CPU rasterizer)"),
                    contents: bytemuck::cast_slice(out.image),
                    usage: wgpu::BufferUsages::STORAGE
                        | wgpu::BufferUsages::COPY_SRC
                        | wgpu::BufferUsages::COPY_DST,
                });
            return Ok(RenderOutput {
                width: out.width,
                height: out.height,
                image,
                num_intersections: out.num_intersections,
            });
        }
    };
    let uploaded = &mut **uploaded;
    let fresh = uploaded
        .as_ref()
        .is_none_or(|(g, p, _)| *g != scene.generation || *p != by_plane);
    if fresh {
        *uploaded = Some((
            scene.generation,
            by_plane,
            GaussianBuffers::upload(ctx, host),
        ));
    }
    let buffers = &uploaded.as_ref().expect("uploaded above").2;
    raster
        .forward(buffers, camera, &opts)
        .map_err(|e| e.to_string())
}

fn render(
    ctx: &GpuContext,
    raster: &mut ViewportRaster,
    r: &Request,
) -> Result<(wgpu::Buffer, (u32, u32)), String> {
    let owned = matches!(raster, ViewportRaster::Cpu(_));
    let out = upload_and_render(ctx, raster, &r.scene, &r.camera, r.by_plane)?;
    if owned {
        // The CPU rasterizer's image was uploaded into a fresh buffer of its own: no copy.
        return Ok((out.image, (out.width, out.height)));
    }
    let image = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("viewport image"),
        size: out.image.size(),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    enc.copy_buffer_to_buffer(&out.image, 0, &image, 0, out.image.size());
    ctx.queue.submit([enc.finish()]);
    // Done means presentable: the UI's frame then never waits for this render.
    ctx.wait().map_err(|e| e.to_string())?;
    Ok((image, (out.width, out.height)))
}
