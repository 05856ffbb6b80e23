//! Joint optimization (paper section 3.2): plane-anchored Gaussians, the losses L_rgb, L_scale,
//! L_geo and L_topo, Adam, densification, the two-stage schedule and adaptive plane control,
//! driven one step at a time by a `Trainer`. It reads an `InitResult` and renders through
//! `splat`; it does not own the rasterizer, initialization or assembly.

pub mod anchor;

pub use anchor::{anchored_gaussians, AnchorParams, Anchored};
