//! L_rgb = (1 - lambda) L1 + lambda D-SSIM for the CPU backend: the loss of `image_loss`'s
//! reference, computed straight from the rasterizer's [H*W][8] image and written into the
//! RGB channels of the upstream gradient. The image's rows are cut into bands, in parallel
//! (rayon); each band streams its rows per channel through three steps, each as soon as the
//! rows it needs exist: the five moment rows made and blurred horizontally; their vertical
//! blur, SSIM and its three gradient rows, blurred horizontally; their vertical blur and the
//! upstream gradient. Only the last `RING` rows of each blurred map are kept, so a band's
//! work stays in cache (a band recomputes the few rows its neighbours also need); the
//! vertical blurs make `BLOCK` rows at a time, each source row loaded once for all. The blurs
//! and SSIM run in `simd` lanes, sixteen compiled for AVX-512 or eight for AVX2 where the CPU
//! has it (`simd::avx512`, `simd::avx2`, one dispatch a row), `simd::Lane` otherwise; every tap is added in the reference's order,
//! so neither lanes nor bands change a bit. Rows are kept between steps.

use rayon::prelude::*;

mod rows;

use super::image_loss::{window, RgbLoss, WINDOW};
use crate::simd::{self, on_kernel_lanes};
use crate::splat::IMAGE_CHANNELS;
use rows::{blur_row, gradient_row, ssim_row, sums_row, vblur_rows, BLOCK, R, RING};

/// The loss's state kept between calls: scratch rows of each band of image rows.
#[derive(Default)]
pub struct CpuRgbLoss {
    /// The rows' lanes: 16 under AVX-512, 8 under AVX2, else `simd::Lane` (`new`: the
    /// widest the CPU runs, `simd::widest_lanes`).
    width: usize,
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
impl CpuRgbLoss {
    pub fn new() -> Self {
        Self {
            width: simd::widest_lanes(),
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
            width: self.width,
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
    width: usize,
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

    /// Rows `ys` of the vertical blurs of every map in `rings` (each `RING` rows) into `out`:
    /// row b's maps side by side (map m of row b at `(b * maps + m) * w`).
    fn blur_down(&self, rings: &[f32], ys: std::ops::Range<usize>, out: &mut [f32]) {
        let (w, h, k, width) = (self.w, self.h, &self.k, self.width);
        let maps = rings.len() / (RING * w);
        for (m, src) in rings.chunks_exact(RING * w).enumerate() {
            let (y, n, o) = (ys.start, ys.len(), &mut out[m * w..]);
            on_kernel_lanes!(
                width,
                simd::Lane,
                vblur_rows(src, w, h, y, n, &k, o, maps * w)
            );
        }
    }

    /// Row `y` of x and y in channel `c` into their ring, their squares and product, the
    /// five blurred horizontally into the moments' ring.
    fn moments(&self, c: usize, y: usize, ring: &mut Rings, rows: &mut [f32]) {
        let (w, k, width) = (self.w, &self.k, self.width);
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
            on_kernel_lanes!(width, simd::Lane, blur_row(src, out, &k));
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
        let (w, k, width) = (self.w, &self.k, self.width);
        let (mu, rest) = rows[MU * w..(SSIM + 4) * w].split_at_mut(5 * BLOCK * w);
        self.blur_down(&ring.moments, ys.clone(), mu);
        for (b, y) in ys.enumerate() {
            let mu = &mu[b * 5 * w..(b + 1) * 5 * w];
            let (g_mu, rest) = rest.split_at_mut(w);
            let (g_xx, rest) = rest.split_at_mut(w);
            let (g_xy, s) = rest.split_at_mut(w);
            let m_row = self.weights.map(|m| &m[y * w..(y + 1) * w]);
            let g = [&mut *g_mu, &mut *g_xx, &mut *g_xy];
            on_kernel_lanes!(width, simd::Lane, ssim_row(mu, m_row, s, g));
            if own.contains(&y) {
                let slot = (y % RING) * w;
                let (x, yv) = ring.xy.split_at(RING * w);
                let (x, yv) = (&x[slot..slot + w], &yv[slot..slot + w]);
                let s = &*s;
                sums[(y - own.start) * 3 + c] =
                    on_kernel_lanes!(width, simd::Lane, sums_row(x, yv, s, m_row));
            }
            let slot = y % RING;
            let mut out = ring.grads.chunks_exact_mut(w).skip(slot).step_by(RING);
            for src in [&*g_mu, &*g_xx, &*g_xy] {
                let out = out.next().expect("three gradient maps");
                on_kernel_lanes!(width, simd::Lane, blur_row(src, out, &k));
            }
        }
    }

    /// Rows `ys` of dL/d(channel `c`) into the output rows (channel c's row b at
    /// `OUT + c * BLOCK + b`): the gradient maps' vertical blurs and L1's sign.
    fn gradient(&self, ys: std::ops::Range<usize>, ring: &Rings, rows: &mut [f32], c: usize) {
        let (w, width) = (self.w, self.width);
        let (b_rows, out) = rows[BLURRED * w..(OUT + 3 * BLOCK) * w].split_at_mut(3 * BLOCK * w);
        self.blur_down(&ring.grads, ys.clone(), b_rows);
        let scale = (self.inv, self.ssim_weight);
        for (b, y) in ys.enumerate() {
            let slot = (y % RING) * w;
            let (x, yv) = ring.xy.split_at(RING * w);
            let (x, yv) = (&x[slot..slot + w], &yv[slot..slot + w]);
            let m_row = self.weights.map(|m| &m[y * w..(y + 1) * w]);
            let bl = &b_rows[b * 3 * w..(b + 1) * 3 * w];
            let o = &mut out[(c * BLOCK + b) * w..(c * BLOCK + b + 1) * w];
            on_kernel_lanes!(width, simd::Lane, gradient_row(x, yv, bl, m_row, scale, o));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::image_loss::rgb_loss_weighted;

    /// The fast loss gives the reference's value and gradient, with and without weights, on
    /// an image narrower and shorter than two windows and on a larger one, on the build's
    /// lanes and, where the CPU has AVX2, on eight, and where it has AVX-512, on sixteen.
    #[test]
    fn matches_the_reference_loss_and_gradient() {
        let mut widths = vec![0];
        if simd::has_avx2() {
            widths.push(8);
        } else {
            eprintln!("eight lanes NOT TESTED: this CPU has no AVX2");
        }
        if simd::has_avx512() {
            widths.push(16);
        } else {
            eprintln!("sixteen lanes NOT TESTED: this CPU has no AVX-512");
        }
        for (&width, (w, h)) in widths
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
                    width,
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
}
