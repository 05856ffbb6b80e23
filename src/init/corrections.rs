//! The corrections between associations: a smooth per-view correction of the depth prior
//! (`depth_field`) and the views' poses refined against the shared planes (`pose_refine`).
//! Each takes the first association's planes, changes the views' depth or cameras, and
//! refits the regions' planes, so that `run` can associate again on the corrected views.

use rayon::prelude::*;

use super::planes::pose_refine::{self, PoseRefinement, Sample, ViewSamples};
use super::{associate, depth_field, fit_regions, median, InitParams, ViewStage};
use crate::model::geometry::{pixel_centre_at, Plane};
use associate::LocalPlane;

/// Multiplies each view's depth prior by its `depth_field` fitted to the first association's
/// multi-view planes and refits its regions. Returns the per-view overall scale (the factor
/// the prior was too large by); a view without enough shared planes keeps its first scale.
pub(super) fn correct_depth(
    stages: &mut [Result<ViewStage, String>],
    local_of_region: &[Vec<Option<usize>>],
    locals: &[LocalPlane],
    assoc: &associate::Association,
    params: &InitParams,
) -> Vec<f64> {
    let shared: Vec<bool> = assoc
        .planes
        .iter()
        .map(|g| {
            g.members
                .iter()
                .any(|&m| locals[m].view != locals[g.members[0]].view)
        })
        .collect();
    let mut fields: Vec<Option<depth_field::DepthField>> = stages
        .par_iter()
        .enumerate()
        .map(|(v, s)| {
            let Ok(s) = s else { return None };
            let (w, h) = (s.input.width as usize, s.input.height as usize);
            let centre = |p: usize| pixel_centre_at(p, w);
            let mut samples = Vec::new();
            for (r, region) in s.seg.regions.iter().enumerate() {
                let (Some(l), Some(fit)) = (local_of_region[v][r], s.fits[r].as_ref()) else {
                    continue;
                };
                let g = assoc.global_from_local[l];
                if !shared[g] {
                    continue;
                }
                let plane = &assoc.planes[g];
                for &i in fit.inliers.iter().step_by(2) {
                    let p = region.pixels[i as usize] as usize;
                    if let Some(z) =
                        Plane::new(plane.normal, plane.d).pixel_depth(&s.input.camera, centre(p))
                    {
                        samples.push((centre(p), z / s.input.depth[p] as f64));
                    }
                }
            }
            let [gx, gy] = params.depth_field_grid;
            let fitted = depth_field::fit(
                &samples,
                w as f64,
                h as f64,
                (gx, gy),
                params.depth_field_smoothness,
                200,
            );
            Some(fitted.unwrap_or_else(|| depth_field::DepthField {
                nx: 2,
                ny: 2,
                width: w as f64,
                height: h as f64,
                values: vec![1.0 / assoc.depth_scale[v]; 4],
            }))
        })
        .collect();
    // The same anchoring as for the first pass's scales (see `normalize_scales`).
    let mut scales: Vec<f64> = fields
        .iter()
        .map(|f| f.as_ref().map_or(1.0, |f| 1.0 / f.median()))
        .collect();
    let before = scales.clone();
    associate::normalize_scales(&mut scales);
    for (f, (b, a)) in fields.iter_mut().zip(before.iter().zip(&scales)) {
        if let Some(f) = f {
            f.values.iter_mut().for_each(|x| *x *= b / a);
        }
    }
    stages
        .par_iter_mut()
        .zip(fields)
        .enumerate()
        .for_each(|(v, (s, field))| {
            let (Ok(s), Some(field)) = (s, field) else {
                return;
            };
            let w = s.input.width as usize;
            for (p, z) in s.input.depth.iter_mut().enumerate() {
                if *z > 0.0 {
                    let centre = pixel_centre_at(p, w);
                    *z = (*z as f64 * field.at(centre)) as f32;
                }
            }
            s.fits = fit_regions(v, &s.input, &s.seg, params);
        });
    scales
}

/// Refines every view's pose against the planes it shares with other views and carries its
/// regions' planes along (`pose_refine`). Returns the outcome per view (None for skipped ones).
///
/// In the first round the refinement is only applied when it explains the disagreement: the
/// views' median distance to the shared planes must drop by a fifth and end within 1.5 times
/// their points' distance to their own regions' planes (their noise and roughness). Views
/// that disagree for another reason (depth warped or misregistered against the colour, which
/// a rigid pose cannot undo) keep their poses, since moving them would only spread the error
/// (measured on the built-in rooms: exact poses got worse by 5-13 mm of plane offset).
pub(super) fn refine_poses(
    stages: &mut [Result<ViewStage, String>],
    given: &[crate::scene::Camera],
    first_round: bool,
    local_of_region: &[Vec<Option<usize>>],
    locals: &[LocalPlane],
    assoc: &associate::Association,
    params: &InitParams,
) -> Vec<Option<PoseRefinement>> {
    // Only a plane seen by two views or more says anything about their relative pose.
    let mut views_of_plane = vec![Vec::new(); assoc.planes.len()];
    for (l, local) in locals.iter().enumerate() {
        let g = assoc.global_from_local[l];
        let l = local;
        if !views_of_plane[g].contains(&l.view) {
            views_of_plane[g].push(l.view);
        }
    }
    const PER_REGION: usize = 400;
    const BORDER: usize = 3;
    let samples: Vec<Option<(ViewSamples, f64)>> = stages
        .par_iter()
        .enumerate()
        .map(|(v, s)| {
            let s = s.as_ref().ok()?;
            let sensor = super::segment::uses_cells(s.input.mask.is_some(), params);
            if !sensor && !params.pose_refine.network_depth {
                return None;
            }
            let w = s.input.width as usize;
            // A depth sensor's depth is metric: its "scale" from the first association is the
            // pose error seen as a scale, which is what this stage corrects. A network's depth
            // (a view with masks) is off by a scale, which the poses must not absorb.
            let scale = if sensor {
                1.0
            } else {
                assoc
                    .depth_scale
                    .get(v)
                    .copied()
                    .filter(|x| *x > 0.0)
                    .unwrap_or(1.0)
            };
            let mut samples = Vec::new();
            let mut own = Vec::new();
            for (r, region) in s.seg.regions.iter().enumerate() {
                let (Some(l), Some(fit)) = (local_of_region[v][r], s.fits[r].as_ref()) else {
                    continue;
                };
                let g = assoc.global_from_local[l];
                if views_of_plane[g].len() < 2 {
                    continue;
                }
                // Pixels near a region's border are where depth edges blur, fly and
                // misregister; the interior says where the plane is.
                let h = s.input.height as usize;
                let label = s.seg.labels[region.pixels[0] as usize];
                let interior = |p: usize| {
                    let (x, y) = (p % w, p / w);
                    (x >= BORDER && y >= BORDER && x + BORDER < w && y + BORDER < h)
                        && [p - BORDER, p + BORDER, p - BORDER * w, p + BORDER * w]
                            .iter()
                            .all(|&q| s.seg.labels[q] == label)
                };
                let inner: Vec<u32> = fit
                    .inliers
                    .iter()
                    .copied()
                    .filter(|&i| interior(region.pixels[i as usize] as usize))
                    .collect();
                let step = inner.len().div_ceil(PER_REGION).max(1);
                for &i in inner.iter().step_by(step) {
                    let p = region.pixels[i as usize] as usize;
                    let z = s.input.depth[p] as f64 / scale;
                    let ray = s.input.camera.ray_camera(pixel_centre_at(p, w));
                    // The region's own plane was fitted to the raw depth, so it is measured there.
                    let world = super::world_point(&s.input, p as u32);
                    own.push(fit.plane.signed_distance(world).abs());
                    samples.push(Sample {
                        point: ray * z,
                        plane: g,
                        sigma: s.seg.noise.sigma(z).max(1e-3),
                    });
                }
            }
            Some((
                ViewSamples {
                    camera: s.input.camera,
                    given: given[v],
                    samples,
                },
                median(&mut own),
            ))
        })
        .collect();
    let (samples, own): (Vec<Option<ViewSamples>>, Vec<Option<f64>>) = samples
        .into_iter()
        .map(|s| match s {
            Some((s, o)) => (Some(s), Some(o)),
            None => (None, None),
        })
        .unzip();
    let Some(reference) = samples.iter().position(|s| s.is_some()) else {
        return vec![None; stages.len()];
    };
    let spread = depth_scale_spread(assoc, |v| samples[v].is_some());
    if first_round
        && spread > params.pose_refine.max_scale_spread
        && !params.pose_refine.network_depth
    {
        let why = format!(
            "the views' depth scales spread by {:.1}% (a network's depth, not a sensor's; \
             pose_refine.network_depth refines anyway): poses left as given",
            100.0 * spread
        );
        let mut outcomes: Vec<Option<PoseRefinement>> = samples
            .iter()
            .enumerate()
            .map(|(v, s)| {
                let s = s.as_ref()?;
                Some(PoseRefinement {
                    camera: s.given,
                    status: if v == reference {
                        pose_refine::PoseStatus::Reference
                    } else {
                        pose_refine::PoseStatus::Refined
                    },
                    rotation_deg: 0.0,
                    translation_m: 0.0,
                    residual_before_m: 0.0,
                    residual_after_m: 0.0,
                    points: s.samples.len(),
                    constrained: 0,
                })
            })
            .collect();
        left_as_given(&mut outcomes, given, &why);
        return outcomes;
    }
    let planes: Vec<Plane> = assoc
        .planes
        .iter()
        .map(|g| Plane::new(g.normal, g.d))
        .collect();
    let (mut outcomes, _) = pose_refine::refine(&samples, &planes, reference, &params.pose_refine);
    if first_round {
        let mut before: Vec<f64> = outcomes
            .iter()
            .flatten()
            .map(|o| o.residual_before_m)
            .collect();
        let mut after: Vec<f64> = outcomes
            .iter()
            .flatten()
            .map(|o| o.residual_after_m)
            .collect();
        let mut own: Vec<f64> = own.into_iter().flatten().collect();
        let (before, after, own) = (median(&mut before), median(&mut after), median(&mut own));
        if !(after <= 0.8 * before && after <= 1.5 * own) {
            let why = format!(
                "the poses do not explain how the views disagree (median distance to the shared \
                 planes {:.1} cm, {:.1} cm refined, against {:.1} cm to their own planes): \
                 poses left as given",
                100.0 * before,
                100.0 * after,
                100.0 * own
            );
            left_as_given(&mut outcomes, given, &why);
            return outcomes;
        }
    }
    for (s, outcome) in stages.iter_mut().zip(&outcomes) {
        let (Ok(s), Some(o)) = (s, outcome) else {
            continue;
        };
        let motion = pose_refine::motion_between(&s.input.camera, &o.camera);
        s.input.camera = o.camera;
        for fit in s.fits.iter_mut().flatten() {
            fit.plane = motion.plane(&fit.plane);
        }
    }
    outcomes
}

/// The median absolute deviation of the views' depth scales from the first association (over
/// the views `used` says): 0.1-0.6% for a depth sensor (its pose error seen as scale), 1.4-2.4%
/// for a network's depth, on every dataset measured here.
pub(super) fn depth_scale_spread(
    assoc: &associate::Association,
    used: impl Fn(usize) -> bool,
) -> f64 {
    let mut scales: Vec<f64> = (0..assoc.depth_scale.len())
        .filter(|&v| used(v))
        .map(|v| assoc.depth_scale[v])
        .collect();
    let mid = median(&mut scales);
    let mut deviations: Vec<f64> = scales.iter().map(|s| (s - mid).abs()).collect();
    median(&mut deviations)
}

/// `sensor::borders` on every view of the sensor path, then its regions refitted; only for
/// depth that behaves like a sensor's (see `depth_scale_spread`): on a network's depth the
/// noise model does not hold, and the built-in rooms lost precision.
pub(super) fn pixel_borders(stages: &mut [Result<ViewStage, String>], params: &InitParams) {
    stages.par_iter_mut().enumerate().for_each(|(v, s)| {
        let Ok(s) = s else { return };
        if !super::segment::uses_cells(s.input.mask.is_some(), params) {
            return;
        }
        let planar: Vec<Option<&super::plane_fit::RegionFit>> = s
            .fits
            .iter()
            .map(|f| {
                f.as_ref()
                    .filter(|f| f.inlier_ratio >= params.min_inlier_ratio)
            })
            .collect();
        let noise = s.seg.noise;
        let band = params.cell_size(s.input.width);
        super::sensor::borders::refine(
            &s.input,
            &mut s.seg,
            &planar,
            &noise,
            band,
            params.border_max_sigmas,
        );
        s.fits = fit_regions(v, &s.input, &s.seg, params);
    });
}

/// Every view back at the pose the dataset gave, each but the reference kept for `why`.
fn left_as_given(
    outcomes: &mut [Option<PoseRefinement>],
    given: &[crate::scene::Camera],
    why: &str,
) {
    for (o, g) in outcomes.iter_mut().zip(given) {
        let Some(o) = o else { continue };
        o.camera = *g;
        o.rotation_deg = 0.0;
        o.translation_m = 0.0;
        o.residual_after_m = o.residual_before_m;
        if o.status != pose_refine::PoseStatus::Reference {
            o.status = pose_refine::PoseStatus::Kept(why.to_string());
        }
    }
}
