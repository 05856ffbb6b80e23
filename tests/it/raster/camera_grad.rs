//! The CPU rasterizer's gradient with respect to the camera's pose (what training's camera
//! optimizer follows) against central finite differences of the f64 reference forward at
//! cameras perturbed as `Camera::perturbed` perturbs them.

use crate::support::raster as raster_common;

use glam::DVec3;
use raster_common::reference::{ambiguous_pixels, render, Params};
use raster_common::*;
use topogs::splat::{CpuRasterizer, HostGaussians, HostGrads, RenderOptions};

/// `random_scene` without its splats next to the lens (every 37th): their f32 gradients are
/// ill-conditioned (see `random_scene`) and would swamp a sum over every splat.
fn scene(seed: u64, sh_degree: u32) -> (HostGaussians, topogs::scene::Camera) {
    let (g, cam) = random_scene(60, 48, 36, sh_degree, seed);
    let keep: Vec<usize> = (0..g.len()).filter(|i| i % 37 != 0).collect();
    let k = 3 * g.coeffs();
    let h = HostGaussians {
        means: keep.iter().map(|&i| g.means[i]).collect(),
        quats: keep.iter().map(|&i| g.quats[i]).collect(),
        log_scales: keep.iter().map(|&i| g.log_scales[i]).collect(),
        logit_opacities: keep.iter().map(|&i| g.logit_opacities[i]).collect(),
        sh: keep
            .iter()
            .flat_map(|&i| g.sh[i * k..(i + 1) * k].iter().copied())
            .collect(),
        sh_degree,
    };
    (h, cam)
}

fn check(seed: u64, sh_degree: u32) {
    let (g, cam) = scene(seed, sh_degree);
    let opts = RenderOptions {
        sh_degree,
        ..Default::default()
    };
    let mut upstream = random_upstream((48 * 36) as usize, seed + 7);
    // Where a splat's alpha sits at a cutoff the differences step across it.
    let p = Params::from_host(&g);
    let skip = ambiguous_pixels(&p, &cam, &opts, 1e-3);
    for (px, &s) in upstream.chunks_exact_mut(8).zip(&skip) {
        if s {
            px.fill(0.0);
        }
    }
    let up32: Vec<f32> = upstream.iter().map(|&x| x as f32).collect();
    let mut r = CpuRasterizer::new();
    r.forward(&g, &cam, &opts).unwrap();
    r.backward(&g, &up32, &mut HostGrads::default()).unwrap();
    let an = r.camera_grad();
    let h = 1e-6;
    let loss =
        |rot: DVec3, trans: DVec3| render(&p, &cam.perturbed(rot, trans), &opts).dot(&upstream);
    let mut fd_trans = DVec3::ZERO;
    let mut fd_rot = DVec3::ZERO;
    for k in 0..3 {
        let mut e = DVec3::ZERO;
        e[k] = h;
        fd_trans[k] = (loss(DVec3::ZERO, e) - loss(DVec3::ZERO, -e)) / (2.0 * h);
        fd_rot[k] = (loss(e, DVec3::ZERO) - loss(-e, DVec3::ZERO)) / (2.0 * h);
    }
    assert!(
        fd_trans.length() > 1e-2 && fd_rot.length() > 1e-2,
        "the scene gives the pose almost no gradient ({fd_trans}, {fd_rot}): it tests nothing"
    );
    for (what, a, f) in [("shift", an.trans, fd_trans), ("turn", an.rot, fd_rot)] {
        assert!(
            (a - f).length() <= 2e-3 * f.length(),
            "{what}: analytic {a}, finite differences {f}"
        );
    }
}

#[test]
fn camera_gradient_matches_finite_differences_with_sh_degree_0() {
    check(11, 0);
}

#[test]
fn camera_gradient_matches_finite_differences_with_sh_degree_3() {
    check(12, 3);
}
