//! Joint optimization (paper section 3.2): plane-anchored Gaussians (`anchor`), the losses
//! L_rgb (`image_loss_gpu`, with its CPU reference `image_loss`), L_geo (`geo_gpu`, with its CPU reference `geo`), L_topo (`topo`) and L_scale (in `trainer`), Adam
//! (`adam`), the schedule and every weight (`config`), adaptive plane control (`planes`),
//! checkpoints (`checkpoint`) and ground-truth metrics (`metrics`), driven one step at a time by
//! a `Trainer`. It reads an `InitResult` and renders through `splat`; it does not own the
//! rasterizer, initialization or assembly.

pub mod adam;
pub mod anchor;
mod backend;
pub mod checkpoint;
pub mod config;
mod densify;
pub mod geo;
pub mod geo_gpu;
mod geo_lanes;
pub mod image_loss;
pub mod image_loss_cpu;
pub mod image_loss_gpu;
mod inspect;
pub mod memory;
pub mod metrics;
mod pixel_losses;
pub mod planes;
pub mod ply_out;
pub mod poses;
pub mod topo;
pub mod trainer;
mod update;

pub use anchor::{anchored_gaussians, AnchorParams, Anchored};
pub use backend::is_cpu_adapter;
pub use checkpoint::{checkpoint_info, validate_checkpoint, CheckpointInfo};
pub use config::{Device, LossDevice, TrainConfig};
pub use inspect::{HeldoutPsnr, PlaneMotion};
pub use planes::{plane_params, PlaneState};
pub use trainer::{AdjacencyStats, Losses, Snapshot, StepStats, StepTimings, Trainer};

use crate::gpu::GpuError;
use crate::io::IoError;
use crate::splat::RasterError;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("dataset {0} has no views to train on")]
    NoViews(String),
    #[error(transparent)]
    Raster(#[from] RasterError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error(transparent)]
    Io(#[from] IoError),
    #[error("--device gpu needs a GPU adapter, and none opened (try --device cpu or auto)")]
    NoGpu,
    #[error(
        "pose refinement in training runs on the CPU backend only (the GPU kernels do not \
         give the camera's gradient): use --device cpu, or leave --pose-refine off"
    )]
    PoseRefineNeedsCpu,
    #[error("{path}: not a usable checkpoint: {problem}")]
    Checkpoint { path: String, problem: String },
}
