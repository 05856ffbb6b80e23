//! The same seed twice on the CPU backend gives the same files: `reconstruct`'s model,
//! Gaussians, checkpoint and report (its clocks aside), and `bench`'s metrics. A run that can
//! be repeated can be debugged, and two rows that differ differ because of what they change.

use crate::support;

use std::path::Path;

fn topogs(args: &[&str]) -> std::process::Output {
    support::succeeds(&mut support::topogs(args))
}

/// `report.json` without what a clock measured.
fn untimed(path: &Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let o = v.as_object_mut().expect("report.json is an object");
    for clock in ["seconds", "iterations_per_second"] {
        assert!(o.remove(clock).is_some(), "report.json has no {clock:?}");
    }
    v
}

#[test]
fn reconstruct_and_bench_twice_with_one_seed_write_the_same_files() {
    let dir = tempfile::tempdir().unwrap();
    let spec = support::small_spec("demo_room", 4, 96, 72);
    let spec_path = dir.path().join("spec.json");
    std::fs::write(&spec_path, serde_json::to_string(&spec).unwrap()).unwrap();
    let data = dir.path().join("data");
    let data = data.to_str().unwrap();
    topogs(&["synth", spec_path.to_str().unwrap(), "--out", data]);
    let run = |k: usize| {
        let out = dir.path().join(format!("out{k}"));
        topogs(&[
            "reconstruct",
            data,
            "--out",
            out.to_str().unwrap(),
            "--iters",
            "30",
            "--holdout",
            "4",
            "--seed",
            "3",
            "--device",
            "cpu",
        ]);
        out
    };
    let (a, b) = (run(0), run(1));
    for f in [
        "gaussians.ply",
        "checkpoint.bin",
        "init.json",
        "init_full.json",
        "model.json",
        "model.glb",
        "model.obj",
        "assembly.json",
    ] {
        let (x, y) = (
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
        );
        assert!(!x.is_empty(), "{f} is empty");
        assert!(x == y, "{f} differs between two runs of one seed");
    }
    assert_eq!(
        untimed(&a.join("report.json")),
        untimed(&b.join("report.json"))
    );
    let bench = |k: usize| {
        let out = dir.path().join(format!("bench{k}.json"));
        topogs(&[
            "bench",
            spec_path.to_str().unwrap(),
            "--iters",
            "12",
            "--seed",
            "5",
            "--device",
            "cpu",
            "--out",
            out.to_str().unwrap(),
        ]);
        std::fs::read_to_string(out).unwrap()
    };
    let (x, y) = (bench(0), bench(1));
    assert!(x.contains("\"ours\""), "{x}");
    assert_eq!(x, y, "bench's metrics differ between two runs of one seed");
}
