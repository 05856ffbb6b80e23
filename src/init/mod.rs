//! Geometry and topology initialization (paper section 3.1): from a dataset with depth (and
//! optionally normal and mask) priors to per-view planar regions, global world-space planes
//! and the 2D adjacency graph with its corners, as an `InitResult` (see `result` for what each
//! later stage reads from it). This module only sequences the stages.
//!
//! **Which path a view takes** (`segment::uses_cells`): a view with a mask prior (SAM-like
//! instance masks, as the paper assumes) goes through `masks`: each mask is split by
//! mean shift on its normals (the paper's hierarchical segmentation; normals estimated from
//! depth where the view has none). A view without masks, as a depth sensor's frames come, goes
//! through `sensor`: planar cells of the depth merged and flooded pixel by pixel (after PEAC),
//! which needs no normals and follows the sensor's noise model; `InitParams::segmentation =
//! felzenszwalb` sends such views through the `masks` path instead, with graph-segmented
//! stand-in masks. Both paths hand `segment` a label image; from there every view goes
//! through the same shared stages:
//! - `segment`: the choice above, then connected components that never cross a depth jump;
//! - `planes`: `plane_fit` (Eq. 1, RANSAC), `associate` (cross-view identity, depth scale,
//!   refit), `depth_field` (a smooth per-view correction of monocular depth);
//! - `topology`: `adjacency` (B_ij, the lines l_ij, corners);
//! - `report`: `quality` (how well the planes explain the input), `gt_report` (against
//!   synthetic ground truth), `overlay` (pictures for people).
//!
//! `params` holds every threshold, `integral` and `unionfind` are helpers the paths share.

mod corrections;
mod integral;
pub mod masks;
pub mod params;
pub mod planes;
pub mod report;
pub mod result;
pub mod segment;
pub mod sensor;
pub mod topology;
mod unionfind;

// The stages by name, as `run` sequences them.
use masks::normals;
use planes::{associate, depth_field, plane_fit};
use topology::adjacency;

use std::sync::atomic::{AtomicUsize, Ordering};

use glam::DVec3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

pub use params::InitParams;
pub use result::*;

use crate::model::geometry::{pixel_centre_at, Plane};
use crate::scene::{Camera, Dataset, View};
use associate::{LocalPlane, ViewGeom};
use plane_fit::Moments;

#[derive(Debug, thiserror::Error)]
pub enum InitError {
    #[error(
        "dataset {dataset}: no view has a depth prior; initialization needs one per view, next to \
         the images and matched by file stem: depth/<stem>.png (16-bit, millimetres, 0 = unknown) \
         or depth/<stem>.npy (float32 HxW, metres); normals/<stem>.npy (float32 HxWx3, camera \
         frame) and masks/<stem>.png (16-bit instance labels) are optional"
    )]
    NoDepthPriors { dataset: String },
    #[error(
        "dataset {dataset}: no view has a usable depth prior ({skipped} skipped, see the warnings)"
    )]
    NoUsableViews { dataset: String, skipped: usize },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InitStage {
    /// Segmentation and per-region plane fits, one step per view.
    Views,
    /// Cross-view association (one step).
    Associate,
    /// Adjacency and corners, one step per view.
    Adjacency,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InitProgress {
    pub stage: InitStage,
    pub done: usize,
    pub total: usize,
}

/// The median (the upper one of an even count), 0 for no values; reorders `values`.
pub(crate) fn median(values: &mut [f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let mid = values.len() / 2;
    *values.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// The 4-neighbours of row-major pixel `p` in a `w` x `h` image: left, right, up, down.
pub(crate) fn neighbours4(p: usize, w: usize, h: usize) -> impl Iterator<Item = usize> {
    let (x, y) = (p % w, p / w);
    [
        (x > 0).then(|| p - 1),
        (x + 1 < w).then(|| p + 1),
        (y > 0).then(|| p - w),
        (y + 1 < h).then(|| p + w),
    ]
    .into_iter()
    .flatten()
}

/// One view's priors as the stage uses them: depth with NaN and negatives turned into 0
/// (unknown), normals as unit vectors (estimated from depth when the view has none; empty
/// when its segmentation does not use normals).
pub struct ViewInput<'a> {
    pub width: u32,
    pub height: u32,
    pub camera: Camera,
    pub depth: Vec<f32>,
    pub normals: Vec<DVec3>,
    pub mask: Option<&'a [u16]>,
    /// Interleaved RGB, or empty when colour is not to be used.
    pub rgb: &'a [u8],
}

impl ViewInput<'_> {
    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

/// Per-view output of the first stage.
struct ViewStage<'a> {
    input: ViewInput<'a>,
    seg: segment::Segmentation,
    fits: Vec<Option<plane_fit::RegionFit>>,
}

/// Runs the whole stage. `progress` is called from worker threads as steps finish.
pub fn run(
    dataset: &Dataset,
    params: &InitParams,
    progress: &(dyn Fn(InitProgress) + Sync),
) -> Result<InitResult, InitError> {
    if dataset.views.iter().all(|v| v.depth.is_none()) {
        return Err(InitError::NoDepthPriors {
            dataset: dataset.name.clone(),
        });
    }
    let total = dataset.views.len();
    let done = AtomicUsize::new(0);
    let stages: Vec<Result<ViewStage, String>> = dataset
        .views
        .par_iter()
        .enumerate()
        .map(|(i, view)| {
            let r = prepare(view, params).map(|input| fit_view(i, input, params));
            let n = done.fetch_add(1, Ordering::Relaxed) + 1;
            progress(InitProgress {
                stage: InitStage::Views,
                done: n,
                total,
            });
            r
        })
        .collect();
    let warnings: Vec<String> = stages
        .iter()
        .zip(&dataset.views)
        .filter_map(|(s, v)| {
            s.as_ref()
                .err()
                .map(|e| format!("view {}: {e}; skipped", v.name))
        })
        .collect();
    if warnings.len() == total {
        return Err(InitError::NoUsableViews {
            dataset: dataset.name.clone(),
            skipped: total,
        });
    }

    let mut stages = stages;
    let (mut locals, mut local_of_region) = local_planes(&stages, params);
    let mut assoc = associate::associate(&locals, &geoms(&stages, dataset), params);
    let sensor_like = corrections::depth_scale_spread(&assoc, |v| stages[v].is_ok())
        <= params.pose_refine.max_scale_spread;
    if params.pixel_borders && sensor_like {
        corrections::pixel_borders(&mut stages, params);
        (locals, local_of_region) = local_planes(&stages, params);
        assoc = associate::associate(&locals, &geoms(&stages, dataset), params);
    }
    let mut poses: Vec<Option<PoseRefinement>> = vec![None; stages.len()];
    if params.pose_refine.enabled {
        // Rounds, because association and poses depend on each other: a ceiling that three
        // views saw 6 cm apart is three planes until their tilt is corrected by the walls,
        // and only then one plane that fixes their height.
        let given: Vec<Camera> = dataset.views.iter().map(|v| v.camera).collect();
        for round in 0..params.pose_refine.rounds.max(1) {
            let out = corrections::refine_poses(
                &mut stages,
                &given,
                round == 0,
                &local_of_region,
                &locals,
                &assoc,
                params,
            );
            for (p, o) in poses.iter_mut().zip(out) {
                let before = p.as_ref().map(|p| p.residual_before_m);
                *p = o.map(|o| PoseRefinement {
                    residual_before_m: before.unwrap_or(o.residual_before_m),
                    ..o
                });
            }
            let moved = poses
                .iter()
                .flatten()
                .any(|p| p.status == PoseStatus::Refined);
            if !moved {
                break;
            }
            (locals, local_of_region) = local_planes(&stages, params);
            let next = associate::associate(&locals, &geoms(&stages, dataset), params);
            let same = next.global_from_local == assoc.global_from_local && round > 0;
            assoc = next;
            if same {
                break;
            }
        }
    }
    if params.depth_correction {
        let scales =
            corrections::correct_depth(&mut stages, &local_of_region, &locals, &assoc, params);
        (locals, local_of_region) = local_planes(&stages, params);
        let second = InitParams {
            estimate_depth_scale: false,
            assoc_offset_rel: params.assoc_offset_rel_corrected,
            ..params.clone()
        };
        assoc = associate::associate(&locals, &geoms(&stages, dataset), &second);
        assoc.depth_scale = scales;
    }
    progress(InitProgress {
        stage: InitStage::Associate,
        done: 1,
        total: 1,
    });

    let done = AtomicUsize::new(0);
    let mut views: Vec<ViewInit> = stages
        .par_iter()
        .zip(&dataset.views)
        .enumerate()
        .map(|(i, (s, v))| {
            let out = match s {
                Ok(s) => view_result(i, v, s, &local_of_region[i], &locals, &assoc, params),
                Err(e) => ViewInit {
                    view: i,
                    name: v.name.clone(),
                    width: v.camera.intrinsics.width,
                    height: v.camera.intrinsics.height,
                    skipped: Some(e.clone()),
                    depth_scale: 1.0,
                    ..Default::default()
                },
            };
            let out = ViewInit {
                pose: poses[i].clone(),
                ..out
            };
            let n = done.fetch_add(1, Ordering::Relaxed) + 1;
            progress(InitProgress {
                stage: InitStage::Adjacency,
                done: n,
                total,
            });
            out
        })
        .collect();
    let adjacencies = adjacency::aggregate(&mut views);
    let planes = global_planes(&assoc, &locals);
    Ok(InitResult {
        views,
        planes,
        adjacencies,
        warnings,
    })
}

/// The view's priors made uniform, or why it cannot be used.
fn prepare<'a>(view: &'a View, params: &InitParams) -> Result<ViewInput<'a>, String> {
    let k = view.camera.intrinsics;
    let n = k.pixel_count();
    let Some(depth) = &view.depth else {
        return Err("no depth prior".into());
    };
    if depth.len() != n {
        return Err(format!(
            "depth prior has {} values, expected {}x{}",
            depth.len(),
            k.width,
            k.height
        ));
    }
    let depth: Vec<f32> = depth
        .iter()
        .map(|&d| if d.is_finite() && d > 0.0 { d } else { 0.0 })
        .collect();
    let known = depth.iter().filter(|&&d| d > 0.0).count();
    if known == 0 {
        return Err("depth prior is all zero (unknown)".into());
    }
    let mask = view.mask.as_deref().filter(|m| m.len() == n);
    let normals = match &view.normals {
        _ if segment::uses_cells(mask.is_some(), params) => Vec::new(),
        Some(ns) if ns.len() == n => ns
            .iter()
            .map(|v| DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64).normalize_or_zero())
            .collect(),
        _ => normals::from_depth(
            &view.camera,
            &depth,
            &params.depth_noise,
            params.normal_window_m,
        ),
    };
    let rgb: &[u8] = view.image.as_raw();
    let rgb = if rgb.len() == 3 * n { rgb } else { &[] };
    Ok(ViewInput {
        width: k.width,
        height: k.height,
        camera: view.camera,
        depth,
        normals,
        mask,
        rgb,
    })
}

fn geoms<'a>(stages: &'a [Result<ViewStage, String>], dataset: &'a Dataset) -> Vec<ViewGeom<'a>> {
    stages
        .iter()
        .zip(&dataset.views)
        .map(|(s, v)| match s {
            Ok(s) => ViewGeom {
                camera: &s.input.camera,
                labels: &s.seg.labels,
                depth: &s.input.depth,
            },
            Err(_) => ViewGeom {
                camera: &v.camera,
                labels: &[],
                depth: &[],
            },
        })
        .collect()
}

fn fit_view<'a>(view: usize, mut input: ViewInput<'a>, params: &InitParams) -> ViewStage<'a> {
    let seg = segment::segment(&input, params);
    // Normals are for segmentation only; at 24 bytes a pixel they are the largest buffer.
    input.normals = Vec::new();
    let fits = fit_regions(view, &input, &seg, params);
    ViewStage { input, seg, fits }
}

type RegionFits = Vec<Option<plane_fit::RegionFit>>;

/// Eq. 1 for one pixel of a view (row-major index).
fn world_point(input: &ViewInput, p: u32) -> DVec3 {
    let w = input.width;
    plane_fit::back_project(&input.camera, p % w, p / w, input.depth[p as usize] as f64)
}

fn fit_regions(
    view: usize,
    input: &ViewInput,
    seg: &segment::Segmentation,
    params: &InitParams,
) -> RegionFits {
    let center = input.camera.center();
    seg.regions
        .iter()
        .enumerate()
        .map(|(r, region)| {
            // Filled holes are in the region but have no depth to fit.
            let index_from_fitted: Vec<u32> = (0..region.pixels.len() as u32)
                .filter(|&i| input.depth[region.pixels[i as usize] as usize] > 0.0)
                .collect();
            let pixel = |i: &u32| region.pixels[*i as usize];
            let pts: Vec<DVec3> = index_from_fitted
                .iter()
                .map(|i| world_point(input, pixel(i)))
                .collect();
            let depths: Vec<f64> = index_from_fitted
                .iter()
                .map(|i| input.depth[pixel(i) as usize] as f64)
                .collect();
            let seed = params.seed ^ ((view as u64) << 32) ^ r as u64;
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut fit =
                plane_fit::fit_region(&pts, &depths, center, params, &seg.noise, &mut rng)?;
            for i in &mut fit.inliers {
                *i = index_from_fitted[*i as usize];
            }
            Some(fit)
        })
        .collect()
}

/// Local planes of all planar regions, and per view the local index of each region.
fn local_planes(
    stages: &[Result<ViewStage, String>],
    params: &InitParams,
) -> (Vec<LocalPlane>, Vec<Vec<Option<usize>>>) {
    let mut locals = Vec::new();
    let mut local_of_region = Vec::new();
    for (v, s) in stages.iter().enumerate() {
        let Ok(s) = s else {
            local_of_region.push(Vec::new());
            continue;
        };
        let mut of_region = vec![None; s.seg.regions.len()];
        for (r, fit) in s.fits.iter().enumerate() {
            let Some(fit) = fit
                .as_ref()
                .filter(|f| f.inlier_ratio >= params.min_inlier_ratio)
            else {
                continue;
            };
            let pixels = &s.seg.regions[r].pixels;
            let point = |i: u32| world_point(&s.input, pixels[i as usize]);
            let mut moments = Moments::default();
            for &i in &fit.inliers {
                moments.add(point(i), 1.0);
            }
            let step = (fit.inliers.len() / 200).max(1);
            let samples = fit
                .inliers
                .iter()
                .step_by(step)
                .map(|&i| point(i))
                .collect();
            of_region[r] = Some(locals.len());
            locals.push(LocalPlane {
                view: v,
                region: r,
                plane: fit.plane,
                moments,
                samples,
                pixels: s.seg.regions[r].pixels.len(),
            });
        }
        local_of_region.push(of_region);
    }
    (locals, local_of_region)
}

fn view_result(
    i: usize,
    view: &View,
    s: &ViewStage,
    local_of_region: &[Option<usize>],
    locals: &[LocalPlane],
    assoc: &associate::Association,
    params: &InitParams,
) -> ViewInit {
    let w = s.input.width as usize;
    let plane_of = |r: usize| local_of_region[r].map(|l| assoc.global_from_local[l]);
    let regions: Vec<Region> = s
        .seg
        .regions
        .iter()
        .enumerate()
        .map(|(r, reg)| {
            let n = reg.pixels.len() as f64;
            let sum = reg.pixels.iter().fold([0.0, 0.0], |a, &p| {
                let c = pixel_centre_at(p as usize, w);
                [a[0] + c.x, a[1] + c.y]
            });
            let fit = s.fits[r].as_ref();
            Region {
                pixels: reg.pixels.len(),
                centroid: [sum[0] / n, sum[1] / n],
                segment: reg.segment,
                plane: plane_of(r),
                local_plane: fit.map(|f| f.plane),
                inlier_ratio: fit.map_or(0.0, |f| f.inlier_ratio),
            }
        })
        .collect();
    let planes: Vec<Option<adjacency::RegionPlane>> = (0..regions.len())
        .map(|r| {
            let l = local_of_region[r]?;
            Some(adjacency::RegionPlane {
                global: assoc.global_from_local[l],
                plane: locals[l].plane,
            })
        })
        .collect();
    let observations = adjacency::view_observations(
        &s.seg.labels,
        &s.input.camera,
        &planes,
        &s.seg.noise,
        params,
    );
    let corners = adjacency::find_corners(&observations, params.corner_radius_px);
    ViewInit {
        view: i,
        name: view.name.clone(),
        width: s.input.width,
        height: s.input.height,
        skipped: None,
        labels: s.seg.labels.clone(),
        regions,
        observations,
        corners,
        depth_scale: assoc.depth_scale[i],
        pose: None,
    }
}

fn global_planes(assoc: &associate::Association, locals: &[LocalPlane]) -> Vec<GlobalPlane> {
    assoc
        .planes
        .iter()
        .enumerate()
        .map(|(id, g)| {
            let mut views: Vec<usize> = g.members.iter().map(|&m| locals[m].view).collect();
            views.sort_unstable();
            views.dedup();
            GlobalPlane {
                id,
                plane: Plane::new(g.normal, g.d),
                views,
                pixels: g.members.iter().map(|&m| locals[m].pixels).sum(),
                rms_m: g.rms_m,
                regions: g
                    .members
                    .iter()
                    .map(|&m| RegionRef {
                        view: locals[m].view,
                        region: locals[m].region,
                    })
                    .collect(),
            }
        })
        .collect()
}

#[cfg(test)]
pub(crate) mod tests_support {
    use super::*;
    use crate::scene::Intrinsics;

    /// A fronto-parallel view of a wall at `depth`, normals facing the camera, no mask.
    pub fn flat_view(width: u32, height: u32, depth: f32) -> ViewInput<'static> {
        let k = Intrinsics::from_fov(width, height, 70.0);
        let camera = Camera::new(k, glam::DMat4::IDENTITY);
        let n = (width * height) as usize;
        ViewInput {
            width,
            height,
            camera,
            depth: vec![depth; n],
            normals: vec![-DVec3::Z; n],
            mask: None,
            rgb: &[],
        }
    }
}
