//! The f64 CPU reference (tests/raster_common/reference.rs) is itself an oracle only if it is
//! right: it must reproduce gsplat's float64 renders and gradients (1e-6 and 1e-4 relative: both
//! sides are f64, but the file rounds inputs to 9 digits) and agree with central finite differences of its own forward pass.

use crate::support::raster as raster_common;

use glam::{DVec3, DVec4};
use raster_common::reference::{backward, render, Params, RefGrads};
use raster_common::*;
use topogs::scene::Camera;
use topogs::splat::{NormalMode, RenderOptions, SH_C0};

fn oracle_params(o: &Oracle) -> Params {
    Params {
        means: o.means.iter().map(|v| DVec3::from_array(*v)).collect(),
        quats: o.quats_wxyz.iter().map(|v| DVec4::from_array(*v)).collect(),
        log_scales: o.log_scales.iter().map(|v| DVec3::from_array(*v)).collect(),
        logit_opacities: o.logit_opacities.clone(),
        sh: o
            .colors
            .iter()
            .flatten()
            .map(|c| (c - 0.5) / SH_C0 as f64)
            .collect(),
        sh_degree: 0,
        feature_normals: o
            .normals_world
            .iter()
            .map(|v| DVec3::from_array(*v))
            .collect(),
    }
}

const FEATURE: RenderOptions = RenderOptions {
    sh_degree: 0,
    normals: NormalMode::Feature,
    depth: topogs::splat::DepthMode::Centre,
    near: 0.01,
    far: 1e10,
};

#[test]
fn reference_reproduces_gsplat_renders_and_gradients() {
    for name in ["random_100.json", "opaque_100.json"] {
        let o = oracle(name);
        let p = oracle_params(&o);
        let cam = o.camera();
        let img = render(&p, &cam, &FEATURE);
        assert_close(&format!("{name} rgb"), &img.rgb, &o.rgb(), 1e-6, 1e-7);
        assert_close(
            &format!("{name} normal"),
            &img.normal,
            &o.normal(),
            1e-6,
            1e-7,
        );
        assert_close(&format!("{name} alpha"), &img.alpha, &o.alpha(), 1e-6, 1e-7);
        assert_close(&format!("{name} depth"), &img.depth, &o.depth(), 1e-6, 1e-7);
        let g = backward(&p, &cam, &FEATURE, &o.upstream());
        let flat3 = |v: &[DVec3]| -> Vec<f64> { v.iter().flat_map(|x| x.to_array()).collect() };
        let o3 = |v: &[[f64; 3]]| -> Vec<f64> { v.iter().flatten().copied().collect() };
        assert_close(
            &format!("{name} means"),
            &flat3(&g.means),
            &o3(&o.grad_means),
            1e-4,
            1e-7,
        );
        let q: Vec<f64> = g.quats.iter().flat_map(|x| x.to_array()).collect();
        assert_close(
            &format!("{name} quats"),
            &q,
            &o.grad_quats.iter().flatten().copied().collect::<Vec<_>>(),
            1e-4,
            1e-7,
        );
        assert_close(
            &format!("{name} log scales"),
            &flat3(&g.log_scales),
            &o3(&o.grad_log_scales),
            1e-4,
            1e-7,
        );
        assert_close(
            &format!("{name} opacities"),
            &g.logit_opacities,
            &o.grad_logit_opacities,
            1e-4,
            1e-7,
        );
        let colors: Vec<f64> = g.sh.iter().map(|v| v / SH_C0 as f64).collect();
        assert_close(
            &format!("{name} colors"),
            &colors,
            &o3(&o.grad_colors),
            1e-4,
            1e-7,
        );
        assert_close(
            &format!("{name} normals"),
            &flat3(&g.normals),
            &o3(&o.grad_normals),
            1e-4,
            1e-7,
        );
    }
}

/// Every scalar parameter as (name, getter/setter index) for finite differences.
fn perturb(p: &Params, which: usize, i: usize, c: usize, h: f64) -> Params {
    let mut q = p.clone();
    match which {
        0 => q.means[i][c] += h,
        1 => q.quats[i][c] += h,
        2 => q.log_scales[i][c] += h,
        3 => q.logit_opacities[i] += h,
        _ => q.sh[i * 3 * ((p.sh_degree + 1) * (p.sh_degree + 1)) as usize + c] += h,
    }
    q
}

fn analytic(g: &RefGrads, p: &Params, which: usize, i: usize, c: usize) -> f64 {
    match which {
        0 => g.means[i][c],
        1 => g.quats[i][c],
        2 => g.log_scales[i][c],
        3 => g.logit_opacities[i],
        _ => g.sh[i * 3 * ((p.sh_degree + 1) * (p.sh_degree + 1)) as usize + c],
    }
}

/// Central differences (h = 1e-6) of L = sum(upstream * image) against the analytic gradient
/// for every parameter of every visible Gaussian. Tolerance 1e-4 relative + 1e-6 absolute: f64
/// differences of a smooth function are good to ~1e-8, the rest is room for a pixel crossing a
/// cutoff inside the step.
fn check_fd(p: &Params, cam: &Camera, opts: &RenderOptions, upstream: &[f64]) {
    let g = backward(p, cam, opts, upstream);
    let h = 1e-6;
    let coeffs = 3 * ((p.sh_degree + 1) * (p.sh_degree + 1)) as usize;
    let mut checked = 0;
    let mut bad = Vec::new();
    for i in 0..p.len() {
        for (which, dims) in [(0, 3), (1, 4), (2, 3), (3, 1), (4, coeffs)] {
            for c in 0..dims {
                let lp = render(&perturb(p, which, i, c, h), cam, opts).dot(upstream);
                let lm = render(&perturb(p, which, i, c, -h), cam, opts).dot(upstream);
                let fd = (lp - lm) / (2.0 * h);
                let an = analytic(&g, p, which, i, c);
                checked += (an.abs() > 1e-4) as usize;
                if (fd - an).abs() > 1e-6 + 1e-4 * fd.abs() {
                    bad.push(format!(
                        "gaussian {i} param {which}[{c}]: analytic {an}, differences {fd}"
                    ));
                }
            }
        }
    }
    assert!(
        checked > 30,
        "only {checked} gradients are non-zero: the scene tests too little"
    );
    assert!(
        bad.is_empty(),
        "{} of {checked} gradients disagree:\n{}",
        bad.len(),
        bad.join("\n")
    );
}

fn small_scene(seed: u64, sh_degree: u32) -> (Params, Camera, Vec<f64>) {
    let (g, cam) = random_scene(12, 37, 29, sh_degree, seed);
    let p = Params::from_host(&g);
    let u = random_upstream(37 * 29, seed + 100);
    (p, cam, u)
}

#[test]
fn reference_gradients_match_finite_differences_with_sh_degree_3() {
    let (p, cam, u) = small_scene(3, 3);
    check_fd(&p, &cam, &RenderOptions::default(), &u);
}

#[test]
fn reference_gradients_match_finite_differences_with_sh_degree_1() {
    let (p, cam, u) = small_scene(4, 1);
    check_fd(
        &p,
        &cam,
        &RenderOptions {
            sh_degree: 1,
            ..Default::default()
        },
        &u,
    );
}

#[test]
fn normal_gradient_reaches_the_rotation_as_finite_differences_say() {
    // Only the normal image carries loss: every quaternion gradient is the normal's term.
    let (p, cam, mut u) = small_scene(5, 0);
    for px in u.chunks_exact_mut(8) {
        px[0..4].fill(0.0);
        px[7] = 0.0;
    }
    let g = backward(&p, &cam, &RenderOptions::default(), &u);
    assert!(
        g.quats.iter().any(|q| q.length() > 1e-3),
        "the normal term must reach the quaternions"
    );
    check_fd(
        &p,
        &cam,
        &RenderOptions {
            sh_degree: 0,
            ..Default::default()
        },
        &u,
    );
}
