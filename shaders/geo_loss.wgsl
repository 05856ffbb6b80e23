// L_geo (paper Eq. 3) on the GPU: the same loss as the CPU reference `train::geo::geo_loss`,
// on the rasterizer's image buffer (two vec4 per pixel: RGB + depth, normal + alpha).
//   residuals  per pixel: is the pixel's plane in front (and the pixel rendered), its
//              |D - D_pi| as f32 bits (monotone as u32 for non-negative floats), and a
//              per-plane histogram of the top 8 bits below the sign
//   select     one thread per plane: the histogram bin that holds the plane's median (the
//              element of rank count/2, as the CPU's select_nth), clearing the row
//   refine     per pixel: histogram of the next 8 bits among the pixels still in the running
//   loss       per pixel: Huber L1 on depth and normal, gradients into `upstream` (depth in the
//              first vec4's w, normal and alpha in the second; RGB is left to L_rgb), the
//              plane's gradient for inliers by float atomics, and the sums of the loss terms
// Three 8-bit levels (bits 30..7) leave the median known to 2^-16 of itself, far finer than the
// outlier factor it is multiplied by.

struct Params {
    // Camera-to-world rotation (columns, xyz) and the camera centre (the three w).
    rot0: vec4<f32>,
    rot1: vec4<f32>,
    rot2: vec4<f32>,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    width: u32,
    height: u32,
    num_planes: u32,
    // The lowest bit of this level's 8-bit digit (23, 15, 7).
    shift: u32,
    depth_weight: f32,
    normal_weight: f32,
    outlier_factor: f32,
    outlier_floor: f32,
    huber_depth: f32,
    huber_normal: f32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> image: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> labels: array<i32>;
// Per plane: world normal (xyz) and the camera centre's signed distance n . C + d (w).
@group(0) @binding(3) var<storage, read> planes: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> residual: array<u32>;
@group(0) @binding(5) var<storage, read_write> hist: array<atomic<u32>>;
// Per plane: digits chosen so far, rank still to find among them, pixel count.
@group(0) @binding(6) var<storage, read_write> sel: array<vec4<u32>>;
@group(0) @binding(7) var<storage, read_write> upstream: array<vec4<f32>>;
// 4 floats per plane (dL/dn, dL/dd), then the sums: loss, |dD|, |dN|_1, outliers, pixels.
@group(0) @binding(8) var<storage, read_write> grad_atomic: array<GradAtomic>;

const INVALID: u32 = 0xffffffffu;
const BINS: u32 = 256u;
const FIRST_SHIFT: u32 = 23u;

var<workgroup> s_sums: array<vec4<f32>, WORKGROUP_SIZE>;
var<workgroup> s_count: array<f32, WORKGROUP_SIZE>;
var<workgroup> s_total: f32;


// World ray through the pixel centre, with camera z = 1.
fn ray(p: u32) -> vec3<f32> {
    let q = pixel_centre(p % params.width, p / params.width);
    let rc = vec3<f32>((q.x - params.cx) / params.fx, (q.y - params.cy) / params.fy, 1.0);
    return rc.x * params.rot0.xyz + rc.y * params.rot1.xyz + rc.z * params.rot2.xyz;
}

// Distance along the ray to the plane (camera z), or a negative number when the plane is
// behind or parallel.
fn plane_depth(plane: vec4<f32>, r: vec3<f32>) -> f32 {
    let den = dot(plane.xyz, r);
    if abs(den) <= 1e-9 {
        return -1.0;
    }
    return -plane.w / den;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn residuals(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let p = linear_index(wid, nwg, li);
    if p >= params.width * params.height {
        return;
    }
    var bits = INVALID;
    let label = labels[p];
    if label >= 0 && u32(label) < params.num_planes {
        let t = plane_depth(planes[label], ray(p));
        let alpha = image[2u * p + 1u].w;
        if t > 1e-3 && alpha > 0.05 {
            bits = bitcast<u32>(abs(image[2u * p].w - t));
            atomicAdd(&hist[u32(label) * BINS + ((bits >> FIRST_SHIFT) & 255u)], 1u);
        }
    }
    residual[p] = bits;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn refine(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let p = linear_index(wid, nwg, li);
    if p >= params.width * params.height {
        return;
    }
    let bits = residual[p];
    if bits == INVALID {
        return;
    }
    let plane = u32(labels[p]);
    let above = params.shift + 8u;
    if (bits >> above) == (sel[plane].x >> above) {
        atomicAdd(&hist[plane * BINS + ((bits >> params.shift) & 255u)], 1u);
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn select_digit(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let plane = linear_index(wid, nwg, li);
    if plane >= params.num_planes {
        return;
    }
    let row = plane * BINS;
    var state = sel[plane];
    if params.shift == FIRST_SHIFT {
        var count = 0u;
        for (var b = 0u; b < BINS; b++) {
            count += atomicLoad(&hist[row + b]);
        }
        state = vec4<u32>(0u, count / 2u, count, 0u);
    }
    var below = 0u;
    var chosen = 0u;
    var found = false;
    for (var b = 0u; b < BINS; b++) {
        let c = atomicLoad(&hist[row + b]);
        if !found && state.y < below + c {
            chosen = b;
            found = true;
        }
        if !found {
            below += c;
        }
        // The next level starts from an empty row.
        atomicStore(&hist[row + b], 0u);
    }
    if found {
        state.x |= chosen << params.shift;
        state.y -= below;
    }
    sel[plane] = state;
}

// The median of the plane's residuals (0 for a plane without pixels, as on the CPU).
fn median(plane: u32) -> f32 {
    let s = sel[plane];
    if s.z == 0u {
        return 0.0;
    }
    // The digits below the last level are unknown: take the middle of their range.
    return bitcast<f32>(s.x | 0x40u);
}

fn huber(r: f32, delta: f32) -> vec2<f32> {
    if abs(r) >= delta || delta <= 0.0 {
        return vec2<f32>(abs(r), select(-1.0, 1.0, r >= 0.0));
    }
    return vec2<f32>(0.5 * (r * r / delta + delta), r / delta);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn loss(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    if li == 0u {
        var total = 0u;
        for (var i = 0u; i < params.num_planes; i++) {
            total += sel[i].z;
        }
        s_total = f32(total);
    }
    let total = workgroupUniformLoad(&s_total);
    let inv = 1.0 / max(total, 1.0);
    let p = linear_index(wid, nwg, li);
    var sums = vec4<f32>(0.0);
    var count = 0.0;
    if p < params.width * params.height {
        var u0 = vec4<f32>(0.0);
        var u1 = vec4<f32>(0.0);
        if residual[p] != INVALID {
            let plane_id = u32(labels[p]);
            let plane = planes[plane_id];
            let r = ray(p);
            let den = dot(plane.xyz, r);
            let t = -plane.w / den;
            let px0 = image[2u * p];
            let px1 = image[2u * p + 1u];
            let dd = px0.w - t;
            let keep = abs(dd) <= max(params.outlier_factor * median(plane_id), params.outlier_floor * t);
            let hd = huber(dd, params.huber_depth);
            var sl = params.depth_weight * hd.x;
            u0.w = params.depth_weight * hd.y * inv;
            // dL/dD_pi = -lambda_d sign / N; dD_pi/dn = -X / (n . r), dD_pi/dd = -1 / (n . r).
            let g_dpi = -params.depth_weight * hd.y * inv;
            let x = vec3<f32>(params.rot0.w, params.rot1.w, params.rot2.w) + r * t;
            var g_n = g_dpi * (-x / den);
            let g_d = g_dpi * (-1.0 / den);
            let flip = select(-1.0, 1.0, den < 0.0);
            let npi = plane.xyz * flip;
            let alpha = px1.w;
            var sn = 0.0;
            var g_alpha = 0.0;
            for (var k = 0u; k < 3u; k++) {
                let nk = px1[k];
                let dn = nk / alpha - npi[k];
                sn += abs(dn);
                let hn = huber(dn, params.huber_normal);
                sl += params.normal_weight * hn.x;
                let s = hn.y * params.normal_weight * inv;
                u1[k] = s / alpha;
                g_alpha -= s * nk / (alpha * alpha);
                g_n[k] -= s * flip;
            }
            u1.w = g_alpha;
            if keep {
                let base = 4u * plane_id;
                grad_add(base, g_n.x);
                grad_add(base + 1u, g_n.y);
                grad_add(base + 2u, g_n.z);
                grad_add(base + 3u, g_d);
            }
            sums = vec4<f32>(sl, abs(dd), sn, select(1.0, 0.0, keep));
            count = 1.0;
        }
        // L_rgb fills the RGB of u0 afterwards; every other channel is L_geo's alone.
        upstream[2u * p] = u0;
        upstream[2u * p + 1u] = u1;
    }
    s_sums[li] = sums;
    s_count[li] = count;
    for (var off = WORKGROUP_SIZE / 2u; off > 0u; off >>= 1u) {
        workgroupBarrier();
        if li < off {
            s_sums[li] += s_sums[li + off];
            s_count[li] += s_count[li + off];
        }
    }
    if li == 0u && s_count[0] > 0.0 {
        let base = 4u * params.num_planes;
        grad_add(base, s_sums[0].x);
        grad_add(base + 1u, s_sums[0].y);
        grad_add(base + 2u, s_sums[0].z);
        grad_add(base + 3u, s_sums[0].w);
        grad_add(base + 4u, s_count[0]);
    }
}
