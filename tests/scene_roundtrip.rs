//! Datasets survive the trip to disk and back through every supported format: nerfstudio
//! transforms.json, COLMAP text and COLMAP binary give the same cameras and images.

mod common;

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
    let spec = common::small_spec("demo_room", 5, 96, 72);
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
    let spec = common::small_spec("l_room", 5, 96, 72);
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
    let spec = common::small_spec("cluttered", 3, 64, 48);
    let a = synthetic::generate(&spec).unwrap();
    let b = synthetic::generate(&spec).unwrap();
    for (va, vb) in a.views.iter().zip(&b.views) {
        assert_eq!(va.image.as_raw(), vb.image.as_raw());
        assert_eq!(va.depth, vb.depth);
        assert_eq!(va.mask, vb.mask);
    }
}
