//! L_geo (paper Eq. 3) on the planar pixels of one view: lambda_d |D - D_pi| + lambda_n
//! |N - N_pi|_1, averaged over the pixels whose plane the ray meets in front of the camera,
//! leaving out outlier pixels (see `geo_loss`), with gradients to the rendered depth and
//! normal (into the rasterizer's upstream layout) and to the planes. D_pi = -(n . C + d) /
//! (n . r) for the pixel ray r with camera z 1, so dD_pi/dn = -X / (n . r) (X the ray's
//! point on the plane) and dD_pi/dd = -1 / (n . r).
//! N_pi is n flipped toward the camera, as the rasterizer flips the rendered normals; the
//! rendered normal is divided by the rendered alpha first, as the depth is.
//! On the CPU its pass 2 runs in f32 lanes (`geo_lanes`) beside the f64 reference it is tested
//! against; the trainer runs the same loss on the GPU (`geo_gpu`), and tests hold the two
//! together.

use glam::DVec3;
use rayon::prelude::*;

use super::geo_lanes::{self, LaneInputs};
use super::topo::PlaneGrad;
use crate::model::geometry::{pixel_centre_at, Plane, MIN_DEPTH_M, PARALLEL_EPS};
use crate::scene::Camera;
use crate::simd::{self, on_kernel_lanes, Lane};
use crate::splat::IMAGE_CHANNELS;

/// Plane depth of every pixel (0 where the pixel has no plane or the plane is behind).
pub fn plane_depth(cam: &Camera, plane_of_pixel: &[i32], planes: &[Plane]) -> Vec<f32> {
    let w = cam.intrinsics.width as usize;
    plane_of_pixel
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            if p < 0 {
                return 0.0;
            }
            planes[p as usize]
                .pixel_depth(cam, pixel_centre_at(i, w))
                .map_or(0.0, |t| t as f32)
        })
        .collect()
}

/// Weights of L_geo and its outlier rule.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeoParams {
    pub depth_weight: f32,
    pub normal_weight: f32,
    /// A pixel whose |D - D_pi| exceeds this many times the median of its plane in the view
    /// (and `outlier_floor` of its depth) is an occlusion boundary, a mislabel or a floater: a
    /// blend of another surface's depth. It still pulls the Gaussians it renders toward the
    /// plane (that is what removes floaters) but gives the plane no gradient.
    pub outlier_factor: f64,
    pub outlier_floor: f64,
    /// Below these residuals (metres, normal components) the L1 becomes quadratic (Huber,
    /// value matched at the joint): the sign of a float-rounding residual is not random noise,
    /// and Adam would follow it at full rate.
    pub huber_depth: f64,
    pub huber_normal: f64,
}

/// Huber with L1 slope 1 beyond `delta`: (value, derivative).
#[derive(Clone, Copy)]
struct Huber {
    delta: f64,
    /// 1 / delta: four f64 divisions a pixel were a good part of pass 2's time.
    inv: f64,
}

impl Huber {
    fn new(delta: f64) -> Self {
        Huber {
            delta,
            inv: 1.0 / delta,
        }
    }

    /// Both sides computed and one picked, without a branch: once training settles the
    /// residuals sit around `delta`, where a branch on the side is a coin toss (four
    /// residuals a pixel in pass 2).
    #[inline(always)]
    fn at(self, r: f64) -> (f64, f64) {
        let a = r.abs();
        let linear = (a >= self.delta) | (self.delta <= 0.0);
        let quad = (0.5 * (r * r * self.inv + self.delta), r * self.inv);
        let lin = (a, r.signum());
        (
            if linear { lin.0 } else { quad.0 },
            if linear { lin.1 } else { quad.1 },
        )
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GeoLoss {
    pub loss: f32,
    /// Mean |D - D_pi| in metres and mean |N - N_pi|_1 over the inlier pixels.
    pub depth: f32,
    pub normal: f32,
    pub pixels: usize,
    /// Planar pixels left out of the planes' gradient as outliers.
    pub outliers: usize,
}

/// `image` is the forward output ([H*W][8]); writes `scale` * dL/d(image) into the channels
/// after RGB of every pixel of `upstream` (same layout; zero where a pixel takes no part, the
/// RGB left as they are: L_rgb's) and adds `scale` * dL/d(plane) into `plane_grads`.
///
/// Why the outlier rule: L1's gradient is a sign, and Adam normalises the plane's gradient, so
/// any net imbalance of signs moves a plane at its full rate. Boundary pixels, where the
/// rendered depth blends a nearer or farther surface, are such an imbalance.
///
/// Pass 2 runs in f32 lanes (`geo_lanes`); `Pass2::Reference` is the same pass in f64 a
/// pixel at a time, which tests hold the lanes to.
///
/// `scratch` holds the passes' buffers between calls: a caller that runs this every step
/// keeps one (a fresh `GeoScratch::default()` does for a one-off).
#[allow(clippy::too_many_arguments)]
pub fn geo_loss(
    scratch: &mut GeoScratch,
    cam: &Camera,
    plane_of_pixel: &[i32],
    planes: &[Plane],
    image: &[f32],
    params: &GeoParams,
    scale: f32,
    upstream: &mut [f32],
    plane_grads: &mut [PlaneGrad],
) -> GeoLoss {
    geo_loss_in(
        scratch,
        cam,
        plane_of_pixel,
        planes,
        image,
        params,
        scale,
        Pass2::Lanes(simd::widest_lanes()),
        upstream,
        plane_grads,
    )
}

/// How pass 2 runs: in lanes of a width (`simd::widest_lanes` or narrower), or the f64
/// reference.
#[derive(Clone, Copy, PartialEq)]
pub(super) enum Pass2 {
    Lanes(usize),
    /// Only the tests run it (`geo_lanes::tests`): the trainer runs the lanes.
    #[cfg_attr(not(test), allow(dead_code))]
    Reference,
}

/// `geo_loss` with pass 2 run as `pass2` says.
#[allow(clippy::too_many_arguments)]
pub(super) fn geo_loss_in(
    scratch: &mut GeoScratch,
    cam: &Camera,
    plane_of_pixel: &[i32],
    planes: &[Plane],
    image: &[f32],
    params: &GeoParams,
    scale: f32,
    pass2: Pass2,
    upstream: &mut [f32],
    plane_grads: &mut [PlaneGrad],
) -> GeoLoss {
    let w = cam.intrinsics.width as usize;
    let c = cam.center();
    // Per plane: n . C + d and the normal in camera axes, so that a pixel's ray (camera z 1)
    // meets it at t = -(n . C + d) / (n_cam . r_cam) without a world ray per pixel (the
    // same as `Plane::pixel_point` up to rounding).
    let per_plane: Vec<(f64, DVec3)> = planes
        .iter()
        .map(|p| (p.signed_distance(c), cam.rotation * p.normal))
        .collect();
    let GeoScratch {
        parts,
        ray_x,
        ray_y,
    } = scratch;
    // The rays' camera x by column and y by row (`Camera::ray_camera`'s formula), so
    // that no pixel divides.
    let rows = plane_of_pixel.len().div_ceil(w.max(1));
    ray_x.clear();
    ray_x.extend((0..w).map(|x| cam.ray_camera(pixel_centre_at(x, w)).x));
    ray_y.clear();
    ray_y.extend((0..rows).map(|y| cam.ray_camera(pixel_centre_at(y * w, w)).y));
    let (ray_x, ray_y) = (&ray_x[..], &ray_y[..]);
    parts.resize_with(plane_of_pixel.len().div_ceil(GEO_CHUNK), GeoPart::default);
    // Pass 1: which pixels have a plane in front and a rendered surface, with their
    // plane depth; each chunk's residuals grouped by plane for the medians.
    plane_of_pixel
        .par_chunks(GEO_CHUNK)
        .zip(parts.par_iter_mut())
        .enumerate()
        .for_each(|(k, (labels, part))| {
            part.px.clear();
            part.start.clear();
            part.start.resize(planes.len() + 1, 0);
            let first = k * GEO_CHUNK;
            let (mut x, mut y) = (first % w, first / w);
            for (o, &p) in labels.iter().enumerate() {
                let (px_x, px_y) = (x, y);
                x += 1;
                if x == w {
                    (x, y) = (0, y + 1);
                }
                let i = first + o;
                let alpha = image[i * IMAGE_CHANNELS + 7];
                if p < 0 || alpha.is_nan() || alpha <= 0.05 {
                    continue;
                }
                let (sd, n_cam) = per_plane[p as usize];
                let r_cam = DVec3::new(ray_x[px_x], ray_y[px_y], 1.0);
                let denom = n_cam.dot(r_cam);
                if denom.is_nan() || denom.abs() <= PARALLEL_EPS {
                    continue;
                }
                let t = -sd / denom;
                if t.is_finite() && t > MIN_DEPTH_M {
                    part.start[p as usize + 1] += 1;
                    part.px.push(GeoPixel {
                        i: i as u32,
                        x: px_x as u32,
                        y: px_y as u32,
                        t,
                        inv_den: 1.0 / denom,
                    });
                }
            }
            for p in 0..planes.len() {
                part.start[p + 1] += part.start[p];
            }
            part.next.clear();
            part.next.extend_from_slice(&part.start[..planes.len()]);
            part.residuals.clear();
            part.residuals.resize(part.px.len(), 0.0);
            for g in &part.px {
                let p = plane_of_pixel[g.i as usize] as usize;
                let d = image[g.i as usize * IMAGE_CHANNELS + 3] as f64;
                part.residuals[part.next[p]] = (d - g.t).abs();
                part.next[p] += 1;
            }
        });
    // Each plane's median apart, its residuals gathered from the chunks (the median does
    // not depend on their order).
    let parts = &parts[..];
    let medians: Vec<f64> = (0..planes.len())
        .into_par_iter()
        .map_init(Vec::new, |r: &mut Vec<f64>, p| {
            r.clear();
            for part in parts {
                r.extend_from_slice(&part.residuals[part.start[p]..part.start[p + 1]]);
            }
            if r.is_empty() {
                return 0.0;
            }
            let k = r.len() / 2;
            *r.select_nth_unstable_by(k, f64::total_cmp).1
        })
        .collect();
    // Pixels past the labels (none when they cover the image) take no part.
    if let Some(rest) = upstream.get_mut(parts.len() * GEO_CHUNK * IMAGE_CHANNELS..) {
        clear_after_rgb(rest);
    }
    accumulate(
        &GeoPass {
            cam,
            plane_of_pixel,
            planes,
            image,
            params,
            scale,
            ray_x,
            ray_y,
            pass2,
        },
        upstream,
        plane_grads,
        parts,
        &medians,
    )
}

/// A pixel that takes part in L_geo: its index and column and row, its plane depth and
/// 1 / (n_cam . r_cam) of its ray.
#[derive(Clone, Copy, Debug)]
pub(super) struct GeoPixel {
    pub i: u32,
    pub x: u32,
    pub y: u32,
    pub t: f64,
    pub inv_den: f64,
}

/// Pass 1's findings in one chunk of `GEO_CHUNK` image pixels.
#[derive(Default)]
struct GeoPart {
    /// The pixels that take part, in pixel order.
    px: Vec<GeoPixel>,
    /// Their depth residuals grouped by plane, plane p's at `start[p]..start[p + 1]`.
    residuals: Vec<f64>,
    start: Vec<usize>,
    /// The grouping's next free slot per plane.
    next: Vec<usize>,
}

/// Buffers of `geo_loss` kept between its calls (a few MB at 640x480: allocated anew each
/// step they were page faults). Owned by the caller, not a thread's: the step runs on
/// whichever pool thread takes it, so a copy per thread grew with the pool.
#[derive(Default)]
pub struct GeoScratch {
    parts: Vec<GeoPart>,
    ray_x: Vec<f64>,
    ray_y: Vec<f64>,
}

/// Image pixels per task of `geo_loss`'s passes (fixed, so that its sums are added in one
/// order on any number of threads).
const GEO_CHUNK: usize = 8192;

/// What both passes of `geo_loss` read.
struct GeoPass<'a> {
    cam: &'a Camera,
    plane_of_pixel: &'a [i32],
    planes: &'a [Plane],
    image: &'a [f32],
    params: &'a GeoParams,
    scale: f32,
    ray_x: &'a [f64],
    ray_y: &'a [f64],
    pass2: Pass2,
}

/// One plane's share of a chunk of pass 2: with w = dL/dD_pi / (n . r) at each pixel, the
/// depth term's gradient to n is -w X = -w C - R^T (w t r_cam), summed here as sum w and
/// sum w t r_cam (camera axes) and turned into world axes once per plane.
#[derive(Clone, Copy, Default)]
pub(super) struct PlaneSums {
    pub w: f64,
    pub wtr: DVec3,
    /// The normal term's gradient to n (world axes) and the gradient to d.
    pub n: DVec3,
    pub d: f64,
}

/// Zeroes the channels after RGB of each pixel of `upstream` ([..][8]).
pub fn clear_after_rgb(upstream: &mut [f32]) {
    for u in upstream.chunks_exact_mut(IMAGE_CHANNELS) {
        u[3..].fill(0.0);
    }
}

/// Pass 2 of `geo_loss`: the loss and its gradients over the pixels of pass 1.
fn accumulate(
    g: &GeoPass,
    upstream: &mut [f32],
    plane_grads: &mut [PlaneGrad],
    parts: &[GeoPart],
    medians: &[f64],
) -> GeoLoss {
    let (params, image, planes, scale) = (g.params, g.image, g.planes, g.scale);
    let pixels: usize = parts.iter().map(|p| p.px.len()).sum();
    if pixels == 0 {
        upstream
            .par_chunks_mut(GEO_CHUNK * IMAGE_CHANNELS)
            .for_each(clear_after_rgb);
        return GeoLoss::default();
    }
    let inlier = |p: usize, dd: f64, t: f64| {
        dd.abs() <= (params.outlier_factor * medians[p]).max(params.outlier_floor * t)
    };
    let (dw, nw) = (params.depth_weight as f64, params.normal_weight as f64);
    let (h_depth, h_normal) = (
        Huber::new(params.huber_depth),
        Huber::new(params.huber_normal),
    );
    let inv = 1.0 / pixels as f64;
    let normals: Vec<[f32; 3]> = planes.iter().map(|p| p.normal.as_vec3().into()).collect();
    let limits: Vec<f32> = medians
        .iter()
        .map(|m| (params.outlier_factor * m) as f32)
        .collect();
    let lanes = LaneInputs {
        image,
        plane_of_pixel: g.plane_of_pixel,
        normals: &normals,
        limits: &limits,
        outlier_floor: params.outlier_floor as f32,
        depth_weight: params.depth_weight,
        normal_weight: params.normal_weight,
        inv: inv as f32,
        scale,
        huber_depth: params.huber_depth as f32,
        huber_normal: params.huber_normal as f32,
        ray_x: g.ray_x,
        ray_y: g.ray_y,
    };
    // Pass 1's chunks, each with its own stretch of `upstream`, its partial sums and plane
    // gradients, added in chunk order: the same bits on any number of threads.
    let partial: Vec<(f64, f64, f64, usize, Vec<PlaneSums>)> = upstream
        .par_chunks_mut(GEO_CHUNK * IMAGE_CHANNELS)
        .zip(parts.par_iter())
        .enumerate()
        .map(|(k, (upstream, part))| {
            let first = k * GEO_CHUNK * IMAGE_CHANNELS;
            let mut sums = vec![PlaneSums::default(); planes.len()];
            if let Pass2::Lanes(width) = g.pass2 {
                let (sd, sn, sl, outliers) = on_kernel_lanes!(
                    width,
                    Lane,
                    geo_lanes::chunk(&lanes, &part.px, first, upstream, &mut sums)
                );
                return (sd, sn, sl, outliers, sums);
            }
            // Each pixel's channels after RGB written once, in pixel order: the gradient where
            // it takes part, zeros between (the caller's fill of the whole buffer was one
            // thread writing 10 MB at 640x480, and the sums' read-modify-writes missed cache).
            let mut cleared = 0;
            let (mut sd, mut sn, mut sl) = (0.0f64, 0.0f64, 0.0f64);
            let mut outliers = 0;
            for q in &part.px {
                let (i, t) = (q.i as usize, q.t);
                let p = g.plane_of_pixel[i] as usize;
                let base = i * IMAGE_CHANNELS;
                let up = base - first;
                clear_after_rgb(&mut upstream[cleared..up]);
                cleared = up + IMAGE_CHANNELS;
                let out = &mut upstream[up..cleared];
                let dd = image[base + 3] as f64 - t;
                let keep = inlier(p, dd, t);
                outliers += usize::from(!keep);
                sd += dd.abs();
                let (ld, sdd) = h_depth.at(dd);
                sl += dw * ld;
                out[3] = scale * (dw * sdd * inv) as f32;
                // dL/dD_pi = -lambda_d sign / N, and w = dL/dD_pi / (n . r).
                let wgt = -dw * sdd * inv * scale as f64 * q.inv_den;
                let flip = if q.inv_den < 0.0 { 1.0 } else { -1.0 };
                let npi = planes[p].normal * flip;
                // The rendered normal is alpha-weighted, like the depth before its division:
                // compare N / alpha, or every pixel short of full alpha would pull the plane's
                // normal toward the sign vector of its components.
                let alpha = image[base + 7] as f64;
                let inv_a = 1.0 / alpha;
                let mut g_alpha = 0.0;
                let mut g_n = DVec3::ZERO;
                for k in 0..3 {
                    let nk = image[base + 4 + k] as f64;
                    let dn = nk * inv_a - npi[k];
                    sn += dn.abs();
                    let (ln, sg) = h_normal.at(dn);
                    sl += nw * ln;
                    let s = sg * nw * inv;
                    out[4 + k] = scale * (s * inv_a) as f32;
                    g_alpha -= s * nk * inv_a * inv_a;
                    g_n[k] = -(scale as f64) * s * flip;
                }
                out[7] = scale * g_alpha as f32;
                if keep {
                    let r_cam = DVec3::new(g.ray_x[q.x as usize], g.ray_y[q.y as usize], 1.0);
                    let acc = &mut sums[p];
                    acc.w += wgt;
                    acc.wtr += r_cam * (wgt * t);
                    acc.n += g_n;
                    acc.d -= wgt;
                }
            }
            clear_after_rgb(&mut upstream[cleared..]);
            (sd, sn, sl, outliers, sums)
        })
        .collect();
    let (mut sd, mut sn, mut sl) = (0.0f64, 0.0f64, 0.0f64);
    let mut outliers = 0;
    let (c, rt) = (g.cam.center(), g.cam.rotation.transpose());
    let mut total = vec![PlaneSums::default(); planes.len()];
    for (d, n, l, o, sums) in partial {
        (sd, sn, sl, outliers) = (sd + d, sn + n, sl + l, outliers + o);
        for (acc, s) in total.iter_mut().zip(sums) {
            acc.w += s.w;
            acc.wtr += s.wtr;
            acc.n += s.n;
            acc.d += s.d;
        }
    }
    for (grad, s) in plane_grads.iter_mut().zip(total) {
        *grad += PlaneGrad {
            n: s.n - c * s.w - rt * s.wtr,
            d: s.d,
        };
    }
    let depth = (sd * inv) as f32;
    let normal = (sn * inv) as f32;
    GeoLoss {
        loss: (sl * inv) as f32,
        depth,
        normal,
        pixels,
        outliers,
    }
}

#[cfg(test)]
#[path = "geo_tests.rs"]
mod tests;
