// Projection and culling, one thread per Gaussian: camera-space mean, 2D covariance with
// gsplat's clamped Jacobian and 0.3 blur, conic, radii out to where
// alpha falls under 1/255 (at most 3.33 sigma), view-dependent colour from
// SH, world normal, and the number of tiles touched. Also writes the extra element at index N
// (zero) so that the exclusive scan of `tiles_hit` ends with the intersection total.

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var<storage, read> means: array<f32>;
@group(0) @binding(2) var<storage, read> quats: array<f32>;
@group(0) @binding(3) var<storage, read> log_scales: array<f32>;
@group(0) @binding(4) var<storage, read> logit_opacities: array<f32>;
@group(0) @binding(5) var<storage, read> sh: array<f32>;
@group(0) @binding(6) var<storage, read> feature_normals: array<f32>;
@group(0) @binding(7) var<storage, read_write> projected: array<Projected>;
@group(0) @binding(8) var<storage, read_write> tiles_hit: array<u32>;

fn not_finite(v: f32) -> bool {
    // Bit test instead of v != v, which fast-math compilers may fold away.
    return (bitcast<u32>(v) & 0x7f800000u) == 0x7f800000u;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let g = gid.x + gid.y * nwg.x * WORKGROUP_SIZE;
    if g > frame.num_gaussians {
        return;
    }
    tiles_hit[g] = 0u;
    if g == frame.num_gaussians {
        return;
    }
    var out: Projected;
    out.conic = vec4<f32>(0.0);
    out.color = vec4<f32>(0.0);
    projected[g] = out;

    let mean = vec3<f32>(means[3u * g], means[3u * g + 1u], means[3u * g + 2u]);
    let q = vec4<f32>(quats[4u * g], quats[4u * g + 1u], quats[4u * g + 2u], quats[4u * g + 3u]);
    let ls = vec3<f32>(log_scales[3u * g], log_scales[3u * g + 1u], log_scales[3u * g + 2u]);
    let s = exp(ls);
    let opacity = sigmoid(logit_opacities[g]);
    let qq = dot(q, q);
    // NaN or degenerate input (zero quaternion, zero or infinite scale): culled, so it can
    // never poison a pixel.
    var bad = not_finite(qq) || qq < 1e-20 || not_finite(opacity);
    for (var i = 0u; i < 3u; i++) {
        bad = bad || not_finite(mean[i]) || not_finite(s[i]) || s[i] <= 0.0;
    }
    if bad {
        return;
    }
    let rot_v = view_rotation(frame);
    let t = rot_v * mean + frame.viewmat[3].xyz;
    if t.z <= frame.near || t.z >= frame.far {
        return;
    }
    let qn = q * inverseSqrt(qq);
    let r = quat_to_rotmat(qn);
    let m = mat3x3<f32>(r[0] * s.x, r[1] * s.y, r[2] * s.z);
    let sigma_c = rot_v * (m * transpose(m)) * transpose(rot_v);

    let tan_fovx = 0.5 * f32(frame.width) / frame.fx;
    let tan_fovy = 0.5 * f32(frame.height) / frame.fy;
    let lim_x_pos = (f32(frame.width) - frame.cx) / frame.fx + 0.3 * tan_fovx;
    let lim_x_neg = frame.cx / frame.fx + 0.3 * tan_fovx;
    let lim_y_pos = (f32(frame.height) - frame.cy) / frame.fy + 0.3 * tan_fovy;
    let lim_y_neg = frame.cy / frame.fy + 0.3 * tan_fovy;
    let rz = 1.0 / t.z;
    let tx = t.z * clamp(t.x * rz, -lim_x_neg, lim_x_pos);
    let ty = t.z * clamp(t.y * rz, -lim_y_neg, lim_y_pos);
    let j = mat3x2<f32>(
        vec2<f32>(frame.fx * rz, 0.0),
        vec2<f32>(0.0, frame.fy * rz),
        vec2<f32>(-frame.fx * tx * rz * rz, -frame.fy * ty * rz * rz),
    );
    let cov = j * sigma_c * transpose(j);
    let c00 = cov[0][0] + BLUR;
    let c11 = cov[1][1] + BLUR;
    let c01 = cov[1][0];
    let det = max(c00 * c11 - c01 * c01, 1e-10);
    let xy = vec2<f32>(frame.fx * t.x * rz + frame.cx, frame.fy * t.y * rz + frame.cy);
    // Past k sigmas, alpha = opacity exp(-k^2 / 2) is under ALPHA_MIN and the compositor skips
    // the splat, so bounds from the opacity drop only tile keys that shade no pixel (gsplat's
    // 3.33 is k at opacity 1). Under ALPHA_MIN everywhere: no tile at all.
    let k = min(3.33, sqrt(2.0 * log(max(opacity / ALPHA_MIN, 1.0))));
    if k <= 0.0 {
        return;
    }
    let radius = ceil(k * sqrt(vec2<f32>(c00, c11)));
    if xy.x + radius.x <= 0.0 || xy.x - radius.x >= f32(frame.width) || xy.y + radius.y <= 0.0
        || xy.y - radius.y >= f32(frame.height) {
        return;
    }

    // View-dependent colour.
    let dir = normalize(mean - frame.cam_pos.xyz);
    let basis = sh_basis(dir);
    let nk = (frame.sh_degree + 1u) * (frame.sh_degree + 1u);
    var rgb = vec3<f32>(0.5);
    let base = g * frame.sh_coeffs * 3u;
    for (var k = 0u; k < nk; k++) {
        rgb += basis[k] * vec3<f32>(sh[base + 3u * k], sh[base + 3u * k + 1u], sh[base + 3u * k + 2u]);
    }
    rgb = max(rgb, vec3<f32>(0.0));

    // World normal: the shortest axis, flipped toward the camera.
    var axis = 0u;
    if s.y < s[axis] {
        axis = 1u;
    }
    if s.z < s[axis] {
        axis = 2u;
    }
    var n = r[axis];
    if dot(n, frame.cam_pos.xyz - mean) < 0.0 {
        n = -n;
    }
    if frame.normal_feature != 0u {
        n = vec3<f32>(feature_normals[3u * g], feature_normals[3u * g + 1u], feature_normals[3u * g + 2u]);
    }

    out.xy_opac_depth = vec4<f32>(xy, opacity, t.z);
    out.conic = vec4<f32>(c11 / det, -c01 / det, c00 / det, radius.x);
    out.color = vec4<f32>(rgb, radius.y);
    out.normal = vec4<f32>(n, f32(axis));
    projected[g] = out;
    let rect = tile_rect(out, frame);
    tiles_hit[g] = (rect.z - rect.x) * (rect.w - rect.y);
}
