//! Integration tests of the raster area.

mod camera_grad;
mod gpu;
mod oracle;
mod ply;
mod reference;
mod robust;
