// Start and end of each tile's run in the tile-sorted intersection list (tiles with no
// intersection keep the zeroed [0, 0) the host cleared).

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var<storage, read> isect_tiles: array<u32>;
@group(0) @binding(2) var<storage, read_write> tile_ranges: array<vec2<u32>>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WORKGROUP_SIZE;
    let n = frame.num_isect;
    if i >= n {
        return;
    }
    let tile = isect_tiles[i];
    if i == 0u || isect_tiles[i - 1u] != tile {
        tile_ranges[tile].x = i;
    }
    if i + 1u == n || isect_tiles[i + 1u] != tile {
        tile_ranges[tile].y = i + 1u;
    }
}
