// L_rgb = (1 - lambda) L1 + lambda (1 - SSIM) on the GPU, value and gradient (the CPU
// reference is `train::image_loss::rgb_loss`; both use 3DGS's 11x11 Gaussian window with zero
// padding). The window is separable and its zero-padded convolution is its own adjoint, so the
// work is four passes over the pixels, one thread each:
//   moments_h  horizontal blur of x, y, x^2, y^2, xy per channel        -> scratch (5 per pixel)
//   ssim_v     vertical blur, SSIM and its three gradient maps; per-workgroup sums of SSIM and
//              |x - y| for the loss value                               -> maps, partials
//   maps_h     horizontal blur of the gradient maps                     -> scratch (3 per pixel)
//   grad_v     vertical blur, then dL/dx into the RGB of `upstream`, leaving the rest of it
// x is the rendered colour (the first three channels of the rasterizer's image, two vec4 per
// pixel), y the target (three floats per pixel). Each pixel's loss is weighted by `weights`
// (all ones unless the loss is restricted to some pixels; `inv_count` is then 1 / (3 sum)):
// the weight scales the pixel's L1 term and its SSIM's gradient maps before their blur.

struct Params {
    width: u32,
    height: u32,
    ssim_weight: f32,
    // 1 / (3 * sum of the pixel weights): the weighted mean over pixels and channels.
    inv_count: f32,
    // The 11 normalised window weights (the CPU reference's f32 values).
    window: array<vec4<f32>, 3>,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> image: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> target_rgb: array<f32>;
@group(0) @binding(3) var<storage, read_write> scratch: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> maps: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> upstream: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> partials: array<vec2<f32>>;
@group(0) @binding(7) var<storage, read> weights: array<f32>;

const RADIUS: i32 = 5;
const C1: f32 = 0.0001;
const C2: f32 = 0.0009;

var<workgroup> s_sums: array<vec2<f32>, WORKGROUP_SIZE>;

fn weight(i: i32) -> f32 {
    let k = u32(i + RADIUS);
    return params.window[k / 4u][k % 4u];
}

fn rendered(p: u32) -> vec3<f32> {
    return image[2u * p].xyz;
}

fn target_at(p: u32) -> vec3<f32> {
    return vec3<f32>(target_rgb[3u * p], target_rgb[3u * p + 1u], target_rgb[3u * p + 2u]);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn moments_h(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let p = linear_index(wid, nwg, li);
    if p >= params.width * params.height {
        return;
    }
    let x0 = i32(p % params.width);
    let row = p - u32(x0);
    var mx = vec3<f32>(0.0);
    var my = vec3<f32>(0.0);
    var exx = vec3<f32>(0.0);
    var eyy = vec3<f32>(0.0);
    var exy = vec3<f32>(0.0);
    for (var i = -RADIUS; i <= RADIUS; i++) {
        let xx = x0 + i;
        if xx >= 0 && xx < i32(params.width) {
            let q = row + u32(xx);
            let k = weight(i);
            let a = rendered(q);
            let b = target_at(q);
            mx += k * a;
            my += k * b;
            exx += k * a * a;
            eyy += k * b * b;
            exy += k * a * b;
        }
    }
    scratch[5u * p] = vec4<f32>(mx, 0.0);
    scratch[5u * p + 1u] = vec4<f32>(my, 0.0);
    scratch[5u * p + 2u] = vec4<f32>(exx, 0.0);
    scratch[5u * p + 3u] = vec4<f32>(eyy, 0.0);
    scratch[5u * p + 4u] = vec4<f32>(exy, 0.0);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn ssim_v(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let p = linear_index(wid, nwg, li);
    var sums = vec2<f32>(0.0);
    if p < params.width * params.height {
        let x0 = p % params.width;
        let y0 = i32(p / params.width);
        var m = array<vec3<f32>, 5>();
        for (var i = -RADIUS; i <= RADIUS; i++) {
            let yy = y0 + i;
            if yy >= 0 && yy < i32(params.height) {
                let q = u32(yy) * params.width + x0;
                let k = weight(i);
                for (var c = 0u; c < 5u; c++) {
                    m[c] += k * scratch[5u * q + c].xyz;
                }
            }
        }
        let ux = m[0];
        let uy = m[1];
        let sxx = m[2] - ux * ux;
        let syy = m[3] - uy * uy;
        let sxy = m[4] - ux * uy;
        let a1 = 2.0 * ux * uy + C1;
        let a2 = 2.0 * sxy + C2;
        let b1 = ux * ux + uy * uy + C1;
        let b2 = sxx + syy + C2;
        let s = a1 * a2 / (b1 * b2);
        let wt = weights[p];
        maps[3u * p] = vec4<f32>(wt * s * (2.0 * uy / a1 - 2.0 * uy / a2 - 2.0 * ux / b1 + 2.0 * ux / b2), 0.0);
        maps[3u * p + 1u] = vec4<f32>(wt * -s / b2, 0.0);
        maps[3u * p + 2u] = vec4<f32>(wt * 2.0 * s / a2, 0.0);
        let d = abs(rendered(p) - target_at(p));
        sums = wt * vec2<f32>(s.x + s.y + s.z, d.x + d.y + d.z);
    }
    // Every thread takes part in the reduction, inside the image or not.
    s_sums[li] = sums;
    for (var off = WORKGROUP_SIZE / 2u; off > 0u; off >>= 1u) {
        workgroupBarrier();
        if li < off {
            s_sums[li] += s_sums[li + off];
        }
    }
    if li == 0u {
        partials[wid.x + wid.y * nwg.x] = s_sums[0];
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn maps_h(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let p = linear_index(wid, nwg, li);
    if p >= params.width * params.height {
        return;
    }
    let x0 = i32(p % params.width);
    let row = p - u32(x0);
    var b = array<vec3<f32>, 3>();
    for (var i = -RADIUS; i <= RADIUS; i++) {
        let xx = x0 + i;
        if xx >= 0 && xx < i32(params.width) {
            let q = row + u32(xx);
            let k = weight(i);
            for (var c = 0u; c < 3u; c++) {
                b[c] += k * maps[3u * q + c].xyz;
            }
        }
    }
    for (var c = 0u; c < 3u; c++) {
        scratch[3u * p + c] = vec4<f32>(b[c], 0.0);
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn grad_v(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let p = linear_index(wid, nwg, li);
    if p >= params.width * params.height {
        return;
    }
    let x0 = p % params.width;
    let y0 = i32(p / params.width);
    var b = array<vec3<f32>, 3>();
    for (var i = -RADIUS; i <= RADIUS; i++) {
        let yy = y0 + i;
        if yy >= 0 && yy < i32(params.height) {
            let q = u32(yy) * params.width + x0;
            let k = weight(i);
            for (var c = 0u; c < 3u; c++) {
                b[c] += k * scratch[3u * q + c].xyz;
            }
        }
    }
    let x = rendered(p);
    let y = target_at(p);
    // d(SSIM)/dx per channel; D-SSIM = 1 - SSIM, so its gradient is minus this.
    let dssim = b[0] + 2.0 * x * b[1] + y * b[2];
    let lambda = params.ssim_weight;
    let g = params.inv_count * ((1.0 - lambda) * weights[p] * sign(x - y) - lambda * dssim);
    let keep = upstream[2u * p].w;
    upstream[2u * p] = vec4<f32>(g, keep);
}
