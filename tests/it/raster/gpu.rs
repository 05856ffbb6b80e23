//! Both rasterizers, the wgpu one and the native CPU one (`CpuRasterizer`), against the f64
//! CPU reference on random scenes: thousands of Gaussians,
//! image sizes that are not multiples of the 16-pixel tile, splats straddling tile borders, the
//! image border and the near plane, SH degrees 1 and 3, the shortest-axis normals whose
//! gradient reaches the rotation, and both atomic paths. Tolerances as for gsplat's oracle:
//! forward 1e-4 absolute (expected depth 1e-4 relative where alpha > 0.5), gradients 1e-3
//! relative + 1e-6 absolute, the relative part against the norm of each Gaussian's gradient of
//! that parameter (a mean's gradient is a 3-vector; its smallest world component is f32 noise
//! of the whole). Pixels where a Gaussian sits within 2e-4 (relative) of a cutoff
//! are left out (forward) or carry no loss (backward): there f32 and f64 may take different
//! branches, which is a property of the cutoffs, not an error (the oracle README says the
//! same of gradients there).

use crate::support::raster as raster_common;

use raster_common::reference::{ambiguous_pixels, backward, render, Params};
use raster_common::*;
use topogs::gpu::{GpuContext, GpuOptions};
use topogs::splat::{
    CpuRasterizer, GaussianBuffers, GaussianGrads, HostGaussians, HostGrads, Kernel, Rasterizer,
    RenderImages, RenderOptions,
};

/// Which rasterizer a comparison runs.
enum Raster<'a> {
    /// The wgpu one, with its tile passes optionally time-sliced (`set_time_slice`).
    Gpu(&'a GpuContext, Option<std::time::Duration>),
    Cpu(Kernel),
}

impl Raster<'_> {
    /// Forward (images, intersections) and backward of `upstream` on this rasterizer.
    fn run(
        &self,
        g: &HostGaussians,
        cam: &topogs::scene::Camera,
        opts: &RenderOptions,
        upstream: &[f64],
    ) -> (RenderImages, u32, HostGrads) {
        match self {
            Raster::Gpu(ctx, slice) => {
                let mut r = Rasterizer::new(ctx);
                r.set_time_slice(*slice);
                let buf = GaussianBuffers::upload(ctx, g);
                let out = r.forward(&buf, cam, opts).unwrap();
                let img = out.read(ctx).unwrap();
                let grads = GaussianGrads::new(ctx, &buf);
                r.backward(&buf, &upload_upstream(ctx, upstream), &grads)
                    .unwrap();
                (img, out.num_intersections, grads.read(ctx).unwrap())
            }
            Raster::Cpu(kernel) => {
                let mut r = CpuRasterizer::with_kernel(*kernel);
                let out = r.forward(g, cam, opts).unwrap();
                let (img, n) = (out.images(), out.num_intersections);
                let u: Vec<f32> = upstream.iter().map(|&v| v as f32).collect();
                let mut grads = HostGrads::default();
                r.backward(g, &u, &mut grads).unwrap();
                (img, n, grads)
            }
        }
    }
}

fn compare(
    ctx: &GpuContext,
    g: &HostGaussians,
    cam: &topogs::scene::Camera,
    opts: &RenderOptions,
    seed: u64,
) {
    compare_on(&Raster::Gpu(ctx, None), g, cam, opts, seed)
}

fn compare_on(
    raster: &Raster,
    g: &HostGaussians,
    cam: &topogs::scene::Camera,
    opts: &RenderOptions,
    seed: u64,
) {
    let p = Params::from_host(g);
    let want = render(&p, cam, opts);
    let skip = ambiguous_pixels(&p, cam, opts, 2e-4);
    assert!(
        skip.iter().filter(|s| **s).count() * 50 < skip.len(),
        "too many ambiguous pixels"
    );
    let k = &cam.intrinsics;
    let mut u = random_upstream(k.pixel_count(), seed);
    for (px, s) in u.chunks_exact_mut(8).zip(&skip) {
        if *s {
            px.fill(0.0);
        }
    }
    let (img, intersections, got) = raster.run(g, cam, opts, &u);
    assert!(intersections > 0);
    // Keeps channel values of the unambiguous pixels (and, for depth, the opaque ones).
    let keep = |v: &[f64], c: usize, opaque_only: bool| -> Vec<f64> {
        v.chunks_exact(c)
            .zip(skip.iter().zip(&want.alpha))
            .filter(|(_, (s, a))| !**s && (!opaque_only || **a > 0.5))
            .flat_map(|(x, _)| x.iter().copied())
            .collect()
    };
    assert_close(
        "rgb",
        &keep(&f64s(&img.rgb), 3, false),
        &keep(&want.rgb, 3, false),
        0.0,
        1e-4,
    );
    assert_close(
        "normal",
        &keep(&f64s(&img.normal), 3, false),
        &keep(&want.normal, 3, false),
        0.0,
        1e-4,
    );
    assert_close(
        "alpha",
        &keep(&f64s(&img.alpha), 1, false),
        &keep(&want.alpha, 1, false),
        0.0,
        1e-4,
    );
    let want_depth = keep(&want.depth, 1, true);
    assert!(want_depth.len() > 50, "scene too sparse to test depth");
    assert_close(
        "expected depth",
        &keep(&f64s(&img.depth), 1, true),
        &want_depth,
        1e-4,
        0.0,
    );

    let want = backward(&p, cam, opts, &u);
    let (rel, abs) = (1e-3, 1e-6);
    let w3 = |v: &[glam::DVec3]| -> Vec<f64> { v.iter().flat_map(|x| x.to_array()).collect() };
    let want_quats: Vec<f64> = want.quats.iter().flat_map(|x| x.to_array()).collect();
    for (what, got, want, dim) in [
        ("grad means", f64s_flat(&got.means), w3(&want.means), 3),
        ("grad quats", f64s_flat(&got.quats), want_quats, 4),
        (
            "grad log scales",
            f64s_flat(&got.log_scales),
            w3(&want.log_scales),
            3,
        ),
        ("grad sh", f64s(&got.sh), want.sh.clone(), 3 * g.coeffs()),
        (
            "grad normals",
            f64s_flat(&got.normals),
            w3(&want.normals),
            3,
        ),
    ] {
        assert_close_vec(what, &got, &want, dim, rel, abs);
    }
    assert_close(
        "grad logit opacities",
        &f64s(&got.logit_opacities),
        &want.logit_opacities,
        rel,
        abs,
    );
}

#[test]
fn gpu_matches_reference_on_random_scenes_with_sh_degree_3() {
    let ctx = gpu();
    for (seed, w, h) in [(1, 161, 97), (2, 131, 83)] {
        let (g, cam) = random_scene(3000, w, h, 3, seed);
        compare(&ctx, &g, &cam, &RenderOptions::default(), seed);
    }
}

#[test]
fn gpu_matches_reference_with_a_lower_active_sh_degree() {
    let ctx = gpu();
    let (g, cam) = random_scene(2000, 77, 119, 3, 3);
    compare(
        &ctx,
        &g,
        &cam,
        &RenderOptions {
            sh_degree: 1,
            ..Default::default()
        },
        3,
    );
}

#[test]
fn plane_depth_matches_reference() {
    let ctx = gpu();
    let (g, cam) = random_scene(2500, 121, 89, 1, 6);
    compare(
        &ctx,
        &g,
        &cam,
        &RenderOptions {
            depth: topogs::splat::DepthMode::Plane,
            ..Default::default()
        },
        6,
    );
}

#[test]
fn time_sliced_tile_passes_match_reference() {
    let ctx = gpu();
    // A zero budget runs every row of tiles as its own chunk, the most cuts there can be;
    // 97 rows of pixels end in a part-filled row of tiles.
    let (g, cam) = random_scene(2000, 131, 97, 1, 5);
    compare_on(
        &Raster::Gpu(&ctx, Some(std::time::Duration::ZERO)),
        &g,
        &cam,
        &RenderOptions::default(),
        5,
    );
}

#[test]
fn cpu_matches_reference_on_random_scenes_with_sh_degree_3() {
    for (seed, w, h) in [(1, 161, 97), (2, 131, 83)] {
        let (g, cam) = random_scene(3000, w, h, 3, seed);
        for k in [
            Kernel::Lanes4,
            Kernel::Lanes8,
            Kernel::Lanes16,
            Kernel::Scalar,
        ] {
            compare_on(&Raster::Cpu(k), &g, &cam, &RenderOptions::default(), seed);
        }
    }
}

#[test]
fn cpu_matches_reference_with_a_lower_active_sh_degree_and_plane_depth() {
    let (g, cam) = random_scene(2000, 77, 119, 3, 3);
    let opts = RenderOptions {
        sh_degree: 1,
        ..Default::default()
    };
    compare_on(&Raster::Cpu(Kernel::Lanes), &g, &cam, &opts, 3);
    let (g, cam) = random_scene(2500, 121, 89, 1, 6);
    let opts = RenderOptions {
        depth: topogs::splat::DepthMode::Plane,
        ..Default::default()
    };
    for k in [Kernel::Lanes4, Kernel::Lanes8, Kernel::Lanes16] {
        compare_on(&Raster::Cpu(k), &g, &cam, &opts, 6);
    }
}

/// Which pixels lie within 2e-4 of a cutoff (where two f32 computations may branch apart),
/// and a random upstream gradient that is zero there.
fn upstream_off_cutoffs(
    g: &HostGaussians,
    cam: &topogs::scene::Camera,
    opts: &RenderOptions,
    seed: u64,
) -> (Vec<bool>, Vec<f64>) {
    let skip = ambiguous_pixels(&Params::from_host(g), cam, opts, 2e-4);
    let mut u = random_upstream(cam.intrinsics.pixel_count(), seed);
    for (px, s) in u.chunks_exact_mut(8).zip(&skip) {
        if *s {
            px.fill(0.0);
        }
    }
    (skip, u)
}

/// `got`'s rgb, alpha and normal within `abs` of `want`'s at the pixels `skip` leaves in
/// (`what` begins each label).
fn assert_surface_close(
    what: &str,
    got: &RenderImages,
    want: &RenderImages,
    skip: &[bool],
    abs: f64,
) {
    let keep = |v: &[f32], c: usize| kept(v, c, skip);
    let label = |name: &str| format!("{what}{name}");
    assert_close(
        &label("rgb"),
        &keep(&got.rgb, 3),
        &keep(&want.rgb, 3),
        0.0,
        abs,
    );
    assert_close(
        &label("alpha"),
        &keep(&got.alpha, 1),
        &keep(&want.alpha, 1),
        0.0,
        abs,
    );
    let (gn, wn) = (keep(&got.normal, 3), keep(&want.normal, 3));
    assert_close(&label("normal"), &gn, &wn, 0.0, abs);
}

/// The values of `v` (`c` a pixel) at the pixels `skip` leaves in, as f64.
fn kept(v: &[f32], c: usize, skip: &[bool]) -> Vec<f64> {
    v.chunks_exact(c)
        .zip(skip)
        .filter(|(_, s)| !**s)
        .flat_map(|(x, _)| x.iter().map(|&v| v as f64))
        .collect()
}

/// The CPU rasterizer's kernels, four lanes, eight, sixteen and scalar, give the same
/// images, gradients and dominant Gaussians to f32 noise (the lanes' exponential differs from
/// libm's by an ulp or two, sums are added in other orders), with plane depth and SH degree
/// 3, away from the cutoffs; four and eight lanes composite each pixel with the same
/// operations but for eight's fused multiply-adds (eight run compiled for AVX2 and FMA where
/// this CPU has them), so their images agree to a few roundings, and eight and sixteen
/// (AVX-512) to the bit.
#[test]
fn cpu_lanes_and_scalar_kernels_agree() {
    let (g, cam) = random_scene(3000, 133, 91, 3, 21);
    let opts = RenderOptions {
        depth: topogs::splat::DepthMode::Plane,
        ..Default::default()
    };
    let (skip, u) = upstream_off_cutoffs(&g, &cam, &opts, 21);
    let (si, sn, sg) = Raster::Cpu(Kernel::Scalar).run(&g, &cam, &opts, &u);
    let mut images = Vec::new();
    for kernel in [Kernel::Lanes4, Kernel::Lanes8, Kernel::Lanes16] {
        let (li, ln, lg) = Raster::Cpu(kernel).run(&g, &cam, &opts, &u);
        assert_eq!(ln, sn, "{kernel:?}: (tile, Gaussian) pairs");
        assert_surface_close(&format!("{kernel:?} "), &li, &si, &skip, 2e-5);
        let keep = |v: &[f32], c: usize| kept(v, c, &skip);
        let close = |what: &str, a: &[f64], b: &[f64], rel: f64, abs: f64| {
            assert_close(&format!("{kernel:?} {what}"), a, b, rel, abs)
        };
        close("depth", &keep(&li.depth, 1), &keep(&si.depth, 1), 2e-5, 0.0);
        close(
            "grad means",
            &f64s_flat(&lg.means),
            &f64s_flat(&sg.means),
            1e-3,
            1e-6,
        );
        close(
            "grad log scales",
            &f64s_flat(&lg.log_scales),
            &f64s_flat(&sg.log_scales),
            1e-3,
            1e-6,
        );
        close(
            "grad opacities",
            &f64s(&lg.logit_opacities),
            &f64s(&sg.logit_opacities),
            1e-3,
            1e-6,
        );
        close("grad sh", &f64s(&lg.sh), &f64s(&sg.sh), 1e-3, 1e-6);
        let mut lanes = CpuRasterizer::with_kernel(kernel);
        let mut scalar = CpuRasterizer::with_kernel(Kernel::Scalar);
        lanes.forward(&g, &cam, &opts).unwrap();
        scalar.forward(&g, &cam, &opts).unwrap();
        let (a, b) = (lanes.dominant(), scalar.dominant());
        let same = a.iter().zip(&b).filter(|(x, y)| x == y).count();
        assert!(
            same as f64 >= 0.999 * a.len() as f64,
            "{kernel:?}: dominant Gaussians agree at {same} of {} pixels",
            a.len()
        );
        assert!(a.iter().any(|&id| id != u32::MAX), "something is dominant");
        images.push(lanes.image().to_vec());
    }
    // Eight lanes fuse their multiply-adds (four, on a build that does not assume FMA, do
    // not): the two images agree to the rounding of one operation, far tighter than either
    // does with the scalar kernel's libm exponential.
    assert_close(
        &format!(
            "four against eight lanes (AVX2 and FMA on this CPU: {})",
            topogs::simd::has_avx2()
        ),
        &kept(&images[0], 8, &skip),
        &kept(&images[1], 8, &skip),
        2e-6,
        1e-7,
    );
    // Sixteen lanes run each pixel's arithmetic as eight do (only the gradients' sums
    // across a row's lanes are in another order): the same image, bit for bit.
    let differ = images[1]
        .iter()
        .zip(&images[2])
        .filter(|(a, b)| a.to_bits() != b.to_bits())
        .count();
    assert_eq!(
        differ,
        0,
        "floats that differ between eight and sixteen lanes (AVX-512 on this CPU: {})",
        topogs::simd::has_avx512()
    );
}

/// Both rasterizers on the same scene give the same images and gradients, to f32 noise, away
/// from the cutoffs where two f32 computations may branch apart (as against the reference).
#[test]
fn cpu_and_gpu_rasterizers_agree() {
    let ctx = gpu();
    let (g, cam) = random_scene(3000, 150, 100, 2, 9);
    let opts = RenderOptions::default();
    let (skip, u) = upstream_off_cutoffs(&g, &cam, &opts, 9);
    let (gi, gn, gg) = Raster::Gpu(&ctx, None).run(&g, &cam, &opts, &u);
    let (ci, cn, cg) = Raster::Cpu(Kernel::Lanes).run(&g, &cam, &opts, &u);
    assert_eq!(gn, cn, "(tile, Gaussian) pairs");
    assert_surface_close("", &ci, &gi, &skip, 1e-4);
    assert_close_vec(
        "grad means",
        &f64s_flat(&cg.means),
        &f64s_flat(&gg.means),
        3,
        1e-3,
        1e-6,
    );
    assert_close_vec("grad sh", &f64s(&cg.sh), &f64s(&gg.sh), 27, 1e-3, 1e-6);
    assert_eq!(
        cg.densify_count, gg.densify_count,
        "views that saw each Gaussian"
    );
}

#[test]
fn fallback_paths_without_float_atomics_or_subgroups_match_reference() {
    let ctx = gpu_with(GpuOptions {
        allow_float_atomics: false,
        allow_subgroups: false,
        allow_timestamps: false,
        allow_params_in_storage: true,
    });
    assert!(!ctx.caps.float_atomics && !ctx.caps.subgroups);
    let (g, cam) = random_scene(2000, 99, 73, 1, 4);
    compare(&ctx, &g, &cam, &RenderOptions::default(), 4);
}

/// The parameters read from uniforms, as on a GPU: on a CPU adapter they are read from
/// storage by default, so without this case CI (lavapipe) would never run the GPU's path.
#[test]
fn parameters_in_uniforms_match_reference() {
    let ctx = gpu_with(GpuOptions {
        allow_params_in_storage: false,
        ..Default::default()
    });
    assert!(!ctx.caps.params_in_storage);
    if ctx.adapter_info.device_type == wgpu::DeviceType::Cpu {
        assert!(
            gpu().caps.params_in_storage,
            "a CPU adapter reads the parameters from storage by default"
        );
    }
    let (g, cam) = random_scene(2000, 99, 73, 1, 6);
    compare(&ctx, &g, &cam, &RenderOptions::default(), 4);
}

#[test]
fn plane_depth_follows_a_slanted_surface_that_centre_depth_misses() {
    // Flat splats tiling the plane z = 2 + 0.6 x seen by a camera at the origin looking down +z:
    // the true depth at a pixel is 2 / (1 - 0.6 r.x). Centre depth composites the nearer
    // splats' centres; plane depth intersects each splat's plane and lands on the surface.
    use glam::{DMat4, DVec3};
    use topogs::scene::{Camera, Intrinsics};
    use topogs::splat::DepthMode;
    let k = Intrinsics {
        width: 128,
        height: 96,
        fx: 100.0,
        fy: 100.0,
        cx: 64.0,
        cy: 48.0,
    };
    let cam = Camera::new(k, DMat4::IDENTITY);
    // Rotation about y taking the splat's flat axis (local z) to the normal (-0.6, 0, 1)/|.|.
    let phi = -(0.6f64).atan();
    let quat = [(phi / 2.0).cos() as f32, 0.0, (phi / 2.0).sin() as f32, 0.0];
    let mut g = HostGaussians {
        means: Vec::new(),
        quats: Vec::new(),
        log_scales: Vec::new(),
        logit_opacities: Vec::new(),
        sh: Vec::new(),
        sh_degree: 0,
    };
    let step = 0.03;
    for i in -60..=60 {
        for j in -45..=45 {
            let (x, y) = (i as f64 * step, j as f64 * step);
            g.means.push([x as f32, y as f32, (2.0 + 0.6 * x) as f32]);
            g.quats.push(quat);
            g.log_scales.push([
                (0.8 * step).ln() as f32,
                (0.8 * step).ln() as f32,
                (1e-4f32).ln(),
            ]);
            g.logit_opacities.push(3.0);
            g.sh.extend_from_slice(&[0.0, 0.0, 0.0]);
        }
    }
    let ctx = gpu();
    let buf = GaussianBuffers::upload(&ctx, &g);
    let mut r = Rasterizer::new(&ctx);
    let mut error = |depth: DepthMode| {
        let opts = RenderOptions {
            sh_degree: 0,
            depth,
            ..Default::default()
        };
        let img = r.forward(&buf, &cam, &opts).unwrap().read(&ctx).unwrap();
        let (mut sum, mut n) = (0.0, 0);
        for p in 0..k.pixel_count() {
            if img.alpha[p] < 0.9 {
                continue;
            }
            let (u, v) = ((p % 128) as f64 + 0.5, (p / 128) as f64 + 0.5);
            let ray = DVec3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
            sum += (img.depth[p] as f64 - 2.0 / (1.0 - 0.6 * ray.x)).abs();
            n += 1;
        }
        assert!(n > 5000, "only {n} covered pixels");
        sum / n as f64
    };
    let (centre, plane) = (error(DepthMode::Centre), error(DepthMode::Plane));
    println!("slanted plane, mean depth error: centre {centre:.5} m, plane {plane:.5} m");
    assert!(
        plane < 0.25 * centre && plane < 2e-3,
        "mean depth error: centre {centre:.5} m, plane {plane:.5} m"
    );
}

/// The viewport's display render composites each channel exactly as the full forward does
/// (same rules, same order), and a backward after it is refused rather than reading stale
/// per-pixel state.
#[test]
fn cpu_display_render_matches_the_full_forward_channel_by_channel() {
    use topogs::splat::{DepthMode, DisplayChannel};
    let (g, cam) = random_scene(2500, 121, 89, 3, 11);
    let opts = RenderOptions {
        depth: DepthMode::Plane,
        ..Default::default()
    };
    let mut r = CpuRasterizer::new();
    let full = r.forward(&g, &cam, &opts).unwrap().image.to_vec();
    for (channel, first) in [
        (DisplayChannel::Colour, 0),
        (DisplayChannel::Depth, 3),
        (DisplayChannel::Normal, 4),
    ] {
        let shown = r
            .forward_display(&g, &cam, &opts, channel)
            .unwrap()
            .to_vec();
        assert_eq!(shown.len(), 121 * 89);
        let mut covered = 0;
        for (i, px) in shown.iter().enumerate() {
            let f = &full[8 * i..8 * i + 8];
            assert_eq!(px[3].to_bits(), f[7].to_bits(), "alpha of pixel {i}");
            let want: [f32; 3] = if channel == DisplayChannel::Depth {
                [f[3]; 3]
            } else {
                [f[first], f[first + 1], f[first + 2]]
            };
            for c in 0..3 {
                assert!(
                    (px[c] - want[c]).abs() <= 1e-5 * want[c].abs().max(1.0),
                    "{channel:?} pixel {i} component {c}: {} against {}",
                    px[c],
                    want[c]
                );
            }
            covered += (f[7] > 0.5) as usize;
        }
        assert!(
            covered > 1000,
            "the scene covers the image ({covered} pixels)"
        );
    }
    let upstream = vec![0.0f32; 8 * 121 * 89];
    assert!(r
        .backward(&g, &upstream, &mut HostGrads::default())
        .is_err());
}
