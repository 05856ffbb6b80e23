//! Integration tests of the raster area.

mod gpu;
mod oracle;
mod ply;
mod reference;
mod robust;
