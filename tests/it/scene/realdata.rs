//! Real RGB-D frames (SUN3D study room in the 3DMatch layout, `shared/data/sun3d_studyroom`,
//! see its README) load through `Dataset::load` with their intrinsics, poses and metric depth.
//! `topogs info` reports the layout and the loader's note. The data sits beside the repository;
//! a missing folder fails the test, as a skipped check would read as a passed one.

use std::path::PathBuf;

use glam::DVec3;
use topogs::scene::pose::orthonormality_error;
use topogs::scene::{Dataset, Layout};

fn studyroom() -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/sun3d_studyroom");
    assert!(
        p.is_dir(),
        "{} is missing: the real-data tests need shared/ beside the repository",
        p.display()
    );
    p
}

#[test]
fn the_sun3d_study_room_loads_with_its_intrinsics_poses_and_metric_depth() {
    let root = studyroom();
    assert_eq!(Layout::detect(&root), Some(Layout::ThreeDMatch));
    let d = Dataset::load(&root).unwrap();
    assert_eq!(d.views.len(), 5);
    let names: Vec<&str> = d.views.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "frame-000000",
            "frame-000001",
            "frame-000002",
            "frame-000116",
            "frame-000422"
        ]
    );
    for v in &d.views {
        let k = v.camera.intrinsics;
        assert_eq!((k.width, k.height), (640, 480));
        assert!((k.fx - 570.342205).abs() < 1e-6 && (k.fy - 570.342205).abs() < 1e-6);
        assert_eq!((k.cx, k.cy), (320.0, 240.0));
        assert!(
            orthonormality_error(v.camera.rotation) < 1e-12,
            "{}",
            v.name
        );
    }
    // The file's translation column is the camera centre (camera-to-world).
    let c = d.views[0].camera.center();
    assert!(
        (c - DVec3::new(1.973046, 1.125734, 0.309820)).length() < 1e-6,
        "{c}"
    );
    // The file's rotation columns are the camera axes in the world: its x axis is column 0.
    let x_axis = d.views[0].camera.rotation.transpose().x_axis;
    assert!((x_axis - DVec3::new(0.313181, -0.087391, -0.945665)).length() < 1e-5);

    let mut depths: Vec<f32> = Vec::new();
    for v in &d.views {
        let z = v.depth.as_ref().expect("every frame has a depth PNG");
        assert_eq!(z.len(), 640 * 480);
        assert!(
            !z.iter().any(|&m| (m - 65.535).abs() < 1e-4),
            "{}: 65535 must read as no depth",
            v.name
        );
        depths.extend(z.iter().copied().filter(|&m| m > 0.0));
    }
    depths.sort_by(f32::total_cmp);
    let median = depths[depths.len() / 2];
    assert!((1.0..6.0).contains(&median), "median depth {median} m");
    assert!(
        d.notes
            .iter()
            .any(|n| n.starts_with("orthonormalized 5 frame rotations")),
        "{:?}",
        d.notes
    );
}

#[test]
fn info_on_the_study_room_names_the_layout_and_the_corrected_rotations_once() {
    let text = crate::support::stdout_of(crate::support::topogs(["info"]).arg(studyroom()));
    assert!(text.contains("layout     3DMatch / 7-Scenes"), "{text}");
    assert!(
        text.contains("views      5") && text.contains("depth 5/5"),
        "{text}"
    );
    let notes: Vec<&str> = text
        .lines()
        .filter(|l| l.contains("orthonormalized"))
        .collect();
    assert_eq!(notes.len(), 1, "{text}");
    assert!(
        notes[0].starts_with("note       orthonormalized 5 frame rotations"),
        "{text}"
    );
}
