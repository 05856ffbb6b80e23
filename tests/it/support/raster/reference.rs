//! A plain f64 CPU reference of the rasterizer, forward and backward, per pixel and without
//! tiles' shared memory, batching or atomics: the oracle that the GPU kernels are tested
//! against (and that is itself tested against gsplat's outputs and finite differences). It
//! lives with the tests, not in the library, so that no build of the program carries it and no
//! feature flag can leave it out of `cargo test`; it uses only the crate's public API. Slow by
//! design.
//!
//! It keeps gsplat's tile rectangles (a Gaussian only reaches pixels of the tiles its
//! 3.33-sigma box overlaps), because they change which pixels a splat reaches.

use glam::{DMat2, DMat3, DVec2, DVec3, DVec4};

use topogs::gpu::TILE_SIZE;
use topogs::scene::Camera;
use topogs::splat::{
    sh_coeffs, DepthMode, HostGaussians, NormalMode, RenderOptions, IMAGE_CHANNELS,
};

/// Gaussian parameters in f64 (same layout as [`HostGaussians`]), so finite differences can
/// use small steps.
#[derive(Clone, Debug, Default)]
pub struct Params {
    pub means: Vec<DVec3>,
    /// (w, x, y, z), unnormalised.
    pub quats: Vec<DVec4>,
    pub log_scales: Vec<DVec3>,
    pub logit_opacities: Vec<f64>,
    pub sh: Vec<f64>,
    pub sh_degree: u32,
    /// Used in [`NormalMode::Feature`].
    pub feature_normals: Vec<DVec3>,
}

impl Params {
    pub fn from_host(g: &HostGaussians) -> Self {
        Params {
            means: g
                .means
                .iter()
                .map(|m| DVec3::new(m[0] as f64, m[1] as f64, m[2] as f64))
                .collect(),
            quats: g
                .quats
                .iter()
                .map(|q| DVec4::new(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64))
                .collect(),
            log_scales: g
                .log_scales
                .iter()
                .map(|s| DVec3::new(s[0] as f64, s[1] as f64, s[2] as f64))
                .collect(),
            logit_opacities: g.logit_opacities.iter().map(|&v| v as f64).collect(),
            sh: g.sh.iter().map(|&v| v as f64).collect(),
            sh_degree: g.sh_degree,
            feature_normals: Vec::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.means.len()
    }

    pub fn is_empty(&self) -> bool {
        self.means.is_empty()
    }
}

/// Images in f64, HxWxC row-major.
#[derive(Clone, Debug, Default)]
pub struct RefImages {
    pub rgb: Vec<f64>,
    pub depth: Vec<f64>,
    pub normal: Vec<f64>,
    pub alpha: Vec<f64>,
}

impl RefImages {
    /// `sum(upstream * image)` with `upstream` in the rasterizer's [H*W][8] layout.
    pub fn dot(&self, upstream: &[f64]) -> f64 {
        let mut s = 0.0;
        for (p, u) in upstream.chunks_exact(IMAGE_CHANNELS).enumerate() {
            s += u[0] * self.rgb[3 * p] + u[1] * self.rgb[3 * p + 1] + u[2] * self.rgb[3 * p + 2];
            s += u[3] * self.depth[p];
            s += u[4] * self.normal[3 * p]
                + u[5] * self.normal[3 * p + 1]
                + u[6] * self.normal[3 * p + 2];
            s += u[7] * self.alpha[p];
        }
        s
    }
}

/// Gradients in f64, in [`Params`]' layout; `normals` is dL/d(per-Gaussian normal).
#[derive(Clone, Debug, Default)]
pub struct RefGrads {
    pub means: Vec<DVec3>,
    pub quats: Vec<DVec4>,
    pub log_scales: Vec<DVec3>,
    pub logit_opacities: Vec<f64>,
    pub sh: Vec<f64>,
    pub normals: Vec<DVec3>,
}

/// One visible Gaussian after projection.
#[derive(Clone, Copy, Debug)]
pub struct Projected {
    pub xy: DVec2,
    /// Inverse blurred 2D covariance [a, b, c].
    pub conic: [f64; 3],
    pub opacity: f64,
    pub depth: f64,
    pub color: DVec3,
    pub normal: DVec3,
    pub radius: [f64; 2],
    /// Tiles touched, [x0, y0, x1, y1).
    pub rect: [u32; 4],
}

const SH_C: [f64; 16] = [
    0.28209479177387814,
    -0.4886025119029199,
    0.4886025119029199,
    -0.4886025119029199,
    1.0925484305920792,
    -1.0925484305920792,
    0.31539156525252005,
    -1.0925484305920792,
    0.5462742152960396,
    -0.5900435899266435,
    2.890611442640554,
    -0.4570457994644658,
    0.3731763325901154,
    -0.4570457994644658,
    1.445305721320277,
    -0.5900435899266435,
];

fn sh_basis(d: DVec3) -> [f64; 16] {
    let (x, y, z) = (d.x, d.y, d.z);
    let (xx, yy, zz) = (x * x, y * y, z * z);
    let raw = [
        1.0,
        y,
        z,
        x,
        x * y,
        y * z,
        2.0 * zz - xx - yy,
        x * z,
        xx - yy,
        y * (3.0 * xx - yy),
        x * y * z,
        y * (4.0 * zz - xx - yy),
        z * (2.0 * zz - 3.0 * xx - 3.0 * yy),
        x * (4.0 * zz - xx - yy),
        z * (xx - yy),
        x * (xx - 3.0 * yy),
    ];
    std::array::from_fn(|k| SH_C[k] * raw[k])
}

fn sh_basis_grad(d: DVec3, k: usize) -> DVec3 {
    let (x, y, z) = (d.x, d.y, d.z);
    let (xx, yy, zz) = (x * x, y * y, z * z);
    let g = match k {
        1 => DVec3::new(0.0, 1.0, 0.0),
        2 => DVec3::new(0.0, 0.0, 1.0),
        3 => DVec3::new(1.0, 0.0, 0.0),
        4 => DVec3::new(y, x, 0.0),
        5 => DVec3::new(0.0, z, y),
        6 => DVec3::new(-2.0 * x, -2.0 * y, 4.0 * z),
        7 => DVec3::new(z, 0.0, x),
        8 => DVec3::new(2.0 * x, -2.0 * y, 0.0),
        9 => DVec3::new(6.0 * x * y, 3.0 * xx - 3.0 * yy, 0.0),
        10 => DVec3::new(y * z, x * z, x * y),
        11 => DVec3::new(-2.0 * x * y, 4.0 * zz - xx - 3.0 * yy, 8.0 * y * z),
        12 => DVec3::new(-6.0 * x * z, -6.0 * y * z, 6.0 * zz - 3.0 * xx - 3.0 * yy),
        13 => DVec3::new(4.0 * zz - 3.0 * xx - yy, -2.0 * x * y, 8.0 * x * z),
        14 => DVec3::new(2.0 * x * z, -2.0 * y * z, xx - yy),
        15 => DVec3::new(3.0 * xx - 3.0 * yy, -6.0 * x * y, 0.0),
        _ => DVec3::ZERO,
    };
    SH_C[k] * g
}

fn quat_to_rotmat(q: DVec4) -> DMat3 {
    let (w, x, y, z) = (q.x, q.y, q.z, q.w);
    DMat3::from_cols(
        DVec3::new(
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y + w * z),
            2.0 * (x * z - w * y),
        ),
        DVec3::new(
            2.0 * (x * y - w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z + w * x),
        ),
        DVec3::new(
            2.0 * (x * z + w * y),
            2.0 * (y * z - w * x),
            1.0 - 2.0 * (x * x + y * y),
        ),
    )
}

/// The 2x3 projection Jacobian as two rows.
#[derive(Clone, Copy)]
struct Jac {
    r0: DVec3,
    r1: DVec3,
}

/// Everything the backward pass recomputes about one Gaussian.
struct Geometry {
    qn: DVec4,
    qlen: f64,
    r: DMat3,
    s: DVec3,
    m: DMat3,
    rot_v: DMat3,
    t: DVec3,
    sigma_c: DMat3,
    j: Jac,
    u: DVec2,
    unclamped: [bool; 2],
}

fn geometry(p: &Params, g: usize, cam: &Camera) -> Geometry {
    let k = &cam.intrinsics;
    let q = p.quats[g];
    let qlen = q.length();
    let qn = q / qlen;
    let r = quat_to_rotmat(qn);
    let s = p.log_scales[g].exp();
    let m = DMat3::from_cols(r.x_axis * s.x, r.y_axis * s.y, r.z_axis * s.z);
    let rot_v = cam.rotation;
    let t = rot_v * p.means[g] + cam.translation;
    let sigma_c = rot_v * (m * m.transpose()) * rot_v.transpose();
    let (w, h) = (k.width as f64, k.height as f64);
    let tan_fovx = 0.5 * w / k.fx;
    let tan_fovy = 0.5 * h / k.fy;
    let lim_x = (
        -(k.cx / k.fx + 0.3 * tan_fovx),
        (w - k.cx) / k.fx + 0.3 * tan_fovx,
    );
    let lim_y = (
        -(k.cy / k.fy + 0.3 * tan_fovy),
        (h - k.cy) / k.fy + 0.3 * tan_fovy,
    );
    let raw = DVec2::new(t.x / t.z, t.y / t.z);
    let u = DVec2::new(raw.x.clamp(lim_x.0, lim_x.1), raw.y.clamp(lim_y.0, lim_y.1));
    let j = Jac {
        r0: DVec3::new(k.fx / t.z, 0.0, -k.fx * u.x / t.z),
        r1: DVec3::new(0.0, k.fy / t.z, -k.fy * u.y / t.z),
    };
    Geometry {
        qn,
        qlen,
        r,
        s,
        m,
        rot_v,
        t,
        sigma_c,
        j,
        u,
        unclamped: [raw.x == u.x, raw.y == u.y],
    }
}

fn is_valid(p: &Params, g: usize) -> bool {
    let finite = p.means[g].is_finite()
        && p.quats[g].is_finite()
        && p.log_scales[g].is_finite()
        && p.logit_opacities[g].is_finite();
    let s = p.log_scales[g].exp();
    finite && p.quats[g].length_squared() >= 1e-20 && s.min_element() > 0.0 && s.is_finite()
}

fn shortest_axis(s: DVec3) -> usize {
    let mut a = 0;
    if s.y < s[a] {
        a = 1;
    }
    if s.z < s[a] {
        a = 2;
    }
    a
}

/// Projects every Gaussian; `None` where culled.
pub fn project(p: &Params, cam: &Camera, opts: &RenderOptions) -> Vec<Option<Projected>> {
    (0..p.len()).map(|g| project_one(p, g, cam, opts)).collect()
}

fn project_one(p: &Params, g: usize, cam: &Camera, opts: &RenderOptions) -> Option<Projected> {
    if !is_valid(p, g) {
        return None;
    }
    let k = &cam.intrinsics;
    let geo = geometry(p, g, cam);
    let t = geo.t;
    if t.z <= opts.near as f64 || t.z >= opts.far as f64 {
        return None;
    }
    let (r0, r1) = (geo.j.r0, geo.j.r1);
    let c00 = r0.dot(geo.sigma_c * r0) + 0.3;
    let c11 = r1.dot(geo.sigma_c * r1) + 0.3;
    let c01 = r0.dot(geo.sigma_c * r1);
    let det = (c00 * c11 - c01 * c01).max(1e-10);
    let xy = DVec2::new(k.fx * t.x / t.z + k.cx, k.fy * t.y / t.z + k.cy);
    let radius = [(3.33 * c00.sqrt()).ceil(), (3.33 * c11.sqrt()).ceil()];
    let (w, h) = (k.width as f64, k.height as f64);
    if xy.x + radius[0] <= 0.0
        || xy.x - radius[0] >= w
        || xy.y + radius[1] <= 0.0
        || xy.y - radius[1] >= h
    {
        return None;
    }
    let tiles = [
        k.width.div_ceil(TILE_SIZE) as f64,
        k.height.div_ceil(TILE_SIZE) as f64,
    ];
    let ts = TILE_SIZE as f64;
    let rect = [
        ((xy.x - radius[0]) / ts).floor().clamp(0.0, tiles[0]) as u32,
        ((xy.y - radius[1]) / ts).floor().clamp(0.0, tiles[1]) as u32,
        ((xy.x + radius[0]) / ts).ceil().clamp(0.0, tiles[0]) as u32,
        ((xy.y + radius[1]) / ts).ceil().clamp(0.0, tiles[1]) as u32,
    ];
    let (color, _) = color_of(p, g, cam, opts);
    let normal = match opts.normals {
        NormalMode::Feature => p.feature_normals[g],
        NormalMode::ShortestAxis => {
            let n = geo.r.col(shortest_axis(geo.s));
            if n.dot(cam.center() - p.means[g]) < 0.0 {
                -n
            } else {
                n
            }
        }
    };
    Some(Projected {
        xy,
        conic: [c11 / det, -c01 / det, c00 / det],
        opacity: 1.0 / (1.0 + (-p.logit_opacities[g]).exp()),
        depth: t.z,
        color,
        normal,
        radius,
        rect,
    })
}

/// Clamped colour and the unclamped one.
fn color_of(p: &Params, g: usize, cam: &Camera, opts: &RenderOptions) -> (DVec3, DVec3) {
    let coeffs = sh_coeffs(p.sh_degree);
    let deg = opts.sh_degree.min(p.sh_degree);
    let dir = (p.means[g] - cam.center()).normalize();
    let b = sh_basis(dir);
    let mut raw = DVec3::splat(0.5);
    for (kk, bk) in b.iter().enumerate().take(sh_coeffs(deg)) {
        let o = (g * coeffs + kk) * 3;
        raw += *bk * DVec3::new(p.sh[o], p.sh[o + 1], p.sh[o + 2]);
    }
    (raw.max(DVec3::ZERO), raw)
}

/// One contribution of a Gaussian at a pixel, if it passes the cutoffs.
fn alpha_at(pr: &Projected, pixel: DVec2) -> Option<(f64, f64, f64, DVec2)> {
    let d = pixel - pr.xy;
    let [a, b, c] = pr.conic;
    let sigma = 0.5 * (a * d.x * d.x + c * d.y * d.y) + b * d.x * d.y;
    let gauss = (-sigma).exp();
    let raw = pr.opacity * gauss;
    let alpha = raw.min(0.999);
    (sigma >= 0.0 && alpha >= 1.0 / 255.0).then_some((alpha, raw, gauss, d))
}

/// Per pixel, the visible Gaussians whose tile rectangle holds the pixel, front to back
/// (stable in index for equal depths, like the GPU's stable sorts).
fn pixel_lists(proj: &[Option<Projected>], cam: &Camera) -> Vec<Vec<usize>> {
    let k = &cam.intrinsics;
    let mut order: Vec<usize> = (0..proj.len()).filter(|&g| proj[g].is_some()).collect();
    order.sort_by(|&a, &b| {
        proj[a]
            .unwrap()
            .depth
            .partial_cmp(&proj[b].unwrap().depth)
            .unwrap()
    });
    let mut lists = vec![Vec::new(); k.pixel_count()];
    for &g in &order {
        let r = proj[g].unwrap().rect;
        for py in (r[1] * TILE_SIZE)..(r[3] * TILE_SIZE).min(k.height) {
            for px in (r[0] * TILE_SIZE)..(r[2] * TILE_SIZE).min(k.width) {
                lists[(py * k.width + px) as usize].push(g);
            }
        }
    }
    lists
}

/// A Gaussian's depth at `pixel` over its centre depth (`DepthMode::Plane`; 1 otherwise): the
/// pixel's ray meets the plane through the centre across its normal at (n.m / n.r) times the
/// centre's z, clamped to [0.5, 2] as the GPU does.
fn depth_ratio(cam: &Camera, opts: &RenderOptions, pr: &Projected, pixel: DVec2) -> f64 {
    if opts.depth != DepthMode::Plane {
        return 1.0;
    }
    let k = &cam.intrinsics;
    let nc = glam::DMat3::from_mat4(cam.world_to_camera()) * pr.normal;
    let m = DVec3::new((pr.xy.x - k.cx) / k.fx, (pr.xy.y - k.cy) / k.fy, 1.0);
    let r = DVec3::new((pixel.x - k.cx) / k.fx, (pixel.y - k.cy) / k.fy, 1.0);
    let den = nc.dot(r);
    if den.abs() < 1e-6 {
        return 1.0;
    }
    (nc.dot(m) / den).clamp(0.5, 2.0)
}

fn pixel_centre(cam: &Camera, p: usize) -> DVec2 {
    let w = cam.intrinsics.width as usize;
    DVec2::new((p % w) as f64 + 0.5, (p / w) as f64 + 0.5)
}

/// The forward pass.
pub fn render(p: &Params, cam: &Camera, opts: &RenderOptions) -> RefImages {
    let proj = project(p, cam, opts);
    let lists = pixel_lists(&proj, cam);
    let mut out = RefImages::default();
    for (pix, list) in lists.iter().enumerate() {
        let pixel = pixel_centre(cam, pix);
        let (mut t, mut rgb, mut depth, mut normal) = (1.0, DVec3::ZERO, 0.0, DVec3::ZERO);
        for &g in list {
            let pr = proj[g].as_ref().unwrap();
            let Some((alpha, ..)) = alpha_at(pr, pixel) else {
                continue;
            };
            let next_t = t * (1.0 - alpha);
            if next_t <= 1e-4 {
                break;
            }
            let w = alpha * t;
            rgb += w * pr.color;
            depth += w * pr.depth * depth_ratio(cam, opts, pr, pixel);
            normal += w * pr.normal;
            t = next_t;
        }
        let a = 1.0 - t;
        out.rgb.extend_from_slice(&rgb.to_array());
        out.depth.push(depth / a.max(1e-10));
        out.normal.extend_from_slice(&normal.to_array());
        out.alpha.push(a);
    }
    out
}

/// Screen-space gradients of one Gaussian: mean, conic, opacity, colour, depth, normal.
#[derive(Clone, Copy, Default)]
struct Grad2d {
    xy: DVec2,
    conic: DVec3,
    opacity: f64,
    color: DVec3,
    depth: f64,
    normal: DVec3,
}

/// The backward pass of `L = sum(upstream * image)`, `upstream` in [H*W][8] layout.
pub fn backward(p: &Params, cam: &Camera, opts: &RenderOptions, upstream: &[f64]) -> RefGrads {
    let proj = project(p, cam, opts);
    let lists = pixel_lists(&proj, cam);
    let fwd = render(p, cam, opts);
    let mut g2 = vec![Grad2d::default(); p.len()];
    for (pix, list) in lists.iter().enumerate() {
        let pixel = pixel_centre(cam, pix);
        let u = &upstream[IMAGE_CHANNELS * pix..IMAGE_CHANNELS * (pix + 1)];
        // The contributing run, as the forward pass walks it.
        let mut run = Vec::new();
        let mut t = 1.0;
        for &g in list {
            let Some(c) = alpha_at(proj[g].as_ref().unwrap(), pixel) else {
                continue;
            };
            let next_t = t * (1.0 - c.0);
            if next_t <= 1e-4 {
                break;
            }
            run.push((g, c, t));
            t = next_t;
        }
        let t_final = t;
        let a_out = fwd.alpha[pix];
        let v_rgb = DVec3::new(u[0], u[1], u[2]);
        let v_n = DVec3::new(u[4], u[5], u[6]);
        let v_dsum = u[3] / a_out.max(1e-10);
        let v_a = u[7]
            - if a_out > 1e-10 {
                u[3] * fwd.depth[pix] / a_out
            } else {
                0.0
            };
        let (mut acc_rgb, mut acc_d, mut acc_n) = (DVec3::ZERO, 0.0, DVec3::ZERO);
        for &(g, (alpha, raw, gauss, d), t_i) in run.iter().rev() {
            let pr = proj[g].as_ref().unwrap();
            let ra = 1.0 / (1.0 - alpha);
            let w = alpha * t_i;
            let ratio = depth_ratio(cam, opts, pr, pixel);
            let zd = pr.depth * ratio;
            let v_alpha = (pr.color * t_i - acc_rgb * ra).dot(v_rgb)
                + (zd * t_i - acc_d * ra) * v_dsum
                + (pr.normal * t_i - acc_n * ra).dot(v_n)
                + t_final * ra * v_a;
            acc_rgb += w * pr.color;
            acc_d += w * zd;
            acc_n += w * pr.normal;
            let e = &mut g2[g];
            e.color += w * v_rgb;
            e.depth += w * v_dsum * ratio;
            e.normal += w * v_n;
            if raw <= 0.999 {
                e.opacity += gauss * v_alpha;
                let v_sigma = -alpha * v_alpha;
                let [a, b, c] = pr.conic;
                e.conic += v_sigma * DVec3::new(0.5 * d.x * d.x, d.x * d.y, 0.5 * d.y * d.y);
                e.xy += -v_sigma * DVec2::new(a * d.x + b * d.y, b * d.x + c * d.y);
            }
        }
    }
    let mut out = RefGrads {
        means: vec![DVec3::ZERO; p.len()],
        quats: vec![DVec4::ZERO; p.len()],
        log_scales: vec![DVec3::ZERO; p.len()],
        logit_opacities: vec![0.0; p.len()],
        sh: vec![0.0; p.sh.len()],
        normals: vec![DVec3::ZERO; p.len()],
    };
    for g in 0..p.len() {
        if let Some(pr) = &proj[g] {
            project_backward(p, g, cam, opts, pr, &g2[g], &mut out);
        }
    }
    out
}

fn project_backward(
    p: &Params,
    g: usize,
    cam: &Camera,
    opts: &RenderOptions,
    pr: &Projected,
    v: &Grad2d,
    out: &mut RefGrads,
) {
    let k = &cam.intrinsics;
    let geo = geometry(p, g, cam);
    let coeffs = sh_coeffs(p.sh_degree);
    let deg = opts.sh_degree.min(p.sh_degree);

    // Colour.
    let dir_raw = p.means[g] - cam.center();
    let dir_len = dir_raw.length();
    let dir = dir_raw / dir_len;
    let (_, raw) = color_of(p, g, cam, opts);
    let mask = DVec3::select(raw.cmpge(DVec3::ZERO), DVec3::ONE, DVec3::ZERO);
    let v_rgb = v.color * mask;
    let basis = sh_basis(dir);
    let mut v_dir = DVec3::ZERO;
    for (kk, bk) in basis.iter().enumerate().take(sh_coeffs(deg)) {
        let o = (g * coeffs + kk) * 3;
        let c = DVec3::new(p.sh[o], p.sh[o + 1], p.sh[o + 2]);
        let vk = *bk * v_rgb;
        out.sh[o..o + 3].copy_from_slice(&vk.to_array());
        v_dir += c.dot(v_rgb) * sh_basis_grad(dir, kk);
    }
    let mut v_mean = (v_dir - dir * dir.dot(v_dir)) / dir_len;

    out.logit_opacities[g] = v.opacity * pr.opacity * (1.0 - pr.opacity);

    let t = geo.t;
    let (fx, fy) = (k.fx, k.fy);
    let rz = 1.0 / t.z;
    let rz2 = rz * rz;
    let mut v_t = DVec3::new(
        fx * rz * v.xy.x,
        fy * rz * v.xy.y,
        v.depth - (fx * t.x * v.xy.x + fy * t.y * v.xy.y) * rz2,
    );

    let [a, b, c] = pr.conic;
    let conic_m = DMat2::from_cols(glam::DVec2::new(a, b), glam::DVec2::new(b, c));
    let v_conic_m = DMat2::from_cols(
        glam::DVec2::new(v.conic.x, 0.5 * v.conic.y),
        glam::DVec2::new(0.5 * v.conic.y, v.conic.z),
    );
    let v_cov = -(conic_m * v_conic_m * conic_m);
    // J as a 3x3 with a zero last row keeps the algebra in glam's types.
    let j = DMat3::from_cols(
        DVec3::new(geo.j.r0.x, geo.j.r1.x, 0.0),
        DVec3::new(geo.j.r0.y, geo.j.r1.y, 0.0),
        DVec3::new(geo.j.r0.z, geo.j.r1.z, 0.0),
    );
    let v_cov3 = DMat3::from_cols(
        DVec3::new(v_cov.x_axis.x, v_cov.x_axis.y, 0.0),
        DVec3::new(v_cov.y_axis.x, v_cov.y_axis.y, 0.0),
        DVec3::ZERO,
    );
    let v_sigma_c = j.transpose() * v_cov3 * j;
    let v_j = 2.0 * (v_cov3 * j * geo.sigma_c);
    // v_j.col(c)[r] = dL/dJ[r][c].
    v_t.z += -fx * rz2 * v_j.x_axis.x - fy * rz2 * v_j.y_axis.y;
    if geo.unclamped[0] {
        v_t.x += -fx * rz2 * v_j.z_axis.x;
        v_t.z += 2.0 * fx * t.x * rz2 * rz * v_j.z_axis.x;
    } else {
        v_t.z += fx * geo.u.x * rz2 * v_j.z_axis.x;
    }
    if geo.unclamped[1] {
        v_t.y += -fy * rz2 * v_j.z_axis.y;
        v_t.z += 2.0 * fy * t.y * rz2 * rz * v_j.z_axis.y;
    } else {
        v_t.z += fy * geo.u.y * rz2 * v_j.z_axis.y;
    }
    v_mean += geo.rot_v.transpose() * v_t;
    out.means[g] = v_mean;

    let v_sigma = geo.rot_v.transpose() * v_sigma_c * geo.rot_v;
    let v_m = 2.0 * (v_sigma * geo.m);
    let s = geo.s;
    let r = geo.r;
    let mut v_r = DMat3::from_cols(v_m.x_axis * s.x, v_m.y_axis * s.y, v_m.z_axis * s.z);
    let v_s = DVec3::new(
        r.x_axis.dot(v_m.x_axis),
        r.y_axis.dot(v_m.y_axis),
        r.z_axis.dot(v_m.z_axis),
    );
    out.log_scales[g] = v_s * s;

    out.normals[g] = v.normal;
    if opts.normals == NormalMode::ShortestAxis {
        let axis = shortest_axis(s);
        let sign = if r.col(axis).dot(cam.center() - p.means[g]) >= 0.0 {
            1.0
        } else {
            -1.0
        };
        *v_r.col_mut(axis) += sign * v.normal;
    }
    let qn = geo.qn;
    let (w, x, y, z) = (qn.x, qn.y, qn.z, qn.w);
    let e = |row: usize, col: usize| v_r.col(col)[row];
    let v_qn = DVec4::new(
        2.0 * (-z * e(0, 1) + y * e(0, 2) + z * e(1, 0) - x * e(1, 2) - y * e(2, 0) + x * e(2, 1)),
        -4.0 * x * (e(1, 1) + e(2, 2))
            + 2.0 * y * (e(0, 1) + e(1, 0))
            + 2.0 * z * (e(0, 2) + e(2, 0))
            + 2.0 * w * (e(2, 1) - e(1, 2)),
        -4.0 * y * (e(0, 0) + e(2, 2))
            + 2.0 * x * (e(0, 1) + e(1, 0))
            + 2.0 * w * (e(0, 2) - e(2, 0))
            + 2.0 * z * (e(1, 2) + e(2, 1)),
        -4.0 * z * (e(0, 0) + e(1, 1))
            + 2.0 * w * (e(1, 0) - e(0, 1))
            + 2.0 * x * (e(0, 2) + e(2, 0))
            + 2.0 * y * (e(1, 2) + e(2, 1)),
    );
    out.quats[g] = (v_qn - qn * qn.dot(v_qn)) / geo.qlen;
}

/// Pixels where some Gaussian sits within relative distance `eps` of one of the cutoffs (the
/// 1/255 alpha threshold, the 0.999 clamp, the 1e-4 transmittance stop). There f32 and f64
/// may legitimately take different branches, so comparisons leave those pixels out (forward)
/// or give them no loss (backward).
pub fn ambiguous_pixels(p: &Params, cam: &Camera, opts: &RenderOptions, eps: f64) -> Vec<bool> {
    let proj = project(p, cam, opts);
    let lists = pixel_lists(&proj, cam);
    let near = |v: f64, edge: f64| (v / edge - 1.0).abs() < eps;
    lists
        .iter()
        .enumerate()
        .map(|(pix, list)| {
            let pixel = pixel_centre(cam, pix);
            let mut t = 1.0;
            for &g in list {
                let pr = proj[g].as_ref().unwrap();
                let d = pixel - pr.xy;
                let [a, b, c] = pr.conic;
                let sigma = 0.5 * (a * d.x * d.x + c * d.y * d.y) + b * d.x * d.y;
                let raw = pr.opacity * (-sigma).exp();
                if near(raw, 1.0 / 255.0) || near(raw, 0.999) {
                    return true;
                }
                let Some((alpha, ..)) = alpha_at(pr, pixel) else {
                    continue;
                };
                let next_t = t * (1.0 - alpha);
                if near(next_t, 1e-4) {
                    return true;
                }
                if next_t <= 1e-4 {
                    break;
                }
                t = next_t;
            }
            false
        })
        .collect()
}
