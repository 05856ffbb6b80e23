//! Issue 4's acceptance on the built-in synthetic scenes with their default prior noise: plane
//! recovery and accuracy, adjacency recall and precision against the ground truth.

use topogs::init::gt_report::{evaluate, GtCriteria, GtReport};
use topogs::init::{self, InitParams, InitResult};
use topogs::scene::synthetic::{generate, SceneSpec};
use topogs::scene::Dataset;

fn scene(name: &str) -> Dataset {
    generate(&SceneSpec::builtin(name).expect("built-in scene")).expect("scene generates")
}

fn init_and_report(ds: &Dataset) -> (InitResult, GtReport) {
    let t = std::time::Instant::now();
    let result = init::run(ds, &InitParams::default(), &|_| {}).expect("init runs");
    let report = evaluate(
        &result,
        ds.gt.as_ref().expect("synthetic scenes have ground truth"),
        &GtCriteria::default(),
    );
    eprintln!(
        "{}: {report} in {:.2} s",
        ds.name,
        t.elapsed().as_secs_f64()
    );
    eprintln!(
        "  missed planes {:?}, missed edges {:?}, false {:?}",
        report.missed_planes, report.missed_edges, report.false_adjacencies
    );
    (result, report)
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

#[test]
fn demo_room_meets_the_recovery_and_adjacency_targets() {
    let (_, r) = init_and_report(&scene("demo_room"));
    assert_meets_issue_targets(&r);
}

#[test]
fn l_room_meets_the_recovery_and_adjacency_targets() {
    let (_, r) = init_and_report(&scene("l_room"));
    assert_meets_issue_targets(&r);
}

#[test]
fn cluttered_meets_the_recovery_and_adjacency_targets() {
    let (_, r) = init_and_report(&scene("cluttered"));
    assert_meets_issue_targets(&r);
}
