//! User decisions: a rejected adjacency removes its edge, the vertices only it supported, and
//! the trimming of its two planes against each other; accepting brings it back, even past the
//! verification threshold; decision files are checked and refused with a clear message.

use crate::support::assemble as assemble_support;

use std::sync::OnceLock;

use assemble_support::*;
use glam::DVec3;
use topogs::assemble::{assemble, AssembleParams, Decision, Decisions, Verdict};
use topogs::model::geometry::Line3;
use topogs::model::StructuredModel;

fn room() -> &'static Exact {
    static ROOM: OnceLock<Exact> = OnceLock::new();
    ROOM.get_or_init(|| exact("demo_room", 24))
}

/// The floor-wall pair with the most edges in the automatic model.
fn busiest_pair(m: &StructuredModel) -> (usize, usize) {
    let mut best = ((0, 0), 0);
    for e in &m.edges {
        let pair = (e.planes[0], e.planes[1]);
        let n = m.edges.iter().filter(|f| f.planes == e.planes).count();
        if n > best.1 {
            best = (pair, n);
        }
    }
    best.0
}

/// Ring segments of plane `p` lying on line `l` (both ends within 1e-6 m).
fn segments_on_line(m: &StructuredModel, p: usize, l: &Line3) -> usize {
    m.planes[p]
        .polygons
        .iter()
        .flat_map(|poly| std::iter::once(&poly.outer).chain(&poly.holes))
        .map(|ring| {
            (0..ring.len())
                .filter(|&k| {
                    let a = DVec3::from(ring[k]);
                    let b = DVec3::from(ring[(k + 1) % ring.len()]);
                    l.distance(a) < 1e-6 && l.distance(b) < 1e-6
                })
                .count()
        })
        .sum()
}

#[test]
fn rejecting_an_adjacency_removes_its_edge_and_its_trimming() {
    let ex = room();
    let auto = ex.assemble(&Decisions::new()).model;
    // A pair whose edge bounds both planes' polygons (an enclosed face on each side).
    let (a, b, line) = auto
        .edges
        .iter()
        .find_map(|e| {
            let [a, b] = e.planes;
            let line = ex.planes[a].meet(&ex.planes[b]).unwrap();
            (segments_on_line(&auto, a, &line) > 0 && segments_on_line(&auto, b, &line) > 0)
                .then_some((a, b, line))
        })
        .expect("some edge trims both of its planes");

    let mut d = Decisions::new();
    d.set(a, b, Decision::Reject);
    let asm = ex.assemble(&d);
    let m = &asm.model;
    let report = asm.adjacencies.iter().find(|r| r.planes == [a, b]).unwrap();
    assert_eq!(report.verdict, Verdict::Rejected);
    assert!(!report.kept);
    assert!(
        m.edges.iter().all(|e| e.planes != [a, b]),
        "edge on [{a}, {b}] survived"
    );
    // A vertex on both planes survives only where two other kept lines still meet at it.
    for (k, v) in m.vertices.iter().enumerate() {
        if v.planes.contains(&a) && v.planes.contains(&b) {
            let incident = m.edges.iter().filter(|e| e.vertices.contains(&k)).count();
            assert!(
                incident >= 2,
                "vertex {k} {:?} kept by nothing else",
                v.planes
            );
        }
    }
    assert!(m.vertices.iter().all(|v| v.planes != vec![a, b]));
    assert_eq!(
        segments_on_line(m, a, &line),
        0,
        "plane {a} still trimmed by [{a}, {b}]"
    );
    assert_eq!(
        segments_on_line(m, b, &line),
        0,
        "plane {b} still trimmed by [{a}, {b}]"
    );
    assert!(m.plane_area(a) > 0.0 && m.plane_area(b) > 0.0);
    assert!(m.edges.len() < auto.edges.len());
}

#[test]
fn accepting_a_rejected_adjacency_brings_the_same_model_back() {
    let ex = room();
    let auto = ex.assemble(&Decisions::new()).model;
    let (a, b) = busiest_pair(&auto);
    let mut d = Decisions::new();
    d.set(a, b, Decision::Reject);
    assert_ne!(ex.assemble(&d).model, auto);
    d.set(a, b, Decision::Accept);
    assert_eq!(ex.assemble(&d).model, auto);
}

#[test]
fn accept_keeps_an_adjacency_that_verification_drops() {
    let ex = room();
    let strict = AssembleParams {
        max_mu_frac: 0.0,
        max_mu_rms: 0.0,
        ..AssembleParams::default()
    };
    let run = |d: &Decisions| assemble(&ex.planes, &ex.init, &ex.cameras, d, &strict).unwrap();
    let none = run(&Decisions::new());
    assert!(none
        .adjacencies
        .iter()
        .all(|r| r.verdict == Verdict::HighResidual));
    assert!(none.model.edges.is_empty());
    let pair = ex.init.adjacencies[0].planes;
    let mut d = Decisions::new();
    d.set(pair[0], pair[1], Decision::Accept);
    let one = run(&d);
    let r = one.adjacencies.iter().find(|r| r.planes == pair).unwrap();
    assert_eq!(r.verdict, Verdict::Accepted);
    assert!(!one.model.edges.is_empty());
    assert!(one.model.edges.iter().all(|e| e.planes == pair));
}

#[test]
fn assembly_is_deterministic() {
    let ex = room();
    assert_eq!(
        ex.assemble(&Decisions::new()),
        ex.assemble(&Decisions::new())
    );
}

#[test]
fn accepting_two_parallel_planes_is_refused_with_the_reason() {
    let ex = room();
    // Floor and ceiling of the room are parallel.
    let (floor, ceiling) = (0..ex.planes.len())
        .flat_map(|i| (i + 1..ex.planes.len()).map(move |j| (i, j)))
        .find(|&(i, j)| ex.planes[i].normal.dot(ex.planes[j].normal).abs() > 0.9999)
        .unwrap();
    let mut d = Decisions::new();
    d.set(floor, ceiling, Decision::Accept);
    let err = refusal(ex, &d);
    assert!(
        err.contains("cannot accept") && err.contains("degrees"),
        "{err}"
    );
}

#[test]
fn a_decision_naming_a_missing_plane_is_refused() {
    let ex = room();
    let mut d = Decisions::new();
    d.set(1, 999, Decision::Reject);
    let err = refusal(ex, &d);
    assert!(err.contains("plane 999, which does not exist"), "{err}");
}

/// Why `assemble` refuses these decisions on `ex`; panics if it accepts them.
fn refusal(ex: &Exact, d: &Decisions) -> String {
    assemble(
        &ex.planes,
        &ex.init,
        &ex.cameras,
        d,
        &AssembleParams::default(),
    )
    .unwrap_err()
    .to_string()
}

fn write(dir: &std::path::Path, text: &str) -> std::path::PathBuf {
    let p = dir.join("decisions.json");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn decision_files_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = Decisions::new();
    d.set(3, 1, Decision::Reject);
    d.set(0, 4, Decision::Accept);
    let p = dir.path().join("decisions.json");
    d.save(&p).unwrap();
    assert_eq!(Decisions::load(&p).unwrap(), d);
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(text.contains("\"reject\"") && text.contains("[\n        1,\n        3\n      ]"));
}

#[test]
fn malformed_decision_files_are_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    for (text, expect) in [
        ("{\"decisions\": [", "malformed JSON"),
        (
            "{\"decisions\": [{\"planes\": [1, 2], \"decision\": \"maybe\"}]}",
            "unknown variant",
        ),
        (
            "{\"decisions\": [{\"planes\": [1], \"decision\": \"accept\"}]}",
            "malformed JSON",
        ),
        (
            "{\"decisions\": [{\"planes\": [2, 2], \"decision\": \"accept\"}]}",
            "with itself",
        ),
        (
            "{\"decisions\": [{\"planes\": [1, 2], \"decision\": \"accept\"}, \
              {\"planes\": [2, 1], \"decision\": \"reject\"}]}",
            "both name planes [1, 2]",
        ),
        ("{\"choices\": []}", "unknown field"),
    ] {
        let p = write(dir.path(), text);
        let err = Decisions::load(&p).unwrap_err().to_string();
        assert!(
            err.contains("decisions.json") && err.contains(expect),
            "{text}: {err}"
        );
    }
}
