//! The structure re-observed from a trained model: where initialization took the adjacency
//! observations (B_ij, 2D corners, per-view extents, region contours) from the labels it
//! segmented out of the priors, this stage takes them from what the trained Gaussians render,
//! a plane id per pixel and view (`Trainer::plane_images`). Planes that render one continuous
//! surface are merged first (`merge`), each merge with its evidence; then each view keeps
//! initialization's observations that the trained planes still explain (`fuse`), so that
//! what the renders lose of the priors' evidence is not lost from the model. The result is an
//! `InitResult` over the same plane ids, so that assembly and verification read it as they
//! read initialization's; the initial one stays for `assemble --observe init`.
//!
//! Owns no rendering and no topology rule of its own: the renders come from `train`, the
//! boundary, line and corner rules are `init::topology`'s, applied to the rendered labels.

pub mod fuse;
pub mod merge;

use serde::{Deserialize, Serialize};

use crate::init::topology::adjacency::{self, RegionPlane};
use crate::init::{GlobalPlane, InitParams, InitResult, Region, ViewInit};
use crate::model::geometry::{pixel_centre_at, Plane};
use crate::scene::Camera;

pub use fuse::{FuseParams, InitEvidence, Outcome};
pub use merge::{Merge, MergeParams};

/// Which structure assembly reads.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Observe {
    /// The labels initialization segmented from the priors.
    Init,
    /// What the trained Gaussians render (when a trained state exists).
    #[default]
    Trained,
}

/// The re-observed structure and the merges that preceded it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Reobserved {
    pub init: InitResult,
    /// The plane parameters it goes with (a merged plane takes those of the merge).
    pub planes: Vec<Plane>,
    pub merges: Vec<Merge>,
    /// What became of initialization's observations that the renders did not make
    /// themselves: restored, preferred over the render's, or dropped with the reason.
    #[serde(default)]
    pub evidence: Vec<InitEvidence>,
}

impl Reobserved {
    /// Per initialization plane id, the plane it was merged into (itself where none): how
    /// initialization's pairs read in the re-observed structure.
    pub fn merged_into(&self) -> Vec<usize> {
        merged_ids(self.planes.len(), &self.merges)
    }
}

/// Re-observes the structure from `labels` (per dataset view, a plane id per pixel, -1 none)
/// under `planes` (indexed by `init`'s plane ids), merging duplicates first.
pub fn reobserve(
    init: &InitResult,
    planes: &[Plane],
    labels: &[Vec<i32>],
    cameras: &[Camera],
    params: &InitParams,
    merge_params: &MergeParams,
) -> Reobserved {
    reobserve_with(
        init,
        planes,
        labels,
        cameras,
        params,
        merge_params,
        &FuseParams::default(),
    )
}

/// [`reobserve`] with initialization's evidence kept as `fuse` says.
pub fn reobserve_with(
    init: &InitResult,
    planes: &[Plane],
    labels: &[Vec<i32>],
    cameras: &[Camera],
    params: &InitParams,
    merge_params: &MergeParams,
    fuse: &FuseParams,
) -> Reobserved {
    let mut labels: Vec<Vec<i32>> = labels.to_vec();
    let mut planes = planes.to_vec();
    let merges = merge::merge_duplicates_seen(
        &mut planes,
        &mut labels,
        cameras,
        Some((init, &params.depth_noise)),
        merge_params,
    );
    for (l, cam) in labels.iter_mut().zip(cameras) {
        majority_filter(
            l,
            cam.intrinsics.width as usize,
            cam.intrinsics.height as usize,
        );
    }
    let mut views: Vec<ViewInit> = init
        .views
        .iter()
        .zip(&labels)
        .zip(cameras)
        .map(|((v, l), cam)| observe_view(v, l, cam, &planes, params))
        .collect();
    let plane_map = merged_ids(planes.len(), &merges);
    let mut evidence = Vec::new();
    for ((view, init_view), (l, cam)) in views
        .iter_mut()
        .zip(&init.views)
        .zip(labels.iter().zip(cameras))
    {
        evidence.extend(fuse::fuse_view(
            view, init_view, l, &plane_map, cam, &planes, params, fuse,
        ));
    }
    let adjacencies = adjacency::aggregate(&mut views);
    let global = init
        .planes
        .iter()
        .map(|g| GlobalPlane::from_views(g.id, planes[g.id], g.rms_m, &views))
        .collect();
    let mut warnings = init.warnings.clone();
    warnings.extend(merges.iter().map(|m| m.to_string()));
    Reobserved {
        init: InitResult {
            views,
            planes: global,
            adjacencies,
            warnings,
        },
        planes,
        merges,
        evidence,
    }
}

/// Per plane id, the id of the plane it was merged into (itself where none).
fn merged_ids(n: usize, merges: &[Merge]) -> Vec<usize> {
    let mut root: Vec<usize> = (0..n).collect();
    for m in merges {
        if m.absorbed < n && m.kept < n {
            root[m.absorbed] = m.kept;
        }
    }
    (0..n)
        .map(|mut p| {
            // Each merge points at a group's root at the time, so a chain ends.
            for _ in 0..n {
                if root[p] == p {
                    break;
                }
                p = root[p];
            }
            p
        })
        .collect()
}

/// Each pixel takes the label most of its 3x3 neighbourhood has (at least 5 of the 9) where
/// there is one: single pixels where another plane's Gaussian wins the blend (thin splats
/// at a crease, a fragment plane's speckle) would otherwise become B_ij pixels and regions.
fn majority_filter(labels: &mut [i32], w: usize, h: usize) {
    if labels.len() != w * h || w < 3 || h < 3 {
        return;
    }
    let src = labels.to_vec();
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let mut votes: [(i32, u8); 9] = [(i32::MIN, 0); 9];
            for dy in 0..3 {
                for dx in 0..3 {
                    let l = src[(y + dy - 1) * w + x + dx - 1];
                    if let Some(v) = votes.iter_mut().find(|v| v.0 == l || v.1 == 0) {
                        v.0 = l;
                        v.1 += 1;
                    }
                }
            }
            if let Some(&(l, _)) = votes.iter().find(|v| v.1 >= 5) {
                labels[y * w + x] = l;
            }
        }
    }
}

/// A rendered plane pixel whose ray meets its plane more obliquely than this (cosine of the
/// angle to the normal; 0.1 is 84 degrees) is left out: there a pixel covers metres of the
/// plane, so a few pixels of a wall seen edge-on would fuse into square metres of polygon.
const MIN_INCIDENCE_COS: f64 = 0.1;

/// `labels` with every 4-connected piece of one label smaller than `min_pixels` set to -1: a
/// plane's Gaussians winning a few scattered pixels far from its surface (through an opening,
/// past an occluder's edge) would otherwise give it regions, contours and B_ij there.
fn drop_small_components(labels: &[i32], w: usize, h: usize, min_pixels: usize) -> Vec<i32> {
    let mut out = labels.to_vec();
    let mut seen = vec![false; labels.len()];
    let mut stack = Vec::new();
    let mut piece = Vec::new();
    for start in 0..labels.len() {
        if seen[start] || labels[start] < 0 {
            continue;
        }
        let l = labels[start];
        piece.clear();
        stack.push(start);
        seen[start] = true;
        while let Some(i) = stack.pop() {
            piece.push(i);
            let (x, y) = (i % w, i / w);
            let mut visit = |j: usize| {
                if !seen[j] && labels[j] == l {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
        if piece.len() < min_pixels {
            for &i in &piece {
                out[i] = -1;
            }
        }
    }
    out
}

/// One view's regions (one per plane it renders with enough pixels), observations and
/// corners, by initialization's own rules. Skipped views stay skipped.
fn observe_view(
    v: &ViewInit,
    plane_labels: &[i32],
    camera: &Camera,
    planes: &[Plane],
    params: &InitParams,
) -> ViewInit {
    let (w, h) = (v.width as usize, v.height as usize);
    if v.skipped.is_some() || plane_labels.len() != w * h {
        return v.clone();
    }
    let min_pixels = ((params.min_region_frac * (w * h) as f64).ceil() as usize).max(1);
    let facing: Vec<i32> = plane_labels
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            let Some(plane) = (p >= 0).then(|| planes.get(p as usize)).flatten() else {
                return -1;
            };
            let (_, dir) = camera.ray_world(pixel_centre_at(i, w));
            if plane.normal.dot(dir.normalize()).abs() < MIN_INCIDENCE_COS {
                -1
            } else {
                p
            }
        })
        .collect();
    let plane_labels = &drop_small_components(&facing, w, h, min_pixels);
    let mut count = vec![0usize; planes.len()];
    for &p in plane_labels {
        if p >= 0 && (p as usize) < planes.len() {
            count[p as usize] += 1;
        }
    }
    // Region index per plane, in plane order so that the result is deterministic.
    let mut region_of_plane = vec![-1i32; planes.len()];
    let mut plane_of_region = Vec::new();
    for (p, &c) in count.iter().enumerate() {
        if c >= min_pixels {
            region_of_plane[p] = plane_of_region.len() as i32;
            plane_of_region.push(p);
        }
    }
    let labels: Vec<i32> = plane_labels
        .iter()
        .map(|&p| {
            if p >= 0 && (p as usize) < planes.len() {
                region_of_plane[p as usize]
            } else {
                -1
            }
        })
        .collect();
    let mut sums = vec![[0.0f64; 2]; plane_of_region.len()];
    for (i, &r) in labels.iter().enumerate() {
        if r >= 0 {
            let c = pixel_centre_at(i, w);
            sums[r as usize][0] += c.x;
            sums[r as usize][1] += c.y;
        }
    }
    let regions: Vec<Region> = plane_of_region
        .iter()
        .zip(&sums)
        .map(|(&p, s)| {
            let n = count[p] as f64;
            Region {
                pixels: count[p],
                centroid: [s[0] / n, s[1] / n],
                segment: p as u32,
                plane: Some(p),
                local_plane: Some(planes[p]),
                inlier_ratio: 1.0,
            }
        })
        .collect();
    let region_planes: Vec<Option<RegionPlane>> = plane_of_region
        .iter()
        .map(|&p| {
            Some(RegionPlane {
                global: p,
                plane: planes[p],
            })
        })
        .collect();
    let observations =
        adjacency::view_observations(&labels, camera, &region_planes, &params.depth_noise, params);
    let corners = adjacency::find_corners(&observations, params.corner_radius_px);
    ViewInit {
        labels,
        regions,
        observations,
        corners,
        ..v.clone()
    }
}
