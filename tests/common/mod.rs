//! Helpers shared by the integration tests: small versions of the built-in scenes, so that
//! the suite stays fast on two cores while exercising the same generator.

#![allow(dead_code)]

use topogs::scene::synthetic::SceneSpec;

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
