//! L_geo (paper Eq. 3) on the planar pixels of one view: lambda_d |D - D_pi| + lambda_n
//! |N - N_pi|_1, averaged over the pixels whose plane the ray meets in front of the camera,
//! with gradients to the rendered depth and normal (into the rasterizer's upstream layout) and
//! to the planes. D_pi = -(n . C + d) / (n . r) for the pixel ray r with camera z 1, so
//! dD_pi/dn = -X / (n . r) (X the ray's point on the plane) and dD_pi/dd = -1 / (n . r).
//! N_pi is n flipped toward the camera, as the rasterizer flips the rendered normals.

use glam::{DVec2, DVec3};

use super::topo::{Plane, PlaneGrad};
use crate::scene::Camera;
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
            let pl = planes[p as usize];
            let (o, r) = cam.ray_world(DVec2::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5));
            let den = pl.n.dot(r);
            let t = -(pl.n.dot(o) + pl.d) / den;
            if den.abs() > 1e-9 && t.is_finite() && t > 1e-3 {
                t as f32
            } else {
                0.0
            }
        })
        .collect()
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GeoLoss {
    pub loss: f32,
    /// Mean |D - D_pi| in metres and mean |N - N_pi|_1 over the same pixels.
    pub depth: f32,
    pub normal: f32,
    pub pixels: usize,
}

/// `image` is the forward output ([H*W][8]); adds `scale` * dL/d(image) into `upstream` (same
/// layout) and `scale` * dL/d(plane) into `plane_grads`.
#[allow(clippy::too_many_arguments)]
pub fn geo_loss(
    cam: &Camera,
    plane_of_pixel: &[i32],
    planes: &[Plane],
    image: &[f32],
    depth_weight: f32,
    normal_weight: f32,
    scale: f32,
    upstream: &mut [f32],
    plane_grads: &mut [PlaneGrad],
) -> GeoLoss {
    let w = cam.intrinsics.width as usize;
    let c = cam.center();
    // Pass 1: which pixels count (their mean needs the count first).
    let mut px: Vec<(usize, f64, DVec3, f64)> = Vec::new();
    for (i, &p) in plane_of_pixel.iter().enumerate() {
        if p < 0 {
            continue;
        }
        let pl = planes[p as usize];
        let (_, r) = cam.ray_world(DVec2::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5));
        let den = pl.n.dot(r);
        let t = -(pl.n.dot(c) + pl.d) / den;
        if den.abs() > 1e-9 && t.is_finite() && t > 1e-3 && image[i * IMAGE_CHANNELS + 7] > 0.05 {
            px.push((i, t, r, den));
        }
    }
    if px.is_empty() {
        return GeoLoss::default();
    }
    let inv = 1.0 / px.len() as f64;
    let (mut sd, mut sn) = (0.0f64, 0.0f64);
    for &(i, t, r, den) in &px {
        let p = plane_of_pixel[i] as usize;
        let pl = planes[p];
        let base = i * IMAGE_CHANNELS;
        let dd = image[base + 3] as f64 - t;
        sd += dd.abs();
        let sdd = dd.signum();
        upstream[base + 3] += scale * (depth_weight as f64 * sdd * inv) as f32;
        // dL/dD_pi = -lambda_d sign / N.
        let g_dpi = -(depth_weight as f64) * sdd * inv * scale as f64;
        let x = c + r * t;
        let mut g = PlaneGrad {
            n: g_dpi * (-x / den),
            d: g_dpi * (-1.0 / den),
        };
        let flip = if den < 0.0 { 1.0 } else { -1.0 };
        let npi = pl.n * flip;
        for k in 0..3 {
            let dn = image[base + 4 + k] as f64 - npi[k];
            sn += dn.abs();
            let s = dn.signum() * normal_weight as f64 * inv;
            upstream[base + 4 + k] += scale * s as f32;
            g.n[k] -= scale as f64 * s * flip;
        }
        plane_grads[p] += g;
    }
    let depth = (sd * inv) as f32;
    let normal = (sn * inv) as f32;
    GeoLoss {
        loss: depth_weight * depth + normal_weight * normal,
        depth,
        normal,
        pixels: px.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Intrinsics;

    fn setup() -> (Camera, Vec<i32>, Vec<Plane>, Vec<f32>) {
        let k = Intrinsics::from_fov(8, 6, 60.0);
        let cam = Camera::look_at(
            k,
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(0.3, 3.0, 1.2),
            DVec3::Z,
        );
        let labels: Vec<i32> = (0..48).map(|i| if i % 5 == 0 { -1 } else { 0 }).collect();
        let planes = vec![Plane {
            n: DVec3::new(0.1, -1.0, 0.05).normalize(),
            d: 3.0,
        }];
        let image: Vec<f32> = (0..48 * IMAGE_CHANNELS)
            .map(|j| match j % IMAGE_CHANNELS {
                3 => 2.8 + 0.02 * (j % 23) as f32,
                7 => 1.0,
                c => 0.3 * ((j + c) as f32).sin(),
            })
            .collect();
        (cam, labels, planes, image)
    }

    #[test]
    fn geo_plane_gradient_matches_finite_differences() {
        let (cam, labels, planes, image) = setup();
        let mut up = vec![0.0; image.len()];
        let mut g = vec![PlaneGrad::default()];
        geo_loss(
            &cam, &labels, &planes, &image, 1.0, 0.1, 1.0, &mut up, &mut g,
        );
        let loss = |pl: Plane| {
            let mut up = vec![0.0; image.len()];
            let mut g = vec![PlaneGrad::default()];
            geo_loss(&cam, &labels, &[pl], &image, 1.0, 0.1, 1.0, &mut up, &mut g).loss as f64
        };
        let eps = 1e-5;
        let p = planes[0];
        for k in 0..3 {
            let mut e = DVec3::ZERO;
            e[k] = eps;
            let fd =
                (loss(Plane { n: p.n + e, ..p }) - loss(Plane { n: p.n - e, ..p })) / (2.0 * eps);
            assert!(
                (fd - g[0].n[k]).abs() < 2e-2 * fd.abs().max(0.1),
                "dn{k}: {} vs {fd}",
                g[0].n[k]
            );
        }
        let fd =
            (loss(Plane { d: p.d + eps, ..p }) - loss(Plane { d: p.d - eps, ..p })) / (2.0 * eps);
        assert!(
            (fd - g[0].d).abs() < 2e-2 * fd.abs().max(0.1),
            "dd: {} vs {fd}",
            g[0].d
        );
    }

    #[test]
    fn geo_image_gradient_is_the_sign_of_the_residual_over_the_pixel_count() {
        let (cam, labels, planes, image) = setup();
        let mut up = vec![0.0; image.len()];
        let mut g = vec![PlaneGrad::default()];
        let l = geo_loss(
            &cam, &labels, &planes, &image, 1.0, 0.1, 1.0, &mut up, &mut g,
        );
        let dpi = plane_depth(&cam, &labels, &planes);
        let i = 1;
        let expect = (image[i * IMAGE_CHANNELS + 3] - dpi[i]).signum() / l.pixels as f32;
        assert!((up[i * IMAGE_CHANNELS + 3] - expect).abs() < 1e-6);
        assert_eq!(up[3], 0.0, "pixel 0 has no plane");
    }
}
