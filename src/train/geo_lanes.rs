//! Pass 2 of L_geo (`geo`'s `accumulate`) in f32 lanes, the trainer's path on the CPU: each
//! group of `L::N` pixels of pass 1 is gathered into lanes, its loss terms and its gradients
//! to the rendered depth, normal and alpha computed there, and written back a pixel at a
//! time, with each pixel's share of its plane's gradient added in f64 as `geo`'s reference
//! adds it.
//!
//! Why f32: the gradients it writes are f32, and f64 bought them nothing (the lane outputs
//! are within a few ulp of the reference's, `lanes_match_the_f64_reference`), while the f64
//! pass, one pixel at a time, was as long as the whole of L_rgb with its SSIM.

use glam::DVec3;

use super::geo::{clear_after_rgb, GeoPixel, PlaneSums};
use crate::simd::Simd;
use crate::splat::IMAGE_CHANNELS;

/// What a chunk of pass 2 reads besides its pixels, in f32 where the lanes use it.
pub(super) struct LaneInputs<'a> {
    pub image: &'a [f32],
    pub plane_of_pixel: &'a [i32],
    /// Each plane's unit normal and `outlier_factor` times its median residual.
    pub normals: &'a [[f32; 3]],
    pub limits: &'a [f32],
    pub outlier_floor: f32,
    pub depth_weight: f32,
    pub normal_weight: f32,
    /// 1 / (pixels that take part).
    pub inv: f32,
    pub scale: f32,
    pub huber_depth: f32,
    pub huber_normal: f32,
    pub ray_x: &'a [f64],
    pub ray_y: &'a [f64],
}

/// A chunk's sums: |D - D_pi|, |N - N_pi|_1, the weighted loss, and its outliers.
pub(super) type ChunkSums = (f64, f64, f64, usize);

/// Huber (`geo::Huber::at`) on lanes: value and derivative. At a residual of exactly zero
/// the L1 side's slope is 1 for either sign of zero (the reference's `signum` gives -1 at
/// -0.0), which only a joint of zero reaches.
#[inline(always)]
fn huber<L: Simd>(r: L, delta: f32) -> (L, L) {
    let sp = L::splat;
    let a = r.abs();
    let sign = r
        .simd_lt(L::ZERO)
        .select(sp(-1.0), r.simd_ge(L::ZERO).select(L::ONE, r));
    if delta <= 0.0 {
        return (a, sign);
    }
    let inv = 1.0 / delta;
    let linear = a.simd_ge(sp(delta));
    let quad = (sp(0.5) * (r * r * sp(inv) + sp(delta)), r * sp(inv));
    (linear.select(a, quad.0), linear.select(sign, quad.1))
}

/// Pass 2 over one chunk's pixels `px` (pass 1's, in pixel order), whose stretch of
/// `upstream` starts at image float `first`: writes the channels after RGB of every pixel of
/// the stretch (zeros where a pixel takes no part) and adds into `sums` (one a plane).
#[inline(always)]
pub(super) fn chunk<L: Simd>(
    c: &LaneInputs,
    px: &[GeoPixel],
    first: usize,
    upstream: &mut [f32],
    sums: &mut [PlaneSums],
) -> ChunkSums {
    let n = L::N;
    let sp = L::splat;
    let (mut sd, mut sn, mut sl) = (L::ZERO, L::ZERO, L::ZERO);
    let mut outliers = 0;
    let mut cleared = 0;
    let (dw, nw) = (sp(c.depth_weight), sp(c.normal_weight));
    let (inv, scale) = (sp(c.inv), sp(c.scale));
    for group in px.chunks(n) {
        // Gathered a pixel at a time; the lanes past the group's end hold a pixel that
        // changes nothing (full alpha, zero residuals) and are masked out of the sums.
        let mut depth = L::Array::default();
        let mut nrm: [L::Array; 3] = Default::default();
        let mut alpha = L::Array::default();
        let mut t = L::Array::default();
        let mut inv_den = L::Array::default();
        let mut limit = L::Array::default();
        let mut npl: [L::Array; 3] = Default::default();
        let mut valid = L::Array::default();
        for j in 0..n {
            let Some(q) = group.get(j) else {
                alpha.as_mut()[j] = 1.0;
                inv_den.as_mut()[j] = 1.0;
                continue;
            };
            let base = q.i as usize * IMAGE_CHANNELS;
            let img = &c.image[base + 3..base + IMAGE_CHANNELS];
            let p = c.plane_of_pixel[q.i as usize] as usize;
            depth.as_mut()[j] = img[0];
            for k in 0..3 {
                nrm[k].as_mut()[j] = img[1 + k];
                npl[k].as_mut()[j] = c.normals[p][k];
            }
            alpha.as_mut()[j] = img[4];
            t.as_mut()[j] = q.t as f32;
            inv_den.as_mut()[j] = q.inv_den as f32;
            limit.as_mut()[j] = c.limits[p];
            valid.as_mut()[j] = 1.0;
        }
        let valid = L::from_array(valid).simd_gt(L::ZERO);
        let t = L::from_array(t);
        let inv_den = L::from_array(inv_den);
        let dd = valid.select(L::from_array(depth) - t, L::ZERO);
        let keep = dd
            .abs()
            .simd_le(L::from_array(limit).fast_max(sp(c.outlier_floor) * t));
        outliers += (valid & !keep).count_true() as usize;
        sd += dd.abs();
        let (ld, sdd) = huber(dd, c.huber_depth);
        // Huber's value at a zero residual is half its joint: not a term of the lanes past
        // the group's end.
        sl += valid.select(dw * ld, L::ZERO);
        let out3 = scale * (dw * sdd * inv);
        // dL/dD_pi = -lambda_d sign / N, and w = dL/dD_pi / (n . r).
        let wgt = -(dw * sdd * inv * scale * inv_den);
        // N_pi is n flipped toward the camera: +n where the ray meets it from behind.
        let flip = inv_den.simd_lt(L::ZERO).select(L::ONE, -L::ONE);
        let inv_a = L::ONE / L::from_array(alpha);
        let mut g_alpha = L::ZERO;
        let mut outn: [L; 3] = [L::ZERO; 3];
        let mut g_n: [L; 3] = [L::ZERO; 3];
        for k in 0..3 {
            let nk = L::from_array(nrm[k]);
            let dn = valid.select(nk * inv_a - L::from_array(npl[k]) * flip, L::ZERO);
            sn += dn.abs();
            let (ln, sg) = huber(dn, c.huber_normal);
            sl += valid.select(nw * ln, L::ZERO);
            let s = sg * nw * inv;
            outn[k] = scale * (s * inv_a);
            g_alpha = g_alpha - s * nk * inv_a * inv_a;
            g_n[k] = -(scale * s * flip);
        }
        let out7 = scale * g_alpha;
        let (out3, out7, wgt) = (out3.to_array(), out7.to_array(), wgt.to_array());
        let outn = outn.map(L::to_array);
        let g_n = g_n.map(L::to_array);
        let keep = (keep & valid).to_array();
        for (j, q) in group.iter().enumerate() {
            let up = q.i as usize * IMAGE_CHANNELS - first;
            clear_after_rgb(&mut upstream[cleared..up]);
            cleared = up + IMAGE_CHANNELS;
            let out = &mut upstream[up..cleared];
            out[3] = out3.as_ref()[j];
            for k in 0..3 {
                out[4 + k] = outn[k].as_ref()[j];
            }
            out[7] = out7.as_ref()[j];
            // A mask lane is all ones: a NaN's bits, which no comparison finds equal.
            if keep.as_ref()[j].to_bits() != 0 {
                let p = c.plane_of_pixel[q.i as usize] as usize;
                let w = wgt.as_ref()[j] as f64;
                let r_cam = DVec3::new(c.ray_x[q.x as usize], c.ray_y[q.y as usize], 1.0);
                let acc = &mut sums[p];
                acc.w += w;
                acc.wtr += r_cam * (w * q.t);
                acc.n += DVec3::new(
                    g_n[0].as_ref()[j] as f64,
                    g_n[1].as_ref()[j] as f64,
                    g_n[2].as_ref()[j] as f64,
                );
                acc.d -= w;
            }
        }
    }
    clear_after_rgb(&mut upstream[cleared..]);
    (
        sd.reduce_add() as f64,
        sn.reduce_add() as f64,
        sl.reduce_add() as f64,
        outliers,
    )
}

#[cfg(test)]
mod tests {
    use glam::DVec3;

    use super::super::geo::{geo_loss_in, plane_depth, GeoParams, Pass2};
    use super::super::topo::PlaneGrad;
    use crate::model::geometry::Plane;
    use crate::scene::{Camera, Intrinsics};
    use crate::splat::IMAGE_CHANNELS;

    /// A 64x48 view of a floor, a wall and a slanted plane, rendered close to them with
    /// noise, partial alpha, a few far outliers and pixels of no plane; Huber joints that put
    /// residuals on both sides.
    #[test]
    fn lanes_match_the_f64_reference() {
        let (w, h) = (64usize, 48usize);
        let cam = Camera::look_at(
            Intrinsics::from_fov(w as u32, h as u32, 70.0),
            DVec3::new(0.2, -0.4, 1.4),
            DVec3::new(0.5, 3.0, 0.9),
            DVec3::Z,
        );
        let planes = vec![
            Plane {
                normal: DVec3::Z,
                d: 0.0,
            },
            Plane {
                normal: DVec3::new(0.0, -1.0, 0.0),
                d: 3.5,
            },
            Plane {
                normal: DVec3::new(0.6, -0.5, 0.2).normalize(),
                d: 1.5,
            },
        ];
        let mut labels: Vec<i32> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                match (x, y) {
                    _ if (x * 7 + y * 3) % 41 == 0 => -1,
                    _ if y > 30 => 0,
                    _ if x > 44 => 2,
                    _ => 1,
                }
            })
            .collect();
        // Where a plane is met at a grazing angle, kilometres away, f32 depths are 1e-4 apart
        // (the rendered depth's own spacing): such pixels are left without a plane here.
        let far: Vec<bool> = plane_depth(&cam, &labels, &planes)
            .iter()
            .map(|&d| d > 10.0)
            .collect();
        for (l, far) in labels.iter_mut().zip(far) {
            if far {
                *l = -1;
            }
        }
        let dpi = plane_depth(&cam, &labels, &planes);
        let mut image = vec![0.0f32; w * h * IMAGE_CHANNELS];
        for (i, px) in image.chunks_exact_mut(IMAGE_CHANNELS).enumerate() {
            let a = 0.55 + 0.45 * (i as f32 * 0.37).sin().abs();
            let wobble = (i as f32 * 1.3).sin();
            let far = if i % 97 == 0 { 1.5 } else { 0.0 };
            px[3] = dpi[i] + 0.03 * wobble + far;
            let n = if labels[i] < 0 {
                DVec3::X
            } else {
                planes[labels[i] as usize].normal
            };
            for k in 0..3 {
                px[4 + k] = a * (n[k] as f32 + 0.1 * (i as f32 * (0.7 + k as f32)).cos());
            }
            px[7] = a;
        }
        let params = GeoParams {
            depth_weight: 1.0,
            normal_weight: 0.1,
            outlier_factor: 4.0,
            outlier_floor: 0.02,
            huber_depth: 0.02,
            huber_normal: 0.05,
        };
        let run = |pass2| {
            let mut up: Vec<f32> = (0..image.len()).map(|i| i as f32).collect();
            let mut g = vec![PlaneGrad::default(); planes.len()];
            let l = geo_loss_in(
                &mut Default::default(),
                &cam,
                &labels,
                &planes,
                &image,
                &params,
                0.7,
                pass2,
                &mut up,
                &mut g,
            );
            (l, up, g)
        };
        let (want, want_up, want_g) = run(Pass2::Reference);
        assert!(want.outliers > 10 && want.pixels > 2000, "{want:?}");
        let mut widths = vec![4];
        if crate::simd::has_avx2() {
            widths.push(8);
        }
        if crate::simd::has_avx512() {
            widths.push(16);
        }
        for width in widths {
            let (l, up, g) = run(Pass2::Lanes(width));
            assert_eq!(
                (l.pixels, l.outliers),
                (want.pixels, want.outliers),
                "{width} lanes"
            );
            let close = |a: f32, b: f32| (a - b).abs() <= 1e-5 * b.abs().max(1e-3);
            assert!(close(l.loss, want.loss), "{width} lanes: {l:?} {want:?}");
            assert!(close(l.depth, want.depth) && close(l.normal, want.normal));
            // The residuals are differences of near values (the rendered depth and normal
            // against the plane's), which f32 rounds to a few ulp of the values, not of the
            // difference: each channel is held to 1e-4 of its largest gradient, where a wrong
            // term would be off by the whole of its own.
            let mut largest = [0.0f32; IMAGE_CHANNELS];
            for (j, b) in want_up.iter().enumerate() {
                if j % IMAGE_CHANNELS >= 3 {
                    largest[j % IMAGE_CHANNELS] = largest[j % IMAGE_CHANNELS].max(b.abs());
                }
            }
            for (j, (a, b)) in up.iter().zip(&want_up).enumerate() {
                let ok = if j % IMAGE_CHANNELS < 3 {
                    a == b
                } else {
                    (a - b).abs()
                        <= 4.0 * f32::EPSILON * b.abs() + 1e-4 * largest[j % IMAGE_CHANNELS]
                };
                assert!(ok, "{width} lanes, float {j}: {a} against {b}");
            }
            // Sums of those terms: the same few 1e-5 of their size.
            for (p, (a, b)) in g.iter().zip(&want_g).enumerate() {
                let scale = b.n.length() + b.d.abs();
                let err = (a.n - b.n).length() + (a.d - b.d).abs();
                assert!(
                    err <= 2e-4 * scale,
                    "{width} lanes, plane {p}: {a:?} against {b:?}"
                );
            }
        }
    }
}
