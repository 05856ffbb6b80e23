//! The CPU rasterizer's tile stages over pixel lanes: a group of `L::N` pixels of a tile row
//! (four, eight or sixteen, the lane type `L: Simd` the caller picks) composited at once with
//! the same rules as the scalar stages in `composite` (gsplat's classic ones). The forward
//! records, per group, each splat that shaded some of its lanes with exp(-sigma) at each lane
//! (an `Event`; zero where it shaded none), so that the backward walks only those, back to
//! front, with no exponential, no cutoff test and no walk over the splats that shaded nothing;
//! a row's groups are merged by splat so that each splat's gradient is reduced across the
//! row's lanes once (at sixteen lanes a row is one group and nothing is merged). The exponential is
//! `simd::exp`. Everything here is `#[inline(always)]` down to the lanes, so that a kernel
//! inlines whole into `simd::avx2`'s AVX2 function (or `simd::avx512`'s).

use crate::simd::{exp, Simd, X16, X8};

use super::composite::{tile_rect, PixelState, RowSpans, TileSplat};
use super::project::{Grad2d, View, ALPHA_MAX, ALPHA_MIN, T_MIN};
use crate::splat::DisplayChannel;
use glam::{Vec2, Vec3};

/// Groups in a tile row at four lanes (at eight, the first half; at sixteen, the first).
const MAX_GROUPS: usize = (crate::gpu::TILE_SIZE / 4) as usize;

/// The widest lane type's lanes.
const MAX_LANES: usize = 16;

/// Each lane's index as a float.
#[inline(always)]
fn lane_ids<L: Simd>() -> L {
    let mut a = L::Array::default();
    for (k, v) in a.as_mut().iter_mut().enumerate() {
        *v = k as f32;
    }
    L::from_array(a)
}

/// One group of up to sixteen pixels of a tile row: their centres' x (the row's y is shared),
/// the rays' x at camera z 1, and which lanes are pixels of the image.
#[derive(Clone, Copy)]
struct Group<L> {
    /// Tile-local column of lane 0.
    col0: u16,
    px: L,
    py: f32,
    ray_x: L,
    ray_y: f32,
    live: L,
}

impl<L: Simd> Group<L> {
    #[inline(always)]
    fn new(view: &View, x0: u32, col0: u32, cols: u32, y: u32) -> Self {
        let px = L::splat((x0 + col0) as f32 + 0.5) + lane_ids();
        let py = y as f32 + 0.5;
        Group {
            col0: col0 as u16,
            px,
            py,
            ray_x: (px - L::splat(view.cx)) / L::splat(view.fx),
            ray_y: (py - view.cy) / view.fy,
            live: lane_ids::<L>().simd_lt(L::splat((cols - col0).min(L::N as u32) as f32)),
        }
    }

    /// The splat's exponent at each lane and the lanes' x offsets from its centre (the row's
    /// y offset is the scalar `py - s.xy.y`), in the scalar `TileSplat::sigma`'s order.
    #[inline(always)]
    fn sigma(&self, s: &TileSplat) -> (L, L, f32) {
        let dx = self.px - L::splat(s.xy.x);
        let dy = self.py - s.xy.y;
        let (a, b, c) = (s.conic.x, s.conic.y, s.conic.z);
        let sigma = L::splat(0.5) * (L::splat(a) * dx * dx + L::splat(c * dy * dy))
            + L::splat(b) * dx * L::splat(dy);
        (sigma, dx, dy)
    }

    /// The plane-depth ratio of each lane (see `project::plane_depth_ratio`).
    #[inline(always)]
    fn depth_ratio(&self, view: &View, s: &TileSplat) -> L {
        if !view.plane_depth {
            return L::ONE;
        }
        let n = s.n_cam;
        let den = L::splat(n.x) * self.ray_x + L::splat(n.y * self.ray_y + n.z);
        let ratio = (L::splat(s.plane_num) / den)
            .fast_max(L::splat(0.5))
            .fast_min(L::splat(2.0));
        den.abs().simd_lt(L::splat(1e-6)).select(L::ONE, ratio)
    }
}

/// Spans a group's falloffs are computed for at a time, ahead of their compositing.
const AHEAD: usize = 16;

/// Walks the spans of row `r` that reach the group front to back with gsplat's rules, handing
/// `shade` each splat that shades some lane: its index, the splat, exp(-sigma) at the lanes it
/// shades and their blending weights alpha T (both zero elsewhere). Returns each lane's final
/// transmittance and the end of its run (the last contributor's index + 1, as a float).
///
/// In two passes over each `AHEAD` spans: their exponents, falloffs and alphas first, which
/// depend on nothing the compositing changes (work the CPU can overlap), then their
/// compositing in order, whose only long dependency is the transmittance. The one-pass walk
/// took about 94 cycles a span at eight lanes (sensor_room, the tile phase's time over the
/// spans walked), each span's exponential behind the branch on the last one's lanes; this
/// order measured a few per cent faster (four lanes 7%, eight within the machine's noise).
/// The arithmetic is the one-pass walk's: the same bits; what it costs is the exponentials of
/// up to `AHEAD` spans past the point where every lane is opaque.
#[inline(always)]
fn composite_group<L: Simd>(
    splats: &[TileSplat],
    rows: &RowSpans,
    r: usize,
    g: &Group<L>,
    mut shade: impl FnMut(usize, &TileSplat, L, L),
) -> (L, L) {
    let mut t = L::ONE;
    let mut end = L::ZERO;
    let mut active = g.live;
    let mut gauss_at = [L::ZERO; AHEAD];
    let mut alpha_at = [L::ZERO; AHEAD];
    let mut ok_at = [L::ZERO; AHEAD];
    for spans in rows.group(r, g.col0 as usize / L::N).chunks(AHEAD) {
        for (k, span) in spans.iter().enumerate() {
            let s = &splats[span.j as usize];
            let (sigma, _, _) = g.sigma(s);
            let ok = sigma.simd_le(L::splat(s.sigma_cut)) & sigma.simd_ge(L::ZERO);
            let gauss = exp(-sigma);
            // `fast_min` and `fast_max` throughout: `min`'s NaN rule costs four more SSE2
            // instructions, and the lanes these kernels keep hold no NaN.
            let alpha = (L::splat(s.opacity) * gauss).fast_min(L::splat(ALPHA_MAX));
            gauss_at[k] = gauss;
            alpha_at[k] = alpha;
            ok_at[k] = ok & alpha.simd_ge(L::splat(ALPHA_MIN));
        }
        for (k, span) in spans.iter().enumerate() {
            let mut ok = active & ok_at[k];
            if ok.none() {
                continue;
            }
            let (j, alpha) = (span.j as usize, alpha_at[k]);
            let next_t = t * (L::ONE - alpha);
            let stop = ok & next_t.simd_le(L::splat(T_MIN));
            active &= !stop;
            ok &= !stop;
            if ok.any() {
                shade(
                    j,
                    &splats[j],
                    ok.select(gauss_at[k], L::ZERO),
                    ok.select(alpha * t, L::ZERO),
                );
                end = ok.select(L::splat((j + 1) as f32), end);
                t = ok.select(next_t, t);
            }
            if active.none() {
                return (t, end);
            }
        }
    }
    (t, end)
}

/// Where the groups of tile `(tx, ty)` start, row by row: (tile-local row, image row,
/// tile-local column of lane 0). Plain numbers: the caller makes each `Group` in its own
/// body, because a closure here that made them was compiled apart from the AVX-512 function
/// the kernel runs in, its lane operations calls (measured: 1% of a step in calls).
#[inline(always)]
fn group_starts(
    view: &View,
    tx: u32,
    ty: u32,
    lanes: usize,
) -> impl Iterator<Item = (usize, u32, u32)> {
    let (x0, y0, x1, y1) = tile_rect(view, tx, ty);
    let cols = x1 - x0;
    (y0..y1).flat_map(move |y| {
        (0..cols)
            .step_by(lanes)
            .map(move |c| ((y - y0) as usize, y, c))
    })
}

/// The image row index and columns of a group's live lanes: (lane, pixel index in `rows_of`'s
/// frame, x), for pixels whose row is `y - band_y0`.
#[inline(always)]
fn lane_pixels<L: Simd>(
    view: &View,
    g: &Group<L>,
    band_y0: u32,
) -> impl Iterator<Item = (usize, usize)> {
    let w = view.width as usize;
    let row = (g.py as u32 - band_y0) as usize;
    let x_first = (g.px.to_array().as_ref()[0] - 0.5) as usize;
    let n = g.live.count_true() as usize;
    (0..n).map(move |k| (k, row * w + x_first + k))
}

/// A splat that shaded some lanes of a group, as the forward records it for the backward:
/// its index in the tile's list and exp(-sigma) at each lane (zero at the lanes it did not
/// shade, which makes its alpha there zero, its weight zero and its step back a no-op).
#[derive(Clone, Copy, Default)]
pub(super) struct Event<L: Simd> {
    pub gauss: L::Array,
    pub j: u32,
}

/// The four-lane kernels' lanes.
pub(super) type F4 = wide::f32x4;

/// A band's events, of the kernel width that ran (the other stays empty): the first `used`
/// of the vector are this render's. The vector keeps its length between renders, so that
/// growing it ahead of a group writes only what it has never held (sized to the group's
/// bound every time, it wrote a default event for every span that reached a group, as many
/// bytes again as the events).
#[derive(Default)]
pub(super) struct BandEvents {
    four: Vec<Event<F4>>,
    eight: Vec<Event<X8>>,
    sixteen: Vec<Event<X16>>,
    used: usize,
}

impl BandEvents {
    pub fn clear(&mut self) {
        self.used = 0;
    }
}

/// A lane type the rasterizer's kernels run on, and where its events go.
pub(super) trait KernelLanes: Simd {
    fn events(b: &BandEvents) -> &Vec<Event<Self>>;
    fn events_mut(b: &mut BandEvents) -> &mut Vec<Event<Self>>;
}

impl KernelLanes for F4 {
    fn events(b: &BandEvents) -> &Vec<Event<F4>> {
        &b.four
    }
    fn events_mut(b: &mut BandEvents) -> &mut Vec<Event<F4>> {
        &mut b.four
    }
}

impl KernelLanes for X8 {
    fn events(b: &BandEvents) -> &Vec<Event<X8>> {
        &b.eight
    }
    fn events_mut(b: &mut BandEvents) -> &mut Vec<Event<X8>> {
        &mut b.eight
    }
}

impl KernelLanes for X16 {
    fn events(b: &BandEvents) -> &Vec<Event<X16>> {
        &b.sixteen
    }
    fn events_mut(b: &mut BandEvents) -> &mut Vec<Event<X16>> {
        &mut b.sixteen
    }
}

/// `composite::forward_tile` over lanes: composites tile `(tx, ty)` of a band of whole tile
/// rows into `image` (`[W][8]` floats a row) and `state`, and appends each group's events to
/// the band's `events` (every lane's `PixelState::first` and `count` name its group's).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) fn forward_tile<L: KernelLanes>(
    view: &View,
    splats: &[TileSplat],
    tx: u32,
    ty: u32,
    band_y0: u32,
    image: &mut [f32],
    state: &mut [PixelState],
    events: &mut BandEvents,
    rows: &mut RowSpans,
) {
    let band = events;
    let mut len = band.used;
    let events = L::events_mut(band);
    let (x0, y0, x1, y1) = tile_rect(view, tx, ty);
    rows.build_boxes(splats, x0, y0, y1, x1 - x0, L::N);
    // `events` is grown ahead of each group to hold one event per span of its list (its
    // events are at most that) and written through a cursor: a push's growth call in the loop
    // made the accumulators live in memory.
    for (r, y, c) in group_starts(view, tx, ty, L::N) {
        let g = Group::<L>::new(view, x0, c, x1 - x0, y);
        let zero = L::ZERO;
        let (mut cr, mut cg, mut cb, mut depth) = (zero, zero, zero, zero);
        let (mut nx, mut ny, mut nz) = (zero, zero, zero);
        let first = len as u32;
        let need = len + rows.group(r, g.col0 as usize / L::N).len();
        if events.len() < need {
            events.resize(need, Event::default());
        }
        let (t, end) = composite_group(splats, rows, r, &g, |j, s, gauss, wgt| {
            cr = wgt.mul_add(L::splat(s.color.x), cr);
            cg = wgt.mul_add(L::splat(s.color.y), cg);
            cb = wgt.mul_add(L::splat(s.color.z), cb);
            depth = (wgt * L::splat(s.depth)).mul_add(g.depth_ratio(view, s), depth);
            nx = wgt.mul_add(L::splat(s.normal.x), nx);
            ny = wgt.mul_add(L::splat(s.normal.y), ny);
            nz = wgt.mul_add(L::splat(s.normal.z), nz);
            events[len] = Event {
                gauss: gauss.to_array(),
                j: j as u32,
            };
            len += 1;
        });
        let count = len as u32 - first;
        let a = L::ONE - t;
        let depth = depth / a.fast_max(L::splat(1e-10));
        let ch = [cr, cg, cb, depth, nx, ny, nz, a].map(L::to_array);
        let (t, end) = (t.to_array(), end.to_array());
        for (k, i) in lane_pixels(view, &g, band_y0) {
            let px = &mut image[8 * i..8 * i + 8];
            for (c, v) in px.iter_mut().zip(&ch) {
                *c = v.as_ref()[k];
            }
            state[i] = PixelState {
                t_final: t.as_ref()[k],
                end: end.as_ref()[k] as u32,
                first,
                count,
            };
        }
    }
    band.used = len;
}

/// `composite::display_tile` over lanes: one channel and alpha per pixel, nothing kept.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) fn display_tile<L: Simd>(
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
    rows.build_boxes(splats, x0, y0, y1, x1 - x0, L::N);
    for (r, y, c) in group_starts(view, tx, ty, L::N) {
        let g = Group::<L>::new(view, x0, c, x1 - x0, y);
        let zero = L::ZERO;
        let (mut c0, mut c1, mut c2) = (zero, zero, zero);
        let (t, _) = composite_group(splats, rows, r, &g, |_, s, _, wgt| {
            let v = match channel {
                DisplayChannel::Colour => s.color,
                DisplayChannel::Normal => s.normal,
                DisplayChannel::Depth => {
                    c0 += wgt * L::splat(s.depth) * g.depth_ratio(view, s);
                    return;
                }
            };
            c0 += wgt * L::splat(v.x);
            c1 += wgt * L::splat(v.y);
            c2 += wgt * L::splat(v.z);
        });
        let a = L::ONE - t;
        if channel == DisplayChannel::Depth {
            c0 /= a.fast_max(L::splat(1e-10));
            (c1, c2) = (c0, c0);
        }
        let ch = [c0, c1, c2, a].map(L::to_array);
        for (k, i) in lane_pixels(view, &g, band_y0) {
            image[i] = ch.map(|v| v.as_ref()[k]);
        }
    }
}

/// Per pixel of tile `(tx, ty)` (row-major within the image), the tile-local index of the
/// splat with the largest blending weight, or `u32::MAX` where none shades it.
pub(super) fn dominant_tile<L: Simd>(
    view: &View,
    splats: &[TileSplat],
    tx: u32,
    ty: u32,
    rows: &mut RowSpans,
    mut out: impl FnMut(usize, u32),
) {
    let (x0, y0, x1, y1) = tile_rect(view, tx, ty);
    rows.build_boxes(splats, x0, y0, y1, x1 - x0, L::N);
    for (r, y, c) in group_starts(view, tx, ty, L::N) {
        let g = Group::<L>::new(view, x0, c, x1 - x0, y);
        let mut best = [u32::MAX; MAX_LANES];
        let mut best_w = [0.0f32; MAX_LANES];
        composite_group(splats, rows, r, &g, |j, _, _, wgt| {
            for (k, &w) in wgt.to_array().as_ref().iter().enumerate() {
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

/// The eight channels of the `[8]`-interleaved `buf` at the `n` pixels from `first`, one
/// vector a channel (lanes past `n` zero): the pixels' floats are one contiguous block, read
/// once in order (a strided gather a channel, each read bounds-checked, was 4% of a step).
#[inline(always)]
fn gather_pixels<L: Simd>(buf: &[f32], first: usize, n: usize) -> [L; 8] {
    let block = &buf[8 * first..8 * (first + n)];
    let mut a = [L::Array::default(); 8];
    for (k, px) in block.chunks_exact(8).enumerate() {
        for (c, &v) in px.iter().enumerate() {
            a[c].as_mut()[k] = v;
        }
    }
    [
        L::from_array(a[0]),
        L::from_array(a[1]),
        L::from_array(a[2]),
        L::from_array(a[3]),
        L::from_array(a[4]),
        L::from_array(a[5]),
        L::from_array(a[6]),
        L::from_array(a[7]),
    ]
}

/// What the backward knows of one group of a row: the upstream gradient of its lanes, their
/// final transmittance, its events, and the running transmittance and sums behind the event
/// being visited (back to front).
struct BackGroup<'a, L: Simd> {
    g: Group<L>,
    t_final: L,
    /// The group's events not yet visited, front to back.
    events: &'a [Event<L>],
    /// dL/d(r g b), dL/d(sum of weighted depth), dL/d(normal).
    v: [L; 7],
    v_a: L,
    t: L,
    /// The weighted sum of the splats behind of their features (colour, depth, normal)
    /// dotted with `v`: all the step back needs of those sums, one lane value instead of
    /// seven.
    acc_v: L,
}

impl<'a, L: Simd> BackGroup<'a, L> {
    #[inline(always)]
    fn new(
        view: &View,
        g: Group<L>,
        image: &[f32],
        state: &[PixelState],
        upstream: &[f32],
        events: &'a [Event<L>],
    ) -> Self {
        let mut first = 0;
        let mut n = 0;
        let mut t_final = L::Array::default();
        for (k, i) in lane_pixels(view, &g, 0) {
            if k == 0 {
                first = i;
            }
            t_final.as_mut()[k] = state[i].t_final;
            n = k + 1;
        }
        let st = state[first];
        let u = gather_pixels::<L>(upstream, first, n);
        let im = gather_pixels::<L>(image, first, n);
        let (a_out, ed) = (im[7], im[3]);
        let tiny = L::splat(1e-10);
        let zero = L::ZERO;
        let t_final = L::from_array(t_final);
        // Expected depth = (sum w z) / max(alpha, 1e-10): its gradient splits into the sum
        // and the alpha it is divided by.
        let v_dsum = u[3] / a_out.fast_max(tiny);
        BackGroup {
            g,
            t_final,
            events: &events[st.first as usize..(st.first + st.count) as usize],
            v: [u[0], u[1], u[2], v_dsum, u[4], u[5], u[6]],
            v_a: u[7] - a_out.simd_gt(tiny).select(u[3] * ed / a_out, zero),
            t: t_final,
            acc_v: zero,
        }
    }

    /// The tile-local index of the group's next event back, if any.
    #[inline(always)]
    fn next_j(&self) -> Option<u32> {
        self.events.last().map(|e| e.j)
    }

    /// Steps back over the group's last event (splat `s`) and adds its lanes' shares into
    /// `sums` (see `backward_tile`).
    #[inline(always)]
    fn visit(&mut self, view: &View, s: &TileSplat, sums: &mut [L; 11]) {
        let (e, rest) = self.events.split_last().expect("an event to visit");
        self.events = rest;
        let zero = L::ZERO;
        let sp = L::splat;
        let dx = self.g.px - sp(s.xy.x);
        // Zero where the splat shaded no lane: alpha zero, weight zero, T unchanged.
        let gauss = L::from_array(e.gauss);
        let raw_alpha = sp(s.opacity) * gauss;
        let alpha = raw_alpha.fast_min(sp(ALPHA_MAX));
        let ra = L::ONE / (L::ONE - alpha);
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
        // dL/dalpha = T_final / (1 - alpha) v_a + sum_k (f_k T - acc_k / (1 - alpha)) v_k,
        // the sum taken as T (f . v) - (acc . v) / (1 - alpha).
        let mut fv = feat[0] * self.v[0];
        for (&f, &v) in feat[1..].iter().zip(&self.v[1..]) {
            fv = f.mul_add(v, fv);
        }
        let v_alpha = (self.t_final * ra).mul_add(self.v_a, t.mul_add(fv, -(self.acc_v * ra)));
        self.acc_v = wgt.mul_add(fv, self.acc_v);
        // Clamped alpha passes no gradient to opacity or the falloff.
        let v_alpha = raw_alpha.simd_le(sp(ALPHA_MAX)).select(v_alpha, zero);
        let v_sigma = -alpha * v_alpha;
        sums[0] = gauss.mul_add(v_alpha, sums[0]);
        sums[1] += v_sigma;
        let vdx = v_sigma * dx;
        sums[2] += vdx;
        sums[3] = vdx.mul_add(dx, sums[3]);
        for k in 0..3 {
            sums[4 + k] = wgt.mul_add(self.v[k], sums[4 + k]);
            sums[8 + k] = wgt.mul_add(self.v[4 + k], sums[8 + k]);
        }
        sums[7] = (wgt * self.v[3]).mul_add(ratio, sums[7]);
    }
}

/// `composite::backward_tile` over lanes: adds into `grads` (one per splat of the tile) the
/// gradients of the loss whose image gradient is `upstream` (whole image, `[H*W][8]`) for
/// the pixels of tile `(tx, ty)`, walking each group's events (`events`, its band's) back to
/// front; a splat's shares of a row's groups are summed across them once.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) fn backward_tile<L: KernelLanes>(
    view: &View,
    splats: &[TileSplat],
    tx: u32,
    ty: u32,
    image: &[f32],
    state: &[PixelState],
    events: &BandEvents,
    upstream: &[f32],
    grads: &mut [Grad2d],
) {
    let events = L::events(events);
    let (x0, y0, x1, y1) = tile_rect(view, tx, ty);
    let cols = x1 - x0;
    for y in y0..y1 {
        let mut groups: [Option<BackGroup<L>>; MAX_GROUPS] = std::array::from_fn(|_| None);
        for (slot, c) in groups.iter_mut().zip((0..cols).step_by(L::N)) {
            // A group that no splat shaded has nothing to gather.
            if state[y as usize * view.width as usize + (x0 + c) as usize].count == 0 {
                continue;
            }
            let g = Group::new(view, x0, c, cols, y);
            *slot = Some(BackGroup::new(view, g, image, state, upstream, events));
        }
        let groups = &mut groups[..(cols as usize).div_ceil(L::N)];
        let py = y as f32 + 0.5;
        // The groups' events merged back to front by splat index; a row of one group (a
        // whole tile row at sixteen lanes) has nothing to merge, and the search for the
        // largest next index over the groups was 2.5% of a demo step there.
        let single = groups.len() == 1;
        loop {
            let next = if single {
                groups[0].as_ref().and_then(BackGroup::next_j)
            } else {
                groups.iter().flatten().filter_map(BackGroup::next_j).max()
            };
            let Some(j) = next else { break };
            let s = &splats[j as usize];
            let mut sums = [L::ZERO; 11];
            if single {
                if let Some(g) = &mut groups[0] {
                    g.visit(view, s, &mut sums);
                }
            } else {
                for g in groups.iter_mut().flatten() {
                    if g.next_j() == Some(j) {
                        g.visit(view, s, &mut sums);
                    }
                }
            }
            // Sixteen lanes: the eleven sums in one tree (`X16::reduce_add_16`; the padding
            // is constant zeros that fold away).
            if L::N >= 16 {
                let z = L::ZERO;
                let [op, s0, s1, s2, r_, g_, b_, d_, nx, ny, nz, ..] = L::reduce_add_16([
                    sums[0], sums[1], sums[2], sums[3], sums[4], sums[5], sums[6], sums[7],
                    sums[8], sums[9], sums[10], z, z, z, z, z,
                ]);
                add_row(
                    &mut grads[j as usize],
                    s,
                    py,
                    [op, s0, s1, s2, r_, g_, b_, d_, nx, ny, nz],
                );
                continue;
            }
            let [op, s0, s1, s2, r_, g_, b_, d_] = L::reduce_add_8([
                sums[0], sums[1], sums[2], sums[3], sums[4], sums[5], sums[6], sums[7],
            ]);
            // Eight lanes: the normal's three sums in one more round of eight (the padding's
            // lanes are zero), a third of the instructions of three apart.
            let [nx, ny, nz] = if L::N >= 8 {
                let z = L::ZERO;
                let n = L::reduce_add_8([sums[8], sums[9], sums[10], z, z, z, z, z]);
                [n[0], n[1], n[2]]
            } else {
                [
                    sums[8].reduce_add(),
                    sums[9].reduce_add(),
                    sums[10].reduce_add(),
                ]
            };
            add_row(
                &mut grads[j as usize],
                s,
                py,
                [op, s0, s1, s2, r_, g_, b_, d_, nx, ny, nz],
            );
        }
    }
}

/// Adds into `gr` what splat `s` took from one pixel row at height `py`: its eleven lane
/// sums (opacity, v_sigma dx^0..2, colour, depth, normal).
#[inline(always)]
fn add_row(gr: &mut Grad2d, s: &TileSplat, py: f32, sums: [f32; 11]) {
    let [op, s0, s1, s2, r_, g_, b_, d_, nx, ny, nz] = sums;
    let dy = py - s.xy.y;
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
