//! The update half of a trainer step: L_topo's plane gradients, Adam on the Gaussian groups
//! (with L_scale's gradient) and on the planes (around their Gaussians' centre), and the
//! upload of the parameters to the GPU. The step itself is in `trainer`.

use glam::DVec3;
use rayon::prelude::*;

use super::planes::resolve;
use super::topo::PlaneGrad;
use super::trainer::Trainer;
use crate::model::geometry::Plane;
use crate::splat::{sh_coeffs, HostGrads};

/// Gaussians per task of L_scale's gradient.
const SCALE_CHUNK: usize = 8192;

/// Gaussians per task of the planes' pivots.
const PIVOT_CHUNK: usize = 8192;

impl Trainer {
    /// Adds lambda_4 dL_topo/d(plane) of view `v` into `grads`; returns L_topo (pixels).
    pub(super) fn topo_into(&self, v: usize, grads: &mut [PlaneGrad]) -> f64 {
        let planes = self.current_planes();
        let mut loss = 0.0;
        let lam = self.config.topo_weight as f64;
        for (_, i, j, term) in self.view_topo_terms(v, &planes) {
            loss += term.w * term.mu;
            let s = lam * term.w;
            grads[i] += PlaneGrad {
                n: term.dmu_di.n * s,
                d: term.dmu_di.d * s,
            };
            grads[j] += PlaneGrad {
                n: term.dmu_dj.n * s,
                d: term.dmu_dj.d * s,
            };
        }
        loss
    }

    /// Adam on every Gaussian group, with L_scale's gradient added into `g`; returns L_scale.
    pub(super) fn gaussian_update(&mut self, g: &mut HostGrads, t: u32) -> f32 {
        let c = &self.config;
        let n = self.host.len();
        let pos_lr = (c.lr_position as f64
            * self.extent
            * c.decay(self.iteration, (c.lr_position_final / c.lr_position) as f64))
            as f32;
        // L_scale on each Gaussian's smallest scale, in fixed chunks in parallel (serial, it
        // was half of `Trainer::step`'s own time in perf), the chunks' sums added in order:
        // the same bits on any number of threads.
        // L_scale's gradient goes into the backward's own buffer (given back after the step),
        // not a copy of it (1.7 MB a step at 140k Gaussians).
        let scale_grads: &mut [f32] = bytemuck::cast_slice_mut(&mut g.log_scales);
        let sums: Vec<f64> = self
            .host
            .log_scales
            .par_chunks(SCALE_CHUNK)
            .zip(scale_grads.par_chunks_mut(3 * SCALE_CHUNK))
            .map(|(scales, grads)| {
                let mut sum = 0.0f64;
                for (s, gr) in scales.iter().zip(grads.chunks_exact_mut(3)) {
                    let (m, &v) = s
                        .iter()
                        .enumerate()
                        .min_by(|a, b| a.1.total_cmp(b.1))
                        .expect("three scales");
                    let e = v.exp();
                    sum += e as f64;
                    gr[m] += c.scale_weight * e / n as f32;
                }
                sum
            })
            .collect();
        let scale_sum: f64 = sums.iter().sum();
        self.adam.means.step(
            bytemuck::cast_slice_mut(&mut self.host.means),
            bytemuck::cast_slice(&g.means),
            t,
            pos_lr,
        );
        self.adam.quats.step(
            bytemuck::cast_slice_mut(&mut self.host.quats),
            bytemuck::cast_slice(&g.quats),
            t,
            c.lr_rotation,
        );
        self.adam.scales.step(
            bytemuck::cast_slice_mut(&mut self.host.log_scales),
            scale_grads,
            t,
            c.lr_scale,
        );
        self.adam.opacity.step(
            &mut self.host.logit_opacities,
            &g.logit_opacities,
            t,
            c.lr_opacity,
        );
        // Only the SH bands active so far: the rest have had no gradient and zero moments.
        let active = sh_coeffs(
            self.config
                .sh_degree_at(self.iteration)
                .min(self.host.sh_degree),
        );
        let lr: Vec<f32> = (0..3 * self.host.coeffs())
            .map(|i| if i < 3 { c.lr_sh_dc } else { c.lr_sh_rest })
            .collect();
        self.adam
            .sh
            .step_columns(&mut self.host.sh, &g.sh, t, &lr, 3 * active);
        // Flat Gaussians must stay renderable: a floor on the log scales.
        self.host
            .log_scales
            .par_chunks_mut(SCALE_CHUNK)
            .for_each(|part| {
                for s in part.iter_mut().flatten() {
                    *s = s.max(-16.0);
                }
            });
        (scale_sum / n.max(1) as f64) as f32
    }

    /// The centre of each plane's Gaussians (the plane's foot point when it has none).
    pub(super) fn plane_pivots(&self) -> Vec<DVec3> {
        // Each plane resolved once, not once a Gaussian; the sums in fixed chunks combined in
        // their order: the same bits on any number of threads (this pass was one thread's,
        // every step, while the other waited).
        let current: Vec<Option<usize>> = (0..self.planes.len())
            .map(|p| resolve(&self.planes, p))
            .collect();
        let empty = || vec![(DVec3::ZERO, 0usize); self.planes.len()];
        let sum = self
            .host
            .means
            .par_chunks(PIVOT_CHUNK)
            .zip(self.plane_ids.par_chunks(PIVOT_CHUNK))
            .map(|(means, ids)| {
                let mut part = empty();
                for (m, &p) in means.iter().zip(ids) {
                    let q = usize::try_from(p).ok().and_then(|p| *current.get(p)?);
                    if let Some(q) = q {
                        part[q].0 += DVec3::new(m[0] as f64, m[1] as f64, m[2] as f64);
                        part[q].1 += 1;
                    }
                }
                part
            })
            .collect::<Vec<_>>()
            .into_iter()
            .fold(empty(), |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    x.0 += y.0;
                    x.1 += y.1;
                }
                a
            });
        sum.iter()
            .zip(&self.planes)
            .map(|(&(s, k), p)| {
                if k > 0 {
                    s / k as f64
                } else {
                    -p.plane.d * p.plane.normal
                }
            })
            .collect()
    }

    /// Adam on the planes, parametrised as (n, e) with n . (X - c) + e = 0 around the centre c
    /// of each plane's Gaussians: turning n then turns the plane about its own content, where
    /// with the world-origin offset d a turn also slid a plane metres from the origin by
    /// centimetres (d = e - n . c, so dL/dn at fixed e is g_n - g_d c).
    pub(super) fn plane_update(&mut self, grads: &[PlaneGrad], t: u32) {
        let c = &self.config;
        let decay = c.decay(self.iteration, 0.1);
        let pivots = self.plane_pivots();
        let mut params: Vec<f64> = Vec::with_capacity(4 * self.planes.len());
        let mut g: Vec<f64> = Vec::with_capacity(4 * self.planes.len());
        for ((p, gr), &pc) in self.planes.iter().zip(grads).zip(&pivots) {
            let n = p.plane.normal;
            let gn = gr.n - gr.d * pc;
            // Only the tangential part moves a unit normal.
            let gn = gn - n * gn.dot(n);
            params.extend_from_slice(&[n.x, n.y, n.z, p.plane.d + n.dot(pc)]);
            g.extend_from_slice(&[gn.x, gn.y, gn.z, gr.d]);
        }
        let (ln, ld) = (
            c.lr_plane_normal * decay,
            c.lr_plane_offset * self.extent * decay,
        );
        self.plane_adam
            .step(&mut params, &g, t, |i| if i % 4 == 3 { ld } else { ln });
        for (k, p) in self.planes.iter_mut().enumerate() {
            let a = &params[4 * k..4 * k + 4];
            let n = DVec3::new(a[0], a[1], a[2]);
            // Pruned and merged planes keep their last values; they take no part any more.
            if !p.active || n.length() <= 1e-6 || !n.is_finite() || !a[3].is_finite() {
                continue;
            }
            let n = n.normalize();
            p.plane = Plane::new(n, a[3] - n.dot(pivots[k]));
        }
    }

    /// After the Gaussians were replaced (a checkpoint loaded): the backend starts over.
    pub(super) fn rebuild_buffers(&mut self) {
        self.backend.sync(&self.host, true);
    }
}
