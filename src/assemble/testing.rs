//! Exact assembly inputs from synthetic ground truth, for tests and for measuring assembly
//! alone: the ground-truth planes as the planes, and per view an `InitResult` view whose
//! labels are the ground-truth plane-id image (one region per plane present), and adjacency
//! observations of the ground-truth adjacencies only: B_ij (from initialization's public
//! `boundary_pixels`) restricted to the pixels that really lie on the contact, that is near
//! the projected true line and, back-projected onto their own plane, near a ground-truth edge
//! of the pair (the segment, not its infinite line: just past a corner, occlusion pixels lie
//! on the line's extension).
//! Initialization's `view_observations` is not used here: its occlusion filter compares the
//! two planes' depths at pixels up to 2 px off the line, which at grazing views of the floor
//! drops real contacts (most box-floor pairs of demo_room), and its B_ij keeps occlusion
//! pixels of truly adjacent pairs. Corners come from initialization's `find_corners`.

use std::collections::BTreeMap;

use glam::{DVec2, DVec3};

use crate::init::topology::adjacency::{aggregate, boundary_pixels, find_corners, fit_line};
use crate::init::{AdjacencyObservation, Line2};
use crate::init::{GlobalPlane, InitParams, InitResult, Region, ViewInit};
use crate::model::geometry::{pixel_centre_at, pixel_centre_of, LineImage, Plane};
use crate::model::StructuredModel;
use crate::scene::{Camera, Dataset};

pub fn planes_of(model: &StructuredModel) -> Vec<Plane> {
    model.planes.iter().map(|p| p.plane).collect()
}

/// The exact `InitResult` of a dataset with ground truth (None without it), over the views
/// `use_view` selects. Global plane i is ground-truth plane i.
pub fn exact_init(
    dataset: &Dataset,
    params: &InitParams,
    use_view: impl Fn(usize) -> bool,
) -> Option<InitResult> {
    let gt = dataset.gt.as_ref()?;
    let planes = planes_of(&gt.model);
    let mut adjacent: BTreeMap<(usize, usize), Vec<[DVec3; 2]>> = BTreeMap::new();
    for e in &gt.model.edges {
        let ends = e.vertices.map(|v| {
            DVec3::from(gt.model.vertices[gt.model.vertex_index(v).unwrap_or(v)].position)
        });
        adjacent
            .entry((e.planes[0].min(e.planes[1]), e.planes[0].max(e.planes[1])))
            .or_default()
            .push(ends);
    }
    let mut views = Vec::new();
    for (i, view) in dataset.views.iter().enumerate() {
        let camera = view.camera;
        let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
        let mut v = ViewInit {
            view: i,
            name: view.name.clone(),
            width: w,
            height: h,
            depth_scale: 1.0,
            ..Default::default()
        };
        let ids = match gt.plane_ids.get(i).and_then(|p| p.as_ref()) {
            Some(ids) if use_view(i) => ids,
            _ => {
                v.skipped = Some("not used".into());
                views.push(v);
                continue;
            }
        };
        let mut present: Vec<usize> = ids
            .iter()
            .filter(|&&p| p >= 0)
            .map(|&p| p as usize)
            .collect();
        present.sort_unstable();
        present.dedup();
        let mut region_from_plane = vec![-1i32; planes.len()];
        for (r, &p) in present.iter().enumerate() {
            region_from_plane[p] = r as i32;
        }
        v.labels = ids
            .iter()
            .map(|&p| {
                if p >= 0 {
                    region_from_plane[p as usize]
                } else {
                    -1
                }
            })
            .collect();
        let mut sums = vec![(0usize, 0.0f64, 0.0f64); present.len()];
        for (k, &r) in v.labels.iter().enumerate() {
            if r >= 0 {
                let s = &mut sums[r as usize];
                s.0 += 1;
                let c = pixel_centre_at(k, w as usize);
                s.1 += c.x;
                s.2 += c.y;
            }
        }
        v.regions = present
            .iter()
            .zip(&sums)
            .map(|(&p, s)| Region {
                pixels: s.0,
                centroid: [s.1 / s.0 as f64, s.2 / s.0 as f64],
                segment: p as u32,
                plane: Some(p),
                local_plane: Some(planes[p]),
                inlier_ratio: 1.0,
            })
            .collect();
        v.observations = exact_observations(&v, &camera, &present, &planes, &adjacent, params);
        v.corners = find_corners(&v.observations, params.corner_radius_px);
        views.push(v);
    }
    let adjacencies = aggregate(&mut views);
    let global = planes
        .iter()
        .enumerate()
        .map(|(id, p)| GlobalPlane::from_views(id, *p, 0.0, &views))
        .collect();
    Some(InitResult {
        views,
        planes: global,
        adjacencies,
        warnings: Vec::new(),
    })
}

/// Observations of the truly adjacent pairs of one view (see the module note).
fn exact_observations(
    view: &ViewInit,
    camera: &Camera,
    plane_from_region: &[usize],
    planes: &[Plane],
    adjacent: &BTreeMap<(usize, usize), Vec<[DVec3; 2]>>,
    params: &InitParams,
) -> Vec<AdjacencyObservation> {
    let (w, h) = (view.width as usize, view.height as usize);
    let mut out = Vec::new();
    for ((ri, rj), pixels) in boundary_pixels(&view.labels, w, h, params.adjacency_gap_px) {
        let (pi, pj) = (plane_from_region[ri], plane_from_region[rj]);
        let Some(segments) = adjacent.get(&(pi.min(pj), pi.max(pj))) else {
            continue;
        };
        let Some(l) = LineImage::of_planes(camera, &planes[pi], &planes[pj]) else {
            continue;
        };
        let boundary: Vec<[u32; 2]> = pixels
            .iter()
            .map(|&p| [p % w as u32, p / w as u32])
            .filter(|&p| {
                let c = pixel_centre_of(p);
                if l.distance_to(c).abs() > params.adjacency_gap_px as f64 + 0.75 {
                    return false;
                }
                let own = planes
                    [plane_from_region[view.labels[p[1] as usize * w + p[0] as usize] as usize]];
                // About two pixel footprints: the contact is there, an occluded surface is not.
                own.pixel_point(camera, c)
                    .is_some_and(|(x, z)| segments_distance(segments, x) < 0.01 * z)
            })
            .collect();
        let centres: Vec<DVec2> = boundary.iter().map(|&p| pixel_centre_of(p)).collect();
        let Some(fit) = fit_line(&centres) else {
            continue;
        };
        if fit.length() < params.min_contact_px {
            continue;
        }
        let ends = fit.endpoints();
        out.push(AdjacencyObservation {
            regions: [ri, rj],
            planes: [pi, pj],
            boundary,
            line: Line2 {
                point: fit.point.to_array(),
                direction: fit.direction.to_array(),
            },
            rms_px: fit.rms,
            length_px: fit.length(),
            endpoints: [ends[0].to_array(), ends[1].to_array()],
            adjacency: usize::MAX,
        });
    }
    out
}

fn segments_distance(segments: &[[DVec3; 2]], x: DVec3) -> f64 {
    segments
        .iter()
        .map(|[a, b]| {
            let ab = *b - *a;
            let t = ((x - *a).dot(ab) / ab.length_squared().max(1e-300)).clamp(0.0, 1.0);
            (*a + t * ab).distance(x)
        })
        .fold(f64::INFINITY, f64::min)
}
