//! Datasets survive the trip to disk and back through every supported format: nerfstudio
//! transforms.json, COLMAP text and COLMAP binary give the same cameras and images.

use crate::support;

use std::fs;

use topogs::scene::{colmap, synthetic, Dataset};

fn assert_same_views(a: &Dataset, b: &Dataset) {
    assert_eq!(a.views.len(), b.views.len());
    for (va, vb) in a.views.iter().zip(&b.views) {
        assert_eq!(va.name, vb.name);
        let (ka, kb) = (va.camera.intrinsics, vb.camera.intrinsics);
        assert_eq!((ka.width, ka.height), (kb.width, kb.height));
        for (x, y) in [
            (ka.fx, kb.fx),
            (ka.fy, kb.fy),
            (ka.cx, kb.cx),
            (ka.cy, kb.cy),
        ] {
            assert!((x - y).abs() < 1e-6, "intrinsics differ: {x} vs {y}");
        }
        let (ma, mb) = (va.camera.world_to_camera(), vb.camera.world_to_camera());
        let err = (ma - mb)
            .to_cols_array()
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(err < 1e-6, "{}: pose differs by {err}", va.name);
        assert_eq!(
            va.image.as_raw(),
            vb.image.as_raw(),
            "{}: image differs",
            va.name
        );
    }
}

#[test]
fn a_generated_scene_loads_back_through_transforms_json() {
    let spec = support::small_spec("demo_room", 5, 96, 72);
    let d = synthetic::generate(&spec).unwrap();
    let dir = tempfile::tempdir().unwrap();
    d.save(dir.path()).unwrap();
    let back = Dataset::load(dir.path()).unwrap();
    assert_same_views(&d, &back);
    // Priors come back at their stored precision (depth in millimetres).
    for (va, vb) in d.views.iter().zip(&back.views) {
        let (da, db) = (va.depth.as_ref().unwrap(), vb.depth.as_ref().unwrap());
        assert!(da.iter().zip(db).all(|(x, y)| (x - y).abs() <= 0.0006));
        assert!(va.mask == vb.mask, "{}: mask differs", va.name);
        let (na, nb) = (va.normals.as_ref().unwrap(), vb.normals.as_ref().unwrap());
        let worst = na
            .iter()
            .zip(nb)
            .flat_map(|(a, b)| (0..3).map(move |k| (a[k] - b[k]).abs()))
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-6, "{}: normals differ by {worst}", va.name);
    }
    let (gt, gb) = (d.gt.as_ref().unwrap(), back.gt.as_ref().unwrap());
    assert!(
        gt.model == gb.model,
        "ground-truth model changed on the way through disk"
    );
    assert_eq!(gt.plane_ids, gb.plane_ids);
    assert_eq!(
        gt.mesh.as_ref().unwrap().triangles.len(),
        gb.mesh.as_ref().unwrap().triangles.len()
    );
}

#[test]
fn colmap_text_and_binary_give_the_same_cameras_and_images() {
    let spec = support::small_spec("l_room", 5, 96, 72);
    let dir = tempfile::tempdir().unwrap();
    synthetic::generate(&spec)
        .unwrap()
        .save(dir.path())
        .unwrap();
    let original = Dataset::load(dir.path()).unwrap();
    fs::remove_file(dir.path().join("transforms.json")).unwrap();
    let sparse = dir.path().join("sparse").join("0");

    colmap::write_text(&sparse, &original).unwrap();
    let from_text = Dataset::load(dir.path()).unwrap();
    assert_same_views(&original, &from_text);

    fs::remove_dir_all(&sparse).unwrap();
    colmap::write_binary(&sparse, &original).unwrap();
    let from_bin = Dataset::load(dir.path()).unwrap();
    assert_same_views(&original, &from_bin);
    assert!(
        from_bin.views[0].depth.is_some(),
        "priors are found by stem whatever the format"
    );
}

#[test]
fn generation_is_deterministic_for_a_seed() {
    let spec = support::small_spec("cluttered", 3, 64, 48);
    let a = synthetic::generate(&spec).unwrap();
    let b = synthetic::generate(&spec).unwrap();
    for (va, vb) in a.views.iter().zip(&b.views) {
        assert_eq!(va.image.as_raw(), vb.image.as_raw());
        assert_eq!(va.depth, vb.depth);
        assert_eq!(va.mask, vb.mask);
    }
}

fn orthonormality_error(r: glam::DMat3) -> f64 {
    topogs::scene::pose::orthonormality_error(r)
}

fn small_saved(views: usize) -> (tempfile::TempDir, Dataset) {
    let dir = tempfile::tempdir().unwrap();
    let d = synthetic::generate(&support::small_spec("demo_room", views, 32, 24)).unwrap();
    d.save(dir.path()).unwrap();
    (dir, d)
}

/// transforms.json with frame 1's rotation block scaled by `s`.
fn scale_nerfstudio_rotation(original: &str, s: f64) -> String {
    let mut v: serde_json::Value = serde_json::from_str(original).unwrap();
    for r in 0..3 {
        for c in 0..3 {
            let x = v["frames"][1]["transform_matrix"][r][c].as_f64().unwrap();
            v["frames"][1]["transform_matrix"][r][c] = (s * x).into();
        }
    }
    v.to_string()
}

#[test]
fn a_nerfstudio_rotation_rounded_by_2e_4_loads_exact_and_one_off_by_0_1_is_refused() {
    let (dir, _) = small_saved(2);
    let path = dir.path().join("transforms.json");
    let original = fs::read_to_string(&path).unwrap();
    // (sR)(sR)^T - I = (s^2 - 1) I.
    fs::write(
        &path,
        scale_nerfstudio_rotation(&original, (1.0 + 2e-4f64).sqrt()),
    )
    .unwrap();
    let d = Dataset::load(dir.path()).unwrap();
    assert!(orthonormality_error(d.views[1].camera.rotation) < 1e-12);
    assert!(
        d.notes
            .iter()
            .any(|n| n.starts_with("orthonormalized 1 frame rotation ") && n.contains("2.0e-4")),
        "{:?}",
        d.notes
    );
    fs::write(&path, scale_nerfstudio_rotation(&original, 1.1f64.sqrt())).unwrap();
    let e = Dataset::load(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("transforms.json: frame 1 (images/frame_0001.png)")
            && e.contains("not a rotation"),
        "{e}"
    );
}

#[test]
fn a_colmap_quaternion_rounded_by_2e_4_loads_exact_and_one_off_by_0_1_is_refused() {
    let (dir, original) = small_saved(2);
    fs::remove_file(dir.path().join("transforms.json")).unwrap();
    let sparse = dir.path().join("sparse").join("0");
    colmap::write_text(&sparse, &original).unwrap();
    let images = sparse.join("images.txt");
    let text = fs::read_to_string(&images).unwrap();
    // |R R^T - I| of a quaternion's matrix is |q|^4 - 1.
    let scaled = |by: f64| -> String {
        let s = (1.0 + by).powf(0.25);
        text.lines()
            .map(|l| {
                let f: Vec<&str> = l.split(' ').collect();
                if f.len() == 10 && f[0] == "2" {
                    let q: Vec<String> = f[1..5]
                        .iter()
                        .map(|x| format!("{:.17}", s * x.parse::<f64>().unwrap()))
                        .collect();
                    format!("2 {} {}", q.join(" "), f[5..].join(" "))
                } else {
                    l.to_string()
                }
            })
            .collect::<Vec<_>>()
            .join("\n")
    };
    fs::write(&images, scaled(2e-4)).unwrap();
    let d = Dataset::load(dir.path()).unwrap();
    assert!(orthonormality_error(d.views[1].camera.rotation) < 1e-12);
    assert!(
        d.notes.iter().any(|n| n.contains("2.0e-4")),
        "{:?}",
        d.notes
    );
    fs::write(&images, scaled(0.1)).unwrap();
    let e = Dataset::load(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("images.txt: image frame_0001.png") && e.contains("not a unit rotation"),
        "{e}"
    );
}

#[test]
fn nerfstudio_depth_unit_scale_factor_scales_png_depth_and_65535_is_no_depth() {
    let (dir, _) = small_saved(1);
    let depth = dir.path().join("depth/frame_0000.png");
    let mut px = vec![1000u16; 32 * 24];
    px[0] = 65535;
    topogs::io::write_gray16_png(&depth, 32, 24, &px).unwrap();
    let default = Dataset::load(dir.path()).unwrap();
    let z = default.views[0].depth.as_ref().unwrap();
    assert_eq!((z[0], z[1]), (0.0, 1.0));

    let path = dir.path().join("transforms.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(v["depth_unit_scale_factor"], 0.001, "written explicitly");
    v["depth_unit_scale_factor"] = 0.0002.into();
    fs::write(&path, v.to_string()).unwrap();
    let scaled = Dataset::load(dir.path()).unwrap();
    let z = scaled.views[0].depth.as_ref().unwrap();
    assert_eq!(z[0], 0.0);
    assert!((z[1] - 0.2).abs() < 1e-7, "{}", z[1]);

    v["depth_unit_scale_factor"] = (-1.0).into();
    fs::write(&path, v.to_string()).unwrap();
    let e = Dataset::load(dir.path()).unwrap_err().to_string();
    assert!(e.contains("depth_unit_scale_factor"), "{e}");
}
