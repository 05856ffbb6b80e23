//! Exact recovery: fed the ground-truth planes and ground-truth adjacency observations
//! (`assemble::testing::exact_init`), assembly reproduces the ground-truth model: every
//! observed vertex and edge within 1 mm, no extra ones, each fully bounded plane's area within
//! 1%. Ground-truth elements that no view observes (box faces turned to a wall, corners behind
//! boxes) cannot be recovered by any method; they are counted, printed and excluded, and the
//! pieces assembly builds of a partly observed edge must lie on that edge (their open ends
//! within a few pixel footprints of it).

use crate::support::assemble as assemble_support;

use assemble_support::*;
use topogs::assemble::{Decisions, Gap};

const TOL: f64 = 1e-3;
/// How far an open end may overrun its (unobserved) GT edge: a few pixel footprints.
const OPEN_END_OVERRUN: f64 = 0.05;

fn check_exact_recovery(name: &str, views: usize) {
    let ex = exact(name, views);
    let asm = ex.assemble(&Decisions::new());
    let (m, gt) = (&asm.model, &ex.gt);
    let obs = observed(&ex.dataset, &ex.init);
    let count = |v: &[bool]| v.iter().filter(|&&b| b).count();
    println!(
        "{name} ({views} views): GT {} planes, {} edges, {} vertices; observed {} planes, {} \
         edges, {} vertices (excluded as never observed: {} planes, {} edges, {} vertices); \
         assembled {} planes with area, {} edges, {} vertices, {} gaps",
        gt.planes.len(),
        gt.edges.len(),
        gt.vertices.len(),
        count(&obs.planes),
        count(&obs.edges),
        count(&obs.vertices),
        gt.planes.len() - count(&obs.planes),
        gt.edges.len() - count(&obs.edges),
        gt.vertices.len() - count(&obs.vertices),
        (0..m.planes.len())
            .filter(|&i| m.plane_area(i) > 0.0)
            .count(),
        m.edges.len(),
        m.vertices.len(),
        asm.gaps.len()
    );
    let mut failures = Vec::new();
    // Every observed GT vertex and edge is in the model.
    let gv = match_vertices(gt, m, TOL);
    for (i, x) in gv.iter().enumerate() {
        if obs.vertices[i] && x.is_none() {
            failures.push(format!(
                "GT vertex {i} {:?} {:?} missing",
                gt.vertices[i].position, gt.vertices[i].planes
            ));
        }
    }
    let ge = match_edges(gt, m, TOL);
    for (i, x) in ge.iter().enumerate() {
        if obs.edges[i] && x.is_none() {
            failures.push(format!(
                "GT edge {i} {:?} {:?} missing",
                gt.edges[i].planes,
                edge_ends(gt, i)
            ));
        }
    }
    // Nothing else: a model vertex is a GT vertex, or an open end on an unobserved GT edge; a
    // model edge is a GT edge, or a piece of an unobserved one.
    let mv = match_vertices(m, gt, TOL);
    let me = match_edges(m, gt, TOL);
    let mut partial_vertices = 0;
    let mut inferred_vertices = 0;
    for (i, x) in mv.iter().enumerate() {
        let p = m.vertices[i].position.into();
        match x {
            Some(k) if obs.vertices[*k] => {}
            // Gap closing may only infer a corner that is really there.
            Some(_) if m.vertices[i].inferred => inferred_vertices += 1,
            _ if m.vertices[i].inferred => failures.push(format!(
                "inferred vertex {i} {:?} {:?} is no GT vertex",
                m.vertices[i].position, m.vertices[i].planes
            )),
            _ if m.vertices[i].planes.len() == 2
                && (0..gt.edges.len())
                    .any(|e| !obs.edges[e] && near_gt_edge(gt, e, p, TOL, OPEN_END_OVERRUN)) =>
            {
                partial_vertices += 1
            }
            _ => failures.push(format!(
                "extra vertex {i} {:?} {:?}",
                m.vertices[i].position, m.vertices[i].planes
            )),
        }
    }
    let mut partial_edges = 0;
    let mut inferred_edges = 0;
    for (i, x) in me.iter().enumerate() {
        let [a, b] = edge_ends(m, i);
        match x {
            Some(k) if obs.edges[*k] => {}
            Some(_) if m.edges[i].inferred => inferred_edges += 1,
            _ if (0..gt.edges.len()).any(|e| {
                !obs.edges[e]
                    && gt.edges[e].planes == m.edges[i].planes
                    && near_gt_edge(gt, e, a, TOL, OPEN_END_OVERRUN)
                    && near_gt_edge(gt, e, b, TOL, OPEN_END_OVERRUN)
            }) =>
            {
                partial_edges += 1
            }
            _ => failures.push(format!(
                "extra edge {i} {:?} {:?}",
                m.edges[i].planes,
                [a, b]
            )),
        }
    }
    // Areas of the planes whose whole boundary was observed.
    let mut bounded = 0;
    for i in 0..gt.planes.len() {
        let all_seen = gt
            .edges
            .iter()
            .enumerate()
            .filter(|(_, e)| e.planes.contains(&i))
            .all(|(k, _)| obs.edges[k]);
        let (a, b) = (gt.plane_area(i), m.plane_area(i));
        if obs.planes[i] && all_seen {
            bounded += 1;
            if (a - b).abs() > 0.01 * a {
                failures.push(format!("plane {i} area {b:.4} m2, GT {a:.4} m2"));
            }
        } else {
            println!("  plane {i} not fully observed (excluded from the area check): area {b:.4} m2, GT {a:.4} m2");
        }
    }
    let open = asm
        .gaps
        .iter()
        .filter(|g| matches!(g, Gap::OpenEnd { .. }))
        .count();
    // Every corner that gap closing can infer (three planes seen near it) is in the model.
    let inferable = inferable_vertices(&ex.dataset, &ex.init, &obs, 0.03);
    for (k, &inf) in inferable.iter().enumerate() {
        if inf && gv[k].is_none() {
            failures.push(format!(
                "inferable GT vertex {k} {:?} {:?} not inferred",
                gt.vertices[k].position, gt.vertices[k].planes
            ));
        }
    }
    println!(
        "  {partial_edges} edge pieces and {partial_vertices} vertices lie on unobserved GT \
         edges; {inferred_vertices} inferred vertices and {inferred_edges} inferred edges are GT \
         elements ({} GT vertices inferable); {open} open edge ends reported as gaps; \
         {bounded} planes area-checked",
        count(&inferable)
    );
    // Same counts: no GT vertex or edge is matched twice.
    let mut hit: Vec<usize> = mv.iter().flatten().copied().collect();
    let n = hit.len();
    hit.sort_unstable();
    hit.dedup();
    if hit.len() != n {
        failures.push(format!(
            "{} model vertices duplicate a GT vertex",
            n - hit.len()
        ));
    }
    let mut hit: Vec<usize> = me.iter().flatten().copied().collect();
    let n = hit.len();
    hit.sort_unstable();
    hit.dedup();
    if hit.len() != n {
        failures.push(format!("{} model edges duplicate a GT edge", n - hit.len()));
    }
    assert!(failures.is_empty(), "{name}:\n{}", failures.join("\n"));
    assert_eq!(
        gv.iter()
            .zip(&obs.vertices)
            .filter(|(x, o)| x.is_some() && **o)
            .count(),
        count(&obs.vertices)
    );
}

#[test]
fn demo_room_is_recovered_exactly_from_exact_input() {
    check_exact_recovery("demo_room", 24);
}

#[test]
fn l_room_is_recovered_exactly_from_exact_input() {
    check_exact_recovery("l_room", 28);
}

#[test]
fn cluttered_is_recovered_exactly_from_exact_input() {
    check_exact_recovery("cluttered", 30);
}
