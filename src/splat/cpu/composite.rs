//! The CPU rasterizer's per-tile stages: front-to-back compositing of one 16x16 tile with
//! gsplat's classic rules (1/255 alpha cutoff, 0.999 clamp, stop before T drops to 1e-4), and
//! its backward, back to front, into a tile-local gradient list. The same rules and f32
//! arithmetic as `shaders/rasterize.wgsl` and `shaders/rasterize_backward.wgsl`; the tile's
//! splats are first copied into a contiguous list so that the pixel loops read memory in order.
//! Where the GPU's backward walks every splat of a pixel's run again and recomputes each
//! exponential, the forward here keeps each pixel's contributors with their Gaussian falloff
//! (`Contrib`), so that the backward visits only those and calls no exp().

use glam::{Vec2, Vec3};

use super::project::{
    pixel_ray, plane_depth_ratio, sigma_cut, Grad2d, Splat, View, ALPHA_MAX, ALPHA_MIN, T_MIN,
};
use crate::gpu::TILE_SIZE;
use crate::model::geometry::pixel_centre_f32;
use crate::splat::DisplayChannel;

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
    /// An exponent past which alpha is surely under ALPHA_MIN (`project::sigma_cut`).
    pub sigma_cut: f32,
    /// `Splat::box_half`.
    pub box_half: Vec2,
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
            sigma_cut: sigma_cut(s.ln_alpha),
            box_half: s.box_half,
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

/// What the backward needs of a pixel's forward: its final transmittance, how many of the
/// tile's splats its run walked, and where its contributors are in its band's list.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct PixelState {
    pub t_final: f32,
    pub end: u32,
    pub first: u32,
    pub count: u32,
}

/// One splat that shaded a pixel: its index in the tile's list and exp(-sigma) there.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Contrib {
    pub j: u32,
    pub gauss: f32,
}

/// The pixels (x, y) of tile `(tx, ty)` that lie inside the image, row by row.
fn tile_pixels(view: &View, tx: u32, ty: u32) -> impl Iterator<Item = (u32, u32)> {
    let (x0, y0, x1, y1) = tile_rect(view, tx, ty);
    (y0..y1).flat_map(move |y| (x0..x1).map(move |x| (x, y)))
}

/// A splat's span on one pixel row of a tile: its index in the tile's list and the tile-local
/// columns [x0, x1] where its exponent can be under `sigma_cut`.
#[derive(Clone, Copy, Debug)]
pub(super) struct RowSpan {
    pub j: u32,
    pub x0: u16,
    pub x1: u16,
}

/// Most lane groups a tile row has (four lanes a group).
const MAX_ROW_GROUPS: usize = TILE_SIZE as usize / 4;

/// Each pixel row's spans of a tile, front to back (scratch kept by the caller): per row
/// (`build`) or per group of lanes of a row (`build_boxes`).
#[derive(Default)]
pub(super) struct RowSpans {
    spans: Vec<RowSpan>,
    /// Where each list starts in `spans`: list r (`build`) or r * groups + g (`build_boxes`).
    start: Vec<usize>,
    /// Lists a row has: 1 for `build`, the row's lane groups for `build_boxes`.
    groups: usize,
    /// `build_boxes`' scratch: each splat's (index, columns, rows) box in the tile.
    boxes: Vec<(u32, [u16; 4])>,
}

/// The smallest whole number >= `v`, clamped to [0, `hi`]: `v` clamped first to [-1, hi + 1],
/// which changes no clamped result, so that a truncation and one comparison give it, without
/// the general `project::ceil`'s tests for NaN and huge values (1.4% of a sensor_room step,
/// two a splat and tile).
#[inline(always)]
fn ceil_in(v: f32, hi: u32) -> u16 {
    let c = v.clamp(-1.0, hi as f32 + 1.0);
    let t = c as i32;
    (t + i32::from((t as f32) < c)).clamp(0, hi as i32) as u16
}

/// The largest whole number <= `v` (>= 0), clamped to `hi`.
#[inline(always)]
fn floor_in(v: f32, hi: u32) -> u16 {
    (v.max(0.0) as u32).min(hi) as u16
}

impl RowSpans {
    /// The spans of the rows y0..y1 of the tile whose first column is x0 and which is `cols`
    /// wide. On a row at dy from a splat's centre, sigma(dx) = a/2 dx^2 + b dy dx + c/2 dy^2
    /// is a parabola in dx, so the columns where it is under the cut form one interval; it is
    /// widened by a hundredth of a pixel, so that the exact test in the pixel loop, not this
    /// one, decides at its edges.
    pub fn build(&mut self, splats: &[TileSplat], x0: u32, y0: u32, y1: u32, cols: u32) {
        self.spans.clear();
        self.groups = 1;
        self.start.resize(TILE_SIZE as usize + 1, 0);
        for (r, y) in (y0..y1).enumerate() {
            self.start[r] = self.spans.len();
            let py = y as f32 + 0.5;
            for (j, s) in splats.iter().enumerate() {
                let dy = py - s.xy.y;
                let (a, b, c) = (s.conic.x, s.conic.y, s.conic.z);
                // a/2 dx^2 + bb dx + cc <= 0
                let bb = b * dy;
                let cc = 0.5 * c * dy * dy - s.sigma_cut;
                let disc = bb * bb - 2.0 * a * cc;
                if disc < 0.0 || a <= 0.0 {
                    continue;
                }
                let root = disc.sqrt();
                // Pixel column x has dx = x + 0.5 - mean.x.
                let base = s.xy.x - 0.5 - x0 as f32;
                let lo = base + (-bb - root) / a - 0.01;
                let hi = base + (-bb + root) / a + 0.01;
                if hi < 0.0 || lo > (cols - 1) as f32 || lo > hi || lo.is_nan() || hi.is_nan() {
                    continue;
                }
                self.spans.push(RowSpan {
                    j: j as u32,
                    x0: lo.ceil().max(0.0) as u16,
                    x1: hi.floor().min((cols - 1) as f32) as u16,
                });
            }
        }
        self.start[(y1 - y0) as usize] = self.spans.len();
    }

    /// Coarser spans for the lane kernels, built in one pass over the splats: each splat's
    /// bounding box of the ellipse where its exponent is under `sigma_cut` (`box_half`,
    /// taken by the projection), the same columns
    /// on every row it reaches, listed for each group of `lanes` columns of a row that the
    /// box reaches (`group`): a group walks only the splats whose box reaches it (one list
    /// per row, each group skipped the others' splats, a branch a span that missed often).
    /// The lanes test each pixel exactly; what the box costs over the parabola of `build` is
    /// a few exponents tested and not taken.
    pub fn build_boxes(
        &mut self,
        splats: &[TileSplat],
        x0: u32,
        y0: u32,
        y1: u32,
        cols: u32,
        lanes: usize,
    ) {
        let rows = y1 - y0;
        let groups = (cols as usize).div_ceil(lanes);
        self.groups = groups;
        self.boxes.clear();
        // Each list's length as differences down the rows: a box adds one to its first row's
        // lists and takes one from those past its last, two writes a group column where one
        // a row and column was most of this pass's counting.
        let mut diff = [0i32; (TILE_SIZE as usize + 1) * MAX_ROW_GROUPS];
        for (j, s) in splats.iter().enumerate() {
            // NaN (a conic not positive definite) fails the reach test below.
            let (hx, hy) = (s.box_half.x, s.box_half.y);
            // Tile-local column i has its centre at x0 + i + 0.5.
            let cx = s.xy.x - 0.5 - x0 as f32;
            let cy = s.xy.y - 0.5 - y0 as f32;
            let (lx, hx_) = (cx - hx, cx + hx);
            let (ly, hy_) = (cy - hy, cy + hy);
            if !(hx_ >= 0.0 && lx <= (cols - 1) as f32 && hy_ >= 0.0 && ly <= (rows - 1) as f32) {
                continue;
            }
            let b = [
                ceil_in(lx, cols - 1),
                floor_in(hx_, cols - 1),
                ceil_in(ly, rows - 1),
                floor_in(hy_, rows - 1),
            ];
            if b[0] > b[1] || b[2] > b[3] {
                continue;
            }
            let (g0, g1) = (b[0] as usize / lanes, b[1] as usize / lanes);
            let (first, past) = (b[2] as usize * groups, (b[3] as usize + 1) * groups);
            for g in g0..=g1 {
                diff[first + g] += 1;
                diff[past + g] -= 1;
            }
            self.boxes.push((j as u32, b));
        }
        let lists = rows as usize * groups;
        self.start.resize(lists + 1, 0);
        self.start[0] = 0;
        let mut count = [0i32; MAX_ROW_GROUPS];
        for r in 0..rows as usize {
            for (g, n) in count[..groups].iter_mut().enumerate() {
                let l = r * groups + g;
                *n += diff[l];
                self.start[l + 1] = self.start[l] + *n as usize;
            }
        }
        let mut next = [0usize; TILE_SIZE as usize * MAX_ROW_GROUPS];
        next[..lists].copy_from_slice(&self.start[..lists]);
        self.spans.clear();
        self.spans
            .resize(self.start[lists], RowSpan { j: 0, x0: 0, x1: 0 });
        for &(j, [x0, x1, r0, r1]) in &self.boxes {
            let (g0, g1) = (x0 as usize / lanes, x1 as usize / lanes);
            for r in r0 as usize..=r1 as usize {
                for slot in &mut next[r * groups + g0..=r * groups + g1] {
                    self.spans[*slot] = RowSpan { j, x0, x1 };
                    *slot += 1;
                }
            }
        }
    }

    /// Row `r`'s spans (after `build`).
    pub fn row(&self, r: usize) -> &[RowSpan] {
        debug_assert_eq!(self.groups, 1);
        &self.spans[self.start[r]..self.start[r + 1]]
    }

    /// The spans of row `r` whose box reaches its lane group `g` (after `build_boxes`).
    pub fn group(&self, r: usize, g: usize) -> &[RowSpan] {
        let l = r * self.groups + g;
        &self.spans[self.start[l]..self.start[l + 1]]
    }
}

/// The tile's pixel rectangle within the image: x0, y0, x1, y1 (exclusive).
pub(super) fn tile_rect(view: &View, tx: u32, ty: u32) -> (u32, u32, u32, u32) {
    let (x0, y0) = (tx * TILE_SIZE, ty * TILE_SIZE);
    (
        x0,
        y0,
        (x0 + TILE_SIZE).min(view.width),
        (y0 + TILE_SIZE).min(view.height),
    )
}

/// Walks the splats of row `r`'s spans that shade `pixel` (tile-local column `lx`) front to
/// back with gsplat's rules, handing `shade` each one's index, splat, alpha, exp(-sigma) and
/// the transmittance in front of it; returns the final transmittance. One walk for the
/// forward and the display render, so that both composite the same splats in the same order.
#[inline(always)]
fn composite_pixel(
    splats: &[TileSplat],
    rows: &RowSpans,
    r: usize,
    lx: u16,
    pixel: Vec2,
    mut shade: impl FnMut(usize, &TileSplat, f32, f32, f32),
) -> f32 {
    let mut t = 1.0f32;
    for span in rows.row(r) {
        if lx < span.x0 || lx > span.x1 {
            continue;
        }
        let j = span.j as usize;
        let s = &splats[j];
        let (sigma, _) = s.sigma(pixel);
        if sigma > s.sigma_cut {
            continue;
        }
        let gauss = (-sigma).exp();
        let alpha = ALPHA_MAX.min(s.opacity * gauss);
        if sigma < 0.0 || alpha < ALPHA_MIN {
            continue;
        }
        let next_t = t * (1.0 - alpha);
        if next_t <= T_MIN {
            break;
        }
        shade(j, s, alpha, gauss, t);
        t = next_t;
    }
    t
}

/// Composites tile `(tx, ty)` of a band of whole tile rows: `image` and `state` are the
/// band's rows (row-major, `[W][8]` floats and `[W]` states a row), `band_y0` its first row;
/// each pixel's contributors are appended to the band's `contribs`.
#[allow(clippy::too_many_arguments)]
pub(super) fn forward_tile(
    view: &View,
    splats: &[TileSplat],
    tx: u32,
    ty: u32,
    band_y0: u32,
    image: &mut [f32],
    state: &mut [PixelState],
    contribs: &mut Vec<Contrib>,
    rows: &mut RowSpans,
) {
    let w = view.width as usize;
    let (x0, y0, x1, y1) = tile_rect(view, tx, ty);
    rows.build(splats, x0, y0, y1, x1 - x0);
    for (px, py) in tile_pixels(view, tx, ty) {
        let pixel = pixel_centre_f32(px, py);
        let ray = pixel_ray(view, pixel);
        let mut rgb = Vec3::ZERO;
        let mut depth = 0.0f32;
        let mut normal = Vec3::ZERO;
        let mut end = 0u32;
        let first = contribs.len() as u32;
        let r = (py - y0) as usize;
        let t = composite_pixel(
            splats,
            rows,
            r,
            (px - x0) as u16,
            pixel,
            |j, s, alpha, gauss, t| {
                let wgt = alpha * t;
                rgb += wgt * s.color;
                depth += wgt * s.depth * plane_depth_ratio(view, s.plane_num, s.n_cam, ray);
                normal += wgt * s.normal;
                end = j as u32 + 1;
                contribs.push(Contrib { j: j as u32, gauss });
            },
        );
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
        state[i] = PixelState {
            t_final: t,
            end,
            first,
            count: contribs.len() as u32 - first,
        };
    }
}

/// Composites one channel of tile `(tx, ty)` for display: the same rules as `forward_tile`,
/// but only the channel shown and alpha, and nothing kept for a backward. `image` is the
/// band's rows, `[W]` pixels a row of (channel, alpha); depth is the expected depth.
#[allow(clippy::too_many_arguments)]
pub(super) fn display_tile(
    view: &View,
    splats: &[TileSplat],
    tx: u32,
    ty: u32,
    band_y0: u32,
    channel: DisplayChannel,
    image: &mut [[f32; 4]],
    rows: &mut RowSpans,
) {
    let w = view.width as usize;
    let (x0, y0, x1, y1) = tile_rect(view, tx, ty);
    rows.build(splats, x0, y0, y1, x1 - x0);
    for (px, py) in tile_pixels(view, tx, ty) {
        let pixel = pixel_centre_f32(px, py);
        let mut acc = Vec3::ZERO;
        let r = (py - y0) as usize;
        let t = composite_pixel(
            splats,
            rows,
            r,
            (px - x0) as u16,
            pixel,
            |_, s, alpha, _, t| {
                acc += alpha
                    * t
                    * match channel {
                        DisplayChannel::Colour => s.color,
                        DisplayChannel::Normal => s.normal,
                        DisplayChannel::Depth => {
                            let ratio = plane_depth_ratio(
                                view,
                                s.plane_num,
                                s.n_cam,
                                pixel_ray(view, pixel),
                            );
                            Vec3::splat(s.depth * ratio)
                        }
                    };
            },
        );
        let a = 1.0 - t;
        if channel == DisplayChannel::Depth {
            acc /= a.max(1e-10);
        }
        image[(py - band_y0) as usize * w + px as usize] = [acc.x, acc.y, acc.z, a];
    }
}

/// Adds into `grads` (one per splat of the tile) the gradients of the loss whose image
/// gradient is `upstream` (whole image, `[H*W][8]`), for the pixels of tile `(tx, ty)`;
/// `contribs` is the tile's band's list from the forward.
#[allow(clippy::too_many_arguments)]
pub(super) fn backward_tile(
    view: &View,
    splats: &[TileSplat],
    tx: u32,
    ty: u32,
    image: &[f32],
    state: &[PixelState],
    contribs: &[Contrib],
    upstream: &[f32],
    grads: &mut [Grad2d],
) {
    let w = view.width as usize;
    for (px, py) in tile_pixels(view, tx, ty) {
        let pix = py as usize * w + px as usize;
        let st = state[pix];
        if st.count == 0 {
            continue;
        }
        let pixel = pixel_centre_f32(px, py);
        let ray = pixel_ray(view, pixel);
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
        let run = &contribs[st.first as usize..(st.first + st.count) as usize];
        for c in run.iter().rev() {
            let j = c.j as usize;
            let s = &splats[j];
            let d = pixel - s.xy;
            let gauss = c.gauss;
            let raw_alpha = s.opacity * gauss;
            let alpha = ALPHA_MAX.min(raw_alpha);
            let ra = 1.0 / (1.0 - alpha);
            t *= ra;
            let wgt = alpha * t;
            // The plane-depth ratio is a constant here (DepthMode::Plane).
            let ratio = plane_depth_ratio(view, s.plane_num, s.n_cam, ray);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// `ceil_in` against the general ceil it replaced, clamped the same way.
    #[test]
    fn ceil_in_is_the_clamped_ceil() {
        let mut values = vec![
            0.0f32, -0.0, 0.5, -0.5, -1.0, -1.5, 1.0, 14.5, 15.0, 15.25, 16.0, 17.5, 1e9, -1e9,
        ];
        let mut state = 5u32;
        for _ in 0..20_000 {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            values.push((state >> 8) as f32 / 262_144.0 - 24.0);
        }
        for v in values {
            for hi in [0, 3, 7, 15] {
                let want = (super::super::project::ceil(v).max(0.0) as u32).min(hi) as u16;
                assert_eq!(ceil_in(v, hi), want, "ceil_in({v}, {hi})");
            }
        }
    }
}
