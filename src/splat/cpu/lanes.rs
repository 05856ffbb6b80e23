//! The CPU rasterizer's tile stages over pixel lanes: a group of `simd::LANES` pixels of a
//! tile row composited at once with the same rules as the scalar stages in `composite`
//! (gsplat's classic ones). The forward records, per group, each splat that shaded some of its
//! lanes with exp(-sigma) at each lane (an `Event`; zero where it shaded none), so that the
//! backward walks only those, back to front, with no exponential, no cutoff test and no walk
//! over the splats that shaded nothing; a row's groups are merged by splat so that each
//! splat's gradient is reduced across the row's lanes once. The exponential is
//! `simd::exp_lanes`.

use crate::simd::{exp_lanes, Lane, LANES};

use super::composite::{tile_rect, PixelState, RowSpans, TileSplat};
use super::project::{Grad2d, View, ALPHA_MAX, ALPHA_MIN, T_MIN};
use crate::splat::DisplayChannel;
use glam::{Vec2, Vec3};

/// Groups in a tile row.
const GROUPS: usize = (crate::gpu::TILE_SIZE / LANES) as usize;
/// A group's lanes as an array.
type Lanes = [f32; LANES as usize];

/// Each lane's index as a float.
#[inline(always)]
fn lane_ids() -> Lane {
    Lane::from_array(std::array::from_fn(|k| k as f32))
}

/// One group of up to eight pixels of a tile row: their centres' x (the row's y is shared),
/// the rays' x at camera z 1, and which lanes are pixels of the image.
#[derive(Clone, Copy)]
struct Group {
    /// Tile-local column of lane 0.
    col0: u16,
    px: Lane,
    py: f32,
    ray_x: Lane,
    ray_y: f32,
    live: Lane,
}

impl Group {
    fn new(view: &View, x0: u32, col0: u32, cols: u32, y: u32) -> Group {
        let px = Lane::splat((x0 + col0) as f32 + 0.5) + lane_ids();
        let py = y as f32 + 0.5;
        Group {
            col0: col0 as u16,
            px,
            py,
            ray_x: (px - Lane::splat(view.cx)) / Lane::splat(view.fx),
            ray_y: (py - view.cy) / view.fy,
            live: lane_ids().simd_lt(Lane::splat((cols - col0).min(LANES) as f32)),
        }
    }

    /// Whether a span of tile-local columns [x0, x1] reaches any of the group's columns.
    #[inline(always)]
    fn overlaps(&self, x0: u16, x1: u16) -> bool {
        x1 >= self.col0 && x0 < self.col0 + LANES as u16
    }

    /// The splat's exponent at each lane and the lanes' x offsets from its centre (the row's
    /// y offset is the scalar `py - s.xy.y`), in the scalar `TileSplat::sigma`'s order.
    #[inline(always)]
    fn sigma(&self, s: &TileSplat) -> (Lane, Lane, f32) {
        let dx = self.px - Lane::splat(s.xy.x);
        let dy = self.py - s.xy.y;
        let (a, b, c) = (s.conic.x, s.conic.y, s.conic.z);
        let sigma = Lane::splat(0.5) * (Lane::splat(a) * dx * dx + Lane::splat(c * dy * dy))
            + Lane::splat(b) * dx * Lane::splat(dy);
        (sigma, dx, dy)
    }

    /// The plane-depth ratio of each lane (see `project::plane_depth_ratio`).
    #[inline(always)]
    fn depth_ratio(&self, view: &View, s: &TileSplat) -> Lane {
        if !view.plane_depth {
            return Lane::ONE;
        }
        let n = s.n_cam;
        let den = Lane::splat(n.x) * self.ray_x + Lane::splat(n.y * self.ray_y + n.z);
        let ratio = (Lane::splat(s.plane_num) / den)
            .fast_max(Lane::splat(0.5))
            .fast_min(Lane::splat(2.0));
        den.abs()
            .simd_lt(Lane::splat(1e-6))
            .select(Lane::ONE, ratio)
    }
}

/// Walks row `r`'s spans front to back for a group with gsplat's rules, handing `shade`
/// each splat that shades some lane: its index, the splat, exp(-sigma) at the lanes it shades
/// and their blending weights alpha T (both zero elsewhere). Returns each lane's final transmittance
/// and the end of its run (the last contributor's index + 1, as a float).
#[inline(always)]
fn composite_group(
    splats: &[TileSplat],
    rows: &RowSpans,
    r: usize,
    g: &Group,
    mut shade: impl FnMut(usize, &TileSplat, Lane, Lane),
) -> (Lane, Lane) {
    let mut t = Lane::ONE;
    let mut end = Lane::ZERO;
    let mut active = g.live;
    for span in rows.row(r) {
        if !g.overlaps(span.x0, span.x1) {
            continue;
        }
        let j = span.j as usize;
        let s = &splats[j];
        let (sigma, _, _) = g.sigma(s);
        let mut ok = active & sigma.simd_le(Lane::splat(s.sigma_cut)) & sigma.simd_ge(Lane::ZERO);
        if ok.none() {
            continue;
        }
        let gauss = exp_lanes(-sigma);
        // `fast_min` and `fast_max` throughout: `min`'s NaN rule costs four more SSE2
        // instructions, and the lanes these kernels keep hold no NaN.
        let alpha = (Lane::splat(s.opacity) * gauss).fast_min(Lane::splat(ALPHA_MAX));
        ok &= alpha.simd_ge(Lane::splat(ALPHA_MIN));
        let next_t = t * (Lane::ONE - alpha);
        let stop = ok & next_t.simd_le(Lane::splat(T_MIN));
        active &= !stop;
        ok &= !stop;
        if ok.any() {
            shade(
                j,
                s,
                ok.select(gauss, Lane::ZERO),
                ok.select(alpha * t, Lane::ZERO),
            );
            end = ok.select(Lane::splat((j + 1) as f32), end);
            t = ok.select(next_t, t);
        }
        if active.none() {
            break;
        }
    }
    (t, end)
}

/// The groups of tile `(tx, ty)`, row by row: (tile-local row, group).
fn tile_groups(view: &View, tx: u32, ty: u32) -> impl Iterator<Item = (usize, Group)> + '_ {
    let (x0, y0, x1, y1) = tile_rect(view, tx, ty);
    let cols = x1 - x0;
    (y0..y1).flat_map(move |y| {
        (0..cols)
            .step_by(LANES as usize)
            .map(move |c| ((y - y0) as usize, Group::new(view, x0, c, cols, y)))
    })
}

/// The image row index and columns of a group's live lanes: (lane, pixel index in `rows_of`'s
/// frame, x), for pixels whose row is `y - band_y0`.
#[inline(always)]
fn lane_pixels(view: &View, g: &Group, band_y0: u32) -> impl Iterator<Item = (usize, usize)> {
    let w = view.width as usize;
    let row = (g.py as u32 - band_y0) as usize;
    let x_first = (g.px.to_array()[0] - 0.5) as usize;
    let n = g.live.to_bitmask().count_ones() as usize;
    (0..n).map(move |k| (k, row * w + x_first + k))
}

/// A splat that shaded some lanes of a group, as the forward records it for the backward:
/// its index in the tile's list and exp(-sigma) at each lane (zero at the lanes it did not
/// shade, which makes its alpha there zero, its weight zero and its step back a no-op).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Event {
    pub gauss: [f32; LANES as usize],
    pub j: u32,
}

/// `composite::forward_tile` over lanes: composites tile `(tx, ty)` of a band of whole tile
/// rows into `image` (`[W][8]` floats a row) and `state`, and appends each group's events to
/// the band's `events` (every lane's `PixelState::first` and `count` name its group's).
#[allow(clippy::too_many_arguments)]
pub(super) fn forward_tile(
    view: &View,
    splats: &[TileSplat],
    tx: u32,
    ty: u32,
    band_y0: u32,
    image: &mut [f32],
    state: &mut [PixelState],
    events: &mut Vec<Event>,
    rows: &mut RowSpans,
) {
    let (x0, y0, x1, y1) = tile_rect(view, tx, ty);
    rows.build_boxes(splats, x0, y0, y1, x1 - x0);
    // `events` is grown ahead of each group by the count of spans that reach it (its events
    // are at most that) and written through a cursor: a push's growth call in the loop made the
    // accumulators live in memory.
    let mut len = events.len();
    for (r, g) in tile_groups(view, tx, ty) {
        let zero = Lane::ZERO;
        let (mut cr, mut cg, mut cb, mut depth) = (zero, zero, zero, zero);
        let (mut nx, mut ny, mut nz) = (zero, zero, zero);
        let first = len as u32;
        // The spans that reach the group bound its events; the row's whole list would keep
        // twice the memory and let it climb for many steps.
        let reach = rows.row(r).iter().filter(|s| g.overlaps(s.x0, s.x1));
        let need = len + reach.count();
        if events.len() < need {
            events.resize(need, Event::default());
        }
        let (t, end) = composite_group(splats, rows, r, &g, |j, s, gauss, wgt| {
            cr += wgt * Lane::splat(s.color.x);
            cg += wgt * Lane::splat(s.color.y);
            cb += wgt * Lane::splat(s.color.z);
            depth += wgt * Lane::splat(s.depth) * g.depth_ratio(view, s);
            nx += wgt * Lane::splat(s.normal.x);
            ny += wgt * Lane::splat(s.normal.y);
            nz += wgt * Lane::splat(s.normal.z);
            events[len] = Event {
                gauss: gauss.to_array(),
                j: j as u32,
            };
            len += 1;
        });
        let count = len as u32 - first;
        let a = Lane::ONE - t;
        let depth = depth / a.fast_max(Lane::splat(1e-10));
        let ch = [cr, cg, cb, depth, nx, ny, nz, a].map(|v| v.to_array());
        let (t, end) = (t.to_array(), end.to_array());
        for (k, i) in lane_pixels(view, &g, band_y0) {
            let px = &mut image[8 * i..8 * i + 8];
            for (c, v) in px.iter_mut().zip(&ch) {
                *c = v[k];
            }
            state[i] = PixelState {
                t_final: t[k],
                end: end[k] as u32,
                first,
                count,
            };
        }
    }
    events.truncate(len);
}

/// `composite::display_tile` over lanes: one channel and alpha per pixel, nothing kept.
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
    let (x0, y0, x1, y1) = tile_rect(view, tx, ty);
    rows.build_boxes(splats, x0, y0, y1, x1 - x0);
    for (r, g) in tile_groups(view, tx, ty) {
        let zero = Lane::ZERO;
        let (mut c0, mut c1, mut c2) = (zero, zero, zero);
        let (t, _) = composite_group(splats, rows, r, &g, |_, s, _, wgt| {
            let v = match channel {
                DisplayChannel::Colour => s.color,
                DisplayChannel::Normal => s.normal,
                DisplayChannel::Depth => {
                    c0 += wgt * Lane::splat(s.depth) * g.depth_ratio(view, s);
                    return;
                }
            };
            c0 += wgt * Lane::splat(v.x);
            c1 += wgt * Lane::splat(v.y);
            c2 += wgt * Lane::splat(v.z);
        });
        let a = Lane::ONE - t;
        if channel == DisplayChannel::Depth {
            c0 /= a.fast_max(Lane::splat(1e-10));
            (c1, c2) = (c0, c0);
        }
        let ch = [c0, c1, c2, a].map(|v| v.to_array());
        for (k, i) in lane_pixels(view, &g, band_y0) {
            image[i] = [ch[0][k], ch[1][k], ch[2][k], ch[3][k]];
        }
    }
}

/// Per pixel of tile `(tx, ty)` (row-major within the image), the tile-local index of the
/// splat with the largest blending weight, or `u32::MAX` where none shades it.
pub(super) fn dominant_tile(
    view: &View,
    splats: &[TileSplat],
    tx: u32,
    ty: u32,
    rows: &mut RowSpans,
    mut out: impl FnMut(usize, u32),
) {
    let (x0, y0, x1, y1) = tile_rect(view, tx, ty);
    rows.build_boxes(splats, x0, y0, y1, x1 - x0);
    for (r, g) in tile_groups(view, tx, ty) {
        let mut best = [u32::MAX; LANES as usize];
        let mut best_w = [0.0f32; LANES as usize];
        composite_group(splats, rows, r, &g, |j, _, _, wgt| {
            for (k, w) in wgt.to_array().into_iter().enumerate() {
                if w > best_w[k] {
                    (best[k], best_w[k]) = (j as u32, w);
                }
            }
        });
        for (k, i) in lane_pixels(view, &g, 0) {
            out(i, best[k]);
        }
    }
}

/// Eight floats of channel `c` of the `[8]`-interleaved `buf` at the group's live pixels.
#[inline(always)]
fn gather_channel(buf: &[f32], pixels: &[usize; LANES as usize], n: usize, c: usize) -> Lane {
    let mut v: Lanes = Default::default();
    for k in 0..n {
        v[k] = buf[8 * pixels[k] + c];
    }
    Lane::from_array(v)
}

/// What the backward knows of one group of a row: the upstream gradient of its lanes, their
/// final transmittance, its events, and the running transmittance and sums behind the event
/// being visited (back to front).
struct BackGroup<'a> {
    g: Group,
    t_final: Lane,
    /// The group's events not yet visited, front to back.
    events: &'a [Event],
    /// dL/d(r g b), dL/d(sum of weighted depth), dL/d(normal).
    v: [Lane; 7],
    v_a: Lane,
    t: Lane,
    /// The weighted sums of colour, depth and normal of the splats behind.
    acc: [Lane; 7],
}

impl<'a> BackGroup<'a> {
    fn new(
        view: &View,
        g: Group,
        image: &[f32],
        state: &[PixelState],
        upstream: &[f32],
        events: &'a [Event],
    ) -> Self {
        let mut pixels = [0usize; LANES as usize];
        let mut n = 0;
        let mut t_final: Lanes = Default::default();
        for (k, i) in lane_pixels(view, &g, 0) {
            pixels[k] = i;
            t_final[k] = state[i].t_final;
            n = k + 1;
        }
        let st = state[pixels[0]];
        let u = |c| gather_channel(upstream, &pixels, n, c);
        let a_out = gather_channel(image, &pixels, n, 7);
        let ed = gather_channel(image, &pixels, n, 3);
        let tiny = Lane::splat(1e-10);
        let zero = Lane::ZERO;
        let t_final = Lane::from_array(t_final);
        // Expected depth = (sum w z) / max(alpha, 1e-10): its gradient splits into the sum
        // and the alpha it is divided by.
        let v_dsum = u(3) / a_out.fast_max(tiny);
        BackGroup {
            g,
            t_final,
            events: &events[st.first as usize..(st.first + st.count) as usize],
            v: [u(0), u(1), u(2), v_dsum, u(4), u(5), u(6)],
            v_a: u(7) - a_out.simd_gt(tiny).select(u(3) * ed / a_out, zero),
            t: t_final,
            acc: [zero; 7],
        }
    }

    /// The tile-local index of the group's next event back, if any.
    fn next_j(&self) -> Option<u32> {
        self.events.last().map(|e| e.j)
    }

    /// Steps back over the group's last event (splat `s`) and adds its lanes' shares into
    /// `sums` (see `backward_tile`).
    #[inline(always)]
    fn visit(&mut self, view: &View, s: &TileSplat, sums: &mut [Lane; 11]) {
        let (e, rest) = self.events.split_last().expect("an event to visit");
        self.events = rest;
        let zero = Lane::ZERO;
        let sp = Lane::splat;
        let dx = self.g.px - sp(s.xy.x);
        // Zero where the splat shaded no lane: alpha zero, weight zero, T unchanged.
        let gauss = Lane::from_array(e.gauss);
        let raw_alpha = sp(s.opacity) * gauss;
        let alpha = raw_alpha.fast_min(sp(ALPHA_MAX));
        let ra = Lane::ONE / (Lane::ONE - alpha);
        self.t *= ra;
        let t = self.t;
        let wgt = alpha * t;
        // The plane-depth ratio is a constant here (DepthMode::Plane).
        let ratio = self.g.depth_ratio(view, s);
        let (c, nrm) = (s.color, s.normal);
        let feat = [
            sp(c.x),
            sp(c.y),
            sp(c.z),
            sp(s.depth) * ratio,
            sp(nrm.x),
            sp(nrm.y),
            sp(nrm.z),
        ];
        let mut v_alpha = self.t_final * ra * self.v_a;
        for ((&f, acc), &v) in feat.iter().zip(&mut self.acc).zip(&self.v) {
            v_alpha += (f * t - *acc * ra) * v;
            *acc += wgt * f;
        }
        // Clamped alpha passes no gradient to opacity or the falloff.
        let v_alpha = raw_alpha.simd_le(sp(ALPHA_MAX)).select(v_alpha, zero);
        let v_sigma = -alpha * v_alpha;
        sums[0] += gauss * v_alpha;
        sums[1] += v_sigma;
        sums[2] += v_sigma * dx;
        sums[3] += v_sigma * dx * dx;
        for k in 0..3 {
            sums[4 + k] += wgt * self.v[k];
            sums[8 + k] += wgt * self.v[4 + k];
        }
        sums[7] += wgt * self.v[3] * ratio;
    }
}

/// `composite::backward_tile` over lanes: adds into `grads` (one per splat of the tile) the
/// gradients of the loss whose image gradient is `upstream` (whole image, `[H*W][8]`) for
/// the pixels of tile `(tx, ty)`, walking each group's events (`events`, its band's) back to
/// front; a splat's shares of a row's groups are summed across them once.
#[allow(clippy::too_many_arguments)]
pub(super) fn backward_tile(
    view: &View,
    splats: &[TileSplat],
    tx: u32,
    ty: u32,
    image: &[f32],
    state: &[PixelState],
    events: &[Event],
    upstream: &[f32],
    grads: &mut [Grad2d],
) {
    let (x0, y0, x1, y1) = tile_rect(view, tx, ty);
    let cols = x1 - x0;
    for y in y0..y1 {
        let mut groups: [Option<BackGroup>; GROUPS] = std::array::from_fn(|_| None);
        for (slot, c) in groups.iter_mut().zip((0..cols).step_by(LANES as usize)) {
            let g = Group::new(view, x0, c, cols, y);
            let g = BackGroup::new(view, g, image, state, upstream, events);
            if !g.events.is_empty() {
                *slot = Some(g);
            }
        }
        let py = y as f32 + 0.5;
        // The groups' events merged back to front by splat index.
        while let Some(j) = groups.iter().flatten().filter_map(BackGroup::next_j).max() {
            let s = &splats[j as usize];
            let mut sums = [Lane::ZERO; 11];
            for g in groups.iter_mut().flatten() {
                if g.next_j() == Some(j) {
                    g.visit(view, s, &mut sums);
                }
            }
            let [op, s0, s1, s2, r_, g_, b_, d_, nx, ny, nz] = sums.map(|v| v.reduce_add());
            let dy = py - s.xy.y;
            let gr = &mut grads[j as usize];
            gr.opacity += op;
            // sigma = a/2 dx^2 + b dx dy + c/2 dy^2 with dy shared by the row: the sums of
            // v_sigma dx^k give the conic's and the mean's gradients.
            gr.conic += Vec3::new(0.5 * s2, s1 * dy, 0.5 * dy * dy * s0);
            let cc = s.conic;
            // d = pixel - mean, so d(sigma)/d(mean) is minus d(sigma)/d(d).
            gr.xy -= Vec2::new(cc.x * s1 + cc.y * dy * s0, cc.y * s1 + cc.z * dy * s0);
            gr.color += Vec3::new(r_, g_, b_);
            gr.depth += d_;
            gr.normal += Vec3::new(nx, ny, nz);
        }
    }
}
