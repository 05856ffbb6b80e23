//! `topogs bench` runs the pipeline on a scene (a few training iterations, to stay small on
//! CI) and prints both of the paper's tables with a row per variant, the seconds per stage,
//! and writes the same metrics as JSON.

use crate::support;

#[test]
fn bench_prints_both_tables_and_writes_the_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench.json");
    let stdout = support::stdout_of(
        support::topogs(["bench", "demo_room", "--iters", "3", "--ablate"])
            .args(["--out", out.to_str().unwrap()]),
    );
    assert!(
        stdout.contains("Table 1") && stdout.contains("Table 2") && stdout.contains("Table 3"),
        "{stdout}"
    );
    for truth in ["observed truth", "all of the truth"] {
        assert!(
            stdout.contains(&format!("Table 2, {truth}")),
            "{truth}: {stdout}"
        );
    }
    for row in ["init", "ours", "w/o Topo", "w/o Geom"] {
        let label = format!("demo_room / {row}");
        // Once in each of the three tables of each truth (observed, all) and once in the
        // seconds; trained rows also head their list of merges.
        let rows = stdout
            .lines()
            .filter(|l| l.contains(&label) && !l.contains("merged"))
            .count();
        assert_eq!(rows, 7, "{label}: {stdout}");
        if row != "init" {
            assert!(
                stdout.contains(&format!("{label}: ")) && stdout.contains("planes merged"),
                "{label}: the merges are listed: {stdout}"
            );
        }
    }
    assert!(stdout.contains("it/s"), "{stdout}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert!(v["demo_room"]["w/o Geom"]["observed"]["chamfer_cm"].is_f64());
    assert_eq!(v["demo_room"]["ours"]["observed"]["truth"], "observed");
    assert_eq!(v["demo_room"]["ours"]["all"]["truth"], "all");
    // Fewer GT elements to find when only the observed ones count.
    let gt_edges = |t: &str| v["demo_room"]["init"][t]["topology"]["0.1"]["edges"]["gt"].as_u64();
    assert!(gt_edges("observed").unwrap() < gt_edges("all").unwrap());
    let m = &v["demo_room"]["init"]["observed"];
    let cd = m["chamfer_cm"].as_f64().unwrap();
    // The initial planes of the demo room are centimetres off, not metres.
    assert!(cd > 0.0 && cd < 10.0, "chamfer {cd} cm");
    assert!(m["topology"]["0.5"]["plane_f"].as_f64().unwrap() > 0.5);
    // The trained rows are trained: found by their label (the tables' layout may change),
    // their numbers are finite and not a copy of the init row's.
    let numbers = |line: &str| -> Vec<f64> {
        line.split(['|', ' ', '\t'])
            .filter_map(|w| w.trim_end_matches('%').parse::<f64>().ok())
            .collect()
    };
    for table in ["Table 1", "Table 2"] {
        let text = &stdout[stdout.find(table).unwrap()..];
        let row = |label: &str| {
            let line = text
                .lines()
                .find(|l| l.contains(&format!("demo_room / {label}")))
                .unwrap_or_else(|| panic!("{table}: no {label} row: {stdout}"));
            numbers(line.split_once(label).unwrap().1)
        };
        let init = row("init");
        assert!(
            !init.is_empty() && init.iter().all(|x| x.is_finite()),
            "{table}: {init:?}"
        );
        for trained in ["ours", "w/o Topo", "w/o Geom"] {
            let r = row(trained);
            assert_eq!(r.len(), init.len(), "{table} {trained}: {r:?} vs {init:?}");
            assert!(r.iter().all(|x| x.is_finite()), "{table} {trained}: {r:?}");
            // Three steps move the planes (Table 1's geometry) but need not change which
            // edges are found (Table 2's topology F, which matched init's in our runs).
            if table == "Table 1" {
                assert_ne!(r, init, "{table}: the {trained} row equals the init row");
            } else {
                assert!(
                    r.iter().all(|x| (0.0..=1.0).contains(x)),
                    "{table} {trained}: {r:?}"
                );
            }
        }
    }
    let ours = v["demo_room"]["ours"]["observed"]["chamfer_cm"]
        .as_f64()
        .unwrap();
    assert!(
        ours.is_finite() && ours < 2.0 * cd,
        "chamfer {cd} -> {ours} cm after training"
    );
}

#[test]
fn bench_over_seeds_prints_each_rows_mean_range_and_paired_difference() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench.json");
    let stdout = support::stdout_of(
        support::topogs(["bench", "demo_room", "--iters", "2", "--seeds", "2"]).args([
            "--seed",
            "4",
            "--out",
            out.to_str().unwrap(),
        ]),
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let chamfer = |row: &str| v["demo_room"][row]["observed"]["chamfer_cm"].as_f64();
    let (s4, s5) = (chamfer("ours s4").unwrap(), chamfer("ours s5").unwrap());
    // Each seed is its own training (another view first), not one run printed twice.
    assert_ne!(s4, s5, "{stdout}");
    let section = &stdout[stdout
        .find("Table 2 over seeds 4, 5, observed truth")
        .unwrap_or_else(|| panic!("no table over seeds: {stdout}"))..];
    let lines: Vec<&str> = section.lines().collect();
    let columns: Vec<&str> = lines[1].split_whitespace().skip(1).collect();
    let col = columns.iter().position(|c| *c == "V@0.1").unwrap();
    let k = lines
        .iter()
        .position(|l| l.starts_with("demo_room / ours"))
        .unwrap();
    let cells: Vec<&str> = lines[k]["demo_room / ours".len()..]
        .split_whitespace()
        .collect();
    let f = |row: &str| v["demo_room"][row]["observed"]["topology"]["0.1"]["vertex_f"].as_f64();
    let (a, b) = (f("ours s4").unwrap(), f("ours s5").unwrap());
    let mean: f64 = cells[col].parse().unwrap();
    assert!((mean - (a + b) / 2.0).abs() < 6e-4, "{mean} vs {a}, {b}");
    // Beneath the mean: the lowest and the highest seed.
    let range = lines[k + 1].split_whitespace().nth(col).unwrap();
    let (lo, hi) = range.split_once('-').unwrap();
    let (lo, hi): (f64, f64) = (lo.parse().unwrap(), hi.parse().unwrap());
    assert!(
        (lo - a.min(b)).abs() < 6e-3 && (hi - a.max(b)).abs() < 6e-3,
        "{range}"
    );
    // "ours" against the untrained init row, seed by seed.
    let paired = section
        .lines()
        .skip_while(|l| !l.starts_with("ours minus"))
        .find(|l| l.starts_with("demo_room / init"))
        .unwrap_or_else(|| panic!("no paired row: {section}"));
    let init = v["demo_room"]["init"]["observed"]["topology"]["0.1"]["vertex_f"]
        .as_f64()
        .unwrap();
    let wins = [a, b].iter().filter(|&&x| x >= init - 1e-9).count();
    let cell: Vec<&str> = paired["demo_room / init".len()..]
        .split_whitespace()
        .collect();
    assert_eq!(cell[2 * col + 1], format!("{wins}/2"), "{paired}");
}

/// `--train-params` reaches every trained row: planes that learn from the first step at a
/// large offset rate leave the two-step "ours" model elsewhere than the defaults do; a field
/// that is no setting is an error naming the file and the field.
#[test]
fn bench_train_params_set_the_trained_rows() {
    let dir = tempfile::tempdir().unwrap();
    let chamfer = |params: Option<&str>| {
        let out = dir.path().join("bench.json");
        let mut cmd = support::topogs(["bench", "demo_room", "--iters", "2"]);
        cmd.args(["--out", out.to_str().unwrap()]);
        if let Some(p) = params {
            let f = dir.path().join("train.json");
            std::fs::write(&f, p).unwrap();
            cmd.args(["--train-params", f.to_str().unwrap()]);
        }
        support::stdout_of(&mut cmd);
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        v["demo_room"]["ours"]["observed"]["chamfer_cm"]
            .as_f64()
            .unwrap()
    };
    let moved = chamfer(Some(
        r#"{"planes_in_stage1": true, "lr_plane_offset": 0.01}"#,
    ));
    assert_ne!(moved, chamfer(None));
    let f = dir.path().join("bad.json");
    std::fs::write(&f, r#"{"lr_plane_ofset": 0.01}"#).unwrap();
    let bad = support::topogs(["bench", "demo_room", "--iters", "2"])
        .args(["--train-params", f.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(
        stderr.contains("bad.json") && stderr.contains("\"lr_plane_ofset\""),
        "{stderr}"
    );
}
