//! L_rgb on the GPU against its CPU reference: the same value and the same gradient, written
//! into the RGB channels of the upstream buffer without touching the other five, on images
//! whose sizes are not multiples of the workgroup and narrower than the SSIM window, and with
//! per-pixel weights (the loss restricted to some pixels).

use crate::support;

use rand::{Rng, SeedableRng};
use support::storage_buffer;
use topogs::gpu::{read_buffer, GpuContext, GpuOptions};
use topogs::splat::IMAGE_CHANNELS;
use topogs::train::image_loss::{rgb_loss, rgb_loss_weighted};
use topogs::train::image_loss_gpu::GpuRgbLoss;

fn ctx() -> GpuContext {
    GpuContext::headless(GpuOptions::default()).expect("a GPU adapter (lavapipe in CI)")
}

struct Case {
    image: Vec<f32>,
    rgb: Vec<f32>,
    target: Vec<f32>,
}

/// A rendered image with colours slightly out of [0, 1] (the rasterizer does not clamp) and
/// arbitrary depth, normal and alpha, and a target correlated with it.
fn case(w: usize, h: usize, seed: u64) -> Case {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut image = vec![0.0f32; w * h * IMAGE_CHANNELS];
    let mut rgb = Vec::with_capacity(3 * w * h);
    let mut target = Vec::with_capacity(3 * w * h);
    for p in 0..w * h {
        for c in 0..IMAGE_CHANNELS {
            image[p * IMAGE_CHANNELS + c] = rng.random_range(-0.05..1.05);
        }
        for c in 0..3 {
            let x = image[p * IMAGE_CHANNELS + c];
            rgb.push(x);
            target.push((0.7 * x + rng.random_range(0.0..0.3)).clamp(0.0, 1.0));
        }
    }
    Case { image, rgb, target }
}

fn check(w: usize, h: usize, seed: u64) {
    check_on(&ctx(), w, h, seed);
}

fn check_on(ctx: &GpuContext, w: usize, h: usize, seed: u64) {
    let ctx = ctx.clone();
    let c = case(w, h, seed);
    let mut g_cpu = vec![0.0f32; 3 * w * h];
    let cpu = rgb_loss(&c.rgb, &c.target, w, h, 0.2, Some((&mut g_cpu, 1.0)));

    let image = storage_buffer(&ctx, &c.image);
    // Sentinels in every upstream channel: RGB must be overwritten, the rest kept.
    let sentinel: Vec<f32> = (0..w * h * IMAGE_CHANNELS).map(|i| i as f32).collect();
    let upstream = storage_buffer(&ctx, &sentinel);
    let mut loss = GpuRgbLoss::new(&ctx);
    loss.run(&ctx, &image, &c.target, w, h, 0.2, &upstream, false);
    let gpu = loss.finish(&ctx).unwrap();
    let up: Vec<f32> = bytemuck::pod_collect_to_vec(
        &read_buffer(&ctx, &upstream, 0, (4 * sentinel.len()) as u64).unwrap(),
    );

    assert!(
        (gpu.loss - cpu.loss).abs() < 1e-5 * cpu.loss.abs().max(1.0),
        "{w}x{h}: loss GPU {} CPU {}",
        gpu.loss,
        cpu.loss
    );
    assert!(
        (gpu.l1 - cpu.l1).abs() < 1e-5,
        "l1 {} vs {}",
        gpu.l1,
        cpu.l1
    );
    assert!(
        (gpu.ssim - cpu.ssim).abs() < 1e-5,
        "ssim {} vs {}",
        gpu.ssim,
        cpu.ssim
    );
    let scale = g_cpu.iter().fold(0.0f32, |m, g| m.max(g.abs()));
    assert!(scale > 0.0);
    let mut worst = 0.0f32;
    for p in 0..w * h {
        for k in 0..IMAGE_CHANNELS {
            let got = up[p * IMAGE_CHANNELS + k];
            if k < 3 {
                worst = worst.max((got - g_cpu[3 * p + k]).abs());
            } else {
                assert_eq!(
                    got,
                    sentinel[p * IMAGE_CHANNELS + k],
                    "pixel {p} channel {k}"
                );
            }
        }
    }
    assert!(
        worst <= 1e-3 * scale,
        "{w}x{h}: gradient differs by {worst} (largest {scale})"
    );
}

#[test]
fn gpu_rgb_loss_matches_the_cpu_reference() {
    check(37, 23, 1);
}

/// The GPU's path: parameters in a uniform buffer (a CPU adapter reads them from storage).
#[test]
fn gpu_rgb_loss_matches_with_the_parameters_in_uniforms() {
    let ctx = GpuContext::headless(GpuOptions {
        allow_params_in_storage: false,
        ..GpuOptions::default()
    })
    .expect("a GPU adapter (lavapipe in CI)");
    assert!(!ctx.caps.params_in_storage);
    check_on(&ctx, 37, 23, 4);
}

#[test]
fn gpu_rgb_loss_matches_on_images_narrower_than_the_window() {
    check(7, 5, 2);
    check(1, 300, 3);
}

#[test]
fn clearing_the_upstream_zeroes_everything_but_rgb() {
    let ctx = ctx();
    let (w, h) = (19, 11);
    let c = case(w, h, 4);
    let image = storage_buffer(&ctx, &c.image);
    let upstream = storage_buffer(&ctx, &vec![7.0; w * h * IMAGE_CHANNELS]);
    let mut loss = GpuRgbLoss::new(&ctx);
    loss.run(&ctx, &image, &c.target, w, h, 0.2, &upstream, true);
    loss.finish(&ctx).unwrap();
    let up: Vec<f32> = bytemuck::pod_collect_to_vec(
        &read_buffer(&ctx, &upstream, 0, (4 * w * h * IMAGE_CHANNELS) as u64).unwrap(),
    );
    for p in 0..w * h {
        assert!(up[p * IMAGE_CHANNELS..p * IMAGE_CHANNELS + 3]
            .iter()
            .any(|&g| g != 7.0 && g != 0.0));
        assert!(up[p * IMAGE_CHANNELS + 3..(p + 1) * IMAGE_CHANNELS]
            .iter()
            .all(|&g| g == 0.0));
    }
}

#[test]
fn weighted_gpu_rgb_loss_matches_the_weighted_cpu_reference() {
    let ctx = ctx();
    let (w, h) = (29, 17);
    let c = case(w, h, 5);
    // A disc of pixels counts, the rest not, as with a view's plane pixels.
    let m: Vec<f32> = (0..w * h)
        .map(|p| {
            let (x, y) = ((p % w) as f32 - 10.0, (p / w) as f32 - 8.0);
            if x * x + y * y < 40.0 {
                1.0
            } else {
                0.0
            }
        })
        .collect();
    let mut g_cpu = vec![0.0f32; 3 * w * h];
    let cpu = rgb_loss_weighted(
        &c.rgb,
        &c.target,
        w,
        h,
        0.2,
        Some(&m),
        Some((&mut g_cpu, 1.0)),
    );
    let image = storage_buffer(&ctx, &c.image);
    let upstream = storage_buffer(&ctx, &vec![0.0; w * h * IMAGE_CHANNELS]);
    let mut loss = GpuRgbLoss::new(&ctx);
    loss.set_weights(&ctx, Some(&m));
    loss.run(&ctx, &image, &c.target, w, h, 0.2, &upstream, false);
    let gpu = loss.finish(&ctx).unwrap();
    assert!(
        (gpu.loss - cpu.loss).abs() < 1e-5 * cpu.loss.abs().max(1.0),
        "loss GPU {} CPU {}",
        gpu.loss,
        cpu.loss
    );
    let up: Vec<f32> = bytemuck::pod_collect_to_vec(
        &read_buffer(&ctx, &upstream, 0, (4 * w * h * IMAGE_CHANNELS) as u64).unwrap(),
    );
    let scale = g_cpu.iter().fold(0.0f32, |a, g| a.max(g.abs()));
    for p in 0..w * h {
        for k in 0..3 {
            let (got, want) = (up[p * IMAGE_CHANNELS + k], g_cpu[3 * p + k]);
            assert!(
                (got - want).abs() <= 1e-3 * scale,
                "pixel {p}: {got} vs {want}"
            );
        }
    }
    // Back to all ones: the plain loss again.
    loss.set_weights(&ctx, None);
    loss.run(&ctx, &image, &c.target, w, h, 0.2, &upstream, false);
    let plain = rgb_loss(&c.rgb, &c.target, w, h, 0.2, None);
    let again = loss.finish(&ctx).unwrap();
    assert!(
        (again.loss - plain.loss).abs() < 1e-5,
        "{again:?} vs {plain:?}"
    );
}
