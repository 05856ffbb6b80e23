//! Checks of a trainer's state: held-out PSNR on all pixels and on the plane pixels (no ground
//! truth needed), and against synthetic ground truth (`Dataset::gt`): depth errors of the render and of the planes on ground-truth planar pixels of held-out
//! views, plane normal and offset errors (each plane matched to the ground-truth plane most of
//! its pixels show), and the mean mu_ij over adjacencies that are ground-truth edges. The same
//! function run before training gives the initialization's numbers.

use std::collections::HashMap;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::{TrainError, Trainer};
use crate::model::geometry::{pixel_centre_at, Plane};
use crate::scene::Dataset;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    pub psnr_heldout_db: Option<f64>,
    /// The same on the pixels the held-out views' initialization labels with a plane: what
    /// the planes' Gaussians render, apart from the clutter no plane explains.
    #[serde(default)]
    pub psnr_heldout_plane_db: Option<f64>,
    /// Share of the held-out views' pixels with a plane label (mean over the views).
    #[serde(default)]
    pub heldout_plane_share: Option<f64>,
    /// Mean |rendered depth - true depth| (m) on the true planar pixels of held-out views that
    /// are rendered (alpha over a half) and carry a plane label whose plane is in front.
    pub render_depth_error_m: Option<f64>,
    /// Mean |D_pi - true depth| (m) on the same pixels.
    pub plane_depth_error_m: Option<f64>,
    pub plane_angle_error_deg: Option<f64>,
    /// Mean distance (m) of the true polygon's points to the matched trained plane.
    pub plane_offset_error_m: Option<f64>,
    /// Mean mu_ij (px) over the adjacencies whose planes are a ground-truth edge.
    pub topo_mu_gt_edges_px: Option<f64>,
    /// The same mean with every matched plane replaced by its ground-truth plane: the floor
    /// that plane parameters alone reach on these boundary pixels (pixel quantisation and the
    /// masks' own error remain).
    #[serde(default)]
    pub topo_mu_gt_planes_px: Option<f64>,
    pub gt_edge_adjacencies: usize,
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Ground-truth depth of view `v` (0 where no ground-truth plane).
fn true_depth(ds: &Dataset, t: &Trainer, v: usize) -> Option<Vec<f32>> {
    let gt = ds.gt.as_ref()?;
    let ids = gt.plane_ids.get(v)?.as_ref()?;
    let cam = t.camera(v);
    let w = cam.intrinsics.width as usize;
    let planes: HashMap<usize, Plane> = gt.model.planes.iter().map(|p| (p.id, p.plane)).collect();
    Some(
        ids.iter()
            .enumerate()
            .map(|(i, &g)| {
                let Some(plane) = (g >= 0).then(|| planes.get(&(g as usize))).flatten() else {
                    return 0.0;
                };
                plane
                    .pixel_depth(cam, pixel_centre_at(i, w))
                    .map_or(0.0, |z| z as f32)
            })
            .collect(),
    )
}

/// Evaluates the trainer's current state (see the module documentation).
pub fn evaluate(t: &mut Trainer, ds: &Dataset) -> Result<Evaluation, TrainError> {
    let psnr = t.heldout_psnr_split()?;
    let plane_db: Vec<f64> = psnr.iter().filter_map(|p| p.plane_db).collect();
    let mut e = Evaluation {
        psnr_heldout_db: mean(&psnr.iter().map(|p| p.all_db).collect::<Vec<_>>()),
        psnr_heldout_plane_db: mean(&plane_db),
        heldout_plane_share: mean(&psnr.iter().map(|p| p.plane_share).collect::<Vec<_>>()),
        ..Default::default()
    };
    let Some(gt) = ds.gt.as_ref() else {
        return Ok(e);
    };
    let (mut rd, mut pd) = (Vec::new(), Vec::new());
    for v in t.eval_views().to_vec() {
        let Some(truth) = true_depth(ds, t, v) else {
            continue;
        };
        let img = t.render(v)?;
        let dpi = t.plane_depth(v);
        for i in 0..truth.len() {
            if truth[i] <= 0.0 {
                continue;
            }
            // One pixel set for both, so the render is compared with the planes on equal
            // terms: rendered (alpha over a half) and labelled with a plane in front.
            if img.alpha[i] > 0.5 && dpi[i] > 0.0 {
                rd.push((img.depth[i] - truth[i]).abs() as f64);
                pd.push((dpi[i] - truth[i]).abs() as f64);
            }
        }
    }
    e.render_depth_error_m = mean(&rd);
    e.plane_depth_error_m = mean(&pd);
    // Plane -> ground-truth plane by majority of labelled pixels over the training views.
    let mut votes: HashMap<(usize, i32), usize> = HashMap::new();
    for &v in t.train_views() {
        let Some(Some(ids)) = gt.plane_ids.get(v) else {
            continue;
        };
        for (p, &g) in t.resolved_labels(v).iter().zip(ids) {
            if *p >= 0 && g >= 0 {
                *votes.entry((*p as usize, g)).or_default() += 1;
            }
        }
    }
    let mut best: HashMap<usize, (i32, usize)> = HashMap::new();
    for (&(p, g), &c) in &votes {
        let b = best.entry(p).or_insert((g, 0));
        if c > b.1 || (c == b.1 && g < b.0) {
            *b = (g, c);
        }
    }
    let gt_planes: HashMap<usize, (DVec3, f64)> = gt
        .model
        .planes
        .iter()
        .map(|p| (p.id, (p.plane.normal, p.plane.d)))
        .collect();
    // The offset is measured where the plane is: the mean distance of the true polygon's
    // points to the trained plane, which a tilt seen from the world origin does not inflate.
    let gt_points: HashMap<usize, Vec<DVec3>> = gt
        .model
        .planes
        .iter()
        .map(|p| {
            (
                p.id,
                crate::eval::sampling::sample_plane(p, 200, p.id as u64),
            )
        })
        .collect();
    let (mut ang, mut off) = (Vec::new(), Vec::new());
    for (p, s) in t.planes().iter().enumerate() {
        let (Some(&(g, _)), true) = (best.get(&p), s.active) else {
            continue;
        };
        let Some(&(gn, gd)) = gt_planes.get(&(g as usize)) else {
            continue;
        };
        let (mut n, mut d) = (s.plane.normal, s.plane.d);
        if n.dot(gn) < 0.0 {
            n = -n;
            d = -d;
        }
        ang.push(n.dot(gn).clamp(-1.0, 1.0).acos().to_degrees());
        match gt_points.get(&(g as usize)).filter(|p| !p.is_empty()) {
            Some(pts) => {
                off.push(pts.iter().map(|x| (n.dot(*x) + d).abs()).sum::<f64>() / pts.len() as f64)
            }
            None => off.push((d - gd).abs()),
        }
    }
    e.plane_angle_error_deg = mean(&ang);
    e.plane_offset_error_m = mean(&off);
    let edges: std::collections::HashSet<[usize; 2]> = gt
        .model
        .edges
        .iter()
        .map(|ed| {
            [
                ed.planes[0].min(ed.planes[1]),
                ed.planes[0].max(ed.planes[1]),
            ]
        })
        .collect();
    let gt_id = |p: usize| best.get(&p).map(|b| b.0 as usize);
    let on_gt_edge = |pr: [usize; 2]| {
        let (Some(gi), Some(gj)) = (gt_id(pr[0]), gt_id(pr[1])) else {
            return false;
        };
        edges.contains(&[gi.min(gj), gi.max(gj)])
    };
    let mus: Vec<f64> = t
        .adjacency_stats()
        .iter()
        .filter(|a| on_gt_edge(a.planes))
        .map(|a| a.mu)
        .collect();
    e.gt_edge_adjacencies = mus.len();
    e.topo_mu_gt_edges_px = mean(&mus);
    let mut with_gt = t.current_planes();
    for (p, plane) in with_gt.iter_mut().enumerate() {
        let Some(&(gn, gd)) = gt_id(p).and_then(|g| gt_planes.get(&g)) else {
            continue;
        };
        // The same orientation as the trained plane, so that signed distances keep their side.
        let s = if plane.normal.dot(gn) < 0.0 {
            -1.0
        } else {
            1.0
        };
        *plane = Plane::new(gn * s, gd * s);
    }
    let floor: Vec<f64> = t
        .adjacency_stats_with(&with_gt)
        .iter()
        .filter(|a| on_gt_edge(a.planes))
        .map(|a| a.mu)
        .collect();
    e.topo_mu_gt_planes_px = mean(&floor);
    Ok(e)
}
