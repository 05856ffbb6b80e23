//! The shared plane stages: world-space plane fitting of each region (`plane_fit`, Eq. 1),
//! cross-view identity of the planes (`associate`) and the per-view depth correction fitted
//! to the planes several views agree on (`depth_field`).

pub mod associate;
pub mod depth_field;
pub mod plane_fit;
pub mod pose_refine;
pub mod pose_solve;
