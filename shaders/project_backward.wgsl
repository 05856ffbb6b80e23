// Backward of the projection, one thread per Gaussian: takes the summed screen-space gradients
// the tile pass accumulated (2D mean, conic, opacity, colour, depth, normal) and applies the
// chain rule back to the parameters: means, quaternions (unnormalised w x y z), log scales,
// logit opacities and SH coefficients, including the normal's path into the rotation. Writes
// (not adds) every parameter gradient of the flat `grads` buffer (layout in `grad_offset`,
// mirrored by `splat::GradLayout`) and adds the 2D mean-gradient norm and a visit count to the
// densification statistics.

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var<storage, read> means: array<f32>;
@group(0) @binding(2) var<storage, read> quats: array<f32>;
@group(0) @binding(3) var<storage, read> log_scales: array<f32>;
@group(0) @binding(4) var<storage, read> sh: array<f32>;
@group(0) @binding(5) var<storage, read> projected: array<Projected>;
@group(0) @binding(6) var<storage, read> grad2d: array<f32>;
@group(0) @binding(7) var<storage, read_write> grads: array<f32>;
@group(0) @binding(8) var<storage, read_write> densify: array<f32>;

// Start of each parameter's section in `grads`, in floats: 0 means (3), 1 quats (4),
// 2 log scales (3), 3 logit opacities (1), 4 SH (3 per coefficient), 5 normals (3).
fn grad_offset(section: u32) -> u32 {
    let n = frame.num_gaussians;
    switch section {
        case 0u: { return 0u; }
        case 1u: { return 3u * n; }
        case 2u: { return 7u * n; }
        case 3u: { return 10u * n; }
        case 4u: { return 11u * n; }
        default: { return 11u * n + 3u * frame.sh_coeffs * n; }
    }
}

fn write3(section: u32, g: u32, v: vec3<f32>) {
    let o = grad_offset(section) + 3u * g;
    grads[o] = v.x;
    grads[o + 1u] = v.y;
    grads[o + 2u] = v.z;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let g = gid.x + gid.y * nwg.x * WORKGROUP_SIZE;
    if g >= frame.num_gaussians {
        return;
    }
    let p = projected[g];
    let sh_base = g * frame.sh_coeffs * 3u;
    let sh_out = grad_offset(4u) + sh_base;
    if p.conic.w == 0.0 {
        // Culled: every gradient is zero.
        write3(0u, g, vec3<f32>(0.0));
        write3(2u, g, vec3<f32>(0.0));
        write3(5u, g, vec3<f32>(0.0));
        for (var i = 0u; i < 4u; i++) {
            grads[grad_offset(1u) + 4u * g + i] = 0.0;
        }
        grads[grad_offset(3u) + g] = 0.0;
        for (var i = 0u; i < 3u * frame.sh_coeffs; i++) {
            grads[sh_out + i] = 0.0;
        }
        return;
    }
    let gb = g * GRAD2D_STRIDE;
    let v_xy = vec2<f32>(grad2d[gb], grad2d[gb + 1u]);
    let v_conic = vec3<f32>(grad2d[gb + 2u], grad2d[gb + 3u], grad2d[gb + 4u]);
    let v_opac = grad2d[gb + 5u];
    let v_color = vec3<f32>(grad2d[gb + 6u], grad2d[gb + 7u], grad2d[gb + 8u]);
    let v_depth = grad2d[gb + 9u];
    let v_normal = vec3<f32>(grad2d[gb + 10u], grad2d[gb + 11u], grad2d[gb + 12u]);

    let mean = vec3<f32>(means[3u * g], means[3u * g + 1u], means[3u * g + 2u]);
    let q = vec4<f32>(quats[4u * g], quats[4u * g + 1u], quats[4u * g + 2u], quats[4u * g + 3u]);
    let s = exp(vec3<f32>(log_scales[3u * g], log_scales[3u * g + 1u], log_scales[3u * g + 2u]));
    let qlen = length(q);
    let qn = q / qlen;
    let r = quat_to_rotmat(qn);
    let rot_v = view_rotation(frame);
    let t = rot_v * mean + frame.viewmat[3].xyz;
    let m = mat3x3<f32>(r[0] * s.x, r[1] * s.y, r[2] * s.z);
    let sigma_c = rot_v * (m * transpose(m)) * transpose(rot_v);

    // Colour: SH coefficients and the view direction.
    let dir_raw = mean - frame.cam_pos.xyz;
    let dir_len = length(dir_raw);
    let dir = dir_raw / dir_len;
    let basis = sh_basis(dir);
    let nk = (frame.sh_degree + 1u) * (frame.sh_degree + 1u);
    var raw = vec3<f32>(0.5);
    for (var k = 0u; k < nk; k++) {
        raw += basis[k] * vec3<f32>(sh[sh_base + 3u * k], sh[sh_base + 3u * k + 1u], sh[sh_base + 3u * k + 2u]);
    }
    // Clamped channels pass no gradient.
    let v_rgb = select(vec3<f32>(0.0), v_color, raw >= vec3<f32>(0.0));
    var v_dir = vec3<f32>(0.0);
    for (var k = 0u; k < frame.sh_coeffs; k++) {
        var vk = vec3<f32>(0.0);
        if k < nk {
            vk = basis[k] * v_rgb;
            let c = vec3<f32>(sh[sh_base + 3u * k], sh[sh_base + 3u * k + 1u], sh[sh_base + 3u * k + 2u]);
            v_dir += dot(c, v_rgb) * sh_basis_grad(dir, k);
        }
        grads[sh_out + 3u * k] = vk.x;
        grads[sh_out + 3u * k + 1u] = vk.y;
        grads[sh_out + 3u * k + 2u] = vk.z;
    }
    var v_mean = (v_dir - dir * dot(dir, v_dir)) / dir_len;

    // Opacity through the sigmoid.
    let o = p.xy_opac_depth.z;
    grads[grad_offset(3u) + g] = v_opac * o * (1.0 - o);

    // Camera-space mean: projection, depth, and the Jacobian in the 2D covariance.
    let rz = 1.0 / t.z;
    let rz2 = rz * rz;
    var v_t = vec3<f32>(frame.fx * rz * v_xy.x, frame.fy * rz * v_xy.y, v_depth - (frame.fx * t.x * v_xy.x + frame.fy * t.y * v_xy.y) * rz2);

    let a = p.conic.x;
    let b = p.conic.y;
    let c = p.conic.z;
    let conic_m = mat2x2<f32>(vec2<f32>(a, b), vec2<f32>(b, c));
    let v_conic_m = mat2x2<f32>(vec2<f32>(v_conic.x, 0.5 * v_conic.y), vec2<f32>(0.5 * v_conic.y, v_conic.z));
    let v_cov = -1.0 * (conic_m * v_conic_m * conic_m);

    let tan_fovx = 0.5 * f32(frame.width) / frame.fx;
    let tan_fovy = 0.5 * f32(frame.height) / frame.fy;
    let lim_x_pos = (f32(frame.width) - frame.cx) / frame.fx + 0.3 * tan_fovx;
    let lim_x_neg = frame.cx / frame.fx + 0.3 * tan_fovx;
    let lim_y_pos = (f32(frame.height) - frame.cy) / frame.fy + 0.3 * tan_fovy;
    let lim_y_neg = frame.cy / frame.fy + 0.3 * tan_fovy;
    let ux_raw = t.x * rz;
    let uy_raw = t.y * rz;
    let ux = clamp(ux_raw, -lim_x_neg, lim_x_pos);
    let uy = clamp(uy_raw, -lim_y_neg, lim_y_pos);
    let j = mat3x2<f32>(
        vec2<f32>(frame.fx * rz, 0.0),
        vec2<f32>(0.0, frame.fy * rz),
        vec2<f32>(-frame.fx * ux * rz, -frame.fy * uy * rz),
    );
    let v_sigma_c = transpose(j) * v_cov * j;
    let v_j = 2.0 * (v_cov * j * sigma_c);
    v_t.z += -frame.fx * rz2 * v_j[0][0] - frame.fy * rz2 * v_j[1][1];
    if ux_raw == ux {
        v_t.x += -frame.fx * rz2 * v_j[2][0];
        v_t.z += 2.0 * frame.fx * t.x * rz2 * rz * v_j[2][0];
    } else {
        v_t.z += frame.fx * ux * rz2 * v_j[2][0];
    }
    if uy_raw == uy {
        v_t.y += -frame.fy * rz2 * v_j[2][1];
        v_t.z += 2.0 * frame.fy * t.y * rz2 * rz * v_j[2][1];
    } else {
        v_t.z += frame.fy * uy * rz2 * v_j[2][1];
    }
    v_mean += transpose(rot_v) * v_t;
    write3(0u, g, v_mean);

    // World covariance R S S R^T.
    let v_sigma = transpose(rot_v) * v_sigma_c * rot_v;
    let v_m = 2.0 * (v_sigma * m);
    var v_r = mat3x3<f32>(v_m[0] * s.x, v_m[1] * s.y, v_m[2] * s.z);
    let v_s = vec3<f32>(dot(r[0], v_m[0]), dot(r[1], v_m[1]), dot(r[2], v_m[2]));
    write3(2u, g, v_s * s);

    // The normal: a feature of its own in the oracle mode, else the signed shortest axis.
    write3(5u, g, v_normal);
    if frame.normal_feature == 0u {
        let axis = u32(p.normal.w);
        let sign = select(-1.0, 1.0, dot(r[axis], frame.cam_pos.xyz - mean) >= 0.0);
        v_r[axis] += sign * v_normal;
    }

    // Rotation matrix to normalised quaternion (m[col][row]), then through the normalisation.
    let w = qn.x;
    let x = qn.y;
    let y = qn.z;
    let z = qn.w;
    let v00 = v_r[0][0];
    let v01 = v_r[1][0];
    let v02 = v_r[2][0];
    let v10 = v_r[0][1];
    let v11 = v_r[1][1];
    let v12 = v_r[2][1];
    let v20 = v_r[0][2];
    let v21 = v_r[1][2];
    let v22 = v_r[2][2];
    let v_qn = vec4<f32>(
        2.0 * (-z * v01 + y * v02 + z * v10 - x * v12 - y * v20 + x * v21),
        -4.0 * x * (v11 + v22) + 2.0 * y * (v01 + v10) + 2.0 * z * (v02 + v20) + 2.0 * w * (v21 - v12),
        -4.0 * y * (v00 + v22) + 2.0 * x * (v01 + v10) + 2.0 * w * (v02 - v20) + 2.0 * z * (v12 + v21),
        -4.0 * z * (v00 + v11) + 2.0 * w * (v10 - v01) + 2.0 * x * (v02 + v20) + 2.0 * y * (v12 + v21),
    );
    let v_q = (v_qn - qn * dot(qn, v_qn)) / qlen;
    for (var i = 0u; i < 4u; i++) {
        grads[grad_offset(1u) + 4u * g + i] = v_q[i];
    }

    // Densification statistics: this view's screen-space mean-gradient norm.
    densify[g] += length(v_xy);
    densify[frame.num_gaussians + g] += 1.0;
}
