// Backward of the tiled compositing, one workgroup per tile, one thread per pixel: each pixel
// walks its contributing run back to front (T recovered by dividing out each alpha, starting
// from the stored final T), turns the upstream gradients of RGB, expected depth, normal and
// alpha into per-Gaussian gradients of the 2D mean, conic, opacity, colour, depth and normal,
// and adds them into `grad_atomic` (GRAD2D_STRIDE floats per Gaussian). With subgroups the
// pixels of a subgroup are summed first and one lane adds; `accumulate_grads` is supplied by
// the loader for the path this device takes, as is `walk_end` (the last splat a pixel, or with
// subgroups its whole subgroup, must visit).

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var<storage, read> tile_ranges: array<vec2<u32>>;
@group(0) @binding(2) var<storage, read> isect_gaussians: array<u32>;
@group(0) @binding(3) var<storage, read> projected: array<Projected>;
@group(0) @binding(4) var<storage, read> image: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> raster_state: array<vec2<u32>>;
@group(0) @binding(6) var<storage, read> upstream: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> grad_atomic: array<GradAtomic>;

var<workgroup> s_xy_opac: array<vec4<f32>, TILE_PIXELS>;
var<workgroup> s_conic_nx: array<vec4<f32>, TILE_PIXELS>;
var<workgroup> s_color_ny: array<vec4<f32>, TILE_PIXELS>;
var<workgroup> s_nz: array<f32, TILE_PIXELS>;
var<workgroup> s_id: array<u32, TILE_PIXELS>;
var<workgroup> s_max_end: atomic<u32>;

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
    let pix = select(0u, py * frame.width + px, inside);

    var t_final = 1.0;
    var end = range.x;
    var v_rgb = vec3<f32>(0.0);
    var v_dsum = 0.0;
    var v_n = vec3<f32>(0.0);
    var v_a = 0.0;
    if inside {
        let st = raster_state[pix];
        t_final = bitcast<f32>(st.x);
        end = st.y;
        let u0 = upstream[2u * pix];
        let u1 = upstream[2u * pix + 1u];
        let a_out = image[2u * pix + 1u].w;
        let ed = image[2u * pix].w;
        v_rgb = u0.xyz;
        v_n = u1.xyz;
        // Expected depth = (sum w z) / max(alpha, 1e-10): split its gradient into the sum and
        // the alpha it is divided by.
        v_dsum = u0.w / max(a_out, 1e-10);
        v_a = u1.w;
        if a_out > 1e-10 {
            v_a -= u0.w * ed / a_out;
        }
    }
    if li == 0u {
        atomicStore(&s_max_end, 0u);
    }
    workgroupBarrier();
    atomicMax(&s_max_end, end);
    let max_end = workgroupUniformLoad(&s_max_end);

    let loop_end = walk_end(end);
    var t = t_final;
    var acc_rgb = vec3<f32>(0.0);
    var acc_d = 0.0;
    var acc_n = vec3<f32>(0.0);
    var batch_end = max_end;
    while batch_end > range.x {
        let batch_start = select(range.x, batch_end - TILE_PIXELS, batch_end - range.x > TILE_PIXELS);
        workgroupBarrier();
        let idx = batch_start + li;
        if idx < batch_end {
            let g = isect_gaussians[idx];
            let p = projected[g];
            s_xy_opac[li] = p.xy_opac_depth;
            s_conic_nx[li] = vec4<f32>(p.conic.xyz, p.normal.x);
            s_color_ny[li] = vec4<f32>(p.color.xyz, p.normal.y);
            s_nz[li] = p.normal.z;
            s_id[li] = g;
        }
        workgroupBarrier();
        // Splats past every end in this subgroup (or this pixel) are skipped, not walked.
        let count = select(0u, min(batch_end, loop_end) - batch_start, loop_end > batch_start);
        for (var jj = 0u; jj < count; jj++) {
            let j = count - 1u - jj;
            var contrib = false;
            var g0 = vec4<f32>(0.0);
            var g1 = vec4<f32>(0.0);
            var g2 = vec4<f32>(0.0);
            var g3 = 0.0;
            if batch_start + j < end {
                let xo = s_xy_opac[j];
                let cn = s_conic_nx[j];
                let d = pixel - xo.xy;
                let sigma = 0.5 * (cn.x * d.x * d.x + cn.z * d.y * d.y) + cn.y * d.x * d.y;
                let gauss = exp(-sigma);
                let raw_alpha = xo.z * gauss;
                let alpha = min(ALPHA_MAX, raw_alpha);
                if sigma >= 0.0 && alpha >= ALPHA_MIN {
                    contrib = true;
                    let ra = 1.0 / (1.0 - alpha);
                    t *= ra;
                    let w = alpha * t;
                    let cny = s_color_ny[j];
                    let color = cny.xyz;
                    let nrm = vec3<f32>(cn.w, cny.w, s_nz[j]);
                    // The plane-depth ratio is a constant here (DepthMode::Plane).
                    let ratio = plane_depth_ratio(frame, nrm, xo.xy, pixel);
                    let zd = xo.w * ratio;
                    var v_alpha = dot(color * t - acc_rgb * ra, v_rgb);
                    v_alpha += (zd * t - acc_d * ra) * v_dsum;
                    v_alpha += dot(nrm * t - acc_n * ra, v_n);
                    v_alpha += t_final * ra * v_a;
                    acc_rgb += w * color;
                    acc_d += w * zd;
                    acc_n += w * nrm;
                    var v_opac = 0.0;
                    var v_conic = vec3<f32>(0.0);
                    var v_xy = vec2<f32>(0.0);
                    if raw_alpha <= ALPHA_MAX {
                        v_opac = gauss * v_alpha;
                        let v_sigma = -alpha * v_alpha;
                        v_conic = v_sigma * vec3<f32>(0.5 * d.x * d.x, d.x * d.y, 0.5 * d.y * d.y);
                        // d = pixel - mean, so d(sigma)/d(mean) is minus d(sigma)/d(d).
                        v_xy = -v_sigma * vec2<f32>(cn.x * d.x + cn.y * d.y, cn.y * d.x + cn.z * d.y);
                    }
                    let v_color = w * v_rgb;
                    let v_nrm = w * v_n;
                    g0 = vec4<f32>(v_xy, v_conic.xy);
                    g1 = vec4<f32>(v_conic.z, v_opac, v_color.xy);
                    g2 = vec4<f32>(v_color.z, w * v_dsum * ratio, v_nrm.xy);
                    g3 = v_nrm.z;
                }
            }
            accumulate_grads(li, s_id[j] * GRAD2D_STRIDE, contrib, g0, g1, g2, g3);
        }
        batch_end = batch_start;
    }
}
