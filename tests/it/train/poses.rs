//! Pose refinement in training (`TrainConfig::pose_refine`) on the built-in `tracked_room`,
//! whose dataset poses carry about a degree and 3 cm of tracking error. With a scene trained
//! from the true poses (initialization's own refinement off), the gradient training follows
//! must turn the noisy poses back toward the true ones and leave the true ones where they
//! are. The corrections survive a checkpoint, and the GPU backend refuses the option by name.

use crate::support;

use topogs::init::planes::pose_refine::pose_difference;
use topogs::init::{self, InitParams};
use topogs::scene::synthetic;
use topogs::scene::Camera;
use topogs::train::{Device, TrainConfig, TrainError, Trainer};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median rotation (degrees) and translation (metres) error of `cams` over `views`.
fn errors(cams: &[Camera], truth: &[Camera], views: &[usize]) -> (f64, f64) {
    let e: Vec<(f64, f64)> = views
        .iter()
        .map(|&v| pose_difference(&cams[v], &truth[v]))
        .collect();
    (
        median(e.iter().map(|x| x.0).collect()),
        median(e.iter().map(|x| x.1).collect()),
    )
}

#[test]
fn training_turns_noisy_poses_back_toward_the_truth_and_leaves_true_ones_in_place() {
    let spec = support::small_spec("tracked_room", 12, 160, 120);
    let noisy = synthetic::generate(&spec).expect("tracked_room generates");
    let truth = noisy
        .gt
        .as_ref()
        .unwrap()
        .cameras
        .clone()
        .expect("true cameras");
    let mut exact = noisy.clone();
    for (view, camera) in exact.views.iter_mut().zip(&truth) {
        view.camera = *camera;
    }
    let mut params = InitParams::default();
    params.pose_refine.enabled = false;
    let init = init::run(&exact, &params, &|_| {}).expect("init");
    // Rates ten times the defaults (which are sized for the centimetre initialization's
    // refinement leaves): here the whole tracking error is there to undo in 300 steps.
    let mut config = TrainConfig {
        iters: 600,
        holdout: 0,
        pose_refine: true,
        lr_pose_rotation: 2e-3,
        lr_pose_translation: 4e-3,
        pose_refine_from: 0.5,
        device: Device::Cpu,
        ..Default::default()
    };
    config.anchor.sh_degree = 1;
    // The scene first, from the true poses; then the same state on each set of cameras.
    let mut t = Trainer::new(None::<topogs::gpu::GpuContext>, &exact, &init, config).unwrap();
    for _ in 0..300 {
        t.step().unwrap();
    }
    let state = t.checkpoint_bytes().unwrap();
    let run = |ds: &topogs::scene::Dataset| {
        let path = std::path::Path::new("state");
        let mut t =
            Trainer::from_checkpoint(None::<topogs::gpu::GpuContext>, ds, &init, &state, path)
                .unwrap();
        let before = errors(&t.cameras(), &truth, &noisy_views());
        while !t.done() {
            t.step().unwrap();
        }
        (before, errors(&t.cameras(), &truth, &noisy_views()), t)
    };
    let (_, drift, _) = run(&exact);
    let (before, after, t) = run(&noisy);
    let report = t.pose_report().expect("pose refinement was on");
    println!(
        "{report}\npose error (median of the noisy views): {:.3} deg / {:.1} mm before, {:.3} \
         deg / {:.1} mm after; true poses moved {:.3} deg / {:.1} mm",
        before.0,
        1000.0 * before.1,
        after.0,
        1000.0 * after.1,
        drift.0,
        1000.0 * drift.1
    );
    assert!(
        before.0 > 0.5 && before.1 > 0.015,
        "the room's poses are off as its spec says: {before:?}"
    );
    assert!(
        after.0 < 0.75 * before.0 && after.1 < before.1,
        "training must take a quarter or more off the rotation error and not add to the \
         translation error: {before:?} -> {after:?}"
    );
    assert!(
        drift.0 < 0.1 && drift.1 < 0.01,
        "true poses must stay within 0.1 deg and 1 cm: {drift:?}"
    );
    assert!(report.views.iter().all(|v| v.held.is_none()), "{report}");

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("checkpoint.bin");
    t.save(&path).unwrap();
    let back = Trainer::load(None::<topogs::gpu::GpuContext>, &noisy, &init, &path).unwrap();
    for (a, b) in back.cameras().iter().zip(t.cameras()) {
        assert!(
            pose_difference(a, &b).1 < 1e-9,
            "a checkpoint keeps the corrected poses"
        );
    }
    assert_eq!(back.pose_report(), t.pose_report());
}

/// View 0 is the exact one; the others carry the error.
fn noisy_views() -> Vec<usize> {
    (1..12).collect()
}

#[test]
fn the_gpu_backend_refuses_pose_refinement_by_name() {
    let spec = support::small_spec("tracked_room", 3, 64, 48);
    let ds = synthetic::generate(&spec).expect("generates");
    let init = init::run(&ds, &InitParams::default(), &|_| {}).expect("init");
    let config = TrainConfig {
        iters: 10,
        pose_refine: true,
        device: Device::Gpu,
        ..Default::default()
    };
    let gpu = support::raster::gpu();
    match Trainer::new(gpu, &ds, &init, config) {
        Err(e @ TrainError::PoseRefineNeedsCpu) => {
            assert!(e.to_string().contains("--device cpu"), "{e}")
        }
        Err(e) => panic!("the wrong error: {e}"),
        Ok(_) => panic!("the GPU backend cannot give the camera's gradient"),
    }
}
