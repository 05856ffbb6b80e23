//! The rasterizer's host side: the order of the stages (projection, depth sort, tile counts,
//! emission, tile sort, tile ranges, compositing; backward compositing and backward
//! projection) and buffer sizing. The per-stage timestamps are `timing.rs`'s.

use super::bindings as b;
use super::kernels::{
    bind, dispatch_groups, dispatch_threads, FrameUniform, ParamArena, Pipelines,
};
use super::slicing::{Slicing, TilePass};
use super::sort::{bits_for, radix_sort, scan, PingPong, SortScratch};
use super::timing::{Timed, Timer};
use super::{
    DepthMode, GaussianBuffers, GaussianGrads, NormalMode, RasterError, RenderOptions,
    IMAGE_CHANNELS,
};
use crate::gpu::{read_buffer, GpuContext, GrowBuffer, ReadBack, GRAD2D_STRIDE, TILE_SIZE};
use crate::scene::Camera;

/// A forward pass's result. `image` is the rasterizer's own buffer ([H*W][8] f32, see
/// [`IMAGE_CHANNELS`]), valid until the next `forward`.
#[derive(Clone, Debug)]
pub struct RenderOutput {
    pub width: u32,
    pub height: u32,
    pub image: wgpu::Buffer,
    /// (tile, Gaussian) pairs this view produced.
    pub num_intersections: u32,
}

/// A forward pass's images on the CPU, row-major, HxWxC.
#[derive(Clone, Debug, Default)]
pub struct RenderImages {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<f32>,
    pub depth: Vec<f32>,
    pub normal: Vec<f32>,
    pub alpha: Vec<f32>,
}

impl RenderOutput {
    pub fn read(&self, ctx: &GpuContext) -> Result<RenderImages, RasterError> {
        let p = (self.width * self.height) as usize;
        let raw: Vec<f32> = bytemuck::pod_collect_to_vec(&read_buffer(
            ctx,
            &self.image,
            0,
            (4 * IMAGE_CHANNELS * p) as u64,
        )?);
        Ok(RenderImages::from_interleaved(
            self.width,
            self.height,
            &raw,
        ))
    }
}

impl RenderImages {
    /// Splits a [H*W][8] image (the layout both rasterizers write) into its channels.
    pub fn from_interleaved(width: u32, height: u32, raw: &[f32]) -> RenderImages {
        let p = (width * height) as usize;
        let mut out = RenderImages {
            width,
            height,
            rgb: Vec::with_capacity(3 * p),
            depth: Vec::with_capacity(p),
            normal: Vec::with_capacity(3 * p),
            alpha: Vec::with_capacity(p),
        };
        for px in raw.chunks_exact(IMAGE_CHANNELS).take(p) {
            out.rgb.extend_from_slice(&px[0..3]);
            out.depth.push(px[3]);
            out.normal.extend_from_slice(&px[4..7]);
            out.alpha.push(px[7]);
        }
        out
    }
}

struct Frame {
    uniform: FrameUniform,
    isect_in_b: bool,
}

/// See the module documentation of [`crate::splat`] for how to drive it.
pub struct Rasterizer {
    pub(super) ctx: GpuContext,
    p: Pipelines,
    pub(super) arena: ParamArena,
    scratch: SortScratch,
    pub(super) projected: GrowBuffer,
    tiles_hit: GrowBuffer,
    /// (depth, Gaussian id) of the depth sort.
    depth: PingPong,
    hits_in_depth_order: GrowBuffer,
    /// (tile, Gaussian id) of the tile sort.
    pub(super) isect: PingPong,
    pub(super) tile_ranges: GrowBuffer,
    pub(super) image: GrowBuffer,
    pub(super) raster_state: GrowBuffer,
    grad2d: GrowBuffer,
    count_readback: ReadBack,
    frame: Option<Frame>,
    pub(super) timer: Option<Timer>,
    pub(super) slicing: Option<Slicing>,
}

impl Rasterizer {
    pub fn new(ctx: &GpuContext) -> Self {
        let d = &ctx.device;
        Rasterizer {
            ctx: ctx.clone(),
            p: Pipelines::new(ctx),
            arena: ParamArena::new(ctx),
            scratch: SortScratch::new(d),
            projected: GrowBuffer::storage(d, "projected"),
            tiles_hit: GrowBuffer::storage(d, "tiles_hit"),
            depth: PingPong::new(d, "depth sort a", "depth sort b"),
            hits_in_depth_order: GrowBuffer::storage(d, "hits_in_depth_order"),
            isect: PingPong::new(d, "tile sort a", "tile sort b"),
            tile_ranges: GrowBuffer::storage(d, "tile_ranges"),
            image: GrowBuffer::storage(d, "image"),
            raster_state: GrowBuffer::storage(d, "raster_state"),
            grad2d: GrowBuffer::storage(d, "grad2d"),
            count_readback: ReadBack::new("intersection count"),
            frame: None,
            timer: None,
            slicing: None,
        }
    }

    /// Renders `gaussians` from `camera`. Blocks once, for the intersection count.
    pub fn forward(
        &mut self,
        gaussians: &GaussianBuffers,
        camera: &Camera,
        opts: &RenderOptions,
    ) -> Result<RenderOutput, RasterError> {
        let mut uniform = frame_uniform(gaussians, camera, opts)?;
        self.ensure_view_buffers(&uniform);
        let (num_isect, depth_in_b) = self.project_and_count(gaussians, &uniform)?;
        uniform.num_isect = num_isect;
        let (enc, isect_in_b) = self.emit_and_sort_tiles(&uniform, depth_in_b);
        self.rasterize(enc, &uniform, isect_in_b)?;
        self.frame = Some(Frame {
            uniform,
            isect_in_b,
        });
        Ok(RenderOutput {
            width: uniform.width,
            height: uniform.height,
            image: self.image.buffer.clone(),
            num_intersections: num_isect,
        })
    }

    /// Sizes what a view needs before its intersections are counted: everything but the
    /// intersection lists, which `emit_and_sort_tiles` sizes from the count.
    fn ensure_view_buffers(&mut self, u: &FrameUniform) {
        let d = &self.ctx.device;
        let n = u.num_gaussians;
        let n64 = n as u64;
        let num_tiles = u.tiles_x * u.tiles_y;
        let pixels = (u.width * u.height) as u64;
        self.projected.ensure(d, 64 * n64);
        self.tiles_hit.ensure(d, 4 * (n64 + 1));
        self.hits_in_depth_order.ensure(d, 4 * (n64 + 1));
        self.depth.ensure(d, 4 * n64);
        self.tile_ranges.ensure(d, 8 * num_tiles as u64);
        self.image.ensure(d, 4 * IMAGE_CHANNELS as u64 * pixels);
        self.raster_state.ensure(d, 8 * pixels);
        self.scratch.reserve(d, n + 1);
    }

    /// Part 1 of a forward: projects, sorts by depth, counts each Gaussian's tiles in depth
    /// order and scans the counts, then blocks for their total, which sizes part 2. Returns
    /// the total and whether the depth order ended in the sort's `b` buffers.
    fn project_and_count(
        &mut self,
        gaussians: &GaussianBuffers,
        uniform: &FrameUniform,
    ) -> Result<(u32, bool), RasterError> {
        let n = uniform.num_gaussians;
        self.arena.reset();
        let fslot = self.arena.push(uniform);
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("forward 1"),
            });
        self.record_projection(&mut enc, gaussians, fslot, n);
        let depth_in_b = self.record_depth_sort_and_count(&mut enc, fslot, n);
        let ctx = &self.ctx;
        self.arena.flush(&ctx.queue);
        ctx.queue.submit([enc.finish()]);
        let total =
            self.count_readback
                .read(ctx, &self.hits_in_depth_order.buffer, 4 * n as u64, 4)?;
        let m = u32::from_le_bytes([total[0], total[1], total[2], total[3]]);
        Ok((m, depth_in_b))
    }

    fn record_projection(
        &self,
        enc: &mut wgpu::CommandEncoder,
        gaussians: &GaussianBuffers,
        fslot: (u64, u64),
        n: u32,
    ) {
        let mut pass = self.pass(enc, Timed::Project);
        let bg = bind(
            &self.ctx,
            &self.p.project,
            &self.arena,
            (b::project::FRAME, fslot),
            &[
                (b::project::MEANS, &gaussians.means),
                (b::project::QUATS, &gaussians.quats),
                (b::project::LOG_SCALES, &gaussians.log_scales),
                (b::project::LOGIT_OPACITIES, &gaussians.logit_opacities),
                (b::project::SH, &gaussians.sh),
                (b::project::FEATURE_NORMALS, &gaussians.feature_normals),
                (b::project::PROJECTED, &self.projected.buffer),
                (b::project::TILES_HIT, &self.tiles_hit.buffer),
            ],
        );
        dispatch_threads(&mut pass, &self.p.project, &bg, n + 1);
    }

    /// Depth keys, their sort, each Gaussian's tile count gathered in depth order, and the
    /// scan of those counts into emission offsets. Returns whether the order is in `b`.
    fn record_depth_sort_and_count(
        &mut self,
        enc: &mut wgpu::CommandEncoder,
        fslot: (u64, u64),
        n: u32,
    ) -> bool {
        let ctx = &self.ctx;
        let mut pass = self.pass(enc, Timed::DepthSort);
        let (keys, vals) = self.depth.unsorted();
        let bg = bind(
            ctx,
            &self.p.depth_keys,
            &self.arena,
            (b::prepare::FRAME, fslot),
            &[
                (b::prepare::PROJECTED, &self.projected.buffer),
                (b::prepare::TILES_HIT, &self.tiles_hit.buffer),
                (b::prepare::KEYS, keys),
                (b::prepare::VALS, vals),
            ],
        );
        dispatch_threads(&mut pass, &self.p.depth_keys, &bg, n);
        let depth_in_b = radix_sort(
            ctx,
            &mut pass,
            &self.p,
            &mut self.arena,
            &self.scratch,
            &self.depth,
            n,
            32,
        );
        let (_, sorted_ids) = self.depth.sorted(depth_in_b);
        let bg = bind(
            ctx,
            &self.p.gather_counts,
            &self.arena,
            (b::emit::FRAME, fslot),
            &[
                (b::emit::TILES_HIT, &self.tiles_hit.buffer),
                (b::emit::GLOBAL_FROM_DEPTH_RANK, sorted_ids),
                (
                    b::emit::HITS_IN_DEPTH_ORDER,
                    &self.hits_in_depth_order.buffer,
                ),
            ],
        );
        dispatch_threads(&mut pass, &self.p.gather_counts, &bg, n + 1);
        scan(
            ctx,
            &mut pass,
            &self.p,
            &mut self.arena,
            &self.scratch,
            &self.hits_in_depth_order.buffer,
            n + 1,
        );
        depth_in_b
    }

    /// Part 2 up to compositing: emits the (tile, Gaussian) pairs in depth order, sorts them
    /// by tile (stably, so that each tile's stay in depth order) and finds each tile's range.
    /// Returns the encoder, which the composite joins so that part 2 is one submission, and
    /// whether the pairs ended in the sort's `b` buffers.
    fn emit_and_sort_tiles(
        &mut self,
        uniform: &FrameUniform,
        depth_in_b: bool,
    ) -> (wgpu::CommandEncoder, bool) {
        let (n, m) = (uniform.num_gaussians, uniform.num_isect);
        let d = &self.ctx.device;
        self.isect.ensure(d, 4 * m as u64);
        self.scratch.reserve(d, m);
        self.arena.reset();
        let fslot = self.arena.push(uniform);
        let mut enc = d.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("forward 2"),
        });
        enc.clear_buffer(&self.tile_ranges.buffer, 0, None);
        let ctx = &self.ctx;
        let isect_in_b;
        {
            let mut pass = self.pass(&mut enc, Timed::TileSort);
            let (_, sorted_ids) = self.depth.sorted(depth_in_b);
            let (tiles, ids) = self.isect.unsorted();
            let bg = bind(
                ctx,
                &self.p.emit,
                &self.arena,
                (b::emit::FRAME, fslot),
                &[
                    (b::emit::PROJECTED, &self.projected.buffer),
                    (b::emit::TILES_HIT, &self.tiles_hit.buffer),
                    (b::emit::GLOBAL_FROM_DEPTH_RANK, sorted_ids),
                    (
                        b::emit::HITS_IN_DEPTH_ORDER,
                        &self.hits_in_depth_order.buffer,
                    ),
                    (b::emit::ISECT_TILES, tiles),
                    (b::emit::ISECT_GAUSSIANS, ids),
                ],
            );
            dispatch_threads(&mut pass, &self.p.emit, &bg, n);
            isect_in_b = radix_sort(
                ctx,
                &mut pass,
                &self.p,
                &mut self.arena,
                &self.scratch,
                &self.isect,
                m,
                bits_for(uniform.tiles_x * uniform.tiles_y),
            );
            if m > 0 {
                let (tiles, _) = self.isect.sorted(isect_in_b);
                let bg = bind(
                    ctx,
                    &self.p.tile_ranges,
                    &self.arena,
                    (b::tile_ranges::FRAME, fslot),
                    &[
                        (b::tile_ranges::ISECT_TILES, tiles),
                        (b::tile_ranges::TILE_RANGES, &self.tile_ranges.buffer),
                    ],
                );
                dispatch_threads(&mut pass, &self.p.tile_ranges, &bg, m);
            }
        }
        (enc, isect_in_b)
    }

    /// Composites the view into the image (after part 2's sorting in `enc`) and submits.
    fn rasterize(
        &mut self,
        enc: wgpu::CommandEncoder,
        uniform: &FrameUniform,
        isect_in_b: bool,
    ) -> Result<(), RasterError> {
        let pipeline = self.p.rasterize.clone();
        let enc = self.tile_pass(enc, uniform, isect_in_b, TilePass::Forward, &pipeline, &[])?;
        self.arena.flush(&self.ctx.queue);
        self.ctx.queue.submit([enc.finish()]);
        Ok(())
    }

    /// Gradients of the loss whose image gradient is `upstream` ([H*W][8] f32, the layout of
    /// the forward image) with respect to every parameter, written into `grads`; the
    /// densification statistics in `grads` accumulate. Uses the last `forward`'s lists, so it
    /// must follow the forward of the same view and Gaussians. Does not block.
    pub fn backward(
        &mut self,
        gaussians: &GaussianBuffers,
        upstream: &wgpu::Buffer,
        grads: &GaussianGrads,
    ) -> Result<(), RasterError> {
        let frame = self.frame.as_ref().ok_or(RasterError::NoForward("view"))?;
        if frame.uniform.num_gaussians != gaussians.count
            || grads.layout.count != gaussians.count as usize
        {
            return Err(RasterError::NoForward("Gaussians"));
        }
        let pixels = (frame.uniform.width * frame.uniform.height) as u64;
        let need = 4 * IMAGE_CHANNELS as u64 * pixels;
        if upstream.size() < need {
            return Err(RasterError::Upstream {
                have: upstream.size(),
                need,
            });
        }
        let n = gaussians.count;
        let d = &self.ctx.device;
        self.grad2d.ensure(d, 4 * GRAD2D_STRIDE as u64 * n as u64);
        self.arena.reset();
        let fslot = self.arena.push(&frame.uniform);
        let mut enc = d.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("backward"),
        });
        enc.clear_buffer(&self.grad2d.buffer, 0, None);
        let uniform = frame.uniform;
        let grad2d = self.grad2d.buffer.clone();
        let pipeline = self.p.rasterize_backward.clone();
        let mut enc = self.tile_pass(
            enc,
            &uniform,
            frame.isect_in_b,
            TilePass::Backward,
            &pipeline,
            &[
                (b::rasterize_backward::UPSTREAM, upstream),
                (b::rasterize_backward::GRAD_ATOMIC, &grad2d),
            ],
        )?;
        let ctx = &self.ctx;
        {
            let mut pass = self.pass(&mut enc, Timed::ProjectBackward);
            let bg = bind(
                ctx,
                &self.p.project_backward,
                &self.arena,
                (b::project_backward::FRAME, fslot),
                &[
                    (b::project_backward::MEANS, &gaussians.means),
                    (b::project_backward::QUATS, &gaussians.quats),
                    (b::project_backward::LOG_SCALES, &gaussians.log_scales),
                    (b::project_backward::SH, &gaussians.sh),
                    (b::project_backward::PROJECTED, &self.projected.buffer),
                    (b::project_backward::GRAD2D, &self.grad2d.buffer),
                    (b::project_backward::GRADS, &grads.buffer),
                    (b::project_backward::DENSIFY, &grads.densify),
                ],
            );
            dispatch_groups(
                &mut pass,
                &self.p.project_backward,
                &bg,
                n.div_ceil(crate::gpu::WORKGROUP_SIZE),
            );
        }
        self.arena.flush(&ctx.queue);
        ctx.queue.submit([enc.finish()]);
        Ok(())
    }

    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }
}

/// The frame uniform of a view (no intersections counted yet), or why its camera cannot be
/// rendered.
fn frame_uniform(
    gaussians: &GaussianBuffers,
    camera: &Camera,
    opts: &RenderOptions,
) -> Result<FrameUniform, RasterError> {
    check_camera(camera)?;
    let k = &camera.intrinsics;
    let view = camera.world_to_camera().as_mat4();
    let center = camera.center().as_vec3();
    Ok(FrameUniform {
        viewmat: view.to_cols_array_2d(),
        cam_pos: [center.x, center.y, center.z, 1.0],
        fx: k.fx as f32,
        fy: k.fy as f32,
        cx: k.cx as f32,
        cy: k.cy as f32,
        width: k.width,
        height: k.height,
        tiles_x: k.width.div_ceil(TILE_SIZE),
        tiles_y: k.height.div_ceil(TILE_SIZE),
        num_gaussians: gaussians.count,
        sh_degree: opts.sh_degree.min(gaussians.sh_degree),
        sh_coeffs: super::sh_coeffs(gaussians.sh_degree) as u32,
        normal_feature: (opts.normals == NormalMode::Feature) as u32,
        near: opts.near,
        far: opts.far,
        num_isect: 0,
        tile_row0: 0,
        plane_depth: (opts.depth == DepthMode::Plane) as u32,
        _pad0: 0,
        _pad1: 0,
        _pad2: 0,
    })
}

/// Why `camera` cannot be rendered, if it cannot (both rasterizers ask).
pub(super) fn check_camera(camera: &Camera) -> Result<(), RasterError> {
    let k = &camera.intrinsics;
    if k.width == 0
        || k.height == 0
        || !(k.fx > 0.0 && k.fy > 0.0)
        || !camera.rotation.is_finite()
        || !camera.translation.is_finite()
    {
        return Err(RasterError::Camera(format!(
            "{}x{} image, fx {}, fy {}, or a non-finite pose",
            k.width, k.height, k.fx, k.fy
        )));
    }
    Ok(())
}
