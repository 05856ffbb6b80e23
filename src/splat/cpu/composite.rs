//! The CPU rasterizer's per-tile stages: front-to-back compositing of one 16x16 tile with
//! gsplat's classic rules (1/255 alpha cutoff, 0.999 clamp, stop before T drops to 1e-4), and
//! its backward, back to front, into a tile-local gradient list. The same rules and f32
//! arithmetic as `shaders/rasterize.wgsl` and `shaders/rasterize_backward.wgsl`; the tile's
//! splats are first copied into a contiguous list so that the pixel loops read memory in order.

use glam::{Vec2, Vec3};

use super::project::{plane_depth_ratio, Grad2d, Splat, View, ALPHA_MAX, ALPHA_MIN, T_MIN};
use crate::gpu::TILE_SIZE;
use crate::model::geometry::pixel_centre_f32;

/// A splat as a tile's pixel loops read it.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct TileSplat {
    pub xy: Vec2,
    pub conic: Vec3,
    pub opacity: f32,
    pub color: Vec3,
    pub depth: f32,
    pub normal: Vec3,
    pub plane_num: f32,
    pub n_cam: Vec3,
    /// An exponent past which alpha is surely under ALPHA_MIN: ln(255 opacity) plus a margin
    /// far above f32 rounding, so that the test spares the exp() of most of a splat's
    /// rectangle without changing which pixels the exact test below it admits.
    pub sigma_cut: f32,
}

impl TileSplat {
    pub fn of(s: &Splat) -> Self {
        TileSplat {
            xy: s.xy,
            conic: s.conic,
            opacity: s.opacity,
            color: s.color,
            depth: s.depth,
            normal: s.normal,
            plane_num: s.plane_num,
            n_cam: s.n_cam,
            sigma_cut: (s.opacity / ALPHA_MIN).ln() + 1e-3,
        }
    }

    /// The Gaussian's exponent at `pixel` and its offset from the centre.
    #[inline(always)]
    fn sigma(&self, pixel: Vec2) -> (f32, Vec2) {
        let d = pixel - self.xy;
        let c = self.conic;
        (
            0.5 * (c.x * d.x * d.x + c.z * d.y * d.y) + c.y * d.x * d.y,
            d,
        )
    }
}

/// What the backward needs of a pixel's forward: its final transmittance and how many of
/// the tile's splats its contributing run spans.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct PixelState {
    pub t_final: f32,
    pub end: u32,
}

/// The pixels of tile `(tx, ty)` that lie inside the image, as (x, y, index in the tile).
fn tile_pixels(view: &View, tx: u32, ty: u32) -> impl Iterator<Item = (u32, u32)> {
    let (x0, y0) = (tx * TILE_SIZE, ty * TILE_SIZE);
    let (x1, y1) = (
        (x0 + TILE_SIZE).min(view.width),
        (y0 + TILE_SIZE).min(view.height),
    );
    (y0..y1).flat_map(move |y| (x0..x1).map(move |x| (x, y)))
}

/// Composites tile `(tx, ty)` of a band of whole tile rows: `image` and `state` are the
/// band's rows (row-major, `[W][8]` floats and `[W]` states a row), `band_y0` its first row.
pub(super) fn forward_tile(
    view: &View,
    splats: &[TileSplat],
    tx: u32,
    ty: u32,
    band_y0: u32,
    image: &mut [f32],
    state: &mut [PixelState],
) {
    let w = view.width as usize;
    for (px, py) in tile_pixels(view, tx, ty) {
        let pixel = pixel_centre_f32(px, py);
        let mut t = 1.0f32;
        let mut rgb = Vec3::ZERO;
        let mut depth = 0.0f32;
        let mut normal = Vec3::ZERO;
        let mut end = 0u32;
        for (j, s) in splats.iter().enumerate() {
            let (sigma, _) = s.sigma(pixel);
            if sigma > s.sigma_cut {
                continue;
            }
            let alpha = ALPHA_MAX.min(s.opacity * (-sigma).exp());
            if sigma < 0.0 || alpha < ALPHA_MIN {
                continue;
            }
            let next_t = t * (1.0 - alpha);
            if next_t <= T_MIN {
                break;
            }
            let wgt = alpha * t;
            rgb += wgt * s.color;
            depth += wgt * s.depth * plane_depth_ratio(view, s.plane_num, s.n_cam, pixel);
            normal += wgt * s.normal;
            t = next_t;
            end = j as u32 + 1;
        }
        let i = (py - band_y0) as usize * w + px as usize;
        let a = 1.0 - t;
        image[8 * i..8 * i + 8].copy_from_slice(&[
            rgb.x,
            rgb.y,
            rgb.z,
            depth / a.max(1e-10),
            normal.x,
            normal.y,
            normal.z,
            a,
        ]);
        state[i] = PixelState { t_final: t, end };
    }
}

/// Adds into `grads` (one per splat of the tile) the gradients of the loss whose image
/// gradient is `upstream` (whole image, `[H*W][8]`), for the pixels of tile `(tx, ty)`.
#[allow(clippy::too_many_arguments)]
pub(super) fn backward_tile(
    view: &View,
    splats: &[TileSplat],
    tx: u32,
    ty: u32,
    image: &[f32],
    state: &[PixelState],
    upstream: &[f32],
    grads: &mut [Grad2d],
) {
    let w = view.width as usize;
    for (px, py) in tile_pixels(view, tx, ty) {
        let pix = py as usize * w + px as usize;
        let st = state[pix];
        if st.end == 0 {
            continue;
        }
        let pixel = pixel_centre_f32(px, py);
        let u = &upstream[8 * pix..8 * pix + 8];
        let im = &image[8 * pix..8 * pix + 8];
        let (a_out, ed) = (im[7], im[3]);
        let v_rgb = Vec3::new(u[0], u[1], u[2]);
        let v_n = Vec3::new(u[4], u[5], u[6]);
        // Expected depth = (sum w z) / max(alpha, 1e-10): its gradient splits into the sum
        // and the alpha it is divided by.
        let v_dsum = u[3] / a_out.max(1e-10);
        let mut v_a = u[7];
        if a_out > 1e-10 {
            v_a -= u[3] * ed / a_out;
        }
        let t_final = st.t_final;
        let mut t = t_final;
        let mut acc_rgb = Vec3::ZERO;
        let mut acc_d = 0.0f32;
        let mut acc_n = Vec3::ZERO;
        for j in (0..st.end as usize).rev() {
            let s = &splats[j];
            let (sigma, d) = s.sigma(pixel);
            if sigma > s.sigma_cut {
                continue;
            }
            let gauss = (-sigma).exp();
            let raw_alpha = s.opacity * gauss;
            let alpha = ALPHA_MAX.min(raw_alpha);
            if sigma < 0.0 || alpha < ALPHA_MIN {
                continue;
            }
            let ra = 1.0 / (1.0 - alpha);
            t *= ra;
            let wgt = alpha * t;
            // The plane-depth ratio is a constant here (DepthMode::Plane).
            let ratio = plane_depth_ratio(view, s.plane_num, s.n_cam, pixel);
            let zd = s.depth * ratio;
            let mut v_alpha = (s.color * t - acc_rgb * ra).dot(v_rgb);
            v_alpha += (zd * t - acc_d * ra) * v_dsum;
            v_alpha += (s.normal * t - acc_n * ra).dot(v_n);
            v_alpha += t_final * ra * v_a;
            acc_rgb += wgt * s.color;
            acc_d += wgt * zd;
            acc_n += wgt * s.normal;
            let g = &mut grads[j];
            if raw_alpha <= ALPHA_MAX {
                g.opacity += gauss * v_alpha;
                let v_sigma = -alpha * v_alpha;
                g.conic += v_sigma * Vec3::new(0.5 * d.x * d.x, d.x * d.y, 0.5 * d.y * d.y);
                // d = pixel - mean, so d(sigma)/d(mean) is minus d(sigma)/d(d).
                let c = s.conic;
                g.xy -= v_sigma * Vec2::new(c.x * d.x + c.y * d.y, c.y * d.x + c.z * d.y);
            }
            g.color += wgt * v_rgb;
            g.depth += wgt * v_dsum * ratio;
            g.normal += wgt * v_n;
        }
    }
}
