// Tile counts in depth order (to be scanned into emission offsets) and the emission of one
// (tile id, Gaussian id) pair per touched tile, walking Gaussians front to back.

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var<storage, read> projected: array<Projected>;
@group(0) @binding(2) var<storage, read> tiles_hit: array<u32>;
@group(0) @binding(3) var<storage, read> global_from_depth_rank: array<u32>;
@group(0) @binding(4) var<storage, read_write> hits_in_depth_order: array<u32>;
@group(0) @binding(5) var<storage, read_write> isect_tiles: array<u32>;
@group(0) @binding(6) var<storage, read_write> isect_gaussians: array<u32>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn gather_counts(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = gid.x + gid.y * nwg.x * WORKGROUP_SIZE;
    if r < frame.num_gaussians {
        hits_in_depth_order[r] = tiles_hit[global_from_depth_rank[r]];
    } else if r == frame.num_gaussians {
        hits_in_depth_order[r] = 0u;
    }
}

// `hits_in_depth_order` now holds the exclusive scan: each rank's first output slot.
@compute @workgroup_size(WORKGROUP_SIZE)
fn emit(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = gid.x + gid.y * nwg.x * WORKGROUP_SIZE;
    if r >= frame.num_gaussians {
        return;
    }
    let g = global_from_depth_rank[r];
    if tiles_hit[g] == 0u {
        return;
    }
    let rect = tile_rect(projected[g], frame);
    var slot = hits_in_depth_order[r];
    for (var ty = rect.y; ty < rect.w; ty++) {
        for (var tx = rect.x; tx < rect.z; tx++) {
            isect_tiles[slot] = ty * frame.tiles_x + tx;
            isect_gaussians[slot] = g;
            slot++;
        }
    }
}
