//! The observed ground truth (`gt/observed.json`): what the synthetic views see of each GT
//! plane, edge and vertex, the observed truth built from it, and evaluation against it by
//! default (`--all` for everything). Known answers: the observed truth scores 1.0 against
//! itself, it is a part of the whole truth, an element hidden from every view is not observed,
//! and an older dataset without the file falls back to all of the truth, saying so.

use crate::support;

use glam::DVec3;
use topogs::eval::{evaluate_ground_truth, EvalParams, Truth};
use topogs::model::StructuredModel;
use topogs::scene::observed::ObservedParams;
use topogs::scene::synthetic::observed::{record, ViewTruth};
use topogs::scene::synthetic::{generate, truth, world::World, SceneSpec};
use topogs::scene::{Camera, Dataset, Intrinsics, Observed};

fn small_params() -> EvalParams {
    // Fewer samples than the protocol's 200k: the known answers hold at any count.
    EvalParams {
        samples: 20_000,
        ..EvalParams::default()
    }
}

fn small_demo() -> Dataset {
    generate(&support::small_spec("demo_room", 8, 160, 120)).expect("demo generates")
}

fn observed_of(ds: &Dataset) -> (&StructuredModel, &Observed) {
    let gt = ds.gt.as_ref().expect("ground truth");
    (&gt.model, gt.observed.as_ref().expect("observations"))
}

#[test]
fn the_observed_truth_scores_one_against_the_observed_truth() {
    let ds = small_demo();
    let (model, obs) = observed_of(&ds);
    let seen = obs.restrict(model);
    assert!(seen.validate().is_ok());
    assert!(!seen.edges.is_empty() && !seen.vertices.is_empty());
    let gt = ds.gt.as_ref().unwrap();
    let (m, _) = evaluate_ground_truth(&seen, gt, Truth::Observed, &small_params()).unwrap();
    assert_eq!(m.truth, Truth::Observed);
    assert_eq!((m.chamfer_cm, m.fscore_pct), (0.0, 100.0));
    for (t, s) in &m.topology {
        assert_eq!(
            (s.vertex_f, s.edge_f, s.plane_f),
            (1.0, 1.0, 1.0),
            "at {t} m"
        );
        assert_eq!(s.edges.gt, seen.edges.len());
    }
    // The same model against all of the truth misses what no view sees.
    let (all, _) = evaluate_ground_truth(&seen, gt, Truth::All, &small_params()).unwrap();
    assert_eq!(all.truth, Truth::All);
    let s = &all.topology["0.05"];
    assert!(s.planes.gt > s.planes.matched, "{s:?}");
    assert!(s.vertex_f < 1.0 && s.edge_f < 1.0, "{s:?}");
}

#[test]
fn the_observed_truth_is_a_part_of_the_whole_truth() {
    let ds = small_demo();
    let (model, obs) = observed_of(&ds);
    let seen = obs.restrict(model);
    let c = obs.counts(model);
    assert!(c.planes <= c.planes_total && c.edges <= c.edges_total);
    assert!(c.vertices <= c.vertices_total);
    assert_eq!(seen.planes.len(), c.planes);
    assert!(seen.planes.len() < model.planes.len());
    // Planes are cut to what the views see: never more than the whole, and the floor (behind
    // the boxes) less.
    let mut cut = 0;
    for (k, p) in seen.planes.iter().enumerate() {
        let whole = model.plane_index(p.id).unwrap();
        let (a, w) = (seen.plane_area(k), model.plane_area(whole));
        assert!(a > 0.0 && a <= w + 1e-6, "plane {}: {a} of {w} m2", p.id);
        assert_eq!(
            (p.plane.normal, p.plane.d),
            (
                model.planes[whole].plane.normal,
                model.planes[whole].plane.d
            )
        );
        cut += usize::from(a < w - 1e-4);
    }
    assert!(cut >= 1, "no plane is seen only in part");
    // Every observed edge lies on a GT edge of the same two planes, within it.
    for e in &seen.edges {
        let end = |k: usize| {
            DVec3::from(seen.vertices[seen.vertex_index(e.vertices[k]).unwrap()].position)
        };
        let (a, b) = (end(0), end(1));
        let on_gt = model.edges.iter().any(|g| {
            let ga =
                DVec3::from(model.vertices[model.vertex_index(g.vertices[0]).unwrap()].position);
            let gb =
                DVec3::from(model.vertices[model.vertex_index(g.vertices[1]).unwrap()].position);
            let inside =
                |x: DVec3| (x.distance(ga) + x.distance(gb) - ga.distance(gb)).abs() < 1e-9;
            g.planes == e.planes && inside(a) && inside(b)
        });
        assert!(on_gt, "edge {} ({a}, {b}) is on no GT edge", e.id);
    }
    // No view index points past the views.
    let n = ds.views.len();
    assert!(obs.edges.iter().flat_map(|e| &e.views).all(|v| v.view < n));
    assert!(obs.planes.iter().flat_map(|p| &p.views).all(|v| v.view < n));
}

#[test]
fn on_the_demo_room_a_fifth_of_the_planes_and_half_of_the_vertices_are_never_seen() {
    // The built-in demo as bench and the app use it (24 views at 320x240).
    let ds = Dataset::demo().unwrap();
    let (model, obs) = observed_of(&ds);
    let c = obs.counts(model);
    println!("demo_room observes {c}");
    assert_eq!((c.planes, c.planes_total), (20, 25), "{c}");
    assert_eq!((c.vertices, c.vertices_total), (20, 40), "{c}");
    assert_eq!(c.edges_total, 60);
    assert!((30..=50).contains(&c.edges), "{c}");
    // Some observed edges are seen only in part (a box in front of a floor-wall edge).
    let partial = obs
        .edges
        .iter()
        .filter(|e| e.observed && e.segments != [[0.0, 1.0]])
        .count();
    assert!(partial >= 3, "{partial} partly seen edges");
}

/// Whether a camera sees the point: in front of its plane, inside the image, nothing between.
fn sees(world: &World, cam: &Camera, x: DVec3, normal: DVec3, d: f64) -> bool {
    let k = cam.intrinsics;
    let c = cam.center();
    let Some((p, _)) = cam.project(x) else {
        return false;
    };
    let inside = p.x >= 0.0 && p.y >= 0.0 && p.x < k.width as f64 && p.y < k.height as f64;
    let clear = world
        .intersect(c, x - c)
        .is_none_or(|h| h.t >= 1.0 - 1e-4 / (x - c).length());
    normal.dot(c) + d > 0.0 && inside && clear
}

#[test]
fn a_point_is_in_a_planes_observed_region_exactly_when_a_view_sees_it() {
    use geo::Contains;
    use topogs::model::geometry::PlaneFrame;
    let spec = support::small_spec("demo_room", 8, 160, 120);
    let world = World::build(&spec);
    let ds = generate(&spec).unwrap();
    let (model, obs) = observed_of(&ds);
    let cams: Vec<Camera> = ds.views.iter().map(|v| v.camera).collect();
    let (mut agree, mut total, mut seen_points) = (0usize, 0usize, 0usize);
    for (p, o) in model.planes.iter().zip(&obs.planes) {
        let frame = PlaneFrame::new(p.plane.normal, p.plane.d);
        let region: Vec<_> = o.polygons.iter().map(|q| frame.to_geo(q)).collect();
        let n = p.plane.normal;
        for x in topogs::eval::sampling::sample_plane(p, 300, p.id as u64) {
            let q = frame.to_2d(x);
            let inside = region
                .iter()
                .any(|r| r.contains(&geo::Point::new(q.x, q.y)));
            // Only views that show the plane at all count (as in the recorder).
            let seen = o
                .views
                .iter()
                .any(|v| sees(&world, &cams[v.view], x, n, p.plane.d));
            total += 1;
            agree += usize::from(inside == seen);
            seen_points += usize::from(seen);
        }
    }
    println!("{agree} of {total} sample points agree, {seen_points} seen");
    // Points within rounding of a shadow line may go either way; nothing else may.
    assert!(
        agree as f64 >= 0.995 * total as f64,
        "{agree} of {total} agree"
    );
    assert!(
        seen_points > total / 2 && seen_points < total,
        "{seen_points} of {total} seen"
    );
}

/// An empty room with one box, and one camera in front of the box looking at it.
fn one_box_world() -> (World, truth::Truth, Camera) {
    let mut spec = SceneSpec::builtin("demo_room").unwrap();
    spec.boxes.truncate(1);
    spec.boxes[0].center = [2.5, 2.0];
    spec.boxes[0].yaw_deg = 0.0;
    spec.boxes[0].size = [1.0, 1.0, 0.8];
    let world = World::build(&spec);
    let t = truth::build(&world);
    let cam = Camera::look_at(
        Intrinsics::from_fov(160, 120, 70.0),
        DVec3::new(2.5, 0.3, 1.5),
        DVec3::new(2.5, 2.0, 0.4),
        DVec3::Z,
    );
    (world, t, cam)
}

/// The GT edge whose two end points are the given positions.
fn edge_between(model: &StructuredModel, a: DVec3, b: DVec3) -> usize {
    let pos = |id: usize| DVec3::from(model.vertices[model.vertex_index(id).unwrap()].position);
    model
        .edges
        .iter()
        .position(|e| {
            let (p, q) = (pos(e.vertices[0]), pos(e.vertices[1]));
            (p.distance(a) < 1e-9 && q.distance(b) < 1e-9)
                || (p.distance(b) < 1e-9 && q.distance(a) < 1e-9)
        })
        .expect("edge exists")
}

#[test]
fn an_edge_hidden_behind_the_box_is_not_observed_even_where_its_planes_show_around_it() {
    let (world, t, cam) = one_box_world();
    let k = cam.intrinsics;
    // A forged plane-id image in which every pixel window holds every plane, so that only the
    // frustum and the ray cast decide.
    let ids: Vec<i32> = (0..k.pixel_count())
        .map(|i| (i % t.model.planes.len()) as i32)
        .collect();
    let view = ViewTruth {
        name: "v".into(),
        camera: cam,
        plane_ids: &ids,
    };
    let params = ObservedParams {
        window_px: 4,
        ..ObservedParams::default()
    };
    let obs = record(&world, &t.model, &[view], &params);
    // Box spans x 2..3, y 1.5..2.5, z 0..0.8; the camera looks from y = 0.3.
    let front_top = edge_between(
        &t.model,
        DVec3::new(2.0, 1.5, 0.8),
        DVec3::new(3.0, 1.5, 0.8),
    );
    let back_bottom = edge_between(
        &t.model,
        DVec3::new(2.0, 2.5, 0.0),
        DVec3::new(3.0, 2.5, 0.0),
    );
    assert!(obs.edges[front_top].observed, "{:?}", obs.edges[front_top]);
    assert_eq!(obs.edges[front_top].segments, vec![[0.0, 1.0]]);
    assert!(
        !obs.edges[back_bottom].observed,
        "{:?}",
        obs.edges[back_bottom]
    );
    // The room's corner behind the camera is outside the frustum.
    let behind = edge_between(
        &t.model,
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(5.0, 0.0, 0.0),
    );
    assert!(!obs.edges[behind].observed);
    let v_back = t
        .model
        .vertices
        .iter()
        .position(|v| DVec3::from(v.position).distance(DVec3::new(2.0, 2.5, 0.0)) < 1e-9)
        .unwrap();
    assert!(!obs.vertices[v_back].observed);
    let v_front = t
        .model
        .vertices
        .iter()
        .position(|v| DVec3::from(v.position).distance(DVec3::new(2.0, 1.5, 0.8)) < 1e-9)
        .unwrap();
    assert!(obs.vertices[v_front].observed);
}

#[test]
fn with_the_true_plane_ids_a_plane_facing_away_is_not_observed() {
    let (world, t, cam) = one_box_world();
    let c = DVec3::new(2.5, 2.0, 1.3);
    let r = topogs::scene::synthetic::render::render(&world, &t, &cam, c);
    let view = ViewTruth {
        name: "v".into(),
        camera: cam,
        plane_ids: &r.plane,
    };
    let obs = record(&world, &t.model, &[view], &ObservedParams::default());
    let plane_with_normal = |n: DVec3, z: f64| {
        t.model
            .planes
            .iter()
            .position(|p| {
                p.plane.normal.distance(n) < 1e-9
                    && (p.plane.d + n.dot(DVec3::new(2.5, 2.0, z))).abs() < 0.51
            })
            .unwrap()
    };
    // The box's back side faces +y, away from the camera; its front side faces it.
    let back = plane_with_normal(DVec3::Y, 0.4);
    let front = plane_with_normal(-DVec3::Y, 0.4);
    assert!(!obs.planes[back].observed && obs.planes[back].views.is_empty());
    assert!(obs.planes[front].observed);
    assert!(obs.planes[front].views[0].pixels >= 100.0);
    // Its edge with the top is seen over its whole length in the true image too.
    let front_top = edge_between(
        &t.model,
        DVec3::new(2.0, 1.5, 0.8),
        DVec3::new(3.0, 1.5, 0.8),
    );
    assert_eq!(obs.edges[front_top].segments, vec![[0.0, 1.0]]);
    assert!(obs.edges[front_top].views[0].pixels >= 20.0);
}

#[test]
fn observations_round_trip_and_an_older_dataset_falls_back_to_all_of_the_truth() {
    let ds = generate(&support::small_spec("demo_room", 3, 160, 120)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    ds.save(dir.path()).unwrap();
    let back = Dataset::load(dir.path()).unwrap();
    assert_eq!(
        back.gt.as_ref().unwrap().observed,
        ds.gt.as_ref().unwrap().observed
    );
    let path = dir.path().join("gt/observed.json");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(
        text.contains("\"version\": 1"),
        "versioned: {}",
        &text[..80]
    );

    // A newer version is refused, naming the file.
    std::fs::write(&path, text.replacen("\"version\": 1", "\"version\": 99", 1)).unwrap();
    let err = Dataset::load(dir.path()).unwrap_err().to_string();
    assert!(err.contains("observed.json") && err.contains("99"), "{err}");

    // Without the file: the whole truth, and the metrics say so.
    std::fs::remove_file(&path).unwrap();
    let old = Dataset::load(dir.path()).unwrap();
    let gt = old.gt.as_ref().unwrap();
    assert!(gt.observed.is_none());
    let (m, _) = evaluate_ground_truth(&gt.model, gt, Truth::Observed, &small_params()).unwrap();
    assert_eq!(m.truth, Truth::All);
    assert_eq!(m.topology["0.05"].edge_f, 1.0);
}

#[test]
fn the_eval_command_scores_the_observed_part_by_default_and_everything_with_all() {
    let ds = generate(&support::small_spec("demo_room", 3, 160, 120)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    ds.save(dir.path()).unwrap();
    let gt_model = dir.path().join("gt/model.json");
    let run = |extra: &[&str], out: &str| {
        let out = dir.path().join(out);
        let r = support::succeeds(
            support::topogs(["eval"])
                .arg(&gt_model)
                .arg(dir.path())
                .arg("--out")
                .arg(&out)
                .args(["--samples", "20000"])
                .args(extra),
        );
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        (String::from_utf8_lossy(&r.stdout).to_string(), json)
    };
    let (stdout, observed) = run(&[], "observed.json");
    assert!(stdout.contains("truth: observed"), "{stdout}");
    assert_eq!(observed["truth"], "observed");
    let (stdout, all) = run(&["--all"], "all.json");
    assert!(stdout.contains("truth: all"), "{stdout}");
    assert_eq!(all["truth"], "all");
    // The whole GT as the prediction: perfect against all of it; against the observed part its
    // unseen elements are false positives.
    assert_eq!(all["topology"]["0.05"]["edge_f"], 1.0);
    let f = observed["topology"]["0.05"]["edge_f"].as_f64().unwrap();
    assert!(f < 1.0, "{f}");
    assert_eq!(
        observed["observed"]["edges_total"],
        ds.gt.as_ref().unwrap().model.edges.len()
    );
}
