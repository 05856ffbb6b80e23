//! L_rgb = (1 - lambda) L1 + lambda D-SSIM (lambda = 0.2, 3DGS) between a rendered and a target
//! image, value and gradient with respect to the rendered colours. SSIM uses 3DGS's 11x11
//! Gaussian window (sigma 1.5) with zero padding, whose adjoint is the same convolution, so the
//! backward pass is three more blurs. This is the CPU reference (with rayon); the trainer runs
//! the same loss on the GPU (`image_loss_gpu`) or, on the CPU backend, `image_loss_cpu`, and
//! tests hold each to this one.

use rayon::prelude::*;

pub(super) const WINDOW: usize = 11;
const SIGMA: f32 = 1.5;
const C1: f32 = 0.01 * 0.01;
const C2: f32 = 0.03 * 0.03;

pub(super) fn window() -> [f32; WINDOW] {
    let mut w = [0.0; WINDOW];
    let r = (WINDOW / 2) as f32;
    for (i, v) in w.iter_mut().enumerate() {
        let x = i as f32 - r;
        *v = (-x * x / (2.0 * SIGMA * SIGMA)).exp();
    }
    let s: f32 = w.iter().sum();
    w.map(|v| v / s)
}

/// Separable zero-padded blur of one plane (w x h).
fn blur(src: &[f32], w: usize, h: usize, k: &[f32; WINDOW]) -> Vec<f32> {
    let r = WINDOW / 2;
    let mut tmp = vec![0.0; w * h];
    tmp.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, out) in row.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (i, kv) in k.iter().enumerate() {
                let xx = x as isize + i as isize - r as isize;
                if xx >= 0 && (xx as usize) < w {
                    acc += kv * src[y * w + xx as usize];
                }
            }
            *out = acc;
        }
    });
    let mut out = vec![0.0; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (i, kv) in k.iter().enumerate() {
                let yy = y as isize + i as isize - r as isize;
                if yy >= 0 && (yy as usize) < h {
                    acc += kv * tmp[yy as usize * w + x];
                }
            }
            *o = acc;
        }
    });
    out
}

/// SSIM at a pixel from its window's means, second moments and cross moment, and the maps
/// whose blurs give its gradient (G_mu, G_xx, G_xy), scaled by the pixel's weight `m` (which
/// scales its SSIM's gradient maps before their blur).
#[inline(always)]
pub(super) fn ssim_at<T: Arith>(ux: T, uy: T, exx: T, eyy: T, exy: T, m: T) -> (T, T, T, T) {
    let c = T::of;
    let sxx = exx - ux * ux;
    let syy = eyy - uy * uy;
    let sxy = exy - ux * uy;
    let a1 = c(2.0) * ux * uy + c(C1);
    let a2 = c(2.0) * sxy + c(C2);
    let b1 = ux * ux + uy * uy + c(C1);
    let b2 = sxx + syy + c(C2);
    let s = a1 * a2 / (b1 * b2);
    (
        s,
        m * s * (c(2.0) * uy / a1 - c(2.0) * uy / a2 - c(2.0) * ux / b1 + c(2.0) * ux / b2),
        m * -s / b2,
        m * c(2.0) * s / a2,
    )
}

/// L1's derivative: the sign of `d`, 0 at 0.
pub(super) fn l1_sign(d: f32) -> f32 {
    if d > 0.0 {
        1.0
    } else if d < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// The arithmetic `ssim_at` needs, for f32 and for `simd` lanes: one formula for the
/// reference and the lanes, which compute the same bits (IEEE operations, same order).
pub(super) trait Arith:
    Copy
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::Neg<Output = Self>
{
    fn of(v: f32) -> Self;
}

impl Arith for f32 {
    fn of(v: f32) -> Self {
        v
    }
}

impl<L: crate::simd::Simd> Arith for L {
    #[inline(always)]
    fn of(v: f32) -> Self {
        L::splat(v)
    }
}

/// Value of L_rgb and its terms.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RgbLoss {
    pub loss: f32,
    pub l1: f32,
    pub ssim: f32,
}

/// `rendered` and `target` are HxWx3 in [0, 1]. Adds dL/d(rendered) * `scale` into `grad`
/// (HxWx3) when given.
pub fn rgb_loss(
    rendered: &[f32],
    target: &[f32],
    w: usize,
    h: usize,
    ssim_weight: f32,
    grad: Option<(&mut [f32], f32)>,
) -> RgbLoss {
    rgb_loss_weighted(rendered, target, w, h, ssim_weight, None, grad)
}

/// L_rgb as the weighted mean over pixels: sum_p m_p l(p) / sum_p m_p, with l(p) the pixel's
/// L1 and D-SSIM (its window still reads its neighbours, weighted or not). `weights` (H*W)
/// None is all ones, which is `rgb_loss`; all zeros gives 0 and no gradient.
pub fn rgb_loss_weighted(
    rendered: &[f32],
    target: &[f32],
    w: usize,
    h: usize,
    ssim_weight: f32,
    weights: Option<&[f32]>,
    grad: Option<(&mut [f32], f32)>,
) -> RgbLoss {
    let m = |p: usize| weights.map_or(1.0, |m| m[p]);
    let n = match weights {
        Some(m) => m.iter().map(|&v| v as f64).sum::<f64>() as f32,
        None => (w * h) as f32,
    };
    if n <= 0.0 {
        return RgbLoss::default();
    }
    let k = window();
    let mut l1 = 0.0f64;
    for (i, (a, b)) in rendered.iter().zip(target).enumerate() {
        l1 += (m(i / 3) * (a - b).abs()) as f64;
    }
    let l1 = (l1 / (3.0 * n as f64)) as f32;
    let mut ssim_sum = 0.0f64;
    // Per channel: dL/dx = (1/3N) sum_p w(p - q) [G_mu + 2 x G_xx + y G_xy](p).
    let mut dssim = vec![0.0f32; rendered.len()];
    for c in 0..3 {
        let x: Vec<f32> = rendered.iter().skip(c).step_by(3).copied().collect();
        let y: Vec<f32> = target.iter().skip(c).step_by(3).copied().collect();
        let xx: Vec<f32> = x.iter().map(|v| v * v).collect();
        let yy: Vec<f32> = y.iter().map(|v| v * v).collect();
        let xy: Vec<f32> = x.iter().zip(&y).map(|(a, b)| a * b).collect();
        let (mx, my) = (blur(&x, w, h, &k), blur(&y, w, h, &k));
        let (exx, eyy, exy) = (
            blur(&xx, w, h, &k),
            blur(&yy, w, h, &k),
            blur(&xy, w, h, &k),
        );
        let mut g_mu = vec![0.0; w * h];
        let mut g_xx = vec![0.0; w * h];
        let mut g_xy = vec![0.0; w * h];
        for p in 0..w * h {
            let mp = m(p);
            let (s, gm, gx, gy) = ssim_at(mx[p], my[p], exx[p], eyy[p], exy[p], mp);
            ssim_sum += (mp * s) as f64;
            (g_mu[p], g_xx[p], g_xy[p]) = (gm, gx, gy);
        }
        if grad.is_some() {
            let (bm, bxx, bxy) = (
                blur(&g_mu, w, h, &k),
                blur(&g_xx, w, h, &k),
                blur(&g_xy, w, h, &k),
            );
            for q in 0..w * h {
                dssim[q * 3 + c] = bm[q] + 2.0 * x[q] * bxx[q] + y[q] * bxy[q];
            }
        }
    }
    let ssim = (ssim_sum / (3.0 * n as f64)) as f32;
    if let Some((g, scale)) = grad {
        let inv = 1.0 / (3.0 * n);
        for i in 0..rendered.len() {
            let sign = l1_sign(rendered[i] - target[i]);
            // D-SSIM = 1 - SSIM, so its gradient is minus SSIM's.
            g[i] += scale * inv * ((1.0 - ssim_weight) * m(i / 3) * sign - ssim_weight * dssim[i]);
        }
    }
    RgbLoss {
        loss: (1.0 - ssim_weight) * l1 + ssim_weight * (1.0 - ssim),
        l1,
        ssim,
    }
}

/// Peak signal-to-noise ratio (dB) of images in [0, 1] (HxWx3).
pub fn psnr(rendered: &[f32], target: &[f32]) -> f64 {
    psnr_where(rendered, target, |_| true).unwrap_or(120.0)
}

/// PSNR (dB) over the pixels `keep(pixel index)` selects, of images in [0, 1] (HxWx3): the
/// plane pixels' PSNR of a real capture, whose clutter no plane explains. None when it selects
/// no pixel.
pub fn psnr_where(rendered: &[f32], target: &[f32], keep: impl Fn(usize) -> bool) -> Option<f64> {
    let (mut sum, mut count) = (0.0f64, 0usize);
    for (p, (a, b)) in rendered
        .chunks_exact(3)
        .zip(target.chunks_exact(3))
        .enumerate()
    {
        if !keep(p) {
            continue;
        }
        for c in 0..3 {
            let d = (a[c].clamp(0.0, 1.0) - b[c]) as f64;
            sum += d * d;
        }
        count += 3;
    }
    (count > 0).then(|| -10.0 * (sum / count as f64).max(1e-12).log10())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn images() -> (Vec<f32>, Vec<f32>, usize, usize) {
        let (w, h) = (13, 9);
        let a = (0..w * h * 3)
            .map(|i| 0.5 + 0.4 * ((i as f32) * 0.37).sin())
            .collect();
        let b = (0..w * h * 3)
            .map(|i| 0.5 + 0.3 * ((i as f32) * 0.11).cos())
            .collect();
        (a, b, w, h)
    }

    #[test]
    fn identical_images_have_zero_loss_and_ssim_one() {
        let (a, _, w, h) = images();
        let l = rgb_loss(&a, &a, w, h, 0.2, None);
        assert!(l.loss.abs() < 1e-5 && (l.ssim - 1.0).abs() < 1e-5);
    }

    #[test]
    fn rgb_gradient_matches_finite_differences() {
        let (a, b, w, h) = images();
        let mut g = vec![0.0; a.len()];
        rgb_loss(&a, &b, w, h, 0.2, Some((&mut g, 1.0)));
        for &i in &[0usize, 17, 100, 200, 350] {
            let eps = 1e-3;
            let mut p = a.clone();
            p[i] += eps;
            let mut m = a.clone();
            m[i] -= eps;
            let fd = (rgb_loss(&p, &b, w, h, 0.2, None).loss
                - rgb_loss(&m, &b, w, h, 0.2, None).loss)
                / (2.0 * eps);
            assert!(
                (fd - g[i]).abs() < 2e-3 * g[i].abs().max(1e-3) + 2e-5,
                "pixel value {i}: analytic {}, finite difference {fd}",
                g[i]
            );
        }
    }

    #[test]
    fn weighted_rgb_gradient_matches_finite_differences_and_ones_are_the_plain_loss() {
        let (a, b, w, h) = images();
        let ones = vec![1.0; w * h];
        let plain = rgb_loss(&a, &b, w, h, 0.2, None);
        let same = rgb_loss_weighted(&a, &b, w, h, 0.2, Some(&ones), None);
        assert!((plain.loss - same.loss).abs() < 1e-6, "{plain:?} {same:?}");
        // The left half counts, the right half not.
        let m: Vec<f32> = (0..w * h)
            .map(|p| if p % w < w / 2 { 1.0 } else { 0.0 })
            .collect();
        let mut g = vec![0.0; a.len()];
        rgb_loss_weighted(&a, &b, w, h, 0.2, Some(&m), Some((&mut g, 1.0)));
        let value = |x: &[f32]| rgb_loss_weighted(x, &b, w, h, 0.2, Some(&m), None).loss;
        // Pixels in the counted half, at its edge (window reaches both) and far in the other.
        for &i in &[0usize, 3 * 5, 3 * (w + 6) + 1, 3 * (2 * w + 12) + 2] {
            let eps = 1e-3;
            let (mut p, mut q) = (a.clone(), a.clone());
            p[i] += eps;
            q[i] -= eps;
            let fd = (value(&p) - value(&q)) / (2.0 * eps);
            assert!(
                (fd - g[i]).abs() < 2e-3 * g[i].abs().max(1e-3) + 2e-5,
                "pixel value {i}: analytic {}, finite difference {fd}",
                g[i]
            );
        }
        let zero = vec![0.0; w * h];
        assert_eq!(
            rgb_loss_weighted(&a, &b, w, h, 0.2, Some(&zero), None).loss,
            0.0
        );
    }

    #[test]
    fn psnr_of_a_uniform_error_of_one_tenth_is_20_db() {
        let a = vec![0.5; 30];
        let b = vec![0.6; 30];
        assert!((psnr(&a, &b) - 20.0).abs() < 1e-3);
    }

    #[test]
    fn psnr_where_counts_only_the_selected_pixels() {
        // Pixel 0 is off by 0.1, pixel 1 by 0.01: 20 dB on the first, 40 dB on the second.
        let a = vec![0.5; 6];
        let b = vec![0.6, 0.6, 0.6, 0.51, 0.51, 0.51];
        assert!((psnr_where(&a, &b, |p| p == 0).unwrap() - 20.0).abs() < 1e-3);
        assert!((psnr_where(&a, &b, |p| p == 1).unwrap() - 40.0).abs() < 1e-3);
        assert!(psnr_where(&a, &b, |_| false).is_none());
        assert_eq!(psnr_where(&a, &b, |_| true), Some(psnr(&a, &b)));
    }
}
