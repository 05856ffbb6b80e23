//! L_rgb = (1 - lambda) L1 + lambda D-SSIM for the CPU backend: the loss of `image_loss`'s
//! reference, computed straight from the rasterizer's [H*W][8] image and written into the
//! RGB channels of the upstream gradient, with every map kept between steps and blurs laid out
//! for vector units (the horizontal pass over fixed 11-tap windows, the vertical pass as
//! whole-row multiply-adds), rows in parallel (rayon).

use rayon::prelude::*;

use super::image_loss::{ssim_at, window, RgbLoss, WINDOW};
use crate::simd::{load, store, Lane, LANES};
use crate::splat::IMAGE_CHANNELS;

/// Scratch maps of one channel (each W*H), kept between calls.
#[derive(Default)]
pub struct CpuRgbLoss {
    /// x, y, xx, yy, xy, then their blurs, then the three gradient maps and their blurs.
    maps: Vec<Vec<f32>>,
    tmp: Vec<f32>,
    /// Per row, its L1 and SSIM sums, added in row order so that the loss does not depend on
    /// how rayon split the rows.
    row_sums: Vec<(f64, f64)>,
}

const R: usize = WINDOW / 2;

/// One row of the horizontal zero-padded blur: the interior `LANES` outputs at a time (each
/// output's taps added in the same order as the scalar edges, so lanes change no bit).
fn blur_row(src: &[f32], out: &mut [f32], k: &[f32; WINDOW]) {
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
    let lanes = LANES as usize;
    let mut x = 0;
    while x < w.min(R) {
        out[x] = edge(x);
        x += 1;
    }
    while x + lanes + R <= w {
        let mut acc = Lane::ZERO;
        for (i, &kv) in k.iter().enumerate() {
            acc += Lane::splat(kv) * load(src, x - R + i);
        }
        store(out, x, acc);
        x += lanes;
    }
    while x < w {
        out[x] = edge(x);
        x += 1;
    }
}

/// Separable zero-padded blur of `src` (w x h) into `out`, through `tmp`.
fn blur(src: &[f32], tmp: &mut [f32], out: &mut [f32], w: usize, h: usize, k: &[f32; WINDOW]) {
    tmp.par_chunks_mut(w)
        .zip(src.par_chunks(w))
        .for_each(|(t, s)| blur_row(s, t, k));
    let tmp = &*tmp;
    out.par_chunks_mut(w).enumerate().for_each(|(y, o)| {
        o.fill(0.0);
        for (i, kv) in k.iter().enumerate() {
            let yy = y as isize + i as isize - R as isize;
            if yy < 0 || yy as usize >= h {
                continue;
            }
            let row = &tmp[yy as usize * w..(yy as usize + 1) * w];
            for (a, b) in o.iter_mut().zip(row) {
                *a += kv * b;
            }
        }
    });
}

impl CpuRgbLoss {
    pub fn new() -> Self {
        Self::default()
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
        self.maps.resize_with(16, Vec::new);
        for m in &mut self.maps {
            m.resize(n, 0.0);
        }
        self.tmp.resize(n, 0.0);
        let k = window();
        let m = |p: usize| weights.map_or(1.0, |m| m[p]);
        let inv = 1.0 / (3.0 * count);
        let (mut l1, mut ssim_sum) = (0.0f64, 0.0f64);
        for c in 0..3 {
            let [x, y, xx, yy, xy, mx, my, exx, eyy, exy, g_mu, g_xx, g_xy, bm, bxx, bxy] =
                &mut self.maps[..]
            else {
                unreachable!("sixteen maps")
            };
            x.par_iter_mut()
                .zip(y.par_iter_mut())
                .zip(xx.par_iter_mut())
                .zip(yy.par_iter_mut())
                .zip(xy.par_iter_mut())
                .enumerate()
                .for_each(|(p, ((((a, b), aa), bb), ab))| {
                    *a = image[IMAGE_CHANNELS * p + c];
                    *b = target[3 * p + c];
                    *aa = *a * *a;
                    *bb = *b * *b;
                    *ab = *a * *b;
                });
            for (src, out) in [
                (&*x, &mut **mx),
                (&*y, &mut **my),
                (&*xx, &mut **exx),
                (&*yy, &mut **eyy),
                (&*xy, &mut **exy),
            ] {
                blur(src, &mut self.tmp, out, w, h, &k);
            }
            let (mx, my, exx, eyy, exy) = (&*mx, &*my, &*exx, &*eyy, &*exy);
            let (xs, ys) = (&*x, &*y);
            g_mu.par_chunks_mut(w)
                .zip(g_xx.par_chunks_mut(w))
                .zip(g_xy.par_chunks_mut(w))
                .enumerate()
                .map(|(row, ((gm, gx), gy))| {
                    let (mut l, mut s_sum) = (0.0f64, 0.0f64);
                    for i in 0..w {
                        let p = row * w + i;
                        let mp = m(p);
                        let (s, g_m, g_x, g_y) = ssim_at(mx[p], my[p], exx[p], eyy[p], exy[p], mp);
                        s_sum += (mp * s) as f64;
                        l += (mp * (xs[p] - ys[p]).abs()) as f64;
                        (gm[i], gx[i], gy[i]) = (g_m, g_x, g_y);
                    }
                    (l, s_sum)
                })
                .collect_into_vec(&mut self.row_sums);
            for &(cl1, cssim) in &self.row_sums {
                l1 += cl1;
                ssim_sum += cssim;
            }
            for (src, out) in [
                (&*g_mu, &mut **bm),
                (&*g_xx, &mut **bxx),
                (&*g_xy, &mut **bxy),
            ] {
                blur(src, &mut self.tmp, out, w, h, &k);
            }
            let (bm, bxx, bxy) = (&*bm, &*bxx, &*bxy);
            upstream
                .par_chunks_mut(IMAGE_CHANNELS)
                .enumerate()
                .for_each(|(p, u)| {
                    let d = xs[p] - ys[p];
                    let sign = if d > 0.0 {
                        1.0
                    } else if d < 0.0 {
                        -1.0
                    } else {
                        0.0
                    };
                    let dssim = bm[p] + 2.0 * xs[p] * bxx[p] + ys[p] * bxy[p];
                    // D-SSIM = 1 - SSIM, so its gradient is minus SSIM's.
                    u[c] = inv * ((1.0 - ssim_weight) * m(p) * sign - ssim_weight * dssim);
                });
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
    /// an image narrower and shorter than two windows and on a larger one.
    #[test]
    fn matches_the_reference_loss_and_gradient() {
        for (w, h) in [(13usize, 9usize), (70, 41)] {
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
                let got = CpuRgbLoss::new().run(&image, &target, w, h, 0.2, weights, &mut up);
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
