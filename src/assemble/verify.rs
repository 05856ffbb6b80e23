//! Adjacency verification (paper 3.3, "Adjacency Verification"): for each global adjacency,
//! mu_ij per view = the mean pixel distance of its boundary pixels B_ij to the projection of
//! the 3D intersection line of the *current* planes, the median over views, and the keep
//! decision (median under the threshold, planes not near-parallel), overridden by the user's
//! decision. Projection helpers for 3D lines live here because lines and fusion reuse them.

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

use super::decisions::{plane_angle_deg, Decision, Decisions};
use super::AssembleParams;
use crate::init::{AdjacencyObservation, InitResult, PlaneParams};
use crate::model::geometry::two_plane_line;
use crate::model::residual::residual;
use crate::scene::Camera;

/// A 3D line: a point and a unit direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Line3 {
    pub point: DVec3,
    pub direction: DVec3,
}

impl Line3 {
    pub fn of_planes(a: &PlaneParams, b: &PlaneParams) -> Option<Line3> {
        two_plane_line((DVec3::from(a.normal), a.d), (DVec3::from(b.normal), b.d))
            .map(|(point, direction)| Line3 { point, direction })
    }

    pub fn at(&self, t: f64) -> DVec3 {
        self.point + t * self.direction
    }

    pub fn param(&self, x: DVec3) -> f64 {
        (x - self.point).dot(self.direction)
    }

    pub fn distance(&self, x: DVec3) -> f64 {
        (x - self.at(self.param(x))).length()
    }

    /// The parameter of the point of this line nearest the ray (origin, dir): where a pixel
    /// "back-projects" onto the line. None when the ray is parallel to the line.
    pub fn param_nearest_ray(&self, origin: DVec3, dir: DVec3) -> Option<f64> {
        let (u, v) = (self.direction, dir.normalize());
        let w = self.point - origin;
        let b = u.dot(v);
        let denom = 1.0 - b * b;
        if denom < 1e-12 {
            return None;
        }
        Some((b * v.dot(w) - u.dot(w)) / denom)
    }
}

/// The image of a 3D line in a view as a homogeneous 2D line (a, b, c) with a^2 + b^2 = 1,
/// so that a u + b v + c is the signed pixel distance. Built from the projective images of two
/// of its points, which is valid even when part of the line lies behind the camera. None when
/// the line passes (nearly) through the camera centre.
pub fn project_line(camera: &Camera, line: &Line3) -> Option<DVec3> {
    let k = &camera.intrinsics;
    let hom = |x: DVec3| {
        let c = camera.to_camera(x);
        DVec3::new(k.fx * c.x + k.cx * c.z, k.fy * c.y + k.cy * c.z, c.z)
    };
    let l = hom(line.point).cross(hom(line.at(1.0)));
    let n = DVec2::new(l.x, l.y).length();
    if n < 1e-12 * l.length().max(1e-300) || n == 0.0 {
        return None;
    }
    Some(l / n)
}

pub fn pixel_centre(p: [u32; 2]) -> DVec2 {
    DVec2::new(p[0] as f64 + 0.5, p[1] as f64 + 0.5)
}

/// mu of one observation: the mean distance (px) of its B_ij pixel centres to the image of
/// the planes' intersection line (`model::residual`, the same number L_topo and the app use).
pub fn observation_mu(
    camera: &Camera,
    a: &PlaneParams,
    b: &PlaneParams,
    obs: &AdjacencyObservation,
) -> Option<f64> {
    residual(camera, a.as_tuple(), b.as_tuple(), &obs.boundary).map(|r| r.mu)
}

/// Why an adjacency was kept or dropped.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Verified,
    Accepted,
    Rejected,
    /// Median mu at or over the threshold.
    HighResidual,
    /// The planes are closer to parallel than the minimum angle.
    NearParallel,
    /// No view could measure mu (line through the camera centre, empty B_ij).
    Unmeasured,
}

impl Verdict {
    pub fn kept(&self) -> bool {
        matches!(self, Verdict::Verified | Verdict::Accepted)
    }
}

/// Verification of one global adjacency.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdjacencyReport {
    /// Id of the `Adjacency` in the `InitResult`.
    pub adjacency: usize,
    pub planes: [usize; 2],
    /// Median over its observations of mu_ij (px); None if none could be measured.
    pub median_mu_px: Option<f64>,
    /// Views it was observed in, ascending.
    pub views: Vec<usize>,
    pub angle_deg: f64,
    pub decision: Decision,
    pub kept: bool,
    pub verdict: Verdict,
}

pub fn verify(
    planes: &[PlaneParams],
    init: &InitResult,
    cameras: &[Camera],
    decisions: &Decisions,
    params: &AssembleParams,
) -> Vec<AdjacencyReport> {
    init.adjacencies
        .iter()
        .map(|adj| {
            let [a, b] = adj.planes;
            let angle = plane_angle_deg(&planes[a], &planes[b]);
            let line = Line3::of_planes(&planes[a], &planes[b]);
            let mut mus: Vec<f64> = adj
                .observations
                .iter()
                .filter_map(|&r| {
                    observation_mu(
                        &cameras[r.view],
                        &planes[a],
                        &planes[b],
                        init.observation(r),
                    )
                })
                .collect();
            mus.sort_by(f64::total_cmp);
            let median = median_sorted(&mus);
            let mut views: Vec<usize> = adj.observations.iter().map(|r| r.view).collect();
            views.dedup();
            let decision = decisions.get(a, b);
            let near_parallel = angle < params.min_angle_deg || line.is_none();
            let verdict = match (decision, median) {
                _ if near_parallel => Verdict::NearParallel,
                (Decision::Reject, _) => Verdict::Rejected,
                (Decision::Accept, _) => Verdict::Accepted,
                (Decision::Auto, None) => Verdict::Unmeasured,
                (Decision::Auto, Some(m)) if m < params.max_mu_px => Verdict::Verified,
                (Decision::Auto, Some(_)) => Verdict::HighResidual,
            };
            AdjacencyReport {
                adjacency: adj.id,
                planes: adj.planes,
                median_mu_px: median,
                views,
                angle_deg: angle,
                decision,
                kept: verdict.kept(),
                verdict,
            }
        })
        .collect()
}

fn median_sorted(v: &[f64]) -> Option<f64> {
    match v.len() {
        0 => None,
        n if n % 2 == 1 => Some(v[n / 2]),
        n => Some(0.5 * (v[n / 2 - 1] + v[n / 2])),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Intrinsics;

    fn camera() -> Camera {
        Camera::look_at(
            Intrinsics::from_fov(320, 240, 70.0),
            DVec3::new(0.0, -3.0, 1.0),
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::Z,
        )
    }

    #[test]
    fn a_projected_line_passes_through_the_projections_of_its_points() {
        let cam = camera();
        let line = Line3 {
            point: DVec3::new(-1.0, 0.0, 0.0),
            direction: DVec3::new(1.0, 0.2, 0.3).normalize(),
        };
        let l = project_line(&cam, &line).unwrap();
        for t in [-0.5, 0.0, 0.7, 2.0] {
            let (p, _) = cam.project(line.at(t)).unwrap();
            assert!((l.x * p.x + l.y * p.y + l.z).abs() < 1e-9);
        }
    }

    #[test]
    fn a_pixel_ray_back_projects_to_the_line_point_it_sees() {
        let cam = camera();
        let line = Line3 {
            point: DVec3::new(0.0, 0.0, 0.0),
            direction: DVec3::X,
        };
        let x = line.at(0.8);
        let (p, _) = cam.project(x).unwrap();
        let (o, d) = cam.ray_world(p);
        let t = line.param_nearest_ray(o, d).unwrap();
        assert!((t - 0.8).abs() < 1e-9, "t = {t}");
    }
}
