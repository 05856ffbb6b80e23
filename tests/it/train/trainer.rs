//! The trainer end to end on a small demo room (4 views at 96x72, tens of iterations, on the
//! backend `auto` picks: the CPU one on lavapipe): it lowers the photometric loss, keeps every parameter finite, reports
//! snapshots, resumes from a checkpoint, and survives degenerate inputs.

use crate::support;

use topogs::gpu::{GpuContext, GpuOptions};
use topogs::init::{self, InitParams, InitResult};
use topogs::model::geometry::Plane;
use topogs::scene::synthetic;
use topogs::scene::Dataset;
use topogs::train::image_loss::rgb_loss;
use topogs::train::topo::topo_term;
use topogs::train::{Device, LossDevice, TrainConfig, Trainer};

fn scene(views: usize) -> (Dataset, InitResult) {
    let spec = support::small_spec("demo_room", views, 96, 72);
    let ds = synthetic::generate(&spec).expect("demo room");
    let init = init::run(&ds, &InitParams::default(), &|_| {}).expect("init");
    (ds, init)
}

fn config(iters: u32) -> TrainConfig {
    let mut c = TrainConfig {
        iters,
        holdout: 0,
        ..Default::default()
    };
    c.anchor.sh_degree = 1;
    c
}

fn ctx() -> GpuContext {
    GpuContext::headless(GpuOptions::default()).expect("a GPU adapter (lavapipe in CI)")
}

fn rgb_of(t: &mut Trainer, ds: &Dataset, v: usize) -> f32 {
    let img = t.render(v).unwrap();
    let target: Vec<f32> = ds.views[v]
        .image
        .as_raw()
        .iter()
        .map(|&c| c as f32 / 255.0)
        .collect();
    rgb_loss(&img.rgb, &target, 96, 72, 0.2, None).loss
}

#[test]
fn training_lowers_the_photometric_loss_and_keeps_parameters_finite() {
    let (ds, init) = scene(4);
    let mut t = Trainer::new(ctx(), &ds, &init, config(40)).unwrap();
    assert!(!t.gaussians().is_empty());
    let before: f32 = (0..4).map(|v| rgb_of(&mut t, &ds, v)).sum();
    let mut stages = Vec::new();
    while !t.done() {
        let s = t.step().unwrap();
        assert!(
            s.losses.total.is_finite(),
            "step {}: {:?}",
            s.iteration,
            s.losses
        );
        stages.push(s.stage);
    }
    let after: f32 = (0..4).map(|v| rgb_of(&mut t, &ds, v)).sum();
    println!("L_rgb summed over the views: {before} -> {after}");
    // A real decrease, not a rounding-level one: 40 steps must remove a tenth of the loss.
    assert!(
        after < 0.9 * before,
        "L_rgb summed over the views: {before} -> {after}"
    );
    assert!(t.all_finite());
    // Stage 2 starts at two thirds of the run.
    assert_eq!(stages.iter().position(|&s| s == 2), Some(27));
}

#[test]
fn snapshot_reports_planes_adjacencies_and_a_copy_of_the_gaussians() {
    let (ds, init) = scene(4);
    let mut t = Trainer::new(ctx(), &ds, &init, config(6)).unwrap();
    t.step().unwrap();
    let s = t.snapshot();
    assert_eq!(s.iteration, 1);
    assert_eq!(s.gaussians.len(), s.plane_ids.len());
    assert_eq!(s.planes.len(), init.planes.len());
    assert!(
        !s.adjacencies.is_empty(),
        "the demo room has adjacent walls"
    );
    // Each adjacency's statistics are the mean over its views' observations of Eq. 4-5's
    // terms, recomputed here from the initialization's B_ij and the trainer's planes.
    let planes: Vec<Plane> = t.planes().iter().map(|p| p.plane).collect();
    for a in &s.adjacencies {
        assert!(a.mu >= 0.0 && a.w > 0.0 && a.w <= 1.0);
        let terms: Vec<_> = init
            .views
            .iter()
            .flat_map(|v| v.observations.iter().map(move |o| (v.view, o)))
            .filter(|(_, o)| o.adjacency == a.id)
            .filter_map(|(v, o)| {
                let [i, j] = o.planes;
                topo_term(&ds.views[v].camera, planes[i], planes[j], &o.boundary, 50.0)
            })
            .collect();
        assert_eq!(terms.len(), a.observations, "adjacency {}", a.id);
        let k = terms.len() as f64;
        let mean = |f: &dyn Fn(&topogs::train::topo::TopoTerm) -> f64| {
            terms.iter().map(f).sum::<f64>() / k
        };
        let (mu, sigma2, w) = (mean(&|t| t.mu), mean(&|t| t.sigma2), mean(&|t| t.w));
        assert!(
            (a.mu - mu).abs() < 1e-9,
            "adjacency {}: mu {} vs {mu}",
            a.id,
            a.mu
        );
        assert!((a.sigma2 - sigma2).abs() < 1e-9, "adjacency {}", a.id);
        assert!(
            (a.w - w).abs() < 1e-12,
            "adjacency {}: w {} vs {w}",
            a.id,
            a.w
        );
    }
}

#[test]
fn a_checkpoint_resumes_the_same_state() {
    let (ds, init) = scene(4);
    let mut t = Trainer::new(ctx(), &ds, &init, config(10)).unwrap();
    for _ in 0..4 {
        t.step().unwrap();
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ck.bin");
    t.save(&path).unwrap();
    let info = topogs::train::checkpoint_info(&std::fs::read(&path).unwrap(), &path).unwrap();
    assert_eq!(
        (info.iteration, info.iters, info.gaussians, info.planes),
        (4, 10, t.gaussians().len(), init.planes.len())
    );
    let mut r = Trainer::load(ctx(), &ds, &init, &path).unwrap();
    assert_eq!(r.iteration(), 4);
    assert_eq!(r.gaussians(), t.gaussians());
    assert_eq!(r.planes(), t.planes());
    let (a, b) = (t.step().unwrap(), r.step().unwrap());
    assert_eq!(a.view, b.view);
    assert!((a.losses.rgb - b.losses.rgb).abs() < 1e-4);
}

#[test]
fn a_truncated_checkpoint_is_a_clear_error() {
    let (ds, init) = scene(1);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ck.bin");
    std::fs::write(&path, b"TOPOGSCK\x05").unwrap();
    let e = Trainer::load(ctx(), &ds, &init, &path)
        .err()
        .expect("an error");
    assert!(e.to_string().contains("ck.bin"), "{e}");
    // A header length past the end of the file (here, the largest u64) is truncation too.
    let mut huge = b"TOPOGSCK".to_vec();
    huge.extend_from_slice(&u64::MAX.to_le_bytes());
    let e = topogs::train::checkpoint_info(&huge, &path).unwrap_err();
    assert!(e.to_string().contains("truncated header"), "{e}");
}

#[test]
fn one_view_and_a_view_without_planes_train_without_crashing() {
    let (ds, init) = scene(1);
    let mut t = Trainer::new(ctx(), &ds, &init, config(5)).unwrap();
    while !t.done() {
        t.step().unwrap();
    }
    assert!(t.all_finite());
    let (ds, mut init) = scene(2);
    for r in &mut init.views[1].regions {
        r.plane = None;
    }
    init.views[1].observations.clear();
    let mut t = Trainer::new(ctx(), &ds, &init, config(6)).unwrap();
    while !t.done() {
        t.step().unwrap();
    }
    assert!(t.all_finite());
}

/// One training run's every per-step loss and its end state, as bits.
#[derive(Debug, PartialEq)]
struct RunBits {
    views: Vec<usize>,
    losses: Vec<[u32; 9]>,
    gaussians: Vec<Vec<u32>>,
    planes: Vec<[u64; 4]>,
}

fn run_bits(ds: &Dataset, init: &InitResult, cfg: TrainConfig) -> RunBits {
    let mut t = Trainer::new(ctx(), ds, init, cfg).unwrap();
    let (mut views, mut losses) = (Vec::new(), Vec::new());
    while !t.done() {
        let s = t.step().unwrap();
        views.push(s.view);
        let l = s.losses;
        losses.push(
            [
                l.rgb,
                l.l1,
                l.ssim,
                l.scale,
                l.geo,
                l.geo_depth_m,
                l.geo_normal,
                l.topo,
                l.total,
            ]
            .map(f32::to_bits),
        );
    }
    let g = t.gaussians();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let gaussians = vec![
        bits(bytemuck::cast_slice(&g.means)),
        bits(bytemuck::cast_slice(&g.quats)),
        bits(bytemuck::cast_slice(&g.log_scales)),
        bits(&g.logit_opacities),
        bits(&g.sh),
    ];
    let planes = t
        .planes()
        .iter()
        .map(|p| {
            let n = p.plane.normal;
            [n.x, n.y, n.z, p.plane.d].map(f64::to_bits)
        })
        .collect();
    RunBits {
        views,
        losses,
        gaussians,
        planes,
    }
}

fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool")
        .install(f)
}

/// The CPU backend sums every parallel reduction over a fixed partition in a fixed order, so a
/// seed gives the same run bit for bit on one thread, on two, and with other work taking the
/// cores: 40 steps, through two densifications, with L_topo, L_geo and pose refinement (the
/// camera gradient) on.
#[test]
fn the_same_seed_gives_the_same_run_bit_for_bit_on_the_cpu_backend() {
    let (ds, init) = scene(3);
    let cfg = || TrainConfig {
        device: Device::Cpu,
        pose_refine: true,
        pose_refine_from: 0.2,
        ..config(40)
    };
    let one = on_threads(1, || run_bits(&ds, &init, cfg()));
    let two = on_threads(2, || run_bits(&ds, &init, cfg()));
    assert!(!one.gaussians[0].is_empty() && !one.planes.is_empty());
    assert_eq!(one, two, "one thread against two");
    // Busy threads beside it change which pool thread takes which tile and when.
    let stop = std::sync::atomic::AtomicBool::new(false);
    let loaded = std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| {
                let mut x = 1.0f64;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    x = (x * 1.000001).sin() + 1.0;
                }
                x
            });
        }
        let r = on_threads(4, || run_bits(&ds, &init, cfg()));
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        r
    });
    assert_eq!(one, loaded, "four threads on a loaded machine");
}

/// The GPU backend's float atomics add in no fixed order: the same seed agrees up to rounding.
#[test]
fn the_same_seed_gives_the_same_run_up_to_rounding_on_the_gpu_backend() {
    let (ds, init) = scene(3);
    let cfg = || TrainConfig {
        device: Device::Gpu,
        ..config(12)
    };
    let (a, b) = (run_bits(&ds, &init, cfg()), run_bits(&ds, &init, cfg()));
    assert_eq!(a.views, b.views, "the view order follows the seed");
    assert_eq!(a.gaussians[0].len(), b.gaussians[0].len());
    let close = |x: &[u32], y: &[u32]| {
        x.iter().zip(y).all(|(&x, &y)| {
            let (x, y) = (f32::from_bits(x), f32::from_bits(y));
            (x - y).abs() <= 1e-4 * (1.0 + x.abs())
        })
    };
    for (ga, gb) in a.gaussians.iter().zip(&b.gaussians) {
        assert!(close(ga, gb));
    }
    for (pa, pb) in a.planes.iter().zip(&b.planes) {
        let d = (f64::from_bits(pa[3]) - f64::from_bits(pb[3])).abs();
        assert!(d < 1e-6, "plane offset {d}");
    }
}

#[test]
fn with_ground_truth_planes_the_mu_floor_is_the_mu_itself() {
    // Exact planes and exact boundary pixels: the planes are their ground truth, so the mean
    // mu on ground-truth edges equals the floor the metrics report for ground-truth planes,
    // and it is small (pixel quantisation only) but not zero.
    let spec = support::small_spec("demo_room", 4, 96, 72);
    let ds = synthetic::generate(&spec).expect("demo room");
    let init = topogs::assemble::testing::exact_init(&ds, &InitParams::default(), |_| true)
        .expect("exact init");
    let mut t = Trainer::new(ctx(), &ds, &init, config(5)).unwrap();
    let e = topogs::train::metrics::evaluate(&mut t, &ds).unwrap();
    assert!(e.gt_edge_adjacencies > 0, "{e:?}");
    let (mu, floor) = (
        e.topo_mu_gt_edges_px.unwrap(),
        e.topo_mu_gt_planes_px.unwrap(),
    );
    assert!((mu - floor).abs() < 1e-6, "{mu} vs {floor}");
    assert!(floor > 0.05 && floor < 1.0, "{floor}");
    assert!(e.plane_angle_error_deg.unwrap() < 1e-6, "{e:?}");
    // Planes moved off their truth raise mu; the floor stays where it was.
    let mut moved = init.clone();
    for p in &mut moved.planes {
        p.plane.d += 0.05;
    }
    let mut t = Trainer::new(ctx(), &ds, &moved, config(5)).unwrap();
    let m = topogs::train::metrics::evaluate(&mut t, &ds).unwrap();
    let (mu_m, floor_m) = (
        m.topo_mu_gt_edges_px.unwrap(),
        m.topo_mu_gt_planes_px.unwrap(),
    );
    assert!(mu_m > floor + 0.2, "moved planes: mu {mu_m}, floor {floor}");
    assert!((floor_m - floor).abs() < 1e-6, "{floor_m} vs {floor}");
}

#[test]
fn training_on_plane_depth_keeps_parameters_finite_and_resumes_with_it() {
    let (ds, init) = scene(3);
    let mut c = config(12);
    c.plane_depth = true;
    let mut t = Trainer::new(ctx(), &ds, &init, c).unwrap();
    while !t.done() {
        let s = t.step().unwrap();
        assert!(s.losses.total.is_finite(), "{:?}", s.losses);
    }
    assert!(t.all_finite());
    // The setting travels in the checkpoint.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ck.bin");
    t.save(&path).unwrap();
    let r = Trainer::load(ctx(), &ds, &init, &path).unwrap();
    assert!(r.config().plane_depth);
}

#[test]
fn l_geo_on_the_gpu_trains_as_l_geo_on_the_cpu() {
    let (ds, init) = scene(3);
    let run = |device: LossDevice| {
        let mut c = config(6);
        c.geo_device = device;
        c.device = Device::Gpu;
        // Planes learn from the first step, so their gradients from L_geo are used.
        c.planes_in_stage1 = true;
        let mut t = Trainer::new(ctx(), &ds, &init, c).unwrap();
        assert_eq!(t.geo_on_gpu(), device == LossDevice::Gpu);
        let mut losses = Vec::new();
        while !t.done() {
            losses.push(t.step().unwrap().losses);
        }
        assert!(t.all_finite());
        (losses, t.planes().to_vec())
    };
    let (gpu, planes_gpu) = run(LossDevice::Gpu);
    let (cpu, planes_cpu) = run(LossDevice::Cpu);
    for (i, (g, c)) in gpu.iter().zip(&cpu).enumerate() {
        assert!(c.geo > 0.0, "step {i} has an L_geo");
        for (name, a, b) in [
            ("rgb", g.rgb, c.rgb),
            ("geo", g.geo, c.geo),
            ("geo depth", g.geo_depth_m, c.geo_depth_m),
            ("geo normal", g.geo_normal, c.geo_normal),
        ] {
            assert!(
                (a - b).abs() <= 1e-2 * b.abs() + 1e-6,
                "step {i}: {name} GPU {a} CPU {b}"
            );
        }
    }
    let moved = |p: &[topogs::train::PlaneState]| {
        p.iter()
            .zip(init.planes.iter())
            .map(|(a, b)| (a.plane.d - b.plane.d).abs())
            .sum::<f64>()
    };
    let (mg, mc) = (moved(&planes_gpu), moved(&planes_cpu));
    assert!(mc > 0.0, "the planes learn");
    assert!(
        (mg - mc).abs() <= 0.1 * mc,
        "plane offsets moved {mg} (GPU) and {mc} (CPU) in all"
    );
}

/// The two backends run the same step: the same losses at every step and the planes moved
/// alike, to the f32 noise that two rasterizers summing in different orders give.
#[test]
fn the_cpu_backend_trains_as_the_gpu_backend() {
    let (ds, init) = scene(3);
    let run = |device: Device| {
        let mut c = config(8);
        c.device = device;
        c.planes_in_stage1 = true;
        let mut t = Trainer::new(ctx(), &ds, &init, c).unwrap();
        assert_eq!(t.backend_kind(), device.name());
        let mut losses = Vec::new();
        while !t.done() {
            losses.push(t.step().unwrap().losses);
        }
        assert!(t.all_finite());
        (losses, t.planes().to_vec(), t.gaussians().clone())
    };
    let (gpu, planes_gpu, g_gpu) = run(Device::Gpu);
    let (cpu, planes_cpu, g_cpu) = run(Device::Cpu);
    for (i, (g, c)) in gpu.iter().zip(&cpu).enumerate() {
        for (name, a, b) in [
            ("rgb", g.rgb, c.rgb),
            ("ssim", g.ssim, c.ssim),
            ("geo", g.geo, c.geo),
            ("scale", g.scale, c.scale),
            ("total", g.total, c.total),
        ] {
            assert!(
                (a - b).abs() <= 1e-2 * b.abs() + 1e-6,
                "step {i}: {name} GPU {a} CPU {b}"
            );
        }
    }
    assert_eq!(g_gpu.len(), g_cpu.len());
    let max_move = g_gpu
        .means
        .iter()
        .zip(&g_cpu.means)
        .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0f32, f32::max))
        .fold(0.0f32, f32::max);
    assert!(
        max_move < 1e-3,
        "a mean differs by {max_move} m between the backends"
    );
    for (a, b) in planes_gpu.iter().zip(&planes_cpu) {
        assert!(
            (a.plane.d - b.plane.d).abs() < 1e-4 && a.plane.normal.dot(b.plane.normal) > 1.0 - 1e-8,
            "plane {}: {:?} (GPU) vs {:?} (CPU)",
            a.id,
            a.plane,
            b.plane
        );
    }
}

#[test]
fn auto_picks_the_cpu_backend_on_a_cpu_adapter_and_without_one() {
    let (ds, init) = scene(2);
    let ctx = ctx();
    let t = Trainer::new(ctx.clone(), &ds, &init, config(2)).unwrap();
    let want = if topogs::train::is_cpu_adapter(&ctx) {
        "cpu"
    } else {
        "gpu"
    };
    assert_eq!(t.backend_kind(), want, "{}", ctx.describe());
    let t = Trainer::new(None, &ds, &init, config(2)).unwrap();
    assert_eq!(t.backend_kind(), "cpu");
    let mut c = config(2);
    c.device = Device::Gpu;
    let e = Trainer::new(None, &ds, &init, c)
        .err()
        .expect("no GPU for --device gpu");
    assert!(e.to_string().contains("--device gpu"), "{e}");
}

/// What the trained Gaussians render, as plane ids (`plane_images`), is what initialization
/// labelled on most of its planar pixels, and names only planes that exist.
#[test]
fn plane_images_show_the_planes_initialization_labelled() {
    let (ds, init) = scene(3);
    let mut t = Trainer::new(None::<GpuContext>, &ds, &init, config(20)).unwrap();
    while !t.done() {
        t.step().unwrap();
    }
    let images = t.plane_images().unwrap();
    assert_eq!(images.len(), ds.views.len());
    for (v, img) in images.iter().enumerate() {
        let want = t.resolved_labels(v);
        assert_eq!(img.len(), want.len());
        assert!(img
            .iter()
            .all(|&p| p == -1 || (p >= 0 && (p as usize) < init.planes.len())));
        let planar: Vec<usize> = (0..want.len()).filter(|&i| want[i] >= 0).collect();
        let same = planar.iter().filter(|&&i| img[i] == want[i]).count();
        let share = same as f64 / planar.len() as f64;
        println!(
            "view {v}: {:.1}% of the planar pixels render their own plane",
            100.0 * share
        );
        assert!(share > 0.85, "view {v}: {share}");
    }
}

/// L_topo reads the observations `set_observations` puts in place (what `--topo-observe
/// trained` hands it at the start of stage 2): none gives stage 2 no topology term, and
/// initialization's give it one again.
#[test]
fn stage_2_fits_the_observations_it_is_given() {
    let (ds, init) = scene(4);
    let mut t = Trainer::new(None::<GpuContext>, &ds, &init, config(12)).unwrap();
    while t.stage() == 1 {
        t.step().unwrap();
    }
    let mut bare = init.clone();
    for v in &mut bare.views {
        v.observations.clear();
    }
    t.set_observations(&bare);
    let without = t.step().unwrap().losses.topo;
    t.set_observations(&init);
    let with = t.step().unwrap().losses.topo;
    assert_eq!(without, 0.0, "no observations, no L_topo");
    assert!(
        with > 0.0,
        "initialization's observations give L_topo {with}"
    );
}
