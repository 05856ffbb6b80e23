// Glue between projection and the two sorts: depth keys for the per-Gaussian depth sort
// (culled Gaussians get the largest key so they sort last and emit nothing), the tile counts
// gathered into depth order, and the intersection emission in depth order, which makes a
// stable sort by tile id alone leave every tile's list front to back.

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var<storage, read> projected: array<Projected>;
@group(0) @binding(2) var<storage, read> tiles_hit: array<u32>;
@group(0) @binding(3) var<storage, read_write> keys: array<u32>;
@group(0) @binding(4) var<storage, read_write> vals: array<u32>;

fn linear_id(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WORKGROUP_SIZE;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn depth_keys(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let g = linear_id(gid, nwg);
    if g >= frame.num_gaussians {
        return;
    }
    // Positive floats order like their bit patterns; depth > near > 0 for every visible one.
    keys[g] = select(0xffffffffu, bitcast<u32>(projected[g].xy_opac_depth.w), tiles_hit[g] > 0u);
    vals[g] = g;
}
