// Shared by every splat stage (the loader prepends it after the generated constants): the
// per-frame uniform, the projected-Gaussian record, and the math that both the forward and the
// backward projection need. Stage files declare their own bindings.

// Mirrors `splat::kernels::FrameUniform` field by field (checked by its tests).
struct Frame {
    // World-to-camera, column-major (glam layout).
    viewmat: mat4x4<f32>,
    // Camera centre in world coordinates (xyz).
    cam_pos: vec4<f32>,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    width: u32,
    height: u32,
    tiles_x: u32,
    tiles_y: u32,
    num_gaussians: u32,
    sh_degree: u32,
    // Coefficients stored per Gaussian and channel ((max degree + 1)^2).
    sh_coeffs: u32,
    // 1: normals are read from `feature_normals` (oracle test mode); 0: shortest axis.
    normal_feature: u32,
    near: f32,
    far: f32,
    num_isect: u32,
    // First row of tiles of this dispatch of a tile pass (the passes may run in row chunks).
    tile_row0: u32,
    // 1: a Gaussian's depth at a pixel is where the pixel's ray meets its plane (DepthMode).
    plane_depth: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// The pixel convention (as `model::geometry::pixel_centre` on the CPU): pixel (x, y) covers
// [x, x+1) x [y, y+1) and is sampled at its centre.
fn pixel_centre(x: u32, y: u32) -> vec2<f32> {
    return vec2<f32>(f32(x) + 0.5, f32(y) + 0.5);
}

// The factor that turns a Gaussian's centre depth into its depth at `pixel` (1 unless
// plane_depth): the ray through the pixel meets the plane through the centre across the world
// normal `n` at (n.m / n.r) times the centre's z, with m and r the centre's and the pixel's
// rays at z = 1. Clamped so that a grazing splat cannot throw the depth far.
// Takes the frame as an argument: not every stage that includes this file binds it.
fn plane_depth_ratio(f: Frame, n: vec3<f32>, mean_px: vec2<f32>, pixel: vec2<f32>) -> f32 {
    if f.plane_depth == 0u {
        return 1.0;
    }
    let rot = mat3x3<f32>(f.viewmat[0].xyz, f.viewmat[1].xyz, f.viewmat[2].xyz);
    let nc = rot * n;
    let m = vec3<f32>((mean_px.x - f.cx) / f.fx, (mean_px.y - f.cy) / f.fy, 1.0);
    let r = vec3<f32>((pixel.x - f.cx) / f.fx, (pixel.y - f.cy) / f.fy, 1.0);
    let den = dot(nc, r);
    if abs(den) < 1e-6 {
        return 1.0;
    }
    return clamp(dot(nc, m) / den, 0.5, 2.0);
}

// One projected Gaussian (64 bytes). A culled Gaussian has radius 0 in conic.w and color.w.
struct Projected {
    // Pixel position, opacity (after sigmoid), camera z.
    xy_opac_depth: vec4<f32>,
    // Inverse blurred 2D covariance [a, b, c] and the x radius in pixels.
    conic: vec4<f32>,
    // Clamped RGB and the y radius in pixels.
    color: vec4<f32>,
    // World normal (shortest axis toward the camera, or the feature), index of that axis.
    normal: vec4<f32>,
}

const BLUR: f32 = 0.3;
const ALPHA_MAX: f32 = 0.999;
const ALPHA_MIN: f32 = 0.00392156862745098; // 1/255
const T_MIN: f32 = 0.0001;

// Columns of the rotation of a normalised (w, x, y, z) quaternion.
fn quat_to_rotmat(q: vec4<f32>) -> mat3x3<f32> {
    let w = q.x;
    let x = q.y;
    let y = q.z;
    let z = q.w;
    return mat3x3<f32>(
        vec3<f32>(1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)),
        vec3<f32>(2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + w * x)),
        vec3<f32>(2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)),
    );
}

fn view_rotation(f: Frame) -> mat3x3<f32> {
    return mat3x3<f32>(f.viewmat[0].xyz, f.viewmat[1].xyz, f.viewmat[2].xyz);
}

// The tile rectangle [min, max) a projected Gaussian touches, as gsplat's isect_tiles computes it.
fn tile_rect(p: Projected, f: Frame) -> vec4<u32> {
    let r = vec2<f32>(p.conic.w, p.color.w);
    let xy = p.xy_opac_depth.xy;
    let ts = f32(TILE_SIZE);
    let lo = clamp(floor((xy - r) / ts), vec2<f32>(0.0), vec2<f32>(f32(f.tiles_x), f32(f.tiles_y)));
    let hi = clamp(ceil((xy + r) / ts), vec2<f32>(0.0), vec2<f32>(f32(f.tiles_x), f32(f.tiles_y)));
    return vec4<u32>(vec2<u32>(lo), vec2<u32>(hi));
}

// Real spherical-harmonic basis of degree <= 3 (3DGS / gsplat signs) for a unit direction.
fn sh_basis(d: vec3<f32>) -> array<f32, 16> {
    let x = d.x;
    let y = d.y;
    let z = d.z;
    let xx = x * x;
    let yy = y * y;
    let zz = z * z;
    var b: array<f32, 16>;
    b[0] = 0.28209479177387814;
    b[1] = -0.4886025119029199 * y;
    b[2] = 0.4886025119029199 * z;
    b[3] = -0.4886025119029199 * x;
    b[4] = 1.0925484305920792 * x * y;
    b[5] = -1.0925484305920792 * y * z;
    b[6] = 0.31539156525252005 * (2.0 * zz - xx - yy);
    b[7] = -1.0925484305920792 * x * z;
    b[8] = 0.5462742152960396 * (xx - yy);
    b[9] = -0.5900435899266435 * y * (3.0 * xx - yy);
    b[10] = 2.890611442640554 * x * y * z;
    b[11] = -0.4570457994644658 * y * (4.0 * zz - xx - yy);
    b[12] = 0.3731763325901154 * z * (2.0 * zz - 3.0 * xx - 3.0 * yy);
    b[13] = -0.4570457994644658 * x * (4.0 * zz - xx - yy);
    b[14] = 1.445305721320277 * z * (xx - yy);
    b[15] = -0.5900435899266435 * x * (xx - 3.0 * yy);
    return b;
}

// d(basis k)/d(direction) for the same basis.
fn sh_basis_grad(d: vec3<f32>, k: u32) -> vec3<f32> {
    let x = d.x;
    let y = d.y;
    let z = d.z;
    let xx = x * x;
    let yy = y * y;
    let zz = z * z;
    switch k {
        case 1u: { return vec3<f32>(0.0, -0.4886025119029199, 0.0); }
        case 2u: { return vec3<f32>(0.0, 0.0, 0.4886025119029199); }
        case 3u: { return vec3<f32>(-0.4886025119029199, 0.0, 0.0); }
        case 4u: { return 1.0925484305920792 * vec3<f32>(y, x, 0.0); }
        case 5u: { return -1.0925484305920792 * vec3<f32>(0.0, z, y); }
        case 6u: { return 0.31539156525252005 * vec3<f32>(-2.0 * x, -2.0 * y, 4.0 * z); }
        case 7u: { return -1.0925484305920792 * vec3<f32>(z, 0.0, x); }
        case 8u: { return 0.5462742152960396 * vec3<f32>(2.0 * x, -2.0 * y, 0.0); }
        case 9u: { return -0.5900435899266435 * vec3<f32>(6.0 * x * y, 3.0 * xx - 3.0 * yy, 0.0); }
        case 10u: { return 2.890611442640554 * vec3<f32>(y * z, x * z, x * y); }
        case 11u: { return -0.4570457994644658 * vec3<f32>(-2.0 * x * y, 4.0 * zz - xx - 3.0 * yy, 8.0 * y * z); }
        case 12u: { return 0.3731763325901154 * vec3<f32>(-6.0 * x * z, -6.0 * y * z, 6.0 * zz - 3.0 * xx - 3.0 * yy); }
        case 13u: { return -0.4570457994644658 * vec3<f32>(4.0 * zz - 3.0 * xx - yy, -2.0 * x * y, 8.0 * x * z); }
        case 14u: { return 1.445305721320277 * vec3<f32>(2.0 * x * z, -2.0 * y * z, xx - yy); }
        case 15u: { return -0.5900435899266435 * vec3<f32>(3.0 * xx - 3.0 * yy, -6.0 * x * y, 0.0); }
        default: { return vec3<f32>(0.0); }
    }
}

// Index of an invocation of a one-dimensional WORKGROUP_SIZE kernel whose workgroups were
// folded into a second grid dimension (`gpu::grid`).
fn linear_index(wid: vec3<u32>, nwg: vec3<u32>, li: u32) -> u32 {
    return (wid.x + wid.y * nwg.x) * WORKGROUP_SIZE + li;
}

fn sigmoid(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}
