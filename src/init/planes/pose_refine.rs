//! Camera poses refined against the planes (a planar bundle adjustment, an addition to the
//! paper, which trusts its poses). Real RGB-D tracking and COLMAP on textureless walls give
//! poses that are off by centimetres and a degree or so, and every plane fused across views
//! inherits that: the floor of one view sits 10 cm above the floor of the next. Here each
//! view's depth points on planes that other views also see pull its pose onto the shared
//! planes (robust point-to-plane least squares), the shared planes are refitted to all their
//! views' points, and the two steps alternate until nothing moves.
//!
//! - The gauge (where the world is) is held by one reference view, which never moves: the
//!   first usable view, as trackers start the world at their first frame.
//! - A view's step solves only the directions its planes constrain (a view of the floor and
//!   one wall cannot say where it is along their edge): the 6x6 normal equations are solved
//!   in their eigenbasis, directions whose curvature is under `1e-6` of the largest left at 0.
//! - A view whose total correction would pass the limits is flagged and left where its
//!   tracker put it; so is a view with too few points on shared planes.

use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

use super::pose_solve::NormalEquations;
use crate::model::geometry::Plane;
use crate::scene::Camera;

/// One depth point of a view on a shared plane, in the view's camera frame.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    pub point: DVec3,
    /// Index into the planes given to `refine`.
    pub plane: usize,
    /// The depth noise at this point (m): sets its weight and its robust threshold.
    pub sigma: f64,
}

pub struct ViewSamples {
    /// Where the refinement starts (an earlier round's result, or `given`).
    pub camera: Camera,
    /// The pose the dataset gave: the limits and the reported correction are from it.
    pub given: Camera,
    pub samples: Vec<Sample>,
}

/// The bounds and stopping rule of the refinement (`InitParams::pose_refine`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseRefineParams {
    pub enabled: bool,
    /// Also refine views whose depth is a network's (views with masks). Off by default: such
    /// depth is off by a few percent in scale and warp, 5-10 cm at room distances, more than
    /// the tracking error it would correct, and the poses would absorb it (measured on the
    /// built-in rooms: their initial planes got worse).
    pub network_depth: bool,
    /// A dataset whose views' depth scales (from the first association) spread by more than
    /// this (median absolute deviation) has a network's depth whatever its layout, and is left
    /// alone unless `network_depth`: sensors measured here spread by 0.1-0.6% (pose error
    /// included), network-like depth by 1.7-2.4%.
    pub max_scale_spread: f64,
    /// A view whose correction would turn it by more than this is flagged, not moved.
    pub max_rotation_deg: f64,
    /// A view whose correction would move its centre by more than this is flagged, not moved.
    pub max_translation_m: f64,
    /// Fewer points than this on planes other views see: the view is left as it is.
    pub min_points: usize,
    pub max_iterations: usize,
    /// Residuals beyond this many sigmas count linearly (Huber), so a mislabelled region
    /// cannot drag a pose.
    pub huber_sigmas: f64,
    /// How far the dataset's poses are trusted (one sigma of a Gaussian prior on each view's
    /// correction): negligible where the planes fix a direction, it holds a view where they
    /// do not (its position along the only edge it sees, or a wall and the views that alone
    /// see it, which could shift together).
    pub prior_rotation_deg: f64,
    pub prior_translation_m: f64,
    /// Refinement and association alternate at most this many times (until the planes'
    /// membership stops changing).
    pub rounds: usize,
}

impl Default for PoseRefineParams {
    fn default() -> Self {
        PoseRefineParams {
            enabled: true,
            network_depth: false,
            max_scale_spread: 0.01,
            max_rotation_deg: 3.0,
            max_translation_m: 0.15,
            min_points: 300,
            max_iterations: 60,
            huber_sigmas: 2.0,
            prior_rotation_deg: 1.0,
            prior_translation_m: 0.03,
            rounds: 4,
        }
    }
}

/// What happened to one view's pose.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseStatus {
    /// Moved onto the shared planes.
    #[default]
    Refined,
    /// The view that holds the world in place.
    Reference,
    /// Left as the tracker gave it; the reason says why.
    Kept(String),
}

/// One view's refined pose and how far it moved.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseRefinement {
    /// The refined camera (world-to-camera, as `Camera` stores it).
    pub camera: Camera,
    pub status: PoseStatus,
    /// Angle of the correction's rotation, degrees.
    pub rotation_deg: f64,
    /// How far the camera centre moved, metres.
    pub translation_m: f64,
    /// Median |point-to-plane distance| of the view's samples before and after, metres.
    pub residual_before_m: f64,
    pub residual_after_m: f64,
    pub points: usize,
    /// How many of the six pose directions the view's planes constrain.
    pub constrained: usize,
}

/// A rigid motion of the world, X' = rotation X + translation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion {
    pub rotation: DMat3,
    pub translation: DVec3,
}

impl Motion {
    pub const IDENTITY: Motion = Motion {
        rotation: DMat3::IDENTITY,
        translation: DVec3::ZERO,
    };

    pub fn apply(&self, x: DVec3) -> DVec3 {
        self.rotation * x + self.translation
    }

    /// The camera that sees the moved world as `camera` saw the old one.
    pub fn camera(&self, camera: &Camera) -> Camera {
        let rotation = camera.rotation * self.rotation.transpose();
        Camera {
            intrinsics: camera.intrinsics,
            rotation,
            translation: camera.translation - rotation * self.translation,
        }
    }

    /// A plane carried along: the moved points lie on the moved plane.
    pub fn plane(&self, plane: &Plane) -> Plane {
        let n = self.rotation * plane.normal;
        Plane::new(n, plane.d - n.dot(self.translation))
    }
}

/// The world motion that takes camera `from` to camera `to` (both seeing the same points).
pub fn motion_between(from: &Camera, to: &Camera) -> Motion {
    // to = M applied to from: R_to = R_from A^T, so A = R_to^T R_from.
    let rotation = to.rotation.transpose() * from.rotation;
    Motion {
        rotation,
        translation: to.center() - rotation * from.center(),
    }
}

/// Rotation angle between two cameras' orientations (degrees) and the distance of their
/// centres (metres).
pub fn pose_difference(a: &Camera, b: &Camera) -> (f64, f64) {
    let r = a.rotation * b.rotation.transpose();
    let cos = ((r.x_axis.x + r.y_axis.y + r.z_axis.z - 1.0) * 0.5).clamp(-1.0, 1.0);
    (cos.acos().to_degrees(), a.center().distance(b.center()))
}

/// Refines every view's pose but `reference`'s against `planes`, which are refined with
/// them (one joint robust Gauss-Newton problem: six unknowns per moving view, three per
/// plane). `views[v]` None: a view with nothing to refine (skipped). Returns the outcome per
/// view (None where `views` had none) and the refined planes.
pub fn refine(
    views: &[Option<ViewSamples>],
    planes: &[Plane],
    reference: usize,
    params: &PoseRefineParams,
) -> (Vec<Option<PoseRefinement>>, Vec<Plane>) {
    let mut cameras: Vec<Option<Camera>> =
        views.iter().map(|v| v.as_ref().map(|v| v.camera)).collect();
    let mut kept: Vec<Option<String>> = views
        .iter()
        .enumerate()
        .map(|(i, v)| match v {
            Some(v) if i != reference && v.samples.len() < params.min_points => Some(format!(
                "{} points on planes other views see, fewer than {}",
                v.samples.len(),
                params.min_points
            )),
            _ => None,
        })
        .collect();
    let mut planes = planes.to_vec();
    let before: Vec<f64> = views
        .iter()
        .map(|v| {
            v.as_ref()
                .map_or(0.0, |v| median_residual(v, &v.camera, &planes))
        })
        .collect();
    let mut constrained = vec![0usize; views.len()];
    'solve: for _ in 0..params.max_iterations {
        let moving: Vec<bool> = (0..views.len())
            .map(|v| v != reference && views[v].is_some() && kept[v].is_none())
            .collect();
        let Some(step) = joint_step(views, &cameras, &planes, &moving, params) else {
            break;
        };
        let mut largest = 0.0f64;
        for (v, motion) in step.motions.iter().enumerate() {
            let (Some(motion), Some(view), Some(camera)) = (motion, &views[v], cameras[v]) else {
                continue;
            };
            constrained[v] = step.constrained[v];
            let next = motion.camera(&camera);
            let (deg, m) = pose_difference(&next, &view.given);
            if deg > params.max_rotation_deg || m > params.max_translation_m {
                kept[v] = Some(format!(
                    "the planes would move it {deg:.2} deg and {:.1} cm, more than the limits \
                     ({} deg, {} cm)",
                    100.0 * m,
                    params.max_rotation_deg,
                    100.0 * params.max_translation_m
                ));
                cameras[v] = Some(view.given);
                // The step was computed with this view moving: solve again without it.
                continue 'solve;
            }
            let (sd, sm) = pose_difference(&next, &camera);
            largest = largest.max(sd.to_radians()).max(sm);
            cameras[v] = Some(next);
        }
        for (plane, next) in planes.iter_mut().zip(step.planes) {
            largest = largest.max((next.d - plane.d).abs());
            *plane = next;
        }
        if largest < 1e-7 {
            break;
        }
    }
    let outcomes = views
        .iter()
        .enumerate()
        .map(|(v, view)| {
            let view = view.as_ref()?;
            let camera = cameras[v]?;
            let (rotation_deg, translation_m) = pose_difference(&camera, &view.given);
            let status = if v == reference {
                PoseStatus::Reference
            } else if let Some(why) = &kept[v] {
                PoseStatus::Kept(why.clone())
            } else {
                PoseStatus::Refined
            };
            Some(PoseRefinement {
                camera,
                status,
                rotation_deg,
                translation_m,
                residual_before_m: before[v],
                residual_after_m: median_residual(view, &camera, &planes),
                points: view.samples.len(),
                constrained: constrained[v],
            })
        })
        .collect();
    (outcomes, planes)
}

fn world_point(camera: &Camera, p: DVec3) -> DVec3 {
    camera.rotation.transpose() * (p - camera.translation)
}

fn median_residual(view: &ViewSamples, camera: &Camera, planes: &[Plane]) -> f64 {
    let mut r: Vec<f64> = view
        .samples
        .iter()
        .map(|s| {
            planes[s.plane]
                .signed_distance(world_point(camera, s.point))
                .abs()
        })
        .collect();
    crate::init::median(&mut r)
}

fn huber_weight(r: f64, sigma: f64, k: f64) -> f64 {
    let t = k * sigma;
    let w = 1.0 / (sigma * sigma);
    if r.abs() <= t {
        w
    } else {
        w * t / r.abs()
    }
}

struct JointStep {
    /// Per view, its world motion (None for views that do not move).
    motions: Vec<Option<Motion>>,
    /// Per view, how many of its six directions its planes constrain.
    constrained: Vec<usize>,
    planes: Vec<Plane>,
}

/// One Gauss-Newton step (Huber weights) of all moving views and all planes with samples.
/// A view moves as X' = c + Exp(w) (X - c) + t about its points' centroid c; a plane turns
/// its normal by (a, b) along two tangent directions and shifts its offset by e.
fn joint_step(
    views: &[Option<ViewSamples>],
    cameras: &[Option<Camera>],
    planes: &[Plane],
    moving: &[bool],
    params: &PoseRefineParams,
) -> Option<JointStep> {
    // Unknowns: six per moving view, three per plane that has samples.
    let mut view_offset = vec![None; views.len()];
    let mut moving_views = 0;
    for (v, &m) in moving.iter().enumerate() {
        if m {
            view_offset[v] = Some(moving_views);
            moving_views += 1;
        }
    }
    let mut plane_offset = vec![None; planes.len()];
    let mut plane_slots = 0;
    for view in views.iter().flatten() {
        for s in &view.samples {
            if plane_offset[s.plane].is_none() {
                plane_offset[s.plane] = Some(plane_slots);
                plane_slots += 1;
            }
        }
    }
    if moving_views + plane_slots == 0 || 3 * plane_slots > MAX_PLANE_UNKNOWNS {
        return None;
    }
    let tangents: Vec<(DVec3, DVec3)> = planes
        .iter()
        .map(|p| p.normal.any_orthonormal_pair())
        .collect();
    let mut eq = NormalEquations::new(moving_views, plane_slots);
    let mut frames = vec![(DVec3::ZERO, 1.0f64); views.len()];
    let mut priors = Vec::new();
    for (v, (view, camera)) in views.iter().zip(cameras).enumerate() {
        let (Some(view), Some(camera)) = (view, camera) else {
            continue;
        };
        if view.samples.is_empty() {
            continue;
        }
        let points: Vec<DVec3> = view
            .samples
            .iter()
            .map(|s| world_point(camera, s.point))
            .collect();
        let count = points.len() as f64;
        let c = points.iter().fold(DVec3::ZERO, |a, &p| a + p) / count;
        // Rotation unknowns are scaled by the points' spread so that every unknown is in
        // metres and one damping means the same for all.
        let lever = (points.iter().map(|p| p.distance_squared(c)).sum::<f64>() / count)
            .sqrt()
            .max(1e-3);
        frames[v] = (c, lever);
        if let Some(o) = view_offset[v] {
            priors.push((o, lever, *camera, v));
        }
        for (s, &x) in view.samples.iter().zip(&points) {
            let plane = &planes[s.plane];
            let r = plane.signed_distance(x);
            let w = huber_weight(r, s.sigma, params.huber_sigmas);
            let Some(o) = plane_offset[s.plane] else {
                continue;
            };
            let jv = view_offset[v].map(|slot| {
                let a = (x - c).cross(plane.normal) / lever;
                let n = plane.normal;
                (slot, [a.x, a.y, a.z, n.x, n.y, n.z])
            });
            let (tu, tv) = tangents[s.plane];
            eq.add(jv, (o, [tu.dot(x), tv.dot(x), 1.0]), w, r);
        }
    }
    let mut constrained = vec![0usize; views.len()];
    for (v, o) in view_offset.iter().enumerate() {
        let Some(o) = *o else { continue };
        let (values, _) = symmetric_eigen6(eq.view_block(o));
        let top = values.iter().copied().fold(0.0f64, f64::max);
        constrained[v] = values.iter().filter(|&&x| x > 1e-6 * top).count();
    }
    for (o, lever, camera, v) in priors {
        let Some(view) = &views[v] else { continue };
        let c = frames[v].0;
        // The prior, on the correction so far from the given pose, in the same unknowns.
        let m = motion_between(&view.given, &camera);
        let w = DQuat::from_mat3(&m.rotation).to_scaled_axis() * lever;
        let t = m.apply(c) - c;
        let sr = params.prior_rotation_deg.to_radians().max(1e-9) * lever;
        let st = params.prior_translation_m.max(1e-9);
        for (i, (x, s)) in [
            (w.x, sr),
            (w.y, sr),
            (w.z, sr),
            (t.x, st),
            (t.y, st),
            (t.z, st),
        ]
        .into_iter()
        .enumerate()
        {
            eq.add_view_prior(o, i, x, s);
        }
    }
    // Levenberg damping: directions the data do not fix (a view's position along the only
    // edge it sees; a plane and the views that alone see it, shifted together) stay put.
    eq.damp(1e-6, 1e-9, 1e-12);
    let delta = eq.solve()?;
    let motions = view_offset
        .iter()
        .enumerate()
        .map(|(v, o)| {
            let d = delta.views[(*o)?];
            let (c, lever) = frames[v];
            let w = -DVec3::new(d[0], d[1], d[2]) / lever;
            let t = -DVec3::new(d[3], d[4], d[5]);
            let rotation = DMat3::from_quat(DQuat::from_scaled_axis(w));
            Some(Motion {
                rotation,
                translation: c - rotation * c + t,
            })
        })
        .collect();
    let planes = planes
        .iter()
        .enumerate()
        .map(|(p, plane)| {
            let Some(o) = plane_offset[p] else {
                return *plane;
            };
            let d = delta.planes[o];
            let (tu, tv) = tangents[p];
            let normal = (plane.normal - tu * d[0] - tv * d[1]).normalize();
            // The step is -delta, as for the views: the tilt along the tangents and the offset
            // are the linearization the Jacobian used (dr/da = u . X, dr/de = 1).
            Plane::new(normal, plane.d - d[2])
        })
        .collect();
    Some(JointStep {
        motions,
        constrained,
        planes,
    })
}

/// The reduced system's size limit (three unknowns per plane, solved densely): 1000 planes,
/// a few seconds a step; beyond it refinement is skipped (and every view reported as kept).
/// The views add nothing to it: they are eliminated block by block (`pose_solve`).
const MAX_PLANE_UNKNOWNS: usize = 3000;

/// Eigen decomposition of a symmetric 6x6 matrix by cyclic Jacobi rotations: the values, and
/// the vectors as columns (`vectors[i][e]` is component i of vector e).
pub fn symmetric_eigen6(mut a: [[f64; 6]; 6]) -> ([f64; 6], [[f64; 6]; 6]) {
    let mut v = [[0.0f64; 6]; 6];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _ in 0..50 {
        let off: f64 = (0..6)
            .flat_map(|i| (0..6).filter(move |&k| k != i).map(move |k| (i, k)))
            .map(|(i, k)| a[i][k] * a[i][k])
            .sum();
        let diag: f64 = (0..6).map(|i| a[i][i] * a[i][i]).sum();
        if off <= 1e-30 * diag.max(1e-300) {
            break;
        }
        for p in 0..6 {
            for q in p + 1..6 {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                // The smaller root of t^2 + 2 theta t - 1 = 0 (the rotation under 45 deg).
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let cs = 1.0 / (t * t + 1.0).sqrt();
                let sn = t * cs;
                for row in a.iter_mut() {
                    let (akp, akq) = (row[p], row[q]);
                    row[p] = cs * akp - sn * akq;
                    row[q] = sn * akp + cs * akq;
                }
                let (rp, rq) = (a[p], a[q]);
                for k in 0..6 {
                    a[p][k] = cs * rp[k] - sn * rq[k];
                    a[q][k] = sn * rp[k] + cs * rq[k];
                }
                for row in v.iter_mut() {
                    let (vkp, vkq) = (row[p], row[q]);
                    row[p] = cs * vkp - sn * vkq;
                    row[q] = sn * vkp + cs * vkq;
                }
            }
        }
    }
    (std::array::from_fn(|i| a[i][i]), v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Intrinsics;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn jacobi_diagonalizes_a_symmetric_matrix() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let b: [[f64; 6]; 6] =
            std::array::from_fn(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0)));
        let a: [[f64; 6]; 6] = std::array::from_fn(|i| {
            std::array::from_fn(|k| (0..6).map(|j| b[i][j] * b[k][j]).sum())
        });
        let (values, v) = symmetric_eigen6(a);
        for e in 0..6 {
            for i in 0..6 {
                let av: f64 = (0..6).map(|k| a[i][k] * v[k][e]).sum();
                assert!((av - values[e] * v[i][e]).abs() < 1e-9, "A v != lambda v");
            }
        }
    }

    /// A box room's floor, ceiling and four walls seen by four wide cameras, each from near
    /// one wall across the room, so that it sees three walls and the floor; `disturb[i]` is a
    /// world-frame turn (scaled axis) about view i's centre and a shift of it.
    fn room_views(
        disturb: &[(DVec3, DVec3)],
    ) -> (Vec<Camera>, Vec<Option<ViewSamples>>, Vec<Plane>) {
        let planes = vec![
            Plane::new(DVec3::Z, 0.0),
            Plane::new(-DVec3::Z, 2.5),
            Plane::new(DVec3::X, 0.0),
            Plane::new(-DVec3::X, 4.0),
            Plane::new(DVec3::Y, 0.0),
            Plane::new(-DVec3::Y, 3.0),
        ];
        let k = Intrinsics::from_fov(64, 48, 100.0);
        let poses = [
            (DVec3::new(2.0, 0.3, 1.4), DVec3::new(2.0, 3.0, 0.6)),
            (DVec3::new(2.0, 2.7, 1.5), DVec3::new(2.0, 0.0, 0.7)),
            (DVec3::new(0.3, 1.5, 1.3), DVec3::new(4.0, 1.5, 0.5)),
            (DVec3::new(3.7, 1.5, 1.6), DVec3::new(0.0, 1.5, 0.8)),
        ];
        let mut truth = Vec::new();
        let mut views = Vec::new();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for (i, (eye, target)) in poses.iter().enumerate() {
            let cam = Camera::look_at(k, *eye, *target, DVec3::Z);
            let mut samples = Vec::new();
            for y in 0..48 {
                for x in 0..64 {
                    let (o, d) = cam.ray_world(glam::DVec2::new(x as f64 + 0.5, y as f64 + 0.5));
                    let hit = planes
                        .iter()
                        .enumerate()
                        .filter_map(|(p, pl)| {
                            let s = -(pl.normal.dot(o) + pl.d) / pl.normal.dot(d);
                            (s > 0.0).then_some((s, p))
                        })
                        .min_by(|a, b| a.0.total_cmp(&b.0));
                    let (s, p) = hit.unwrap();
                    let noise = rng.random_range(-0.003..0.003);
                    let point = cam.to_camera(o + d * s) * (1.0 + noise / (d * s).length());
                    samples.push(Sample {
                        point,
                        plane: p,
                        sigma: 0.003,
                    });
                }
            }
            let (w, tr) = disturb
                .get(i)
                .copied()
                .unwrap_or((DVec3::ZERO, DVec3::ZERO));
            let m = Motion {
                rotation: DMat3::from_quat(DQuat::from_scaled_axis(w)),
                translation: tr,
            };
            let m = Motion {
                translation: cam.center() - m.rotation * cam.center() + m.translation,
                ..m
            };
            truth.push(cam);
            let given = m.camera(&cam);
            views.push(Some(ViewSamples {
                camera: given,
                given,
                samples,
            }));
        }
        (truth, views, planes)
    }

    #[test]
    fn disturbed_poses_go_back_onto_the_planes() {
        let d = 1f64.to_radians();
        let disturb = [
            (DVec3::ZERO, DVec3::ZERO),
            (DVec3::new(d, 0.0, -d * 0.5), DVec3::new(0.03, -0.02, 0.01)),
            (DVec3::new(0.0, d, d * 0.7), DVec3::new(-0.02, 0.0, 0.03)),
            (DVec3::new(-d * 0.6, 0.0, 0.0), DVec3::new(0.0, 0.03, -0.01)),
        ];
        let (truth, views, planes) = room_views(&disturb);
        for (v, t) in views.iter().zip(&truth).skip(1) {
            let (deg, m) = pose_difference(&v.as_ref().unwrap().given, t);
            assert!(
                deg > 0.5 && m > 0.02,
                "the disturbance is what the test says: {deg} {m}"
            );
        }
        // The planes as the disturbed views would have fused them: a few cm off.
        let start: Vec<Plane> = planes
            .iter()
            .map(|p| Plane::new(p.normal, p.d + 0.02))
            .collect();
        let (out, refit) = refine(&views, &start, 0, &PoseRefineParams::default());
        for (v, o) in out.iter().enumerate() {
            let o = o.as_ref().unwrap();
            let (deg, m) = pose_difference(&o.camera, &truth[v]);
            assert!(
                deg < 0.05 && m < 0.003,
                "view {v}: {deg} deg, {m} m off; {o:?}"
            );
            assert!(o.residual_after_m < 0.003, "{o:?}");
        }
        assert_eq!(out[0].as_ref().unwrap().status, PoseStatus::Reference);
        for (p, q) in planes.iter().zip(&refit) {
            assert!(
                (p.d - q.d).abs() < 0.003 && p.normal.dot(q.normal) > 0.9999,
                "{p:?} {q:?}"
            );
        }
    }

    #[test]
    fn a_view_that_would_move_too_far_is_kept_and_flagged() {
        let disturb = [
            (DVec3::ZERO, DVec3::ZERO),
            (DVec3::ZERO, DVec3::new(0.4, 0.0, 0.0)),
        ];
        let (_, views, planes) = room_views(&disturb);
        let (out, _) = refine(&views, &planes, 0, &PoseRefineParams::default());
        let o = out[1].as_ref().unwrap();
        assert!(
            matches!(&o.status, PoseStatus::Kept(why) if why.contains("limits")),
            "{o:?}"
        );
        assert_eq!(o.camera, views[1].as_ref().unwrap().camera);
    }
}
