//! Integration tests of the cli area.

mod batch;
mod bench;
mod eval;
mod import;
mod init;
mod raster;
mod real_capture;
mod reconstruct;
mod reproducible;
