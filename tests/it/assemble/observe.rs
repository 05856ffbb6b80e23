//! The structure re-observed from rendered labels (`observe`), on exact inputs: the ground
//! truth's plane id per pixel stands for what a perfectly trained model renders. Re-observed
//! by initialization's own rules it must give most of the model exact initialization gives
//! (whose extents come from the ground-truth edges, not from pixels), and a
//! plane split in two ids with a centimetre between them must come back as one, with the
//! merge's evidence.

use crate::support::assemble as assemble_support;

use assemble_support::*;
use glam::DVec3;
use topogs::assemble::{assemble, AssembleParams, Decisions};
use topogs::init::{GlobalPlane, InitParams};
use topogs::model::geometry::Plane;
use topogs::observe::{reobserve, reobserve_with, FuseParams, MergeParams, Outcome, Reobserved};

fn gt_labels(ex: &Exact) -> Vec<Vec<i32>> {
    let gt = ex.dataset.gt.as_ref().unwrap();
    gt.plane_ids.iter().map(|p| p.clone().unwrap()).collect()
}

/// The model assembled from a re-observed structure, with the automatic decisions.
fn assemble_reobserved(ex: &Exact, r: &Reobserved) -> topogs::model::StructuredModel {
    assemble(
        &r.planes,
        &r.init,
        &ex.cameras,
        &Decisions::new(),
        &AssembleParams::default(),
    )
    .unwrap()
    .model
}

fn with_polygons(m: &topogs::model::StructuredModel) -> usize {
    m.planes.iter().filter(|p| !p.polygons.is_empty()).count()
}

#[test]
fn exact_labels_reobserved_give_the_exact_model() {
    let ex = exact("demo_room", 12);
    let labels = gt_labels(&ex);
    let r = reobserve(
        &ex.init,
        &ex.planes,
        &labels,
        &ex.cameras,
        &InitParams::default(),
        &MergeParams::default(),
    );
    assert!(r.merges.is_empty(), "exact planes merged: {:?}", r.merges);
    let want = ex.assemble(&Decisions::new()).model;
    let got = assemble_reobserved(&ex, &r);
    // Exact initialization takes its extents from the ground-truth edges; re-observation
    // from the pixels' B_ij, which end a pixel footprint or two (1-2 cm) away.
    for tol in [0.01, 0.02, 0.05] {
        let found = match_edges(&want, &got, tol).iter().flatten().count();
        let corners = match_vertices(&want, &got, tol).iter().flatten().count();
        println!("within {tol} m: {found} edges, {corners} vertices of the exact model");
    }
    let found = match_edges(&want, &got, 0.05).iter().flatten().count();
    let corners = match_vertices(&want, &got, 0.05).iter().flatten().count();
    println!(
        "exact: {} edges, {} vertices; re-observed {} edges, {} vertices",
        want.edges.len(),
        want.vertices.len(),
        got.edges.len(),
        got.vertices.len()
    );
    assert!(
        found * 10 >= want.edges.len() * 8,
        "{found} of {} edges",
        want.edges.len()
    );
    assert!(
        corners * 10 >= want.vertices.len() * 8,
        "{corners} of {} vertices",
        want.vertices.len()
    );
    assert_eq!(with_polygons(&got), with_polygons(&want));
}

#[test]
fn a_plane_rendered_as_two_ids_a_centimetre_apart_is_merged_with_its_evidence() {
    let ex = exact("demo_room", 12);
    let mut labels = gt_labels(&ex);
    // The floor: the plane whose normal is +z with the most pixels.
    let floor = (0..ex.planes.len())
        .filter(|&p| ex.planes[p].normal.dot(DVec3::Z) > 0.99)
        .max_by_key(|&p| labels.iter().flatten().filter(|&&q| q == p as i32).count())
        .unwrap();
    let twin = ex.planes.len();
    let mut planes = ex.planes.clone();
    let f = ex.planes[floor];
    planes.push(Plane::new(f.normal, f.d - 0.01));
    let mut init = ex.init.clone();
    init.planes.push(GlobalPlane {
        id: twin,
        plane: planes[twin],
        ..Default::default()
    });
    // Left half of every view's floor shows the twin, as a view with a 1% scale error would.
    for (l, cam) in labels.iter_mut().zip(&ex.cameras) {
        let w = cam.intrinsics.width as usize;
        for (i, q) in l.iter_mut().enumerate() {
            if *q == floor as i32 && i % w < w / 2 {
                *q = twin as i32;
            }
        }
    }
    let r = reobserve(
        &init,
        &planes,
        &labels,
        &ex.cameras,
        &InitParams::default(),
        &MergeParams::default(),
    );
    assert_eq!(r.merges.len(), 1, "{:?}", r.merges);
    let m = &r.merges[0];
    println!("{m}");
    let mut pair = [m.kept, m.absorbed];
    pair.sort_unstable();
    assert_eq!(pair, [floor, twin]);
    // 1 cm between the planes is more along the rays that meet the floor at a slant.
    assert!(m.median_gap_m > 0.009 && m.median_gap_m < 0.03, "{m}");
    assert!(m.views.len() >= 6, "{m}");
    assert!(r.init.planes[m.absorbed].regions.is_empty());
    let got = assemble_reobserved(&ex, &r);
    let want = ex.assemble(&Decisions::new()).model;
    assert_eq!(with_polygons(&got), with_polygons(&want));
}

/// The adjacency of exact initialization seen in the most views, as (a, b).
fn best_seen_pair(ex: &Exact) -> (usize, usize) {
    let a = ex
        .init
        .adjacencies
        .iter()
        .max_by_key(|a| (a.observations.len(), std::cmp::Reverse(a.planes)))
        .unwrap();
    (a.planes[0], a.planes[1])
}

fn has_pair(r: &Reobserved, a: usize, b: usize) -> bool {
    r.init.adjacencies.iter().any(|x| x.planes == [a, b])
}

/// `ex` re-observed from `labels` under `planes`, with the default init and merge parameters.
fn reobserve_as(
    ex: &Exact,
    planes: &[Plane],
    labels: &[Vec<i32>],
    fuse: &FuseParams,
) -> Reobserved {
    reobserve_with(
        &ex.init,
        planes,
        labels,
        &ex.cameras,
        &InitParams::default(),
        &MergeParams::default(),
        fuse,
    )
}

/// A plane the render lost (its pixels rendered by no plane, as where free Gaussians win
/// them) keeps the adjacencies initialization observed, which the planes still explain; with
/// the evidence not kept they are gone.
#[test]
fn an_adjacency_the_renders_lost_is_restored_from_initialization_and_reported() {
    let ex = exact("demo_room", 12);
    let (a, b) = best_seen_pair(&ex);
    let mut labels = gt_labels(&ex);
    for l in &mut labels {
        for q in l.iter_mut().filter(|q| **q == b as i32) {
            *q = -1;
        }
    }
    let run = |fuse: &FuseParams| reobserve_as(&ex, &ex.planes, &labels, fuse);
    let lost = run(&FuseParams {
        enabled: false,
        ..Default::default()
    });
    assert!(!has_pair(&lost, a, b), "the render alone still has {a}-{b}");
    let r = run(&FuseParams::default());
    assert!(has_pair(&r, a, b), "{a}-{b} not restored");
    let restored: Vec<_> = r
        .evidence
        .iter()
        .filter(|e| e.planes == [a, b] && e.outcome == Outcome::Restored)
        .collect();
    let seen = ex
        .init
        .adjacencies
        .iter()
        .find(|x| x.planes == [a, b])
        .unwrap();
    assert_eq!(restored.len(), seen.observations.len(), "{:?}", r.evidence);
    println!("{}", restored[0]);
    // Plane b has regions again (initialization's pixels), so assembly bounds it.
    assert!(!r.init.planes[b].regions.is_empty());
    let model = assemble_reobserved(&ex, &r);
    let lost_model = assemble_reobserved(&ex, &lost);
    assert!(
        model.edges.len() > lost_model.edges.len(),
        "{} edges restored vs {} lost",
        model.edges.len(),
        lost_model.edges.len()
    );
    // b's pixels rendered as another, different plane c (another surface's Gaussians covering
    // b): the render lost b, which is no evidence against a-b, so it is restored too.
    let c = (0..ex.planes.len())
        .find(|&c| c != a && c != b && ex.planes[c].normal.dot(ex.planes[b].normal) < 0.5)
        .unwrap();
    let mut covered = gt_labels(&ex);
    for l in &mut covered {
        for q in l.iter_mut().filter(|q| **q == b as i32) {
            *q = c as i32;
        }
    }
    let r = reobserve_as(&ex, &ex.planes, &covered, &FuseParams::default());
    assert!(has_pair(&r, a, b), "{a}-{b} not restored under {c}");
    assert!(!r.init.planes[b].regions.is_empty());
}

/// An observation the trained planes no longer explain (one plane moved 30 cm) is not put
/// back, and one whose boundary the render covers with a third plane while it shows both
/// planes elsewhere is not either; both are reported with the reason.
#[test]
fn initialization_evidence_the_trained_planes_refuse_or_the_renders_contradict_stays_out() {
    let ex = exact("demo_room", 12);
    let (a, b) = best_seen_pair(&ex);
    let mut labels = gt_labels(&ex);
    for l in &mut labels {
        for q in l.iter_mut().filter(|q| **q == b as i32) {
            *q = -1;
        }
    }
    let mut moved = ex.planes.clone();
    moved[b] = Plane::new(moved[b].normal, moved[b].d + 0.3);
    let r = reobserve_as(&ex, &moved, &labels, &FuseParams::default());
    assert!(!has_pair(&r, a, b));
    assert!(r
        .evidence
        .iter()
        .any(|e| e.planes == [a, b] && e.outcome == Outcome::Unexplained));
    // A third plane c rendered over the band of b's pixels along a (an occluder in front
    // of the crease), b still rendered beyond it: the renders contradict a-b there.
    let c = (0..ex.planes.len()).find(|&c| c != a && c != b).unwrap();
    let mut labels = gt_labels(&ex);
    for (l, cam) in labels.iter_mut().zip(&ex.cameras) {
        let w = cam.intrinsics.width as usize;
        let h = l.len() / w;
        let near_a = |l: &[i32], x: usize, y: usize| {
            (y.saturating_sub(4)..(y + 5).min(h)).any(|yy| {
                (x.saturating_sub(4)..(x + 5).min(w)).any(|xx| l[yy * w + xx] == a as i32)
            })
        };
        let band: Vec<usize> = (0..l.len())
            .filter(|&i| l[i] == b as i32 && near_a(l, i % w, i / w))
            .collect();
        for i in band {
            l[i] = c as i32;
        }
    }
    let r = reobserve_as(&ex, &ex.planes, &labels, &FuseParams::default());
    assert!(!has_pair(&r, a, b));
    assert!(r
        .evidence
        .iter()
        .any(|e| e.planes == [a, b] && e.outcome == Outcome::Contradicted));
    // The user accepted the pair: kept against the renders, and counted as theirs.
    let keep = FuseParams {
        keep: vec![[a, b]],
        ..FuseParams::default()
    };
    let r = reobserve_as(&ex, &ex.planes, &labels, &keep);
    assert!(has_pair(&r, a, b));
    assert!(r
        .evidence
        .iter()
        .any(|e| e.init_planes == [a, b] && e.outcome == Outcome::Accepted));
}
