//! `topogs render`: the PNG and .npy outputs agree with the library's render, and a malformed
//! camera file or PLY stops it with a one-line error naming the file.

use crate::support::raster as raster_common;

use raster_common::*;
use std::path::Path;
use topogs::splat::ply::write_ply;
use topogs::splat::{GaussianBuffers, Rasterizer, RenderOptions};

fn camera_json(cam: &topogs::scene::Camera) -> String {
    let k = &cam.intrinsics;
    let m = cam.world_to_camera().transpose().to_cols_array_2d();
    format!(
        r#"{{"width": {}, "height": {}, "fx": {}, "fy": {}, "cx": {}, "cy": {}, "world_to_camera": {:?}}}"#,
        k.width, k.height, k.fx, k.fy, k.cx, k.cy, m
    )
}

fn topogs(args: &[&Path]) -> (bool, String) {
    let mut c = crate::support::topogs(["render"]);
    for (flag, v) in [
        "--ply",
        "--camera",
        "--out",
        "--rgb-npy",
        "--depth-npy",
        "--normal-npy",
        "--alpha-npy",
    ]
    .iter()
    .zip(args)
    {
        c.arg(flag).arg(v);
    }
    let out = c.output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

#[test]
fn render_writes_the_png_and_float_images_of_the_library_render() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (g, cam) = random_scene(1500, 83, 61, 2, 21);
    write_ply(&d.join("g.ply"), &g, &[]).unwrap();
    std::fs::write(d.join("cam.json"), camera_json(&cam)).unwrap();
    let paths = [
        "g.ply",
        "cam.json",
        "img.png",
        "rgb.npy",
        "depth.npy",
        "normal.npy",
        "alpha.npy",
    ]
    .map(|p| d.join(p));
    let refs: Vec<&Path> = paths.iter().map(|p| p.as_path()).collect();
    let (ok, err) = topogs(&refs);
    assert!(ok, "{err}");

    let ctx = gpu();
    let want = Rasterizer::new(&ctx)
        .forward(
            &GaussianBuffers::upload(&ctx, &g),
            &cam,
            &RenderOptions {
                sh_degree: 2,
                ..Default::default()
            },
        )
        .unwrap()
        .read(&ctx)
        .unwrap();
    let npy = |p: &str| topogs::io::read_npy_f32(&d.join(p)).unwrap();
    let rgb = npy("rgb.npy");
    assert_eq!(rgb.shape, vec![61, 83, 3]);
    assert_eq!(rgb.data, want.rgb);
    assert_eq!(npy("depth.npy").data, want.depth);
    assert_eq!(npy("normal.npy").data, want.normal);
    assert_eq!(npy("alpha.npy").shape, vec![61, 83, 1]);
    let png = topogs::io::read_rgb8(&d.join("img.png")).unwrap();
    assert_eq!((png.width(), png.height()), (83, 61));
    for (p, v) in png.as_raw().iter().zip(&want.rgb) {
        assert_eq!(*p, (v.clamp(0.0, 1.0) * 255.0).round() as u8);
    }
}

#[test]
fn malformed_camera_json_gives_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (g, cam) = random_scene(10, 32, 32, 0, 22);
    write_ply(&d.join("g.ply"), &g, &[]).unwrap();
    let good = camera_json(&cam);
    let cases = [
        ("syntax.json", "{\"width\": 32,".to_string(), "malformed JSON"),
        ("missing.json", good.replace("\"fx\"", "\"focal\""), "fx"),
        ("rows.json", r#"{"width": 32, "height": 32, "fx": 30, "fy": 30, "cx": 16, "cy": 16, "world_to_camera": [[1,0,0,0],[0,1,0,0],[0,0,1,0]]}"#.to_string(), "4x4"),
        ("rotation.json", r#"{"width": 32, "height": 32, "fx": 30, "fy": 30, "cx": 16, "cy": 16, "world_to_camera": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#.to_string(), "not a rotation"),
        ("nan.json", good.replace("\"fx\": ", "\"fx\": NaN, \"x\": "), "NaN"),
        ("focal.json", r#"{"width": 32, "height": 32, "fx": -30, "fy": 30, "cx": 16, "cy": 16, "world_to_camera": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#.to_string(), "positive focal"),
    ];
    for (name, text, needle) in cases {
        std::fs::write(d.join(name), text).unwrap();
        let (ok, err) = topogs(&[&d.join("g.ply"), &d.join(name), &d.join("o.png")]);
        assert!(!ok, "{name} was accepted");
        assert!(
            err.starts_with("error: ") && err.trim().lines().count() == 1,
            "{name}: {err}"
        );
        assert!(err.contains(name) && err.contains(needle), "{name}: {err}");
    }
    assert!(!d.join("o.png").exists());
}

#[test]
fn malformed_ply_gives_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (_, cam) = random_scene(10, 32, 32, 0, 23);
    std::fs::write(d.join("cam.json"), camera_json(&cam)).unwrap();
    std::fs::write(
        d.join("bad.ply"),
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n1\n",
    )
    .unwrap();
    let (ok, err) = topogs(&[&d.join("bad.ply"), &d.join("cam.json"), &d.join("o.png")]);
    assert!(!ok);
    assert!(
        err.contains("bad.ply") && err.contains("missing vertex property"),
        "{err}"
    );
}

#[test]
fn a_dataset_view_is_the_same_camera_as_its_camera_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ds = topogs::scene::Dataset::open("demo").unwrap();
    let cam = ds.views[2].camera;
    let (g, _) = random_scene(800, 32, 24, 1, 5);
    write_ply(&d.join("g.ply"), &g, &[]).unwrap();
    std::fs::write(d.join("cam.json"), camera_json(&cam)).unwrap();
    let run = |extra: &[&str], out: &str| {
        let o = crate::support::topogs(["render", "--ply"])
            .arg(d.join("g.ply"))
            .args(extra)
            .arg("--out")
            .arg(d.join(out))
            .output()
            .unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    let cam_file = d.join("cam.json");
    let (ok, e) = run(&["--camera", cam_file.to_str().unwrap()], "a.png");
    assert!(ok, "{e}");
    let (ok, e) = run(&["--dataset", "demo", "--view", "2"], "b.png");
    assert!(ok, "{e}");
    let (a, b) = (
        image::open(d.join("a.png")).unwrap(),
        image::open(d.join("b.png")).unwrap(),
    );
    assert_eq!(a.as_bytes(), b.as_bytes());
    let (ok, e) = run(&["--dataset", "demo", "--view", "99"], "c.png");
    assert!(!ok);
    assert!(e.contains("no view 99") && e.contains("24 views"), "{e}");
}
