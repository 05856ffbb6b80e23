//! L_rgb = (1 - lambda) L1 + lambda D-SSIM for the CPU backend: the loss of `image_loss`'s
//! reference, computed straight from the rasterizer's [H*W][8] image and written into the
//! RGB channels of the upstream gradient. Three passes over the rows per channel, rows in
//! parallel (rayon): the five moment rows made and blurred horizontally; their vertical blur,
//! SSIM and its three gradient rows, blurred horizontally at once; their vertical blur and the
//! upstream gradient. The blurs and SSIM run in `simd` lanes, eight compiled for AVX2 where
//! the CPU has it (`simd::avx2`, one dispatch a row), `simd::Lane` otherwise; every tap is
//! added in the reference's order, so lanes change no bit. Maps are kept between steps.

use rayon::prelude::*;

use super::image_loss::{ssim_at, window, RgbLoss, WINDOW};
use crate::simd::{self, load, on_lanes, store, Simd};
use crate::splat::IMAGE_CHANNELS;

/// Scratch maps of one channel (each W*H), kept between calls.
#[derive(Default)]
pub struct CpuRgbLoss {
    /// Whether the rows run on eight lanes compiled for AVX2 (`new`: where the CPU has it).
    eight: bool,
    /// x, y, then the horizontal blurs of x, y, xx, yy, xy, then those of the three SSIM
    /// gradient maps.
    maps: Vec<Vec<f32>>,
    /// Per row, its L1 and SSIM sums, added in row order so that the loss does not depend on
    /// how rayon split the rows.
    row_sums: Vec<(f64, f64)>,
}

const R: usize = WINDOW / 2;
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
    let edge = |x: usize| {
        let mut acc = 0.0;
        for (i, kv) in k.iter().enumerate() {
            let xx = x as isize + i as isize - R as isize;
            if xx >= 0 && (xx as usize) < w {
                acc += kv * src[xx as usize];
            }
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

/// Row `y` of the vertical zero-padded blur of `src` (w x h) into `out` (w), the taps added
/// top to bottom, `L::N` columns at a time held in a register across the taps.
#[inline(always)]
fn vblur_row<L: Simd>(
    src: &[f32],
    w: usize,
    h: usize,
    y: usize,
    k: &[f32; WINDOW],
    out: &mut [f32],
) {
    // Taps i0..i1 reach rows y + i - R inside the image.
    let (i0, i1) = (R.saturating_sub(y), WINDOW.min(h + R - y));
    let at = |i: usize, x: usize| (y + i - R) * w + x;
    let lanes = L::N;
    let mut x = 0;
    while x + GROUPS * lanes <= w {
        blur_lanes::<L, GROUPS>(k, i0..i1, |i| &src[at(i, x)..], out, x);
        x += GROUPS * lanes;
    }
    while x + 4 * lanes <= w {
        blur_lanes::<L, 4>(k, i0..i1, |i| &src[at(i, x)..], out, x);
        x += 4 * lanes;
    }
    while x + lanes <= w {
        blur_lanes::<L, 1>(k, i0..i1, |i| &src[at(i, x)..], out, x);
        x += lanes;
    }
    for (x, o) in out.iter_mut().enumerate().skip(x) {
        let mut acc = 0.0;
        for (i, &kv) in k.iter().enumerate().take(i1).skip(i0) {
            acc += kv * src[at(i, x)];
        }
        *o = acc;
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
        self.maps.resize_with(10, Vec::new);
        for m in &mut self.maps {
            m.resize(n, 0.0);
        }
        let k = window();
        let eight = self.eight;
        let m = |p: usize| weights.map_or(1.0, |m| m[p]);
        let inv = 1.0 / (3.0 * count);
        let (mut l1, mut ssim_sum) = (0.0f64, 0.0f64);
        for c in 0..3 {
            let [xs, ys, hx, hy, hxx, hyy, hxy, hgm, hgx, hgy] = &mut self.maps[..] else {
                unreachable!("ten maps")
            };
            // Pass 1: x, y and the horizontal blurs of the five moments, row by row.
            xs.par_chunks_mut(w)
                .zip(ys.par_chunks_mut(w))
                .zip(hx.par_chunks_mut(w).zip(hy.par_chunks_mut(w)))
                .zip(hxx.par_chunks_mut(w).zip(hyy.par_chunks_mut(w)))
                .zip(hxy.par_chunks_mut(w))
                .enumerate()
                .for_each_init(
                    || vec![0.0f32; 3 * w],
                    |buf, (row, ((((x, y), (bx, by)), (bxx, byy)), bxy))| {
                        for (i, (a, b)) in x.iter_mut().zip(y.iter_mut()).enumerate() {
                            let p = row * w + i;
                            *a = image[IMAGE_CHANNELS * p + c];
                            *b = target[3 * p + c];
                        }
                        on_lanes!(eight, simd::Lane, blur_row(x, bx, &k));
                        on_lanes!(eight, simd::Lane, blur_row(y, by, &k));
                        let (sq, rest) = buf.split_at_mut(w);
                        let (sq2, prod) = rest.split_at_mut(w);
                        for ((((a, b), aa), bb), ab) in x
                            .iter()
                            .zip(y.iter())
                            .zip(sq.iter_mut())
                            .zip(sq2.iter_mut())
                            .zip(prod.iter_mut())
                        {
                            *aa = a * a;
                            *bb = b * b;
                            *ab = a * b;
                        }
                        on_lanes!(eight, simd::Lane, blur_row(sq, bxx, &k));
                        on_lanes!(eight, simd::Lane, blur_row(sq2, byy, &k));
                        on_lanes!(eight, simd::Lane, blur_row(prod, bxy, &k));
                    },
                );
            // Pass 2: the vertical blurs, SSIM and its gradient maps, blurred horizontally.
            let (hx, hy, hxx, hyy, hxy) = (&*hx, &*hy, &*hxx, &*hyy, &*hxy);
            let (xs, ys) = (&*xs, &*ys);
            hgm.par_chunks_mut(w)
                .zip(hgx.par_chunks_mut(w))
                .zip(hgy.par_chunks_mut(w))
                .enumerate()
                .map_init(
                    || vec![0.0f32; 9 * w],
                    |buf, (row, ((gm, gx), gy))| {
                        let (mu, rest) = buf.split_at_mut(5 * w);
                        for (src, out) in [hx, hy, hxx, hyy, hxy].into_iter().zip(mu.chunks_mut(w))
                        {
                            on_lanes!(eight, simd::Lane, vblur_row(src, w, h, row, &k, out));
                        }
                        let (g_mu, rest) = rest.split_at_mut(w);
                        let (g_xx, rest) = rest.split_at_mut(w);
                        let (g_xy, s) = rest.split_at_mut(w);
                        let rows = row * w..(row + 1) * w;
                        let m_row = weights.map(|m| &m[rows.clone()]);
                        let g = [&mut *g_mu, &mut *g_xx, &mut *g_xy];
                        on_lanes!(eight, simd::Lane, ssim_row(mu, m_row, s, g));
                        let (l, s_sum) = (0..w).fold((0.0f64, 0.0f64), |(l, s_sum), i| {
                            let p = row * w + i;
                            let mp = m(p);
                            (
                                l + (mp * (xs[p] - ys[p]).abs()) as f64,
                                s_sum + (mp * s[i]) as f64,
                            )
                        });
                        on_lanes!(eight, simd::Lane, blur_row(g_mu, gm, &k));
                        on_lanes!(eight, simd::Lane, blur_row(g_xx, gx, &k));
                        on_lanes!(eight, simd::Lane, blur_row(g_xy, gy, &k));
                        (l, s_sum)
                    },
                )
                .collect_into_vec(&mut self.row_sums);
            for &(cl1, cssim) in &self.row_sums {
                l1 += cl1;
                ssim_sum += cssim;
            }
            // Pass 3: the gradient maps' vertical blurs and dL/d(rgb).
            let (hgm, hgx, hgy) = (&*hgm, &*hgx, &*hgy);
            upstream
                .par_chunks_mut(IMAGE_CHANNELS * w)
                .enumerate()
                .for_each_init(
                    || vec![0.0f32; 3 * w],
                    |buf, (row, u)| {
                        let (bm, rest) = buf.split_at_mut(w);
                        let (bxx, bxy) = rest.split_at_mut(w);
                        on_lanes!(eight, simd::Lane, vblur_row(hgm, w, h, row, &k, bm));
                        on_lanes!(eight, simd::Lane, vblur_row(hgx, w, h, row, &k, bxx));
                        on_lanes!(eight, simd::Lane, vblur_row(hgy, w, h, row, &k, bxy));
                        for (i, u) in u.chunks_exact_mut(IMAGE_CHANNELS).enumerate() {
                            let p = row * w + i;
                            let d = xs[p] - ys[p];
                            let sign = if d > 0.0 {
                                1.0
                            } else if d < 0.0 {
                                -1.0
                            } else {
                                0.0
                            };
                            let dssim = bm[i] + 2.0 * xs[p] * bxx[i] + ys[p] * bxy[i];
                            // D-SSIM = 1 - SSIM, so its gradient is minus SSIM's.
                            u[c] = inv * ((1.0 - ssim_weight) * m(p) * sign - ssim_weight * dssim);
                        }
                    },
                );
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
}
