//! Gaussian parameters on the CPU (`HostGaussians`, what the PLY reader and tests produce) and
//! on the GPU (`GaussianBuffers`, what the rasterizer and a trainer work on), plus the flat
//! gradient buffer the backward pass writes (`GaussianGrads`, layout in `GradLayout`).

use crate::gpu::{read_buffer, GpuContext, GpuError, ReadBack};
use rayon::prelude::*;
use wgpu::util::DeviceExt;

/// Gaussians in the parameterisation the rasterizer differentiates: means (world), unnormalised
/// (w, x, y, z) quaternions, log scales, logit opacities and SH coefficients, coefficient-major
/// per Gaussian (`sh[(g * coeffs + k) * 3 + channel]`), `coeffs = (sh_degree + 1)^2`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HostGaussians {
    pub means: Vec<[f32; 3]>,
    pub quats: Vec<[f32; 4]>,
    pub log_scales: Vec<[f32; 3]>,
    pub logit_opacities: Vec<f32>,
    pub sh: Vec<f32>,
    pub sh_degree: u32,
}

/// SH coefficients per channel for a degree.
pub fn sh_coeffs(degree: u32) -> usize {
    ((degree + 1) * (degree + 1)) as usize
}

/// The zeroth SH basis value: colour = 0.5 + SH_C0 * dc.
pub const SH_C0: f32 = 0.282_094_8;

impl HostGaussians {
    pub fn len(&self) -> usize {
        self.means.len()
    }

    pub fn is_empty(&self) -> bool {
        self.means.is_empty()
    }

    pub fn coeffs(&self) -> usize {
        sh_coeffs(self.sh_degree)
    }

    /// Whether Gaussian `g` can be rendered: all values finite, a non-zero quaternion and
    /// non-zero scales. The rasterizer culls the others on the GPU as well.
    pub fn is_valid(&self, g: usize) -> bool {
        let k = self.coeffs() * 3;
        let finite = self.means[g]
            .iter()
            .chain(&self.quats[g])
            .chain(&self.log_scales[g])
            .all(|v| v.is_finite())
            && self.logit_opacities[g].is_finite()
            && self.sh[g * k..(g + 1) * k].iter().all(|v| v.is_finite());
        let qq: f32 = self.quats[g].iter().map(|v| v * v).sum();
        finite
            && qq > 1e-20
            && self.log_scales[g]
                .iter()
                .all(|s| s.exp() > 0.0 && s.exp().is_finite())
    }

    /// Removes NaN and degenerate Gaussians; returns how many were removed.
    pub fn cull_invalid(&mut self) -> usize {
        let keep: Vec<usize> = (0..self.len()).filter(|&g| self.is_valid(g)).collect();
        let removed = self.len() - keep.len();
        if removed > 0 {
            *self = self.select(&keep);
        }
        removed
    }

    /// The Gaussians at `old_from_new`, in that order.
    pub fn select(&self, old_from_new: &[usize]) -> HostGaussians {
        let pick = |v: &[[f32; 3]]| old_from_new.par_iter().map(|&g| v[g]).collect();
        HostGaussians {
            means: pick(&self.means),
            quats: old_from_new.par_iter().map(|&g| self.quats[g]).collect(),
            log_scales: pick(&self.log_scales),
            logit_opacities: old_from_new
                .par_iter()
                .map(|&g| self.logit_opacities[g])
                .collect(),
            sh: gather_rows(&self.sh, self.coeffs() * 3, old_from_new),
            sh_degree: self.sh_degree,
        }
    }
}

/// Rows of `width` floats of `src`, row i of the result row `old_from_new[i]` of `src`, copied
/// in parallel into a buffer of the exact size (densification moves every Gaussian's SH and
/// Adam moments this way: element by element into a growing vector, a third of a second a
/// time at 140k Gaussians).
pub fn gather_rows(src: &[f32], width: usize, old_from_new: &[usize]) -> Vec<f32> {
    const ROWS: usize = 1024;
    let mut out = vec![0.0; old_from_new.len() * width];
    if width == 0 {
        return out;
    }
    out.par_chunks_mut(width * ROWS)
        .zip(old_from_new.par_chunks(ROWS))
        .for_each(|(out, rows)| {
            for (o, &g) in out.chunks_exact_mut(width).zip(rows) {
                o.copy_from_slice(&src[g * width..(g + 1) * width]);
            }
        });
    out
}

/// Gaussian parameters in GPU storage buffers (flat f32 arrays in `HostGaussians`' layouts),
/// usable as storage, copy source and copy destination so that an optimizer can update them in
/// place. `feature_normals` is only read in [`super::NormalMode::Feature`].
#[derive(Debug)]
pub struct GaussianBuffers {
    pub count: u32,
    pub sh_degree: u32,
    pub means: wgpu::Buffer,
    pub quats: wgpu::Buffer,
    pub log_scales: wgpu::Buffer,
    pub logit_opacities: wgpu::Buffer,
    pub sh: wgpu::Buffer,
    pub feature_normals: wgpu::Buffer,
}

pub(crate) const STORAGE_RW: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_DST)
    .union(wgpu::BufferUsages::COPY_SRC);

fn upload(ctx: &GpuContext, label: &str, data: &[f32]) -> wgpu::Buffer {
    // Padded: empty scenes still need a valid binding.
    let mut bytes: Vec<u8> = bytemuck::cast_slice(data).to_vec();
    bytes.resize(bytes.len().max(16).next_multiple_of(16), 0);
    ctx.device
        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: &bytes,
            usage: STORAGE_RW,
        })
}

fn download(ctx: &GpuContext, buf: &wgpu::Buffer, floats: usize) -> Result<Vec<f32>, GpuError> {
    if floats == 0 {
        return Ok(Vec::new());
    }
    Ok(bytemuck::pod_collect_to_vec(&read_buffer(
        ctx,
        buf,
        0,
        4 * floats as u64,
    )?))
}

impl GaussianBuffers {
    pub fn upload(ctx: &GpuContext, g: &HostGaussians) -> Self {
        GaussianBuffers {
            count: g.len() as u32,
            sh_degree: g.sh_degree,
            means: upload(ctx, "means", bytemuck::cast_slice(&g.means)),
            quats: upload(ctx, "quats", bytemuck::cast_slice(&g.quats)),
            log_scales: upload(ctx, "log_scales", bytemuck::cast_slice(&g.log_scales)),
            logit_opacities: upload(ctx, "logit_opacities", &g.logit_opacities),
            sh: upload(ctx, "sh", &g.sh),
            feature_normals: upload(ctx, "feature_normals", &[]),
        }
    }

    /// Sets the per-Gaussian normals that [`super::NormalMode::Feature`] composites.
    pub fn set_feature_normals(&mut self, ctx: &GpuContext, normals: &[[f32; 3]]) {
        self.feature_normals = upload(ctx, "feature_normals", bytemuck::cast_slice(normals));
    }

    pub fn download(&self, ctx: &GpuContext) -> Result<HostGaussians, GpuError> {
        let n = self.count as usize;
        Ok(HostGaussians {
            means: bytemuck::cast_slice(&download(ctx, &self.means, 3 * n)?).to_vec(),
            quats: bytemuck::cast_slice(&download(ctx, &self.quats, 4 * n)?).to_vec(),
            log_scales: bytemuck::cast_slice(&download(ctx, &self.log_scales, 3 * n)?).to_vec(),
            logit_opacities: download(ctx, &self.logit_opacities, n)?,
            sh: download(ctx, &self.sh, 3 * sh_coeffs(self.sh_degree) * n)?,
            sh_degree: self.sh_degree,
        })
    }
}

/// Where each parameter's gradient starts in the flat gradient buffer, in floats. Mirrored by
/// `grad_offset` in `shaders/project_backward.wgsl`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GradLayout {
    pub count: usize,
    pub coeffs: usize,
}

impl GradLayout {
    pub fn means(&self) -> usize {
        0
    }
    pub fn quats(&self) -> usize {
        3 * self.count
    }
    pub fn log_scales(&self) -> usize {
        7 * self.count
    }
    pub fn logit_opacities(&self) -> usize {
        10 * self.count
    }
    pub fn sh(&self) -> usize {
        11 * self.count
    }
    /// dL/d(per-Gaussian world normal), before it is chained into the rotation.
    pub fn normals(&self) -> usize {
        (11 + 3 * self.coeffs) * self.count
    }
    pub fn total(&self) -> usize {
        (14 + 3 * self.coeffs) * self.count
    }
}

/// Gradients the backward pass writes: one flat f32 buffer (sections in `layout`), overwritten
/// by every backward call, and the densification statistics `densify` = [sum over views of the
/// screen-space mean-gradient norm (N), number of views that saw the Gaussian (N)], which
/// accumulate until [`GaussianGrads::reset_densify`].
#[derive(Debug)]
pub struct GaussianGrads {
    pub layout: GradLayout,
    pub buffer: wgpu::Buffer,
    pub densify: wgpu::Buffer,
}

/// Gradients on the CPU, in `HostGaussians`' layouts.
#[derive(Clone, Debug, Default)]
pub struct HostGrads {
    pub means: Vec<[f32; 3]>,
    pub quats: Vec<[f32; 4]>,
    pub log_scales: Vec<[f32; 3]>,
    pub logit_opacities: Vec<f32>,
    pub sh: Vec<f32>,
    pub normals: Vec<[f32; 3]>,
    pub densify_grad_norm: Vec<f32>,
    pub densify_count: Vec<f32>,
}

impl GaussianGrads {
    pub fn new(ctx: &GpuContext, gaussians: &GaussianBuffers) -> Self {
        let layout = GradLayout {
            count: gaussians.count as usize,
            coeffs: sh_coeffs(gaussians.sh_degree),
        };
        let make = |label, floats: usize| {
            ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: (4 * floats as u64).max(16).next_multiple_of(16),
                usage: STORAGE_RW,
                mapped_at_creation: false,
            })
        };
        GaussianGrads {
            layout,
            buffer: make("grads", layout.total()),
            densify: make("densify", 2 * layout.count),
        }
    }

    pub fn reset_densify(&self, ctx: &GpuContext) {
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        enc.clear_buffer(&self.densify, 0, None);
        ctx.queue.submit([enc.finish()]);
    }

    pub fn read(&self, ctx: &GpuContext) -> Result<HostGrads, GpuError> {
        self.read_with(ctx, &mut ReadBack::new("grads read-back"))
    }

    /// As `read`, through a staging buffer the caller keeps (a trainer reads every step), and
    /// both buffers in one submission and one wait.
    pub fn read_with(&self, ctx: &GpuContext, rb: &mut ReadBack) -> Result<HostGrads, GpuError> {
        let l = self.layout;
        let n = l.count;
        if n == 0 {
            return Ok(HostGrads::default());
        }
        let mut raw = rb.read_many(
            ctx,
            &[
                (&self.buffer, 0, 4 * l.total() as u64),
                (&self.densify, 0, 8 * n as u64),
            ],
        )?;
        let d: Vec<f32> = bytemuck::pod_collect_to_vec(&raw.pop().expect("two ranges"));
        let all: Vec<f32> = bytemuck::pod_collect_to_vec(&raw.pop().expect("two ranges"));
        let v3 = |o: usize| -> Vec<[f32; 3]> { bytemuck::cast_slice(&all[o..o + 3 * n]).to_vec() };
        Ok(HostGrads {
            means: v3(l.means()),
            quats: bytemuck::cast_slice(&all[l.quats()..l.quats() + 4 * n]).to_vec(),
            log_scales: v3(l.log_scales()),
            logit_opacities: all[l.logit_opacities()..l.logit_opacities() + n].to_vec(),
            sh: all[l.sh()..l.sh() + 3 * l.coeffs * n].to_vec(),
            normals: v3(l.normals()),
            densify_grad_norm: d[..n].to_vec(),
            densify_count: d[n..].to_vec(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rows picked across several of the parallel copy's chunks, repeated and out of order,
    /// are the rows a plain loop picks; width 0 gives nothing.
    #[test]
    fn gathered_rows_are_the_picked_rows() {
        let width = 5;
        let src: Vec<f32> = (0..3000 * width).map(|i| i as f32).collect();
        let old_from_new: Vec<usize> = (0..2500).map(|i| (i * 7919) % 3000).collect();
        let want: Vec<f32> = old_from_new
            .iter()
            .flat_map(|&g| src[g * width..(g + 1) * width].to_vec())
            .collect();
        assert_eq!(gather_rows(&src, width, &old_from_new), want);
        assert!(gather_rows(&[], 0, &[0, 0]).is_empty());
    }
}
