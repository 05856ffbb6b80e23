//! The real app, rendered headless through kittest's wgpu renderer (lavapipe in CI): snapshots
//! of what a user sees, and interactions driven through the UI. `UPDATE_SNAPSHOTS=1` rewrites
//! the snapshots in tests/snapshots/.

use egui_kittest::kittest::Queryable;
use topogs::app::document::Decision;
use topogs::app::screenshot::harness;
use topogs::app::UiAction;

const SIZE: (f32, f32) = (960.0, 600.0);

/// Share of the viewport's pixels (a box in the left part of the window, below the menu) that
/// differ from the empty viewport's background: splats drawn there make it large.
fn splat_coverage(img: &image::RgbaImage) -> f64 {
    let (w, h) = img.dimensions();
    let (x0, x1, y0, y1) = (w / 10, w / 3, h / 5, h * 3 / 4);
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
    topogs::app::screenshot::wait_idle(&mut h);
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
fn press_assemble(h: &mut egui_kittest::Harness<'static, topogs::app::TopoApp>) {
    h.get_by_label("Assemble").click();
    h.run_steps(2);
    topogs::app::screenshot::wait_idle(h);
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
}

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
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
    for f in ["model.json", "model.glb", "model.obj", "model.mtl"] {
        assert!(
            std::fs::metadata(model_dir.join(f)).is_ok_and(|m| m.len() > 0),
            "{f} missing"
        );
    }
    let ply = dir.path().join("gaussians.ply");
    h.state_mut().apply(UiAction::ExportPly(ply.clone()));
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
    let back = topogs::splat::ply::read_ply(&ply).expect("the PLY loads in the project's reader");
    let expected = h.state().document().map(|_| ()).and(Some(()));
    assert!(expected.is_some());
    assert!(
        back.gaussians.len() > 1000,
        "{} Gaussians",
        back.gaussians.len()
    );
}
