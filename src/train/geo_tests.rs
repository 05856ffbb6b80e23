//! `geo_loss`'s gradients against finite differences, its outlier rule, the upstream channels
//! it writes, and a normal rendered at partial alpha.

use super::*;

/// `geo_loss` with buffers of its own, as a one-off caller runs it.
#[allow(clippy::too_many_arguments)]
fn geo_loss(
    cam: &Camera,
    plane_of_pixel: &[i32],
    planes: &[Plane],
    image: &[f32],
    params: &GeoParams,
    scale: f32,
    upstream: &mut [f32],
    plane_grads: &mut [PlaneGrad],
) -> GeoLoss {
    super::geo_loss(
        &mut GeoScratch::default(),
        cam,
        plane_of_pixel,
        planes,
        image,
        params,
        scale,
        upstream,
        plane_grads,
    )
}
use crate::scene::Intrinsics;

/// Every pixel of the test image is an inlier under these.
const PARAMS: GeoParams = GeoParams {
    depth_weight: 1.0,
    normal_weight: 0.1,
    outlier_factor: 1e9,
    outlier_floor: 0.0,
    huber_depth: 0.0,
    huber_normal: 0.0,
};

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
        normal: DVec3::new(0.1, -1.0, 0.05).normalize(),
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
        &cam, &labels, &planes, &image, &PARAMS, 1.0, &mut up, &mut g,
    );
    let loss = |pl: Plane| {
        let mut up = vec![0.0; image.len()];
        let mut g = vec![PlaneGrad::default()];
        geo_loss(&cam, &labels, &[pl], &image, &PARAMS, 1.0, &mut up, &mut g).loss as f64
    };
    let eps = 1e-5;
    let p = planes[0];
    for k in 0..3 {
        let mut e = DVec3::ZERO;
        e[k] = eps;
        let tilted = |e: DVec3| Plane::new(p.normal + e, p.d);
        let fd = (loss(tilted(e)) - loss(tilted(-e))) / (2.0 * eps);
        assert!(
            (fd - g[0].n[k]).abs() < 2e-2 * fd.abs().max(0.1),
            "dn{k}: {} vs {fd}",
            g[0].n[k]
        );
    }
    let fd = (loss(Plane { d: p.d + eps, ..p }) - loss(Plane { d: p.d - eps, ..p })) / (2.0 * eps);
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
        &cam, &labels, &planes, &image, &PARAMS, 1.0, &mut up, &mut g,
    );
    let dpi = plane_depth(&cam, &labels, &planes);
    let i = 1;
    let expect = (image[i * IMAGE_CHANNELS + 3] - dpi[i]).signum() / l.pixels as f32;
    assert!((up[i * IMAGE_CHANNELS + 3] - expect).abs() < 1e-6);
    assert_eq!(up[3], 0.0, "pixel 0 has no plane");
}

/// The upstream it is given may hold anything (the backend's buffer from the last step):
/// every channel after RGB comes out as from a zeroed buffer, the RGB as they were, with a
/// pixel without a plane, pixels past the labels and a view with no planar pixel at all.
#[test]
fn geo_writes_the_channels_after_rgb_and_leaves_the_rgb() {
    let (cam, labels, planes, image) = setup();
    let short = &labels[..labels.len() - 3];
    let off_plane = vec![-1; labels.len()];
    for labels in [&labels[..], short, &off_plane[..]] {
        let mut clean = vec![0.0; image.len()];
        let mut g = vec![PlaneGrad::default()];
        geo_loss(
            &cam, labels, &planes, &image, &PARAMS, 1.0, &mut clean, &mut g,
        );
        let mut stale: Vec<f32> = (0..image.len()).map(|i| 7.0 + i as f32).collect();
        let mut g = vec![PlaneGrad::default()];
        geo_loss(
            &cam, labels, &planes, &image, &PARAMS, 1.0, &mut stale, &mut g,
        );
        for (i, (s, c)) in stale.iter().zip(&clean).enumerate() {
            if i % IMAGE_CHANNELS < 3 {
                assert_eq!(*s, 7.0 + i as f32, "RGB float {i} changed");
            } else {
                assert_eq!(s.to_bits(), c.to_bits(), "float {i}: {s} vs {c}");
            }
        }
    }
}

#[test]
fn geo_image_gradient_matches_finite_differences_with_partial_alpha_and_huber() {
    let (cam, labels, planes, mut image) = setup();
    for (p, px) in image.chunks_exact_mut(IMAGE_CHANNELS).enumerate() {
        px[7] = 0.6 + 0.3 * (p as f32).sin();
    }
    // Joints that put some residuals on each side.
    let params = GeoParams {
        huber_depth: 0.05,
        huber_normal: 0.2,
        ..PARAMS
    };
    let mut up = vec![0.0; image.len()];
    let mut g = vec![PlaneGrad::default()];
    geo_loss(
        &cam, &labels, &planes, &image, &params, 1.0, &mut up, &mut g,
    );
    let loss = |img: &[f32]| {
        let mut up = vec![0.0; img.len()];
        let mut g = vec![PlaneGrad::default()];
        geo_loss(&cam, &labels, &planes, img, &params, 1.0, &mut up, &mut g).loss as f64
    };
    let eps = 1e-3f32;
    for pixel in [1usize, 7, 13, 22] {
        for ch in 3..8 {
            let j = pixel * IMAGE_CHANNELS + ch;
            let (mut a, mut b) = (image.clone(), image.clone());
            a[j] += eps;
            b[j] -= eps;
            let fd = (loss(&a) - loss(&b)) / (2.0 * eps as f64);
            assert!(
                (fd - up[j] as f64).abs() < 1e-3 + 2e-2 * fd.abs(),
                "pixel {pixel} channel {ch}: {} vs {fd}",
                up[j]
            );
        }
    }
}

#[test]
fn an_outlier_pixel_pulls_its_gaussians_but_not_the_plane() {
    let (cam, labels, planes, mut image) = setup();
    let dpi = plane_depth(&cam, &labels, &planes);
    for (p, px) in image.chunks_exact_mut(IMAGE_CHANNELS).enumerate() {
        px[3] = dpi[p] + 0.01 * (p as f32 * 0.7).sin();
    }
    let params = GeoParams {
        outlier_factor: 3.0,
        outlier_floor: 0.01,
        ..PARAMS
    };
    let far = 1;
    let run = |offset: f32| {
        let mut img = image.clone();
        img[far * IMAGE_CHANNELS + 3] = dpi[far] + offset;
        let mut up = vec![0.0; img.len()];
        let mut g = vec![PlaneGrad::default()];
        let l = geo_loss(&cam, &labels, &planes, &img, &params, 1.0, &mut up, &mut g);
        (l, up[far * IMAGE_CHANNELS + 3], g[0])
    };
    let (l_near, up_near, g_near) = run(2.0);
    let (l_far, up_far, g_far) = run(-2.0);
    assert_eq!(l_near.outliers, 1);
    assert_eq!(l_far.outliers, 1);
    assert!(up_near > 0.0 && up_far < 0.0, "{up_near} {up_far}");
    assert!(
        (g_near.d - g_far.d).abs() < 1e-12 && (g_near.n - g_far.n).length() < 1e-12,
        "the outlier's sign reached the plane"
    );
}

#[test]
fn a_normal_rendered_at_partial_alpha_matches_its_plane() {
    let (cam, labels, planes, mut image) = setup();
    let n = planes[0].normal;
    for px in image.chunks_exact_mut(IMAGE_CHANNELS) {
        let a = 0.7;
        px[7] = a;
        // The plane faces this camera, so N_pi is n itself.
        for k in 0..3 {
            px[4 + k] = (a as f64 * n[k]) as f32;
        }
    }
    let mut up = vec![0.0; image.len()];
    let mut g = vec![PlaneGrad::default()];
    let l = geo_loss(
        &cam, &labels, &planes, &image, &PARAMS, 1.0, &mut up, &mut g,
    );
    assert!(l.normal < 1e-6, "normal residual {}", l.normal);
}
