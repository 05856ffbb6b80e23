//! L_rgb = (1 - lambda) L1 + lambda D-SSIM (lambda = 0.2, 3DGS) between a rendered and a target
//! image, value and gradient with respect to the rendered colours. SSIM uses 3DGS's 11x11
//! Gaussian window (sigma 1.5) with zero padding, whose adjoint is the same convolution, so the
//! backward pass is three more blurs. This is the CPU reference (with rayon); the trainer runs
//! the same loss on the GPU (`image_loss_gpu`), and tests hold the two together.

use rayon::prelude::*;

const WINDOW: usize = 11;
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
    let n = (w * h) as f32;
    let k = window();
    let mut l1 = 0.0f64;
    for (a, b) in rendered.iter().zip(target) {
        l1 += (a - b).abs() as f64;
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
            let (ux, uy) = (mx[p], my[p]);
            let sxx = exx[p] - ux * ux;
            let syy = eyy[p] - uy * uy;
            let sxy = exy[p] - ux * uy;
            let a1 = 2.0 * ux * uy + C1;
            let a2 = 2.0 * sxy + C2;
            let b1 = ux * ux + uy * uy + C1;
            let b2 = sxx + syy + C2;
            let s = a1 * a2 / (b1 * b2);
            ssim_sum += s as f64;
            g_mu[p] = s * (2.0 * uy / a1 - 2.0 * uy / a2 - 2.0 * ux / b1 + 2.0 * ux / b2);
            g_xx[p] = -s / b2;
            g_xy[p] = 2.0 * s / a2;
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
            let d = rendered[i] - target[i];
            let sign = if d > 0.0 {
                1.0
            } else if d < 0.0 {
                -1.0
            } else {
                0.0
            };
            // D-SSIM = 1 - SSIM, so its gradient is minus SSIM's.
            g[i] += scale * inv * ((1.0 - ssim_weight) * sign - ssim_weight * dssim[i]);
        }
    }
    RgbLoss {
        loss: (1.0 - ssim_weight) * l1 + ssim_weight * (1.0 - ssim),
        l1,
        ssim,
    }
}

/// Peak signal-to-noise ratio (dB) of images in [0, 1].
pub fn psnr(rendered: &[f32], target: &[f32]) -> f64 {
    let mse = rendered
        .iter()
        .zip(target)
        .map(|(a, b)| {
            let d = (a.clamp(0.0, 1.0) - b) as f64;
            d * d
        })
        .sum::<f64>()
        / rendered.len().max(1) as f64;
    -10.0 * mse.max(1e-12).log10()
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
    fn psnr_of_a_uniform_error_of_one_tenth_is_20_db() {
        let a = vec![0.5; 30];
        let b = vec![0.6; 30];
        assert!((psnr(&a, &b) - 20.0).abs() < 1e-3);
    }
}
