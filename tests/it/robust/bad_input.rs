//! Broken inputs give a non-zero exit and one line naming the file and the problem, never a
//! panic; inputs that are odd but valid (NaN depth, views of mixed sizes) load. Each case
//! starts from a small valid dataset and breaks one thing. Every case runs and the test lists
//! all that failed, so one broken reader does not hide the others.

mod cases;
use crate::support;

use cases as more;

use std::fs;
use std::path::Path;

use topogs::scene::{colmap, synthetic, Dataset};

/// What a case must do: fail with one line holding all these words, or succeed.
#[derive(Clone, Copy)]
enum Expect {
    Fails(&'static [&'static str]),
    Loads,
}

fn edit_json(path: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(path).unwrap()).unwrap();
    f(&mut v);
    fs::write(path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

fn matrix(root: &Path) -> std::path::PathBuf {
    root.join("transforms.json")
}

type Break = fn(&Path);

/// (case name, how to break the dataset, command arguments with DIR for the folder, words the
/// error must contain).
fn cases() -> Vec<(
    &'static str,
    Break,
    &'static [&'static str],
    &'static [&'static str],
)> {
    vec![
        (
            "missing transforms.json",
            |d| fs::remove_file(matrix(d)).unwrap(),
            &["info", "DIR"],
            &["not a dataset", "transforms.json"],
        ),
        (
            "malformed JSON",
            |d| fs::write(matrix(d), "{\"frames\": [").unwrap(),
            &["info", "DIR"],
            &["transforms.json", "malformed JSON"],
        ),
        (
            "frame names a missing image",
            |d| fs::remove_file(d.join("images/frame_0001.png")).unwrap(),
            &["info", "DIR"],
            &["frame_0001.png", "missing"],
        ),
        (
            "truncated PNG",
            |d| {
                let p = d.join("images/frame_0000.png");
                let b = fs::read(&p).unwrap();
                fs::write(&p, &b[..b.len() / 2]).unwrap();
            },
            &["info", "DIR"],
            &["frame_0000.png", "corrupt"],
        ),
        (
            "image size differs from intrinsics",
            |d| edit_json(&matrix(d), |v| v["frames"][0]["w"] = 40.into()),
            &["info", "DIR"],
            &["frame_0000.png", "expected 40x24"],
        ),
        (
            "NaN in a pose",
            |d| {
                let t = fs::read_to_string(matrix(d)).unwrap();
                let at =
                    t.find("\"transform_matrix\": [").unwrap() + "\"transform_matrix\": [".len();
                let rest = &t[at..];
                let num_start = at + rest.find(|c: char| c == '-' || c.is_ascii_digit()).unwrap();
                let num_end = num_start + t[num_start..].find([',', ']']).unwrap();
                fs::write(
                    matrix(d),
                    format!("{}NaN{}", &t[..num_start], &t[num_end..]),
                )
                .unwrap();
            },
            &["info", "DIR"],
            &["transforms.json", "NaN"],
        ),
        (
            "rotation that is not a rotation",
            |d| {
                edit_json(&matrix(d), |v| {
                    for r in 0..3 {
                        for c in 0..3 {
                            let x = v["frames"][1]["transform_matrix"][r][c].as_f64().unwrap();
                            v["frames"][1]["transform_matrix"][r][c] = (2.0 * x).into();
                        }
                    }
                })
            },
            &["info", "DIR"],
            &["transforms.json", "frame 1", "not a rotation"],
        ),
        (
            "depth map of the wrong size",
            |d| {
                topogs::io::write_gray16_png(&d.join("depth/frame_0001.png"), 16, 12, &[1000; 192])
                    .unwrap();
            },
            &["info", "DIR"],
            &["depth/frame_0001.png", "16x12", "32x24"],
        ),
        (
            "unknown COLMAP camera model",
            |d| {
                let ds = Dataset::load(d).unwrap();
                fs::remove_file(matrix(d)).unwrap();
                let sparse = d.join("sparse/0");
                colmap::write_text(&sparse, &ds).unwrap();
                let cams = fs::read_to_string(sparse.join("cameras.txt"))
                    .unwrap()
                    .replace("PINHOLE", "OPENCV_FISHEYE");
                fs::write(sparse.join("cameras.txt"), cams).unwrap();
            },
            &["info", "DIR"],
            &["cameras.txt", "OPENCV_FISHEYE", "not supported"],
        ),
        (
            "truncated COLMAP binary",
            |d| {
                let ds = Dataset::load(d).unwrap();
                fs::remove_file(matrix(d)).unwrap();
                let sparse = d.join("sparse/0");
                colmap::write_binary(&sparse, &ds).unwrap();
                let b = fs::read(sparse.join("images.bin")).unwrap();
                fs::write(sparse.join("images.bin"), &b[..b.len() - 20]).unwrap();
            },
            &["info", "DIR"],
            &["images.bin", "truncated"],
        ),
        (
            "empty frame list",
            |d| edit_json(&matrix(d), |v| v["frames"] = serde_json::json!([])),
            &["info", "DIR"],
            &["transforms.json", "frame list is empty"],
        ),
        (
            "huge image size",
            |d| edit_json(&matrix(d), |v| v["frames"][0]["w"] = 1_000_000.into()),
            &["info", "DIR"],
            &["transforms.json", "1000000"],
        ),
        (
            "missing dataset folder",
            |d| fs::remove_dir_all(d).unwrap(),
            &["info", "DIR"],
            &["no such dataset folder"],
        ),
        (
            "scene spec with an unknown field",
            |d| {
                let mut spec = serde_json::to_value(
                    topogs::scene::synthetic::SceneSpec::builtin("demo_room").unwrap(),
                )
                .unwrap();
                spec["room"]["colour"] = "red".into();
                fs::write(d.join("spec.json"), spec.to_string()).unwrap();
            },
            &["synth", "DIR/spec.json", "--out", "DIR/out"],
            &["spec.json", "unknown field `colour`"],
        ),
        (
            "footprint that is not a simple polygon",
            |d| {
                let mut spec = serde_json::to_value(
                    topogs::scene::synthetic::SceneSpec::builtin("demo_room").unwrap(),
                )
                .unwrap();
                spec["room"]["footprint"] = serde_json::json!([[0, 0], [5, 4], [5, 0], [0, 4]]);
                spec["boxes"] = serde_json::json!([]);
                fs::write(d.join("spec.json"), spec.to_string()).unwrap();
            },
            &["synth", "DIR/spec.json", "--out", "DIR/out"],
            &["spec.json", "not a simple polygon"],
        ),
        (
            "colour image as a mask",
            |d| {
                topogs::io::write_rgb8_png(
                    &d.join("masks/frame_0000.png"),
                    32,
                    24,
                    &[7; 32 * 24 * 3],
                )
                .unwrap()
            },
            &["info", "DIR"],
            &["masks/frame_0000.png", "single-channel"],
        ),
    ]
}

fn all_cases() -> Vec<(&'static str, Break, &'static [&'static str], Expect)> {
    cases()
        .into_iter()
        .map(|(n, b, a, w)| (n, b, a, Expect::Fails(w)))
        .chain(more::cases())
        .collect()
}

/// Runs one case; the problem, if it did not do what it must.
fn run_case(base: &Path, breaker: Break, args: &[&str], expect: Expect) -> Result<(), String> {
    let work = tempfile::tempdir().unwrap();
    let dir = work.path().join("ds");
    copy_dir(base, &dir);
    breaker(&dir);
    let args: Vec<String> = args
        .iter()
        .map(|a| a.replace("DIR", dir.to_str().unwrap()))
        .collect();
    let out = support::topogs(&args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    if stderr.contains("panicked") {
        return Err(format!("panicked: {stderr}"));
    }
    let words = match expect {
        Expect::Loads if out.status.success() => return Ok(()),
        Expect::Loads => return Err(format!("expected success, got {stderr}")),
        Expect::Fails(_) if out.status.success() => {
            return Err("expected failure, got success".into())
        }
        Expect::Fails(w) => w,
    };
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    if lines.len() != 1 || !lines[0].starts_with("error: ") {
        return Err(format!("expected one 'error: ' line, got {stderr}"));
    }
    let missing: Vec<&&str> = words.iter().filter(|w| !lines[0].contains(**w)).collect();
    if !missing.is_empty() {
        return Err(format!("error lacks {missing:?}: {}", lines[0]));
    }
    Ok(())
}

#[test]
fn every_broken_dataset_is_refused_with_a_one_line_error_naming_the_file() {
    let base = tempfile::tempdir().unwrap();
    let spec = support::small_spec("demo_room", 2, 32, 24);
    synthetic::generate(&spec)
        .unwrap()
        .save(base.path())
        .unwrap();
    assert!(
        Dataset::load(base.path()).is_ok(),
        "the unbroken dataset must load"
    );
    let all = all_cases();
    assert!(all.len() >= 30, "{} cases", all.len());
    let failures: Vec<String> = all
        .iter()
        .filter_map(|(name, breaker, args, expect)| {
            run_case(base.path(), *breaker, args, *expect)
                .err()
                .map(|e| format!("- {name}: {e}"))
        })
        .collect();
    println!("{} cases, {} failed", all.len(), failures.len());
    assert!(
        failures.is_empty(),
        "{} of {} cases failed:\n{}",
        failures.len(),
        all.len(),
        failures.join("\n")
    );
}

#[test]
fn a_non_utf8_dataset_path_is_refused_without_a_panic() {
    use std::os::unix::ffi::OsStrExt;
    let arg = std::ffi::OsStr::from_bytes(b"/tmp/\xff\xfe-topogs");
    let out = support::topogs(["info"]).arg(arg).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && !stderr.contains("panicked"),
        "{stderr}"
    );
    // clap's own message, with its usage lines: it says what is wrong with the argument.
    assert!(
        stderr
            .lines()
            .next()
            .unwrap_or("")
            .contains("invalid UTF-8"),
        "{stderr}"
    );
}

fn copy_dir(from: &Path, to: &Path) {
    fs::create_dir_all(to).unwrap();
    for e in fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            fs::copy(e.path(), target).unwrap();
        }
    }
}
