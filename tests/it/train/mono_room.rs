//! The built-in `mono_room` (a monocular network's priors: per-view depth scale error, warp,
//! blurred edges, masks that merge walls and split boxes) end to end at a small size:
//! initialization duplicates its planes, and the structure re-observed from the trained model
//! (`observe`, duplicates merged) comes closer to the number of planes the views observe.

use crate::support;

use topogs::assemble::{assemble, AssembleParams, Decisions};
use topogs::eval::{evaluate_ground_truth, EvalParams, Truth};
use topogs::init::{self, InitParams};
use topogs::observe::{reobserve, MergeParams};
use topogs::scene::synthetic;
use topogs::train::{plane_params, TrainConfig, Trainer};

#[test]
fn mono_room_initializes_duplicates_and_the_trained_structure_has_fewer() {
    let spec = support::small_spec("mono_room", 12, 160, 120);
    let ds = synthetic::generate(&spec).expect("mono_room generates");
    let gt = ds.gt.as_ref().unwrap();
    let init = init::run(&ds, &InitParams::default(), &|_| {}).expect("init");
    let cameras: Vec<_> = ds.views.iter().map(|v| v.camera).collect();
    let params = EvalParams {
        samples: 20_000,
        ..Default::default()
    };
    let planes_of = |m: &topogs::model::StructuredModel| {
        let (metrics, _) = evaluate_ground_truth(m, gt, Truth::Observed, &params).unwrap();
        (
            metrics.plane_errors.pred_planes,
            metrics.plane_errors.gt_planes,
        )
    };
    let before = assemble(
        &init.plane_params(),
        &init,
        &cameras,
        &Decisions::new(),
        &AssembleParams::default(),
    )
    .unwrap();
    let (init_planes, observed) = planes_of(&before.model);
    let mut config = TrainConfig {
        iters: 150,
        holdout: 0,
        ..Default::default()
    };
    config.anchor.sh_degree = 1;
    let mut t = Trainer::new(None::<topogs::gpu::GpuContext>, &ds, &init, config).unwrap();
    while !t.done() {
        t.step().unwrap();
    }
    let labels = t.plane_images().unwrap();
    let r = reobserve(
        &init,
        &plane_params(t.planes()),
        &labels,
        &cameras,
        &InitParams::default(),
        &MergeParams::default(),
    );
    for m in &r.merges {
        println!("{m}");
    }
    let after = assemble(
        &r.planes,
        &r.init,
        &cameras,
        &Decisions::new(),
        &AssembleParams::default(),
    )
    .unwrap();
    let (trained_planes, _) = planes_of(&after.model);
    println!(
        "observed planes {observed}; initialization's model {init_planes}, the trained \
         structure's {trained_planes} ({} merges)",
        r.merges.len()
    );
    assert!(
        init_planes as f64 > 1.5 * observed as f64,
        "mono_room is meant to initialize duplicates: {init_planes} for {observed}"
    );
    assert!(
        trained_planes.abs_diff(observed) < init_planes.abs_diff(observed),
        "{trained_planes} planes after training, {init_planes} before, {observed} observed"
    );
}
