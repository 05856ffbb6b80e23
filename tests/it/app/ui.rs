//! The real app, rendered headless through kittest's wgpu renderer (lavapipe in CI): snapshots
//! of what a user sees, and interactions driven through the UI. `UPDATE_SNAPSHOTS=1` rewrites
//! the snapshots in tests/snapshots/.

use std::time::{Duration, Instant};

use super::press_assemble;
use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use topogs::app::document::Decision;
use topogs::app::screenshot::{harness, wait_training};
use topogs::app::{OptimizeAction, RunState, TopoApp, UiAction};

const SIZE: (f32, f32) = (960.0, 600.0);

/// Share of the viewport's pixels (a box in the left part of the window, below the toolbars
/// and above the loss plot) that differ from the empty viewport's background: splats drawn
/// there make it large.
fn splat_coverage(img: &image::RgbaImage) -> f64 {
    let (w, h) = img.dimensions();
    let (x0, x1, y0, y1) = (w / 10, w / 3, h / 5, h * 3 / 5);
    let mut lit = 0usize;
    for y in y0..y1 {
        for x in x0..x1 {
            let p = img.get_pixel(x, y);
            // The background is (18, 19, 23) in points and about (18, 19, 23) after the blit.
            if (p[0] as i32 - 18).abs() + (p[1] as i32 - 19).abs() + (p[2] as i32 - 23).abs() > 30 {
                lit += 1;
            }
        }
    }
    lit as f64 / ((x1 - x0) * (y1 - y0)) as f64
}

#[test]
fn the_demo_opens_initialized_with_splats_in_the_viewport() {
    let mut h = harness("demo", SIZE);
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
    let doc = h.state().document().expect("the demo loads");
    assert!(
        doc.init.planes.len() >= 10,
        "the demo room has at least 10 planes"
    );
    let img = h.render().expect("wgpu render");
    let cover = splat_coverage(&img);
    assert!(
        cover > 0.3,
        "the viewport shows splats over {:.0}% of its centre only",
        cover * 100.0
    );
    h.snapshot("demo_startup");
}

#[test]
fn with_the_viewport_rendering_on_its_own_thread_the_splats_arrive() {
    // As in the window: frames present the newest finished image and never wait for one.
    let mut h = Harness::builder()
        .with_size(egui::vec2(SIZE.0, SIZE.1))
        .wgpu_setup(topogs::app::wgpu_setup())
        .build_eframe(|cc| {
            let app = TopoApp::new(cc, "demo");
            topogs::app::render_viewport_on_thread(cc);
            app
        });
    topogs::app::screenshot::wait_idle(&mut h).expect("the app settles");
    let start = Instant::now();
    let mut cover = 0.0;
    while start.elapsed() < Duration::from_secs(120) {
        h.step();
        cover = splat_coverage(&h.render().expect("wgpu render"));
        if cover > 0.3 {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        cover > 0.3,
        "the threaded viewport shows splats over {:.0}% of its centre only",
        cover * 100.0
    );
    // A new camera is rendered too: with the overlays off, only the splats can change the
    // picture when the view turns.
    h.state_mut().view_state().overlays = topogs::app::viewport::Overlays {
        frusta: false,
        lines: false,
        model: false,
    };
    h.run_steps(2);
    let before = h.render().unwrap();
    h.state_mut().view_state().orbit.yaw += 0.5;
    let start = Instant::now();
    let mut changed = false;
    while !changed && start.elapsed() < Duration::from_secs(120) {
        h.step();
        std::thread::sleep(Duration::from_millis(50));
        changed = h.render().unwrap() != before;
    }
    assert!(changed, "the turned view never arrived");
}

#[test]
fn the_inspector_shows_the_selected_adjacency() {
    let mut h = harness("demo", SIZE);
    let (view, adj) = {
        let doc = h.state().document().unwrap();
        // The adjacency seen in the most views, shown in the first view that sees it.
        let a = doc
            .init
            .adjacencies
            .iter()
            .max_by_key(|a| a.observations.len())
            .unwrap();
        (a.observations[0].view, a.id)
    };
    h.state_mut().apply(UiAction::SnapToView(view));
    h.state_mut().apply(UiAction::Select(Some(adj)));
    h.run_steps(3);
    h.snapshot("inspector_selected_adjacency");
}

#[test]
fn hovering_a_graph_edge_shows_its_statistics_and_clicking_selects_it() {
    let mut h = harness("demo", SIZE);
    h.ctx.all_styles_mut(|s| s.interaction.tooltip_delay = 0.0);
    let (adj, p) =
        super::point_on_a_lone_edge(&mut h, |_| true).expect("an edge apart from the others");
    let planes = h.state().document().unwrap().init.adjacencies[adj].planes;
    h.hover_at(p);
    h.run_steps(3);
    assert!(
        h.query_by_label_contains(&format!("planes {} - {}", planes[0], planes[1]))
            .is_some(),
        "the tooltip names the hovered adjacency's planes"
    );
    assert!(h.query_by_label_contains("seen in views").is_some());
    assert!(h.query_by_label_contains("sigma2").is_some());
    assert_eq!(h.state_mut().view_state().selected, None);
    h.drag_at(p);
    h.step();
    h.drop_at(p);
    h.run_steps(2);
    assert_eq!(h.state_mut().view_state().selected, Some(adj));
}

#[test]
fn rejecting_a_row_in_the_table_records_the_decision_and_undo_reverts_it() {
    let mut h = harness("demo", SIZE);
    let planes = h.state().document().unwrap().init.adjacencies[0].planes;
    // The first "Reject" button belongs to the first row (sorted by id).
    h.get_all_by_label("Reject")
        .next()
        .expect("a Reject button per row")
        .click();
    h.run_steps(2);
    assert_eq!(
        h.state().document().unwrap().decision(planes),
        Decision::Reject
    );
    h.snapshot("table_one_rejected");
    h.state_mut().apply(UiAction::Undo);
    h.run_steps(1);
    assert_eq!(
        h.state().document().unwrap().decision(planes),
        Decision::Auto
    );
}

#[test]
fn a_dataset_that_fails_to_load_shows_the_error_and_keeps_the_scene() {
    let mut h = harness("demo", SIZE);
    let planes = h.state().document().unwrap().init.planes.len();
    h.state_mut()
        .apply(UiAction::Open("/nonexistent/dataset".into()));
    topogs::app::screenshot::wait_idle(&mut h).expect("the app settles");
    let err = h.state().error().expect("an error is shown").to_string();
    assert!(err.contains("/nonexistent/dataset"), "{err}");
    assert_eq!(
        h.state().document().unwrap().init.planes.len(),
        planes,
        "the previous scene stays open"
    );
    assert!(
        h.query_by_label_contains("could not open").is_some(),
        "the error is visible in the UI"
    );
}

/// Assembles through the UI's Assemble button and waits for the worker.
fn has_edge(m: &topogs::model::StructuredModel, planes: [usize; 2]) -> bool {
    m.edges
        .iter()
        .any(|e| [e.planes[0].min(e.planes[1]), e.planes[0].max(e.planes[1])] == planes)
}

#[test]
fn rejecting_an_adjacency_and_assembling_removes_its_edge_and_undo_brings_it_back() {
    let mut h = harness("demo", SIZE);
    press_assemble(&mut h);
    let model = h
        .state()
        .document()
        .unwrap()
        .model
        .clone()
        .expect("a model after Assemble");
    let first = model.edges.first().expect("the demo model has edges");
    let planes = [
        first.planes[0].min(first.planes[1]),
        first.planes[0].max(first.planes[1]),
    ];
    h.snapshot("assembled_model");
    // Reject that pair in the table (filter to it so its row is the only one), then assemble.
    let id = h
        .state()
        .document()
        .unwrap()
        .init
        .adjacencies
        .iter()
        .find(|a| a.planes == planes)
        .expect("the edge's adjacency")
        .id;
    h.state_mut().view_state().table.checked.insert(id);
    h.get_by_label("Reject checked").click();
    h.run_steps(2);
    assert_eq!(
        h.state().document().unwrap().decision(planes),
        Decision::Reject
    );
    press_assemble(&mut h);
    assert!(
        !has_edge(
            h.state().document().unwrap().model.as_ref().unwrap(),
            planes
        ),
        "the rejected pair's edge is gone"
    );
    // Undo the new model: the previous one, with the edge, is back.
    h.state_mut().apply(UiAction::Undo);
    h.run_steps(1);
    assert!(has_edge(
        h.state().document().unwrap().model.as_ref().unwrap(),
        planes
    ));
}

#[test]
fn saving_then_opening_a_project_restores_decisions_and_model() {
    let mut h = harness("demo", SIZE);
    let planes = h.state().document().unwrap().init.adjacencies[1].planes;
    h.state_mut()
        .apply(UiAction::Doc(topogs::app::document::Command::SetDecisions(
            vec![(planes, Decision::Reject)],
        )));
    press_assemble(&mut h);
    let dir = tempfile::tempdir().unwrap();
    h.state_mut()
        .apply(UiAction::SaveProject(dir.path().to_path_buf()));
    // The save runs on its own thread, the window keeps drawing.
    assert!(
        !h.state().is_idle(),
        "the save is in flight after the click"
    );
    topogs::app::screenshot::wait_idle(&mut h).expect("the save ends");
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
    let (model, init) = {
        let d = h.state().document().unwrap();
        (d.model.clone().unwrap(), d.init.clone())
    };
    let mut h2 = harness(dir.path().to_str().unwrap(), SIZE);
    let d2 = h2.state().document().expect("the project opens");
    assert_eq!(d2.decision(planes), Decision::Reject);
    assert!(
        d2.model.as_ref() == Some(&model),
        "the saved model comes back"
    );
    assert!(d2.init == init, "the saved initialization comes back");
    h2.run_steps(1);
}

#[test]
fn exporting_from_the_app_writes_the_model_files_and_a_loadable_ply() {
    let mut h = harness("demo", SIZE);
    press_assemble(&mut h);
    let dir = tempfile::tempdir().unwrap();
    let model_dir = dir.path().join("model");
    h.state_mut()
        .apply(UiAction::ExportModel(model_dir.clone()));
    topogs::app::screenshot::wait_idle(&mut h).expect("the export ends");
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
    for f in ["model.json", "model.glb", "model.obj", "model.mtl"] {
        assert!(
            std::fs::metadata(model_dir.join(f)).is_ok_and(|m| m.len() > 0),
            "{f} missing"
        );
    }
    let ply = dir.path().join("gaussians.ply");
    h.state_mut().apply(UiAction::ExportPly(ply.clone()));
    topogs::app::screenshot::wait_idle(&mut h).expect("the export ends");
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
    let back = topogs::splat::ply::read_ply(&ply).expect("the PLY loads in the project's reader");
    // Every Gaussian the viewport shows, none culled as invalid on the way back.
    assert_eq!(back.culled, 0);
    assert_eq!(back.gaussians.len(), h.state().gaussian_count());
    assert!(
        back.gaussians.len() > 1000,
        "{} Gaussians",
        back.gaussians.len()
    );
}

/// Iterations of the short runs below: enough for stage 2 (from 2/3 of the run) and both plane
/// control passes, small enough for lavapipe on two cores.
const SHORT_RUN: u32 = 6;

/// Steps frames until `done` holds (panics after `timeout`); returns the frames it took.
fn step_until(
    h: &mut Harness<'static, TopoApp>,
    timeout: Duration,
    what: &str,
    done: impl Fn(&TopoApp) -> bool,
) -> usize {
    frames_until(h, timeout, what, false, done)
}

/// `step_until`, with the user moving the view in every frame when `moving`.
fn frames_until(
    h: &mut Harness<'static, TopoApp>,
    timeout: Duration,
    what: &str,
    moving: bool,
    done: impl Fn(&TopoApp) -> bool,
) -> usize {
    let start = Instant::now();
    let mut frames = 0;
    while !done(h.state()) {
        assert!(h.state().error().is_none(), "{:?}", h.state().error());
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        if moving {
            h.state_mut().view_state().interacted();
        }
        h.step();
        frames += 1;
        std::thread::sleep(Duration::from_millis(10));
    }
    frames
}

#[test]
fn after_iterations_the_counter_advanced_the_losses_are_finite_and_splats_show() {
    let mut h = harness("demo", SIZE);
    h.state_mut()
        .apply(UiAction::Optimize(OptimizeAction::SetIterations(SHORT_RUN)));
    h.get_by_label("Start").click();
    assert!(wait_training(&mut h, Duration::from_secs(600)));
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
    let t = h.state().training();
    assert_eq!(t.iteration, SHORT_RUN);
    assert_eq!(t.state, RunState::Finished, "the schedule ran to its end");
    assert_eq!(t.stage, 2, "the last third is stage 2");
    assert_eq!(
        t.history.len(),
        SHORT_RUN as usize,
        "one loss point per step"
    );
    for (it, l) in &t.history {
        for v in [l.total, l.rgb, l.geo, l.topo] {
            assert!(v.is_finite() && v >= 0.0, "iteration {it}: {l:?}");
        }
    }
    assert!(
        t.history.last().unwrap().1.topo > 0.0,
        "L_topo is on in stage 2"
    );
    // The plot's curves are the weighted terms: they add up to the trainer's total, so none
    // lies above it (the unweighted L_topo, about 10 px, lay far above a total of about 0.3).
    let terms = topogs::app::loss_plot::terms(t.built.as_ref().expect("a built trainer"));
    for (it, l) in &t.history {
        let sum: f32 = terms.iter().map(|term| term.value(l)).sum();
        assert!(
            (sum - l.total).abs() <= 1e-5 * l.total.max(1.0),
            "iteration {it}: the terms add up to {sum}, the total is {}",
            l.total
        );
        for term in &terms {
            assert!(
                term.value(l) <= l.total * 1.000_01,
                "{} above the total",
                term.name
            );
        }
    }
    assert_eq!(t.gaussians, Some(h.state().gaussian_count()));
    assert!(
        h.query_by_label_contains(&format!("iteration {SHORT_RUN} / {SHORT_RUN}"))
            .is_some(),
        "the counter is shown"
    );
    let img = h.render().expect("wgpu render");
    let cover = splat_coverage(&img);
    assert!(
        cover > 0.3,
        "the viewport shows the trained splats over {:.0}% of its centre only",
        cover * 100.0
    );
    h.snapshot("after_iterations");
    // Colour by plane uses the trainer's plane ids.
    h.state_mut().view_state().mode = topogs::app::splat_view::RenderMode::PlaneId;
    h.run_steps(2);
    let by_plane = h.render().expect("wgpu render");
    assert!(splat_coverage(&by_plane) > 0.3);
    assert_ne!(by_plane, img, "the plane-id mode shows other colours");
    h.snapshot("after_iterations_plane_ids");
}

#[test]
fn after_iterations_assembly_and_the_panels_use_the_trained_planes() {
    let mut h = harness("demo", SIZE);
    h.get_by_label("Step").click();
    assert!(wait_training(&mut h, Duration::from_secs(600)));
    let doc = h.state().document().unwrap();
    let trained = doc
        .trained
        .as_ref()
        .expect("the snapshot reached the document");
    assert_eq!(trained.iteration, 1);
    let current = topogs::app::current_planes(doc);
    assert_eq!(current, trained.planes);
    assert!(
        current
            .iter()
            .zip(&doc.init.planes)
            .any(|(c, i)| c.d != i.plane.d || c.normal != i.plane.normal),
        "one step moved some plane"
    );
    assert!(
        !trained.adjacencies.is_empty(),
        "the trainer's per-adjacency statistics are there"
    );
    // A saved project keeps the trained planes; reopened, the panels use them again.
    let planes = trained.planes.clone();
    let gaussians = h.state().gaussian_count();
    let dir = tempfile::tempdir().unwrap();
    h.state_mut()
        .apply(UiAction::SaveProject(dir.path().to_path_buf()));
    // The save waits for the trainer's checkpoint.
    topogs::app::screenshot::wait_idle(&mut h).expect("the app settles");
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
    let saved = topogs::project::Project::load(dir.path()).expect("the saved project opens");
    assert!(
        saved.checkpoint.is_some(),
        "the project holds the trainer's checkpoint"
    );
    let mut h2 = harness(dir.path().to_str().unwrap(), SIZE);
    let d2 = h2.state().document().expect("the project opens");
    assert_eq!(topogs::app::current_planes(d2), planes);
    // The trainer resumes from the checkpoint: same iteration and Gaussians, and it goes on.
    assert!(wait_training(&mut h2, Duration::from_secs(600)));
    assert!(h2.state().error().is_none(), "{:?}", h2.state().error());
    assert_eq!(h2.state().training().iteration, 1);
    assert_eq!(h2.state().gaussian_count(), gaussians);
    assert_eq!(
        topogs::app::current_planes(h2.state().document().unwrap()),
        planes
    );
    h2.get_by_label("Step").click();
    assert!(wait_training(&mut h2, Duration::from_secs(600)));
    assert_eq!(h2.state().training().iteration, 2);
    // Saved again after Reset, the project has no checkpoint left to resume.
    h2.get_by_label("Reset").click();
    assert!(wait_training(&mut h2, Duration::from_secs(600)));
    h2.state_mut()
        .apply(UiAction::SaveProject(dir.path().to_path_buf()));
    topogs::app::screenshot::wait_idle(&mut h2).expect("the app settles");
    let saved = topogs::project::Project::load(dir.path()).expect("the saved project opens");
    assert!(saved.checkpoint.is_none());
}

#[test]
fn while_training_frames_keep_coming_and_pause_stops_the_iterations() {
    let mut h = harness("demo", SIZE);
    // Frames are not tied to iterations: many pass while a few steps run. A step on the CPU
    // can take less time than a headless frame, and then a UI that waited for each step
    // would also show one frame an iteration; so the user moves the view all along with
    // training's share at its least, and the trainer rests nine times each step's length
    // after it (200 ms at most), which only a UI that does not wait on the trainer fills
    // with frames.
    h.state_mut()
        .apply(UiAction::Optimize(OptimizeAction::SetTrainShare(0.1)));
    h.get_by_label("Start").click();
    let long = Duration::from_secs(600);
    frames_until(&mut h, long, "the first step", true, |a| {
        a.training().iteration >= 1
    });
    let it0 = h.state().training().iteration;
    let frames = frames_until(&mut h, long, "three more steps", true, |a| {
        a.training().iteration >= it0 + 3
    });
    let advanced = h.state().training().iteration - it0;
    eprintln!("{frames} frames while {advanced} iterations ran");
    assert!(
        frames > advanced as usize,
        "only {frames} frames while {advanced} iterations ran"
    );
    h.get_by_label("Pause").click();
    step_until(&mut h, Duration::from_secs(600), "the pause", |a| {
        a.training().state == RunState::Paused
    });
    let paused = h.state().training().iteration;
    assert!(paused >= it0 + 3);
    for _ in 0..40 {
        h.step();
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(
        h.state().training().iteration,
        paused,
        "no iteration after Pause"
    );
    assert_eq!(h.state().training().history.len(), paused as usize);
}

#[test]
fn reset_returns_to_iteration_zero_and_the_initial_state() {
    let mut h = harness("demo", SIZE);
    let initial_gaussians = h.state().gaussian_count();
    h.get_by_label("Step").click();
    assert!(wait_training(&mut h, Duration::from_secs(600)));
    assert_eq!(h.state().training().iteration, 1);
    assert!(h.state().document().unwrap().trained.is_some());
    h.get_by_label("Reset").click();
    h.run_steps(1);
    let check = |h: &Harness<'static, TopoApp>| {
        let t = h.state().training();
        assert_eq!(t.iteration, 0);
        assert!(t.history.is_empty());
        assert!(h.state().document().unwrap().trained.is_none());
        assert_eq!(h.state().gaussian_count(), initial_gaussians);
    };
    check(&h);
    // Once the trainer is rebuilt, nothing of the earlier run comes back.
    assert!(wait_training(&mut h, Duration::from_secs(600)));
    check(&h);
    // And the rebuilt trainer starts from iteration 0.
    h.get_by_label("Step").click();
    assert!(wait_training(&mut h, Duration::from_secs(600)));
    assert_eq!(h.state().training().iteration, 1);
}

#[test]
fn assemble_after_training_reobserves_the_structure_and_the_inspector_shows_it() {
    let mut h = harness("demo", SIZE);
    h.get_by_label("Step").click();
    assert!(wait_training(&mut h, Duration::from_secs(600)));
    press_assemble(&mut h);
    let doc = h.state().document().unwrap();
    let r = doc
        .observed
        .as_ref()
        .expect("Assemble after training re-observed the structure");
    assert_eq!(r.init.views.len(), doc.init.views.len());
    assert!(!r.init.adjacencies.is_empty());
    // One step from the initial planes: what the Gaussians render is what was labelled, so
    // the re-observed adjacencies are mostly initialization's plane pairs.
    let pairs = |a: &[topogs::init::Adjacency]| {
        a.iter()
            .map(|x| x.planes)
            .collect::<std::collections::BTreeSet<_>>()
    };
    let (init, trained) = (pairs(&doc.init.adjacencies), pairs(&r.init.adjacencies));
    let shared = init.intersection(&trained).count();
    assert!(
        shared * 10 >= init.len() * 7,
        "{shared} of {} pairs re-observed",
        init.len()
    );
    assert!(!doc.model.as_ref().expect("a model").edges.is_empty());
    // The inspector's "trained" shows the re-observed regions.
    assert!(!h.state_mut().view_state().trained_structure);
    h.get_by_label("trained").click();
    h.run_steps(2);
    assert!(h.state_mut().view_state().trained_structure);
    let shown = h
        .state_mut()
        .view_state()
        .inspector
        .as_ref()
        .map(|t| t.trained);
    assert_eq!(shown, Some(true));
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
    // A dropped observation of this view, as a re-observation that lost one would list it:
    // "Restore" accepts its pair and assembles again, keeping it.
    let view = h.state_mut().view_state().view;
    let planes = {
        let doc = h.state().document().unwrap();
        doc.init.views[view].observations[0].planes
    };
    let planes = [planes[0].min(planes[1]), planes[0].max(planes[1])];
    let r = h
        .state_mut()
        .document_mut()
        .unwrap()
        .observed
        .as_mut()
        .unwrap();
    r.evidence.push(topogs::observe::InitEvidence {
        view,
        planes,
        init_planes: planes,
        mu_px: Some(99.0),
        limit_px: 4.0,
        boundary_px: 30,
        third_plane_share: 0.0,
        outcome: topogs::observe::Outcome::Unexplained,
    });
    h.run_steps(2);
    h.get_by_label_contains("re-observation:").click();
    h.run_steps(2);
    h.get_by_label("Restore").click();
    h.run_steps(2);
    topogs::app::screenshot::wait_idle(&mut h).expect("the app settles");
    let doc = h.state().document().unwrap();
    assert_eq!(
        doc.decision(planes),
        topogs::assemble::Decision::Accept,
        "Restore accepts the pair"
    );
    let r = doc.observed.as_ref().unwrap();
    assert!(
        !r.evidence
            .iter()
            .any(|e| e.init_planes == planes && !e.outcome.kept()),
        "the next re-observation keeps it: {:?}",
        r.evidence
    );
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
}
