//! Behaviour beyond matching the maths: invalid Gaussians never reach a pixel, forward output
//! is deterministic, a 120k-Gaussian scene renders on lavapipe without losing the device,
//! buffers are reused across scene sizes, and the densification statistics accumulate.

use crate::support::raster as raster_common;

use raster_common::*;
use topogs::splat::{GaussianBuffers, GaussianGrads, HostGaussians, Rasterizer, RenderOptions};

fn render(
    r: &mut Rasterizer,
    ctx: &topogs::gpu::GpuContext,
    g: &HostGaussians,
    cam: &topogs::scene::Camera,
) -> Vec<f32> {
    let buf = GaussianBuffers::upload(ctx, g);
    let img = r
        .forward(&buf, cam, &RenderOptions::default())
        .unwrap()
        .read(ctx)
        .unwrap();
    [img.rgb, img.depth, img.normal, img.alpha].concat()
}

#[test]
fn nan_and_degenerate_gaussians_do_not_change_the_image() {
    let ctx = gpu();
    let mut r = Rasterizer::new(&ctx);
    let (g, cam) = random_scene(800, 90, 70, 1, 11);
    let clean = render(&mut r, &ctx, &g, &cam);
    let mut dirty = g.clone();
    let mut add = |f: &dyn Fn(&mut HostGaussians, usize)| {
        let i = dirty.len();
        dirty.means.push(g.means[5]);
        dirty.quats.push([1.0, 0.0, 0.0, 0.0]);
        dirty.log_scales.push([-1.0, -1.0, -1.0]);
        dirty.logit_opacities.push(5.0);
        dirty.sh.extend_from_slice(&[1.0; 12]);
        f(&mut dirty, i);
    };
    add(&|d, i| d.means[i][0] = f32::NAN);
    add(&|d, i| d.quats[i] = [0.0; 4]);
    add(&|d, i| d.quats[i][2] = f32::NAN);
    add(&|d, i| d.log_scales[i][1] = f32::NEG_INFINITY);
    add(&|d, i| d.log_scales[i][1] = f32::INFINITY);
    add(&|d, i| d.logit_opacities[i] = f32::NAN);
    // Behind the camera and inside the near plane: culled by position.
    add(&|d, i| d.means[i] = [0.0, -5.0, 0.0]);
    add(&|d, i| d.means[i] = [0.01, -0.015, 0.015]);
    let with = render(&mut r, &ctx, &dirty, &cam);
    // The same splat without its defect is visible, so the comparison can fail.
    let mut healthy = g.clone();
    healthy.means.push(g.means[5]);
    healthy.quats.push([1.0, 0.0, 0.0, 0.0]);
    healthy.log_scales.push([-1.0, -1.0, -1.0]);
    healthy.logit_opacities.push(5.0);
    healthy.sh.extend_from_slice(&[1.0; 12]);
    assert_ne!(render(&mut r, &ctx, &healthy, &cam), clean);
    assert!(with.iter().all(|v| v.is_finite()));
    assert_eq!(with, clean, "invalid Gaussians changed the image");
}

#[test]
fn forward_is_deterministic() {
    let ctx = gpu();
    let mut r = Rasterizer::new(&ctx);
    let (g, cam) = random_scene(2000, 101, 67, 3, 12);
    let a = render(&mut r, &ctx, &g, &cam);
    let b = render(&mut r, &ctx, &g, &cam);
    assert_eq!(a, b);
}

#[test]
fn rasterizer_is_reused_across_growing_and_shrinking_scenes() {
    let ctx = gpu();
    let mut r = Rasterizer::new(&ctx);
    let fresh = |g: &HostGaussians, cam| render(&mut Rasterizer::new(&ctx), &ctx, g, cam);
    let (small, cam_s) = random_scene(100, 40, 30, 0, 13);
    let (big, cam_b) = random_scene(3000, 120, 90, 2, 14);
    let reused: Vec<Vec<f32>> = [(&small, &cam_s), (&big, &cam_b), (&small, &cam_s)]
        .iter()
        .map(|(g, c)| render(&mut r, &ctx, g, c))
        .collect();
    assert_eq!(reused[0], fresh(&small, &cam_s));
    assert_eq!(reused[1], fresh(&big, &cam_b));
    assert_eq!(reused[2], reused[0]);
}

#[test]
fn scene_of_120k_gaussians_renders_on_lavapipe() {
    let ctx = gpu();
    let mut r = Rasterizer::new(&ctx);
    let (g, cam) = random_scene(120_000, 96, 72, 0, 15);
    let buf = GaussianBuffers::upload(&ctx, &g);
    let out = r.forward(&buf, &cam, &RenderOptions::default()).unwrap();
    assert!(
        out.num_intersections > 100_000,
        "{} intersections",
        out.num_intersections
    );
    let img = out.read(&ctx).unwrap();
    assert!(img.alpha.iter().all(|a| (0.0..=1.0).contains(a)));
    assert!(
        img.alpha.iter().sum::<f32>() > 0.9 * img.alpha.len() as f32,
        "a dense scene covers the image"
    );
    let grads = GaussianGrads::new(&ctx, &buf);
    let u = random_upstream(96 * 72, 15);
    r.backward(&buf, &upload_upstream(&ctx, &u), &grads)
        .unwrap();
    let got = grads.read(&ctx).unwrap();
    assert!(got.means.iter().flatten().all(|v| v.is_finite()));
    assert!(got.means.iter().any(|m| m[0] != 0.0));
}

#[test]
fn densification_statistics_accumulate_per_view_until_reset() {
    let ctx = gpu();
    let mut r = Rasterizer::new(&ctx);
    let (g, cam) = random_scene(500, 64, 48, 0, 16);
    let buf = GaussianBuffers::upload(&ctx, &g);
    let grads = GaussianGrads::new(&ctx, &buf);
    let u = upload_upstream(&ctx, &random_upstream(64 * 48, 16));
    for _ in 0..2 {
        r.forward(&buf, &cam, &RenderOptions::default()).unwrap();
        r.backward(&buf, &u, &grads).unwrap();
    }
    let two = grads.read(&ctx).unwrap();
    let visible = two.densify_count.iter().filter(|c| **c == 2.0).count();
    assert!(visible > 50, "{visible} Gaussians seen twice");
    assert!(two.densify_count.iter().all(|c| *c == 0.0 || *c == 2.0));
    assert!(two
        .densify_grad_norm
        .iter()
        .zip(&two.densify_count)
        .any(|(n, c)| *c > 0.0 && *n > 0.0));
    grads.reset_densify(&ctx);
    r.forward(&buf, &cam, &RenderOptions::default()).unwrap();
    r.backward(&buf, &u, &grads).unwrap();
    let one = grads.read(&ctx).unwrap();
    for i in 0..g.len() {
        assert_eq!(one.densify_count[i] * 2.0, two.densify_count[i]);
        assert!(
            (one.densify_grad_norm[i] * 2.0 - two.densify_grad_norm[i]).abs()
                <= 1e-4 * two.densify_grad_norm[i] + 1e-9
        );
    }
}

#[test]
fn an_empty_scene_renders_transparent_and_has_no_gradients() {
    let ctx = gpu();
    let mut r = Rasterizer::new(&ctx);
    let (_, cam) = random_scene(0, 40, 24, 0, 17);
    let buf = GaussianBuffers::upload(&ctx, &HostGaussians::default());
    let out = r.forward(&buf, &cam, &RenderOptions::default()).unwrap();
    assert_eq!(out.num_intersections, 0);
    let img = out.read(&ctx).unwrap();
    assert!(img.alpha.iter().chain(&img.rgb).all(|v| *v == 0.0));
    let grads = GaussianGrads::new(&ctx, &buf);
    r.backward(
        &buf,
        &upload_upstream(&ctx, &random_upstream(40 * 24, 17)),
        &grads,
    )
    .unwrap();
    assert!(grads.read(&ctx).unwrap().means.is_empty());
}
