//! The CPU rasterizer's backward pass: the tile passes (each tile into its own stretch of a
//! per-intersection gradient list, on the kernel the forward ran), each Gaussian's sum of its
//! intersections in tile order, and the projection's chain rule with, when asked, the
//! camera's pose gradient summed over fixed chunks of Gaussians.

use rayon::prelude::*;

use super::lanes::F4;
use super::project::{project_backward, Grad2d, ParamGrads, View};
use super::{composite, lanes, seconds, CpuRasterizer, Kernel, CAMERA_GRAD_CHUNK};
use crate::simd::on_kernel_lanes;
use crate::splat::{CameraGrad, HostGaussians, HostGrads, RasterError, IMAGE_CHANNELS};

impl CpuRasterizer {
    /// Gradients of the loss whose image gradient is `upstream` ([H*W][8], the forward
    /// image's layout) with respect to every parameter, written into `grads`; its
    /// densification statistics accumulate (they restart when the Gaussian count changes).
    /// Uses the last `forward`, so it must follow the forward of the same view and Gaussians.
    pub fn backward(
        &mut self,
        g: &HostGaussians,
        upstream: &[f32],
        grads: &mut HostGrads,
    ) -> Result<(), RasterError> {
        let view = self.view.ok_or(RasterError::NoForward("view"))?;
        if self.count != g.len() {
            return Err(RasterError::NoForward("Gaussians"));
        }
        let need = IMAGE_CHANNELS * (view.width * view.height) as usize;
        if upstream.len() < need {
            return Err(RasterError::Upstream {
                have: 4 * upstream.len() as u64,
                need: 4 * need as u64,
            });
        }
        self.phases.back_tiles = seconds(|| self.tile_backward(&view, upstream));
        self.phases.back_sums = seconds(|| self.sum_intersections());
        self.phases.back_project = seconds(|| {
            (self.camera_grad, self.camera_grad_depth) = self.project_backward_all(g, &view, grads)
        });
        Ok(())
    }

    /// The last backward's gradient with respect to the camera's pose (what a camera
    /// optimizer reads; the Gaussians' gradients are in the `HostGrads` it filled).
    pub fn camera_grad(&self) -> CameraGrad {
        self.camera_grad
    }

    /// The part of [`Self::camera_grad`] that came through each splat's own depth: the depth
    /// image's upstream times d(camera z)/d(pose), with the plane-depth ratio held constant
    /// as the Gaussians' gradients hold it. For Gaussians on a plane the exact share of a
    /// loss on (rendered depth - plane depth) nearly cancels; held-constant it does not, so a
    /// camera optimizer takes this part out (see `train::poses`).
    pub fn camera_grad_depth(&self) -> CameraGrad {
        self.camera_grad_depth
    }

    /// The tile passes of the backward, each tile into its own stretch of `isect_grads`.
    fn tile_backward(&mut self, view: &View, upstream: &[f32]) {
        let num_tiles = (view.tiles_x * view.tiles_y) as usize;
        let mut isect_grads = std::mem::take(&mut self.isect_grads);
        // Each tile zeroes its own stretch in its task (below): zeroing the whole list here
        // was one thread writing every intersection's gradient once more, out of cache.
        isect_grads.resize(self.isect.len(), Grad2d::default());
        let mut per_tile: Vec<&mut [Grad2d]> = Vec::with_capacity(num_tiles);
        let mut rest = &mut isect_grads[..];
        for t in 0..num_tiles {
            let len = (self.tile_start[t + 1] - self.tile_start[t]) as usize;
            let (head, tail) = rest.split_at_mut(len);
            per_tile.push(head);
            rest = tail;
        }
        let this = &*self;
        // One tile a task: rayon's stealing balances dense tiles against empty ones, and
        // which thread ran a tile changes no bit of its gradients.
        per_tile
            .into_par_iter()
            .enumerate()
            .with_max_len(1)
            .for_each(|(t, grads)| {
                if grads.is_empty() {
                    return;
                }
                grads.fill(Grad2d::default());
                let (a, b) = (this.tile_start[t] as usize, this.tile_start[t + 1] as usize);
                let tile = &this.tile_splats[a..b];
                let (tx, ty) = (t as u32 % view.tiles_x, t as u32 / view.tiles_x);
                let (image, state) = (&this.image[..], &this.state[..]);
                let band = ty as usize;
                match this.kernel {
                    Kernel::Scalar => {
                        let contribs = &this.band_contribs[band];
                        composite::backward_tile(
                            view, tile, tx, ty, image, state, contribs, upstream, grads,
                        )
                    }
                    k => {
                        let events = &this.band_events[band];
                        on_kernel_lanes!(
                            k.width(),
                            F4,
                            lanes::backward_tile(
                                view, tile, tx, ty, image, state, events, upstream, grads
                            )
                        )
                    }
                }
            });
        self.isect_grads = isect_grads;
    }

    /// Each Gaussian's screen-space gradient: its intersections' gradients added in tile order.
    fn sum_intersections(&mut self) {
        let n = self.count;
        let mut grad2d = std::mem::take(&mut self.grad2d);
        grad2d.resize(n, Grad2d::default());
        let this = &*self;
        grad2d.par_iter_mut().enumerate().for_each(|(i, out)| {
            let (a, b) = (
                this.gauss_start[i] as usize,
                this.gauss_start[i + 1] as usize,
            );
            let mut sum = Grad2d::default();
            for &slot in &this.isect_of[a..b] {
                sum += this.isect_grads[slot as usize];
            }
            *out = sum;
        });
        self.grad2d = grad2d;
    }

    fn project_backward_all(
        &self,
        g: &HostGaussians,
        view: &View,
        grads: &mut HostGrads,
    ) -> (CameraGrad, CameraGrad) {
        let n = g.len();
        let k = 3 * g.coeffs();
        grads.means.resize(n, [0.0; 3]);
        grads.quats.resize(n, [0.0; 4]);
        grads.log_scales.resize(n, [0.0; 3]);
        grads.logit_opacities.resize(n, 0.0);
        grads.sh.resize(n * k, 0.0);
        grads.normals.resize(n, [0.0; 3]);
        if grads.densify_count.len() != n || grads.densify_grad_norm.len() != n {
            grads.densify_count = vec![0.0; n];
            grads.densify_grad_norm = vec![0.0; n];
        }
        let HostGrads {
            means,
            quats,
            log_scales,
            logit_opacities,
            sh,
            normals,
            densify_grad_norm,
            densify_count,
        } = grads;
        let per_gaussian = means
            .par_iter_mut()
            .zip(quats.par_iter_mut())
            .zip(log_scales.par_iter_mut())
            .zip(logit_opacities.par_iter_mut())
            .zip(sh.par_chunks_mut(k.max(1)))
            .zip(normals.par_iter_mut())
            .zip(densify_grad_norm.par_iter_mut())
            .zip(densify_count.par_iter_mut())
            .enumerate()
            .map(|(i, (((((((m, q), s), o), c), nrm), dn), dc))| {
                if self.visible[i] == 0 {
                    // Culled: every gradient is zero.
                    *m = [0.0; 3];
                    *q = [0.0; 4];
                    *s = [0.0; 3];
                    *o = 0.0;
                    c.fill(0.0);
                    *nrm = [0.0; 3];
                    return None;
                }
                let g2 = &self.grad2d[i];
                let pose = project_backward(
                    view,
                    &self.params(g, i),
                    &self.splats[i],
                    &self.shapes[i],
                    g2,
                    ParamGrads {
                        mean: m,
                        quat: q,
                        log_scale: s,
                        logit_opacity: o,
                        sh: c,
                        normal: nrm,
                    },
                );
                // This view's screen-space mean-gradient norm, for densification.
                *dn += g2.xy.length();
                *dc += 1.0;
                Some(pose)
            });
        if !self.camera_grads {
            per_gaussian.for_each(drop);
            return Default::default();
        }
        per_gaussian
            .map(|pose| {
                let Some(pose) = pose else {
                    return Default::default();
                };
                // Summed in f64: thousands of f32 shares of both signs would cancel.
                let full = CameraGrad {
                    trans: pose.trans.as_dvec3(),
                    rot: pose.rot.as_dvec3(),
                };
                let depth = CameraGrad {
                    trans: pose.depth_trans.as_dvec3(),
                    rot: pose.depth_rot.as_dvec3(),
                };
                (full, depth)
            })
            .fold_chunks(
                CAMERA_GRAD_CHUNK,
                <(CameraGrad, CameraGrad)>::default,
                |mut a, b| {
                    a.0 += b.0;
                    a.1 += b.1;
                    a
                },
            )
            .collect::<Vec<_>>()
            .into_iter()
            .fold(Default::default(), |mut a, b| {
                a.0 += b.0;
                a.1 += b.1;
                a
            })
    }
}
