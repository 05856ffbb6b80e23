//! `bench --speed`'s lines on the CPU backend: its two rasterizer kernels side by side, and
//! each stage of a profiled run against a bound of the machine (the clock, a measured copy
//! bandwidth).

use std::time::Instant;

use super::bench_speed::Measured;
use crate::splat::RenderOptions;
use crate::train::{TrainConfig, Trainer};

/// The machine's limits the CPU stages are held against: the clock (/proc/cpuinfo's MHz of
/// the first core) and the memory bandwidth a parallel copy reaches (best of 3 over 256 MB).
struct Limits {
    hz: f64,
    bytes_per_s: f64,
}

/// Measured once a run: the copy allocates 512 MB.
fn limits() -> &'static Limits {
    static LIMITS: std::sync::OnceLock<Limits> = std::sync::OnceLock::new();
    LIMITS.get_or_init(measure_limits)
}

fn measure_limits() -> Limits {
    let mhz = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("cpu MHz"))
                .and_then(|l| l.split(':').nth(1))
                .and_then(|v| v.trim().parse::<f64>().ok())
        })
        .unwrap_or(3000.0);
    use rayon::prelude::*;
    let n = 1 << 26;
    let src = vec![1.0f32; n];
    let mut dst = vec![0.0f32; n];
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let c = Instant::now();
        dst.par_chunks_mut(1 << 16)
            .zip(src.par_chunks(1 << 16))
            .for_each(|(d, s)| d.copy_from_slice(s));
        best = best.min(c.elapsed().as_secs_f64());
    }
    std::hint::black_box(&dst);
    Limits {
        hz: mhz * 1e6,
        bytes_per_s: 2.0 * 4.0 * n as f64 / best,
    }
}

/// Core-cycles per pixel-Gaussian pair an eight-wide compositing loop needs (the bound the
/// render and backward stages are held to).
const CYCLES_PER_PAIR_BOUND: f64 = 10.0;
/// Core-cycles per pixel L_rgb needs at least: sixteen blurred rows of 11 taps a channel
/// (five moments and three gradient maps, each blurred across and down), 528 multiply-adds a
/// pixel, on eight lanes and two FMA units. Its maps stream through cache
/// (`train::image_loss_cpu`), so the multiply-adds, not the bytes, are its bound.
const LOSS_CYCLES_PER_PIXEL: f64 = 16.0 * 11.0 * 3.0 / 16.0;

/// How far each CPU stage of a profiled run is from a bound: cycles per pair against
/// `CYCLES_PER_PAIR_BOUND` for compositing and its backward, cycles per pixel against
/// `LOSS_CYCLES_PER_PIXEL` for the losses (L_geo's time included), bytes against the measured
/// memory bandwidth for Adam (parameters, gradients and both moments read,
/// parameters and moments written: 28 bytes a float stepped; of the SH, the bands active at
/// the last step, which Adam alone steps).
pub(super) fn bounds(label: &str, t: &Trainer, p: &Measured, pixels: u64) -> String {
    let lim = limits();
    let threads = rayon::current_num_threads() as f64;
    let steps = p.steps.max(1) as f64;
    let per_step = |s: f64| s / steps;
    let core_cycles = |s: f64| per_step(s) * lim.hz * threads;
    let pairs = p.pairs.unwrap_or(0).max(1) as f64;
    // The SH bands Adam steps grow over the run: their mean over the measured steps (the
    // last step's count, all 48 floats, put the update past the memory's speed).
    let end = t.iteration();
    let sh = (end.saturating_sub(p.steps)..end)
        .map(|it| {
            let degree = t.config().sh_degree_at(it).min(t.gaussians().sh_degree);
            3 * crate::splat::sh_coeffs(degree)
        })
        .sum::<usize>() as f64
        / steps;
    let floats = (14.0 + sh) * p.gaussians as f64;
    let adam_bytes = 28.0 * floats;
    let pct = |x: f64| 100.0 * x;
    format!(
        "  {label}: bounds at {:.2} GHz x {} threads, {:.1} GB/s measured copy bandwidth: \
         render {:.1} core-cycles/pair ({:.0}/pixel), {:.0}% of {CYCLES_PER_PAIR_BOUND} \
         cycles/pair; backward {:.1} cycles/pair ({:.0}/pixel), {:.0}%; losses {:.0} \
         cycles/pixel, {:.0}% of L_rgb's {LOSS_CYCLES_PER_PIXEL} cycles/pixel; update {:.1} GB/s for 28 B per parameter float = {:.0}% of bandwidth",
        lim.hz / 1e9,
        threads,
        lim.bytes_per_s / 1e9,
        core_cycles(p.parts.render) / pairs,
        core_cycles(p.parts.render) / pixels.max(1) as f64,
        pct(CYCLES_PER_PAIR_BOUND * pairs / core_cycles(p.parts.render).max(1.0)),
        core_cycles(p.parts.backward) / pairs,
        core_cycles(p.parts.backward) / pixels.max(1) as f64,
        pct(CYCLES_PER_PAIR_BOUND * pairs / core_cycles(p.parts.backward).max(1.0)),
        core_cycles(p.parts.losses) / pixels.max(1) as f64,
        pct(LOSS_CYCLES_PER_PIXEL * pixels as f64 / core_cycles(p.parts.losses).max(1.0)),
        adam_bytes / per_step(p.parts.update).max(1e-9) / 1e9,
        pct(adam_bytes / per_step(p.parts.update).max(1e-9) / lim.bytes_per_s),
    )
}

/// The CPU rasterizer's kernels (`splat::Kernel`: scalar, four lanes, eight) on the scene's starting Gaussians from
/// its first view: forward and backward (with an upstream gradient on every channel), best
/// of 7, the kernels alternated so that the machine's load falls on both alike.
pub(super) fn kernels(
    scene: &str,
    dataset: &crate::scene::Dataset,
    init: &crate::init::InitResult,
    lines: &mut Vec<String>,
) -> anyhow::Result<()> {
    use crate::splat::{CpuRasterizer, HostGrads, Kernel, IMAGE_CHANNELS};
    let g =
        crate::train::anchored_gaussians(dataset, init, &TrainConfig::default().anchor).gaussians;
    let cam = dataset.views[0].camera;
    let k = cam.intrinsics;
    let opts = RenderOptions::default();
    let upstream: Vec<f32> = (0..IMAGE_CHANNELS * (k.width * k.height) as usize)
        .map(|i| 1e-6 * ((i as f32 * 0.618).fract() - 0.5))
        .collect();
    let kinds = [
        Kernel::Scalar,
        Kernel::Lanes4,
        Kernel::Lanes8,
        Kernel::Lanes16,
    ];
    let mut rasters = kinds.map(|k| {
        let mut r = CpuRasterizer::with_kernel(k);
        r.set_camera_grad(false);
        r
    });
    let mut grads = HostGrads::default();
    let mut best = [[f64::INFINITY; 2]; 4];
    // The default kernel's phases, each its best of the 7.
    let mut phases = [f64::INFINITY; 6];
    let default = kinds.iter().position(|&k| k == Kernel::Lanes.resolve());
    let mut pairs = 0;
    for _ in 0..7 {
        for (i, (r, b)) in rasters.iter_mut().zip(&mut best).enumerate() {
            let c = Instant::now();
            r.forward(&g, &cam, &opts)?;
            b[0] = b[0].min(c.elapsed().as_secs_f64());
            let c = Instant::now();
            r.backward(&g, &upstream, &mut grads)?;
            b[1] = b[1].min(c.elapsed().as_secs_f64());
            pairs = r.last_pairs();
            if Some(i) == default {
                for (b, v) in phases.iter_mut().zip(phase_array(r.phase_times())) {
                    *b = b.min(v);
                }
            }
        }
    }
    let ms = |s: f64| 1e3 * s;
    let [scalar, four, eight, sixteen] = best;
    let eight_on = if crate::simd::has_avx2() {
        "AVX2"
    } else {
        "no AVX2 here: four lanes"
    };
    let sixteen_on = if crate::simd::has_avx512() {
        "AVX-512"
    } else {
        "no AVX-512 here: the eight or four lanes again"
    };
    lines.push(format!(
        "  {scene}: CPU raster kernels on {} Gaussians, {} pixel-Gaussian pairs (best of 7, \
         alternated): scalar forward {:.1} ms / backward {:.1} ms, lanes4 {:.1} / {:.1} ms \
         (x{:.2} / x{:.2}), lanes8 {:.1} / {:.1} ms (x{:.2} / x{:.2}; {eight_on}), lanes16 \
         {:.1} / {:.1} ms (x{:.2} / x{:.2}; {sixteen_on}); default {:?}; {} rayon threads",
        g.len(),
        pairs,
        ms(scalar[0]),
        ms(scalar[1]),
        ms(four[0]),
        ms(four[1]),
        scalar[0] / four[0],
        scalar[1] / four[1],
        ms(eight[0]),
        ms(eight[1]),
        scalar[0] / eight[0],
        scalar[1] / eight[1],
        ms(sixteen[0]),
        ms(sixteen[1]),
        scalar[0] / sixteen[0],
        scalar[1] / sixteen[1],
        Kernel::Lanes.resolve(),
        rayon::current_num_threads()
    ));
    let [p, b, t, bt, bs, bp] = phases.map(ms);
    let d = default.unwrap_or(kinds.len() - 1);
    let image = rasters[d].image().to_vec();
    let mut losses = LossInputs::new(dataset, init, &image)?;
    let mut up = vec![0.0; image.len()];
    let (mut rgb, mut geo) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..7 {
        let [r, g] = losses.run(&image, &mut up);
        (rgb, geo) = (rgb.min(r), geo.min(g));
    }
    let geo = if losses.geo.is_some() {
        format!(", L_geo alone {:.1} ms", ms(geo))
    } else {
        String::new()
    };
    lines.push(format!(
        "  {scene}: the default kernel's phases (best of 7 each): forward = projection {p:.1} + \
         depth sort and binning {b:.1} + tiles {t:.1} ms; backward = tiles {bt:.1} + sums per \
         Gaussian {bs:.1} + projection's chain rule {bp:.1} ms; L_rgb alone {:.1} ms{geo}",
        ms(rgb)
    ));
    lines.push(thread_scaling(
        scene,
        &mut rasters[d],
        &g,
        &cam,
        &opts,
        &upstream,
        &mut losses,
    )?);
    Ok(())
}

/// Whole training steps on a one-thread pool against the whole pool, in one run: a trainer
/// steps through the schedule, each step on one pool or the other in the order ABBA (so that
/// densification, every tenth step, falls on both), and each pool's steps are averaged, in
/// all and per stage. Whole `reconstruct` runs on one and on all threads drift with the
/// machine between runs (this one's it/s moves by half within minutes); steps interleaved
/// in one run share its moments. They pay what whole runs do not: each switch of pool finds
/// the step's data in the other core's cache, and the pool's sleeping threads to wake.
pub(super) fn step_scaling(
    label: &str,
    dataset: &crate::scene::Dataset,
    init: &crate::init::InitResult,
    config: &TrainConfig,
) -> anyhow::Result<String> {
    let Some((one, threads)) = one_thread_pool()? else {
        return Ok(format!("  {label}: one rayon thread: no thread scaling"));
    };
    let mut t = Trainer::new(None, dataset, init, config.clone())?;
    // Per pool: steps, seconds, and seconds per stage (render, losses, backward, update,
    // structure).
    let mut sums = [(0u32, 0.0f64, [0.0f64; 5]); 2];
    while !t.done() {
        let k = usize::from(matches!(t.iteration() % 4, 1 | 2));
        let c = Instant::now();
        let s = if k == 0 {
            one.install(|| t.step())?
        } else {
            t.step()?
        };
        let e = c.elapsed().as_secs_f64();
        let m = &s.timings;
        let sum = &mut sums[k];
        sum.0 += 1;
        sum.1 += e;
        for (a, v) in sum
            .2
            .iter_mut()
            .zip([m.render, m.losses, m.backward, m.update, m.structure])
        {
            *a += v;
        }
    }
    anyhow::ensure!(t.all_finite(), "training produced a non-finite parameter");
    let per = |k: usize| {
        let (n, secs, stages) = sums[k];
        let n = n.max(1) as f64;
        (1e3 * secs / n, stages.map(|v| 1e3 * v / n))
    };
    let ((a, sa), (b, sb)) = (per(0), per(1));
    let names = ["render", "losses", "backward", "update", "structure"];
    let stages: Vec<String> = names
        .iter()
        .zip(sa.iter().zip(&sb))
        .map(|(n, (x, y))| format!("{n} {x:.2} / {y:.2} x{:.2}", x / y.max(1e-12)))
        .collect();
    Ok(format!(
        "  {label}: whole training steps on one thread / {threads}, interleaved ABBA in one run \
         of {} + {} steps: {a:.2} / {b:.2} ms a step x{:.2} ({})",
        sums[0].0,
        sums[1].0,
        a / b.max(1e-12),
        stages.join(", ")
    ))
}

/// What L_rgb and L_geo alone read: the view's photo, and initialization's labels and planes
/// of the view (no L_geo where it has none).
struct LossInputs {
    target: Vec<f32>,
    w: usize,
    h: usize,
    cam: crate::scene::Camera,
    geo: Option<(Vec<i32>, Vec<crate::model::geometry::Plane>)>,
    /// Kept between runs, as the trainer keeps them (their buffers are made once).
    rgb_loss: crate::train::image_loss_cpu::CpuRgbLoss,
    geo_scratch: crate::train::geo::GeoScratch,
}

impl LossInputs {
    fn new(
        dataset: &crate::scene::Dataset,
        init: &crate::init::InitResult,
        image: &[f32],
    ) -> anyhow::Result<Self> {
        let view = &dataset.views[0];
        let k = view.camera.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        anyhow::ensure!(image.len() >= w * h, "the render is smaller than the view");
        let target = view
            .image
            .as_raw()
            .iter()
            .map(|&c| c as f32 / 255.0)
            .collect();
        let geo = init
            .views
            .iter()
            .find(|v| v.view == 0 && v.skipped.is_none())
            .map(|v| v.plane_labels())
            .filter(|labels| labels.len() == w * h)
            .map(|labels| {
                let planes = init
                    .planes
                    .iter()
                    .map(|p| {
                        crate::model::geometry::Plane::new(p.plane.normal.normalize(), p.plane.d)
                    })
                    .collect();
                (labels, planes)
            });
        Ok(LossInputs {
            target,
            w,
            h,
            cam: view.camera,
            geo,
            rgb_loss: crate::train::image_loss_cpu::CpuRgbLoss::new(),
            geo_scratch: Default::default(),
        })
    }

    /// Seconds of one L_rgb and one L_geo (0 without L_geo) on `image`.
    fn run(&mut self, image: &[f32], up: &mut [f32]) -> [f64; 2] {
        let ssim_weight = TrainConfig::default().ssim_weight;
        let c = Instant::now();
        self.rgb_loss
            .run(image, &self.target, self.w, self.h, ssim_weight, None, up);
        let rgb = c.elapsed().as_secs_f64();
        let Some((labels, planes)) = &self.geo else {
            return [rgb, 0.0];
        };
        let params = TrainConfig::default().geo_params();
        let mut plane_grads = vec![crate::train::topo::PlaneGrad::default(); planes.len()];
        let c = Instant::now();
        crate::train::geo::geo_loss(
            &mut self.geo_scratch,
            &self.cam,
            labels,
            planes,
            image,
            &params,
            1.0,
            up,
            &mut plane_grads,
        );
        [rgb, c.elapsed().as_secs_f64()]
    }
}

/// Each phase of a step's pixel work on one rayon thread against all of the pool's, best of
/// 7 each, alternated: which parts scale with the threads and which do not (both run inside
/// their pool, as `Trainer::step` does).
fn thread_scaling(
    scene: &str,
    r: &mut crate::splat::CpuRasterizer,
    g: &crate::splat::HostGaussians,
    cam: &crate::scene::Camera,
    opts: &RenderOptions,
    upstream: &[f32],
    losses: &mut LossInputs,
) -> anyhow::Result<String> {
    let Some((one, threads)) = one_thread_pool()? else {
        return Ok(format!("  {scene}: one rayon thread: no thread scaling"));
    };
    let mut grads = crate::splat::HostGrads::default();
    let mut up = vec![0.0; upstream.len()];
    let mut once = || -> anyhow::Result<[f64; 8]> {
        r.forward(g, cam, opts)?;
        r.backward(g, upstream, &mut grads)?;
        let [p, b, t, bt, bs, bp] = phase_array(r.phase_times());
        let [rgb, geo] = losses.run(r.image(), &mut up);
        Ok([p, b, t, bt, bs, bp, rgb, geo])
    };
    let mut best = [[f64::INFINITY; 8]; 2];
    for _ in 0..7 {
        let single = one.install(&mut once)?;
        let all = rayon::scope(|_| once())?;
        for (b, v) in best.iter_mut().zip([single, all]) {
            for (b, v) in b.iter_mut().zip(v) {
                *b = b.min(v);
            }
        }
    }
    let names = [
        "projection",
        "sort and binning",
        "tiles",
        "backward tiles",
        "sums",
        "chain rule",
        "L_rgb",
        "L_geo",
    ];
    let parts: Vec<String> = names
        .iter()
        .zip(best[0].iter().zip(&best[1]))
        .filter(|(_, (one, _))| **one > 0.0)
        .map(|(n, (one, all))| {
            format!(
                "{n} {:.2} / {:.2} ms x{:.2}",
                1e3 * one,
                1e3 * all,
                one / all
            )
        })
        .collect();
    let (one, all) = (best[0].iter().sum::<f64>(), best[1].iter().sum::<f64>());
    Ok(format!(
        "  {scene}: one thread / {threads} (best of 7 each, alternated): {}; together {:.1} / \
         {:.1} ms x{:.2}",
        parts.join(", "),
        1e3 * one,
        1e3 * all,
        one / all
    ))
}

/// A pool of one thread to time against the current pool, and the current pool's threads;
/// None where it has one thread only.
fn one_thread_pool() -> anyhow::Result<Option<(rayon::ThreadPool, usize)>> {
    let threads = rayon::current_num_threads();
    if threads < 2 {
        return Ok(None);
    }
    Ok(Some((
        rayon::ThreadPoolBuilder::new().num_threads(1).build()?,
        threads,
    )))
}

/// The phases in the order the bench prints them.
fn phase_array(p: crate::splat::PhaseTimes) -> [f64; 6] {
    [
        p.project,
        p.bin,
        p.tiles,
        p.back_tiles,
        p.back_sums,
        p.back_project,
    ]
}
