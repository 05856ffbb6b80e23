//! `topogs init`: what it writes (init.json in DESIGN section 4's shape, one overlay and one
//! label image per view, the GT report) and what it prints (timing, ground-truth summary).

use crate::support;

use serde_json::Value;

#[test]
fn init_on_the_demo_writes_init_json_overlays_and_a_ground_truth_report() {
    let out = tempfile::tempdir().expect("temp dir");
    let stdout = support::stdout_of(support::topogs(["init", "demo", "--out"]).arg(out.path()));
    println!("{stdout}");
    assert!(
        stdout.contains("init demo_room: 24/24 views") && stdout.contains(" s\n"),
        "{stdout}"
    );
    assert!(
        stdout.contains("ground truth: planes recovered"),
        "{stdout}"
    );

    let text = std::fs::read_to_string(out.path().join("init.json")).expect("init.json");
    let json: Value = serde_json::from_str(&text).expect("valid JSON");
    let planes = json["planes"].as_array().expect("planes");
    assert!(planes.len() >= 15);
    for key in ["id", "normal", "d", "views", "pixels"] {
        assert!(!planes[0][key].is_null(), "plane lacks {key}");
    }
    let adjacencies = json["adjacencies"].as_array().expect("adjacencies");
    assert!(!adjacencies.is_empty());
    let obs = &adjacencies[0]["observations"][0];
    for key in ["view", "boundary_px", "line_rms_px", "endpoints"] {
        assert!(!obs[key].is_null(), "observation lacks {key}");
    }
    assert_eq!(obs["endpoints"].as_array().map(Vec::len), Some(2));

    for i in [0, 23] {
        for dir in ["overlays", "labels"] {
            let png = out.path().join(dir).join(format!("frame_{i:04}.png"));
            let img = image::open(&png).unwrap_or_else(|e| panic!("{}: {e}", png.display()));
            assert_eq!((img.width(), img.height()), (320, 240));
        }
    }
    assert!(out.path().join("gt_report.json").exists());
}

#[test]
fn init_refuses_unknown_parameters_naming_the_file_and_field() {
    let out = tempfile::tempdir().expect("temp dir");
    let params = out.path().join("params.json");
    std::fs::write(&params, r#"{ "mean_shift_bandwith_deg": 10 }"#).expect("write");
    let stderr = support::stderr_of_failure(
        support::topogs(["init", "demo", "--out"])
            .arg(out.path())
            .arg("--params")
            .arg(&params),
    );
    assert!(
        stderr.contains("params.json") && stderr.contains("mean_shift_bandwith_deg"),
        "{stderr}"
    );
}

/// Built-in scene names are datasets wherever a dataset is taken, not only in `synth`
/// (issue 18: `topogs init demo_room` was refused).
#[test]
fn built_in_scene_names_open_in_init_and_info() {
    for name in ["demo_room", "l_room"] {
        let out = tempfile::tempdir().expect("temp dir");
        let stdout = support::stdout_of(support::topogs(["init", name, "--out"]).arg(out.path()));
        assert!(stdout.contains(&format!("init {name}: ")), "{stdout}");
        assert!(out.path().join("init.json").is_file());
        support::succeeds(&mut support::topogs(["info", name]));
    }
}

/// On a room with tracking error, init says how far the poses moved and, against the true
/// poses in gt/cameras.json, how far off they were and are; init.json keeps each view's
/// refined camera. `--no-pose-refine` leaves them, and says nothing of poses.
#[test]
fn init_reports_the_pose_corrections_and_no_pose_refine_turns_them_off() {
    let out = tempfile::tempdir().expect("temp dir");
    let data = out.path().join("room");
    support::succeeds(support::topogs(["synth", "tracked_room", "--out"]).arg(&data));
    assert!(
        data.join("gt/cameras.json").is_file(),
        "synth writes the true cameras"
    );
    let refined = out.path().join("refined");
    let stdout = support::stdout_of(
        support::topogs(["init"])
            .arg(&data)
            .arg("--out")
            .arg(&refined),
    );
    println!("{stdout}");
    assert!(
        stdout.contains("poses refined against the shared planes: 11 of 12 views moved"),
        "{stdout}"
    );
    assert!(stdout.contains("largest corrections: frame_"), "{stdout}");
    assert!(
        stdout.contains("ground truth: pose error (median over 11 views)"),
        "{stdout}"
    );
    let json: Value =
        serde_json::from_str(&std::fs::read_to_string(refined.join("init.json")).unwrap()).unwrap();
    let views = json["views"].as_array().expect("views");
    assert_eq!(views[0]["pose"]["status"], "reference");
    assert_eq!(views[1]["pose"]["status"], "refined");
    assert!(views[1]["pose"]["rotation_deg"].as_f64().unwrap() > 0.1);
    assert!(!views[1]["pose"]["camera"]["rotation"].is_null());

    let kept = out.path().join("kept");
    let stdout = support::stdout_of(
        support::topogs(["init", "--no-pose-refine"])
            .arg(&data)
            .arg("--out")
            .arg(&kept),
    );
    assert!(!stdout.contains("poses refined"), "{stdout}");
    let json: Value =
        serde_json::from_str(&std::fs::read_to_string(kept.join("init.json")).unwrap()).unwrap();
    assert!(json["views"][1]["pose"].is_null(), "no refinement, no pose");
}
