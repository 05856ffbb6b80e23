//! `topogs eval` end to end: it finds the ground truth in a dataset folder or in gt/ itself,
//! writes metrics.json with the paper's keys, and turns bad input into one line naming the file.

use crate::support::eval as eval_support;

use std::path::Path;
use std::process::Output;

use eval_support::box_room;
use topogs::model::mesh::PlaneMesh;

/// A dataset folder with gt/model.json and gt/mesh.ply of the test room, and pred.json = the GT.
fn dataset() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("gt")).unwrap();
    let gt = box_room();
    gt.save(&dir.path().join("gt/model.json")).unwrap();
    PlaneMesh::from_model(&gt)
        .save_ply(&dir.path().join("gt/mesh.ply"))
        .unwrap();
    gt.save(&dir.path().join("pred.json")).unwrap();
    dir
}

fn eval(pred: &Path, gt: &Path, out: &Path) -> Output {
    // Fewer samples than the protocol's 200k: this checks plumbing, not the numbers.
    crate::support::topogs(["eval"])
        .arg(pred)
        .arg(gt)
        .arg("--out")
        .arg(out)
        .args(["--samples", "20000"])
        .output()
        .unwrap()
}

fn one_line_error(out: &Output) -> String {
    assert!(!out.status.success(), "expected a failure");
    let err = String::from_utf8_lossy(&out.stderr).trim().to_string();
    assert_eq!(err.lines().count(), 1, "one line, got: {err}");
    assert!(err.starts_with("error: "), "{err}");
    err
}

#[test]
fn eval_writes_metrics_json_with_the_paper_keys() {
    let d = dataset();
    let out = d.path().join("metrics.json");
    let run = eval(&d.path().join("pred.json"), d.path(), &out);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        stdout.contains("evaluated 20000 x 20000 points in"),
        "{stdout}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    for key in [
        "chamfer_cm",
        "fscore_pct",
        "accuracy_cm",
        "completeness_cm",
        "planar_fidelity_cm",
        "planar_accuracy_cm",
        "planar_chamfer_cm",
        "voi",
        "ri",
        "sc",
    ] {
        assert!(json[key].is_number(), "{key} missing from {json}");
    }
    for t in ["0.05", "0.1", "0.2", "0.5"] {
        for f in ["vertex_f", "edge_f", "plane_f"] {
            assert_eq!(json["topology"][t][f], 1.0, "topology {t} {f}");
        }
    }
    assert_eq!(json["chamfer_cm"], 0.0);
}

#[test]
fn eval_accepts_the_gt_folder_itself() {
    let d = dataset();
    let out = d.path().join("m.json");
    let run = eval(&d.path().join("pred.json"), &d.path().join("gt"), &out);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(out.is_file());
}

#[test]
fn a_folder_without_ground_truth_is_a_one_line_error_naming_it() {
    let d = dataset();
    let empty = tempfile::tempdir().unwrap();
    let err = one_line_error(&eval(
        &d.path().join("pred.json"),
        empty.path(),
        &d.path().join("m.json"),
    ));
    assert!(
        err.contains(&empty.path().display().to_string()) && err.contains("model.json"),
        "{err}"
    );
}

#[test]
fn a_missing_mesh_is_a_one_line_error() {
    let d = dataset();
    std::fs::remove_file(d.path().join("gt/mesh.ply")).unwrap();
    let err = one_line_error(&eval(
        &d.path().join("pred.json"),
        d.path(),
        &d.path().join("m.json"),
    ));
    assert!(err.contains("mesh.ply"), "{err}");
}

#[test]
fn malformed_prediction_json_is_a_one_line_error_naming_the_file() {
    let d = dataset();
    let pred = d.path().join("bad.json");
    std::fs::write(&pred, "{ \"planes\": [ ").unwrap();
    let err = one_line_error(&eval(&pred, d.path(), &d.path().join("m.json")));
    assert!(
        err.contains("bad.json") && err.contains("malformed JSON"),
        "{err}"
    );
}

#[test]
fn a_prediction_with_a_dangling_index_is_a_one_line_error_naming_the_edge() {
    let d = dataset();
    let mut model = box_room();
    model.edges[0].planes[1] = 42;
    let pred = d.path().join("dangling.json");
    model.save(&pred).unwrap();
    let err = one_line_error(&eval(&pred, d.path(), &d.path().join("m.json")));
    assert!(
        err.contains("dangling.json") && err.contains("edge 0 names plane 42"),
        "{err}"
    );
}

#[test]
fn a_missing_prediction_file_is_a_one_line_error() {
    let d = dataset();
    let err = one_line_error(&eval(
        &d.path().join("nope.json"),
        d.path(),
        &d.path().join("m.json"),
    ));
    assert!(err.contains("nope.json"), "{err}");
    assert!(
        !d.path().join("m.json").exists(),
        "nothing written on failure"
    );
}
