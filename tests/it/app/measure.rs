//! The measure tool, clicked through in the real app (kittest, lavapipe): Assemble the demo,
//! turn the tool on, click two model vertices in the viewport and read back their distance;
//! click a plane and record its size; the rows are undoable and kept by a project save.

use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use glam::DVec3;
use topogs::app::screenshot::{harness, wait_idle};
use topogs::app::{viewport, TopoApp};
use topogs::model::measure;

const SIZE: (f32, f32) = (1400.0, 1000.0);

/// Where world point `p` lands in the viewport, in points.
fn screen(h: &mut Harness<'static, TopoApp>, p: DVec3) -> Option<egui::Pos2> {
    let ppp = h.ctx.pixels_per_point();
    let v = h.state_mut().view_state();
    let rect = v.viewport_rect?;
    let (w, hh) = viewport::render_size(rect, ppp, v.max_render_pixels);
    let (q, z) = v.orbit.camera(w, hh).project(p)?;
    let s = egui::pos2(
        rect.min.x + (q.x / w as f64) as f32 * rect.width(),
        rect.min.y + (q.y / hh as f64) as f32 * rect.height(),
    );
    (z > 0.1 && rect.shrink(30.0).contains(s)).then_some(s)
}

fn click(h: &mut Harness<'static, TopoApp>, p: egui::Pos2) {
    h.hover_at(p);
    h.step();
    h.drag_at(p);
    h.step();
    h.drop_at(p);
    h.run_steps(2);
}

#[test]
fn clicking_two_vertices_measures_their_distance_and_a_plane_its_size() {
    let mut h = harness("demo", SIZE);
    super::press_assemble(&mut h);
    let model = h
        .state()
        .document()
        .unwrap()
        .model
        .clone()
        .expect("a model");
    h.get_by_label("Measure").click();
    h.run_steps(2);
    h.get_by_label("Measure tool").click();
    h.run_steps(2);
    assert!(h.state_mut().view_state().measure.active);
    // Two vertices on screen with no other vertex near either, so the click is unambiguous.
    let on_screen: Vec<(usize, DVec3, egui::Pos2)> = model
        .vertices
        .iter()
        .filter_map(|v| {
            let p = DVec3::from(v.position);
            screen(&mut h, p).map(|s| (v.id, p, s))
        })
        .collect();
    let alone: Vec<_> = on_screen
        .iter()
        .filter(|(id, _, s)| {
            on_screen
                .iter()
                .all(|(o, _, t)| o == id || s.distance(*t) > 3.0 * measure_radius())
        })
        .copied()
        .collect();
    let (a, b) = alone
        .iter()
        .flat_map(|a| alone.iter().map(move |b| (*a, *b)))
        .find(|(a, b)| a.2.distance(b.2) > 60.0)
        .expect("two vertices apart on screen");
    click(&mut h, a.2 + egui::vec2(3.0, -2.0));
    assert!(h.state_mut().view_state().measure.pending.is_some());
    click(&mut h, b.2 + egui::vec2(-2.0, 3.0));
    let doc = h.state().document().unwrap();
    assert_eq!(doc.measurements.len(), 1);
    let m = &doc.measurements[0];
    assert!(
        (m.value - a.1.distance(b.1)).abs() < 1e-9,
        "{} against {}",
        m.value,
        a.1.distance(b.1)
    );
    assert_eq!(
        m.what,
        format!("distance from vertex {} to vertex {}", a.0, b.0)
    );
    assert!(
        h.query_by_label_contains(&topogs::app::measure::label(m))
            .is_some(),
        "the panel lists the distance"
    );
    // A click away from every vertex picks the plane under the pointer.
    let centre = h.state_mut().view_state().viewport_rect.unwrap().center();
    let clear = on_screen
        .iter()
        .all(|(_, _, s)| s.distance(centre) > 2.0 * measure_radius());
    assert!(clear, "no vertex at the viewport's centre");
    click(&mut h, centre);
    let plane = h
        .state_mut()
        .view_state()
        .measure
        .plane
        .expect("the click picked a plane");
    h.get_by_label("Record plane").click();
    h.run_steps(2);
    let doc = h.state().document().unwrap();
    let p = &model.planes[model.plane_index(plane).unwrap()];
    let want = measure::plane_size(p, DVec3::Z);
    let area = doc
        .measurements
        .iter()
        .find(|r| r.what == format!("plane {plane} area"))
        .expect("the plane's area recorded");
    assert!((area.value - want.area).abs() < 1e-9);
    // The centre click is the first end of a new distance; recording added three rows.
    assert_eq!(
        doc.measurements.len(),
        4,
        "1 distance + area, length, width"
    );
    // Undo takes the plane's rows back out in one step.
    h.state_mut().apply(topogs::app::UiAction::Undo);
    assert_eq!(h.state().document().unwrap().measurements.len(), 1);
}

fn measure_radius() -> f32 {
    topogs::app::measure::PICK_RADIUS
}

#[test]
fn the_room_summary_of_the_demo_is_recorded_and_kept_by_a_project_save() {
    let mut h = harness("demo", SIZE);
    super::press_assemble(&mut h);
    h.get_by_label("Measure").click();
    h.run_steps(2);
    h.get_by_label("Record room summary").click();
    h.run_steps(2);
    let rows = h.state().document().unwrap().measurements.clone();
    let height = rows
        .iter()
        .find(|r| r.what == "ceiling height")
        .expect("the summary's ceiling height");
    // The demo room is 2.6 m high; its assembled model within a few centimetres.
    assert!((height.value - 2.6).abs() < 0.08, "{}", height.value);
    let dir = tempfile::tempdir().unwrap();
    h.state_mut()
        .apply(topogs::app::UiAction::SaveProject(dir.path().to_path_buf()));
    wait_idle(&mut h).unwrap();
    let back = topogs::project::Project::load(dir.path()).unwrap();
    assert_eq!(back.measurements, rows);
    let out = dir.path().join("export");
    h.state_mut()
        .apply(topogs::app::UiAction::ExportModel(out.clone()));
    wait_idle(&mut h).unwrap();
    let csv = std::fs::read_to_string(out.join("measurements.csv")).unwrap();
    assert_eq!(csv.lines().count(), rows.len() + 1);
    assert!(csv.contains("ceiling height,"));
}
