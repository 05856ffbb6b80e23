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
