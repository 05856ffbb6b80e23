//! The CPU rasterizer's per-Gaussian stages, forward and backward: projection with culling,
//! the 2D covariance with gsplat's clamped Jacobian and 0.3 blur, the opacity-tight radii,
//! view-dependent colour from SH, the world normal; and the chain rule from the screen-space
//! gradients back to means, quaternions, log scales, logit opacities and SH. The same f32
//! arithmetic, in the same order, as `shaders/project.wgsl` and `shaders/project_backward.wgsl`.

use glam::{Mat3, Vec2, Vec3, Vec4};

use super::super::{DepthMode, NormalMode, RenderOptions};
use crate::gpu::TILE_SIZE;
use crate::scene::Camera;

pub(super) const BLUR: f32 = 0.3;
pub(super) const ALPHA_MAX: f32 = 0.999;
pub(super) const ALPHA_MIN: f32 = 1.0 / 255.0;
pub(super) const T_MIN: f32 = 1e-4;

/// What every stage knows of the view (the CPU twin of the WGSL `Frame`).
#[derive(Clone, Copy, Debug)]
pub(super) struct View {
    pub rot: Mat3,
    pub trans: Vec3,
    pub cam_pos: Vec3,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub width: u32,
    pub height: u32,
    pub tiles_x: u32,
    pub tiles_y: u32,
    pub sh_degree: u32,
    pub normal_feature: bool,
    pub near: f32,
    pub far: f32,
    pub plane_depth: bool,
}

impl View {
    pub fn new(camera: &Camera, opts: &RenderOptions, stored_degree: u32) -> View {
        let k = &camera.intrinsics;
        let m = camera.world_to_camera().as_mat4();
        View {
            rot: Mat3::from_mat4(m),
            trans: m.w_axis.truncate(),
            cam_pos: camera.center().as_vec3(),
            fx: k.fx as f32,
            fy: k.fy as f32,
            cx: k.cx as f32,
            cy: k.cy as f32,
            width: k.width,
            height: k.height,
            tiles_x: k.width.div_ceil(TILE_SIZE),
            tiles_y: k.height.div_ceil(TILE_SIZE),
            sh_degree: opts.sh_degree.min(stored_degree),
            normal_feature: opts.normals == NormalMode::Feature,
            near: opts.near,
            far: opts.far,
            plane_depth: opts.depth == DepthMode::Plane,
        }
    }

    /// gsplat's clamp of the Jacobian's x/z and y/z to 1.3 times the field of view.
    fn limits(&self) -> [f32; 4] {
        let tan_fovx = 0.5 * self.width as f32 / self.fx;
        let tan_fovy = 0.5 * self.height as f32 / self.fy;
        [
            (self.width as f32 - self.cx) / self.fx + 0.3 * tan_fovx,
            self.cx / self.fx + 0.3 * tan_fovx,
            (self.height as f32 - self.cy) / self.fy + 0.3 * tan_fovy,
            self.cy / self.fy + 0.3 * tan_fovy,
        ]
    }

    /// The tile rectangle [x0, y0, x1, y1) a splat touches (gsplat's isect_tiles).
    pub fn tile_rect(&self, s: &Splat) -> [u32; 4] {
        let ts = TILE_SIZE as f32;
        let (tx, ty) = (self.tiles_x as f32, self.tiles_y as f32);
        let lo_x = floor((s.xy.x - s.radius.x) / ts).clamp(0.0, tx);
        let lo_y = floor((s.xy.y - s.radius.y) / ts).clamp(0.0, ty);
        let hi_x = ceil((s.xy.x + s.radius.x) / ts).clamp(0.0, tx);
        let hi_y = ceil((s.xy.y + s.radius.y) / ts).clamp(0.0, ty);
        [lo_x as u32, lo_y as u32, hi_x as u32, hi_y as u32]
    }
}

/// One projected Gaussian. A culled one has `radius` zero.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Splat {
    pub xy: Vec2,
    pub opacity: f32,
    pub depth: f32,
    /// Inverse blurred 2D covariance [a, b, c].
    pub conic: Vec3,
    pub radius: Vec2,
    pub color: Vec3,
    pub normal: Vec3,
    /// n_cam . m, the numerator of the plane-depth ratio, and n_cam (DepthMode::Plane).
    pub plane_num: f32,
    pub n_cam: Vec3,
    pub axis: u32,
    /// ln(opacity / ALPHA_MIN): the exponent past which alpha is under ALPHA_MIN (taken once
    /// here; the tile lists' copies read it where they took a logarithm each).
    pub ln_alpha: f32,
    /// The half-widths in x and y of the box around the ellipse where the exponent is under
    /// `sigma_cut(ln_alpha)`, each widened by a hundredth of a pixel (NaN where the conic is
    /// not positive definite): what the lane kernels' row lists are built from, taken once a
    /// splat instead of once for each tile it reaches.
    pub box_half: Vec2,
}

/// An exponent past which alpha is surely under ALPHA_MIN, from `Splat::ln_alpha`: a margin
/// far above f32 rounding, so that the test spares the exp() of most of a splat's rectangle
/// without changing which pixels the exact test below it admits.
#[inline(always)]
pub(super) fn sigma_cut(ln_alpha: f32) -> f32 {
    ln_alpha + 1e-3
}

/// `Splat::box_half` of a splat with inverse covariance `conic` and cut `cut`: the ellipse
/// sigma = cut has half-widths sqrt(2 cut C^-1) on the axes.
fn box_half(conic: Vec3, cut: f32) -> Vec2 {
    let (a, b, c) = (conic.x, conic.y, conic.z);
    let det = a * c - b * b;
    let k = 2.0 * cut;
    if !(det > 0.0 && a > 0.0 && k >= 0.0) {
        return Vec2::NAN;
    }
    Vec2::new((k * c / det).sqrt() + 0.01, (k * a / det).sqrt() + 0.01)
}

impl Splat {
    pub fn visible(&self) -> bool {
        self.radius.x > 0.0
    }
}

/// What the projection worked out of a visible Gaussian's shape that its chain rule needs
/// again: taken once in the forward and read back, where the backward took the three
/// exponentials, the normalisation and the two products of the camera covariance anew.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Shape {
    /// exp(log_scale), the unit quaternion and the quaternion's length.
    pub s: Vec3,
    pub qn: Vec4,
    pub qlen: f32,
    /// The camera-space mean and covariance.
    pub t: Vec3,
    pub sigma_c: Mat3,
    /// The SH colour before its clamp at zero.
    pub raw_colour: Vec3,
}

/// The parameters of one Gaussian as the projection reads them.
pub(super) struct Params<'a> {
    pub mean: Vec3,
    pub quat: Vec4,
    pub log_scale: Vec3,
    pub logit_opacity: f32,
    pub sh: &'a [f32],
    pub feature_normal: Vec3,
}

fn quat_to_rotmat(q: Vec4) -> Mat3 {
    let (w, x, y, z) = (q.x, q.y, q.z, q.w);
    Mat3::from_cols(
        Vec3::new(
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y + w * z),
            2.0 * (x * z - w * y),
        ),
        Vec3::new(
            2.0 * (x * y - w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z + w * x),
        ),
        Vec3::new(
            2.0 * (x * z + w * y),
            2.0 * (y * z - w * x),
            1.0 - 2.0 * (x * x + y * y),
        ),
    )
}

/// `v.ceil()`, bit for bit (signed zeros, NaN and infinities included), without the call
/// into libm that a build for baseline x86-64 (no SSE4.1 rounding) makes of it: six a
/// Gaussian were a good part of the projection's time.
#[inline(always)]
pub(super) fn ceil(v: f32) -> f32 {
    // At 2^23 and beyond every f32 is a whole number.
    if v.is_nan() || v.abs() >= 8_388_608.0 {
        return v;
    }
    let t = v as i32 as f32;
    (if t < v { t + 1.0 } else { t }).copysign(v)
}

/// `v.floor()`, bit for bit, as `ceil`.
#[inline(always)]
pub(super) fn floor(v: f32) -> f32 {
    if v.is_nan() || v.abs() >= 8_388_608.0 {
        return v;
    }
    let t = v as i32 as f32;
    (if t > v { t - 1.0 } else { t }).copysign(v)
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Real SH basis of degree <= 3 (3DGS / gsplat signs) for a unit direction.
pub(super) fn sh_basis(d: Vec3) -> [f32; 16] {
    let (x, y, z) = (d.x, d.y, d.z);
    let (xx, yy, zz) = (x * x, y * y, z * z);
    [
        SH_BAND_0,
        -0.488_602_5 * y,
        0.488_602_5 * z,
        -0.488_602_5 * x,
        1.092_548_4 * x * y,
        -1.092_548_4 * y * z,
        0.315_391_57 * (2.0 * zz - xx - yy),
        -1.092_548_4 * x * z,
        0.546_274_2 * (xx - yy),
        -0.590_043_6 * y * (3.0 * xx - yy),
        2.890_611_4 * x * y * z,
        -0.457_045_8 * y * (4.0 * zz - xx - yy),
        0.373_176_33 * z * (2.0 * zz - 3.0 * xx - 3.0 * yy),
        -0.457_045_8 * x * (4.0 * zz - xx - yy),
        1.445_305_7 * z * (xx - yy),
        -0.590_043_6 * x * (xx - 3.0 * yy),
    ]
}

/// The sum over k < `nk` of `w[k]` d(basis k)/d(direction), in k's order: the same terms and
/// sums as `sh_basis_grad` one k at a time, without its branch a coefficient (at degree 3
/// a jump for each of sixteen, every visible Gaussian, every step).
fn sh_dir_grad(d: Vec3, w: &[f32; 16], nk: usize) -> Vec3 {
    let (x, y, z) = (d.x, d.y, d.z);
    let (xx, yy, zz) = (x * x, y * y, z * z);
    let grads = [
        Vec3::ZERO,
        Vec3::new(0.0, -0.488_602_5, 0.0),
        Vec3::new(0.0, 0.0, 0.488_602_5),
        Vec3::new(-0.488_602_5, 0.0, 0.0),
        1.092_548_4 * Vec3::new(y, x, 0.0),
        -1.092_548_4 * Vec3::new(0.0, z, y),
        0.315_391_57 * Vec3::new(-2.0 * x, -2.0 * y, 4.0 * z),
        -1.092_548_4 * Vec3::new(z, 0.0, x),
        0.546_274_2 * Vec3::new(2.0 * x, -2.0 * y, 0.0),
        -0.590_043_6 * Vec3::new(6.0 * x * y, 3.0 * xx - 3.0 * yy, 0.0),
        2.890_611_4 * Vec3::new(y * z, x * z, x * y),
        -0.457_045_8 * Vec3::new(-2.0 * x * y, 4.0 * zz - xx - 3.0 * yy, 8.0 * y * z),
        0.373_176_33 * Vec3::new(-6.0 * x * z, -6.0 * y * z, 6.0 * zz - 3.0 * xx - 3.0 * yy),
        -0.457_045_8 * Vec3::new(4.0 * zz - 3.0 * xx - yy, -2.0 * x * y, 8.0 * x * z),
        1.445_305_7 * Vec3::new(2.0 * x * z, -2.0 * y * z, xx - yy),
        -0.590_043_6 * Vec3::new(3.0 * xx - 3.0 * yy, -6.0 * x * y, 0.0),
    ];
    let mut v = Vec3::ZERO;
    for (&wk, &gk) in w.iter().zip(&grads).take(nk) {
        v += wk * gk;
    }
    v
}

/// d(basis k)/d(direction): the reference `sh_dir_grad` is tested against.
#[cfg(test)]
fn sh_basis_grad(d: Vec3, k: usize) -> Vec3 {
    let (x, y, z) = (d.x, d.y, d.z);
    let (xx, yy, zz) = (x * x, y * y, z * z);
    match k {
        1 => Vec3::new(0.0, -0.488_602_5, 0.0),
        2 => Vec3::new(0.0, 0.0, 0.488_602_5),
        3 => Vec3::new(-0.488_602_5, 0.0, 0.0),
        4 => 1.092_548_4 * Vec3::new(y, x, 0.0),
        5 => -1.092_548_4 * Vec3::new(0.0, z, y),
        6 => 0.315_391_57 * Vec3::new(-2.0 * x, -2.0 * y, 4.0 * z),
        7 => -1.092_548_4 * Vec3::new(z, 0.0, x),
        8 => 0.546_274_2 * Vec3::new(2.0 * x, -2.0 * y, 0.0),
        9 => -0.590_043_6 * Vec3::new(6.0 * x * y, 3.0 * xx - 3.0 * yy, 0.0),
        10 => 2.890_611_4 * Vec3::new(y * z, x * z, x * y),
        11 => -0.457_045_8 * Vec3::new(-2.0 * x * y, 4.0 * zz - xx - 3.0 * yy, 8.0 * y * z),
        12 => 0.373_176_33 * Vec3::new(-6.0 * x * z, -6.0 * y * z, 6.0 * zz - 3.0 * xx - 3.0 * yy),
        13 => -0.457_045_8 * Vec3::new(4.0 * zz - 3.0 * xx - yy, -2.0 * x * y, 8.0 * x * z),
        14 => 1.445_305_7 * Vec3::new(2.0 * x * z, -2.0 * y * z, xx - yy),
        15 => -0.590_043_6 * Vec3::new(3.0 * xx - 3.0 * yy, -6.0 * x * y, 0.0),
        _ => Vec3::ZERO,
    }
}

/// The SH colour of a Gaussian toward the camera; at degree 0 without the view direction
/// and the basis (the same bits: `sh_colour` adds only the constant band then).
fn colour(view: &View, p: &Params) -> Vec3 {
    if let (0, [r, g, b, ..]) = (view.sh_degree, p.sh) {
        return Vec3::splat(0.5) + SH_BAND_0 * Vec3::new(*r, *g, *b);
    }
    let dir = (p.mean - view.cam_pos).normalize();
    sh_colour(view, p.sh, &sh_basis(dir))
}

/// The constant SH basis function, `sh_basis(..)[0]`.
const SH_BAND_0: f32 = 0.282_094_8;

fn sh_colour(view: &View, sh: &[f32], basis: &[f32; 16]) -> Vec3 {
    let nk = ((view.sh_degree + 1) * (view.sh_degree + 1)) as usize;
    let mut rgb = Vec3::splat(0.5);
    for (k, c) in sh.chunks_exact(3).take(nk).enumerate() {
        rgb += basis[k] * Vec3::new(c[0], c[1], c[2]);
    }
    rgb
}

/// Rows of the clamped projection Jacobian, and whether x and y were inside the clamp.
fn jacobian(view: &View, t: Vec3) -> (Vec3, Vec3, bool, bool) {
    let [lxp, lxn, lyp, lyn] = view.limits();
    let rz = 1.0 / t.z;
    let (ux_raw, uy_raw) = (t.x * rz, t.y * rz);
    let ux = ux_raw.clamp(-lxn, lxp);
    let uy = uy_raw.clamp(-lyn, lyp);
    let (tx, ty) = (t.z * ux, t.z * uy);
    let j0 = Vec3::new(view.fx * rz, 0.0, -view.fx * tx * rz * rz);
    let j1 = Vec3::new(0.0, view.fy * rz, -view.fy * ty * rz * rz);
    (j0, j1, ux_raw == ux, uy_raw == uy)
}

fn not_finite(v: f32) -> bool {
    !v.is_finite()
}

/// Projects one Gaussian, with what its chain rule reads again; `None` when it is culled
/// (non-finite or degenerate input, outside the depth range, alpha under 1/255 everywhere,
/// or off the image).
pub(super) fn project(view: &View, p: &Params) -> Option<(Splat, Shape)> {
    // Outside the depth range first: most of a room's Gaussians are behind the camera or
    // past its far plane, and the test needs no exponential. It culls what the order below
    // culls (a non-finite mean fails neither comparison and is caught with the rest).
    let t = view.rot * p.mean + view.trans;
    if t.z <= view.near || t.z >= view.far {
        return None;
    }
    let s = Vec3::new(
        p.log_scale.x.exp(),
        p.log_scale.y.exp(),
        p.log_scale.z.exp(),
    );
    let opacity = sigmoid(p.logit_opacity);
    let qq = p.quat.dot(p.quat);
    let mut bad = not_finite(qq) || qq < 1e-20 || not_finite(opacity);
    for i in 0..3 {
        bad = bad || not_finite(p.mean[i]) || not_finite(s[i]) || s[i] <= 0.0;
    }
    if bad {
        return None;
    }
    let qlen = qq.sqrt();
    let qn = p.quat * (1.0 / qlen);
    let r = quat_to_rotmat(qn);
    let m = Mat3::from_cols(r.x_axis * s.x, r.y_axis * s.y, r.z_axis * s.z);
    let sigma_c = view.rot * (m * m.transpose()) * view.rot.transpose();
    let (j0, j1, _, _) = jacobian(view, t);
    let c00 = j0.dot(sigma_c * j0) + BLUR;
    let c11 = j1.dot(sigma_c * j1) + BLUR;
    let c01 = j1.dot(sigma_c * j0);
    let det = (c00 * c11 - c01 * c01).max(1e-10);
    let rz = 1.0 / t.z;
    let xy = Vec2::new(view.fx * t.x * rz + view.cx, view.fy * t.y * rz + view.cy);
    // Past k sigmas alpha is under ALPHA_MIN and the compositor skips the splat (gsplat's
    // 3.33 is k at opacity 1).
    let ln_alpha = (opacity / ALPHA_MIN).max(1.0).ln();
    let k = 3.33f32.min((2.0 * ln_alpha).sqrt());
    if k <= 0.0 {
        return None;
    }
    let radius = Vec2::new(ceil(k * c00.sqrt()), ceil(k * c11.sqrt()));
    if xy.x + radius.x <= 0.0
        || xy.x - radius.x >= view.width as f32
        || xy.y + radius.y <= 0.0
        || xy.y - radius.y >= view.height as f32
    {
        return None;
    }
    let raw_colour = colour(view, p);

    let mut axis = 0usize;
    if s.y < s[axis] {
        axis = 1;
    }
    if s.z < s[axis] {
        axis = 2;
    }
    let mut n = r.col(axis);
    if n.dot(view.cam_pos - p.mean) < 0.0 {
        n = -n;
    }
    if view.normal_feature {
        n = p.feature_normal;
    }
    let n_cam = view.rot * n;
    let mpx = pixel_ray(view, xy);
    let conic = Vec3::new(c11 / det, -c01 / det, c00 / det);
    let splat = Splat {
        xy,
        opacity,
        depth: t.z,
        conic,
        radius,
        color: raw_colour.max(Vec3::ZERO),
        normal: n,
        plane_num: n_cam.dot(mpx),
        n_cam,
        axis: axis as u32,
        // A visible splat has opacity over ALPHA_MIN (else k is zero), so the max above
        // changed nothing: the logarithm of the ratio itself.
        ln_alpha,
        box_half: box_half(conic, sigma_cut(ln_alpha)),
    };
    let shape = Shape {
        s,
        qn,
        qlen,
        t,
        sigma_c,
        raw_colour,
    };
    Some((splat, shape))
}

/// The ray of `pixel` at camera z = 1 (what the plane-depth ratio divides by).
#[inline(always)]
pub(super) fn pixel_ray(view: &View, pixel: Vec2) -> Vec3 {
    Vec3::new(
        (pixel.x - view.cx) / view.fx,
        (pixel.y - view.cy) / view.fy,
        1.0,
    )
}

/// The factor that turns a splat's centre depth into its depth at the pixel whose ray is
/// `ray` (1 unless DepthMode::Plane), as `plane_depth_ratio` in `shaders/common.wgsl`.
#[inline(always)]
pub(super) fn plane_depth_ratio(view: &View, s_num: f32, n_cam: Vec3, ray: Vec3) -> f32 {
    if !view.plane_depth {
        return 1.0;
    }
    let den = n_cam.dot(ray);
    if den.abs() < 1e-6 {
        return 1.0;
    }
    (s_num / den).clamp(0.5, 2.0)
}

/// The screen-space gradients the tile pass sums per Gaussian.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Grad2d {
    pub xy: Vec2,
    pub conic: Vec3,
    pub opacity: f32,
    pub color: Vec3,
    pub depth: f32,
    pub normal: Vec3,
}

impl std::ops::AddAssign for Grad2d {
    fn add_assign(&mut self, o: Grad2d) {
        self.xy += o.xy;
        self.conic += o.conic;
        self.opacity += o.opacity;
        self.color += o.color;
        self.depth += o.depth;
        self.normal += o.normal;
    }
}

/// One Gaussian's parameter gradients.
pub(super) struct ParamGrads<'a> {
    pub mean: &'a mut [f32; 3],
    pub quat: &'a mut [f32; 4],
    pub log_scale: &'a mut [f32; 3],
    pub logit_opacity: &'a mut f32,
    pub sh: &'a mut [f32],
    pub normal: &'a mut [f32; 3],
}

/// One Gaussian's share of the gradient with respect to the camera's pose (see
/// [`crate::splat::CameraGrad`] for the perturbation it is taken against).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct PoseShare {
    pub trans: Vec3,
    pub rot: Vec3,
    /// The part of `trans` and `rot` that comes through the splat's own depth (the depth
    /// image's gradient on its camera z), which a camera optimizer may leave out.
    pub depth_trans: Vec3,
    pub depth_rot: Vec3,
}

/// The chain rule from `g` (summed over the view's pixels) to the parameters of a visible
/// Gaussian, written (not added) into `out`; returns its share of the pose gradient. `shape`
/// is what the forward's `project` of the same view and parameters returned beside `s2`.
///
/// The pose share: a camera turned by w and shifted by v moves the camera-space mean t to
/// t + w x t + v and the camera-space covariance S to S + [w]x S - S [w]x, so the mean gives
/// (v_t, t x v_t) and the covariance 2 (M12 - M21, M20 - M02, M01 - M10) with M = S V_S; the
/// shift also moves the centre the SH direction is taken from (by -R^T v). The normal's flip
/// toward the camera is a sign and the plane-depth ratio is held constant, as in the
/// Gaussians' own gradients.
pub(super) fn project_backward(
    view: &View,
    p: &Params,
    s2: &Splat,
    shape: &Shape,
    g: &Grad2d,
    out: ParamGrads,
) -> PoseShare {
    let Shape {
        s,
        qn,
        qlen,
        t,
        sigma_c,
        raw_colour: raw,
    } = *shape;
    let r = quat_to_rotmat(qn);
    let m = Mat3::from_cols(r.x_axis * s.x, r.y_axis * s.y, r.z_axis * s.z);

    // Colour: SH coefficients and, past degree 0, the view direction (the constant band's
    // basis has no gradient to it: v_mean starts at zero, as the general path gives).
    let mut v_mean = Vec3::ZERO;
    // Clamped channels pass no gradient.
    let v_rgb = Vec3::select(raw.cmpge(Vec3::ZERO), g.color, Vec3::ZERO);
    if view.sh_degree == 0 {
        for (k, (o, _)) in out
            .sh
            .chunks_exact_mut(3)
            .zip(p.sh.chunks_exact(3))
            .enumerate()
        {
            let vk = if k == 0 {
                SH_BAND_0 * v_rgb
            } else {
                Vec3::ZERO
            };
            o.copy_from_slice(&vk.to_array());
        }
    } else {
        let dir_raw = p.mean - view.cam_pos;
        let dir_len = dir_raw.length();
        let dir = dir_raw / dir_len;
        let basis = sh_basis(dir);
        let nk = ((view.sh_degree + 1) * (view.sh_degree + 1)) as usize;
        // Each coefficient's weight on the direction's gradient: its colour dotted with the
        // upstream one.
        let mut w = [0.0f32; 16];
        for (k, (o, c)) in out
            .sh
            .chunks_exact_mut(3)
            .zip(p.sh.chunks_exact(3))
            .enumerate()
        {
            let mut vk = Vec3::ZERO;
            if k < nk {
                vk = basis[k] * v_rgb;
                w[k] = Vec3::new(c[0], c[1], c[2]).dot(v_rgb);
            }
            o.copy_from_slice(&vk.to_array());
        }
        let v_dir = sh_dir_grad(dir, &w, nk.min(16).min(p.sh.len() / 3));
        v_mean = (v_dir - dir * dir.dot(v_dir)) / dir_len;
    }
    let v_centre_trans = view.rot * v_mean;

    let o = s2.opacity;
    *out.logit_opacity = g.opacity * o * (1.0 - o);

    // Camera-space mean: projection, depth, and the Jacobian in the 2D covariance.
    let rz = 1.0 / t.z;
    let rz2 = rz * rz;
    let mut v_t = Vec3::new(
        view.fx * rz * g.xy.x,
        view.fy * rz * g.xy.y,
        g.depth - (view.fx * t.x * g.xy.x + view.fy * t.y * g.xy.y) * rz2,
    );
    let (a, b, c) = (s2.conic.x, s2.conic.y, s2.conic.z);
    // v_cov = -C V C with C the conic and V the symmetric conic gradient.
    let (va, vb, vc) = (g.conic.x, 0.5 * g.conic.y, g.conic.z);
    let cv00 = a * va + b * vb;
    let cv01 = a * vb + b * vc;
    let cv10 = b * va + c * vb;
    let cv11 = b * vb + c * vc;
    let vcov00 = -(cv00 * a + cv01 * b);
    let vcov01 = -(cv00 * b + cv01 * c);
    let vcov10 = -(cv10 * a + cv11 * b);
    let vcov11 = -(cv10 * b + cv11 * c);

    let (j0, j1, in_x, in_y) = jacobian(view, t);
    let [lxp, lxn, lyp, lyn] = view.limits();
    let ux = (t.x * rz).clamp(-lxn, lxp);
    let uy = (t.y * rz).clamp(-lyn, lyp);
    // Rows of v_cov * J.
    let a0 = vcov00 * j0 + vcov01 * j1;
    let a1 = vcov10 * j0 + vcov11 * j1;
    // J^T (v_cov J), column by column.
    let v_sigma_c = Mat3::from_cols(
        j0 * a0.x + j1 * a1.x,
        j0 * a0.y + j1 * a1.y,
        j0 * a0.z + j1 * a1.z,
    );
    // Rows of 2 v_cov J Sigma_c (Sigma_c is symmetric).
    let vj0 = 2.0 * (sigma_c * a0);
    let vj1 = 2.0 * (sigma_c * a1);
    v_t.z += -view.fx * rz2 * vj0.x - view.fy * rz2 * vj1.y;
    if in_x {
        v_t.x += -view.fx * rz2 * vj0.z;
        v_t.z += 2.0 * view.fx * t.x * rz2 * rz * vj0.z;
    } else {
        v_t.z += view.fx * ux * rz2 * vj0.z;
    }
    if in_y {
        v_t.y += -view.fy * rz2 * vj1.z;
        v_t.z += 2.0 * view.fy * t.y * rz2 * rz * vj1.z;
    } else {
        v_t.z += view.fy * uy * rz2 * vj1.z;
    }
    v_mean += view.rot.transpose() * v_t;
    *out.mean = v_mean.to_array();
    let ms = sigma_c * v_sigma_c;
    let cov_rot = 2.0
        * Vec3::new(
            ms.z_axis.y - ms.y_axis.z,
            ms.x_axis.z - ms.z_axis.x,
            ms.y_axis.x - ms.x_axis.y,
        );
    let v_depth = Vec3::new(0.0, 0.0, g.depth);
    let pose = PoseShare {
        trans: v_t + v_centre_trans,
        rot: t.cross(v_t) + cov_rot,
        depth_trans: v_depth,
        depth_rot: t.cross(v_depth),
    };

    // World covariance R S S R^T.
    let v_sigma = view.rot.transpose() * v_sigma_c * view.rot;
    let v_m = 2.0 * (v_sigma * m);
    let mut v_r = Mat3::from_cols(v_m.x_axis * s.x, v_m.y_axis * s.y, v_m.z_axis * s.z);
    let v_s = Vec3::new(
        r.x_axis.dot(v_m.x_axis),
        r.y_axis.dot(v_m.y_axis),
        r.z_axis.dot(v_m.z_axis),
    );
    *out.log_scale = (v_s * s).to_array();

    // The normal: a feature of its own in the oracle mode, else the signed shortest axis.
    *out.normal = g.normal.to_array();
    if !view.normal_feature {
        let axis = s2.axis as usize;
        let sign = if r.col(axis).dot(view.cam_pos - p.mean) >= 0.0 {
            1.0
        } else {
            -1.0
        };
        *v_r.col_mut(axis) += sign * g.normal;
    }

    // Rotation matrix to normalised quaternion (col[c][r]), then through the normalisation.
    let (w, x, y, z) = (qn.x, qn.y, qn.z, qn.w);
    let v00 = v_r.x_axis.x;
    let v01 = v_r.y_axis.x;
    let v02 = v_r.z_axis.x;
    let v10 = v_r.x_axis.y;
    let v11 = v_r.y_axis.y;
    let v12 = v_r.z_axis.y;
    let v20 = v_r.x_axis.z;
    let v21 = v_r.y_axis.z;
    let v22 = v_r.z_axis.z;
    let v_qn = Vec4::new(
        2.0 * (-z * v01 + y * v02 + z * v10 - x * v12 - y * v20 + x * v21),
        -4.0 * x * (v11 + v22)
            + 2.0 * y * (v01 + v10)
            + 2.0 * z * (v02 + v20)
            + 2.0 * w * (v21 - v12),
        -4.0 * y * (v00 + v22)
            + 2.0 * x * (v01 + v10)
            + 2.0 * w * (v02 - v20)
            + 2.0 * z * (v12 + v21),
        -4.0 * z * (v00 + v11)
            + 2.0 * w * (v10 - v01)
            + 2.0 * x * (v02 + v20)
            + 2.0 * y * (v12 + v21),
    );
    *out.quat = ((v_qn - qn * qn.dot(v_qn)) / qlen).to_array();
    pose
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `sh_dir_grad` gives the bits of the per-coefficient sum it replaced, at every degree.
    #[test]
    fn sh_dir_grad_is_the_sum_of_the_basis_gradients() {
        let mut state = 11u32;
        let mut next = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as f32 / 8_388_608.0 - 1.0
        };
        for _ in 0..500 {
            let d = Vec3::new(next(), next(), next()).normalize();
            let w: [f32; 16] = std::array::from_fn(|_| 3.0 * next());
            for nk in [1, 4, 9, 16] {
                let mut want = Vec3::ZERO;
                for (k, &wk) in w.iter().enumerate().take(nk) {
                    want += wk * sh_basis_grad(d, k);
                }
                let got = sh_dir_grad(d, &w, nk);
                assert_eq!(
                    got.to_array().map(f32::to_bits),
                    want.to_array().map(f32::to_bits)
                );
            }
        }
    }

    /// The same bits as the standard library's ceil and floor, on whole and half numbers,
    /// signed zeros, the 2^23 edge, extremes, infinities and NaN.
    #[test]
    fn ceil_and_floor_are_the_standard_ones() {
        let mut values = vec![
            0.0f32,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            1.5,
            -1.5,
            2.999_999_8,
            -2.999_999_8,
            8_388_607.5,
            -8_388_607.5,
            8_388_608.0,
            -8_388_609.0,
            1e10,
            -1e10,
            f32::MAX,
            f32::MIN,
            f32::MIN_POSITIVE,
            -f32::MIN_POSITIVE,
            1e-45,
            -1e-45,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ];
        let mut state = 7u32;
        for _ in 0..10_000 {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            values.push(f32::from_bits(state));
            values.push((state >> 8) as f32 / 4096.0 - 2048.0);
        }
        for v in values {
            assert_eq!(ceil(v).to_bits(), v.ceil().to_bits(), "ceil {v:e}");
            assert_eq!(floor(v).to_bits(), v.floor().to_bits(), "floor {v:e}");
        }
    }
}
