//! L_rgb on the GPU (`shaders/rgb_loss.wgsl`): the same loss as the CPU reference
//! `image_loss::rgb_loss`, computed from the rasterizer's image buffer where it lies, its
//! gradient written into the RGB channels of the rasterizer's upstream buffer, so neither the
//! image nor the gradient crosses to the CPU. Only per-workgroup sums of SSIM and |x - y| are
//! read back, for the loss value. Per-pixel weights (`set_weights`, as `rgb_loss_weighted`)
//! restrict it to some pixels, such as the planes' (`TrainConfig::rgb_plane_pixels_only`).

use super::image_loss::{window, RgbLoss};
use crate::gpu::layout::{bindings, gpu_struct, Wgsl};
use crate::gpu::{
    bind_group, grid, Binding, GpuContext, GpuError, GrowBuffer, ReadBack, ShaderSource,
    WORKGROUP_SIZE,
};

const SOURCE: ShaderSource = ShaderSource {
    name: "rgb_loss",
    source: include_str!("../../shaders/rgb_loss.wgsl"),
    uses_float_add: false,
};

gpu_struct! {
    struct Params {
        width: u32,
        height: u32,
        ssim_weight: f32,
        inv_count: f32,
        window: [f32; 12],
    }
    mirrors Params in Wgsl::Stage(&SOURCE)
}

bindings! {
    /// `shaders/rgb_loss.wgsl`.
    mod rgb_loss {
        PARAMS: params = 0,
        IMAGE: image = 1,
        TARGET: target_rgb = 2,
        SCRATCH: scratch = 3,
        MAPS: maps = 4,
        UPSTREAM: upstream = 5,
        PARTIALS: partials = 6,
        WEIGHTS: weights = 7,
    }
}

/// Pipelines and scratch buffers, kept between steps (buffers grow, never shrink).
pub struct GpuRgbLoss {
    moments_h: wgpu::ComputePipeline,
    ssim_v: wgpu::ComputePipeline,
    maps_h: wgpu::ComputePipeline,
    grad_v: wgpu::ComputePipeline,
    params: wgpu::Buffer,
    target: GrowBuffer,
    scratch: GrowBuffer,
    maps: GrowBuffer,
    partials: GrowBuffer,
    weights: GrowBuffer,
    readback: ReadBack,
    /// What `weights` holds: (pixels, their sum, whether set by `set_weights`); None: nothing.
    weights_held: Option<(usize, f32, bool)>,
    /// Workgroups of the last `run`, its weight and the sum of its pixel weights: what
    /// `finish` needs.
    last: Option<(u32, f32, f32)>,
}

impl GpuRgbLoss {
    pub fn new(ctx: &GpuContext) -> Self {
        let d = &ctx.device;
        GpuRgbLoss {
            moments_h: SOURCE.pipeline(ctx, "moments_h"),
            ssim_v: SOURCE.pipeline(ctx, "ssim_v"),
            maps_h: SOURCE.pipeline(ctx, "maps_h"),
            grad_v: SOURCE.pipeline(ctx, "grad_v"),
            params: d.create_buffer(&wgpu::BufferDescriptor {
                label: Some("rgb loss params"),
                size: std::mem::size_of::<Params>() as u64,
                usage: crate::gpu::params_usage(ctx.caps),
                mapped_at_creation: false,
            }),
            target: GrowBuffer::storage(d, "rgb loss target"),
            scratch: GrowBuffer::storage(d, "rgb loss scratch"),
            maps: GrowBuffer::storage(d, "rgb loss maps"),
            partials: GrowBuffer::storage(d, "rgb loss partial sums"),
            weights: GrowBuffer::storage(d, "rgb loss pixel weights"),
            readback: ReadBack::new("rgb loss read-back"),
            weights_held: None,
            last: None,
        }
    }

    /// Per-pixel weights (H*W) for the following `run`s, or None for all ones (the default).
    pub fn set_weights(&mut self, ctx: &GpuContext, weights: Option<&[f32]>) {
        match weights {
            Some(w) => {
                self.weights.ensure(&ctx.device, 4 * w.len().max(1) as u64);
                ctx.queue
                    .write_buffer(&self.weights.buffer, 0, bytemuck::cast_slice(w));
                let sum = w.iter().map(|&v| v as f64).sum::<f64>() as f32;
                self.weights_held = Some((w.len(), sum, true));
            }
            None if matches!(self.weights_held, Some((_, _, true))) => self.weights_held = None,
            None => {}
        }
    }

    /// Submits the loss of `image` (the rasterizer's [H*W][8] output) against `target`
    /// (H*W*3 in [0, 1]) and writes dL/d(rgb) into the first three floats of each pixel of
    /// `upstream` ([H*W][8]); the other five are kept, or zeroed first when `clear_upstream`.
    /// The value comes from [`Self::finish`].
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &mut self,
        ctx: &GpuContext,
        image: &wgpu::Buffer,
        target: &[f32],
        width: usize,
        height: usize,
        ssim_weight: f32,
        upstream: &wgpu::Buffer,
        clear_upstream: bool,
    ) {
        let n = width * height;
        assert_eq!(target.len(), 3 * n, "target is not {width}x{height} RGB");
        let d = &ctx.device;
        let groups = (n as u32).div_ceil(WORKGROUP_SIZE);
        self.target.ensure(d, 4 * target.len() as u64);
        self.scratch.ensure(d, 16 * 5 * n as u64);
        self.maps.ensure(d, 16 * 3 * n as u64);
        self.partials.ensure(d, 8 * groups as u64);
        let weight_sum = match self.weights_held {
            Some((len, sum, true)) => {
                assert_eq!(len, n, "pixel weights are not {width}x{height}");
                sum
            }
            Some((len, sum, false)) if len == n => sum,
            _ => {
                // All ones, uploaded once per image size.
                self.weights.ensure(d, 4 * n as u64);
                ctx.queue.write_buffer(
                    &self.weights.buffer,
                    0,
                    bytemuck::cast_slice(&vec![1.0f32; n]),
                );
                self.weights_held = Some((n, n as f32, false));
                n as f32
            }
        };
        let mut window12 = [0.0f32; 12];
        window12[..11].copy_from_slice(&window());
        let params = Params {
            width: width as u32,
            height: height as u32,
            ssim_weight,
            // No pixel counts: no loss and no gradient.
            inv_count: if weight_sum > 0.0 {
                1.0 / (3.0 * weight_sum)
            } else {
                0.0
            },
            window: window12,
        };
        ctx.queue
            .write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
        ctx.queue
            .write_buffer(&self.target.buffer, 0, bytemuck::cast_slice(target));
        let mut enc = d.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("rgb loss"),
        });
        if clear_upstream {
            enc.clear_buffer(upstream, 0, Some((4 * 8 * n) as u64));
        }
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("rgb loss"),
                timestamp_writes: None,
            });
            use rgb_loss as b;
            let buffers: [(Binding, &wgpu::Buffer); 8] = [
                (b::PARAMS, &self.params),
                (b::IMAGE, image),
                (b::TARGET, &self.target.buffer),
                (b::SCRATCH, &self.scratch.buffer),
                (b::MAPS, &self.maps.buffer),
                (b::UPSTREAM, upstream),
                (b::PARTIALS, &self.partials.buffer),
                (b::WEIGHTS, &self.weights.buffer),
            ];
            // Each entry point's derived layout holds only the bindings it uses.
            let stages: [(&wgpu::ComputePipeline, &[Binding]); 4] = [
                (
                    &self.moments_h,
                    &[b::PARAMS, b::IMAGE, b::TARGET, b::SCRATCH],
                ),
                (
                    &self.ssim_v,
                    &[
                        b::PARAMS,
                        b::IMAGE,
                        b::TARGET,
                        b::SCRATCH,
                        b::MAPS,
                        b::PARTIALS,
                        b::WEIGHTS,
                    ],
                ),
                (&self.maps_h, &[b::PARAMS, b::MAPS, b::SCRATCH]),
                (
                    &self.grad_v,
                    &[
                        b::PARAMS,
                        b::IMAGE,
                        b::TARGET,
                        b::SCRATCH,
                        b::UPSTREAM,
                        b::WEIGHTS,
                    ],
                ),
            ];
            let (gx, gy) = grid(groups);
            for (pipeline, used) in stages {
                let entries: Vec<(Binding, wgpu::BindingResource)> = used
                    .iter()
                    .map(|&binding| {
                        // `buffers` lists the table in binding order.
                        let (have, buffer) = buffers[binding.index as usize];
                        debug_assert_eq!(have, binding);
                        (binding, buffer.as_entire_binding())
                    })
                    .collect();
                let bg = bind_group(ctx, "rgb loss", pipeline, &entries);
                pass.set_pipeline(pipeline);
                pass.set_bind_group(0, &bg, &[]);
                pass.dispatch_workgroups(gx, gy, 1);
            }
        }
        ctx.queue.submit([enc.finish()]);
        self.last = Some((groups, ssim_weight, weight_sum));
    }

    /// The value of the last `run` (blocks until the GPU has done it). Sums the per-workgroup
    /// partials in f64, as the CPU reference sums its pixels.
    pub fn finish(&mut self, ctx: &GpuContext) -> Result<RgbLoss, GpuError> {
        let Some((groups, ssim_weight, weight_sum)) = self.last.take() else {
            return Ok(RgbLoss::default());
        };
        let raw: Vec<f32> = bytemuck::pod_collect_to_vec(&self.readback.read(
            ctx,
            &self.partials.buffer,
            0,
            8 * groups as u64,
        )?);
        let (mut ssim, mut l1) = (0.0f64, 0.0f64);
        for s in raw.chunks_exact(2) {
            ssim += s[0] as f64;
            l1 += s[1] as f64;
        }
        if weight_sum <= 0.0 {
            return Ok(RgbLoss::default());
        }
        let count = 3.0 * weight_sum as f64;
        let (ssim, l1) = ((ssim / count) as f32, (l1 / count) as f32);
        Ok(RgbLoss {
            loss: (1.0 - ssim_weight) * l1 + ssim_weight * (1.0 - ssim),
            l1,
            ssim,
        })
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
        assert_bindings(Wgsl::Stage(&SOURCE), &[rgb_loss::ALL]);
    }
}
