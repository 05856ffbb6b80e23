//! Cross-view plane identity (paper 3.1, issue step 3): per-view planes that are the same
//! surface get one global id. Candidate pairs pass a normal-angle test, an offset test and a
//! spatial-overlap test (one region's points, projected into the other view where they are
//! not occluded, land on the other region); pairs are joined best first by union-find, and
//! a join is refused when the two groups' own planes disagree, so chains cannot drift.
//! Conservative by design: two ids for one plane are fixed later by plane control, one id for
//! two planes is not. Then one depth scale per view is estimated from the shared planes (the
//! priors' per-view scale error shifts every plane of a view along its ray), members that
//! still disagree are split off, and each global plane is refit on all its members' inliers.

use glam::DVec3;
use rayon::prelude::*;

use crate::init::params::InitParams;
use crate::init::planes::plane_fit::Moments;
use crate::init::unionfind::UnionFind;
use crate::model::geometry::Plane;
use crate::scene::Camera;

/// The plane of one planar region of one view, in world space, before association.
#[derive(Clone, Debug)]
pub struct LocalPlane {
    pub view: usize,
    pub region: usize,
    pub plane: Plane,
    /// Moments of all its inlier points (raw depth prior, no scale correction).
    pub moments: Moments,
    /// A few inlier points for the overlap test.
    pub samples: Vec<DVec3>,
    pub pixels: usize,
}

/// What the overlap test needs to know about a view.
pub struct ViewGeom<'a> {
    pub camera: &'a Camera,
    pub labels: &'a [i32],
    pub depth: &'a [f32],
}

#[derive(Clone, Debug)]
pub struct GlobalFit {
    pub normal: DVec3,
    pub d: f64,
    pub rms_m: f64,
    /// Indices into the local planes, ascending.
    pub members: Vec<usize>,
}

#[derive(Clone, Debug)]
pub struct Association {
    /// Ordered by total pixel count, largest first.
    pub planes: Vec<GlobalFit>,
    pub global_from_local: Vec<usize>,
    /// Per view, the factor its depth prior was too large by (1 where not estimated).
    pub depth_scale: Vec<f64>,
}

pub fn associate(locals: &[LocalPlane], views: &[ViewGeom], params: &InitParams) -> Association {
    let mut uf = UnionFind::new(locals.len());
    let mut group: Vec<Moments> = locals.iter().map(|l| l.moments).collect();
    for (_, i, j) in candidate_pairs(locals, views, params) {
        let (ri, rj) = (uf.find(i), uf.find(j));
        if ri == rj || !compatible(&group[ri], &group[rj], locals, i, j, views, params) {
            continue;
        }
        let merged = {
            let mut m = group[ri];
            m.merge(&group[rj]);
            m
        };
        if let Some(r) = uf.union(ri, rj) {
            group[r] = merged;
        }
    }
    let mut clusters: Vec<Vec<usize>> = Vec::new();
    let mut cluster_of_root = vec![usize::MAX; locals.len()];
    for i in 0..locals.len() {
        let r = uf.find(i);
        if cluster_of_root[r] == usize::MAX {
            cluster_of_root[r] = clusters.len();
            clusters.push(Vec::new());
        }
        clusters[cluster_of_root[r]].push(i);
    }

    let depth_scale = if params.estimate_depth_scale {
        estimate_depth_scales(locals, &clusters, views)
    } else {
        vec![1.0; views.len()]
    };
    let corrected: Vec<Moments> = locals
        .iter()
        .map(|l| {
            let s = depth_scale[l.view];
            let c = views[l.view].camera.center();
            // A scale error s maps the true point X to C + s (X - C); undo it.
            l.moments.affine(1.0 / s, c * (1.0 - 1.0 / s))
        })
        .collect();
    let clusters = split_disagreeing(clusters, locals, &corrected, views, params);

    let mut planes: Vec<GlobalFit> = clusters
        .into_iter()
        .filter_map(|members| refit(&members, locals, &corrected, views))
        .collect();
    let pixels = |g: &GlobalFit| g.members.iter().map(|&m| locals[m].pixels).sum::<usize>();
    planes.sort_by_key(|g| std::cmp::Reverse(pixels(g)));
    let mut global_from_local = vec![0; locals.len()];
    for (g, plane) in planes.iter().enumerate() {
        for &m in &plane.members {
            global_from_local[m] = g;
        }
    }
    Association {
        planes,
        global_from_local,
        depth_scale,
    }
}

fn camera_distance(l: &LocalPlane, views: &[ViewGeom]) -> f64 {
    l.plane.signed_distance(views[l.view].camera.center()).abs()
}

/// Offset between two planes measured where their points are, both ways, the larger.
fn offset_between(a: &Plane, ma: &Moments, b: &Plane, mb: &Moments) -> f64 {
    a.signed_distance(mb.mean())
        .abs()
        .max(b.signed_distance(ma.mean()).abs())
}

fn offset_tolerance(params: &InitParams, distance: f64) -> f64 {
    params.assoc_offset_m + params.assoc_offset_rel * distance
}

/// Pairs from different views passing the three tests, best (smallest normalized error) first.
fn candidate_pairs(
    locals: &[LocalPlane],
    views: &[ViewGeom],
    params: &InitParams,
) -> Vec<(f64, usize, usize)> {
    let cos_max = params.assoc_angle_deg.to_radians().cos();
    // Every pair of regions of different views: the rows in parallel (with hundreds of views
    // this is thousands of regions squared); the sort below fixes the order whatever the
    // threads did.
    let mut pairs: Vec<(f64, usize, usize)> = (0..locals.len())
        .into_par_iter()
        .flat_map_iter(|i| {
            (i + 1..locals.len()).filter_map(move |j| {
                let (a, b) = (&locals[i], &locals[j]);
                if a.view == b.view {
                    return None;
                }
                let cos = a.plane.normal.dot(b.plane.normal);
                if cos < cos_max {
                    return None;
                }
                let tol = offset_tolerance(
                    params,
                    camera_distance(a, views).max(camera_distance(b, views)),
                );
                let offset = offset_between(&a.plane, &a.moments, &b.plane, &b.moments);
                if offset > tol {
                    return None;
                }
                let overlap = overlap(a, b, views).max(overlap(b, a, views));
                if overlap < params.assoc_min_overlap {
                    return None;
                }
                let angle = cos.clamp(-1.0, 1.0).acos() / params.assoc_angle_deg.to_radians();
                Some((angle + offset / tol + (1.0 - overlap), i, j))
            })
        })
        .collect();
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    pairs
}

/// Share of `a`'s sample points that land on region `b` in `b`'s view, among those that
/// project into that view and are not hidden behind what it sees there.
fn overlap(a: &LocalPlane, b: &LocalPlane, views: &[ViewGeom]) -> f64 {
    let v = &views[b.view];
    let k = &v.camera.intrinsics;
    let (mut counted, mut hits) = (0usize, 0usize);
    for &x in &a.samples {
        let Some((px, z)) = v.camera.project(x) else {
            continue;
        };
        if px.x < 0.0 || px.y < 0.0 || px.x >= k.width as f64 || px.y >= k.height as f64 {
            continue;
        }
        let p = px.y as usize * k.width as usize + px.x as usize;
        let seen = v.depth[p] as f64;
        // The tolerance covers both priors' depth scale errors (a few percent each).
        if seen <= 0.0 || z > seen * 1.15 {
            continue;
        }
        counted += 1;
        // A hit needs the depths to agree too: where b's view sees its surface well behind
        // this point, the two are parallel planes one behind the other, not one plane.
        if v.labels[p] == b.region as i32 && (z / seen - 1.0).abs() <= 0.1 {
            hits += 1;
        }
    }
    if counted < 10 {
        0.0
    } else {
        hits as f64 / counted as f64
    }
}

/// Whether two groups (joined by the pair i, j) still agree as wholes.
fn compatible(
    gi: &Moments,
    gj: &Moments,
    locals: &[LocalPlane],
    i: usize,
    j: usize,
    views: &[ViewGeom],
    params: &InitParams,
) -> bool {
    let (Some((ni, di, _)), Some((nj, dj, _))) = (gi.plane(), gj.plane()) else {
        return false;
    };
    let (ni, di) = orient(ni, di, locals[i].plane.normal);
    let (nj, dj) = orient(nj, dj, locals[j].plane.normal);
    let tol = offset_tolerance(
        params,
        camera_distance(&locals[i], views).max(camera_distance(&locals[j], views)),
    );
    ni.dot(nj) >= params.assoc_angle_deg.to_radians().cos()
        && offset_between(&Plane::new(ni, di), gi, &Plane::new(nj, dj), gj) <= tol
}

fn orient(n: DVec3, d: f64, like: DVec3) -> (DVec3, f64) {
    if n.dot(like) < 0.0 {
        (-n, -d)
    } else {
        (n, d)
    }
}

/// Alternating least squares on h_m = s_v (n_k . C_v + d_k): h_m is the camera-to-plane
/// distance that view v's prior gives for group k, s_v its depth scale, d_k the group's true
/// offset. Cameras at different distances from one plane make s observable; a weak pull
/// toward 1 keeps views that share only near-degenerate planes in place.
fn estimate_depth_scales(
    locals: &[LocalPlane],
    clusters: &[Vec<usize>],
    views: &[ViewGeom],
) -> Vec<f64> {
    let mut scale = vec![1.0; views.len()];
    let shared: Vec<(&Vec<usize>, DVec3)> = clusters
        .iter()
        .filter(|c| c.iter().any(|&m| locals[m].view != locals[c[0]].view))
        .filter_map(|c| {
            let mut m = Moments::default();
            for &i in c {
                m.merge(&locals[i].moments);
            }
            let (n, _, _) = m.plane()?;
            Some((c, orient(n, 0.0, locals[c[0]].plane.normal).0))
        })
        .collect();
    if shared.is_empty() {
        return scale;
    }
    let weight = |m: usize| locals[m].moments.weight.sqrt();
    let measured =
        |m: usize, n: DVec3| n.dot(views[locals[m].view].camera.center()) + locals[m].d_along(n);
    let mut offsets = vec![0.0; shared.len()];
    for _ in 0..500 {
        for (k, (members, n)) in shared.iter().enumerate() {
            let (mut num, mut den) = (0.0, 0.0);
            for &m in *members {
                let c = views[locals[m].view].camera.center();
                num += weight(m) * (measured(m, *n) / scale[locals[m].view] - n.dot(c));
                den += weight(m);
            }
            offsets[k] = num / den;
        }
        let mut num = vec![0.0; views.len()];
        let mut den = vec![0.0; views.len()];
        for (k, (members, n)) in shared.iter().enumerate() {
            for &m in *members {
                let v = locals[m].view;
                let truth = n.dot(views[v].camera.center()) + offsets[k];
                num[v] += weight(m) * measured(m, *n) * truth;
                den[v] += weight(m) * truth * truth;
            }
        }
        for v in 0..views.len() {
            if den[v] > 0.0 {
                let prior = 0.05 * den[v];
                scale[v] = ((num[v] + prior) / (den[v] + prior)).clamp(0.5, 2.0);
            }
        }
    }
    normalize_scales(&mut scale);
    scale
}

/// Divides the scales by their geometric mean. Camera baselines fix the common scale only
/// weakly (on the synthetic rooms the estimates came out 1-2% low together, which moved far
/// walls by 6 cm), while a monocular prior's scale errors average out over many views; so
/// the views' scales are relative, and on average the prior is taken as metric.
pub fn normalize_scales(scale: &mut [f64]) {
    let logs: Vec<f64> = scale
        .iter()
        .filter(|s| **s != 1.0)
        .map(|s| s.ln())
        .collect();
    if logs.len() < 2 {
        return;
    }
    let mean = (logs.iter().sum::<f64>() / logs.len() as f64).exp();
    for s in scale.iter_mut() {
        *s /= mean;
    }
}

impl LocalPlane {
    /// This plane's offset if its normal were `n` (through its points' mean).
    fn d_along(&self, n: DVec3) -> f64 {
        -n.dot(self.moments.mean())
    }
}

/// Splits off members whose scale-corrected points sit off their group's refit plane.
fn split_disagreeing(
    clusters: Vec<Vec<usize>>,
    locals: &[LocalPlane],
    corrected: &[Moments],
    views: &[ViewGeom],
    params: &InitParams,
) -> Vec<Vec<usize>> {
    let cos_max = params.assoc_angle_deg.to_radians().cos();
    let mut out = Vec::new();
    for mut members in clusters {
        for _round in 0..3 {
            if members.len() < 2 {
                break;
            }
            let Some(g) = refit(&members, locals, corrected, views) else {
                break;
            };
            let (keep, off): (Vec<usize>, Vec<usize>) = members.iter().partition(|&&m| {
                corrected[m].mean_sq_distance(g.normal, g.d).sqrt() <= params.assoc_refine_offset_m
                    && locals[m].plane.normal.dot(g.normal) >= cos_max
            });
            if off.is_empty() {
                break;
            }
            out.extend(off.into_iter().map(|m| vec![m]));
            members = keep;
        }
        if !members.is_empty() {
            out.push(members);
        }
    }
    out
}

fn refit(
    members: &[usize],
    locals: &[LocalPlane],
    corrected: &[Moments],
    views: &[ViewGeom],
) -> Option<GlobalFit> {
    let mut m = Moments::default();
    for &i in members {
        m.merge(&corrected[i]);
    }
    let (mut n, mut d, rms_m) = m.plane()?;
    let facing: f64 = members
        .iter()
        .map(|&i| n.dot(views[locals[i].view].camera.center()) + d)
        .sum();
    if facing < 0.0 {
        (n, d) = (-n, -d);
    }
    let mut members = members.to_vec();
    members.sort_unstable();
    Some(GlobalFit {
        normal: n,
        d,
        rms_m,
        members,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Intrinsics;

    struct TestView {
        camera: Camera,
        labels: Vec<i32>,
        depth: Vec<f32>,
    }

    /// A view from `eye` looking along +x at the wall x = `wall_x`, which fills it (region
    /// 0), with the depth prior `scale` times too large; and the wall's local plane.
    fn wall_view(view: usize, eye: DVec3, wall_x: f64, scale: f64) -> (TestView, LocalPlane) {
        let k = Intrinsics::from_fov(64, 48, 60.0);
        let camera = Camera::look_at(k, eye, eye + DVec3::X, DVec3::Z);
        let (mut depth, mut moments, mut samples) = (Vec::new(), Moments::default(), Vec::new());
        for y in 0..48 {
            for x in 0..64 {
                let (origin, dir) = camera.ray_world(crate::model::geometry::pixel_centre(x, y));
                let t = (wall_x - origin.x) / dir.x * scale;
                depth.push(t as f32);
                let p = origin + dir * t;
                moments.add(p, 1.0);
                if (x + y) % 7 == 0 {
                    samples.push(p);
                }
            }
        }
        let (n, d, _) = moments.plane().unwrap();
        let (normal, d) = orient(n, d, -DVec3::X);
        let local = LocalPlane {
            view,
            region: 0,
            plane: Plane::new(normal, d),
            moments,
            samples,
            pixels: 64 * 48,
        };
        (
            TestView {
                camera,
                labels: vec![0; 64 * 48],
                depth,
            },
            local,
        )
    }

    fn run(views: &[(TestView, LocalPlane)]) -> Association {
        let geoms: Vec<ViewGeom> = views
            .iter()
            .map(|(v, _)| ViewGeom {
                camera: &v.camera,
                labels: &v.labels,
                depth: &v.depth,
            })
            .collect();
        let locals: Vec<LocalPlane> = views.iter().map(|(_, l)| l.clone()).collect();
        associate(&locals, &geoms, &InitParams::default())
    }

    #[test]
    fn two_views_of_one_wall_get_one_global_plane() {
        let views = [
            wall_view(0, DVec3::new(0.0, 0.0, 1.5), 3.0, 1.0),
            wall_view(1, DVec3::new(1.0, 0.5, 1.4), 3.0, 1.0),
        ];
        let a = run(&views);
        assert_eq!(a.planes.len(), 1);
        assert_eq!(a.planes[0].members, vec![0, 1]);
        let n = a.planes[0].normal;
        assert!(
            n.dot(-DVec3::X) > 0.9999 && (a.planes[0].d - 3.0).abs() < 1e-6,
            "{n} {}",
            a.planes[0].d
        );
    }

    #[test]
    fn parallel_walls_half_a_metre_apart_stay_two_planes() {
        let views = [
            wall_view(0, DVec3::new(0.0, 0.0, 1.5), 3.0, 1.0),
            wall_view(1, DVec3::new(1.0, 0.5, 1.4), 3.5, 1.0),
        ];
        let a = run(&views);
        assert_eq!(a.planes.len(), 2);
        assert_ne!(a.global_from_local[0], a.global_from_local[1]);
    }

    #[test]
    fn depth_scales_are_estimated_from_planes_seen_at_different_distances() {
        // Three planes (floor z = 0, walls x = 4 and y = 3) seen from four places, each view's
        // depth too large by its own factor; the factors' geometric mean is 1.
        let truth = [1.04, 1.0 / 1.04, 0.97, 1.0 / 0.97];
        let eyes = [
            DVec3::new(0.5, 0.5, 1.2),
            DVec3::new(2.5, 1.0, 1.8),
            DVec3::new(1.0, 2.2, 1.5),
            DVec3::new(3.0, 2.5, 1.3),
        ];
        let planes = [(DVec3::Z, 0.0), (-DVec3::X, 4.0), (-DVec3::Y, 3.0)];
        let cameras: Vec<Camera> = eyes
            .iter()
            .map(|&e| {
                Camera::look_at(
                    Intrinsics::from_fov(64, 48, 60.0),
                    e,
                    DVec3::new(4.0, 3.0, 0.5),
                    DVec3::Z,
                )
            })
            .collect();
        let mut locals = Vec::new();
        let mut clusters = vec![Vec::new(); planes.len()];
        for (v, (&eye, &s)) in eyes.iter().zip(&truth).enumerate() {
            for (k, &(n, d)) in planes.iter().enumerate() {
                let frame = crate::model::geometry::PlaneFrame::new(n, d);
                let mut moments = Moments::default();
                for i in 0..10 {
                    for j in 0..10 {
                        let p = frame.origin
                            + frame.u * (i as f64 * 0.3 + 0.2)
                            + frame.v * (j as f64 * 0.3 + 0.2);
                        // Frames may point their axes outward; mirror back into the room.
                        let p = p.abs();
                        moments.add(eye + (p - eye) * s, 1.0);
                    }
                }
                let (pn, pd, _) = moments.plane().unwrap();
                let (normal, d) = orient(pn, pd, n);
                clusters[k].push(locals.len());
                locals.push(LocalPlane {
                    view: v,
                    region: k,
                    plane: Plane::new(normal, d),
                    moments,
                    samples: Vec::new(),
                    pixels: 100,
                });
            }
        }
        let geoms: Vec<ViewGeom> = cameras
            .iter()
            .map(|c| ViewGeom {
                camera: c,
                labels: &[],
                depth: &[],
            })
            .collect();
        let scales = estimate_depth_scales(&locals, &clusters, &geoms);
        for (est, t) in scales.iter().zip(&truth) {
            assert!(
                (est - t).abs() < 0.005,
                "estimated {scales:?}, true {truth:?}"
            );
        }
    }
}
