//! Rasterizer benchmark (`cargo bench --bench raster`): forward ms, backward ms and Gaussians/s
//! at (10k, 320x240), (100k, 640x480) and, on a real GPU only, (1M, 1280x720); each the median
//! of repeated runs after warm-up, wall clock including the wait for the GPU. With GPU
//! timestamps the share of projection, sorting (depth sort, tile emission and tile sort),
//! forward compositing and backward is printed too. Numbers are printed, never asserted.
//! `TOPOGS_BENCH_FALLBACK=1` measures the compare-exchange, no-subgroup paths instead,
//! `TOPOGS_BENCH_NO_SUBGROUPS=1` native float atomics without subgroup reductions.

use std::time::Instant;

use glam::DVec3;
use rand::{Rng, SeedableRng};
use topogs::gpu::{GpuContext, GpuOptions};
use topogs::scene::{Camera, Intrinsics};
use topogs::splat::{
    GaussianBuffers, GaussianGrads, HostGaussians, Rasterizer, RenderOptions, IMAGE_CHANNELS,
};
use wgpu::util::DeviceExt;

/// A room-like cloud: splats in a 4 x 3 x 3 m box in front of the camera, sized so that the
/// image is covered a few layers deep whatever the count, SH degree 3.
fn scene(n: usize, width: u32, height: u32) -> (HostGaussians, Camera) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(n as u64);
    let k = Intrinsics::from_fov(width, height, 70.0);
    let cam = Camera::look_at(
        k,
        DVec3::new(0.0, -1.0, 0.0),
        DVec3::new(0.0, 3.0, 0.0),
        DVec3::Z,
    );
    let size = 0.06 * (1e4 / n as f64).powf(1.0 / 3.0);
    let mut g = HostGaussians {
        sh_degree: 3,
        ..Default::default()
    };
    for _ in 0..n {
        g.means.push([
            rng.random_range(-2.0..2.0),
            rng.random_range(1.5..4.5),
            rng.random_range(-1.5..1.5),
        ]);
        g.quats
            .push(std::array::from_fn(|_| rng.random_range(-1.0..1.0)));
        let base = (size as f32).ln();
        g.log_scales
            .push(std::array::from_fn(|_| base + rng.random_range(-0.5..0.5)));
        g.logit_opacities.push(rng.random_range(-1.0..3.0));
        g.sh.extend((0..48).map(|c| {
            if c < 3 {
                rng.random_range(-1.0..1.0)
            } else {
                rng.random_range(-0.1..0.1)
            }
        }));
    }
    (g, cam)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn main() {
    // TOPOGS_BENCH_FALLBACK=1 measures the paths for adapters without float atomics and
    // subgroups.
    let fallback = std::env::var_os("TOPOGS_BENCH_FALLBACK").is_some();
    let no_subgroups = std::env::var_os("TOPOGS_BENCH_NO_SUBGROUPS").is_some();
    let opts = GpuOptions {
        allow_float_atomics: !fallback,
        allow_subgroups: !fallback && !no_subgroups,
        allow_timestamps: true,
        allow_params_in_storage: true,
    };
    let ctx = match GpuContext::headless(opts) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("raster bench: {e}");
            std::process::exit(1);
        }
    };
    let on_cpu = ctx.adapter_info.device_type == wgpu::DeviceType::Cpu;
    println!("adapter: {}", ctx.describe());
    let mut cases = vec![
        (10_000usize, 320u32, 240u32, 7usize),
        (100_000, 640, 480, 5),
    ];
    if !on_cpu {
        cases.push((1_000_000, 1280, 720, 9));
    } else {
        println!("(1M Gaussians at 1280x720 runs on a GPU only; this adapter is a CPU)");
    }
    let mut raster = Rasterizer::new(&ctx);
    raster.set_profiling(true);
    for (n, w, h, reps) in cases {
        let (g, cam) = scene(n, w, h);
        let buf = GaussianBuffers::upload(&ctx, &g);
        let grads = GaussianGrads::new(&ctx, &buf);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let up: Vec<f32> = (0..(w * h) as usize * IMAGE_CHANNELS)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let upstream = ctx
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("upstream"),
                contents: bytemuck::cast_slice(&up),
                usage: wgpu::BufferUsages::STORAGE,
            });
        let opts = RenderOptions::default();
        let (mut fwd, mut bwd, mut stages) = (Vec::new(), Vec::new(), Vec::new());
        let mut isect = 0;
        for rep in 0..reps + 2 {
            let t0 = Instant::now();
            isect = raster.forward(&buf, &cam, &opts).unwrap().num_intersections;
            ctx.wait().unwrap();
            let t1 = Instant::now();
            raster.backward(&buf, &upstream, &grads).unwrap();
            ctx.wait().unwrap();
            let t2 = Instant::now();
            // The first two runs warm caches and grow buffers.
            if rep >= 2 {
                fwd.push((t1 - t0).as_secs_f64() * 1e3);
                bwd.push((t2 - t1).as_secs_f64() * 1e3);
                if let Some(s) = raster.stage_times().unwrap() {
                    stages.push(s);
                }
            }
        }
        let (f, b) = (median(&mut fwd), median(&mut bwd));
        println!(
            "{n:>8} Gaussians {w:>4}x{h:<4} {isect:>9} intersections: forward {f:9.2} ms, backward {b:9.2} ms, {:.3e} Gaussians/s (forward + backward), median of {reps}",
            n as f64 / ((f + b) * 1e-3)
        );
        if !stages.is_empty() {
            let col = |get: fn(&topogs::splat::StageTimes) -> f64| {
                median(&mut stages.iter().map(get).collect::<Vec<_>>())
            };
            let (p, s, r, bk) = (
                col(|s| s.projection),
                col(|s| s.sort),
                col(|s| s.forward),
                col(|s| s.backward),
            );
            let total = p + s + r + bk;
            println!(
                "         GPU time {total:.2} ms: projection {:.1}%, sort {:.1}%, forward {:.1}%, backward {:.1}% ({p:.2} / {s:.2} / {r:.2} / {bk:.2} ms)",
                100.0 * p / total,
                100.0 * s / total,
                100.0 * r / total,
                100.0 * bk / total
            );
        }
    }
}
