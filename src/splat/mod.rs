//! The differentiable Gaussian rasterizer (gsplat's "classic" rules, see DESIGN section 3):
//! forward rendering of RGB (SH degree 0 to 3), expected depth, world normal and alpha, and
//! the backward pass to every Gaussian parameter, on wgpu compute shaders; and the 3DGS PLY
//! format. `CpuRasterizer` (`cpu`) implements the same rules natively on the CPU, for
//! machines whose only adapter is a CPU one. The f64 CPU reference it is tested against lives in `tests/it/support/raster/reference.rs`.
//! It does not own losses, optimizers or the viewport's presentation.
//!
//! # Using it from a trainer or a viewport
//!
//! ```no_run
//! # use topogs::{gpu::*, splat::*, scene::Camera};
//! # fn demo(host: &HostGaussians, cam: &Camera, upstream: &wgpu::Buffer) -> Result<(), RasterError> {
//! let ctx = GpuContext::headless(GpuOptions::default())?;          // or GpuContext::from_device
//! let mut raster = Rasterizer::new(&ctx);                            // pipelines built once
//! let gaussians = GaussianBuffers::upload(&ctx, host);               // parameters live on the GPU
//! let grads = GaussianGrads::new(&ctx, &gaussians);
//! let out = raster.forward(&gaussians, cam, &RenderOptions::default())?;
//! // A loss kernel reads `out.image` ([H*W][8] f32: r g b depth nx ny nz alpha) and writes
//! // dL/d(image) in the same layout into `upstream`; then, for the same camera:
//! raster.backward(&gaussians, upstream, &grads)?;
//! // `grads.buffer` (sections in `grads.layout`) feeds an optimizer kernel in place.
//! # Ok(()) }
//! ```
//!
//! Each `forward` reads back one number (the intersection count, to size the sort); nothing
//! else leaves the GPU. `backward` must follow the `forward` of the same view, as it reuses
//! that pass's sorted lists. A viewport calls `forward` only and draws `out.image`. The
//! rasterizer owns its scratch buffers and grows them as scenes grow; one `Rasterizer` per
//! thread that renders.

mod bindings;
mod cpu;
mod gaussians;
mod kernels;
pub mod ply;
mod rasterizer;
mod slicing;
mod sort;
mod timing;

pub use cpu::{CpuOutput, CpuRasterizer, Kernel, PhaseTimes};
pub use gaussians::{
    gather_rows, sh_coeffs, GaussianBuffers, GaussianGrads, GradLayout, HostGaussians, HostGrads,
    SH_C0,
};
pub use rasterizer::{Rasterizer, RenderImages, RenderOutput};
pub use timing::StageTimes;

use crate::gpu::GpuError;

/// Channels per pixel in the forward image and in the upstream gradient:
/// `[r, g, b, expected depth, normal x, normal y, normal z, alpha]`.
pub const IMAGE_CHANNELS: usize = 8;

/// Where the composited normal of each Gaussian comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum NormalMode {
    /// The shortest axis in world space, flipped toward the camera; its gradient reaches the
    /// quaternion.
    #[default]
    ShortestAxis,
    /// `GaussianBuffers::feature_normals`, as free inputs (gsplat's reference treats normals
    /// this way; the oracle tests use it). Their gradient is reported, not chained.
    Feature,
}

/// What depth a Gaussian contributes at a pixel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DepthMode {
    /// Its centre's camera z, the same at every pixel (gsplat's expected depth).
    #[default]
    Centre,
    /// Where the pixel's ray meets the plane through its centre across its normal (PGSR's
    /// unbiased depth): flat splats on a slanted surface then composite to the surface's depth
    /// instead of being pulled toward the nearer splats' centres. The ratio to the centre depth
    /// is clamped to [0.5, 2] and treated as a constant in the backward pass.
    Plane,
}

/// What a display render composites besides alpha (`CpuRasterizer::forward_display`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum DisplayChannel {
    #[default]
    Colour,
    /// Expected depth, in all three components.
    Depth,
    Normal,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderOptions {
    /// Active SH degree (at most the stored one): training raises it over time.
    pub sh_degree: u32,
    pub normals: NormalMode,
    pub depth: DepthMode,
    /// Camera-z near and far culling planes (gsplat: 0.01 and 1e10).
    pub near: f32,
    pub far: f32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            sh_degree: 3,
            normals: NormalMode::ShortestAxis,
            depth: DepthMode::Centre,
            near: 0.01,
            far: 1e10,
        }
    }
}

/// The gradient of a loss with respect to a camera's pose, taken against the perturbation that
/// turns the camera frame by `rot` (axis times angle) and then shifts it by `trans`:
/// x_cam -> exp(rot) x_cam + trans, which is [`crate::scene::Camera::perturbed`]. Both are in
/// the camera's own axes, so a step along them is the same whatever the world frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CameraGrad {
    pub trans: glam::DVec3,
    pub rot: glam::DVec3,
}

impl std::ops::SubAssign for CameraGrad {
    fn sub_assign(&mut self, o: CameraGrad) {
        self.trans -= o.trans;
        self.rot -= o.rot;
    }
}

impl std::ops::AddAssign for CameraGrad {
    fn add_assign(&mut self, o: CameraGrad) {
        self.trans += o.trans;
        self.rot += o.rot;
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RasterError {
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error("invalid camera: {0}")]
    Camera(String),
    #[error("backward called without a forward pass of the same {0}")]
    NoForward(&'static str),
    #[error("upstream gradient buffer holds {have} bytes, the image needs {need}")]
    Upstream { have: u64, need: u64 },
}
