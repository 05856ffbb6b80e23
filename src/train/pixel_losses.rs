//! The losses of a step that touch pixels, L_rgb and L_geo, on the GPU backend: both write
//! their gradients into the backend's upstream buffer for the rasterizer's backward (L_geo
//! every channel but RGB, L_rgb the RGB) and L_geo adds its planes' gradients. Where L_geo
//! runs is `TrainConfig::geo_device`; the kernels are `image_loss_gpu` and `geo_gpu`, the CPU
//! path `geo`. The CPU backend's side is in `backend`.

use super::backend::{GpuBackend, LossInput};
use super::geo::{geo_loss, GeoLoss};
use super::topo::PlaneGrad;
use super::trainer::{Losses, Trainer};
use super::TrainError;
use crate::splat::IMAGE_CHANNELS;

impl Trainer {
    /// Whether L_geo runs on the GPU (see `TrainConfig::geo_device`); never on the CPU
    /// backend.
    pub fn geo_on_gpu(&self) -> bool {
        matches!(&self.backend, super::backend::Backend::Gpu(g) if g.geo_on_gpu)
    }
}

impl GpuBackend {
    /// L_rgb and (when on) L_geo of the image the last forward left: values into `losses`,
    /// the image gradient into the upstream buffer, the planes' gradients into `plane_grads`.
    pub(super) fn pixel_losses(
        &mut self,
        input: &LossInput,
        losses: &mut Losses,
        plane_grads: &mut [PlaneGrad],
    ) -> Result<(), TrainError> {
        let Some(image) = self.image.clone() else {
            return Err(crate::splat::RasterError::NoForward("view").into());
        };
        let cam = input.camera;
        let (w, h) = (
            cam.intrinsics.width as usize,
            cam.intrinsics.height as usize,
        );
        // The losses read the image where the rasterizer left it and write their gradients
        // into the upstream buffer: L_geo every channel but RGB, L_rgb the RGB.
        let geo_on_gpu = input.geo.is_some() && self.geo_on_gpu;
        let mut geo: Option<GeoLoss> = None;
        if let (true, Some(params)) = (geo_on_gpu, &input.geo) {
            self.geo_loss.run(
                &self.ctx,
                cam,
                input.labels,
                input.planes,
                params,
                &image,
                &self.upstream,
            );
        } else if let Some(params) = &input.geo {
            let image: Vec<f32> = bytemuck::pod_collect_to_vec(&self.image_readback.read(
                &self.ctx,
                &image,
                0,
                (4 * IMAGE_CHANNELS * w * h) as u64,
            )?);
            self.geo_upstream.resize(image.len(), 0.0);
            geo = Some(geo_loss(
                &mut self.geo_scratch,
                cam,
                input.labels,
                input.planes,
                &image,
                params,
                1.0,
                &mut self.geo_upstream,
                plane_grads,
            ));
            self.ctx.queue.write_buffer(
                &self.upstream,
                0,
                bytemuck::cast_slice(&self.geo_upstream),
            );
        }
        if let Some(weights) = input.weights {
            self.rgb_loss.set_weights(&self.ctx, Some(weights));
        }
        self.rgb_loss.run(
            &self.ctx,
            &image,
            input.target,
            w,
            h,
            input.ssim_weight,
            &self.upstream,
            input.geo.is_none(),
        );
        if geo_on_gpu {
            let (g, grads) = self.geo_loss.finish(&self.ctx)?;
            for (acc, g) in plane_grads.iter_mut().zip(grads) {
                *acc += g;
            }
            geo = Some(g);
        }
        if let Some(g) = geo {
            losses.geo = g.loss;
            losses.geo_depth_m = g.depth;
            losses.geo_normal = g.normal;
        }
        let l = self.rgb_loss.finish(&self.ctx)?;
        losses.rgb = l.loss;
        losses.l1 = l.l1;
        losses.ssim = l.ssim;
        Ok(())
    }
}
