//! Per-step allocation (issue 16, item 6): the read-backs a training step makes go through
//! staging buffers kept between calls, so that steps between two densifications create no
//! GPU buffer that outlives them, and `ReadBack` returns the same bytes as the one-off
//! `read_buffer`; and the heap grows neither from step to step (the lavapipe leak of issue
//! 16, gone with the parameters in storage) nor with the threads the CPU step lands on. The
//! resident-memory trend over hundreds of steps is printed by `topogs bench --speed --steps N`.

#[path = "it/support/mod.rs"]
mod support;

use topogs::gpu::{read_buffer, GpuContext, GpuOptions, ReadBack};
use topogs::init::{self, InitParams};
use topogs::scene::synthetic;
use topogs::train::memory;
use topogs::train::{Device, TrainConfig, Trainer};

fn ctx() -> GpuContext {
    GpuContext::headless(GpuOptions::default()).expect("a GPU adapter (lavapipe in CI)")
}

#[test]
fn a_kept_staging_buffer_reads_what_a_one_off_read_reads_and_allocates_once() {
    global_pool_of_eight();
    // Its device's allocations, made while a training test measured the heap, were counted
    // in that test's growth (70 KiB a step once, against the 13 KiB the CPU backend reads
    // alone).
    let _one_at_a_time = TRAINING.lock().unwrap_or_else(|e| e.into_inner());
    let ctx = ctx();
    let a: Vec<f32> = (0..1000).map(|i| i as f32 * 0.5).collect();
    let b: Vec<f32> = (0..37).map(|i| -(i as f32)).collect();
    let ba = support::storage_buffer(&ctx, &a);
    let bb = support::storage_buffer(&ctx, &b);
    let mut rb = ReadBack::new("test read-back");
    // Odd sizes and an offset: the ranges are packed at 8-byte steps inside one staging buffer.
    let got = rb
        .read_many(&ctx, &[(&ba, 40, 4 * 13), (&bb, 0, 4 * 37), (&ba, 0, 4)])
        .unwrap();
    assert_eq!(got[0], read_buffer(&ctx, &ba, 40, 4 * 13).unwrap());
    assert_eq!(got[1], bytemuck::cast_slice::<f32, u8>(&b));
    assert_eq!(got[2], bytemuck::cast_slice::<f32, u8>(&a[..1]));
    let buffers = memory::sample(&ctx.device).gpu_buffers;
    for _ in 0..20 {
        rb.read(&ctx, &ba, 0, 4 * 1000).unwrap();
    }
    ctx.wait().unwrap();
    assert_eq!(
        memory::sample(&ctx.device).gpu_buffers,
        buffers,
        "reads through a kept staging buffer created buffers"
    );
}

/// This file's trainers run on a global pool of eight threads whatever the machine: more
/// threads than most machines' cores, so that a step called from outside the pool lands on
/// one thread or another, as the app's trainer thread's steps do. Called first in each test.
fn global_pool_of_eight() {
    // Err where another test built it first: the assert says it is the same pool.
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(8)
        .build_global();
    assert_eq!(rayon::current_num_threads(), 8, "the global pool");
}

/// The heap is the process's: this file's tests run one at a time, so that one's
/// allocations are not counted in another's growth.
static TRAINING: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// What `train_steps` measured.
struct Steps {
    /// Heap bytes in use (glibc) gained per step over each of two runs of steps, one after
    /// the other: a leak shows in both, a buffer that grows to a size it then keeps in one.
    growth: [Option<f64>; 2],
    /// Heap bytes in use after both runs less before them.
    gained: Option<f64>,
    start: memory::MemorySample,
    end: memory::MemorySample,
}

impl Steps {
    /// The smaller of the two runs' growth per step.
    fn least_growth(&self) -> Option<f64> {
        let [a, b] = self.growth;
        Some(a?.min(b?))
    }
}

/// Twice `steps` training steps past a warm-up, on the GPU backend on a device opened with
/// `opts` (`Some`) or on the CPU backend (`None`), on the rayon pool it is called in.
fn train_steps(opts: Option<GpuOptions>, steps: usize) -> Steps {
    let _one_at_a_time = TRAINING.lock().unwrap_or_else(|e| e.into_inner());
    let spec = support::small_spec("demo_room", 3, 96, 72);
    let ds = synthetic::generate(&spec).unwrap();
    let init = init::run(&ds, &InitParams::default(), &|_| {}).unwrap();
    // A long schedule: its first densification (5% in) is past the steps run here.
    let mut config = TrainConfig {
        iters: 6000,
        holdout: 0,
        device: if opts.is_some() {
            Device::Gpu
        } else {
            Device::Cpu
        },
        ..Default::default()
    };
    config.anchor.sh_degree = 1;
    let ctx = opts.map(|o| GpuContext::headless(o).expect("a GPU adapter (lavapipe in CI)"));
    let mut t = Trainer::new(ctx, &ds, &init, config).unwrap();
    // The first steps grow the rasterizer's buffers to this view's sizes (every view: the
    // views differ in how many tiles their splats touch).
    for _ in 0..6 {
        t.step().unwrap();
    }
    t.wait().unwrap();
    let start = t.memory();
    let heap_before = memory::breakdown().2;
    let mut growth = [None; 2];
    for g in &mut growth {
        let heap0 = memory::breakdown().2;
        for _ in 0..steps {
            let s = t.step().unwrap();
            assert!(s.densified.is_none() && s.plane_control.is_none());
        }
        t.wait().unwrap();
        *g = heap0
            .zip(memory::breakdown().2)
            .map(|(a, b)| (b as f64 - a as f64) / steps as f64);
    }
    let gained = heap_before
        .zip(memory::breakdown().2)
        .map(|(a, b)| b as f64 - a as f64);
    let end = t.memory();
    Steps {
        growth,
        gained,
        start,
        end,
    }
}

/// The heap stays flat over training steps. On lavapipe with the parameters in uniform
/// buffers it grew by about 2.4 MiB a step on the demo (issue 16), held for the device's
/// life; that path is measured and printed here, not asserted, since the growth is the
/// driver's.
#[test]
fn the_heap_does_not_grow_per_training_step() {
    global_pool_of_eight();
    let growth = train_steps(Some(GpuOptions::default()), 12).least_growth();
    let uniform = train_steps(
        Some(GpuOptions {
            allow_params_in_storage: false,
            ..Default::default()
        }),
        12,
    )
    .least_growth();
    let kib = |g: Option<f64>| g.map_or("unknown".to_string(), |g| format!("{:.1}", g / 1024.0));
    println!(
        "heap growth per step: {} KiB (default), {} KiB (parameters in uniforms)",
        kib(growth),
        kib(uniform)
    );
    if let Some(g) = growth {
        // A few KiB a step is allocator noise; the leak was hundreds.
        assert!(
            g < 32.0 * 1024.0,
            "the heap grew {:.1} KiB a step",
            g / 1024.0
        );
    }
}

#[test]
fn training_steps_between_densifications_leave_no_buffer_behind() {
    global_pool_of_eight();
    let Steps { start, end, .. } = train_steps(Some(GpuOptions::default()), 4);
    assert!(
        end.gpu_buffers <= start.gpu_buffers,
        "live GPU buffers grew from {} to {} over 8 steps",
        start.gpu_buffers,
        end.gpu_buffers
    );
    assert!(
        end.gpu_bind_groups <= start.gpu_bind_groups,
        "live bind groups grew from {} to {} over 8 steps",
        start.gpu_bind_groups,
        end.gpu_bind_groups
    );
}

/// The CPU backend keeps every buffer between steps: its heap stays flat too.
#[test]
fn the_cpu_backend_heap_does_not_grow_per_training_step() {
    global_pool_of_eight();
    let steps = train_steps(None, 24);
    println!(
        "CPU backend: heap growth per step {:?} B; resident {} -> {} MiB",
        steps.growth,
        memory::mib(steps.start.resident),
        memory::mib(steps.end.resident)
    );
    assert_eq!(
        steps.end.gpu_buffers, 0,
        "the CPU backend counts no device buffers"
    );
    if let Some(g) = steps.least_growth() {
        assert!(
            g < 16.0 * 1024.0,
            "the heap grew {:.1} KiB a step",
            g / 1024.0
        );
    }
}

/// The step runs on whichever thread of the pool takes it, so state kept per thread (L_geo's
/// buffers once were) is made again on each thread the step lands on: on a many-core machine
/// the heap grew by a copy per thread over the first hundred steps. Past the warm-up (six
/// steps, so on six of the eight threads at most), steps called from outside the pool of
/// eight gain what steps on a one-thread pool gain. (What is made per part of the work, such
/// as L_rgb's bands, is made in the first step.)
#[test]
fn the_cpu_backend_holds_no_copy_of_its_buffers_per_pool_thread() {
    global_pool_of_eight();
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let one = one_thread.install(|| train_steps(None, 48)).gained;
    let eight = train_steps(None, 48).gained;
    println!(
        "CPU backend: heap gained over 96 steps {one:?} B on one thread, {eight:?} B on eight"
    );
    if let (Some(one), Some(eight)) = (one, eight) {
        assert!(
            eight - one < 128.0 * 1024.0,
            "eight threads gained {:.1} KiB more than one",
            (eight - one) / 1024.0
        );
    }
}
