//! L_geo on the GPU (`shaders/geo_loss.wgsl`): the same loss, outlier rule and gradients as
//! the CPU reference `geo::geo_loss`, on the rasterizer's image buffer where it lies. The
//! per-plane median of the outlier rule is a three-level radix select over the residuals' bit
//! patterns, so no pixel data crosses to the CPU; what is read back is the planes' gradients
//! and five sums.

use glam::DVec3;

use super::geo::{GeoLoss, GeoParams};
use super::topo::PlaneGrad;
use crate::gpu::layout::{bindings, gpu_struct, Wgsl};
use crate::gpu::WORKGROUP_SIZE;
use crate::gpu::{
    bind_group, grid, Binding, GpuContext, GpuError, GrowBuffer, ReadBack, ShaderSource,
};
use crate::model::geometry::Plane;
use crate::scene::Camera;

const SOURCE: ShaderSource = ShaderSource {
    name: "geo_loss",
    source: include_str!("../../shaders/geo_loss.wgsl"),
    uses_float_add: true,
};

/// The lowest bit of each select level's digit (bits 30..7 of the residual).
const SHIFTS: [u32; 3] = [23, 15, 7];
const BINS: u64 = 256;
/// Uniform slots are this far apart (the WebGPU minimum offset alignment).
const SLOT: u64 = 256;
/// The sums after the planes' gradients: loss, |dD|, |dN|_1, outliers, pixels.
const SUMS: usize = 5;

gpu_struct! {
    struct Params {
        /// Camera-to-world rotation (columns, xyz) and the camera centre (the three w).
        rot0: [f32; 4],
        rot1: [f32; 4],
        rot2: [f32; 4],
        fx: f32,
        fy: f32,
        cx: f32,
        cy: f32,
        width: u32,
        height: u32,
        num_planes: u32,
        shift: u32,
        depth_weight: f32,
        normal_weight: f32,
        outlier_factor: f32,
        outlier_floor: f32,
        huber_depth: f32,
        huber_normal: f32,
        _pad0: u32,
        _pad1: u32,
    }
    mirrors Params in Wgsl::Stage(&SOURCE)
}

bindings! {
    /// `shaders/geo_loss.wgsl`.
    mod geo_loss {
        PARAMS: params = 0,
        IMAGE: image = 1,
        LABELS: labels = 2,
        PLANES: planes = 3,
        RESIDUAL: residual = 4,
        HIST: hist = 5,
        SEL: sel = 6,
        UPSTREAM: upstream = 7,
        /// The planes' gradients and the sums.
        OUT: grad_atomic = 8,
    }
}

/// Pipelines and scratch buffers, kept between steps (buffers grow, never shrink).
pub struct GpuGeoLoss {
    residuals: wgpu::ComputePipeline,
    select: wgpu::ComputePipeline,
    refine: wgpu::ComputePipeline,
    loss: wgpu::ComputePipeline,
    params: wgpu::Buffer,
    labels: GrowBuffer,
    planes: GrowBuffer,
    residual: GrowBuffer,
    hist: GrowBuffer,
    sel: GrowBuffer,
    out: GrowBuffer,
    readback: ReadBack,
    /// Plane count of the last `run`: what `finish` needs.
    last: Option<usize>,
}

impl GpuGeoLoss {
    pub fn new(ctx: &GpuContext) -> Self {
        let d = &ctx.device;
        GpuGeoLoss {
            residuals: SOURCE.pipeline(ctx, "residuals"),
            select: SOURCE.pipeline(ctx, "select_digit"),
            refine: SOURCE.pipeline(ctx, "refine"),
            loss: SOURCE.pipeline(ctx, "loss"),
            params: d.create_buffer(&wgpu::BufferDescriptor {
                label: Some("geo loss params"),
                size: SLOT * SHIFTS.len() as u64,
                usage: crate::gpu::params_usage(ctx.caps),
                mapped_at_creation: false,
            }),
            labels: GrowBuffer::storage(d, "geo loss labels"),
            planes: GrowBuffer::storage(d, "geo loss planes"),
            residual: GrowBuffer::storage(d, "geo loss residuals"),
            hist: GrowBuffer::storage(d, "geo loss histograms"),
            sel: GrowBuffer::storage(d, "geo loss medians"),
            readback: ReadBack::new("geo loss read-back"),
            out: GrowBuffer::storage(d, "geo loss plane gradients and sums"),
            last: None,
        }
    }

    /// Submits L_geo of view `cam` with `plane_of_pixel` (-1: no plane) against `planes`, on
    /// `image` (the rasterizer's [H*W][8] output), and writes dL/d(image) into `upstream`
    /// (same layout): every channel but RGB, which it zeroes for L_rgb to fill. The value and
    /// the planes' gradients come from [`Self::finish`].
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &mut self,
        ctx: &GpuContext,
        cam: &Camera,
        plane_of_pixel: &[i32],
        planes: &[Plane],
        params: &GeoParams,
        image: &wgpu::Buffer,
        upstream: &wgpu::Buffer,
    ) {
        let (w, h) = (cam.intrinsics.width, cam.intrinsics.height);
        let n = (w * h) as usize;
        assert_eq!(plane_of_pixel.len(), n, "labels are not {w}x{h}");
        let d = &ctx.device;
        let np = planes.len().max(1) as u64;
        self.labels.ensure(d, 4 * n as u64);
        self.planes.ensure(d, 16 * np);
        self.residual.ensure(d, 4 * n as u64);
        self.hist.ensure(d, 4 * BINS * np);
        self.sel.ensure(d, 16 * np);
        let out_len = 4 * planes.len() + SUMS;
        self.out.ensure(d, 4 * out_len as u64);

        let c = cam.center();
        let rt = cam.rotation.transpose();
        let col = |k: usize| {
            let v = rt.col(k);
            [v.x as f32, v.y as f32, v.z as f32, c[k] as f32]
        };
        let k = &cam.intrinsics;
        let mut slots = vec![0u8; (SLOT as usize) * SHIFTS.len()];
        for (i, &shift) in SHIFTS.iter().enumerate() {
            let p = Params {
                rot0: col(0),
                rot1: col(1),
                rot2: col(2),
                fx: k.fx as f32,
                fy: k.fy as f32,
                cx: k.cx as f32,
                cy: k.cy as f32,
                width: w,
                height: h,
                num_planes: planes.len() as u32,
                shift,
                depth_weight: params.depth_weight,
                normal_weight: params.normal_weight,
                outlier_factor: params.outlier_factor as f32,
                outlier_floor: params.outlier_floor as f32,
                huber_depth: params.huber_depth as f32,
                huber_normal: params.huber_normal as f32,
                _pad0: 0,
                _pad1: 0,
            };
            let at = i * SLOT as usize;
            slots[at..at + std::mem::size_of::<Params>()].copy_from_slice(bytemuck::bytes_of(&p));
        }
        // The camera centre's signed distance is taken in f64 here, so the shader never
        // subtracts large world coordinates in f32.
        let plane_data: Vec<[f32; 4]> = planes
            .iter()
            .map(|p| {
                let s = p.normal.dot(c) + p.d;
                [
                    p.normal.x as f32,
                    p.normal.y as f32,
                    p.normal.z as f32,
                    s as f32,
                ]
            })
            .collect();
        let q = &ctx.queue;
        q.write_buffer(&self.params, 0, &slots);
        q.write_buffer(&self.labels.buffer, 0, bytemuck::cast_slice(plane_of_pixel));
        if !plane_data.is_empty() {
            q.write_buffer(&self.planes.buffer, 0, bytemuck::cast_slice(&plane_data));
        }

        let mut enc = d.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("geo loss"),
        });
        enc.clear_buffer(&self.hist.buffer, 0, Some(4 * BINS * np));
        enc.clear_buffer(
            &self.out.buffer,
            0,
            Some((4 * out_len as u64).next_multiple_of(4)),
        );
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("geo loss"),
                timestamp_writes: None,
            });
            let uniform = |level: usize| {
                wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &self.params,
                    offset: level as u64 * SLOT,
                    size: wgpu::BufferSize::new(std::mem::size_of::<Params>() as u64),
                })
            };
            let pixels = grid((n as u32).div_ceil(WORKGROUP_SIZE));
            let per_plane = grid((planes.len() as u32).div_ceil(WORKGROUP_SIZE));
            let mut run = |pipeline: &wgpu::ComputePipeline,
                           entries: &[(Binding, wgpu::BindingResource)],
                           groups: (u32, u32)| {
                let bg = bind_group(ctx, "geo loss", pipeline, entries);
                pass.set_pipeline(pipeline);
                pass.set_bind_group(0, &bg, &[]);
                pass.dispatch_workgroups(groups.0, groups.1, 1);
            };
            let labels = || self.labels.buffer.as_entire_binding();
            let hist = || self.hist.buffer.as_entire_binding();
            let sel = || self.sel.buffer.as_entire_binding();
            let residual = || self.residual.buffer.as_entire_binding();
            use geo_loss as b;
            run(
                &self.residuals,
                &[
                    (b::PARAMS, uniform(0)),
                    (b::IMAGE, image.as_entire_binding()),
                    (b::LABELS, labels()),
                    (b::PLANES, self.planes.buffer.as_entire_binding()),
                    (b::RESIDUAL, residual()),
                    (b::HIST, hist()),
                ],
                pixels,
            );
            for level in 0..SHIFTS.len() {
                if level > 0 {
                    run(
                        &self.refine,
                        &[
                            (b::PARAMS, uniform(level)),
                            (b::LABELS, labels()),
                            (b::RESIDUAL, residual()),
                            (b::HIST, hist()),
                            (b::SEL, sel()),
                        ],
                        pixels,
                    );
                }
                run(
                    &self.select,
                    &[
                        (b::PARAMS, uniform(level)),
                        (b::HIST, hist()),
                        (b::SEL, sel()),
                    ],
                    per_plane,
                );
            }
            run(
                &self.loss,
                &[
                    (b::PARAMS, uniform(0)),
                    (b::IMAGE, image.as_entire_binding()),
                    (b::LABELS, labels()),
                    (b::PLANES, self.planes.buffer.as_entire_binding()),
                    (b::RESIDUAL, residual()),
                    (b::SEL, sel()),
                    (b::UPSTREAM, upstream.as_entire_binding()),
                    (b::OUT, self.out.buffer.as_entire_binding()),
                ],
                pixels,
            );
        }
        q.submit([enc.finish()]);
        self.last = Some(planes.len());
    }

    /// The value of the last `run` and each plane's gradient (blocks until the GPU has done
    /// it).
    pub fn finish(&mut self, ctx: &GpuContext) -> Result<(GeoLoss, Vec<PlaneGrad>), GpuError> {
        let Some(np) = self.last.take() else {
            return Ok((GeoLoss::default(), Vec::new()));
        };
        let raw: Vec<f32> = bytemuck::pod_collect_to_vec(&self.readback.read(
            ctx,
            &self.out.buffer,
            0,
            4 * (4 * np + SUMS) as u64,
        )?);
        let grads = raw[..4 * np]
            .chunks_exact(4)
            .map(|g| PlaneGrad {
                n: DVec3::new(g[0] as f64, g[1] as f64, g[2] as f64),
                d: g[3] as f64,
            })
            .collect();
        let s = &raw[4 * np..];
        let pixels = s[4].round() as usize;
        let inv = 1.0 / pixels.max(1) as f64;
        let loss = if pixels == 0 {
            GeoLoss::default()
        } else {
            GeoLoss {
                loss: (s[0] as f64 * inv) as f32,
                depth: (s[1] as f64 * inv) as f32,
                normal: (s[2] as f64 * inv) as f32,
                pixels,
                outliers: s[3].round() as usize,
            }
        };
        Ok((loss, grads))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::layout::check::{assert_bindings, assert_struct};

    #[test]
    fn params_match_wgsl() {
        assert_struct::<Params>();
    }

    #[test]
    fn bindings_match_wgsl() {
        assert_bindings(Wgsl::Stage(&SOURCE), &[geo_loss::ALL]);
    }
}
