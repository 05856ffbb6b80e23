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

/// Training repairs planes a monocular prior got wrong, and the plane learning rates are
/// what let it: at the default rates the planes turn by a good part of a degree in a short
/// run and end nearer the true planes (angle) with their intersection lines nearer the
/// boundaries of true edges (mu) than at the earlier rates (5e-5 and 2e-5 from stage 2 on),
/// under which they turned by hundredths of a degree.
#[test]
fn training_turns_mono_rooms_planes_toward_the_truth_at_the_default_rates() {
    let spec = support::small_spec("mono_room", 12, 160, 120);
    let ds = synthetic::generate(&spec).expect("mono_room generates");
    let init = init::run(&ds, &InitParams::default(), &|_| {}).expect("init");
    let train = |config: TrainConfig| {
        let mut t = Trainer::new(None::<topogs::gpu::GpuContext>, &ds, &init, config).unwrap();
        let start = t.planes().to_vec();
        let before = topogs::train::metrics::evaluate(&mut t, &ds).unwrap();
        while !t.done() {
            t.step().unwrap();
        }
        let after = topogs::train::metrics::evaluate(&mut t, &ds).unwrap();
        (before, after, t.plane_motion(&start).mean_turn_deg)
    };
    let mut config = TrainConfig {
        iters: 150,
        holdout: 4,
        ..Default::default()
    };
    config.anchor.sh_degree = 1;
    let (start, now, turn) = train(config.clone());
    let (_, earlier, earlier_turn) = train(TrainConfig {
        lr_plane_normal: 5e-5,
        lr_plane_offset: 2e-5,
        planes_in_stage1: false,
        ..config
    });
    let angle = |e: &topogs::train::metrics::Evaluation| e.plane_angle_error_deg.unwrap();
    let mu = |e: &topogs::train::metrics::Evaluation| e.topo_mu_gt_edges_px.unwrap();
    println!(
        "mean turn {turn:.2} deg (earlier rates {earlier_turn:.2}); plane angle error {:.2} deg \
         at the start, {:.2} after, {:.2} at the earlier rates; mu on true edges {:.3} px, \
         {:.3}, {:.3}",
        angle(&start),
        angle(&now),
        angle(&earlier),
        mu(&start),
        mu(&now),
        mu(&earlier)
    );
    assert!(
        turn > 5.0 * earlier_turn,
        "{turn} deg vs {earlier_turn} deg"
    );
    assert!(angle(&now) < angle(&start) && angle(&now) < angle(&earlier));
    assert!(mu(&now) < mu(&start) && mu(&now) < mu(&earlier));
}
