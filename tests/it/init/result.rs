//! `InitResult` as a hand-off: it survives serde, and its helpers give what the optimizer and
//! assembly read (plane per pixel, region contours, observations by reference).

use topogs::init::{self, InitParams, InitResult};
use topogs::scene::synthetic::{generate, SceneSpec};

fn demo() -> InitResult {
    let ds = generate(&SceneSpec::builtin("demo_room").expect("built in")).expect("generates");
    init::run(&ds, &InitParams::default(), &|_| {}).expect("init runs")
}

#[test]
fn init_result_round_trips_through_json_and_its_references_resolve() {
    let result = demo();
    let text = serde_json::to_string(&result).expect("serializes");
    let back: InitResult = serde_json::from_str(&text).expect("deserializes");
    // serde_json may round the last bit of a float on the way back, so compare structure and
    // integers exactly and floats to 1e-12.
    assert_eq!(back.views.len(), result.views.len());
    assert!(back
        .views
        .iter()
        .zip(&result.views)
        .all(|(a, b)| a.labels == b.labels && a.observations.len() == b.observations.len()));
    assert_eq!(back.adjacencies, result.adjacencies);
    for (a, b) in back.planes.iter().zip(&result.planes) {
        assert!((a.plane.d - b.plane.d).abs() < 1e-12 && a.regions == b.regions);
    }

    for a in &result.adjacencies {
        assert!(a.planes[0] < a.planes[1]);
        for &r in &a.observations {
            let o = result.observation(r);
            assert_eq!(o.adjacency, a.id);
            let mut planes = o.planes;
            planes.sort_unstable();
            assert_eq!(planes, a.planes);
            let v = &result.views[r.view];
            for (k, &region) in o.regions.iter().enumerate() {
                assert_eq!(v.regions[region].plane, Some(o.planes[k]));
            }
            // Every B_ij pixel belongs to one of the two regions.
            for &[x, y] in &o.boundary {
                let label = v.labels[(y * v.width + x) as usize];
                assert!(
                    o.regions.contains(&(label as usize)),
                    "pixel ({x}, {y}) is in region {label}"
                );
            }
        }
    }
    for (id, p) in result.planes.iter().enumerate() {
        assert_eq!(p.id, id);
        assert!((p.plane.normal.length() - 1.0).abs() < 1e-9);
        for r in &p.regions {
            assert_eq!(result.views[r.view].regions[r.region].plane, Some(id));
        }
    }
}

#[test]
fn plane_labels_and_region_boundaries_agree_with_the_region_labels() {
    let result = demo();
    let v = &result.views[3];
    let planes = v.plane_labels();
    for (p, &r) in v.labels.iter().enumerate() {
        let expect = if r < 0 {
            -1
        } else {
            v.regions[r as usize].plane.map_or(-1, |g| g as i32)
        };
        assert_eq!(planes[p], expect);
    }
    let region = (0..v.regions.len())
        .max_by_key(|&r| v.regions[r].pixels)
        .expect("a region");
    let contour = v.region_boundary(region);
    assert!(!contour.is_empty() && contour.len() < v.regions[region].pixels);
    for &[x, y] in &contour {
        assert_eq!(v.labels[(y * v.width + x) as usize], region as i32);
    }
}
