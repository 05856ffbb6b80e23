//! Both rasterizers (wgpu and the native CPU one) against gsplat's float64 reference renders and autograd gradients
//! (tests/data/gsplat, see the README in the shared oracle folder). Tolerances: forward RGB,
//! normal and alpha 1e-4 absolute, expected depth 1e-4 relative where alpha > 0.5; gradients
//! 1e-3 relative + 1e-6 absolute. Normals are free inputs in gsplat's reference, so these tests
//! run the rasterizer in `NormalMode::Feature`.

use crate::support::raster as raster_common;

use raster_common::*;
use topogs::splat::{
    CpuRasterizer, GaussianBuffers, GaussianGrads, HostGrads, Kernel, NormalMode, Rasterizer,
    RenderImages, RenderOptions, SH_C0,
};

fn opts() -> RenderOptions {
    RenderOptions {
        sh_degree: 0,
        normals: NormalMode::Feature,
        ..Default::default()
    }
}

/// The oracle scene's images and gradients on the GPU (`cpu` None) or the CPU rasterizer
/// with that kernel.
fn run(o: &Oracle, cpu: Option<Kernel>) -> (RenderImages, HostGrads) {
    if let Some(kernel) = cpu {
        let mut r = CpuRasterizer::with_kernel(kernel);
        r.set_feature_normals(&o.feature_normals());
        let g = o.gaussians();
        let img = r.forward(&g, &o.camera(), &opts()).unwrap().images();
        let u: Vec<f32> = o.upstream().iter().map(|&v| v as f32).collect();
        let mut grads = HostGrads::default();
        r.backward(&g, &u, &mut grads).unwrap();
        return (img, grads);
    }
    let ctx = gpu();
    let mut r = Rasterizer::new(&ctx);
    let mut g = GaussianBuffers::upload(&ctx, &o.gaussians());
    g.set_feature_normals(&ctx, &o.feature_normals());
    let grads = GaussianGrads::new(&ctx, &g);
    let img = r
        .forward(&g, &o.camera(), &opts())
        .unwrap()
        .read(&ctx)
        .unwrap();
    r.backward(&g, &upload_upstream(&ctx, &o.upstream()), &grads)
        .unwrap();
    (img, grads.read(&ctx).unwrap())
}

fn check_forward(name: &str, cpu: Option<Kernel>) {
    let o = oracle(name);
    let (img, _) = run(&o, cpu);
    assert_close(&format!("{name} rgb"), &f64s(&img.rgb), &o.rgb(), 0.0, 1e-4);
    assert_close(
        &format!("{name} normal"),
        &f64s(&img.normal),
        &o.normal(),
        0.0,
        1e-4,
    );
    assert_close(
        &format!("{name} alpha"),
        &f64s(&img.alpha),
        &o.alpha(),
        0.0,
        1e-4,
    );
    let alpha = o.alpha();
    let mask = |v: &[f64]| -> Vec<f64> {
        v.iter()
            .zip(&alpha)
            .filter(|(_, a)| **a > 0.5)
            .map(|(d, _)| *d)
            .collect()
    };
    let want = mask(&o.depth());
    assert!(
        want.len() > 100,
        "{name}: too few opaque pixels to test depth"
    );
    assert_close(
        &format!("{name} expected depth"),
        &mask(&f64s(&img.depth)),
        &want,
        1e-4,
        0.0,
    );
}

fn check_backward(name: &str, cpu: Option<Kernel>) {
    let o = oracle(name);
    let (_, got) = run(&o, cpu);
    let (rel, abs) = (1e-3, 1e-6);
    let flat3 = |v: &[[f64; 3]]| -> Vec<f64> { v.iter().flatten().copied().collect() };
    assert_close(
        &format!("{name} grad means"),
        &f64s_flat(&got.means),
        &flat3(&o.grad_means),
        rel,
        abs,
    );
    assert_close(
        &format!("{name} grad quats"),
        &got.quats
            .iter()
            .flatten()
            .map(|&x| x as f64)
            .collect::<Vec<_>>(),
        &o.grad_quats.iter().flatten().copied().collect::<Vec<_>>(),
        rel,
        abs,
    );
    assert_close(
        &format!("{name} grad log scales"),
        &f64s_flat(&got.log_scales),
        &flat3(&o.grad_log_scales),
        rel,
        abs,
    );
    assert_close(
        &format!("{name} grad logit opacities"),
        &f64s(&got.logit_opacities),
        &o.grad_logit_opacities,
        rel,
        abs,
    );
    // colour = 0.5 + C0 * dc, so dL/dcolour = dL/d(dc) / C0.
    let colors: Vec<f64> = got.sh.iter().map(|&v| v as f64 / SH_C0 as f64).collect();
    assert_close(
        &format!("{name} grad colors"),
        &colors,
        &flat3(&o.grad_colors),
        rel,
        abs,
    );
    assert_close(
        &format!("{name} grad normals"),
        &f64s_flat(&got.normals),
        &flat3(&o.grad_normals),
        rel,
        abs,
    );
}

#[test]
fn forward_matches_gsplat_on_random_splats() {
    check_forward("random_100.json", None);
}

#[test]
fn forward_matches_gsplat_on_opaque_splats() {
    check_forward("opaque_100.json", None);
}

#[test]
fn gradients_match_gsplat_on_random_splats() {
    check_backward("random_100.json", None);
}

#[test]
fn gradients_match_gsplat_on_opaque_splats() {
    check_backward("opaque_100.json", None);
}

/// Every CPU kernel: four, eight and sixteen lanes (one of which the trainer runs; sixteen
/// is eight again on a CPU without AVX-512) and the scalar reference.
#[test]
fn cpu_forward_matches_gsplat_on_random_and_opaque_splats() {
    for k in [
        Kernel::Lanes4,
        Kernel::Lanes8,
        Kernel::Lanes16,
        Kernel::Scalar,
    ] {
        check_forward("random_100.json", Some(k));
        check_forward("opaque_100.json", Some(k));
    }
}

#[test]
fn cpu_gradients_match_gsplat_on_random_and_opaque_splats() {
    for k in [
        Kernel::Lanes4,
        Kernel::Lanes8,
        Kernel::Lanes16,
        Kernel::Scalar,
    ] {
        check_backward("random_100.json", Some(k));
        check_backward("opaque_100.json", Some(k));
    }
}
