//! `topogs batch` as a cluster runs it: eight small rooms and a broken dataset, once in one
//! process and once as two shards (one by `--shard`, one from a Slurm array's environment)
//! running side by side, one of them killed half way through a scene and started again.
//! Every scene is done once, the killed one again, the broken one is reported and stops
//! nothing, and `batch-report` gives the sharded batch the same table as the single run.

use crate::support;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use topogs::scene::synthetic::SceneSpec;

/// Options every scene of the batch runs with: short, on the CPU backend, one seed.
const COMMON: [&str; 9] = [
    "--",
    "--iters",
    "10",
    "--holdout",
    "4",
    "--device",
    "cpu",
    "--seed",
    "1",
];

/// The manifest's folder: eight generated rooms at 96x72 with four views, written as spec
/// files beside the manifest, and a dataset whose transforms.json is malformed.
fn batch_inputs(dir: &Path) -> PathBuf {
    let mut lines = vec!["# eight small rooms and a broken one".to_string()];
    for k in 1..=8 {
        let mut spec = SceneSpec::resolve(&format!("random:{k}")).unwrap();
        spec.cameras.count = 4;
        spec.cameras.width = 96;
        spec.cameras.height = 72;
        let file = format!("room{k}.json");
        std::fs::write(dir.join(&file), serde_json::to_string(&spec).unwrap()).unwrap();
        // Scene 3 (shard 1's second) trains long enough to be killed in the middle.
        let extra = if k == 4 { " --iters 300" } else { "" };
        lines.push(format!("{file}{extra}"));
        if k == 4 {
            lines.push("broken".to_string());
        }
    }
    std::fs::create_dir_all(dir.join("broken")).unwrap();
    std::fs::write(dir.join("broken/transforms.json"), "{\"frames\": [").unwrap();
    let manifest = dir.join("rooms.txt");
    std::fs::write(&manifest, lines.join("\n") + "\n").unwrap();
    manifest
}

fn batch(manifest: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut args = vec![
        "batch".to_string(),
        manifest.display().to_string(),
        "--out".to_string(),
        out.display().to_string(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    args.extend(COMMON.iter().map(|s| s.to_string()));
    support::topogs(args)
}

/// `batch-report`'s part that does not depend on clocks.
fn table(out: &Path) -> String {
    let text = support::stdout_of(&mut support::topogs([
        "batch-report",
        out.to_str().unwrap(),
    ]));
    let end = text
        .find("Seconds")
        .expect("the report ends with the seconds");
    text[..end].to_string()
}

fn done_marker(out: &Path, scene: &str) -> PathBuf {
    out.join(scene).join(topogs::batch::DONE_FILE)
}

#[test]
fn batch_runs_as_shards_survives_a_kill_and_reports_like_one_run() {
    let dir = tempfile::tempdir().unwrap();
    let manifest = batch_inputs(dir.path());
    let scenes: Vec<String> = (1..=8)
        .map(|k| format!("room{k}"))
        .chain(["broken".to_string()])
        .collect();

    // One process, every scene: the broken one fails, the others are done.
    let full = dir.path().join("full");
    let out = batch(&manifest, &full, &[]).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "a failed scene makes the batch fail");
    assert!(stdout.contains("broken: FAILED"), "{stdout}");
    for s in &scenes[..8] {
        assert!(done_marker(&full, s).exists(), "{s} not done: {stdout}");
        assert!(full.join(s).join("log.txt").exists());
        assert!(full.join(s).join("model.json").exists());
    }
    let failed: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(full.join("broken/failed.json")).unwrap())
            .unwrap();
    let error = failed["error"].as_str().unwrap();
    assert!(error.contains("transforms.json"), "{error}");
    let full_table = table(&full);
    assert!(
        full_table.contains("9 scenes: 8 done, 1 failed, 0 not run"),
        "{full_table}"
    );
    assert!(full_table.contains("mean (8)"), "{full_table}");

    // Two shards side by side: shard 0 by flag; shard 1 from a Slurm array's environment,
    // killed while scene 3 runs.
    let sharded = dir.path().join("sharded");
    let mut shard0 = batch(&manifest, &sharded, &["--shard", "0/2"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let slurm = |c: &mut Command| {
        c.env("SLURM_ARRAY_TASK_ID", "1")
            .env("SLURM_ARRAY_TASK_MIN", "0")
            .env("SLURM_ARRAY_TASK_COUNT", "2")
            .env_remove("JOB_COMPLETION_INDEX");
    };
    let mut c = batch(&manifest, &sharded, &[]);
    slurm(&mut c);
    let mut shard1 = c
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let victim = sharded.join("room4");
    let t = Instant::now();
    while !victim.join("log.txt").exists() {
        assert!(
            t.elapsed() < Duration::from_secs(300),
            "scene 3 never started"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(500));
    // The batch and then its running reconstruct, as a scheduler ends a job.
    let pid = shard1.id();
    let children = std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children")).unwrap();
    shard1.kill().unwrap();
    shard1.wait().unwrap();
    for child in children.split_whitespace() {
        let _ = Command::new("kill").args(["-s", "KILL", child]).status();
    }
    // The orphan's end is not ours to wait for: give it a moment to be gone.
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        !done_marker(&sharded, "room4").exists(),
        "the killed scene has no completion marker"
    );
    let first_done = std::fs::metadata(done_marker(&sharded, "room2"))
        .unwrap()
        .modified()
        .unwrap();

    // Shard 1 again: its first scene is skipped, the killed one and the rest run.
    let mut c = batch(&manifest, &sharded, &[]);
    slurm(&mut c);
    let again = support::stdout_of(&mut c);
    assert!(again.contains("room2: done before"), "{again}");
    assert!(again.contains("room4: reconstructing"), "{again}");
    assert!(again.contains("3 run, 1 done before, 0 failed"), "{again}");
    assert_eq!(
        std::fs::metadata(done_marker(&sharded, "room2"))
            .unwrap()
            .modified()
            .unwrap(),
        first_done,
        "a done scene is not run twice"
    );
    assert!(
        !shard0.wait().unwrap().success(),
        "shard 0 holds the broken scene"
    );
    for s in &scenes[..8] {
        assert!(done_marker(&sharded, s).exists(), "{s} not done");
    }
    assert_eq!(table(&sharded), full_table);

    // A dry run says where each scene stands and runs nothing.
    let dry = support::stdout_of(&mut batch(
        &manifest,
        &sharded,
        &["--shard", "0/2", "--dry-run"],
    ));
    assert!(dry.contains("room1") && dry.contains("done"), "{dry}");
    assert!(
        dry.contains("broken") && dry.contains("failed before"),
        "{dry}"
    );
}

#[test]
fn bad_manifests_and_shards_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let m = dir.path().join("m.txt");
    std::fs::write(&m, "demo --out elsewhere\n").unwrap();
    let out = dir.path().join("out");
    let err = support::stderr_of_failure(&mut support::topogs([
        "batch",
        m.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]));
    assert!(err.contains("m.txt:1") && err.contains("--out"), "{err}");
    std::fs::write(&m, "demo\n").unwrap();
    let err = support::stderr_of_failure(&mut support::topogs([
        "batch",
        m.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--shard",
        "2/2",
    ]));
    assert!(err.contains("shard 2 of 2"), "{err}");
    let err = support::stderr_of_failure(
        support::topogs(["batch", m.to_str().unwrap(), "--out", out.to_str().unwrap()])
            .env("JOB_COMPLETION_INDEX", "0")
            .env_remove("SLURM_ARRAY_TASK_ID")
            .env_remove("TOPOGS_SHARDS"),
    );
    assert!(err.contains("TOPOGS_SHARDS"), "{err}");
    let err = support::stderr_of_failure(&mut support::topogs([
        "batch-report",
        dir.path().to_str().unwrap(),
    ]));
    assert!(err.contains("no batch here"), "{err}");
}
