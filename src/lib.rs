//! TopoGS Studio: posed photos of an indoor scene in, a connected planar model out (bounded
//! planes, their edges and corners), by plane-anchored 3D Gaussians optimized under
//! photometric, geometric and topological losses (see `docs/ARCHITECTURE.md` for the map of
//! modules and where each equation of the paper lives).

pub mod app;
pub mod assemble;
pub mod batch;
pub mod cli;
pub mod eval;
pub mod export;
pub mod gpu;
pub mod init;
pub mod io;
pub mod model;
pub mod observe;
pub mod pipeline;
pub mod progress;
pub mod project;
pub mod scene;
pub mod simd;
pub mod splat;
pub mod train;
