//! Small made-up 3DMatch / 7-Scenes folders, each breaking or exercising one rule.

use std::fs;
use std::path::Path;

use glam::{DMat3, DVec3};

use crate::scene::pose::orthonormality_error;
use crate::scene::Dataset;

const K_TEXT: &str = "10 0 4\n0 10 3\n0 0 1\n";

/// A 4x4 camera-to-world pose text, tab-separated with trailing blanks as 3DMatch writes it.
fn pose_text(r: DMat3, c: DVec3) -> String {
    let rows = r.transpose().to_cols_array_2d();
    let mut s = String::new();
    for (i, row) in rows.iter().enumerate() {
        s += &format!(
            " {:.8e}\t {:.8e}\t {:.8e}\t {:.8e}\t \n",
            row[0], row[1], row[2], c[i]
        );
    }
    s + " 0\t 0\t 0\t 1\t \n"
}

fn frame(dir: &Path, stem: &str, size: (u32, u32), pose: &str, depth: Option<&[u16]>) {
    fs::create_dir_all(dir).unwrap();
    let (w, h) = size;
    let rgb = vec![90u8; (w * h * 3) as usize];
    crate::io::write_rgb8_png(&dir.join(format!("{stem}.color.png")), w, h, &rgb).unwrap();
    fs::write(dir.join(format!("{stem}.pose.txt")), pose).unwrap();
    if let Some(d) = depth {
        crate::io::write_gray16_png(&dir.join(format!("{stem}.depth.png")), w, h, d).unwrap();
    }
}

fn identity_at(x: f64) -> String {
    pose_text(DMat3::IDENTITY, DVec3::new(x, 0.5, 1.0))
}

#[test]
fn seq_subfolders_are_concatenated_in_order_with_prefixed_names() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    fs::write(root.join("camera-intrinsics.txt"), K_TEXT).unwrap();
    frame(
        &root.join("seq-02"),
        "frame-000000",
        (8, 6),
        &identity_at(2.0),
        None,
    );
    frame(
        &root.join("seq-01"),
        "frame-000001",
        (8, 6),
        &identity_at(1.0),
        None,
    );
    frame(
        &root.join("seq-01"),
        "frame-000000",
        (8, 6),
        &identity_at(0.0),
        None,
    );
    // 7-Scenes-style JPEG colour reads like PNG.
    let seq2 = root.join("seq-02");
    image::RgbImage::from_pixel(8, 6, image::Rgb([90, 90, 90]))
        .save(seq2.join("frame-000000.color.jpg"))
        .unwrap();
    fs::remove_file(seq2.join("frame-000000.color.png")).unwrap();
    let d = Dataset::load(root).unwrap();
    assert_eq!(
        d.views[2].image_path,
        Some(seq2.join("frame-000000.color.jpg"))
    );
    let names: Vec<&str> = d.views.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "seq-01_frame-000000",
            "seq-01_frame-000001",
            "seq-02_frame-000000"
        ]
    );
    for (v, x) in d.views.iter().zip([0.0, 1.0, 2.0]) {
        assert!((v.camera.center() - DVec3::new(x, 0.5, 1.0)).length() < 1e-12);
        assert_eq!(v.camera.intrinsics.fx, 10.0);
    }
    assert!(d.notes.is_empty(), "{:?}", d.notes);
}

#[test]
fn depth_65535_and_0_are_no_depth_and_the_rest_millimetres() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("camera-intrinsics.txt"), K_TEXT).unwrap();
    let mut depth = vec![1500u16; 48];
    depth[0] = 65535;
    depth[1] = 0;
    frame(
        dir.path(),
        "frame-000000",
        (8, 6),
        &identity_at(0.0),
        Some(&depth),
    );
    let d = Dataset::load(dir.path()).unwrap();
    let z = d.views[0].depth.as_ref().unwrap();
    assert_eq!(z[0], 0.0);
    assert_eq!(z[1], 0.0);
    assert!((z[2] - 1.5).abs() < 1e-6);
}

#[test]
fn a_malformed_pose_names_the_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("camera-intrinsics.txt"), K_TEXT).unwrap();
    frame(dir.path(), "frame-000000", (8, 6), &identity_at(0.0), None);
    frame(
        dir.path(),
        "frame-000003",
        (8, 6),
        "1 0 0 0\n0 1 0\n0 0 1 0\n0 0 0 1\n",
        None,
    );
    let e = Dataset::load(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("frame-000003.pose.txt") && e.contains("line 2") && e.contains("found 3"),
        "{e}"
    );
}

#[test]
fn lost_tracking_frames_are_skipped_and_named_in_a_note() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("camera-intrinsics.txt"), K_TEXT).unwrap();
    frame(dir.path(), "frame-000000", (8, 6), &identity_at(0.0), None);
    let lost = "-inf -inf -inf -inf\n-inf -inf -inf -inf\n-inf -inf -inf -inf\n0 0 0 1\n";
    frame(dir.path(), "frame-000001", (8, 6), lost, None);
    frame(
        dir.path(),
        "frame-000002",
        (8, 6),
        &"0 0 0 0\n".repeat(4),
        None,
    );
    let d = Dataset::load(dir.path()).unwrap();
    assert_eq!(d.views.len(), 1);
    assert_eq!(d.notes.len(), 1, "{:?}", d.notes);
    assert!(
        d.notes[0].contains("skipped 2 frames")
            && d.notes[0].contains("frame-000001, frame-000002"),
        "{:?}",
        d.notes
    );
}

#[test]
fn missing_intrinsics_take_the_7_scenes_default_at_640x480_only() {
    let dir = tempfile::tempdir().unwrap();
    frame(
        dir.path(),
        "frame-000000",
        (640, 480),
        &identity_at(0.0),
        None,
    );
    let d = Dataset::load(dir.path()).unwrap();
    let k = d.views[0].camera.intrinsics;
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (585.0, 585.0, 320.0, 240.0));
    assert!(
        d.notes.iter().any(|n| n.contains("7-Scenes default")),
        "{:?}",
        d.notes
    );

    let other = tempfile::tempdir().unwrap();
    frame(
        other.path(),
        "frame-000000",
        (8, 6),
        &identity_at(0.0),
        None,
    );
    let e = Dataset::load(other.path()).unwrap_err().to_string();
    assert!(
        e.contains("camera-intrinsics.txt") && e.contains("8x6"),
        "{e}"
    );
}

#[test]
fn a_rounded_rotation_is_made_exact_and_a_wrong_one_refused_naming_the_frame() {
    let r = DMat3::from_euler(glam::EulerRot::ZYX, 0.4, 0.1, -0.2);
    // (sR)(sR)^T - I = (s^2 - 1) I: a rotation rounded by |R R^T - I| = 2e-4.
    let rounded = r * (1.0 + 2e-4f64).sqrt();
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("camera-intrinsics.txt"), K_TEXT).unwrap();
    let c = DVec3::new(1.0, 2.0, 3.0);
    frame(
        dir.path(),
        "frame-000000",
        (8, 6),
        &pose_text(rounded, c),
        None,
    );
    let d = Dataset::load(dir.path()).unwrap();
    let cam = d.views[0].camera;
    assert!(orthonormality_error(cam.rotation) < 1e-12);
    assert!((cam.center() - c).length() < 1e-9);
    assert!(
        d.notes
            .iter()
            .any(|n| n.contains("orthonormalized 1 frame rotation") && n.contains("2.0e-4")),
        "{:?}",
        d.notes
    );

    let wrong = r * 1.1f64.sqrt();
    frame(
        dir.path(),
        "frame-000003",
        (8, 6),
        &pose_text(wrong, c),
        None,
    );
    let e = Dataset::load(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("frame-000003.pose.txt") && e.contains("not a rotation"),
        "{e}"
    );
}

#[test]
fn an_8_bit_depth_png_is_refused_with_how_to_convert_it() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("camera-intrinsics.txt"), K_TEXT).unwrap();
    frame(dir.path(), "frame-000000", (8, 6), &identity_at(0.0), None);
    image::GrayImage::new(8, 6)
        .save(dir.path().join("frame-000000.depth.png"))
        .unwrap();
    let e = Dataset::load(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("frame-000000.depth.png") && e.contains("8-bit") && e.contains("16-bit"),
        "{e}"
    );
}

#[test]
fn a_depth_of_another_size_names_the_depth_file() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("camera-intrinsics.txt"), K_TEXT).unwrap();
    frame(dir.path(), "frame-000000", (8, 6), &identity_at(0.0), None);
    crate::io::write_gray16_png(&dir.path().join("frame-000000.depth.png"), 4, 3, &[1; 12])
        .unwrap();
    let e = Dataset::load(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("frame-000000.depth.png") && e.contains("4x3"),
        "{e}"
    );
}
