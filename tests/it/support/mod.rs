//! Helpers shared by the integration tests: running the `topogs` binary, small versions of the
//! built-in scenes (so that the suite stays fast on two cores while exercising the same
//! generator), GPU buffers for kernel tests; and, by area, the fixtures of the assembly,
//! evaluation, fuzzing and rasterizer tests.

#![allow(dead_code)]

pub mod assemble;
pub mod eval;
pub mod fuzz;
pub mod raster;

use std::ffi::OsStr;
use std::process::{Command, Output};

use topogs::scene::synthetic::SceneSpec;

/// The `topogs` binary this test build made, with these arguments.
pub fn topogs<I, S>(args: I) -> Command
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    let mut c = Command::new(env!("CARGO_BIN_EXE_topogs"));
    c.args(args);
    c
}

/// Runs `c` to its end; panics with the command line and its stderr unless it succeeded.
pub fn succeeds(c: &mut Command) -> Output {
    let out = c.output().expect("topogs runs");
    assert!(
        out.status.success(),
        "{c:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs `c` to its end and returns its stdout; panics with its stderr unless it succeeded.
pub fn stdout_of(c: &mut Command) -> String {
    String::from_utf8_lossy(&succeeds(c).stdout).into_owned()
}

/// Runs `c`, which must fail, and returns its stderr; panics if it succeeded.
pub fn stderr_of_failure(c: &mut Command) -> String {
    let out = c.output().expect("topogs runs");
    assert!(
        !out.status.success(),
        "{c:?} succeeded but should have failed"
    );
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A built-in scene with fewer, smaller views (same geometry, same priors).
pub fn small_spec(name: &str, views: usize, width: u32, height: u32) -> SceneSpec {
    let mut spec = SceneSpec::builtin(name).expect("built-in scene");
    spec.cameras.count = views;
    spec.cameras.width = width;
    spec.cameras.height = height;
    spec
}

/// A GPU storage buffer holding `data`, readable back and writable (for kernel tests).
pub fn storage_buffer(ctx: &topogs::gpu::GpuContext, data: &[f32]) -> wgpu::Buffer {
    use wgpu::util::DeviceExt;
    ctx.device
        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: None,
            contents: bytemuck::cast_slice(data),
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_DST
                | wgpu::BufferUsages::COPY_SRC,
        })
}
