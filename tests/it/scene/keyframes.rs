//! A long continuous capture (the `video` camera layout) reduced to keyframes: consecutive
//! frames turn by a few degrees, as an RGB-D sequence's do; selection keeps far fewer views,
//! spread over the whole sequence, and the dataset's ground truth follows the views kept.

use topogs::scene::keyframes::KeyframeRule;
use topogs::scene::synthetic::{self, SceneSpec};

fn video_room(views: usize) -> topogs::scene::Dataset {
    let mut spec = SceneSpec::resolve("random:10").unwrap();
    spec.cameras.layout = "video".into();
    spec.cameras.count = views;
    spec.cameras.width = 64;
    spec.cameras.height = 48;
    synthetic::generate(&spec).unwrap()
}

#[test]
fn a_video_capture_turns_smoothly_and_keyframes_keep_a_spread_few() {
    let mut ds = video_room(120);
    assert!(ds.views.len() >= 110, "{} views", ds.views.len());
    let forward = |c: &topogs::scene::Camera| c.rotation.row(2);
    let turns: Vec<f64> = ds
        .views
        .windows(2)
        .map(|w| {
            let d = forward(&w[0].camera).dot(forward(&w[1].camera));
            d.clamp(-1.0, 1.0).acos().to_degrees()
        })
        .collect();
    let largest = turns.iter().copied().fold(0.0, f64::max);
    assert!(
        largest < 20.0,
        "a frame turns {largest:.1} deg from the last"
    );
    let n = ds.views.len();
    let names: Vec<String> = ds.views.iter().map(|v| v.name.clone()).collect();
    let sel = ds.select_keyframes(KeyframeRule::MinOverlap(0.6));
    let kept = &sel.view_from_keyframe;
    assert!(
        kept.len() >= 4 && kept.len() * 3 < n,
        "{} of {n} kept",
        kept.len()
    );
    assert!(
        kept.last().is_some_and(|&l| l > n * 3 / 4),
        "the keyframes reach the end of the sequence: {kept:?}"
    );
    assert!(
        sel.median_overlap < 0.6 && sel.median_overlap > 0.2,
        "{sel:?}"
    );
    // The dataset holds the kept views, in order, with their ground truth.
    assert_eq!(ds.views.len(), kept.len());
    for (view, &k) in ds.views.iter().zip(kept) {
        assert_eq!(view.name, names[k]);
    }
    let gt = ds.gt.as_ref().unwrap();
    assert_eq!(gt.plane_ids.len(), kept.len());
    assert!(ds.notes.iter().any(|l| l.starts_with("keyframes: ")));
    // A count is met without going over.
    let mut ds = video_room(120);
    let sel = ds.select_keyframes(KeyframeRule::Count(10));
    assert!((7..=10).contains(&sel.view_from_keyframe.len()), "{sel:?}");
}
