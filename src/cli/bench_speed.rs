//! `topogs bench --speed`: how fast a training step is on this adapter. Per scene (the demo at
//! 320x240, `sensor_room` at 640x480; 1M Gaussians at 1280x720 on a GPU adapter only) it
//! trains `--steps` iterations of a schedule of that length twice, once with a wait between
//! the stages (ms per stage, GPU timestamps where the adapter has them) and once as
//! `reconstruct` trains (it/s), and prints Gaussians/s, the memory traffic a step implies and
//! the resident and GPU buffer memory at the start and end (the leak check); the CPU
//! backend's kernels and bounds are `bench_cpu`'s lines. With `--baseline BIN` it also times
//! `BIN reconstruct` against this binary's, interleaved, so that the machine's load falls on
//! both alike (`bench_baseline`).

use std::path::PathBuf;
use std::time::Instant;

use glam::DVec3;
use rand::{Rng, SeedableRng};

use crate::gpu::{GpuContext, GpuOptions};
use crate::init::{self, InitParams};
use crate::scene::synthetic::{self, SceneSpec};
use crate::scene::{Camera, Intrinsics};
use crate::splat::{GaussianBuffers, GaussianGrads, HostGaussians, Rasterizer, RenderOptions};
use crate::train::memory::{self, mib, MemorySample};
use crate::train::{Device, StepTimings, TrainConfig, Trainer};

#[derive(clap::Args, Debug, Clone)]
pub struct SpeedArgs {
    /// Measure training speed instead of quality (see `topogs bench --help`): it/s, ms per
    /// stage, Gaussians/s, implied memory traffic, memory at start and end.
    #[arg(long)]
    pub speed: bool,
    /// With --speed: iterations per measurement (a schedule of that length, as
    /// `reconstruct --iters N` runs it).
    #[arg(long, default_value_t = 100)]
    pub steps: u32,
    /// With --speed: an older `topogs` binary to time beside this one, by
    /// `reconstruct SCENE --iters STEPS --device cpu` in turns (`--reps` times each), with
    /// held-out PSNR, and this binary again on one rayon thread.
    #[arg(long)]
    pub baseline: Option<PathBuf>,
    /// With --speed --baseline: runs of each binary, alternated.
    #[arg(long, default_value_t = 2)]
    pub reps: u32,
}

/// Sums of a run's step timings and its clock.
pub(super) struct Measured {
    pub(super) steps: u32,
    seconds: f64,
    pub(super) parts: StepTimings,
    pub(super) gaussians: usize,
    intersections: u64,
    /// (pixel, Gaussian) pairs the last forward composited (CPU backend only).
    pub(super) pairs: Option<u64>,
    start: MemorySample,
    end: MemorySample,
    /// GPU timestamps of the last step's stages, where the adapter has them.
    gpu_stages: Option<String>,
    /// Resident MiB at eight points of the run ("step:MiB (anonymous, shared, malloc'd)").
    trend: Vec<String>,
}

fn train_for(t: &mut Trainer, steps: u32) -> anyhow::Result<Measured> {
    let start = t.memory();
    let mut parts = StepTimings::default();
    let clock = Instant::now();
    let mut done = 0;
    let mut trend = Vec::new();
    while !t.done() && done < steps {
        let s = t.step()?;
        parts.render += s.timings.render;
        parts.losses += s.timings.losses;
        parts.backward += s.timings.backward;
        parts.update += s.timings.update;
        parts.structure += s.timings.structure;
        done += 1;
        if done % (steps / 8).max(1) == 0 {
            let (anon, shmem, heap) = memory::breakdown();
            trend.push(format!(
                "{done}:{} (anon {} shmem {} malloc {})",
                mib(memory::process_memory().0),
                mib(anon),
                mib(shmem),
                mib(heap)
            ));
        }
    }
    t.wait()?;
    let seconds = clock.elapsed().as_secs_f64();
    anyhow::ensure!(t.all_finite(), "training produced a non-finite parameter");
    Ok(Measured {
        steps: done,
        seconds,
        parts,
        gaussians: t.gaussians().len(),
        intersections: t.last_intersections() as u64,
        start,
        pairs: t.last_pairs(),
        end: t.memory(),
        trend,
        gpu_stages: t.stage_times()?.map(|g| {
            format!(
                "projection {:.1} ms, sorts {:.1} ms, compositing {:.1} ms, backward {:.1} ms",
                g.projection, g.sort, g.forward, g.backward
            )
        }),
    })
}

/// Bytes a step moves, roughly: every parameter read by projection and both backward kernels,
/// gradients and Adam state written and read, 64-byte projected splats written once and read
/// once per tile key in compositing and its backward, the key/value pairs read and written by
/// each radix pass, and the image with its upstream gradient.
fn traffic_bytes(gaussians: usize, floats_per_gaussian: usize, keys: u64, pixels: u64) -> f64 {
    let n = gaussians as f64;
    let params = 4.0 * floats_per_gaussian as f64 * n;
    let per_gaussian = 3.0 * params + 2.0 * params + 64.0 * 3.0 * n;
    let sort_passes = 8.0 + 2.0 * 8.0;
    let per_key = 64.0 * 2.0 + 8.0 * 2.0 * sort_passes / 2.0;
    let per_pixel = 32.0 * 4.0;
    per_gaussian + per_key * keys as f64 + per_pixel * pixels as f64
}

fn row(label: &str, t: &Trainer, m: &Measured, timers: Option<&Measured>, pixels: u64) -> String {
    let it_s = m.steps as f64 / m.seconds.max(1e-9);
    let floats = 14 + 3 * t.gaussians().coeffs();
    let traffic = traffic_bytes(m.gaussians, floats, m.intersections, pixels) * it_s;
    let stages = timers.map_or("-".into(), |p| {
        let ms = |s: f64| 1e3 * s / p.steps.max(1) as f64;
        format!(
            "{:>6.1} {:>6.1} {:>6.1} {:>6.1} {:>6.1}",
            ms(p.parts.render),
            ms(p.parts.losses),
            ms(p.parts.backward),
            ms(p.parts.update),
            ms(p.parts.structure)
        )
    });
    let pairs = m
        .pairs
        .map_or("-".into(), |p| format!("{:.0}", p as f64 * it_s / 1e6));
    format!(
        "| {label:<26} | {:>6} | {:>6.2} | {:>8.0} | {pairs:>7} | {stages} | {:>5.2} | {:>6}->{:<6} | {:>5}->{:<5} |",
        m.gaussians,
        it_s,
        m.gaussians as f64 * it_s / 1e3,
        traffic / 1e9,
        mib(m.start.resident),
        mib(m.end.resident),
        format!("{:.0}", m.start.gpu_buffer_bytes as f64 / 1048576.0),
        format!("{:.0}", m.end.gpu_buffer_bytes as f64 / 1048576.0),
    )
}

const HEADER: &str = "| scene, backend             | Gauss. | it/s   | kGauss/s | Mpair/s | render losses backw. update struct. | GB/s  | RSS MiB        | GPU buf MiB  |";

fn measure_scene(
    name: &str,
    args: &SpeedArgs,
    only: Device,
    lines: &mut Vec<String>,
) -> anyhow::Result<()> {
    let spec = SceneSpec::resolve(name)?;
    let mut dataset = synthetic::generate(&spec)?;
    let init = init::run(&dataset, &InitParams::default(), &|_| {})?;
    init.apply_poses(&mut dataset);
    let px = dataset
        .views
        .first()
        .map_or(0, |v| (v.image.width() * v.image.height()) as u64);
    let ctx = GpuContext::headless(GpuOptions::default()).ok();
    let scene = format!(
        "{} {}x{}",
        spec.name,
        dataset.views[0].image.width(),
        dataset.views[0].image.height()
    );
    let mut cpu_it_s = None;
    for device in [Device::Cpu, Device::Gpu] {
        if only != Device::Auto && only != device {
            continue;
        }
        if device == Device::Gpu && ctx.is_none() {
            lines.push(format!(
                "  {scene}: no GPU adapter opened, GPU backend not measured"
            ));
            continue;
        }
        measure_backend(
            &scene,
            &dataset,
            &init,
            ctx.clone(),
            device,
            args,
            px,
            lines,
            &mut cpu_it_s,
        )?;
    }
    super::bench_cpu::kernels(&scene, &dataset, &init, lines)?;
    let ctx = if only == Device::Cpu { None } else { ctx };
    viewport_frame(&scene, &dataset, &init, ctx.as_ref(), lines)?;
    Ok(())
}

/// One backend's rows for a scene: it/s as `reconstruct` trains, ms per stage from a
/// profiled run, memory; on the GPU backend also the subgroup-less path and the ratio of the
/// CPU backend's it/s to it.
#[allow(clippy::too_many_arguments)]
fn measure_backend(
    scene: &str,
    dataset: &crate::scene::Dataset,
    init: &crate::init::InitResult,
    ctx: Option<GpuContext>,
    device: Device,
    args: &SpeedArgs,
    px: u64,
    lines: &mut Vec<String>,
    cpu_it_s: &mut Option<f64>,
) -> anyhow::Result<()> {
    let config = TrainConfig {
        iters: args.steps,
        device,
        ..Default::default()
    };
    let mut t = Trainer::new(ctx.clone(), dataset, init, config.clone())?;
    t.set_profiling(true);
    let profiled = train_for(&mut t, args.steps)?;
    let mut t = Trainer::new(ctx.clone(), dataset, init, config.clone())?;
    let plain = train_for(&mut t, args.steps)?;
    let label = format!("{scene} {}", t.backend_kind());
    lines.push(row(&label, &t, &plain, Some(&profiled), px));
    if device == Device::Cpu {
        lines.push(super::bench_cpu::bounds(&label, &t, &profiled, px));
        lines.push(super::bench_cpu::step_scaling(
            &label, dataset, init, &config,
        )?);
    }
    let it_s = plain.steps as f64 / plain.seconds.max(1e-9);
    match device {
        Device::Cpu => *cpu_it_s = Some(it_s),
        _ => {
            if let Some(c) = cpu_it_s {
                lines.push(format!(
                    "  {scene}: the CPU backend runs {:.1} times the GPU backend's it/s on {}",
                    *c / it_s.max(1e-9),
                    t.backend_description()
                ));
            }
        }
    }
    if t.context().is_some_and(|c| c.caps.subgroups) && device == Device::Gpu {
        // The backward's other path, one atomic per pixel instead of subgroup sums first:
        // which is faster depends on the adapter.
        let ctx = GpuContext::headless(GpuOptions {
            allow_subgroups: false,
            ..Default::default()
        })?;
        let mut t = Trainer::new(ctx, dataset, init, config.clone())?;
        let m = train_for(&mut t, args.steps)?;
        lines.push(row(&format!("{label} no subgr."), &t, &m, None, px));
    }
    lines.push(format!(
        "  {label}: resident MiB by step: {}; GPU buffers {} -> {}, bind groups {} -> {}",
        plain.trend.join(" "),
        plain.start.gpu_buffers,
        plain.end.gpu_buffers,
        plain.start.gpu_bind_groups,
        plain.end.gpu_bind_groups
    ));
    if let Some(g) = profiled.gpu_stages.as_ref() {
        lines.push(format!("  {label}: GPU timestamps per step: {g}"));
    }
    Ok(())
}

/// What a viewport frame costs (a forward pass only, best of 5) 1000 pixels wide (the first
/// view's intrinsics scaled) from the first view's pose, on the wgpu rasterizer and on the CPU one, with the scene's starting
/// Gaussians: whether the app's viewport would draw faster on the CPU rasterizer.
fn viewport_frame(
    scene: &str,
    dataset: &crate::scene::Dataset,
    init: &crate::init::InitResult,
    ctx: Option<&GpuContext>,
    lines: &mut Vec<String>,
) -> anyhow::Result<()> {
    let g =
        crate::train::anchored_gaussians(dataset, init, &TrainConfig::default().anchor).gaussians;
    let cam0 = dataset.views[0].camera;
    let k0 = cam0.intrinsics;
    let s = 1000.0 / k0.width as f64;
    let k = Intrinsics {
        width: 1000,
        height: (k0.height as f64 * s).round() as u32,
        fx: k0.fx * s,
        fy: k0.fy * s,
        cx: k0.cx * s,
        cy: k0.cy * s,
    };
    let cam = Camera::new(k, cam0.world_to_camera());
    let opts = RenderOptions::default();
    let best = |f: &mut dyn FnMut() -> anyhow::Result<()>| -> anyhow::Result<f64> {
        let mut best = f64::INFINITY;
        for _ in 0..5 {
            let c = Instant::now();
            f()?;
            best = best.min(c.elapsed().as_secs_f64());
        }
        Ok(1e3 * best)
    };
    let mut cpu = crate::splat::CpuRasterizer::new();
    let cpu_ms = best(&mut || {
        cpu.forward(&g, &cam, &opts)?;
        Ok(())
    })?;
    // What the app's viewport renders on the CPU: the colour channel only, at full size and
    // at the quarter scale it drops to while the view moves under load.
    let quarter = Camera::new(
        Intrinsics {
            width: k.width / 4,
            height: k.height / 4,
            fx: k.fx / 4.0,
            fy: k.fy / 4.0,
            cx: k.cx / 4.0,
            cy: k.cy / 4.0,
        },
        cam0.world_to_camera(),
    );
    let mut display_ms = [0.0; 2];
    for (ms, c) in display_ms.iter_mut().zip([&cam, &quarter]) {
        *ms = best(&mut || {
            cpu.forward_display(&g, c, &opts, crate::splat::DisplayChannel::Colour)?;
            Ok(())
        })?;
    }
    let gpu_ms = match ctx {
        Some(ctx) => {
            let buffers = GaussianBuffers::upload(ctx, &g);
            let mut r = Rasterizer::new(ctx);
            let ms = best(&mut || {
                r.forward(&buffers, &cam, &opts)?;
                ctx.wait()?;
                Ok(())
            })?;
            format!("{ms:.1} ms on wgpu ({})", ctx.adapter_info.name)
        }
        None => "no adapter for wgpu".into(),
    };
    lines.push(format!(
        "  {scene}: a viewport frame of {} Gaussians at {}x{} (forward only, best of 5): \
         {cpu_ms:.1} ms on the CPU rasterizer, {gpu_ms}; the viewport's display render (colour \
         only) {:.1} ms, at {}x{} {:.1} ms",
        g.len(),
        k.width,
        k.height,
        display_ms[0],
        quarter.intrinsics.width,
        quarter.intrinsics.height,
        display_ms[1],
    ));
    Ok(())
}

/// `benches/raster.rs`'s room-like cloud: `n` splats of SH degree 3 in a 4 x 3 x 3 m box in
/// front of the camera, sized to cover the image a few layers deep.
fn random_room(n: usize, width: u32, height: u32) -> (HostGaussians, Camera) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(n as u64);
    let k = Intrinsics::from_fov(width, height, 70.0);
    let cam = Camera::look_at(
        k,
        DVec3::new(0.0, -1.0, 0.0),
        DVec3::new(0.0, 3.0, 0.0),
        DVec3::Z,
    );
    let size = (0.06 * (1e4 / n as f64).powf(1.0 / 3.0)) as f32;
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
        g.log_scales.push(std::array::from_fn(|_| {
            size.ln() + rng.random_range(-0.5..0.5)
        }));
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

/// A forward and backward of `n` random Gaussians at 1280x720 (GPU adapters only).
fn million(n: usize, lines: &mut Vec<String>) -> anyhow::Result<()> {
    let ctx = GpuContext::headless(GpuOptions::default())?;
    if ctx.adapter_info.device_type == wgpu::DeviceType::Cpu {
        lines.push(format!(
            "  {n} Gaussians at 1280x720: skipped on a CPU adapter ({})",
            ctx.adapter_info.name
        ));
        return Ok(());
    }
    let (g, cam) = random_room(n, 1280, 720);
    let buffers = GaussianBuffers::upload(&ctx, &g);
    let grads = GaussianGrads::new(&ctx, &buffers);
    let upstream = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("bench upstream"),
        size: 4 * 8 * 1280 * 720,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut r = Rasterizer::new(&ctx);
    let opts = RenderOptions::default();
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let c = Instant::now();
        r.forward(&buffers, &cam, &opts)?;
        r.backward(&buffers, &upstream, &grads)?;
        ctx.wait()?;
        best = best.min(c.elapsed().as_secs_f64());
    }
    lines.push(format!(
        "  {n} Gaussians at 1280x720: forward+backward {:.1} ms (best of 5)",
        1e3 * best
    ));
    Ok(())
}

pub fn run(args: &SpeedArgs, scenes: &[String], only: Device) -> anyhow::Result<()> {
    let scenes: Vec<String> = if scenes.is_empty() {
        vec!["demo_room".into(), "sensor_room".into()]
    } else {
        scenes.to_vec()
    };
    let ctx = GpuContext::headless(GpuOptions::default());
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let mut lines = vec![
        match &ctx {
            Ok(ctx) => format!("adapter: {}", ctx.describe()),
            Err(e) => format!("adapter: none opened ({e}); the CPU backend only"),
        },
        format!(
            "CPU: {} ({} rayon threads)",
            cpu_name(),
            rayon::current_num_threads()
        ),
        format!(
            "{} steps per measurement; load average {}",
            args.steps,
            load.split_whitespace()
                .take(3)
                .collect::<Vec<_>>()
                .join(" ")
        ),
        "stage columns: ms per step with a wait between stages; it/s without".into(),
        HEADER.into(),
        "|---|---|---|---|---|---|---|---|---|".into(),
    ];
    let have_gpu = ctx.is_ok();
    drop(ctx);
    for s in &scenes {
        let from = lines.len();
        measure_scene(s, args, only, &mut lines)?;
        for l in &lines[from..] {
            eprintln!("{l}");
        }
    }
    if have_gpu && only != Device::Cpu {
        million(1_000_000, &mut lines)?;
    }
    if let Some(bin) = &args.baseline {
        super::bench_baseline::baseline(bin, &scenes, args, &mut lines)?;
    }
    for l in &lines {
        println!("{l}");
    }
    Ok(())
}

/// The processor's model name (Linux's /proc/cpuinfo), for naming the machine beside figures.
fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|v| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}
