//! How initialization treats the priors it is given: masks that merge walls, views without
//! usable depth, and datasets without any depth prior (no masks at all: `init_scenes`).

use std::collections::BTreeMap;

use topogs::init::{self, InitError, InitParams};
use topogs::scene::synthetic::{generate, SceneSpec};
use topogs::scene::Dataset;

fn demo_room() -> Dataset {
    generate(&SceneSpec::builtin("demo_room").expect("built in")).expect("generates")
}

#[test]
fn walls_that_share_one_mask_come_out_as_separate_planes() {
    let spec = SceneSpec::builtin("demo_room").expect("built in");
    assert!(
        spec.priors.merge_walls_in_masks,
        "the demo room is the scene with merged wall masks"
    );
    let ds = generate(&spec).expect("generates");
    let gt = ds.gt.as_ref().expect("ground truth");
    let result = init::run(&ds, &InitParams::default(), &|_| {}).expect("init runs");

    // Walls are the GT planes that meet the ceiling.
    let ceiling = gt
        .model
        .planes
        .iter()
        .find(|p| p.plane.normal[2] < -0.99)
        .expect("a ceiling")
        .id;
    let walls: Vec<usize> = gt
        .model
        .edges
        .iter()
        .filter(|e| e.planes.contains(&ceiling))
        .map(|e| {
            if e.planes[0] == ceiling {
                e.planes[1]
            } else {
                e.planes[0]
            }
        })
        .collect();
    assert!(walls.len() >= 4);

    // Pixels of each wall per global plane, over all views.
    let mut votes: BTreeMap<usize, BTreeMap<usize, usize>> = BTreeMap::new();
    for (v, ids) in gt.plane_ids.iter().enumerate() {
        let ids = ids.as_ref().expect("plane ids");
        for (p, g) in result.views[v].plane_labels().into_iter().enumerate() {
            if g >= 0 && walls.contains(&(ids[p] as usize)) && ids[p] >= 0 {
                *votes
                    .entry(g as usize)
                    .or_default()
                    .entry(ids[p] as usize)
                    .or_default() += 1;
            }
        }
    }
    for (g, by_wall) in &votes {
        let total: usize = by_wall.values().sum();
        let walls_held = by_wall
            .values()
            .filter(|&&c| c as f64 >= 0.05 * total as f64)
            .count();
        assert_eq!(
            walls_held, 1,
            "global plane {g} holds several walls: {by_wall:?}"
        );
    }
    for &wall in &walls {
        let p = &gt.model.planes[wall];
        let n = p.plane.normal;
        let found = result.planes.iter().any(|g| {
            let m = g.plane.normal;
            m.dot(n) > 5f64.to_radians().cos() && (g.plane.d - p.plane.d).abs() < 0.05
        });
        assert!(
            found,
            "wall {wall} (n {:?}, d {}) has no global plane",
            p.plane.normal, p.plane.d
        );
    }
}

#[test]
fn a_view_without_depth_or_with_all_zero_depth_is_skipped_with_a_warning() {
    let mut ds = demo_room();
    ds.views[0].depth = None;
    let n = ds.views[1].depth.as_ref().expect("depth").len();
    ds.views[1].depth = Some(vec![0.0; n]);
    let result = init::run(&ds, &InitParams::default(), &|_| {}).expect("init runs");
    assert_eq!(result.warnings.len(), 2, "{:?}", result.warnings);
    assert!(
        result.warnings[0].contains(&ds.views[0].name)
            && result.warnings[0].contains("no depth prior")
    );
    assert!(
        result.warnings[1].contains(&ds.views[1].name) && result.warnings[1].contains("all zero")
    );
    assert!(result.views[0].skipped.is_some() && result.views[1].skipped.is_some());
    assert!(result.views[0].labels.is_empty() && result.views[0].observations.is_empty());
    assert!(result.views[2].skipped.is_none() && !result.views[2].regions.is_empty());
    assert!(result
        .planes
        .iter()
        .all(|p| !p.views.contains(&0) && !p.views.contains(&1)));
}

#[test]
fn a_dataset_without_depth_priors_is_refused_naming_the_priors_and_their_layout() {
    let mut ds = demo_room();
    for v in &mut ds.views {
        v.depth = None;
    }
    let err = init::run(&ds, &InitParams::default(), &|_| {}).expect_err("no depth, no init");
    assert!(matches!(err, InitError::NoDepthPriors { .. }));
    let msg = err.to_string();
    for needed in [
        "depth/<stem>.png",
        "millimetres",
        "depth/<stem>.npy",
        "metres",
        "normals/",
        "masks/",
    ] {
        assert!(msg.contains(needed), "message lacks '{needed}': {msg}");
    }
}

#[test]
fn progress_reaches_every_view_in_both_per_view_stages() {
    use std::sync::Mutex;
    let ds = demo_room();
    let seen = Mutex::new(Vec::new());
    init::run(&ds, &InitParams::default(), &|p| {
        seen.lock().expect("lock").push(p)
    })
    .expect("init runs");
    let seen = seen.into_inner().expect("lock");
    let last = |s| seen.iter().filter(|p| p.stage == s).map(|p| p.done).max();
    assert_eq!(last(init::InitStage::Views), Some(ds.views.len()));
    assert_eq!(last(init::InitStage::Adjacency), Some(ds.views.len()));
    assert_eq!(last(init::InitStage::Associate), Some(1));
}
