//! The viewport's rasterizer (`ViewportRaster`: the wgpu one on a GPU; on a CPU adapter the
//! native CPU one, since lavapipe draws a frame many times slower: `topogs bench --speed`
//! prints both) and the window's viewport render thread. It owns a rasterizer and turns the
//! newest request (Gaussians, camera, mode) into an image in a buffer of its own, which the
//! paint callback presents. Requests that arrive while it renders are collapsed to the newest:
//! a dragging user sees the latest camera, not a backlog. Each image is a fresh buffer, so an
//! image being presented is never overwritten (wgpu keeps a dropped buffer alive until the GPU
//! is done).
//!
//! On the CPU path the thread renders only the channel shown (`forward_display`), packed to
//! 8-bit RGBA here, at a resolution that keeps each render within a time budget
//! (`ResolutionBudget`, from the measured cost per pixel, which counts whatever else the
//! cores are doing, training included), on a rayon pool of its own so that its tasks do not
//! queue behind the trainer's. When no new request has come for `SETTLE`, it renders the
//! last one again at full resolution: the image sharpens where it stood, and the blit's
//! bilinear filter keeps the reduced images from looking blocky in between.

use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::splat_view::{RenderKey, RenderMode, SplatScene};
use crate::gpu::GpuContext;
use crate::scene::Camera;
use crate::splat::{
    CpuRasterizer, DepthMode, DisplayChannel, GaussianBuffers, Rasterizer, RenderOptions,
};
use wgpu::util::DeviceExt;

/// How long the camera and the Gaussians must stay as they are before a reduced image is
/// rendered again at full resolution.
const SETTLE: Duration = Duration::from_millis(250);

/// The default time a viewport render may take while the view moves or training runs: with
/// the blit and the UI's own frame it leaves a frame under 50 ms.
pub const DEFAULT_RENDER_BUDGET: Duration = Duration::from_millis(22);

/// The viewport's background, blended under what the splats leave uncovered.
const BACKGROUND: [f32; 3] = [0.07, 0.075, 0.09];

/// What draws the viewport's splats.
pub(super) enum ViewportRaster {
    /// The wgpu rasterizer, with the Gaussians it last uploaded (generation, by plane).
    Gpu {
        raster: Box<Rasterizer>,
        uploaded: Box<Option<(u64, bool, GaussianBuffers)>>,
    },
    /// The CPU rasterizer on the host Gaussians; its image is packed and uploaded for the blit.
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
    /// The camera at the full resolution of the viewport.
    pub camera: Camera,
    pub mode: RenderMode,
    pub depth_range: (f32, f32),
    /// Time a render may take before the resolution drops (CPU path).
    pub budget: Duration,
}

/// A finished image, in a buffer the blit reads.
pub(super) struct Image {
    pub buffer: wgpu::Buffer,
    pub size: (u32, u32),
    /// The size the splats were rendered at (below `size` when resampled up to it).
    pub rendered: (u32, u32),
    /// One packed RGBA8 word a pixel, already shaded for the mode (the CPU path), or the
    /// rasterizer's eight floats a pixel.
    pub packed: bool,
}

pub(super) struct Done {
    pub key: RenderKey,
    pub image: Result<Image, String>,
    /// Rendered below the requested resolution (a sharper one follows once the view settles).
    pub reduced: bool,
    /// How long the render took.
    pub took: Duration,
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
            .spawn(move || serve(ctx, rx, tx, repaint))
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

fn serve(ctx: GpuContext, rx: Receiver<Request>, tx: Sender<Done>, repaint: egui::Context) {
    let mut raster = ViewportRaster::for_adapter(&ctx, true);
    // Its own workers: on the global pool a render's tasks would wait behind the trainer's.
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("viewport {i}"))
        .build()
        .ok();
    let mut budget = ResolutionBudget::default();
    // The last request, when its image was reduced: it is refined once the view settles.
    let mut unrefined: Option<Request> = None;
    loop {
        let (mut r, refine) = match unrefined.take() {
            Some(last) => match rx.recv_timeout(SETTLE) {
                Ok(r) => (r, false),
                Err(RecvTimeoutError::Timeout) => (last, true),
                Err(RecvTimeoutError::Disconnected) => return,
            },
            // Ends when the app (the sender) is gone.
            None => match rx.recv() {
                Ok(r) => (r, false),
                Err(_) => return,
            },
        };
        while let Ok(newer) = rx.try_recv() {
            r = newer;
        }
        let full = (r.camera.intrinsics.width, r.camera.intrinsics.height);
        let scale = if refine || matches!(raster, ViewportRaster::Gpu { .. }) {
            1.0
        } else {
            budget.scale(full, r.budget)
        };
        let camera = scaled_camera(&r.camera, scale);
        let started = Instant::now();
        let image = match &pool {
            Some(p) => p.install(|| render(&ctx, &mut raster, &r, &camera)),
            None => render(&ctx, &mut raster, &r, &camera),
        };
        let took = started.elapsed();
        let size = (camera.intrinsics.width, camera.intrinsics.height);
        budget.record(size, took);
        let reduced = size != full;
        let key = r.key;
        if reduced && image.is_ok() {
            unrefined = Some(r);
        }
        let done = Done {
            key,
            image,
            reduced,
            took,
        };
        if tx.send(done).is_err() {
            return;
        }
        repaint.request_repaint();
    }
}

/// The resolution of the next render on the CPU path: the linear scale at which the
/// measured cost per pixel (an average over the last renders) meets the budget, in steps
/// of 1/16.
#[derive(Clone, Debug)]
pub(super) struct ResolutionBudget {
    /// Seconds per pixel, smoothed; None before the first render.
    per_pixel: Option<f64>,
    scale: f32,
}

impl Default for ResolutionBudget {
    fn default() -> Self {
        ResolutionBudget {
            per_pixel: None,
            scale: 0.5,
        }
    }
}

impl ResolutionBudget {
    /// The smallest linear scale, a sixteenth of the pixels.
    pub const MIN_SCALE: f32 = 0.25;
    const STEP: f32 = 1.0 / 16.0;

    pub fn record(&mut self, size: (u32, u32), took: Duration) {
        let pixels = (size.0 as f64 * size.1 as f64).max(1.0);
        let cost = took.as_secs_f64() / pixels;
        self.per_pixel = Some(match self.per_pixel {
            Some(c) => 0.7 * c + 0.3 * cost,
            None => cost,
        });
    }

    /// The scale for a render of `full` pixels within `budget`.
    pub fn scale(&mut self, full: (u32, u32), budget: Duration) -> f32 {
        let Some(cost) = self.per_pixel else {
            return self.scale;
        };
        let pixels = full.0 as f64 * full.1 as f64;
        let fits = (budget.as_secs_f64() / (cost * pixels).max(1e-12)).sqrt() as f32;
        let step = if fits >= 1.0 {
            1.0
        } else {
            ((fits / Self::STEP).floor() * Self::STEP).max(Self::MIN_SCALE)
        };
        // Down at once when over budget; up only past two steps of margin, so that the
        // image does not change sharpness every frame.
        if step < self.scale || step >= self.scale + 2.0 * Self::STEP || step == 1.0 {
            self.scale = step;
        }
        self.scale
    }
}

/// `camera` with its image `scale` times as wide and high (at least 16 pixels each way).
pub(super) fn scaled_camera(camera: &Camera, scale: f32) -> Camera {
    if scale >= 1.0 {
        return *camera;
    }
    let k = camera.intrinsics;
    let w = ((k.width as f32 * scale).round() as u32).clamp(16, k.width);
    let h = ((k.height as f32 * scale).round() as u32).clamp(16, k.height);
    let (sx, sy) = (w as f64 / k.width as f64, h as f64 / k.height as f64);
    let mut c = *camera;
    c.intrinsics = crate::scene::Intrinsics {
        width: w,
        height: h,
        fx: k.fx * sx,
        fy: k.fy * sy,
        cx: k.cx * sx,
        cy: k.cy * sy,
    };
    c
}

/// The WGSL blit's shading of one display pixel, here for the CPU path: 8-bit RGBA (red in
/// the low byte, as `unpack4x8unorm` reads it), the background blended under alpha.
pub(super) fn pack_pixel(px: [f32; 4], mode: RenderMode, depth_range: (f32, f32)) -> u32 {
    let a = px[3].clamp(0.0, 1.0);
    let c = match mode {
        RenderMode::Colour | RenderMode::PlaneId => [px[0], px[1], px[2]],
        RenderMode::Depth => {
            let (near, far) = depth_range;
            let t = ((px[0] - near) / (far - near).max(1e-6)).clamp(0.0, 1.0);
            turbo(1.0 - t).map(|v| v * a)
        }
        RenderMode::Normal => {
            let n = [px[0], px[1], px[2]].map(|v| v / a.max(1e-6));
            n.map(|v| (v * 0.5 + 0.5) * a)
        }
    };
    let byte = |i: usize| {
        let v = c[i].clamp(0.0, 1.0) + BACKGROUND[i] * (1.0 - a);
        (v.clamp(0.0, 1.0) * 255.0).round() as u32
    };
    byte(0) | (byte(1) << 8) | (byte(2) << 16) | (255 << 24)
}

/// A compact approximation of the turbo colormap (the blit shader's `turbo`).
fn turbo(t: f32) -> [f32; 3] {
    let r = 0.1357 + t * (4.5974 - t * (42.3277 - t * (130.5887 - t * (150.5666 - t * 58.1375))));
    let g = 0.0914 + t * (2.1856 + t * (4.8052 - t * (14.0195 - t * (4.2109 + t * 2.7747))));
    let b = 0.1067 + t * (12.5925 - t * (60.1097 - t * (109.0745 - t * (88.5066 - t * 26.8183))));
    [r, g, b].map(|v| v.clamp(0.0, 1.0))
}

/// Renders `scene` from `camera` (the request's, possibly scaled), uploading the Gaussians
/// (or their plane-coloured copy) first when the GPU path holds another generation or mode.
/// Shared by the thread and the headless in-frame path.
pub(super) fn upload_and_render(
    ctx: &GpuContext,
    raster: &mut ViewportRaster,
    scene: &SplatScene,
    camera: &Camera,
    mode: RenderMode,
    depth_range: (f32, f32),
    upscale_to: Option<(u32, u32)>,
) -> Result<Image, String> {
    // Plane depth, as the trainer renders it: the depth mode then shows what L_geo sees.
    let opts = RenderOptions {
        depth: DepthMode::Plane,
        ..Default::default()
    };
    let by_plane = mode == RenderMode::PlaneId;
    let host = if by_plane {
        &scene.by_plane
    } else {
        &scene.gaussians
    };
    let (raster, uploaded) = match raster {
        ViewportRaster::Gpu { raster, uploaded } => (raster, uploaded),
        ViewportRaster::Cpu(cpu) => {
            let channel = match mode {
                RenderMode::Colour | RenderMode::PlaneId => DisplayChannel::Colour,
                RenderMode::Depth => DisplayChannel::Depth,
                RenderMode::Normal => DisplayChannel::Normal,
            };
            let image = cpu
                .forward_display(host, camera, &opts, channel)
                .map_err(|e| e.to_string())?;
            let mut packed: Vec<u32> = image
                .iter()
                .map(|&px| pack_pixel(px, mode, depth_range))
                .collect();
            let rendered = (camera.intrinsics.width, camera.intrinsics.height);
            let mut size = rendered;
            if let Some(to) = upscale_to.filter(|&to| to != size) {
                packed = upsample(&packed, size, to);
                size = to;
            }
            let buffer = ctx
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("viewport image (CPU rasterizer)"),
                    contents: bytemuck::cast_slice(&packed),
                    usage: wgpu::BufferUsages::STORAGE,
                });
            return Ok(Image {
                buffer,
                size,
                rendered,
                packed: true,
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
    let out = raster
        .forward(buffers, camera, &opts)
        .map_err(|e| e.to_string())?;
    Ok(Image {
        buffer: out.image,
        size: (out.width, out.height),
        rendered: (out.width, out.height),
        packed: false,
    })
}

/// Bilinear resampling of a packed RGBA8 image of `from` pixels to `to`, pixel centres at
/// +0.5, rows in parallel: a few milliseconds here where the blit's four loads a pixel cost
/// a CPU adapter several times that.
fn upsample(src: &[u32], from: (u32, u32), to: (u32, u32)) -> Vec<u32> {
    use rayon::prelude::*;
    let (sw, sh) = (from.0 as usize, from.1 as usize);
    let (tw, th) = (to.0 as usize, to.1 as usize);
    let mut out = vec![0u32; tw * th];
    let axis = |t: usize, target: usize, source: usize| {
        let p = ((t as f32 + 0.5) * source as f32 / target as f32 - 0.5)
            .clamp(0.0, (source - 1) as f32);
        let i = p as usize;
        (i, (i + 1).min(source - 1), p - i as f32)
    };
    let columns: Vec<(usize, usize, f32)> = (0..tw).map(|x| axis(x, tw, sw)).collect();
    out.par_chunks_mut(tw).enumerate().for_each(|(y, row)| {
        let (y0, y1, fy) = axis(y, th, sh);
        let (r0, r1) = (&src[y0 * sw..(y0 + 1) * sw], &src[y1 * sw..(y1 + 1) * sw]);
        for (o, &(x0, x1, fx)) in row.iter_mut().zip(&columns) {
            let mut v = 0u32;
            for shift in [0, 8, 16] {
                let c = |p: u32| ((p >> shift) & 0xff) as f32;
                let top = c(r0[x0]) + (c(r0[x1]) - c(r0[x0])) * fx;
                let bottom = c(r1[x0]) + (c(r1[x1]) - c(r1[x0])) * fx;
                v |= ((top + (bottom - top) * fy).round() as u32) << shift;
            }
            *o = v | (255 << 24);
        }
    });
    out
}

fn render(
    ctx: &GpuContext,
    raster: &mut ViewportRaster,
    r: &Request,
    camera: &Camera,
) -> Result<Image, String> {
    let full = (r.camera.intrinsics.width, r.camera.intrinsics.height);
    let out = upload_and_render(
        ctx,
        raster,
        &r.scene,
        camera,
        r.mode,
        r.depth_range,
        Some(full),
    )?;
    if out.packed {
        // The CPU path's image was uploaded into a fresh buffer of its own: no copy.
        return Ok(out);
    }
    let image = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("viewport image"),
        size: out.buffer.size(),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    enc.copy_buffer_to_buffer(&out.buffer, 0, &image, 0, out.buffer.size());
    ctx.queue.submit([enc.finish()]);
    // Done means presentable: the UI's frame then never waits for this render.
    ctx.wait().map_err(|e| e.to_string())?;
    Ok(Image {
        buffer: image,
        ..out
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_budget_lowers_the_resolution_of_costly_renders_and_raises_it_again() {
        let mut b = ResolutionBudget::default();
        let full = (1000, 750);
        // 100 ms for the whole image: a 25 ms budget fits half the width.
        b.record(full, Duration::from_millis(100));
        let s = b.scale(full, Duration::from_millis(25));
        assert!((0.4..=0.5).contains(&s), "{s}");
        // Much cheaper renders bring it back to full resolution.
        for _ in 0..20 {
            b.record(full, Duration::from_millis(5));
        }
        assert_eq!(b.scale(full, Duration::from_millis(25)), 1.0);
        // Ruinous ones stop at the smallest scale.
        for _ in 0..20 {
            b.record(full, Duration::from_secs(2));
        }
        assert_eq!(
            b.scale(full, Duration::from_millis(25)),
            ResolutionBudget::MIN_SCALE
        );
    }

    #[test]
    fn a_scaled_camera_sees_the_same_picture_with_fewer_pixels() {
        let k = crate::scene::Intrinsics::from_fov(800, 600, 60.0);
        let c = Camera::look_at(
            k,
            glam::DVec3::new(0.0, -3.0, 1.0),
            glam::DVec3::ZERO,
            glam::DVec3::Z,
        );
        let s = scaled_camera(&c, 0.5);
        assert_eq!((s.intrinsics.width, s.intrinsics.height), (400, 300));
        let p = glam::DVec3::new(0.3, 0.2, 0.1);
        let (a, _) = c.project(p).unwrap();
        let (b, _) = s.project(p).unwrap();
        assert!((a * 0.5 - b).length() < 1e-9, "{a} {b}");
    }

    #[test]
    fn upsampling_keeps_flat_areas_and_blends_across_edges() {
        // 2x1: black | white, to 4x2.
        let src = [0xff00_0000, 0xffff_ffff];
        let out = upsample(&src, (2, 1), (4, 2));
        assert_eq!(out.len(), 8);
        assert_eq!(out[0], 0xff00_0000);
        assert_eq!(out[3], 0xffff_ffff);
        let mid = out[1] & 0xff;
        assert!((40..=90).contains(&mid), "{mid}");
        assert_eq!(out[0..4], out[4..8]);
    }

    #[test]
    fn packing_blends_the_background_under_what_is_uncovered() {
        let none = pack_pixel([0.0; 4], RenderMode::Colour, (0.2, 5.0));
        assert_eq!(none & 0xff, (0.07f32 * 255.0).round() as u32);
        let white = pack_pixel([1.0, 1.0, 1.0, 1.0], RenderMode::Colour, (0.2, 5.0));
        assert_eq!(white, 0xffff_ffff);
        // Normal mode divides by alpha: half coverage of +x reads as +x at half strength.
        let n = pack_pixel([0.5, 0.0, 0.0, 0.5], RenderMode::Normal, (0.2, 5.0));
        let r = (n & 0xff) as f32 / 255.0;
        assert!((r - (0.5 + 0.07 * 0.5)).abs() < 0.01, "{r}");
    }
}
