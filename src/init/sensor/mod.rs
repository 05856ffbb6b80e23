//! The sensor path of the segmentation: views without masks (a depth camera's frames) are cut
//! into planar cells of the depth that are merged agglomeratively (`cells`), then grown into
//! regions pixel by pixel (`flood`), after PEAC; every tolerance is a multiple of the depth
//! noise model. `segment` drives it.

pub mod borders;
pub mod cells;
mod flood;
