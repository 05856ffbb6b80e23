//! Point sampling for evaluation: points drawn uniformly by area on a triangle mesh (each point
//! keeps the plane id of its triangle) and on the polygons of one model plane. Deterministic:
//! the same mesh and seed give the same points in the same order. Distances between samples
//! are the business of `geometry`; this module only draws them.

use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::model::geometry::PlaneFrame;
use crate::model::mesh::PlaneMesh;
use crate::model::ModelPlane;

/// Points on a surface with, per point, the id of the plane it was drawn on.
#[derive(Clone, Debug, Default)]
pub struct SampledCloud {
    pub points: Vec<[f64; 3]>,
    pub plane_ids: Vec<u32>,
}

impl SampledCloud {
    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// Draws `count` points uniformly by area on the mesh (Open3D's `sample_points_uniformly`,
/// which AirPlanes uses: pick a triangle with probability proportional to its area, then a
/// uniform point in it). An empty or zero-area mesh gives an empty cloud.
pub fn sample_mesh(mesh: &PlaneMesh, count: usize, seed: u64) -> SampledCloud {
    let triangles: Vec<[DVec3; 3]> = (0..mesh.triangles.len())
        .map(|i| mesh.triangle(i))
        .collect();
    let picks = sample_triangles(&triangles, count, seed);
    SampledCloud {
        points: picks.iter().map(|(_, p)| p.to_array()).collect(),
        plane_ids: picks.iter().map(|(t, _)| mesh.plane_ids[*t]).collect(),
    }
}

/// Draws `count` points uniformly by area on all polygons of one plane (holes excluded).
pub fn sample_plane(plane: &ModelPlane, count: usize, seed: u64) -> Vec<DVec3> {
    let frame = PlaneFrame::of(&plane.plane);
    let triangles: Vec<[DVec3; 3]> = plane
        .polygons
        .iter()
        .flat_map(|poly| frame.triangulate(poly))
        .collect();
    sample_triangles(&triangles, count, seed)
        .into_iter()
        .map(|(_, p)| p)
        .collect()
}

/// The shared sampler: (triangle index, point) pairs, drawn sequentially from one ChaCha8
/// stream so that the result does not depend on the thread count. 200k draws take a few
/// milliseconds, so there is nothing to gain from parallel streams here.
fn sample_triangles(triangles: &[[DVec3; 3]], count: usize, seed: u64) -> Vec<(usize, DVec3)> {
    let mut cumulative = Vec::with_capacity(triangles.len());
    let mut total = 0.0;
    for [a, b, c] in triangles {
        let area = 0.5 * (*b - *a).cross(*c - *a).length();
        if area.is_finite() {
            total += area;
        }
        cumulative.push(total);
    }
    if total <= 0.0 || count == 0 {
        return Vec::new();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let target = rng.random::<f64>() * total;
            // The first triangle whose cumulative area exceeds the target; zero-area triangles
            // never win because their cumulative value equals the previous one.
            let t = cumulative
                .partition_point(|&c| c <= target)
                .min(triangles.len() - 1);
            let (mut r1, mut r2) = (rng.random::<f64>(), rng.random::<f64>());
            if r1 + r2 > 1.0 {
                (r1, r2) = (1.0 - r1, 1.0 - r2);
            }
            let [a, b, c] = triangles[t];
            (t, a + r1 * (b - a) + r2 * (c - a))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square_mesh(side: f64, plane_id: u32) -> PlaneMesh {
        PlaneMesh {
            positions: vec![
                DVec3::ZERO,
                DVec3::new(side, 0.0, 0.0),
                DVec3::new(side, side, 0.0),
                DVec3::new(0.0, side, 0.0),
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            plane_ids: vec![plane_id, plane_id],
        }
    }

    #[test]
    fn samples_stay_inside_the_mesh_and_keep_their_plane_id() {
        let cloud = sample_mesh(&square_mesh(2.0, 7), 5000, 1);
        assert_eq!(cloud.len(), 5000);
        assert!(cloud.plane_ids.iter().all(|&id| id == 7));
        assert!(cloud
            .points
            .iter()
            .all(|p| (0.0..=2.0).contains(&p[0]) && (0.0..=2.0).contains(&p[1]) && p[2] == 0.0));
    }

    #[test]
    fn the_same_seed_gives_the_same_points_and_another_seed_does_not() {
        let mesh = square_mesh(1.0, 0);
        assert_eq!(
            sample_mesh(&mesh, 100, 3).points,
            sample_mesh(&mesh, 100, 3).points
        );
        assert_ne!(
            sample_mesh(&mesh, 100, 3).points,
            sample_mesh(&mesh, 100, 4).points
        );
    }

    #[test]
    fn triangles_are_drawn_in_proportion_to_their_area() {
        // A 1x1 square (plane 0) and a 2x2 square (plane 1): areas 1 and 4.
        let mut mesh = square_mesh(1.0, 0);
        let big = square_mesh(2.0, 1);
        let base = mesh.positions.len() as u32;
        mesh.positions
            .extend(big.positions.iter().map(|p| *p + DVec3::new(5.0, 0.0, 0.0)));
        mesh.triangles
            .extend(big.triangles.iter().map(|t| t.map(|k| k + base)));
        mesh.plane_ids.extend(big.plane_ids);
        let cloud = sample_mesh(&mesh, 100_000, 9);
        let on_big = cloud.plane_ids.iter().filter(|&&id| id == 1).count() as f64;
        assert!(
            (on_big / 100_000.0 - 0.8).abs() < 0.01,
            "fraction on the big square {on_big}"
        );
    }

    #[test]
    fn an_empty_mesh_gives_no_points() {
        assert!(sample_mesh(&PlaneMesh::default(), 10, 0).is_empty());
    }
}
