//! The app on a real capture: the SUN3D study room (5 frames of 640x480 sensor depth in the
//! 3DMatch / 7-Scenes layout, no masks, no normals, no ground truth) in `shared/data/`, opened
//! through File > Open path... (typed, as where the system dialog cannot open), through the
//! command line's start-up path, and rendered by `topogs screenshot`. `UPDATE_SNAPSHOTS=1`
//! rewrites tests/snapshots/real_capture_sun3d.png.

use std::path::PathBuf;

use clap::Parser;
use egui::accesskit::Role;
use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use topogs::app::screenshot::{harness, wait_idle};
use topogs::app::TopoApp;

/// Modest, so that the snapshot (a photo in the inspector) stays small.
const SIZE: (f32, f32) = (840.0, 500.0);
const VIEWS: usize = 5;

/// The capture, beside the repository as in CI; a missing copy fails the test, never skips it.
fn sun3d() -> String {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/sun3d_studyroom");
    assert!(
        dir.join("camera-intrinsics.txt").is_file() && dir.join("frame-000000.pose.txt").is_file(),
        "the SUN3D capture is missing: expected {} (shared/data/ beside the repository, as in CI)",
        dir.display()
    );
    dir.display().to_string()
}

/// Share of a box in the middle of the viewport (left of the inspector, between the bars)
/// that is not the empty viewport's background (18, 19, 23).
fn viewport_coverage(img: &image::RgbaImage) -> f64 {
    let (w, h) = img.dimensions();
    let (x0, x1, y0, y1) = (w / 10, w / 3, h / 4, h * 3 / 4);
    let lit = (y0..y1)
        .flat_map(|y| (x0..x1).map(move |x| (x, y)))
        .filter(|&(x, y)| {
            let p = img.get_pixel(x, y);
            (p[0] as i32 - 18).abs() + (p[1] as i32 - 19).abs() + (p[2] as i32 - 23).abs() > 30
        })
        .count();
    lit as f64 / ((x1 - x0) * (y1 - y0)) as f64
}

/// What every way of opening the capture must give: its 5 views, planes found on the sensor
/// depth with adjacencies between them, the loader's note, and a world up that is the
/// capture's own (its frames' up), not the synthetic rooms' z.
fn assert_sun3d_open(h: &mut Harness<'static, TopoApp>) {
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
    let doc = h.state().document().expect("the capture opened");
    assert!(
        doc.source.ends_with("sun3d_studyroom"),
        "the document is {}",
        doc.source
    );
    assert_eq!(doc.dataset.views.len(), VIEWS);
    assert!(
        doc.dataset.gt.is_none(),
        "a real capture has no ground truth"
    );
    let (planes, adjacencies) = (doc.init.planes.len(), doc.init.adjacencies.len());
    assert!(planes > 5, "{planes} planes");
    assert!(adjacencies >= 1, "{adjacencies} adjacencies");
    assert!(
        doc.dataset
            .notes
            .iter()
            .any(|n| n.contains("orthonormalized")),
        "{:?}",
        doc.dataset.notes
    );
    assert!(h.state().gaussian_count() > 1000);
    // The images' up in the world, which the viewport's orbit must keep up.
    let image_up = doc.dataset.views[0].camera.rotation.transpose() * glam::DVec3::NEG_Y;
    let up = h.state_mut().view_state().orbit.up;
    assert!(
        up.z.abs() < 0.5 && up.dot(image_up) > 0.8,
        "the orbit's up {up} is not the capture's ({image_up})"
    );
    // The status bar says what is open and what the loader corrected.
    assert!(h
        .query_by_label_contains(&format!("{VIEWS} views, {planes} planes"))
        .is_some());
    assert!(
        h.query_by_label_contains("note: orthonormalized").is_some(),
        "the loader's note is in the status bar"
    );
}

#[test]
fn file_open_path_opens_the_sun3d_capture_and_the_inspector_shows_a_real_view() {
    let dir = sun3d();
    // As a user starts: `topogs` alone opens the demo room.
    let mut h = harness("demo", SIZE);
    h.get_by_label("File").click();
    h.run_steps(2);
    assert!(
        h.query_by_label("Open dataset or project...").is_some(),
        "the native dialog's item is there"
    );
    h.get_by_label("Open path...").click();
    h.run_steps(2);
    assert!(h.state().path_entry_open(), "the path window opened");
    let field = h.get_by_role_and_label(Role::TextInput, "Path");
    field.focus();
    field.type_text(&dir);
    h.run_steps(2);
    h.get_by_label("Open").click();
    h.run_steps(2);
    assert!(!h.state().path_entry_open(), "Open closes the path window");
    wait_idle(&mut h).expect("the app settles");
    assert_sun3d_open(&mut h);
    // To view 2 with the inspector's buttons, and the viewport to its camera.
    h.get_by_label(">").click();
    h.run_steps(2);
    h.get_by_label(">").click();
    h.run_steps(2);
    h.get_by_label("Snap viewport").click();
    // The pointer out of the window, so that no hover highlight or cursor is in the picture.
    h.hover_at(egui::pos2(-10.0, -10.0));
    h.run_steps(3);
    assert_eq!(h.state_mut().view_state().view, 2);
    let tex = h
        .state_mut()
        .view_state()
        .inspector
        .as_ref()
        .map(|t| t.view);
    assert_eq!(tex, Some(2), "the inspector shows view 2");
    let img = h.render().expect("wgpu render");
    let cover = viewport_coverage(&img);
    assert!(
        cover > 0.5,
        "the viewport at view 2 shows splats over {:.0}% of its centre only",
        cover * 100.0
    );
    h.snapshot("real_capture_sun3d");
}

#[test]
fn topogs_gui_on_the_folder_opens_it_as_the_window_does() {
    let dir = sun3d();
    // `topogs gui DIR`, parsed as the command line parses it, started as the window starts it
    // (the viewport rendering on its own thread).
    let cli = topogs::cli::Cli::parse_from(["topogs", "gui", dir.as_str()]);
    let Some(topogs::cli::Command::Gui(args)) = cli.command else {
        panic!("`topogs gui DIR` parses as the gui command");
    };
    let (source, opts) = args.window();
    assert_eq!(source, dir);
    let mut h = Harness::builder()
        .with_size(egui::vec2(SIZE.0, SIZE.1))
        .wgpu_setup(topogs::app::wgpu_setup())
        .build_eframe(move |cc| topogs::app::build_app(cc, &source, &opts));
    h.state_mut().view_state().show_timings = false;
    wait_idle(&mut h).expect("the app settles");
    assert_sun3d_open(&mut h);
    assert_eq!(
        h.state_mut().view_state().view,
        0,
        "it opens on the first view"
    );
    // From inside the room: at the first camera, no dollhouse, and turning about the middle
    // of what the views see (at its depth along the view), not 1.5 m in front of the lens.
    let doc = h.state().document().unwrap();
    let first = doc.dataset.views[0].camera;
    let (centre, lo, hi) = topogs::app::orbit::seen_extent(&doc.dataset).expect("depth");
    let view = h.state_mut().view_state();
    assert!(!view.dollhouse, "the dollhouse is off inside the room");
    let orbit = view.orbit;
    assert!(
        orbit.eye().distance(first.center()) < 1e-6,
        "it opens at the first camera"
    );
    let depth = (centre - orbit.eye()).dot((orbit.target - orbit.eye()).normalize());
    assert!(
        (orbit.distance - depth).abs() < 1e-6 && depth > 1.0,
        "the pivot is {:.2} m ahead, the room's middle {depth:.2} m",
        orbit.distance
    );
    // Fit view (F): the pivot at the middle, the whole 5-95% box in view.
    h.key_press(egui::Key::F);
    h.step();
    let orbit = h.state_mut().view_state().orbit;
    assert!(
        orbit.target.distance(centre) < 1e-9,
        "fit view pivots on the middle"
    );
    let half_fov = (0.5 * orbit.fov_y_deg).to_radians();
    assert!(
        orbit.distance * half_fov.tan() >= 0.5 * (hi - lo).length(),
        "the box is in view"
    );
    // The threaded viewport delivers the first camera's splats.
    let start = std::time::Instant::now();
    let mut cover = 0.0;
    while start.elapsed() < std::time::Duration::from_secs(120) {
        h.step();
        cover = viewport_coverage(&h.render().expect("wgpu render"));
        if cover > 0.5 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    assert!(
        cover > 0.5,
        "the viewport shows splats over {:.0}% of its centre only",
        cover * 100.0
    );
}

#[test]
fn topogs_screenshot_renders_view_2_of_the_folder() {
    let dir = sun3d();
    let out = tempfile::tempdir().unwrap();
    let png = out.path().join("s.png");
    crate::support::succeeds(
        crate::support::topogs([
            "screenshot",
            &dir,
            "--view",
            "2",
            "--size",
            "800x500",
            "--out",
        ])
        .arg(&png),
    );
    let img = image::open(&png).expect("a PNG").to_rgba8();
    assert_eq!(img.dimensions(), (800, 500));
    assert!(viewport_coverage(&img) > 0.5);
}

#[test]
fn without_a_display_file_open_says_so_and_offers_the_path_window() {
    let has_display = ["DISPLAY", "WAYLAND_DISPLAY"]
        .iter()
        .any(|v| std::env::var_os(v).is_some_and(|s| !s.is_empty()));
    if has_display {
        // A real dialog could open here and wait for a person; the case is headless only.
        eprintln!("a display is set: the no-dialog fallback is not exercised");
        return;
    }
    let dir = sun3d();
    let mut h = harness("demo", SIZE);
    h.get_by_label("File").click();
    h.run_steps(2);
    h.get_by_label("Open dataset or project...").click();
    h.run_steps(2);
    assert!(h.state().path_entry_open(), "the path window is offered");
    assert!(
        h.query_by_label_contains("file dialog could not open")
            .is_some(),
        "the status bar says why"
    );
    // Cancel closes it and opens nothing; Enter in the field opens the typed path.
    h.get_by_label("Cancel").click();
    h.run_steps(2);
    assert!(!h.state().path_entry_open());
    assert_eq!(h.state().document().unwrap().dataset.name, "demo_room");
    h.get_by_label("File").click();
    h.run_steps(2);
    h.get_by_label("Open path...").click();
    h.run_steps(2);
    let field = h.get_by_role_and_label(Role::TextInput, "Path");
    field.type_text(&dir);
    h.run_steps(1);
    h.key_press(egui::Key::Enter);
    h.run_steps(2);
    assert!(
        !h.state().path_entry_open(),
        "Enter opens and closes the window"
    );
    wait_idle(&mut h).expect("the app settles");
    assert_sun3d_open(&mut h);
}
