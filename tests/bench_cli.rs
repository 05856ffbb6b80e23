//! `topogs bench` runs the pipeline on a scene and prints both of the paper's tables with
//! measured numbers, and writes the same metrics as JSON.

use std::process::Command;

#[test]
fn bench_prints_both_tables_and_writes_the_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench.json");
    let run = Command::new(env!("CARGO_BIN_EXE_topogs"))
        .args(["bench", "demo_room", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        stdout.contains("Table 1") && stdout.contains("Table 2"),
        "{stdout}"
    );
    assert!(stdout.contains("demo_room / init"), "{stdout}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let m = &v["demo_room"];
    let cd = m["chamfer_cm"].as_f64().unwrap();
    // The initial planes of the demo room are centimetres off, not metres.
    assert!(cd > 0.0 && cd < 10.0, "chamfer {cd} cm");
    assert!(m["topology"]["0.5"]["plane_f"].as_f64().unwrap() > 0.5);
}
