//! The rows L_rgb's CPU loss (`super`) is made of, each generic over `simd::Simd` lanes
//! (sixteen under `simd::avx512`, eight under `simd::avx2`, `simd::Lane` otherwise): the separable zero-padded blur across a row
//! and down a ring of rows (one row, or `BLOCK` rows at once), SSIM and its gradient maps, a
//! row's sums and a row of the upstream gradient. Every output's taps are added in the
//! reference's order (`image_loss`), so lanes and blocks change no bit.

use super::super::image_loss::{l1_sign, ssim_at, Arith, WINDOW};
use crate::simd::{load, store, Simd};

pub(super) const R: usize = WINDOW / 2;
/// Rows of SSIM and of the gradient a band makes at once: one pass down a column group
/// blurs them all, each tap's row loaded once for all of them (row by row, each of the 11
/// loads fed one multiply-add and the loads were the bound).
pub(super) const BLOCK: usize = 4;
/// Rows a ring keeps: a block's vertical blur reads `BLOCK + 2R` rows of a map.
pub(super) const RING: usize = 16;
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
pub(super) fn blur_row<L: Simd>(src: &[f32], out: &mut [f32], k: &[f32; WINDOW]) {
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
pub(super) fn vblur_row<L: Simd>(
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
pub(super) fn vblur_rows<L: Simd>(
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
pub(super) fn ssim_row<L: Simd>(mu: &[f32], m: Option<&[f32]>, s: &mut [f32], g: [&mut [f32]; 3]) {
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
pub(super) fn sums_row<L: Simd>(x: &[f32], y: &[f32], s: &[f32], m: Option<&[f32]>) -> (f64, f64) {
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
pub(super) fn gradient_row<L: Simd>(
    x: &[f32],
    y: &[f32],
    b: &[f32],
    m: Option<&[f32]>,
    (inv, lambda): (f32, f32),
    out: &mut [f32],
) {
    #[inline(always)]
    fn at<T: Arith>(x: T, y: T, b: [T; 3], m: T, sign: T, k: (f32, f32)) -> T {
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
        let sign = l1_sign(x[i] - y[i]);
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

#[cfg(test)]
mod tests {
    use super::super::super::image_loss::window;
    use super::*;
    use crate::simd;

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
