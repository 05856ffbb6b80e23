//! Issue 4's acceptance on the built-in synthetic scenes with their default prior noise: plane
//! recovery and accuracy, adjacency recall and precision against the ground truth (definitions
//! in `topogs::init::report::gt_report`), with the scenes' masks and with the built-in segmentation.

use std::sync::OnceLock;

use topogs::init::report::gt_report::{evaluate, GtCriteria, GtReport};
use topogs::init::{self, InitParams};
use topogs::scene::synthetic::{generate, SceneSpec};
use topogs::scene::Dataset;

/// Each scene is generated once per test binary and shared by its tests.
fn scene(name: &'static str) -> &'static Dataset {
    static SCENES: OnceLock<Vec<(&'static str, OnceLock<Dataset>)>> = OnceLock::new();
    let all = SCENES.get_or_init(|| {
        ["demo_room", "l_room", "cluttered"]
            .map(|n| (n, OnceLock::new()))
            .into()
    });
    let slot = &all
        .iter()
        .find(|(n, _)| *n == name)
        .expect("a built-in scene")
        .1;
    slot.get_or_init(|| {
        generate(&SceneSpec::builtin(name).expect("built-in scene")).expect("scene generates")
    })
}

fn report(ds: &Dataset, masks: bool) -> GtReport {
    let mut ds = ds.clone();
    if !masks {
        ds.views.iter_mut().for_each(|v| v.mask = None);
    }
    let t = std::time::Instant::now();
    let result = init::run(&ds, &InitParams::default(), &|_| {}).expect("init runs");
    let seconds = t.elapsed().as_secs_f64();
    let report = evaluate(
        &result,
        ds.gt.as_ref().expect("synthetic scenes have ground truth"),
        &GtCriteria::default(),
    );
    let how = if masks {
        "masks"
    } else {
        "built-in segmentation"
    };
    eprintln!("{} ({how}): {report}; init {seconds:.2} s", ds.name);
    eprintln!(
        "  missed planes {:?}, missed edges {:?}, false {:?}",
        report.missed_planes, report.missed_edges, report.false_adjacencies
    );
    report
}

fn assert_meets_issue_targets(r: &GtReport) {
    assert!(
        r.recovery >= 0.9,
        "recovered {}/{} GT planes",
        r.recovered,
        r.gt_planes
    );
    assert!(
        r.median_normal_error_deg <= 2.0,
        "median normal error {} deg",
        r.median_normal_error_deg
    );
    assert!(
        r.median_offset_error_m <= 0.03,
        "median offset error {} m",
        r.median_offset_error_m
    );
    assert!(
        r.recall >= 0.9,
        "adjacency recall {}/{}",
        r.gt_edges_found,
        r.gt_edges_visible
    );
    assert!(
        r.precision >= 0.8,
        "adjacency precision {}/{}",
        r.adjacencies_true,
        r.adjacencies
    );
}

fn assert_recall_without_masks(r: &GtReport) {
    assert!(
        r.recall >= 0.75,
        "adjacency recall without masks {}/{}",
        r.gt_edges_found,
        r.gt_edges_visible
    );
}

#[test]
fn demo_room_meets_the_recovery_and_adjacency_targets() {
    assert_meets_issue_targets(&report(scene("demo_room"), true));
}

#[test]
fn l_room_meets_the_recovery_and_adjacency_targets() {
    assert_meets_issue_targets(&report(scene("l_room"), true));
}

#[test]
fn cluttered_meets_the_recovery_and_adjacency_targets() {
    assert_meets_issue_targets(&report(scene("cluttered"), true));
}

#[test]
fn demo_room_without_masks_keeps_adjacency_recall() {
    assert_recall_without_masks(&report(scene("demo_room"), false));
}

#[test]
fn l_room_without_masks_keeps_adjacency_recall() {
    assert_recall_without_masks(&report(scene("l_room"), false));
}

#[test]
fn cluttered_without_masks_keeps_adjacency_recall() {
    assert_recall_without_masks(&report(scene("cluttered"), false));
}
