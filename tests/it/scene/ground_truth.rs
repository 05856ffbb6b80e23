//! The synthetic ground truth is consistent with itself and with the renders: vertices and
//! edges lie on their planes, polygons on theirs, the depth image is the named plane's depth,
//! and geometry seen in two views carries the same plane id in both.

use crate::support;

use glam::{DVec2, DVec3};
use topogs::model::geometry::PlaneFrame;
use topogs::scene::synthetic::{self, SceneSpec};

const SCENES: [&str; 4] = ["demo_room", "l_room", "cluttered", "sensor_room"];

fn plane_eq(model: &topogs::model::StructuredModel, id: usize) -> (DVec3, f64) {
    let p = &model.planes[model.plane_index(id).unwrap()];
    (p.plane.normal, p.plane.d)
}

#[test]
fn every_vertex_edge_and_polygon_lies_on_its_planes() {
    for name in SCENES {
        let spec = SceneSpec::builtin(name).unwrap();
        let world = synthetic::world::World::build(&spec);
        let m = synthetic::truth::build(&world).model;
        assert!(m.validate().is_ok());
        assert!(
            m.vertices.len() >= 8 && m.edges.len() >= 12,
            "{name}: too few elements"
        );
        for v in &m.vertices {
            assert!(
                v.planes.len() >= 3,
                "{name}: vertex {} has planes {:?}",
                v.id,
                v.planes
            );
            for &p in &v.planes {
                let (n, d) = plane_eq(&m, p);
                let r = n.dot(DVec3::from(v.position)) + d;
                assert!(
                    r.abs() < 1e-6,
                    "{name}: vertex {} off plane {p} by {r}",
                    v.id
                );
            }
        }
        for e in &m.edges {
            for vid in e.vertices {
                let x = DVec3::from(m.vertices[m.vertex_index(vid).unwrap()].position);
                for p in e.planes {
                    let (n, d) = plane_eq(&m, p);
                    assert!(
                        (n.dot(x) + d).abs() < 1e-6,
                        "{name}: edge {} end off plane {p}",
                        e.id
                    );
                }
            }
        }
        for p in &m.planes {
            let f = PlaneFrame::new(p.plane.normal, p.plane.d);
            for poly in &p.polygons {
                for x in poly.outer.iter().chain(poly.holes.iter().flatten()) {
                    assert!(
                        f.distance(DVec3::from(*x)).abs() < 1e-9,
                        "{name}: polygon of plane {} off its plane",
                        p.id
                    );
                }
            }
            assert!(m.plane_area(m.plane_index(p.id).unwrap()) > 1e-4);
        }
    }
}

#[test]
fn hidden_faces_are_not_planes() {
    // demo_room: box 1 stands against the y = 4 wall, so its back face is not in the model and
    // every box bottom (on the floor) is hidden.
    let spec = SceneSpec::builtin("demo_room").unwrap();
    let m = synthetic::truth::build(&synthetic::world::World::build(&spec)).model;
    let downward = m.planes.iter().filter(|p| p.plane.normal[2] < -0.5).count();
    assert_eq!(downward, 1, "only the ceiling faces down");
    let facing_wall = m
        .planes
        .iter()
        .filter(|p| (p.plane.normal[1] - 1.0).abs() < 1e-9 && (p.plane.d + 3.5).abs() < 1e-9)
        .count();
    assert_eq!(
        facing_wall, 0,
        "the back of the box against the wall is hidden"
    );
}

#[test]
fn rendered_depth_is_the_depth_of_the_named_plane() {
    for name in SCENES {
        let spec = support::small_spec(name, 4, 80, 60);
        let s = synthetic::generate_full(&spec).unwrap();
        let gt = s.dataset.gt.as_ref().unwrap();
        for (v, r) in s.dataset.views.iter().zip(&s.exact) {
            let (w, h) = (
                v.camera.intrinsics.width as usize,
                v.camera.intrinsics.height as usize,
            );
            let mut checked = 0;
            for i in 0..w * h {
                let pid = r.plane[i];
                assert!(
                    pid >= 0,
                    "{name}: a pixel of {} sees nothing inside a closed room",
                    v.name
                );
                let (n, d) = plane_eq(&gt.model, pid as usize);
                let (o, dir) = v
                    .camera
                    .ray_world(DVec2::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5));
                let t = -(n.dot(o) + d) / n.dot(dir);
                assert!(
                    (t - r.depth[i] as f64).abs() < 1e-4,
                    "{name} {} px {i}: depth {} vs plane {t}",
                    v.name,
                    r.depth[i]
                );
                checked += 1;
            }
            assert_eq!(checked, w * h);
        }
    }
}

#[test]
fn geometry_seen_in_two_views_has_one_plane_id() {
    for name in SCENES {
        let spec = support::small_spec(name, 6, 80, 60);
        let s = synthetic::generate_full(&spec).unwrap();
        let views = &s.dataset.views;
        let (mut agree, mut total) = (0usize, 0usize);
        for a in 0..views.len() {
            for b in 0..views.len() {
                if a == b {
                    continue;
                }
                let (ca, cb) = (&views[a].camera, &views[b].camera);
                let (wa, ha) = (ca.intrinsics.width as usize, ca.intrinsics.height as usize);
                for i in (0..wa * ha).step_by(7) {
                    let (o, dir) =
                        ca.ray_world(DVec2::new((i % wa) as f64 + 0.5, (i / wa) as f64 + 0.5));
                    let x = o + dir * s.exact[a].depth[i] as f64;
                    let Some((px, _)) = cb.project(x) else {
                        continue;
                    };
                    let k = cb.intrinsics;
                    if px.x < 0.0 || px.y < 0.0 || px.x >= k.width as f64 || px.y >= k.height as f64
                    {
                        continue;
                    }
                    // Cast b's ray through the exact reprojection, not a pixel centre.
                    let (ob, db) = cb.ray_world(px);
                    let Some(hit) = s.world.intersect(ob, db) else {
                        continue;
                    };
                    // x comes from f32 depth, within about 1e-6 m of the surface; a hit farther
                    // off is a different point: occluded in b, even by the same box when x lies
                    // a hair below its top edge and b's ray clips the top (0.07 mm off, seen in
                    // sensor_room).
                    if (hit.point - x).length() > 1e-5 {
                        continue;
                    }
                    total += 1;
                    let planes = &s.planes_from_face[hit.face];
                    agree += planes.contains(&(s.exact[a].plane[i] as usize)) as usize;
                }
            }
        }
        assert!(total > 1000, "{name}: too few co-visible samples ({total})");
        assert_eq!(
            agree,
            total,
            "{name}: {} of {total} co-visible points change plane id",
            total - agree
        );
    }
}
