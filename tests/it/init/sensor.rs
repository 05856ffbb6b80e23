//! Initialization on structured-light sensor depth with no normal prior and no masks (the
//! real-captures issue): the built-in `sensor_room` and the demo room's layout re-shot with
//! the sensor model at 640x480. Targets against the ground truth the views observe: at least
//! 85% of the planes within 5 degrees and 5 cm, adjacency recall at least 75% and precision
//! at least 90% (definitions in `topogs::init::report::gt_report`).

use topogs::init::report::gt_report::{evaluate, GtCriteria, GtReport};
use topogs::init::{self, InitParams};
use topogs::scene::synthetic::{generate, SceneSpec};

fn report(spec: &SceneSpec) -> GtReport {
    assert_eq!(spec.priors.depth_model, "sensor");
    let ds = generate(spec).expect("scene generates");
    assert!(
        ds.views
            .iter()
            .all(|v| v.normals.is_none() && v.mask.is_none()),
        "sensor scenes come without normals and masks"
    );
    let t = std::time::Instant::now();
    let result = init::run(&ds, &InitParams::default(), &|_| {}).expect("init runs");
    let seconds = t.elapsed().as_secs_f64();
    let quality = init::report::quality::measure(&result, &ds);
    let report = evaluate(
        &result,
        ds.gt.as_ref().expect("ground truth"),
        &GtCriteria::default(),
    );
    eprintln!("{}: {report}; {quality}; init {seconds:.2} s", ds.name);
    eprintln!(
        "  missed planes {:?}, missed edges {:?}, false {:?}",
        report.missed_planes, report.missed_edges, report.false_adjacencies
    );
    assert!(
        quality.median_coverage >= 0.9,
        "planes cover only {:.0}% of the depth pixels",
        100.0 * quality.median_coverage
    );
    report
}

fn assert_targets(r: &GtReport) {
    assert!(
        r.recovery >= 0.85,
        "recovered {}/{} GT planes within 5 deg and 5 cm",
        r.recovered,
        r.gt_planes
    );
    assert!(
        r.recall >= 0.75,
        "adjacency recall {}/{}",
        r.gt_edges_found,
        r.gt_edges_visible
    );
    assert!(
        r.precision >= 0.9,
        "adjacency precision {}/{}",
        r.adjacencies_true,
        r.adjacencies
    );
}

#[test]
fn sensor_room_meets_the_recovery_and_adjacency_targets() {
    let spec = SceneSpec::builtin("sensor_room").expect("built-in scene");
    assert_targets(&report(&spec));
}

#[test]
fn the_demo_layout_shot_with_the_sensor_model_meets_the_targets() {
    let mut spec = SceneSpec::builtin("demo_room").expect("built-in scene");
    let sensor = SceneSpec::builtin("sensor_room").expect("built-in scene");
    spec.name = "demo_room_sensor".into();
    spec.priors = sensor.priors.clone();
    spec.cameras.width = sensor.cameras.width;
    spec.cameras.height = sensor.cameras.height;
    spec.cameras.fov_deg = sensor.cameras.fov_deg;
    assert_targets(&report(&spec));
}
