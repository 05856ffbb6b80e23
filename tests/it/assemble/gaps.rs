//! Gap closing and open ends (`assemble::close`, `assemble::extent`): ends that do not creep
//! with the number of views, inferred corners that are real corners, the paper's behaviour
//! with gap closing off, and every candidate reported with its evidence.

use crate::support::assemble as assemble_support;

use assemble_support::*;
use glam::DVec3;
use topogs::assemble::{assemble, AssembleParams, ClosingVerdict, Decisions, Gap};
use topogs::init::{self, InitParams};
use topogs::scene::synthetic::{generate, SceneSpec};

fn open_ends(asm: &topogs::assemble::Assembly) -> Vec<([usize; 2], DVec3)> {
    asm.gaps
        .iter()
        .filter_map(|g| match g {
            Gap::OpenEnd {
                planes, position, ..
            } => Some((*planes, DVec3::from(*position))),
            _ => None,
        })
        .collect()
}

/// The demo from exact input at 24 and at 200 views: each open end of one run against the
/// nearest open end of the same plane pair in the other. With the ends taken as the maximum
/// over views they crept outward with more views; the median of the views' own ends does not.
#[test]
fn open_ends_do_not_creep_with_the_number_of_views() {
    let few = exact("demo_room", 24);
    let many = exact("demo_room", 200);
    let params = AssembleParams {
        gap_closing: false,
        ..Default::default()
    };
    let run = |ex: &Exact| {
        assemble(
            &ex.planes,
            &ex.init,
            &ex.cameras,
            &Decisions::new(),
            &params,
        )
        .unwrap()
    };
    let (a, b) = (open_ends(&run(&few)), open_ends(&run(&many)));
    let mut dists = Vec::new();
    for (pair, x) in &a {
        let d = b
            .iter()
            .filter(|(p, _)| p == pair)
            .map(|(_, y)| y.distance(*x))
            .fold(f64::INFINITY, f64::min);
        if d.is_finite() {
            dists.push(d);
        }
    }
    dists.sort_by(f64::total_cmp);
    let within = dists.iter().filter(|&&d| d <= 0.02).count();
    println!(
        "open ends: 24 views {}, 200 views {}; {} pairs in both, {within} within 2 cm; \
         distances (cm): {:?}",
        a.len(),
        b.len(),
        dists.len(),
        dists
            .iter()
            .map(|d| (d * 1000.0).round() / 10.0)
            .collect::<Vec<_>>()
    );
    assert!(dists.len() >= 10, "too few shared open ends to compare");
    // Ends where the two camera sets see different stretches of a line differ by decimetres
    // whatever the rule; the rest must agree.
    assert!(
        within * 10 >= dists.len() * 8,
        "only {within} of {} shared open ends agree within 2 cm",
        dists.len()
    );
    assert!(
        dists[dists.len() / 2] <= 0.01,
        "median {:.3} m",
        dists[dists.len() / 2]
    );
}

#[test]
fn with_gap_closing_off_nothing_is_inferred() {
    let ex = exact("demo_room", 24);
    let off = AssembleParams {
        gap_closing: false,
        ..Default::default()
    };
    let asm = assemble(&ex.planes, &ex.init, &ex.cameras, &Decisions::new(), &off).unwrap();
    assert!(asm.closings.is_empty());
    assert!(asm.model.vertices.iter().all(|v| !v.inferred));
    assert!(asm.model.edges.iter().all(|e| !e.inferred));
}

/// On the demo's own initialization (noisy priors), every corner gap closing infers lies on
/// its three planes, had strong evidence, and most are real corners; rejecting one keeps it
/// open.
#[test]
fn inferred_corners_on_the_demo_are_evidenced_and_can_be_rejected() {
    let spec = SceneSpec::builtin("demo_room").unwrap();
    let ds = generate(&spec).unwrap();
    let init = init::run(&ds, &InitParams::default(), &|_| {}).unwrap();
    let planes = init.plane_params();
    let cameras: Vec<_> = ds.views.iter().map(|v| v.camera).collect();
    let params = AssembleParams::default();
    let asm = assemble(&planes, &init, &cameras, &Decisions::new(), &params).unwrap();
    let gt = &ds.gt.as_ref().unwrap().model;
    let mut near_gt = 0;
    let inferred: Vec<_> = asm.model.vertices.iter().filter(|v| v.inferred).collect();
    for v in &inferred {
        let x = DVec3::from(v.position);
        for &p in &v.planes {
            let n = planes[p].normal;
            assert!(
                (n.dot(x) + planes[p].d).abs() < 1e-6,
                "vertex off plane {p}"
            );
        }
        let d = gt
            .vertices
            .iter()
            .map(|g| DVec3::from(g.position).distance(x))
            .fold(f64::INFINITY, f64::min);
        near_gt += usize::from(d <= 0.1);
    }
    println!(
        "{} candidates, {} inferred vertices, {near_gt} within 10 cm of a GT vertex",
        asm.closings.len(),
        inferred.len()
    );
    assert!(!inferred.is_empty(), "nothing inferred on the demo");
    assert!(
        near_gt * 2 >= inferred.len(),
        "inferred corners are mostly not real"
    );
    for c in &asm.closings {
        if c.verdict == ClosingVerdict::Closed && c.planes.len() == 3 {
            assert!(
                c.evidence_m.iter().all(|&d| d <= params.close_max_dist_m),
                "{c:?}"
            );
        }
    }
    let corner = asm
        .closings
        .iter()
        .find(|c| c.closed() && c.planes.len() == 3)
        .expect("a closed corner");
    let mut decisions = Decisions::new();
    decisions.set_corner(
        corner.planes.clone().try_into().unwrap(),
        topogs::assemble::Decision::Reject,
    );
    let again = assemble(&planes, &init, &cameras, &decisions, &params).unwrap();
    let c = again
        .closings
        .iter()
        .find(|c| c.planes == corner.planes)
        .unwrap();
    assert_eq!(c.verdict, ClosingVerdict::Rejected);
    assert!(again.model.vertices.iter().filter(|v| v.inferred).count() < inferred.len());
}
