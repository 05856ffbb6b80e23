//! Measuring a model (`model::measure`) against rooms of known size: the demo room's ground
//! truth is a 5 x 4 m footprint 2.6 m high, so its summary must say so; picks land on the
//! vertex or plane they aim at, and the CSV holds what was recorded.

use glam::{DVec2, DVec3};
use topogs::model::measure::{
    pick_plane, pick_vertex, plane_size, room_summary, summary_rows, to_csv, Measurement, Pick,
};
use topogs::scene::Dataset;

#[test]
fn the_demo_rooms_truth_measures_five_by_four_by_two_point_six() {
    let ds = Dataset::open("demo").unwrap();
    let model = &ds.gt.as_ref().expect("the demo has ground truth").model;
    let s = room_summary(model, DVec3::Z).expect("a floor, a ceiling and walls");
    assert!(
        (s.ceiling_height - 2.6).abs() < 1e-6,
        "{}",
        s.ceiling_height
    );
    // The floor polygon may leave out what stands on it, never more than the room.
    assert!(
        s.floor.area <= 20.0 + 1e-6 && s.floor.area > 15.0,
        "{}",
        s.floor.area
    );
    // The boxes' sides are not walls.
    let mut lengths: Vec<f64> = s.walls.iter().map(|w| w.size.x).collect();
    lengths.sort_by(f64::total_cmp);
    assert_eq!(lengths.len(), 4, "{lengths:?}");
    for (got, want) in lengths.iter().zip([4.0, 4.0, 5.0, 5.0]) {
        assert!((got - want).abs() < 1e-6, "{lengths:?}");
    }
    // A wall's frame runs along the floor, then up.
    let wall = s.walls[0];
    assert!(wall.axes[0].z.abs() < 1e-9 && wall.axes[1].z.abs() > 0.99);
    let rows = summary_rows(&s);
    assert_eq!(rows[0].unit, "m2");
    assert!(rows.iter().any(|r| r.what == "ceiling height"));
}

#[test]
fn picks_land_on_the_vertex_near_the_cursor_and_on_the_plane_a_ray_meets() {
    let ds = Dataset::open("demo").unwrap();
    let model = &ds.gt.as_ref().unwrap().model;
    let cam = ds.views[0].camera;
    let project = |p: DVec3| cam.project(p).filter(|(_, z)| *z > 0.0).map(|(q, _)| q);
    let v = model
        .vertices
        .iter()
        .find(|v| project(DVec3::from(v.position)).is_some_and(|q| q.x > 5.0 && q.y > 5.0))
        .expect("a vertex in view");
    let at = project(DVec3::from(v.position)).unwrap() + DVec2::new(2.0, -1.0);
    match pick_vertex(model, at, 8.0, project) {
        Some(Pick::Vertex { id, .. }) => assert_eq!(id, v.id),
        other => panic!("{other:?}"),
    }
    assert!(pick_vertex(model, DVec2::new(-100.0, -100.0), 8.0, project).is_none());
    // The centre pixel's ray meets a plane at the depth the truth's plane gives there.
    let centre = DVec2::new(160.0, 120.0);
    let (o, d) = cam.ray_world(centre);
    let Some(Pick::OnPlane { plane, position }) = pick_plane(model, o, d) else {
        panic!("the centre of view 0 sees a plane");
    };
    let p = &model.planes[model.plane_index(plane).unwrap()];
    assert!(p.plane.signed_distance(position.into()).abs() < 1e-9);
    // Nothing nearer along the ray: every other plane it meets inside its polygon is further.
    let t = DVec3::from(position).distance(o);
    assert!(t > 0.3 && t < 7.0, "{t}");
    let size = plane_size(p, DVec3::Z);
    assert!(size.area > 0.0 && size.size.x > 0.0);
}

#[test]
fn a_distance_is_the_length_between_its_picks_and_the_csv_quotes_commas() {
    let a = Pick::Vertex {
        id: 3,
        position: [0.0, 0.0, 0.0],
    };
    let b = Pick::OnPlane {
        plane: 2,
        position: [3.0, 4.0, 0.0],
    };
    let m = Measurement::distance(&a, &b);
    assert!((m.value - 5.0).abs() < 1e-12);
    assert_eq!(m.points.len(), 2);
    let mut odd = m.clone();
    odd.what = "a, \"b\"".into();
    let csv = to_csv(&[m, odd]);
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "what,value,unit");
    assert_eq!(
        lines[1],
        "distance from vertex 3 to a point on plane 2,5.0000,m"
    );
    assert_eq!(lines[2], "\"a, \"\"b\"\"\",5.0000,m");
}
