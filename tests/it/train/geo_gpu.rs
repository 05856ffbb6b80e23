//! L_geo on the GPU against its f64 CPU reference, on a view with three planes (one behind the
//! camera), unlabelled pixels, pixels under the alpha cut, residuals in the Huber zone and past
//! it, and outliers: the same pixel and outlier counts, loss terms, image gradients and plane
//! gradients.

use crate::support;

use glam::{DVec2, DVec3};
use rand::{Rng, SeedableRng};
use support::storage_buffer;
use topogs::gpu::{read_buffer, GpuContext, GpuOptions};
use topogs::model::geometry::Plane;
use topogs::scene::{Camera, Intrinsics};
use topogs::splat::IMAGE_CHANNELS;
use topogs::train::geo::{geo_loss, GeoParams, GeoScratch};
use topogs::train::geo_gpu::GpuGeoLoss;
use topogs::train::topo::PlaneGrad;

const PARAMS: GeoParams = GeoParams {
    depth_weight: 1.0,
    normal_weight: 0.1,
    outlier_factor: 3.0,
    outlier_floor: 0.01,
    huber_depth: 0.002,
    huber_normal: 0.01,
};

struct View {
    cam: Camera,
    labels: Vec<i32>,
    planes: Vec<Plane>,
    image: Vec<f32>,
}

/// The camera looks down enough that no plane is seen at a grazing angle: there the f32 ray
/// of the GPU moves D_pi by far more than f64 rounding (1 mm at 1% of a radian), as the
/// rasterizer's own f32 depth does, and the two would not be comparable pixel by pixel.
fn view(w: u32, h: u32, seed: u64) -> View {
    let cam = Camera::look_at(
        Intrinsics::from_fov(w, h, 70.0),
        DVec3::new(0.3, -3.0, 2.5),
        DVec3::new(0.0, 1.0, -0.5),
        DVec3::Z,
    );
    let planes = vec![
        // Back wall y = 1, floor z = 0, and a plane behind the camera (y = -5).
        Plane {
            normal: DVec3::Y,
            d: -1.0,
        },
        Plane {
            normal: DVec3::Z,
            d: 0.0,
        },
        Plane {
            normal: DVec3::Y,
            d: 5.0,
        },
    ];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let n = (w * h) as usize;
    let mut labels = vec![-1; n];
    let mut image = vec![0.0f32; n * IMAGE_CHANNELS];
    let c = cam.center();
    for i in 0..n {
        let (x, y) = (i % w as usize, i / w as usize);
        let (_, r) = cam.ray_world(DVec2::new(x as f64 + 0.5, y as f64 + 0.5));
        let label = ((x / 6 + 2 * (y / 5)) % 4) as i32 - 1;
        labels[i] = label;
        let px = &mut image[i * IMAGE_CHANNELS..(i + 1) * IMAGE_CHANNELS];
        px[0] = rng.random_range(0.0..1.0);
        if label < 0 {
            px[3] = rng.random_range(1.0..5.0);
            px[7] = rng.random_range(0.0..1.0);
            continue;
        }
        let pl = planes[label as usize];
        let t = pl
            .ray_param(c, r)
            .expect("no test ray is parallel to a plane");
        // Residuals: most within a few Huber joints, some far (outliers of their plane).
        let dd = if rng.random_range(0.0..1.0) < 0.06 {
            rng.random_range(0.2..0.6)
        } else {
            rng.random_range(-0.006..0.006)
        };
        let alpha = if rng.random_range(0.0..1.0) < 0.05 {
            0.03
        } else {
            rng.random_range(0.3..1.0)
        };
        let flip = if pl.normal.dot(r) < 0.0 { 1.0 } else { -1.0 };
        px[3] = (t.abs() + dd) as f32;
        for k in 0..3 {
            px[4 + k] = (alpha * (pl.normal[k] * flip + rng.random_range(-0.03..0.03))) as f32;
        }
        px[7] = alpha as f32;
    }
    View {
        cam,
        labels,
        planes,
        image,
    }
}

fn check(ctx: &GpuContext, w: u32, h: u32, seed: u64) {
    let v = view(w, h, seed);
    let mut up_cpu = vec![0.0f32; v.image.len()];
    let mut g_cpu = vec![PlaneGrad::default(); v.planes.len()];
    let cpu = geo_loss(
        &mut GeoScratch::default(),
        &v.cam,
        &v.labels,
        &v.planes,
        &v.image,
        &PARAMS,
        1.0,
        &mut up_cpu,
        &mut g_cpu,
    );
    assert!(
        cpu.pixels > 0 && cpu.outliers > 0,
        "the case has inliers and outliers"
    );

    let image = storage_buffer(ctx, &v.image);
    let upstream = storage_buffer(ctx, &vec![9.0; v.image.len()]);
    let mut geo = GpuGeoLoss::new(ctx);
    geo.run(
        ctx, &v.cam, &v.labels, &v.planes, &PARAMS, &image, &upstream,
    );
    let (gpu, g_gpu) = geo.finish(ctx).unwrap();
    let up: Vec<f32> = bytemuck::pod_collect_to_vec(
        &read_buffer(ctx, &upstream, 0, 4 * v.image.len() as u64).unwrap(),
    );

    assert_eq!(gpu.pixels, cpu.pixels, "{w}x{h}: planar pixels");
    assert_eq!(gpu.outliers, cpu.outliers, "{w}x{h}: outliers");
    for (name, a, b) in [
        ("loss", gpu.loss, cpu.loss),
        ("depth", gpu.depth, cpu.depth),
        ("normal", gpu.normal, cpu.normal),
    ] {
        assert!(
            (a - b).abs() <= 1e-4 * b.abs(),
            "{w}x{h}: {name} GPU {a} CPU {b}"
        );
    }
    let mut worst = [0.0f32; IMAGE_CHANNELS];
    let mut scale = [0.0f32; IMAGE_CHANNELS];
    for (i, (a, b)) in up.iter().zip(&up_cpu).enumerate() {
        worst[i % IMAGE_CHANNELS] = worst[i % IMAGE_CHANNELS].max((a - b).abs());
        scale[i % IMAGE_CHANNELS] = scale[i % IMAGE_CHANNELS].max(b.abs());
    }
    // RGB is zeroed for L_rgb to fill; every other channel is L_geo's gradient.
    assert_eq!(&worst[..3], &[0.0; 3], "RGB channels are zeroed");
    for k in 3..IMAGE_CHANNELS {
        assert!(scale[k] > 0.0, "channel {k} has a gradient");
        assert!(
            worst[k] <= 1e-3 * scale[k],
            "{w}x{h}: channel {k} differs by {} (largest {})",
            worst[k],
            scale[k]
        );
    }
    let largest = g_cpu
        .iter()
        .flat_map(|g| [g.n.x, g.n.y, g.n.z, g.d])
        .fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(largest > 0.0);
    // The f32 rounding of a plane's depth (about a micrometre) is shared by its pixels, and
    // moves every Huber-zone slope (residual / 2 mm) the same way: it does not average out.
    for (i, (a, b)) in g_gpu.iter().zip(&g_cpu).enumerate() {
        let diff = (a.n - b.n).abs().max_element().max((a.d - b.d).abs());
        assert!(
            diff <= 5e-3 * largest,
            "{w}x{h}: plane {i} gradient GPU {a:?} CPU {b:?}"
        );
    }
    // The plane behind the camera has no pixels, hence no gradient.
    assert_eq!(g_gpu[2], PlaneGrad::default());
}

#[test]
fn gpu_geo_loss_matches_the_cpu_reference() {
    let ctx = GpuContext::headless(GpuOptions::default()).expect("a GPU adapter (lavapipe in CI)");
    check(&ctx, 61, 43, 1);
    check(&ctx, 300, 17, 2);
}

#[test]
fn gpu_geo_loss_matches_without_float_atomics_or_subgroups() {
    let ctx = GpuContext::headless(GpuOptions {
        allow_float_atomics: false,
        allow_subgroups: false,
        ..GpuOptions::default()
    })
    .expect("a GPU adapter (lavapipe in CI)");
    check(&ctx, 61, 43, 3);
}

/// The GPU's path: parameters in a uniform buffer (a CPU adapter reads them from storage).
#[test]
fn gpu_geo_loss_matches_with_the_parameters_in_uniforms() {
    let ctx = GpuContext::headless(GpuOptions {
        allow_params_in_storage: false,
        ..GpuOptions::default()
    })
    .expect("a GPU adapter (lavapipe in CI)");
    assert!(!ctx.caps.params_in_storage);
    check(&ctx, 61, 43, 4);
}

#[test]
fn a_view_without_planar_pixels_gives_zero() {
    let ctx = GpuContext::headless(GpuOptions::default()).expect("a GPU adapter (lavapipe in CI)");
    let v = view(16, 12, 4);
    let none = vec![-1; v.labels.len()];
    let image = storage_buffer(&ctx, &v.image);
    let upstream = storage_buffer(&ctx, &vec![9.0; v.image.len()]);
    let mut geo = GpuGeoLoss::new(&ctx);
    geo.run(&ctx, &v.cam, &none, &v.planes, &PARAMS, &image, &upstream);
    let (loss, grads) = geo.finish(&ctx).unwrap();
    assert_eq!(loss.pixels, 0);
    assert_eq!(loss.loss, 0.0);
    assert!(grads.iter().all(|g| *g == PlaneGrad::default()));
    let up: Vec<f32> = bytemuck::pod_collect_to_vec(
        &read_buffer(&ctx, &upstream, 0, 4 * v.image.len() as u64).unwrap(),
    );
    assert!(up.iter().all(|&g| g == 0.0), "every channel is cleared");
}
