//! L_rgb = (1 - lambda) L1 + lambda D-SSIM for the CPU backend: the loss of `image_loss`'s
//! reference, computed straight from the rasterizer's [H*W][8] image and written into the
//! RGB channels of the upstream gradient. The image's rows are cut into bands, in parallel
//! (rayon); each band streams its rows per channel through three steps, each as soon as the
//! rows it needs exist: the five moment rows made and blurred horizontally; their vertical
//! blur, SSIM and its three gradient rows, blurred horizontally; their vertical blur and the
//! upstream gradient. Only the last `RING` rows of each blurred map are kept, so a band's
//! work stays in cache (a band recomputes the few rows its neighbours also need); the
//! vertical blurs make `BLOCK` rows at a time, each source row loaded once for all. The blurs
//! and SSIM run in `simd` lanes, eight compiled for AVX2 where the CPU has it (`simd::avx2`,
//! one dispatch a row), `simd::Lane` otherwise; every tap is added in the reference's order,
//! so neither lanes nor bands change a bit. Rows are kept between steps.

use rayon::prelude::*;

use super::image_loss::{ssim_at, window, RgbLoss, WINDOW};
use crate::simd::{self, load, on_lanes, store, Simd};
use crate::splat::IMAGE_CHANNELS;

/// The loss's state kept between calls: scratch rows of each band of image rows.
#[derive(Default)]
pub struct CpuRgbLoss {
    /// Whether the rows run on eight lanes compiled for AVX2 (`new`: where the CPU has it).
    eight: bool,
    bands: Vec<BandRows>,
    /// Per row and channel ([row][3]), its L1 and SSIM sums, added channel by channel in row
    /// order so that the loss does not depend on the bands or on how rayon ran them.
    row_sums: Vec<(f64, f64)>,
}

/// The rows one band of the image works in (`CpuRgbLoss::run`): per channel its rings, and
/// scratch rows.
#[derive(Default)]
struct BandRows {
    rings: [Rings; 3],
    /// `ROWS` rows of the image's width, laid out as `SQUARES`..`OUT` say.
    rows: Vec<f32>,
}

/// One channel's last `RING` rows of each map that is blurred vertically, and of x and y
/// (a row's SSIM and gradient come R and 2R rows after its moments): map k's row r at
/// `(k * RING + r % RING) * w`.
#[derive(Default)]
struct Rings {
    /// The horizontal blurs of x, y, xx, yy, xy.
    moments: Vec<f32>,
    /// The horizontal blurs of SSIM's three gradient maps.
    grads: Vec<f32>,
    xy: Vec<f32>,
}

/// Fewest image rows a band takes: each band computes `2 * WINDOW - 2` rows of moments and
/// `WINDOW - 1` of SSIM beyond its own, which its neighbours compute too.
const MIN_BAND_ROWS: usize = 32;

const R: usize = WINDOW / 2;
/// Rows of SSIM and of the gradient a band makes at once: one pass down a column group
/// blurs them all, each tap's row loaded once for all of them (row by row, each of the 11
/// loads fed one multiply-add and the loads were the bound).
const BLOCK: usize = 4;
/// Rows a ring keeps: a block's vertical blur reads `BLOCK + 2R` rows of a map.
const RING: usize = 16;
/// A band's scratch rows (in rows of the image's width), from these offsets: x^2, y^2 and xy
/// (3); the moments' vertical blurs, five per row of a block; SSIM's three gradient maps and
/// SSIM (4); the gradient maps' vertical blurs, three per row of a block; the three
/// channels' gradient rows of a block.
const SQUARES: usize = 0;
const MU: usize = 3;
const SSIM: usize = MU + 5 * BLOCK;
const BLURRED: usize = SSIM + 4;
const OUT: usize = BLURRED + 3 * BLOCK;
const ROWS: usize = OUT + 3 * BLOCK;
/// Groups of lanes a blur computes at once: eight chains of dependent multiply-adds keep two
/// FMA units busy through their four-cycle latency (four did for separate adds).
const GROUPS: usize = 8;

/// `G` groups of `L::N` outputs of a blur from column `x` of `out`: tap i reads `tap(i)` (from
/// the first output's source on), the taps in `taps` added in order (`Simd::mul_add`). Several
/// groups at once because each output's taps are one chain of dependent multiply-adds (see
/// `GROUPS`). One bounds check a tap for all the groups' loads.
#[inline(always)]
fn blur_lanes<'a, L: Simd, const G: usize>(
    k: &[f32; WINDOW],
    taps: std::ops::Range<usize>,
    tap: impl Fn(usize) -> &'a [f32],
    out: &mut [f32],
    x: usize,
) {
    let lanes = L::N;
    let mut acc = [L::ZERO; G];
    for i in taps {
        let kv = L::splat(k[i]);
        let src = &tap(i)[..G * lanes];
        for (g, a) in acc.iter_mut().enumerate() {
            *a = kv.mul_add(load::<L>(src, g * lanes), *a);
        }
    }
    for (g, a) in acc.into_iter().enumerate() {
        store(out, x + g * lanes, a);
    }
}

/// One row of the horizontal zero-padded blur: the interior `L::N` outputs at a time (each
/// output's taps added in the same order as the scalar edges).
#[inline(always)]
fn blur_row<L: Simd>(src: &[f32], out: &mut [f32], k: &[f32; WINDOW]) {
    let w = src.len();
    // Taps i0..i1 reach columns x + i - R inside the row (a test a tap was a good part of
    // the edges' time).
    let edge = |x: usize| {
        let (i0, i1) = (R.saturating_sub(x), WINDOW.min(w + R - x));
        let mut acc = 0.0;
        for (kv, v) in k[i0..i1].iter().zip(&src[x + i0 - R..]) {
            acc += kv * v;
        }
        acc
    };
    let lanes = L::N;
    let mut x = 0;
    while x < w.min(R) {
        out[x] = edge(x);
        x += 1;
    }
    while x + GROUPS * lanes + R <= w {
        let win = &src[x - R..];
        blur_lanes::<L, GROUPS>(k, 0..WINDOW, |i| &win[i..], out, x);
        x += GROUPS * lanes;
    }
    // The rest of a row in fewer chains: one at a time they waited on each other's latency.
    while x + 4 * lanes + R <= w {
        let win = &src[x - R..];
        blur_lanes::<L, 4>(k, 0..WINDOW, |i| &win[i..], out, x);
        x += 4 * lanes;
    }
    while x + lanes + R <= w {
        let win = &src[x - R..];
        blur_lanes::<L, 1>(k, 0..WINDOW, |i| &win[i..], out, x);
        x += lanes;
    }
    while x < w {
        out[x] = edge(x);
        x += 1;
    }
}

/// Row `y` of the vertical zero-padded blur of an image of `h` rows into `out` (w), the taps
/// added top to bottom, `L::N` columns at a time held in a register across the taps. `ring`
/// holds the image's rows that the taps reach, row r at `(r % RING) * w`: a band keeps only
/// the last `RING` rows of each map it blurs (see `CpuRgbLoss::run`).
#[inline(always)]
fn vblur_row<L: Simd>(
    ring: &[f32],
    w: usize,
    h: usize,
    y: usize,
    k: &[f32; WINDOW],
    out: &mut [f32],
) {
    // Taps i0..i1 reach rows y + i - R inside the image.
    let (i0, i1) = (R.saturating_sub(y), WINDOW.min(h + R - y));
    let at = |i: usize, x: usize| ((y + i - R) % RING) * w + x;
    let lanes = L::N;
    let mut x = 0;
    while x + GROUPS * lanes <= w {
        blur_lanes::<L, GROUPS>(k, i0..i1, |i| &ring[at(i, x)..], out, x);
        x += GROUPS * lanes;
    }
    while x + 4 * lanes <= w {
        blur_lanes::<L, 4>(k, i0..i1, |i| &ring[at(i, x)..], out, x);
        x += 4 * lanes;
    }
    while x + lanes <= w {
        blur_lanes::<L, 1>(k, i0..i1, |i| &ring[at(i, x)..], out, x);
        x += lanes;
    }
    for (x, o) in out.iter_mut().enumerate().skip(x) {
        let mut acc = 0.0;
        for (i, &kv) in k.iter().enumerate().take(i1).skip(i0) {
            acc += kv * ring[at(i, x)];
        }
        *o = acc;
    }
}

/// Rows `y..y + n` (n <= `BLOCK`) of the vertical blur of a ring (as `vblur_row`) into `out`,
/// row b at `b * stride`. Away from the image's top and bottom, `G` lane groups of the `n`
/// rows at once: each of the `n + 2R` rows the taps reach loaded once and fed to every output
/// it is a tap of, each output's taps still added top to bottom, so the bits are
/// `vblur_row`'s; by the edges, row by row.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn vblur_rows<L: Simd>(
    ring: &[f32],
    w: usize,
    h: usize,
    y: usize,
    n: usize,
    k: &[f32; WINDOW],
    out: &mut [f32],
    stride: usize,
) {
    if n != BLOCK || y < R || y + BLOCK + R > h {
        for b in 0..n {
            vblur_row::<L>(ring, w, h, y + b, k, &mut out[b * stride..b * stride + w]);
        }
        return;
    }
    let lanes = L::N;
    let mut x = 0;
    while x + 2 * lanes <= w {
        vblur_block::<L, 2>(ring, w, y, k, out, stride, x);
        x += 2 * lanes;
    }
    while x + lanes <= w {
        vblur_block::<L, 1>(ring, w, y, k, out, stride, x);
        x += lanes;
    }
    // The last columns one by one, as `vblur_row` adds them.
    for b in 0..BLOCK {
        for xx in x..w {
            let mut acc = 0.0;
            for (i, &kv) in k.iter().enumerate() {
                acc += kv * ring[((y + b + i - R) % RING) * w + xx];
            }
            out[b * stride + xx] = acc;
        }
    }
}

/// `G` lane groups from column `x` of `BLOCK` interior rows from `y` (see `vblur_rows`).
#[inline(always)]
fn vblur_block<L: Simd, const G: usize>(
    ring: &[f32],
    w: usize,
    y: usize,
    k: &[f32; WINDOW],
    out: &mut [f32],
    stride: usize,
    x: usize,
) {
    let lanes = L::N;
    let mut acc = [[L::ZERO; G]; BLOCK];
    // Input row y - R + r is tap r - b of output row y + b.
    for r in 0..BLOCK + 2 * R {
        let row = &ring[((y + r - R) % RING) * w + x..][..G * lanes];
        let v: [L; G] = std::array::from_fn(|g| load::<L>(row, g * lanes));
        for (b, acc) in acc.iter_mut().enumerate() {
            if r >= b && r - b < WINDOW {
                let kv = L::splat(k[r - b]);
                for (a, &v) in acc.iter_mut().zip(&v) {
                    *a = kv.mul_add(v, *a);
                }
            }
        }
    }
    for (b, acc) in acc.into_iter().enumerate() {
        for (g, a) in acc.into_iter().enumerate() {
            store(out, b * stride + x + g * lanes, a);
        }
    }
}

/// SSIM and its three gradient maps along a row, `L::N` pixels at a time (the moments'
/// rows in `mu`, five of `w`; the pixel weights `m`), the rest one by one: the same bits.
#[inline(always)]
fn ssim_row<L: Simd>(mu: &[f32], m: Option<&[f32]>, s: &mut [f32], g: [&mut [f32]; 3]) {
    let w = s.len();
    let [g_mu, g_xx, g_xy] = g;
    let lanes = L::N;
    let mut x = 0;
    while x + lanes <= w {
        let ld = |k: usize| load::<L>(mu, k * w + x);
        let mp = m.map_or(L::ONE, |m| load(m, x));
        let (v, a, b, c) = ssim_at(ld(0), ld(1), ld(2), ld(3), ld(4), mp);
        store(s, x, v);
        store(g_mu, x, a);
        store(g_xx, x, b);
        store(g_xy, x, c);
        x += lanes;
    }
    for x in x..w {
        let mp = m.map_or(1.0, |m| m[x]);
        let v = |k: usize| mu[k * w + x];
        (s[x], g_mu[x], g_xx[x], g_xy[x]) = ssim_at(v(0), v(1), v(2), v(3), v(4), mp);
    }
}

/// A row's sums of m |x - y| and m SSIM, `L::N` pixels at a time into lane sums (then the
/// rest), added up in f64 at the end of the row: a fixed order on any thread.
#[inline(always)]
fn sums_row<L: Simd>(x: &[f32], y: &[f32], s: &[f32], m: Option<&[f32]>) -> (f64, f64) {
    let w = s.len();
    let lanes = L::N;
    let (mut l1, mut ss) = (L::ZERO, L::ZERO);
    let mut i = 0;
    while i + lanes <= w {
        let mp = m.map_or(L::ONE, |m| load(m, i));
        let d = load::<L>(x, i) - load::<L>(y, i);
        l1 += mp * d.abs();
        ss += mp * load::<L>(s, i);
        i += lanes;
    }
    let (mut l1, mut ss) = (l1.reduce_add() as f64, ss.reduce_add() as f64);
    for i in i..w {
        let mp = m.map_or(1.0, |m| m[i]);
        l1 += (mp * (x[i] - y[i]).abs()) as f64;
        ss += (mp * s[i]) as f64;
    }
    (l1, ss)
}

/// A row of dL/d(channel) into `out`: L1's sign and the gradient maps' vertical blurs `b`
/// (three rows of `w`), `L::N` pixels at a time, then the rest, in the same operations.
#[inline(always)]
fn gradient_row<L: Simd>(
    x: &[f32],
    y: &[f32],
    b: &[f32],
    m: Option<&[f32]>,
    (inv, lambda): (f32, f32),
    out: &mut [f32],
) {
    #[inline(always)]
    fn at<T: super::image_loss::Arith>(x: T, y: T, b: [T; 3], m: T, sign: T, k: (f32, f32)) -> T {
        let c = T::of;
        let dssim = b[0] + c(2.0) * x * b[1] + y * b[2];
        // D-SSIM = 1 - SSIM, so its gradient is minus SSIM's.
        c(k.0) * (c(1.0 - k.1) * m * sign - c(k.1) * dssim)
    }
    let w = out.len();
    let lanes = L::N;
    let mut i = 0;
    while i + lanes <= w {
        let (xv, yv) = (load::<L>(x, i), load::<L>(y, i));
        let d = xv - yv;
        let sign = d
            .simd_gt(L::ZERO)
            .select(L::ONE, d.simd_lt(L::ZERO).select(-L::ONE, L::ZERO));
        let bv = [load(b, i), load(b, w + i), load(b, 2 * w + i)];
        let mp = m.map_or(L::ONE, |m| load(m, i));
        store(out, i, at(xv, yv, bv, mp, sign, (inv, lambda)));
        i += lanes;
    }
    for i in i..w {
        let d = x[i] - y[i];
        let sign = if d > 0.0 {
            1.0
        } else if d < 0.0 {
            -1.0
        } else {
            0.0
        };
        let mp = m.map_or(1.0, |m| m[i]);
        out[i] = at(
            x[i],
            y[i],
            [b[i], b[w + i], b[2 * w + i]],
            mp,
            sign,
            (inv, lambda),
        );
    }
}

impl CpuRgbLoss {
    pub fn new() -> Self {
        Self {
            eight: simd::has_avx2(),
            ..Self::default()
        }
    }

    /// The loss of `image`'s RGB against `target` (H*W*3 in [0, 1]), as the weighted mean of
    /// `image_loss::rgb_loss_weighted`, with dL/d(rgb) written into the first three floats of
    /// each pixel of `upstream` ([H*W][8]; the other channels are left as they are).
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &mut self,
        image: &[f32],
        target: &[f32],
        w: usize,
        h: usize,
        ssim_weight: f32,
        weights: Option<&[f32]>,
        upstream: &mut [f32],
    ) -> RgbLoss {
        let n = w * h;
        let count = match weights {
            Some(m) => m.iter().map(|&v| v as f64).sum::<f64>() as f32,
            None => n as f32,
        };
        if count <= 0.0 || n == 0 {
            for u in upstream.chunks_exact_mut(IMAGE_CHANNELS) {
                u[..3].fill(0.0);
            }
            return RgbLoss::default();
        }
        // Bands of rows, one a thread (or more where the image is tall): each streams its
        // rows through `BandRows`, which stay in cache, where whole-image maps (ten of them,
        // 1.2 MB each at 640x480) went to memory and back on every pass.
        let threads = rayon::current_num_threads().max(1);
        let band = h.div_ceil(threads).max(MIN_BAND_ROWS).min(h);
        self.bands.resize_with(h.div_ceil(band), BandRows::default);
        self.row_sums.clear();
        self.row_sums.resize(3 * h, (0.0, 0.0));
        let pass = Band {
            image,
            target,
            weights,
            w,
            h,
            k: window(),
            eight: self.eight,
            inv: 1.0 / (3.0 * count),
            ssim_weight,
        };
        upstream
            .par_chunks_mut(IMAGE_CHANNELS * w * band)
            .zip(self.row_sums.par_chunks_mut(3 * band))
            .zip(self.bands.par_iter_mut())
            .enumerate()
            .for_each(|(b, ((up, sums), rows))| pass.run(b * band, up, sums, rows));
        let (mut l1, mut ssim_sum) = (0.0f64, 0.0f64);
        for c in 0..3 {
            for &(cl1, cssim) in self.row_sums.iter().skip(c).step_by(3) {
                l1 += cl1;
                ssim_sum += cssim;
            }
        }
        let l1 = (l1 / (3.0 * count as f64)) as f32;
        let ssim = (ssim_sum / (3.0 * count as f64)) as f32;
        RgbLoss {
            loss: (1.0 - ssim_weight) * l1 + ssim_weight * (1.0 - ssim),
            l1,
            ssim,
        }
    }
}

/// What every band of `CpuRgbLoss::run` reads.
struct Band<'a> {
    image: &'a [f32],
    target: &'a [f32],
    weights: Option<&'a [f32]>,
    w: usize,
    h: usize,
    k: [f32; WINDOW],
    eight: bool,
    /// 1 / (3 * the weights' sum): the mean's factor.
    inv: f32,
    ssim_weight: f32,
}

impl Band<'_> {
    /// The rows from `y0` that `up` holds ([rows][w][8]): the moments' rows from 2R above
    /// to 2R below, SSIM's from R above to R below, each as soon as the rows it blurs are
    /// made (SSIM and the gradient `BLOCK` rows at a time), the three channels together, so
    /// that every map is read while it is in cache and `up` is written once. Each row's sums
    /// into `sums` ([rows][3]).
    fn run(&self, y0: usize, up: &mut [f32], sums: &mut [(f64, f64)], band: &mut BandRows) {
        let (w, h) = (self.w, self.h);
        let y1 = y0 + up.len() / (IMAGE_CHANNELS * w);
        for ring in &mut band.rings {
            ring.moments.resize(5 * RING * w, 0.0);
            ring.grads.resize(3 * RING * w, 0.0);
            ring.xy.resize(2 * RING * w, 0.0);
        }
        let rows = &mut band.rows;
        rows.resize(ROWS * w, 0.0);
        let mut next_m = y0.saturating_sub(2 * R);
        let mut next_s = y0.saturating_sub(R);
        let mut y = y0;
        while y < y1 {
            let y_end = (y + BLOCK).min(y1);
            // The gradient rows y..y_end blur SSIM's rows down to y_end - 1 + R, each of which
            // blurs the moments' rows down to R below it.
            while next_s < (y_end + R).min(h) {
                let s_end = (next_s + BLOCK).min((y_end + R).min(h));
                while next_m < (s_end + R).min(h) {
                    for (c, ring) in band.rings.iter_mut().enumerate() {
                        self.moments(c, next_m, ring, rows);
                    }
                    next_m += 1;
                }
                for (c, ring) in band.rings.iter_mut().enumerate() {
                    self.ssim(next_s..s_end, (y0..y1, &mut *sums), c, ring, rows);
                }
                next_s = s_end;
            }
            for (c, ring) in band.rings.iter().enumerate() {
                self.gradient(y..y_end, ring, rows, c);
            }
            let out = &rows[OUT * w..(OUT + 3 * BLOCK) * w];
            for (b, yy) in (y..y_end).enumerate() {
                let at = (yy - y0) * IMAGE_CHANNELS * w;
                let up = &mut up[at..at + IMAGE_CHANNELS * w];
                let row = |c: usize| &out[(c * BLOCK + b) * w..(c * BLOCK + b + 1) * w];
                for (((u, &r), &g), &b) in up
                    .chunks_exact_mut(IMAGE_CHANNELS)
                    .zip(row(0))
                    .zip(row(1))
                    .zip(row(2))
                {
                    u[..3].copy_from_slice(&[r, g, b]);
                }
            }
            y = y_end;
        }
    }

    /// Row `y` of x and y in channel `c` into their ring, their squares and product, the
    /// five blurred horizontally into the moments' ring.
    fn moments(&self, c: usize, y: usize, ring: &mut Rings, rows: &mut [f32]) {
        let (w, k, eight) = (self.w, &self.k, self.eight);
        let slot = y % RING;
        let (xr, yr) = ring.xy.split_at_mut(RING * w);
        let x = &mut xr[slot * w..(slot + 1) * w];
        let yv = &mut yr[slot * w..(slot + 1) * w];
        let (sq, rest) = rows[SQUARES * w..(SQUARES + 3) * w].split_at_mut(w);
        let (sq2, prod) = rest.split_at_mut(w);
        let image = &self.image[y * w * IMAGE_CHANNELS..(y + 1) * w * IMAGE_CHANNELS];
        let target = &self.target[y * w * 3..(y + 1) * w * 3];
        for (((((px, t), a), b), (aa, bb)), ab) in image
            .chunks_exact(IMAGE_CHANNELS)
            .zip(target.chunks_exact(3))
            .zip(x.iter_mut())
            .zip(yv.iter_mut())
            .zip(sq.iter_mut().zip(sq2.iter_mut()))
            .zip(prod.iter_mut())
        {
            (*a, *b) = (px[c], t[c]);
            (*aa, *bb, *ab) = (*a * *a, *b * *b, *a * *b);
        }
        let mut out = ring.moments.chunks_exact_mut(w).skip(slot).step_by(RING);
        for src in [&*x, &*yv, &*sq, &*sq2, &*prod] {
            let out = out.next().expect("five moments");
            on_lanes!(eight, simd::Lane, blur_row(src, out, &k));
        }
    }

    /// Rows `ys` of the moments' vertical blurs, SSIM and its gradient maps, those blurred
    /// horizontally into the gradients' ring; the L1 and SSIM sums of channel `c` of each row
    /// inside the band's own rows into their slot of `sums`.
    fn ssim(
        &self,
        ys: std::ops::Range<usize>,
        (own, sums): (std::ops::Range<usize>, &mut [(f64, f64)]),
        c: usize,
        ring: &mut Rings,
        rows: &mut [f32],
    ) {
        let (w, h, k, eight) = (self.w, self.h, &self.k, self.eight);
        let n = ys.len();
        let (mu, rest) = rows[MU * w..(SSIM + 4) * w].split_at_mut(5 * BLOCK * w);
        for (m, src) in ring.moments.chunks_exact(RING * w).enumerate() {
            let out = &mut mu[m * w..];
            on_lanes!(
                eight,
                simd::Lane,
                vblur_rows(src, w, h, ys.start, n, &k, out, 5 * w)
            );
        }
        for (b, y) in ys.enumerate() {
            let mu = &mu[b * 5 * w..(b + 1) * 5 * w];
            let (g_mu, rest) = rest.split_at_mut(w);
            let (g_xx, rest) = rest.split_at_mut(w);
            let (g_xy, s) = rest.split_at_mut(w);
            let m_row = self.weights.map(|m| &m[y * w..(y + 1) * w]);
            let g = [&mut *g_mu, &mut *g_xx, &mut *g_xy];
            on_lanes!(eight, simd::Lane, ssim_row(mu, m_row, s, g));
            if own.contains(&y) {
                let slot = (y % RING) * w;
                let (x, yv) = ring.xy.split_at(RING * w);
                let (x, yv) = (&x[slot..slot + w], &yv[slot..slot + w]);
                let s = &*s;
                sums[(y - own.start) * 3 + c] =
                    on_lanes!(eight, simd::Lane, sums_row(x, yv, s, m_row));
            }
            let slot = y % RING;
            let mut out = ring.grads.chunks_exact_mut(w).skip(slot).step_by(RING);
            for src in [&*g_mu, &*g_xx, &*g_xy] {
                let out = out.next().expect("three gradient maps");
                on_lanes!(eight, simd::Lane, blur_row(src, out, &k));
            }
        }
    }

    /// Rows `ys` of dL/d(channel `c`) into the output rows (channel c's row b at
    /// `OUT + c * BLOCK + b`): the gradient maps' vertical blurs and L1's sign.
    fn gradient(&self, ys: std::ops::Range<usize>, ring: &Rings, rows: &mut [f32], c: usize) {
        let (w, h, k, eight) = (self.w, self.h, &self.k, self.eight);
        let n = ys.len();
        let (b_rows, out) = rows[BLURRED * w..(OUT + 3 * BLOCK) * w].split_at_mut(3 * BLOCK * w);
        for (m, src) in ring.grads.chunks_exact(RING * w).enumerate() {
            let o = &mut b_rows[m * w..];
            on_lanes!(
                eight,
                simd::Lane,
                vblur_rows(src, w, h, ys.start, n, &k, o, 3 * w)
            );
        }
        let scale = (self.inv, self.ssim_weight);
        for (b, y) in ys.enumerate() {
            let slot = (y % RING) * w;
            let (x, yv) = ring.xy.split_at(RING * w);
            let (x, yv) = (&x[slot..slot + w], &yv[slot..slot + w]);
            let m_row = self.weights.map(|m| &m[y * w..(y + 1) * w]);
            let bl = &b_rows[b * 3 * w..(b + 1) * 3 * w];
            let o = &mut out[(c * BLOCK + b) * w..(c * BLOCK + b + 1) * w];
            on_lanes!(eight, simd::Lane, gradient_row(x, yv, bl, m_row, scale, o));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::image_loss::rgb_loss_weighted;

    /// The fast loss gives the reference's value and gradient, with and without weights, on
    /// an image narrower and shorter than two windows and on a larger one, on the build's
    /// lanes and, where the CPU has AVX2, on eight.
    #[test]
    fn matches_the_reference_loss_and_gradient() {
        let widths: &[bool] = if simd::has_avx2() {
            &[false, true]
        } else {
            eprintln!("eight lanes NOT TESTED: this CPU has no AVX2");
            &[false]
        };
        for (&eight, (w, h)) in widths
            .iter()
            .flat_map(|e| [(e, (13usize, 9usize)), (e, (70, 41))])
        {
            let rgb: Vec<f32> = (0..w * h * 3)
                .map(|i| 0.5 + 0.4 * ((i as f32) * 0.37).sin())
                .collect();
            let target: Vec<f32> = (0..w * h * 3)
                .map(|i| 0.5 + 0.3 * ((i as f32) * 0.11).cos())
                .collect();
            let image: Vec<f32> = rgb
                .chunks_exact(3)
                .flat_map(|p| [p[0], p[1], p[2], 7.0, 0.0, 0.0, 1.0, 0.9])
                .collect();
            let half: Vec<f32> = (0..w * h)
                .map(|p| if p % w < w / 2 { 1.0 } else { 0.0 })
                .collect();
            for weights in [None, Some(&half[..])] {
                let mut want_g = vec![0.0; rgb.len()];
                let want =
                    rgb_loss_weighted(&rgb, &target, w, h, 0.2, weights, Some((&mut want_g, 1.0)));
                let mut up = vec![5.0; image.len()];
                let mut loss = CpuRgbLoss {
                    eight,
                    ..CpuRgbLoss::default()
                };
                let got = loss.run(&image, &target, w, h, 0.2, weights, &mut up);
                assert!((got.loss - want.loss).abs() < 1e-6, "{got:?} vs {want:?}");
                assert!((got.ssim - want.ssim).abs() < 1e-6, "{got:?} vs {want:?}");
                for (p, u) in up.chunks_exact(IMAGE_CHANNELS).enumerate() {
                    for c in 0..3 {
                        let (g, e) = (u[c], want_g[3 * p + c]);
                        assert!((g - e).abs() < 1e-6 + 1e-4 * e.abs(), "{p}/{c}: {g} vs {e}");
                    }
                    assert_eq!(&u[3..], &[5.0; 5], "the other channels are kept");
                }
            }
        }
    }

    /// The bands a call cuts the rows into follow the thread count; the loss and gradient
    /// are the same bits on one thread (one band) and on three (three bands, each computing
    /// its neighbours' edge rows again), with and without weights.
    #[test]
    fn bands_change_no_bit() {
        let (w, h) = (37usize, 150usize);
        let target: Vec<f32> = (0..w * h * 3)
            .map(|i| 0.5 + 0.3 * ((i as f32) * 0.11).cos())
            .collect();
        let image: Vec<f32> = (0..w * h * IMAGE_CHANNELS)
            .map(|i| 0.5 + 0.4 * ((i as f32) * 0.37).sin())
            .collect();
        let weights: Vec<f32> = (0..w * h).map(|p| (p % 7) as f32 / 6.0).collect();
        for weights in [None, Some(&weights[..])] {
            let run = |threads: usize| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .expect("a pool");
                pool.install(|| {
                    let mut up = vec![0.0; image.len()];
                    let l = CpuRgbLoss::new().run(&image, &target, w, h, 0.2, weights, &mut up);
                    (l, up)
                })
            };
            let (one, up_one) = run(1);
            let (three, up_three) = run(3);
            assert_eq!(one, three);
            assert!(up_one
                .iter()
                .zip(&up_three)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
            assert!(up_one.iter().any(|&v| v != 0.0));
        }
    }

    /// A block of rows blurred down at once is, bit for bit, the rows blurred one by one, at
    /// the image's top and bottom and inside, on the build's lanes and on eight.
    #[test]
    fn block_blur_is_the_row_blur() {
        let (w, h) = (43usize, 30usize);
        let ring: Vec<f32> = (0..RING * w).map(|i| ((i as f32) * 0.731).sin()).collect();
        let k = window();
        for y in 0..=h - BLOCK {
            let mut block = vec![0.0; 2 * BLOCK * w];
            let mut rows = block.clone();
            vblur_rows::<simd::Lane>(&ring, w, h, y, BLOCK, &k, &mut block, 2 * w);
            for b in 0..BLOCK {
                let out = &mut rows[b * 2 * w..b * 2 * w + w];
                vblur_row::<simd::Lane>(&ring, w, h, y + b, &k, out);
            }
            assert_eq!(block, rows, "rows {y}..");
            if simd::has_avx2() {
                let (mut b8, mut r8) = (vec![0.0; 2 * BLOCK * w], vec![0.0; 2 * BLOCK * w]);
                simd::avx2(|| {
                    vblur_rows::<simd::X8>(&ring, w, h, y, BLOCK, &k, &mut b8, 2 * w);
                    for b in 0..BLOCK {
                        let out = &mut r8[b * 2 * w..b * 2 * w + w];
                        vblur_row::<simd::X8>(&ring, w, h, y + b, &k, out);
                    }
                })
                .expect("AVX2");
                assert_eq!(b8, r8, "eight lanes, rows {y}..");
            }
        }
    }
}
