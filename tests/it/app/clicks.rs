//! The real app (kittest, lavapipe) driven only by clicks and key presses, never by sending
//! `UiAction`s: every button of the adjacency table, the checked-row actions, Undo / Redo from
//! the Edit menu and the keyboard, the toolbar toggles, and the File menu through the in-app
//! path window, each followed by an assertion on the state it should have changed.

use egui::accesskit::Role;
use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use topogs::app::document::Decision;
use topogs::app::screenshot::{harness, wait_idle};
use topogs::app::TopoApp;

const SIZE: (f32, f32) = (960.0, 600.0);

fn decision(h: &Harness<'static, TopoApp>, adjacency: usize) -> Decision {
    let d = h.state().document().expect("a document");
    d.decision(d.init.adjacencies[adjacency].planes)
}

/// The `n`th (from 0) button labelled `label`: rows are sorted by id, so the nth row's.
fn click_nth(h: &mut Harness<'static, TopoApp>, label: &str, n: usize) {
    h.get_all_by_label(label)
        .nth(n)
        .unwrap_or_else(|| panic!("no {n}th {label:?}"))
        .click();
    h.run_steps(2);
}

/// Types into the path window's field and presses its button (`verb`).
fn enter_path(h: &mut Harness<'static, TopoApp>, path: &str, verb: &str) {
    assert!(h.state().path_entry_open(), "the path window is open");
    h.get_by_role_and_label(Role::TextInput, "Path")
        .type_text(path);
    h.run_steps(1);
    h.get_by_label(verb).click();
    h.run_steps(2);
    assert!(
        !h.state().path_entry_open(),
        "{verb} closes the path window"
    );
}

fn open_file_item(h: &mut Harness<'static, TopoApp>, item: &str) {
    h.get_by_label("File").click();
    h.run_steps(2);
    h.get_by_label(item).click();
    h.run_steps(2);
}

#[test]
fn the_table_buttons_undo_redo_and_toggles_change_what_they_say() {
    let mut h = harness("demo", SIZE);
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
    assert_eq!(decision(&h, 0), Decision::Auto);
    // Row buttons: Accept, then Reject, then Auto on the first row, Reject on the second.
    click_nth(&mut h, "Accept", 0);
    assert_eq!(decision(&h, 0), Decision::Accept);
    click_nth(&mut h, "Reject", 0);
    assert_eq!(decision(&h, 0), Decision::Reject);
    click_nth(&mut h, "Auto", 0);
    assert_eq!(decision(&h, 0), Decision::Auto);
    click_nth(&mut h, "Reject", 1);
    assert_eq!(decision(&h, 1), Decision::Reject);
    assert_eq!(decision(&h, 0), Decision::Auto, "one row at a time");

    // The checked rows: two checkboxes, then each of the three actions.
    h.get_by_label("#2").click();
    h.get_by_label("#3").click();
    h.run_steps(2);
    let checked: Vec<usize> = h
        .state_mut()
        .view_state()
        .table
        .checked
        .iter()
        .copied()
        .collect();
    assert_eq!(checked, [2, 3]);
    for (label, want) in [
        ("Reject checked", Decision::Reject),
        ("Accept checked", Decision::Accept),
        ("Auto checked", Decision::Auto),
    ] {
        h.get_by_label(label).click();
        h.run_steps(2);
        assert_eq!((decision(&h, 2), decision(&h, 3)), (want, want), "{label}");
    }
    assert_eq!(decision(&h, 4), Decision::Auto, "an unchecked row stays");

    // Undo and Redo from the Edit menu: one step is the whole checked-row action.
    h.get_by_label("Edit").click();
    h.run_steps(2);
    h.get_by_label_contains("Undo").click();
    h.run_steps(2);
    assert_eq!(
        (decision(&h, 2), decision(&h, 3)),
        (Decision::Accept, Decision::Accept)
    );
    h.get_by_label("Edit").click();
    h.run_steps(2);
    h.get_by_label_contains("Redo").click();
    h.run_steps(2);
    assert_eq!(
        (decision(&h, 2), decision(&h, 3)),
        (Decision::Auto, Decision::Auto)
    );
    // And from the keyboard.
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Z);
    h.run_steps(2);
    assert_eq!(decision(&h, 2), Decision::Accept, "Ctrl+Z undoes");
    h.key_press_modifiers(
        egui::Modifiers::COMMAND | egui::Modifiers::SHIFT,
        egui::Key::Z,
    );
    h.run_steps(2);
    assert_eq!(decision(&h, 2), Decision::Auto, "Ctrl+Shift+Z redoes");

    // Selecting a row by its planes, and again to clear it.
    let planes = h.state().document().unwrap().init.adjacencies[0].planes;
    let name = format!("{} - {}", planes[0], planes[1]);
    h.get_by_label(&name).click();
    h.run_steps(2);
    assert_eq!(h.state_mut().view_state().selected, Some(0));
    h.get_by_label(&name).click();
    h.run_steps(2);
    assert_eq!(h.state_mut().view_state().selected, None);

    // The menu bar's toggles and render modes.
    let before = h.state_mut().view_state().overlays;
    h.get_by_label("Cameras").click();
    h.run_steps(2);
    assert_eq!(h.state_mut().view_state().overlays.frusta, !before.frusta);
    let dollhouse = h.state_mut().view_state().dollhouse;
    h.get_by_label("Dollhouse").click();
    h.run_steps(2);
    assert_eq!(h.state_mut().view_state().dollhouse, !dollhouse);
    h.get_by_label("Depth").click();
    h.run_steps(2);
    assert_eq!(
        h.state_mut().view_state().mode,
        topogs::app::splat_view::RenderMode::Depth
    );
}

#[test]
fn every_file_item_goes_through_the_path_window_and_reports_its_path() {
    let mut h = harness("demo", SIZE);
    // The path window at once, even on a machine where the system's dialog could open.
    h.state_mut().set_native_dialogs(false);
    let dir = tempfile::tempdir().unwrap();

    // Open: the menu says what it opens; Cancel closes the window and changes nothing.
    open_file_item(&mut h, "Open dataset or project...");
    assert!(h.state().path_entry_open());
    h.get_by_label("Cancel").click();
    h.run_steps(2);
    assert!(!h.state().path_entry_open());

    let project = dir.path().join("project");
    open_file_item(&mut h, "Save project...");
    enter_path(&mut h, project.to_str().unwrap(), "Save");
    wait_idle(&mut h).expect("the save ends");
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
    assert!(project.join("project.json").is_file());
    let saved = format!("Saved the project into {}", project.display());
    assert_eq!(h.state().notice(), Some(saved.as_str()));
    assert!(
        h.query_by_label(&saved).is_some(),
        "the status bar says where"
    );

    h.get_by_label("Assemble").click();
    h.run_steps(2);
    wait_idle(&mut h).expect("the assembly ends");
    let model = dir.path().join("model");
    open_file_item(&mut h, "Export model (glb, obj, json)...");
    enter_path(&mut h, model.to_str().unwrap(), "Export");
    wait_idle(&mut h).expect("the export ends");
    assert!(model.join("model.glb").is_file());
    assert!(h
        .query_by_label_contains(&format!("into {}", model.display()))
        .is_some());

    let ply = dir.path().join("g.ply");
    open_file_item(&mut h, "Export Gaussians (ply)...");
    enter_path(&mut h, ply.to_str().unwrap(), "Export");
    wait_idle(&mut h).expect("the export ends");
    assert!(ply.is_file());
    assert!(h
        .query_by_label_contains(&format!("Gaussians to {}", ply.display()))
        .is_some());

    // A write that fails says so, with the path, in the status bar.
    let bad = "/nonexistent/folder/g.ply";
    open_file_item(&mut h, "Export Gaussians (ply)...");
    enter_path(&mut h, bad, "Export");
    wait_idle(&mut h).expect("the export ends");
    let err = h.state().error().expect("the failure is shown").to_string();
    assert!(err.contains(bad), "{err}");
    assert!(h.state().notice().is_none());
    assert!(h.query_by_label_contains(bad).is_some());

    // A built-in scene's name opens from the path field, as `topogs init demo_room` takes it.
    open_file_item(&mut h, "Open path...");
    enter_path(&mut h, "demo_room", "Open");
    wait_idle(&mut h).expect("the scene opens");
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
    assert_eq!(h.state().document().unwrap().source, "demo_room");
}
