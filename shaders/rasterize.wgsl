// Tiled forward compositing, one workgroup per 16x16 tile, one thread per pixel: the tile's
// depth-sorted Gaussians are staged through shared memory in batches of TILE_PIXELS, each
// pixel composites front to back (gsplat's classic rules: 1/255 alpha cutoff, 0.999 clamp,
// stop before T drops to 1e-4), and the whole tile stops once every pixel is done. Writes per
// pixel [r, g, b, expected depth] and [normal, alpha], and for the backward pass the final
// transmittance and the end of the contributing run.

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var<storage, read> tile_ranges: array<vec2<u32>>;
@group(0) @binding(2) var<storage, read> isect_gaussians: array<u32>;
@group(0) @binding(3) var<storage, read> projected: array<Projected>;
@group(0) @binding(4) var<storage, read_write> image: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> raster_state: array<vec2<u32>>;

// 13 floats per Gaussian in 3.25 vec4 slots keeps a batch at 13 KB, under WebGPU's 16 KB.
var<workgroup> s_xy_opac: array<vec4<f32>, TILE_PIXELS>;
var<workgroup> s_conic_nx: array<vec4<f32>, TILE_PIXELS>;
var<workgroup> s_color_ny: array<vec4<f32>, TILE_PIXELS>;
var<workgroup> s_nz: array<f32, TILE_PIXELS>;
var<workgroup> s_done: atomic<u32>;

@compute @workgroup_size(TILE_SIZE, TILE_SIZE, 1)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let ty = wid.y + frame.tile_row0;
    let tile = ty * frame.tiles_x + wid.x;
    let px = wid.x * TILE_SIZE + lid.x;
    let py = ty * TILE_SIZE + lid.y;
    let inside = px < frame.width && py < frame.height;
    let pixel = pixel_centre(px, py);
    let range = tile_ranges[tile];

    if li == 0u {
        atomicStore(&s_done, 0u);
    }
    workgroupBarrier();
    var done = !inside;
    if done {
        atomicAdd(&s_done, 1u);
    }
    var t = 1.0;
    var rgb = vec3<f32>(0.0);
    var depth = 0.0;
    var normal = vec3<f32>(0.0);
    var end = range.x;

    let num_batches = (range.y - range.x + TILE_PIXELS - 1u) / TILE_PIXELS;
    for (var b = 0u; b < num_batches; b++) {
        // Also keeps the previous batch's shared data alive until every pixel used it.
        if workgroupUniformLoad(&s_done) >= TILE_PIXELS {
            break;
        }
        let start = range.x + b * TILE_PIXELS;
        let idx = start + li;
        if idx < range.y {
            let p = projected[isect_gaussians[idx]];
            s_xy_opac[li] = p.xy_opac_depth;
            s_conic_nx[li] = vec4<f32>(p.conic.xyz, p.normal.x);
            s_color_ny[li] = vec4<f32>(p.color.xyz, p.normal.y);
            s_nz[li] = p.normal.z;
        }
        workgroupBarrier();
        let count = min(TILE_PIXELS, range.y - start);
        for (var j = 0u; j < count && !done; j++) {
            let xo = s_xy_opac[j];
            let cn = s_conic_nx[j];
            let d = pixel - xo.xy;
            let sigma = 0.5 * (cn.x * d.x * d.x + cn.z * d.y * d.y) + cn.y * d.x * d.y;
            let alpha = min(ALPHA_MAX, xo.z * exp(-sigma));
            if sigma < 0.0 || alpha < ALPHA_MIN {
                continue;
            }
            let next_t = t * (1.0 - alpha);
            if next_t <= T_MIN {
                done = true;
                atomicAdd(&s_done, 1u);
                break;
            }
            let w = alpha * t;
            let cny = s_color_ny[j];
            rgb += w * cny.xyz;
            let nrm = vec3<f32>(cn.w, cny.w, s_nz[j]);
            depth += w * xo.w * plane_depth_ratio(frame, nrm, xo.xy, pixel);
            normal += w * nrm;
            t = next_t;
            end = start + j + 1u;
        }
    }
    if inside {
        let pix = py * frame.width + px;
        let a = 1.0 - t;
        image[2u * pix] = vec4<f32>(rgb, depth / max(a, 1e-10));
        image[2u * pix + 1u] = vec4<f32>(normal, a);
        raster_state[pix] = vec2<u32>(bitcast<u32>(t), end);
    }
}
