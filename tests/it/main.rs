//! The integration tests, one crate so that the library is linked into one test binary: a
//! module per area of the program, shared helpers in `support`. Two tests that need a process
//! of their own stay separate crates: `project_kill` (kills `topogs` during saves and times
//! them) and `train_memory` (asserts on the process's heap).

mod support;

mod app;
mod assemble;
mod cli;
mod eval;
mod init;
mod raster;
mod robust;
mod scene;
mod train;
