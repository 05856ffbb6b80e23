//! The rasterizer's stages and compute pipelines (built once per device), the uniform structs
//! that mirror the WGSL ones (checked against them by the tests below), a per-call arena of
//! uniform slots, and the binding and dispatch helpers (the bindings themselves are named in
//! `bindings.rs`). The order in which stages run lives in `rasterizer.rs`, the sort in
//! `sort.rs`.

use crate::gpu::layout::{gpu_struct, Wgsl};
use crate::gpu::{Binding, GpuContext, ShaderSource, WORKGROUP_SIZE};

macro_rules! stage {
    ($name:literal, $float_add:expr) => {
        ShaderSource {
            name: $name,
            source: include_str!(concat!("../../shaders/", $name, ".wgsl")),
            uses_float_add: $float_add,
        }
    };
}

// One per stage file in `shaders/`; named here so that the tests can check the structs and
// bindings that the host shares with each.
pub(crate) const PROJECT: ShaderSource = stage!("project", false);
pub(crate) const PREPARE: ShaderSource = stage!("prepare", false);
pub(crate) const EMIT: ShaderSource = stage!("emit", false);
pub(crate) const TILE_RANGES: ShaderSource = stage!("tile_ranges", false);
pub(crate) const RASTERIZE: ShaderSource = stage!("rasterize", false);
pub(crate) const RASTERIZE_BACKWARD: ShaderSource = stage!("rasterize_backward", true);
pub(crate) const PROJECT_BACKWARD: ShaderSource = stage!("project_backward", false);
pub(crate) const SCAN: ShaderSource = stage!("scan", false);
pub(crate) const SORT: ShaderSource = stage!("sort", false);

gpu_struct! {
    /// What every splat stage knows of the view and the frame.
    #[derive(Debug, Default)]
    pub(crate) struct FrameUniform {
        pub viewmat: [[f32; 4]; 4],
        pub cam_pos: [f32; 4],
        pub fx: f32,
        pub fy: f32,
        pub cx: f32,
        pub cy: f32,
        pub width: u32,
        pub height: u32,
        pub tiles_x: u32,
        pub tiles_y: u32,
        pub num_gaussians: u32,
        pub sh_degree: u32,
        pub sh_coeffs: u32,
        pub normal_feature: u32,
        pub near: f32,
        pub far: f32,
        pub num_isect: u32,
        /// First row of tiles of a tile pass's dispatch (`splat::slicing`).
        pub tile_row0: u32,
        /// 1: `DepthMode::Plane`.
        pub plane_depth: u32,
        pub _pad0: u32,
        pub _pad1: u32,
        pub _pad2: u32,
    }
    mirrors Frame in Wgsl::Common
}

gpu_struct! {
    /// One level of the exclusive scan.
    #[derive(Debug, Default)]
    pub(crate) struct ScanParams {
        pub n: u32,
        pub _pad0: u32,
        pub _pad1: u32,
        pub _pad2: u32,
    }
    mirrors ScanParams in Wgsl::Stage(&SCAN)
}

gpu_struct! {
    /// One pass of the radix sort.
    #[derive(Debug, Default)]
    pub(crate) struct SortParams {
        pub n: u32,
        pub shift: u32,
        pub num_blocks: u32,
        pub _pad0: u32,
    }
    mirrors SortParams in Wgsl::Stage(&SORT)
}

pub(crate) struct Pipelines {
    pub project: wgpu::ComputePipeline,
    pub depth_keys: wgpu::ComputePipeline,
    pub gather_counts: wgpu::ComputePipeline,
    pub emit: wgpu::ComputePipeline,
    pub tile_ranges: wgpu::ComputePipeline,
    pub rasterize: wgpu::ComputePipeline,
    pub rasterize_backward: wgpu::ComputePipeline,
    pub project_backward: wgpu::ComputePipeline,
    pub scan_blocks: wgpu::ComputePipeline,
    pub add_block_sums: wgpu::ComputePipeline,
    pub sort_count: wgpu::ComputePipeline,
    pub sort_scatter: wgpu::ComputePipeline,
}

impl Pipelines {
    pub fn new(ctx: &GpuContext) -> Self {
        Pipelines {
            project: PROJECT.pipeline(ctx, "main"),
            depth_keys: PREPARE.pipeline(ctx, "depth_keys"),
            gather_counts: EMIT.pipeline(ctx, "gather_counts"),
            emit: EMIT.pipeline(ctx, "emit"),
            tile_ranges: TILE_RANGES.pipeline(ctx, "main"),
            rasterize: RASTERIZE.pipeline(ctx, "main"),
            rasterize_backward: RASTERIZE_BACKWARD.pipeline(ctx, "main"),
            project_backward: PROJECT_BACKWARD.pipeline(ctx, "main"),
            scan_blocks: SCAN.pipeline(ctx, "scan_blocks"),
            add_block_sums: SCAN.pipeline(ctx, "add_block_sums"),
            sort_count: SORT.pipeline(ctx, "count"),
            sort_scatter: SORT.pipeline(ctx, "scatter"),
        }
    }
}

/// Uniform values for one call, each in its own 256-byte slot of one buffer (the largest
/// offset alignment WebGPU allows), written to the GPU once before each submit.
pub(crate) struct ParamArena {
    pub buffer: wgpu::Buffer,
    data: Vec<u8>,
}

const SLOT: usize = 256;
const SLOTS: usize = 1024;

impl ParamArena {
    pub fn new(ctx: &GpuContext) -> Self {
        let buffer = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("params"),
            size: (SLOT * SLOTS) as u64,
            usage: crate::gpu::params_usage(ctx.caps),
            mapped_at_creation: false,
        });
        ParamArena {
            buffer,
            data: Vec::new(),
        }
    }

    pub fn reset(&mut self) {
        self.data.clear();
    }

    /// Stores `value` and returns the binding of its slot.
    pub fn push<T: bytemuck::Pod>(&mut self, value: &T) -> (u64, u64) {
        let offset = self.data.len();
        assert!(
            offset / SLOT < SLOTS,
            "uniform arena overflow: more than {SLOTS} dispatches in one call"
        );
        let bytes = bytemuck::bytes_of(value);
        self.data.extend_from_slice(bytes);
        self.data.resize(offset + SLOT, 0);
        (offset as u64, bytes.len() as u64)
    }

    pub fn flush(&self, queue: &wgpu::Queue) {
        if !self.data.is_empty() {
            queue.write_buffer(&self.buffer, 0, &self.data);
        }
    }

    pub fn binding(&self, slot: (u64, u64)) -> wgpu::BindingResource<'_> {
        wgpu::BindingResource::Buffer(wgpu::BufferBinding {
            buffer: &self.buffer,
            offset: slot.0,
            size: wgpu::BufferSize::new(slot.1),
        })
    }
}

/// A bind group for group 0 of `pipeline`: the uniform slot `slot` of `arena` at `uniform`, and
/// (binding, buffer) pairs.
pub(crate) fn bind(
    ctx: &GpuContext,
    pipeline: &wgpu::ComputePipeline,
    arena: &ParamArena,
    (uniform, slot): (Binding, (u64, u64)),
    buffers: &[(Binding, &wgpu::Buffer)],
) -> wgpu::BindGroup {
    let mut entries = vec![wgpu::BindGroupEntry {
        binding: uniform.index,
        resource: arena.binding(slot),
    }];
    entries.extend(buffers.iter().map(|(b, buf)| wgpu::BindGroupEntry {
        binding: b.index,
        resource: buf.as_entire_binding(),
    }));
    ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &pipeline.get_bind_group_layout(0),
        entries: &entries,
    })
}

/// Runs `pipeline` with one thread per element of `threads`.
pub(crate) fn dispatch_threads(
    pass: &mut wgpu::ComputePass,
    pipeline: &wgpu::ComputePipeline,
    bg: &wgpu::BindGroup,
    threads: u32,
) {
    dispatch_groups(pass, pipeline, bg, threads.div_ceil(WORKGROUP_SIZE));
}

pub(crate) fn dispatch_groups(
    pass: &mut wgpu::ComputePass,
    pipeline: &wgpu::ComputePipeline,
    bg: &wgpu::BindGroup,
    groups: u32,
) {
    let (x, y) = crate::gpu::grid(groups);
    pass.set_pipeline(pipeline);
    pass.set_bind_group(0, bg, &[]);
    pass.dispatch_workgroups(x, y, 1);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::layout::check::assert_struct;

    #[test]
    fn frame_uniform_matches_wgsl() {
        assert_struct::<FrameUniform>();
    }

    #[test]
    fn scan_params_match_wgsl() {
        assert_struct::<ScanParams>();
    }

    #[test]
    fn sort_params_match_wgsl() {
        assert_struct::<SortParams>();
    }
}
