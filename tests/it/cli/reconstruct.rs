//! `topogs reconstruct` end to end from a dataset folder, as a user runs it: it writes the
//! Gaussians, a checkpoint, the report and the assembled model, and `topogs assemble` and
//! `topogs render` read what it wrote. A small room (4 views at 96x72, a few iterations).

use crate::support;

use std::path::Path;

fn topogs(args: &[&str]) -> std::process::Output {
    support::succeeds(&mut support::topogs(args))
}

fn dataset(dir: &Path) -> String {
    let spec = support::small_spec("demo_room", 4, 96, 72);
    let spec_path = dir.join("spec.json");
    std::fs::write(&spec_path, serde_json::to_string(&spec).unwrap()).unwrap();
    let data = dir.join("data");
    topogs(&[
        "synth",
        spec_path.to_str().unwrap(),
        "--out",
        data.to_str().unwrap(),
    ]);
    data.to_str().unwrap().to_string()
}

#[test]
fn reconstruct_writes_gaussians_checkpoint_report_and_model_that_other_commands_read() {
    let dir = tempfile::tempdir().unwrap();
    let data = dataset(dir.path());
    let out = dir.path().join("out");
    let o = out.to_str().unwrap();
    let run = topogs(&[
        "reconstruct",
        &data,
        "--out",
        o,
        "--iters",
        "9",
        "--holdout",
        "4",
    ]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("held-out PSNR"), "{stdout}");
    assert!(
        stdout.contains("planes cover"),
        "no init quality line: {stdout}"
    );
    for f in [
        "gaussians.ply",
        "checkpoint.bin",
        "report.json",
        "model.json",
        "model.glb",
        "model.obj",
        "init_full.json",
        "scores.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // The synthetic room has ground truth: the model is scored against both truths.
    let scores: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scores.json")).unwrap()).unwrap();
    for truth in ["observed", "all"] {
        let f = scores[truth]["topology"]["0.1"]["edge_f"].as_f64();
        assert!(
            f.is_some_and(|f| (0.0..=1.0).contains(&f)),
            "{truth}: {scores}"
        );
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["iterations"], 9);
    let psnr = report["psnr_heldout_db"].as_f64().unwrap();
    let start = report["metrics"]["before"]["psnr_heldout_db"]
        .as_f64()
        .unwrap();
    // Nine steps on the demo room must not make the held-out views worse than the anchored
    // Gaussians it started from (measured: 11.16 -> 11.22 dB at these sizes), and the start
    // itself is a picture of the room, not an empty render.
    assert!(psnr.is_finite() && start > 10.0, "PSNR {start} -> {psnr}");
    assert!(
        psnr >= start - 0.05,
        "held-out PSNR fell: {start} -> {psnr}"
    );
    // The masks label nearly every pixel with a plane, so the plane pixels' PSNR is close.
    let plane_psnr = report["psnr_heldout_plane_db"].as_f64().unwrap();
    assert!(
        (plane_psnr - psnr).abs() < 3.0,
        "PSNR {psnr}, on plane pixels {plane_psnr}"
    );
    let share = report["heldout_plane_share"].as_f64().unwrap();
    assert!(share > 0.8 && share <= 1.0, "plane share {share}");
    let coverage = report["init_quality"]["median_coverage"].as_f64().unwrap();
    assert!(coverage > 0.9, "init coverage {coverage}");
    let model: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("model.json")).unwrap()).unwrap();
    assert_eq!(
        report["model"]["edges"],
        model["edges"].as_array().unwrap().len()
    );
    assert!(
        report["seconds"]["step_parts"]["backward"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    assert!(!report["adjacencies"].as_array().unwrap().is_empty());
    // The same folder re-assembles, and the Gaussians render.
    let again = dir.path().join("again");
    topogs(&["assemble", o, "--out", again.to_str().unwrap()]);
    assert!(again.join("model.glb").is_file());
    let ds = topogs::scene::Dataset::open(&data).unwrap();
    let cam = ds.views[1].camera;
    let (r, t) = (cam.rotation, cam.translation);
    let k = cam.intrinsics;
    let w2c: Vec<Vec<f64>> = (0..3)
        .map(|i| vec![r.col(0)[i], r.col(1)[i], r.col(2)[i], t[i]])
        .chain([vec![0.0, 0.0, 0.0, 1.0]])
        .collect();
    let cam_path = dir.path().join("camera.json");
    let cam_json = serde_json::json!({"width": k.width, "height": k.height, "fx": k.fx,
        "fy": k.fy, "cx": k.cx, "cy": k.cy, "world_to_camera": w2c});
    std::fs::write(&cam_path, cam_json.to_string()).unwrap();
    let png = dir.path().join("v1.png");
    topogs(&[
        "render",
        "--ply",
        out.join("gaussians.ply").to_str().unwrap(),
        "--camera",
        cam_path.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    let img = image::open(&png).unwrap().to_rgb8();
    assert_eq!((img.width(), img.height()), (96, 72));
    // The room fills the view: most pixels are rendered, not background black.
    let lit = img.pixels().filter(|p| p.0.iter().any(|&c| c > 10)).count();
    assert!(lit * 2 > (96 * 72) as usize, "{lit} lit pixels");
}

/// Into a log (stdout and stderr pipes, as `reconstruct ... > log.txt 2>&1`): progress lines at
/// least every 25 iterations, and on a machine without `XDG_RUNTIME_DIR` no line that starts
/// with `error:` (the Vulkan drivers' Wayland probe used to print two).
#[test]
fn a_run_into_a_log_prints_progress_lines_and_no_error_line() {
    let dir = tempfile::tempdir().unwrap();
    let data = dataset(dir.path());
    let out = dir.path().join("out");
    let run = support::succeeds(
        support::topogs(["reconstruct", &data, "--iters", "60", "--out"])
            .arg(&out)
            .env_remove("XDG_RUNTIME_DIR"),
    );
    let (stdout, stderr) = (
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr),
    );
    // On stderr, so that stdout keeps only the results.
    let progress: Vec<&str> = stderr.lines().filter(|l| l.contains("/60 |")).collect();
    assert!(
        progress.len() >= 3,
        "progress lines: {progress:?}\n{stderr}"
    );
    assert!(
        progress
            .iter()
            .all(|l| l.contains("it/s") && l.contains("eta")),
        "{progress:?}"
    );
    assert!(
        progress.last().unwrap().contains(" 60/60 |"),
        "{progress:?}"
    );
    let errors: Vec<&str> = stdout
        .lines()
        .chain(stderr.lines())
        .filter(|l| l.starts_with("error:"))
        .collect();
    assert!(errors.is_empty(), "{errors:?}");
}

/// `--pose-refine` on a room with known pose error prints what it corrected and the training
/// views' error against `gt/cameras.json`, and reports the corrections; `--train-params` sets
/// its schedule, and names a setting it does not know.
#[test]
fn pose_refine_prints_the_corrections_and_train_params_names_an_unknown_setting() {
    let dir = tempfile::tempdir().unwrap();
    let spec = support::small_spec("tracked_room", 4, 96, 72);
    let spec_path = dir.path().join("spec.json");
    std::fs::write(&spec_path, serde_json::to_string(&spec).unwrap()).unwrap();
    let data = dir.path().join("data");
    let d = data.to_str().unwrap();
    topogs(&["synth", spec_path.to_str().unwrap(), "--out", d]);
    let params = dir.path().join("train.json");
    std::fs::write(&params, r#"{"pose_refine_from": 0.2}"#).unwrap();
    let out = dir.path().join("out");
    let o = out.to_str().unwrap();
    let p = params.to_str().unwrap();
    let run = topogs(&[
        "reconstruct",
        d,
        "--out",
        o,
        "--iters",
        "20",
        "--holdout",
        "0",
        "--pose-refine",
        "--train-params",
        p,
    ]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        stdout.contains("poses refined in training: 4 views"),
        "{stdout}"
    );
    assert!(
        stdout.contains("ground truth: pose error of the 4 training views"),
        "{stdout}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["settings"]["pose_refine_from"], 0.2);
    let views = report["poses"]["views"]
        .as_array()
        .expect("poses in the report");
    assert_eq!(views.len(), 4);
    assert!(views
        .iter()
        .any(|v| v["translation_m"].as_f64().unwrap() > 0.0));

    std::fs::write(&params, r#"{"pose_refine_form": 0.2}"#).unwrap();
    let bad = support::topogs([
        "reconstruct",
        d,
        "--out",
        o,
        "--iters",
        "5",
        "--train-params",
        p,
    ])
    .output()
    .unwrap();
    assert!(!bad.status.success());
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(
        stderr.contains("train.json")
            && stderr.contains("\"pose_refine_form\" is not a training setting"),
        "{stderr}"
    );
}

/// The merge flags reach the re-observed structure: with tolerances that call every two
/// touching planes one surface (and `--merge-seen-apart 0`: no view's evidence against it) the
/// run merges and prints each merge, with `--no-merge` it merges none, and a tolerance that
/// is no angle is an error naming the flag.
#[test]
fn merge_flags_set_how_duplicates_are_merged() {
    let dir = tempfile::tempdir().unwrap();
    let data = dataset(dir.path());
    let merges = |extra: &[&str]| {
        let out = dir.path().join("out");
        let o = out.to_str().unwrap();
        let mut args = vec!["reconstruct", &data, "--out", o, "--iters", "6"];
        args.extend(["--holdout", "0", "--merge-max-angle", "90"]);
        args.extend(["--merge-max-step", "0.9", "--merge-min-boundary", "1"]);
        args.extend(["--merge-seen-apart", "0"]);
        args.extend(extra);
        let stdout = String::from_utf8_lossy(&topogs(&args).stdout).to_string();
        let state: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("init_full.json")).unwrap())
                .unwrap();
        let n = state["trained"]["merges"].as_array().unwrap().len();
        let printed = stdout
            .lines()
            .filter(|l| l.starts_with("merged plane"))
            .count();
        (n, printed)
    };
    let (n, printed) = merges(&[]);
    assert!(n > 0, "no merge with every tolerance open");
    assert_eq!(printed, n);
    assert_eq!(merges(&["--no-merge"]), (0, 0));
    let bad = support::topogs([
        "reconstruct",
        &data,
        "--out",
        "x",
        "--merge-max-angle",
        "120",
    ])
    .output()
    .unwrap();
    assert!(!bad.status.success());
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(stderr.contains("--merge-max-angle 120"), "{stderr}");
}

/// A long orbit reduced to keyframes: the report says which views were kept, training and
/// assembly run on those, and a share outside 0-1 is refused by name.
#[test]
fn keyframes_reduce_a_long_sequence_and_the_report_says_which() {
    let dir = tempfile::tempdir().unwrap();
    let spec = support::small_spec("demo_room", 24, 64, 48);
    let spec_path = dir.path().join("spec.json");
    std::fs::write(&spec_path, serde_json::to_string(&spec).unwrap()).unwrap();
    let out = dir.path().join("out");
    let run = topogs(&[
        "reconstruct",
        spec_path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--iters",
        "3",
        "--keyframes",
        "8",
    ]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("keyframes: "), "{stdout}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let kept = report["keyframes"]["view_from_keyframe"]
        .as_array()
        .unwrap();
    assert!((2..=8).contains(&kept.len()), "{report}");
    assert_eq!(report["keyframes"]["views"], 24);
    assert_eq!(report["views"].as_u64().unwrap() as usize, kept.len());
    let err = support::stderr_of_failure(&mut support::topogs([
        "reconstruct",
        spec_path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--keyframe-overlap",
        "1.5",
    ]));
    assert!(err.contains("--keyframe-overlap 1.5"), "{err}");
}
