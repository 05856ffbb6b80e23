//! Shader loading: every stage file in `shaders/` is compiled with a generated block of shared
//! constants (so Rust and WGSL agree on tile and workgroup sizes), `shaders/common.wgsl`, and
//! the atomic-add helper for the path this device takes. No helper is copied between stages.

use super::{
    GpuCaps, GpuContext, GRAD2D_STRIDE, RADIX_BITS, SCAN_PER_THREAD, SORT_BLOCK, TILE_PIXELS,
    TILE_SIZE, WORKGROUP_SIZE,
};

/// The constants every shader sees, as `(name, value)`.
pub const CONSTANTS: &[(&str, u32)] = &[
    ("WORKGROUP_SIZE", WORKGROUP_SIZE),
    ("TILE_SIZE", TILE_SIZE),
    ("TILE_PIXELS", TILE_PIXELS),
    ("SCAN_PER_THREAD", SCAN_PER_THREAD),
    ("RADIX_BITS", RADIX_BITS),
    ("RADIX_BUCKETS", 1 << RADIX_BITS),
    ("SORT_BLOCK", SORT_BLOCK),
    ("GRAD2D_STRIDE", GRAD2D_STRIDE),
];

const COMMON: &str = include_str!("../../shaders/common.wgsl");

// Gradients of one Gaussian from the pixels of a tile: with subgroups, summed over the subgroup
// so one lane pays for the atomics; called in uniform control flow by every pixel.
const ACCUMULATE_SUBGROUP: &str = "
fn walk_end(end: u32) -> u32 {
    return subgroupMax(end);
}

fn accumulate_grads(li: u32, base: u32, contrib: bool, a: vec4<f32>, b: vec4<f32>, c: vec4<f32>, d: f32) {
    // Subgroup-uniform branch: most subgroups of a tile miss most splats, and skip the sums.
    if subgroupAny(contrib) {
        let sa = subgroupAdd(a);
        let sb = subgroupAdd(b);
        let sc = subgroupAdd(c);
        let sd = subgroupAdd(d);
        // The first active lane adds for the whole subgroup.
        if subgroupBroadcastFirst(li) == li {
            grad_add(base, sa.x); grad_add(base + 1u, sa.y); grad_add(base + 2u, sa.z); grad_add(base + 3u, sa.w);
            grad_add(base + 4u, sb.x); grad_add(base + 5u, sb.y); grad_add(base + 6u, sb.z); grad_add(base + 7u, sb.w);
            grad_add(base + 8u, sc.x); grad_add(base + 9u, sc.y); grad_add(base + 10u, sc.z); grad_add(base + 11u, sc.w);
            grad_add(base + 12u, sd);
        }
    }
}
";

const ACCUMULATE_PLAIN: &str = "
fn walk_end(end: u32) -> u32 {
    return end;
}

fn accumulate_grads(li: u32, base: u32, contrib: bool, a: vec4<f32>, b: vec4<f32>, c: vec4<f32>, d: f32) {
    if contrib {
        grad_add(base, a.x); grad_add(base + 1u, a.y); grad_add(base + 2u, a.z); grad_add(base + 3u, a.w);
        grad_add(base + 4u, b.x); grad_add(base + 5u, b.y); grad_add(base + 6u, b.z); grad_add(base + 7u, b.w);
        grad_add(base + 8u, c.x); grad_add(base + 9u, c.y); grad_add(base + 10u, c.z); grad_add(base + 11u, c.w);
        grad_add(base + 12u, d);
    }
}
";

/// One stage's WGSL source and whether it needs the float-add helper (which names the binding
/// `grad_atomic` that such a stage must declare).
pub struct ShaderSource {
    pub name: &'static str,
    pub source: &'static str,
    pub uses_float_add: bool,
}

impl ShaderSource {
    /// The full text handed to the compiler for this device.
    pub fn assemble(&self, caps: GpuCaps) -> String {
        let mut s = String::new();
        for (name, value) in CONSTANTS {
            s.push_str(&format!("const {name}: u32 = {value}u;\n"));
        }
        s.push_str(COMMON);
        if self.uses_float_add {
            s.push_str(if caps.float_atomics {
                "alias GradAtomic = atomic<f32>;\nfn grad_add(i: u32, v: f32) { atomicAdd(&grad_atomic[i], v); }\n"
            } else {
                // No float atomics: retry a compare-exchange on the bit pattern until no other
                // invocation wrote in between.
                "alias GradAtomic = atomic<u32>;\nfn grad_add(i: u32, v: f32) {\n  var old = atomicLoad(&grad_atomic[i]);\n  loop {\n    let r = atomicCompareExchangeWeak(&grad_atomic[i], old, bitcast<u32>(bitcast<f32>(old) + v));\n    if r.exchanged { break; }\n    old = r.old_value;\n  }\n}\n"
            });
        }
        if self.uses_float_add {
            s.push_str(if caps.subgroups {
                ACCUMULATE_SUBGROUP
            } else {
                ACCUMULATE_PLAIN
            });
        }
        if caps.params_in_storage {
            s.push_str(&self.source.replace("var<uniform>", "var<storage, read>"));
        } else {
            s.push_str(self.source);
        }
        s
    }

    /// Compiles the stage and builds its compute pipeline (layout derived from the shader).
    pub fn pipeline(&self, ctx: &GpuContext, entry: &str) -> wgpu::ComputePipeline {
        let module = ctx
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(self.name),
                source: wgpu::ShaderSource::Wgsl(self.assemble(ctx.caps).into()),
            });
        ctx.device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(self.name),
                layout: None,
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
    }
}
