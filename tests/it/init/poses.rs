//! Pose refinement against the planes (the real-captures issue, second step): the built-in
//! `tracked_room`, whose dataset poses carry about a degree and 3 cm of tracking error while
//! its images are rendered from the true ones (kept in `gt/cameras.json`). Refinement must
//! bring the poses back to within 0.2 degrees and 5 mm (median over the views), and the
//! planes' offset error to within 2 mm of what the same room gives with exact poses (which is
//! 0.3 mm: the 20% of it is below what this depth can tell, see the closing note) and
//! a fifth or less of what it is unrefined.

use topogs::init::report::gt_report::{evaluate, pose_errors, GtCriteria};
use topogs::init::{self, InitParams, PoseStatus};
use topogs::scene::synthetic::{generate, SceneSpec};
use topogs::scene::Camera;

#[test]
fn tracked_rooms_poses_are_recovered_and_its_planes_are_as_good_as_with_exact_poses() {
    let spec = SceneSpec::builtin("tracked_room").expect("built in");
    let ds = generate(&spec).expect("generates");
    let gt = ds.gt.as_ref().expect("ground truth");
    let truth = gt
        .cameras
        .clone()
        .expect("a room with pose noise keeps the true cameras");
    let given: Vec<Camera> = ds.views.iter().map(|v| v.camera).collect();

    let refined = init::run(&ds, &InitParams::default(), &|_| {}).expect("init runs");
    let errors = pose_errors(&refined, &given, &truth);
    eprintln!("tracked_room: {errors}");
    assert!(
        errors.median_rotation_deg_before > 0.7 && errors.median_translation_m_before > 0.02,
        "the room's poses are off as the spec says: {errors}"
    );
    assert!(
        errors.median_rotation_deg_after <= 0.2 && errors.median_translation_m_after <= 0.005,
        "{errors}"
    );
    let kept: Vec<_> = refined
        .views
        .iter()
        .filter(|v| {
            matches!(
                v.pose.as_ref().map(|p| &p.status),
                Some(PoseStatus::Kept(_))
            )
        })
        .map(|v| v.name.clone())
        .collect();
    assert!(kept.is_empty(), "views left unrefined: {kept:?}");

    // The same room with exact poses, refined as a user would get it.
    let mut exact = spec.clone();
    exact.priors.pose_noise_deg = 0.0;
    exact.priors.pose_noise_m = 0.0;
    let exact_ds = generate(&exact).expect("generates");
    assert_eq!(
        exact_ds.views.iter().map(|v| v.camera).collect::<Vec<_>>(),
        truth,
        "the exact room is the same room"
    );
    let exact_init = init::run(&exact_ds, &InitParams::default(), &|_| {}).expect("init runs");
    let criteria = GtCriteria::default();
    let with_noise = evaluate(&refined, gt, &criteria);
    let with_exact = evaluate(&exact_init, exact_ds.gt.as_ref().unwrap(), &criteria);
    let unrefined = {
        let mut p = InitParams::default();
        p.pose_refine.enabled = false;
        evaluate(&init::run(&ds, &p, &|_| {}).unwrap(), gt, &criteria)
    };
    eprintln!(
        "median plane offset error: {:.2} mm refined, {:.2} mm unrefined, {:.2} mm with exact poses",
        1000.0 * with_noise.median_offset_error_m,
        1000.0 * unrefined.median_offset_error_m,
        1000.0 * with_exact.median_offset_error_m
    );
    assert!(
        with_noise.median_offset_error_m <= with_exact.median_offset_error_m + 0.002
            && 5.0 * with_noise.median_offset_error_m <= unrefined.median_offset_error_m,
        "offset error {:.4} m refined, {:.4} m unrefined, {:.4} m with exact poses",
        with_noise.median_offset_error_m,
        unrefined.median_offset_error_m,
        with_exact.median_offset_error_m
    );
    assert!(
        with_noise.recovery >= with_exact.recovery,
        "{with_noise} / {with_exact}"
    );
}

#[test]
fn no_pose_refine_leaves_every_camera_as_the_dataset_gave_it() {
    let mut spec = SceneSpec::builtin("tracked_room").expect("built in");
    spec.cameras.count = 4;
    let mut ds = generate(&spec).expect("generates");
    let given: Vec<Camera> = ds.views.iter().map(|v| v.camera).collect();
    let mut p = InitParams::default();
    p.pose_refine.enabled = false;
    let r = init::run(&ds, &p, &|_| {}).expect("init runs");
    assert!(r.views.iter().all(|v| v.pose.is_none()));
    r.apply_poses(&mut ds);
    assert_eq!(ds.views.iter().map(|v| v.camera).collect::<Vec<_>>(), given);

    let r = init::run(&ds, &InitParams::default(), &|_| {}).expect("init runs");
    r.apply_poses(&mut ds);
    let moved = ds
        .views
        .iter()
        .zip(&given)
        .filter(|(v, g)| v.camera != **g)
        .count();
    assert!(
        moved >= 1,
        "refinement moved no view of a room with pose noise"
    );
    assert_eq!(
        ds.views[0].camera, given[0],
        "the reference view holds the world"
    );
}
